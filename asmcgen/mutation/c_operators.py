"""Single-point mutants of C source and of the C inside Jinja templates.

No maintained C mutation tool is packaged for this machine, so this is a small one of the
project's own. It works on the text: comments, string and character literals, preprocessor
lines and every Jinja tag (`{{ }}`, `{% %}`, `{# #}`) are masked out, and only what is left, the
C itself, is mutated, one change per mutant:

- arithmetic: `+` <-> `-`, `*` <-> `/` (binary only, and their compound assignments);
- comparison: `<` <-> `<=`, `>` <-> `>=`, `==` <-> `!=`;
- boolean: `&&` <-> `||`, a `!` removed;
- bitwise: `|` <-> `&` (binary only, and their compound assignments: status words are ORed
  together);
- constant: a numeric literal n -> n + 1 (its suffix kept);
- sign: a unary minus removed, or an assigned value negated (`x = e;` -> `x = -(e);`);
- statement: a one-line statement (an assignment or a call, not a declaration, not a return)
  replaced by the empty statement.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

OPERATORS = ("arithmetic", "comparison", "boolean", "bitwise", "constant", "sign", "statement")


@dataclass(frozen=True)
class Site:
    """One mutant: `text[start:end]` replaced by `replacement`."""

    start: int
    end: int
    replacement: str
    operator: str

    def apply(self, text: str) -> str:
        return text[: self.start] + self.replacement + text[self.end :]

    def line(self, text: str) -> int:
        return text.count("\n", 0, self.start) + 1

    def describe(self, text: str) -> str:
        """The operator and its line before and after."""
        n = self.line(text) - 1
        before = text.splitlines()[n].strip()
        after = self.apply(text).splitlines()[n].strip()
        return f"{self.operator}: {before} -> {after}"


def code_mask(text: str) -> list[bool]:
    """True where a character is C code (outside comments, literals, preprocessor lines and
    Jinja tags)."""
    n = len(text)
    mask = [True] * n
    i = 0
    line_start = True
    while i < n:
        c = text[i]
        two = text[i : i + 2]
        end = None
        if two == "/*":
            end = text.find("*/", i + 2)
            end = n if end < 0 else end + 2
        elif two == "//":
            end = text.find("\n", i)
            end = n if end < 0 else end
        elif two in ("{{", "{%", "{#"):
            close = {"{{": "}}", "{%": "%}", "{#": "#}"}[two]
            end = text.find(close, i + 2)
            end = n if end < 0 else end + 2
        elif c in "\"'":
            j = i + 1
            while j < n and text[j] != c and text[j] != "\n":
                j += 2 if text[j] == "\\" else 1
            end = min(j + 1, n)
        elif c == "#" and line_start:
            j = i
            while True:  # a directive runs on over backslash-newlines
                k = text.find("\n", j)
                if k < 0:
                    j = n
                    break
                if text[k - 1] != "\\":
                    j = k
                    break
                j = k + 1
            end = j
        if end is not None:
            for k in range(i, end):
                mask[k] = False
            line_start = False
            i = end
            continue
        if c == "\n":
            line_start = True
        elif not c.isspace():
            line_start = False
        i += 1
    return mask


_OPERAND_END = re.compile(r"[\w)\].]")
_OPERAND_START = re.compile(r"[\w(.]")


def _prev(text: str, mask: list[bool], i: int) -> tuple[str, bool]:
    """The non-blank character before `i` (or a Jinja `}}`, an operand), and whether there was
    blank space in between."""
    j = i - 1
    while j >= 0 and text[j] in " \t":
        j -= 1
    if j < 0:
        return "", j < i - 1
    if not mask[j]:
        return ("x" if text[j] == "}" and text[j - 1 : j + 1] == "}}" else "#"), j < i - 1
    return text[j], j < i - 1


def _next(text: str, mask: list[bool], i: int) -> tuple[str, bool]:
    j = i
    while j < len(text) and text[j] in " \t":
        j += 1
    if j >= len(text):
        return "", j > i
    if not mask[j]:
        return ("x" if text[j : j + 2] == "{{" else "#"), j > i
    return text[j], j > i


def _binary(text: str, mask: list[bool], start: int, end: int) -> bool:
    """An infix operator at text[start:end]: operands on both sides, spaced alike (so that
    `T *p`, `(T *)x` and `*u` are not taken for products)."""
    p, space_before = _prev(text, mask, start)
    q, space_after = _next(text, mask, end)
    if p == ")" and re.search(r"\*\s*\)\s*$", text[:start]):
        return False  # after a pointer cast: `(T *)&x`, `(T *)*p`
    return bool(
        p
        and q
        and _OPERAND_END.match(p)
        and (_OPERAND_START.match(q) or q == "-")
        and space_before == space_after
    )


_SYMBOLS = [
    # (regex, replacement, operator, needs binary context)
    (r"\+=", "-=", "arithmetic", False),
    (r"-=", "+=", "arithmetic", False),
    (r"\*=", "/=", "arithmetic", False),
    (r"/=", "*=", "arithmetic", False),
    (r"(?<![+])\+(?![+=])", "-", "arithmetic", True),
    (r"(?<![-])-(?![-=>])", "+", "arithmetic", True),
    (r"(?<![*/])\*(?![=/])", "/", "arithmetic", True),
    (r"(?<![*/])/(?![=*/])", "*", "arithmetic", True),
    (r"<=", "<", "comparison", False),
    (r">=", ">", "comparison", False),
    (r"(?<![<-])<(?![<=])", "<=", "comparison", True),
    (r"(?<![>-])>(?![>=])", ">=", "comparison", True),
    (r"==", "!=", "comparison", False),
    (r"!=", "==", "comparison", False),
    (r"&&", "||", "boolean", False),
    (r"\|\|", "&&", "boolean", False),
    (r"!(?!=)", "", "boolean", False),
    (r"\|=", "&=", "bitwise", False),
    (r"&=", "|=", "bitwise", False),
    (r"(?<![|])\|(?![|=])", "&", "bitwise", True),
    (r"(?<![&])&(?![&=])", "|", "bitwise", True),
]
_NUMBER = re.compile(
    r"(?<![\w.])(0[xX][0-9a-fA-F]+|\d+\.\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?"
    r"|\d+(?:[eE][-+]?\d+)?)([uUlLfF]*)(?![\w.])"
)
_DECLARATION = re.compile(r"(\{\{[^}]*\}\}\w*|[A-Za-z_]\w*)(\s+|\s*\*+\s*)[A-Za-z_]\w*\s*[=;\[]")
_NOT_STATEMENTS = (
    "return",
    "for",
    "if",
    "while",
    "do",
    "else",
    "case",
    "default",
    "goto",
    "typedef",
    "const",
    "static",
    "extern",
    "struct",
    "enum",
    "union",
)


def _all_code(mask: list[bool], start: int, end: int) -> bool:
    return all(mask[start:end])


def _plus_one(literal: str) -> str:
    if literal.lower().startswith("0x"):
        return hex(int(literal, 16) + 1)
    if re.fullmatch(r"\d+", literal):
        return str(int(literal) + 1)
    return repr(float(literal) + 1.0)


def sites(text: str) -> list[Site]:
    """Every single-point mutant of `text`, in order of position."""
    mask = code_mask(text)
    out: set[Site] = set()
    for pattern, new, op, binary in _SYMBOLS:
        for m in re.finditer(pattern, text):
            s, e = m.span()
            if not _all_code(mask, s, e):
                continue
            if binary and not _binary(text, mask, s, e):
                continue
            if op == "boolean" and new == "":
                q, _ = _next(text, mask, e)
                if not q or not _OPERAND_START.match(q):
                    continue
            out.add(Site(s, e, new, op))
    for m in _NUMBER.finditer(text):
        s, e = m.span(1)
        if _all_code(mask, s, m.end()):
            out.add(Site(s, e, _plus_one(m.group(1)), "constant"))
    for m in re.finditer(r"-", text):  # a unary minus removed
        s = m.start()
        if not mask[s] or text[s + 1 : s + 2] in ("-", "=", ">") or text[s - 1 : s] == "-":
            continue
        p, _ = _prev(text, mask, s)
        q, space = _next(text, mask, s + 1)
        unary = p == "" or not _OPERAND_END.match(p) or _prev_is_word(text, s, "return")
        if unary and q and not space and _OPERAND_START.match(q):
            out.add(Site(s, s + 1, "", "sign"))
    out |= _line_sites(text, mask)
    return sorted(out, key=lambda st: (st.start, st.end, st.replacement))


def _prev_is_word(text: str, i: int, word: str) -> bool:
    return text[:i].rstrip().endswith(word)


def _line_sites(text: str, mask: list[bool]) -> set[Site]:
    """Statement deletions and negated assignments, one per one-line statement."""
    out: set[Site] = set()
    pos = 0
    for line in text.splitlines(keepends=True):
        body = line.strip()
        s = pos + (len(line) - len(line.lstrip()))
        pos += len(line)
        if not body.endswith(";") or body.count("(") != body.count(")") or body == ";":
            continue
        e = s + len(body)
        semi = e - 1
        if not mask[semi] or not mask[s] and not body.startswith("{{"):
            continue
        first = re.match(r"\w+", body)
        if first and first.group() in _NOT_STATEMENTS or _DECLARATION.match(body):
            continue
        if ";" in body[:-1] and all(mask[s:e]):  # two statements on one line
            continue
        out.add(Site(s, e, ";", "statement"))
        m = re.match(r"([^=]*[^=!<>+\-*/%&|^])=(?!=)\s*(.*);$", body)
        zero = (
            re.fullmatch(r"\(?\s*0*\.?0*(?:[eE][-+]?\d+)?[uUlLfF]*\s*\)?", m.group(2))
            if m
            else None
        )
        if m and not zero and re.search(r"[+*/(]|-(?!>)|\d", m.group(2)):  # -(0) is 0
            eq = s + len(m.group(1))
            if mask[eq]:
                out.add(Site(eq, semi, f"= -({m.group(2)})", "sign"))
    return out
