"""A mutation campaign: a seeded sample of mutants, each run in a copy of the tree against the
tests that cover its file.

The working tree is never written: every worker has its own copy (the package, `templates/`,
`firmware_stub/`, `generated/`, `tests/`), checked to import its own package and to find its own
templates and firmware before anything runs. A mutant is written into the copy, checked to
build (or import), run, and the original text is put back; an interrupted campaign only leaves a
temporary folder, which it removes.

Outcomes: `killed` (a covering test failed, or the tests ran past their time-out), `survived`
(every covering test passed), `not viable` (the mutant does not build or import: neither killed
nor survived), `equivalent` (marked so in the source, with its reason: see `equivalents`; not
run). The score of a file is killed / (killed + survived).
"""

from __future__ import annotations

import contextlib
import os
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from . import c_operators, equivalents, python_operators

SETTINGS = Path(__file__).with_name("targets.toml")
# What the copy leaves out: version control, virtual environments, caches and build products.
_IGNORE = shutil.ignore_patterns(
    ".git",
    ".venv",
    "venv",
    "__pycache__",
    ".pytest_cache",
    ".mypy_cache",
    ".ruff_cache",
    "out",
    "build",
    "*.so",
    "*.o",
    "*.egg-info",
    ".mutation-*",
)


class CampaignError(Exception):
    """A campaign that cannot give a score: a red baseline, a copy that runs other code."""


@dataclass(frozen=True)
class Target:
    path: str  # relative to the tree's root
    tests: tuple[str, ...]  # pytest paths or node ids, relative to the root
    kind: str  # "python", "template" or "firmware": how it builds

    def module(self) -> str:
        return self.path[:-3].replace("/", ".")


@dataclass(frozen=True)
class Settings:
    threshold: float
    max_equivalent: float  # the share of the sample that may be marked equivalent
    seed: int
    sample: int
    jobs: int
    deselect: tuple[str, ...]
    targets: tuple[Target, ...]


def load_settings(path: Path = SETTINGS) -> Settings:
    raw = tomllib.loads(Path(path).read_text())
    targets = []
    for p, t in raw["files"].items():
        kind = "python" if p.endswith(".py") else "template" if p.endswith(".j2") else "firmware"
        targets.append(Target(p, tuple(t["tests"]), kind))
    return Settings(
        float(raw["threshold"]),
        float(raw["max_equivalent"]),
        int(raw["seed"]),
        int(raw["sample"]),
        int(raw["jobs"]),
        tuple(raw["deselect"]),
        tuple(targets),
    )


class Site(Protocol):
    """One single-point change of a file's text: c_operators.Site or python_operators.PySite."""

    @property
    def operator(self) -> str: ...

    def apply(self, text: str) -> str: ...
    def line(self, text: str) -> int: ...
    def describe(self, text: str) -> str: ...


@dataclass(frozen=True)
class Mutant:
    target: Target
    site: Site
    line: int
    description: str
    equivalent: str | None = None  # why, if the source marks it equivalent

    def apply(self, text: str) -> str:
        return self.site.apply(text)


@dataclass
class Result:
    mutant: Mutant
    outcome: str  # killed | survived | not viable | equivalent
    seconds: float
    detail: str = ""


def sites_of(root: Path, target: Target) -> Sequence[Site]:
    text = (root / target.path).read_text()
    return python_operators.sites(text) if target.kind == "python" else c_operators.sites(text)


def sample(root: Path, targets: Sequence[Target], n: int, seed: int) -> list[Mutant]:
    """`n` mutants drawn with `seed`, as evenly over the files as their sites allow."""
    rng = random.Random(seed)
    pools = {t: sites_of(root, t) for t in targets}
    quota = {t: 0 for t in targets}
    left = n
    while left > 0 and any(quota[t] < len(pools[t]) for t in targets):
        for t in targets:
            if left > 0 and quota[t] < len(pools[t]):
                quota[t] += 1
                left -= 1
    out = []
    for t in targets:
        text = (root / t.path).read_text()
        chosen = sorted(_by_operator(rng, pools[t], quota[t]), key=lambda s: s.line(text))
        out += [
            Mutant(
                t,
                site,
                site.line(text),
                site.describe(text),
                equivalents.reason(text, site.line(text), site.operator, site.apply(text)),
            )
            for site in chosen
        ]
    return out


def _by_operator(rng: random.Random, pool: Sequence[Site], k: int) -> list[Site]:
    """`k` sites of `pool`, the operators taken in turn (a file has many more statements and
    constants than comparisons: uniform draws would test little else)."""
    groups: dict[str, list] = {}
    for site in pool:
        groups.setdefault(site.operator, []).append(site)
    for g in groups.values():
        rng.shuffle(g)
    order = sorted(groups)
    rng.shuffle(order)
    out: list = []
    while len(out) < k:
        for op in order:
            if groups[op] and len(out) < k:
                out.append(groups[op].pop())
    return out


# --- processes ------------------------------------------------------------------------------

_live: set[subprocess.Popen] = set()
_live_lock = threading.Lock()


def _run(
    cmd: list[str], cwd: Path, env: dict, timeout: float | None = None
) -> tuple[int | None, str]:
    """(exit status, or None on time-out; output). Each command gets its own process group, so
    that a time-out or an interrupted campaign ends it with everything it started."""
    proc = subprocess.Popen(
        cmd,
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    with _live_lock:
        _live.add(proc)
    try:
        out, _ = proc.communicate(timeout=timeout)
        return proc.returncode, out
    except subprocess.TimeoutExpired:
        _kill(proc)
        out, _ = proc.communicate()
        return None, out
    except BaseException:
        # Ctrl-C: the child has a session of its own, so the terminal's SIGINT never reached it
        _kill(proc)
        raise
    finally:
        with _live_lock:
            _live.discard(proc)


def _kill(proc: subprocess.Popen) -> None:
    with contextlib.suppress(ProcessLookupError):  # it already ended
        os.killpg(proc.pid, signal.SIGKILL)


def _kill_all() -> None:
    with _live_lock:
        for proc in list(_live):
            _kill(proc)


# --- the copy -------------------------------------------------------------------------------


class Workspace:
    """One worker's copy of the tree."""

    def __init__(self, root: Path, where: Path):
        self.root = where / "tree"
        shutil.copytree(root, self.root, ignore=_IGNORE, symlinks=True)
        self.tmp = where / "tmp"
        self.tmp.mkdir()
        # TMPDIR: what the tests leave in the system's temporary folder (firmware builds, caches;
        # a killed run cannot clean up) is removed with the copy
        self.env = dict(
            os.environ,
            PYTHONPATH=str(self.root),
            PYTHONDONTWRITEBYTECODE="1",
            PYTHONHASHSEED="0",
            TMPDIR=str(self.tmp),
        )

    def check_isolated(self) -> None:
        """The copy imports its own package and finds its own templates and firmware: else its
        tests would run the working tree's code and a mutant would prove nothing."""
        code = (
            "import asmcgen, asmcgen.codegen.render as r, asmcgen.firmware as f; "
            "print(asmcgen.__file__); print(r.templates_dir()); print(f.firmware_dir())"
        )
        status, out = _run([sys.executable, "-c", code], self.root, self.env, 120)
        if status != 0:
            raise CampaignError(f"the copy does not import asmcgen:\n{out}")
        for line in out.splitlines()[-3:]:
            if not Path(line).resolve().is_relative_to(self.root.resolve()):
                raise CampaignError(f"the copy in {self.root} uses {line}, outside the copy")

    def pytest(
        self,
        tests: Sequence[str],
        deselect: Sequence[str],
        timeout: float | None,
        junit: Path | None = None,
        first_failure: bool = True,
    ) -> tuple[int | None, str]:
        basetemp = self.tmp / "pytest"
        cmd = [
            sys.executable,
            "-m",
            "pytest",
            "-q",
            "-p",
            "no:cacheprovider",
            f"--basetemp={basetemp}",
            *(["-x"] if first_failure else []),
            *(f"--deselect={d}" for d in deselect),
            *tests,
        ]
        if junit:
            cmd.append(f"--junitxml={junit}")
        return _run(cmd, self.root, self.env, timeout)

    def builds(self, target: Target) -> tuple[bool, str]:
        if target.kind == "python":
            cmd = [sys.executable, "-c", f"import {target.module()}"]
        else:
            out = self.tmp / "viability"
            shutil.rmtree(out, ignore_errors=True)
            cmd = [sys.executable, "-m", "asmcgen.mutation.viability", target.kind, str(out)]
        status, text = _run(cmd, self.root, self.env, 300)
        return status == 0, text

    def run(
        self,
        mutant: Mutant,
        deselect: Sequence[str],
        timeout: float,
        tests: Sequence[str] | None = None,
    ) -> Result:
        """`tests`: the mutant's covering tests in the order to run them (default: as listed)."""
        path = self.root / mutant.target.path
        if mutant.equivalent is not None:
            return Result(mutant, "equivalent", 0.0, mutant.equivalent)
        original = path.read_text()
        t0 = time.monotonic()
        try:
            try:
                mutated = mutant.apply(original)
                if mutant.target.kind == "python":
                    compile(mutated, str(path), "exec")
            except (SyntaxError, ValueError) as exc:
                return Result(mutant, "not viable", time.monotonic() - t0, str(exc))
            path.write_text(mutated)
            ok, text = self.builds(mutant.target)
            if not ok:
                return Result(mutant, "not viable", time.monotonic() - t0, text[-2000:])
            status, text = self.pytest(tests or mutant.target.tests, deselect, timeout)
            if status is None:
                return Result(mutant, "killed", time.monotonic() - t0, "time-out")
            if status == 0:
                return Result(mutant, "survived", time.monotonic() - t0)
            if status == 1:
                return Result(mutant, "killed", time.monotonic() - t0, _failed(text))
            if status < 0:  # the tests crashed (a signal, e.g. SIGSEGV in the C)
                return Result(mutant, "killed", time.monotonic() - t0, f"signal {-status}")
            if status == 2 and "error" not in text.lower():
                return Result(mutant, "killed", time.monotonic() - t0, text[-2000:])
            # 2: a test module no longer imports (collection errors); 3-5: pytest could not run
            return Result(mutant, "not viable", time.monotonic() - t0, text[-2000:])
        finally:
            path.write_text(original)


def _failed(out: str) -> str:
    lines = [ln for ln in out.splitlines() if ln.startswith(("FAILED", "ERROR"))]
    return lines[0] if lines else out.strip().splitlines()[-1] if out.strip() else ""


# --- the campaign ---------------------------------------------------------------------------


@dataclass
class Report:
    results: list[Result]
    baseline_seconds: float
    threshold: float
    max_equivalent: float = 0.05
    # path -> killed, survived, not viable, equivalent
    per_file: dict[str, tuple[int, int, int, int]] = field(default_factory=dict)

    def __post_init__(self):
        for r in self.results:
            k, s, nv, eq = self.per_file.get(r.mutant.target.path, (0, 0, 0, 0))
            self.per_file[r.mutant.target.path] = (
                k + (r.outcome == "killed"),
                s + (r.outcome == "survived"),
                nv + (r.outcome == "not viable"),
                eq + (r.outcome == "equivalent"),
            )

    @property
    def killed(self) -> int:
        return sum(r.outcome == "killed" for r in self.results)

    @property
    def survived(self) -> list[Result]:
        return [r for r in self.results if r.outcome == "survived"]

    @property
    def equivalent(self) -> list[Result]:
        return [r for r in self.results if r.outcome == "equivalent"]

    @property
    def equivalent_share(self) -> float:
        return len(self.equivalent) / len(self.results) if self.results else 0.0

    @property
    def score(self) -> float:
        counted = self.killed + len(self.survived)
        return self.killed / counted if counted else 1.0

    @property
    def passed(self) -> bool:
        return self.score >= self.threshold and self.equivalent_share <= self.max_equivalent

    def text(self) -> str:
        rows = [
            f"{'file':44} {'mutants':>7} {'killed':>6} {'survived':>8} {'not viable':>10} "
            f"{'equivalent':>10} {'score':>6}"
        ]
        for path, (k, s, nv, eq) in self.per_file.items():
            score = f"{100 * k / (k + s):5.1f}%" if k + s else "    -"
            rows.append(
                f"{path:44} {k + s + nv + eq:7d} {k:6d} {s:8d} {nv:10d} {eq:10d} {score:>6}"
            )
        n_nv = sum(r.outcome == "not viable" for r in self.results)
        rows.append(
            f"{'all':44} {len(self.results):7d} {self.killed:6d} {len(self.survived):8d} "
            f"{n_nv:10d} {len(self.equivalent):10d} {100 * self.score:5.1f}%"
        )
        rows.append("")
        rows.append("survivors:" if self.survived else "survivors: none")
        for r in self.survived:
            rows.append(f"  {r.mutant.target.path}:{r.mutant.line}: {r.mutant.description}")
        if self.equivalent:
            rows.append("equivalent (marked in the source):")
        for r in self.equivalent:
            rows.append(f"  {r.mutant.target.path}:{r.mutant.line}: {r.mutant.description}")
            rows.append(f"      because {r.detail}")
        verdict = "passed" if self.passed else "FAILED"
        rows.append(
            f"\nmutation score {100 * self.score:.1f}% (threshold "
            f"{100 * self.threshold:.0f}%); equivalent {100 * self.equivalent_share:.1f}% of "
            f"the sample (at most {100 * self.max_equivalent:.0f}%): {verdict}"
        )
        return "\n".join(rows)


def run(
    root: Path,
    mutants: Sequence[Mutant],
    deselect: Sequence[str],
    threshold: float,
    jobs: int = 1,
    max_equivalent: float = 0.05,
    progress: Callable[[str], None] | None = None,
) -> Report:
    """The baseline, then every mutant; raises CampaignError if the baseline is red."""
    say = progress or (lambda s: None)
    where = Path(tempfile.mkdtemp(prefix="asmcgen-mutate-"))
    try:
        spaces = []
        for i in range(max(1, min(jobs, len(mutants)))):
            (where / f"w{i}").mkdir()
            spaces.append(Workspace(Path(root), where / f"w{i}"))
            spaces[-1].check_isolated()
        tests = sorted({t for m in mutants for t in m.target.tests})
        say(f"baseline: {len(tests)} test files or ids, unmutated")
        junit = where / "baseline.xml"
        t0 = time.monotonic()
        status, out = spaces[0].pytest(tests, deselect, None, junit, first_failure=False)
        baseline = time.monotonic() - t0
        if status != 0:
            raise CampaignError(
                "the covering tests fail without any mutant (exit status "
                f"{status}); fix them first:\n" + out[-3000:]
            )
        per_file = _seconds_per_file(junit)
        say(f"baseline passed in {baseline:.0f} s")

        def fastest_first(m: Mutant) -> list[str]:
            # -x stops at the first failure: the quick files first make most kills cheap
            return sorted(m.target.tests, key=lambda t: per_file.get(t.split("::")[0], baseline))

        def timeout(m: Mutant) -> float:
            files = {t.split("::")[0] for t in m.target.tests}  # node ids of a file: once
            own = sum(per_file.get(f, baseline) for f in files)
            return 3 * own + 60

        queue = list(enumerate(mutants))
        lock = threading.Lock()
        results: dict[int, Result] = {}

        def work(space: Workspace) -> None:
            while True:
                with lock:
                    if not queue:
                        return
                    i, m = queue.pop(0)
                r = space.run(m, deselect, timeout(m), fastest_first(m))
                with lock:
                    results[i] = r
                    say(
                        f"[{len(results)}/{len(mutants)}] {r.outcome:10} {r.seconds:5.0f} s  "
                        f"{m.target.path}:{m.line}: {m.description}"
                    )

        with ThreadPoolExecutor(len(spaces)) as pool:
            futures = [pool.submit(work, s) for s in spaces]
            try:
                for f in futures:
                    f.result()
            except BaseException:
                with lock:
                    queue.clear()
                _kill_all()
                raise
        return Report(
            [results[i] for i in range(len(mutants))], baseline, threshold, max_equivalent
        )
    finally:
        _kill_all()
        shutil.rmtree(where, ignore_errors=True)


def _seconds_per_file(junit: Path) -> dict[str, float]:
    """Seconds spent in each test file of a junit report."""
    out: dict[str, float] = {}
    for case in ET.parse(junit).getroot().iter("testcase"):
        path = case.get("classname", "").replace(".", "/") + ".py"
        out[path] = out.get(path, 0.0) + float(case.get("time", 0))
    return out
