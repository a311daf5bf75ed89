"""Mutants marked equivalent in the source: a change that no test can notice because the program
computes the same thing, said next to the code it mutates.

A comment containing `mutation: equivalent (OPERATOR[, OPERATOR...]): REASON` marks every mutant
of those operators on one line: its own line if code comes before the comment, else the next
line of code after the comment ends. `(OPERATOR at "TEXT")` narrows it to the mutants that change
nothing outside the first occurrence of TEXT on that line (one declaration among several). The
reason runs on to the end of the comment (a Python comment's following `#` lines, a C comment's
`*/`, a Jinja comment's `#}`). In C and Jinja:

    /* mutation: equivalent (comparison): at z == target both branches give target */
    if (z < target) {

and in Python:

    # mutation: equivalent (constant): only the order of the levels matters
    ATOM = 9

A campaign does not run a marked mutant: it counts it as equivalent, with its reason, apart
from the killed and the survived, and fails when they exceed their share of the sample
(`max_equivalent` in targets.toml), so that a marker cannot quietly stand in for a test.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

MARKER = re.compile(r"mutation:\s*equivalent\s*\(([a-z, ]+)(?:\s+at\s+\"([^\"]+)\")?\)\s*:?\s*(.*)")
_COMMENT_START = ("#", "/*", "*", "//", "{#")
_COMMENT_END = re.compile(r"\s*(\*/|#\}).*$")


def _is_comment(line: str) -> bool:
    s = line.strip()
    return not s or s.startswith(_COMMENT_START)


@dataclass(frozen=True)
class Mark:
    operators: frozenset[str]
    reason: str
    at: str | None = None  # only within this text of the line

    def covers(self, operator: str, before: str, after: str) -> bool:
        """Whether this mark covers a mutant of `operator` that turns line `before` into
        `after`."""
        if operator not in self.operators:
            return False
        if self.at is None:
            return True
        start = before.find(self.at)
        if start < 0:
            return False
        end = start + len(self.at)
        tail = len(before) - end  # what must be kept after the text
        return after[:start] == before[:start] and (
            after[len(after) - tail :] == before[end:] if tail else True
        )


def marks(text: str) -> dict[int, list[Mark]]:
    """Line number (1-based) -> the marks on it."""
    lines = text.splitlines()
    out: dict[int, list[Mark]] = {}
    for i, line in enumerate(lines):
        m = MARKER.search(line)
        if not m:
            continue
        ops = frozenset(op.strip() for op in m.group(1).split(",") if op.strip())
        reason, j = _reason(lines, i, m.group(3))
        target = i
        if line[: m.start()].strip() in ("", *_COMMENT_START):  # a comment on its own line
            target = j + 1
            while target < len(lines) and _is_comment(lines[target]):
                target += 1
        out.setdefault(target + 1, []).append(Mark(ops, reason, m.group(2)))
    return out


def _reason(lines: list[str], i: int, first: str) -> tuple[str, int]:
    """The marker's reason and the index of the comment's last line."""
    parts = [first]
    j = i
    python = lines[i].lstrip().startswith("#") or " # " in lines[i]
    closed = bool(_COMMENT_END.search(first))
    while not closed and j + 1 < len(lines):
        nxt = lines[j + 1].strip()
        if python:
            if not nxt.startswith("#"):
                break
            parts.append(nxt.lstrip("#").strip())
        else:
            parts.append(nxt.lstrip("*").strip())
            closed = bool(_COMMENT_END.search(nxt))
        j += 1
    text = " ".join(p for p in (_COMMENT_END.sub("", p).strip() for p in parts) if p)
    return text, j


def reason(text: str, line: int, operator: str, mutated: str) -> str | None:
    """Why a mutant of `operator` that turns `text` into `mutated` on `line` is equivalent, if
    the source says so."""
    before = text.splitlines()[line - 1]
    after_lines = mutated.splitlines()
    after = after_lines[line - 1] if line <= len(after_lines) else ""
    for mark in marks(text).get(line, ()):
        if mark.covers(operator, before, after):
            return mark.reason
    return None
