"""`asmcgen bench`: how lean the emitted code is, measured in one run, each figure next to its
peers.

- Instructions per ASMC step (valgrind's callgrind, gcc -O2, libm included) and ns per step for
  the generated code, for CasADi's own `Function.generate` of the same law (with `cse`), and for
  the plain hand-written C of `asmc_hand.c`. All three are stepped by `harness.c` on the same
  moving inputs, and must print the same checksum.
- Closed-loop steps per second: the Python reference loop, the generated C called per step
  through cffi (plant in CasADi), and the batch loop in C (`asmcgen.batch`; the paper's law,
  and with the default guards), on one core, the batch loop's median of five runs.
- Generate + compile time of each shipped configuration.

`asmcgen bench CONFIG` measures the user's configuration instead, as configured (guards
included): its step against CasADi's code of the same law, its closed loops, its generate +
compile time. The hand-written C and the targets are about the shipped asmc.toml only.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from .. import batch, laws, pipeline
from ..build import compile_shared, host_command
from ..codegen.render import write_atomically
from ..config import Config, Guards, shipped_config_path
from ..errors import UserError
from ..laws.base import ReferenceController
from ..sim import SCENARIOS, make_plant, simulate

SHIPPED = pipeline.shipped_configs()
IMPLEMENTATIONS = ("generated", "casadi", "hand")
TARGETS = {"generated/hand instructions": 1.05, "generated/casadi instructions": 0.7,
           "batch steps/s (one core)": 5e6, "batch / Python reference": 300.0}


def _here() -> Path:
    return Path(str(resources.files("asmcgen"))) / "benchmarks"


def casadi_source(program) -> str:
    """CasADi's own C of the law, constants folded in, with common-subexpression elimination."""
    f = program.function()
    y = ca.SX.sym("y", f.size1_in(0))
    ref = ca.SX.sym("ref", f.size1_in(1))
    x = ca.SX.sym("x", f.size1_in(2))
    u, xn = f(y, ref, x, ca.DM(program.parameter_values()))
    law = ca.Function("law", [y, ref, x], [u, xn], {"cse": True})
    with tempfile.TemporaryDirectory() as tmp:
        gen = ca.CodeGenerator("law.c", {"with_header": False})
        gen.add(law)
        gen.generate(f"{tmp}/")
        return (Path(tmp) / "law.c").read_text()


def paper_law(cfg):
    """`cfg` with every guard off: exactly the paper's law, the work the hand-written C does."""
    return replace(cfg, guards=Guards(nonfinite=False, cos_floor=0.0))


def build_harness(work: Path, guards: bool = False, cfg: Config | None = None) -> Path:
    """The harness over `cfg` as configured; by default over the shipped asmc.toml, its guards
    off unless `guards`, with the hand-written law beside it."""
    hand = cfg is None
    if cfg is None:
        shipped = laws.load_config(shipped_config_path("asmc"))
        cfg = shipped if guards else paper_law(shipped)
    program, files = pipeline.generate(cfg)
    src = work / cfg.name
    write_atomically(files, src)
    (work / "law.c").write_text(casadi_source(program))
    exe = work / "harness"
    sources = [_here() / "harness.c", src / f"{cfg.name}.c", work / "law.c"]
    flags = [f"-I{src}", f"-DCONTROLLER={cfg.name}_", f'-DCONTROLLER_HEADER="{cfg.name}.h"',
             f"-DNSTATE={program.state_size()}"]
    if cfg.precision == "float":
        flags.append("-DREAL_IS_FLOAT")
    if hand:
        sources.append(_here() / "asmc_hand.c")
        flags.append("-DWITH_HAND")
    cmd = host_command([str(s) for s in sources], str(exe), warnings=False, flags=tuple(flags))
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"building the benchmark harness failed:\n{proc.stderr}")
    return exe


def instructions(exe: Path, impl: str, steps: int = 2000) -> float:
    """Instructions per step: callgrind's total for `steps` steps minus that for none."""
    totals = []
    for n in (steps, 0):
        proc = subprocess.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                               str(exe), impl, str(n)], capture_output=True, text=True)
        m = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
        if proc.returncode != 0 or m is None:
            raise RuntimeError(f"callgrind failed:\n{proc.stderr}")
        totals.append(int(m.group(1)))
    return (totals[0] - totals[1]) / steps


def checksum(exe: Path, impl: str, steps: int = 20000) -> str:
    return subprocess.run([str(exe), impl, str(steps)], capture_output=True, text=True,
                          check=True).stdout.strip()


def ns_per_step(exe: Path, impl: str, steps: int = 1_000_000, repeats: int = 7) -> float:
    out = subprocess.run([str(exe), impl, str(steps), "time", str(repeats)], capture_output=True,
                         text=True, check=True).stdout
    return float(out)


def closed_loop_rates(work: Path, user: Config | None = None) -> dict[str, float]:
    """Steps per second of the three ways to fly the paper scenario, on one core: the shipped
    asmc.toml (and the paper's law in the batch loop), or the user's configuration."""
    cfg = user or laws.load_config()
    sc = SCENARIOS["paper"]
    plant = make_plant(cfg, sc)
    program, controller = pipeline.c_controller(cfg, work / "cffi")
    short = type(sc)(sc.name, 2.0, sc.reference, sc.disturbance, sc.window, sc.bounds)
    rates = {}
    for name, ctrl in (("Python reference", ReferenceController(program)),
                       ("per-step cffi", controller)):
        start = time.perf_counter()
        simulate(ctrl, plant, short, cfg.sample_time, program.state_names())
        rates[name] = (int(short.duration / cfg.sample_time) + 1) / (time.perf_counter() - start)
    n, steps = 20, 20000
    v = np.tile([getattr(cfg.vehicle, f) for f in batch.VEHICLE_FIELDS], (n, 1))
    d = np.tile([1.0, 1.0, 0.0], (n, 4, 1))
    variants = ((("batch C loop", cfg),) if user else
                (("batch C loop", paper_law(cfg)), ("batch C loop, default guards", cfg)))
    for name, law_cfg in variants:
        runner = batch.BatchRunner(batch.sources(law_cfg), work / "batch")
        times = []
        for _ in range(5):
            start = time.perf_counter()
            runner.run(steps, 10000, v, d, sc.reference(0.0), np.array([50.0, 1.5, 1.5, 1.5]))
            times.append(time.perf_counter() - start)
        rates[name] = n * (steps + 1) / float(np.median(times))
    return rates


def generate_compile_times(work: Path, user: Config | None = None) -> dict[str, float]:
    out = {}
    for name in (user.name,) if user else SHIPPED:
        start = time.perf_counter()
        cfg = user or laws.load_config(shipped_config_path(name))
        _, files = pipeline.generate(cfg)
        write_atomically(files, work / "gen" / name)
        compile_shared(work / "gen" / name, name, work / "gen" / f"{name}-build")
        out[name] = time.perf_counter() - start
    return out


def run(progress=lambda what: None, cfg: Config | None = None) -> dict:
    """Every figure of the shipped asmc.toml, or (`cfg`) of the user's configuration."""
    if cfg is not None:
        return run_config(cfg, progress)
    if shutil.which("valgrind") is None:
        raise UserError("asmcgen bench needs valgrind (callgrind): apt-get install valgrind "
                        "(the README's set-up does)")
    with tempfile.TemporaryDirectory(prefix="asmcgen-bench-") as tmp:
        work = Path(tmp)
        progress("building the harness")
        exe = build_harness(work)
        sums = {i: checksum(exe, i) for i in IMPLEMENTATIONS}
        if len(set(sums.values())) != 1:
            raise RuntimeError(f"the implementations disagree: {sums}")
        progress("counting instructions (callgrind)")
        instr = {i: instructions(exe, i) for i in IMPLEMENTATIONS}
        instr["generated, default guards"] = instructions(
            build_harness(work / "guarded", guards=True), "generated")
        progress("timing steps")
        ns = {i: ns_per_step(exe, i) for i in IMPLEMENTATIONS}
        progress("timing closed loops")
        rates = closed_loop_rates(work)
        progress("generating and compiling the shipped configurations")
        times = generate_compile_times(work)
    return {
        "instructions_per_step": instr, "ns_per_step": ns, "checksum": sums["generated"],
        "closed_loop_steps_per_s": rates, "generate_compile_s": times,
        "ratios": {
            "generated/hand instructions": instr["generated"] / instr["hand"],
            "generated/casadi instructions": instr["generated"] / instr["casadi"],
            "batch steps/s (one core)": rates["batch C loop"],
            "batch / Python reference": rates["batch C loop"] / rates["Python reference"],
        },
        "targets": TARGETS,
    }


def run_config(cfg: Config, progress=lambda what: None) -> dict:
    """The figures of one configuration as configured: its step against CasADi's code of the
    same law, its closed loops, its generate + compile time. No targets: those are claims about
    the shipped asmc.toml."""
    if shutil.which("valgrind") is None:
        raise UserError("asmcgen bench needs valgrind (callgrind): apt-get install valgrind "
                        "(the README's set-up does)")
    impls = ("generated", "casadi")
    with tempfile.TemporaryDirectory(prefix="asmcgen-bench-") as tmp:
        work = Path(tmp)
        progress(f"building the harness of {cfg.name}")
        exe = build_harness(work, cfg=cfg)
        sums = {i: checksum(exe, i) for i in impls}
        # CasADi's code computes in double: only a double controller must match it exactly
        if cfg.precision == "double" and len(set(sums.values())) != 1:
            raise RuntimeError(f"the implementations disagree: {sums}")
        progress("counting instructions (callgrind)")
        instr = {i: instructions(exe, i) for i in impls}
        progress("timing steps")
        ns = {i: ns_per_step(exe, i) for i in impls}
        progress("timing closed loops")
        rates = closed_loop_rates(work, cfg)
        progress("generating and compiling")
        times = generate_compile_times(work, cfg)
    return {
        "config": cfg.name, "source": cfg.source,
        "instructions_per_step": instr, "ns_per_step": ns, "checksum": sums["generated"],
        "closed_loop_steps_per_s": rates, "generate_compile_s": times,
        "ratios": {
            "generated/casadi instructions": instr["generated"] / instr["casadi"],
            "batch / Python reference": rates["batch C loop"] / rates["Python reference"],
        },
        "targets": {},
    }


def table(r: dict) -> list[str]:
    i, ns, rates = r["instructions_per_step"], r["ns_per_step"], r["closed_loop_steps_per_s"]
    what = (f"step of {r['config']} (as configured, gcc -O2)" if "config" in r
            else "ASMC step (asmc.toml, guards off, gcc -O2)")
    lines = [f"{what:<44} {'instructions':>12} {'ns':>8}"]
    for impl, label in (("generated", "generated by asmcgen"),
                        ("casadi", "CasADi Function.generate (cse)"),
                        ("hand", "hand-written C")):
        if impl in i:
            lines.append(f"  {label:<42} {i[impl]:12.1f} {ns[impl]:8.2f}")
    lines.append(f"  (the three print the same checksum: {r['checksum']})" if "hand" in i else
                 f"  (checksum of the generated code: {r['checksum']})")
    if "generated, default guards" in i:
        lines.append(f"  {'generated, with the default guards':<42} "
                     f"{i['generated, default guards']:12.1f}")
    lines.append(f"{'closed loop, paper scenario, one core':<44} {'steps/s':>12}")
    for k, v in rates.items():
        lines.append(f"  {k:<42} {v:12.4g}")
    lines.append(f"{'generate + compile':<44} {'s':>12}")
    for k, v in r["generate_compile_s"].items():
        lines.append(f"  {k:<42} {v:12.2f}")
    lines.append(f"{'ratio':<44} {'measured':>12} {'target':>8}")
    for k, v in r["ratios"].items():
        if k not in r["targets"]:
            lines.append(f"  {k:<42} {v:12.4g}")
            continue
        t = r["targets"][k]
        ok = v <= t if "instructions" in k else v >= t
        cmp = "<=" if "instructions" in k else ">="
        lines.append(f"  {k:<42} {v:12.4g} {cmp}{t:<7g} {'met' if ok else 'NOT MET'}")
    return lines
