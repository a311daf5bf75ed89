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
"""

from __future__ import annotations

import re
import shutil
import tempfile
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from .. import batch, laws, pipeline, tools
from ..build import compile_shared, host_compiler
from ..codegen.render import C_OPTIMIZE, C_STANDARD, write_atomically
from ..config import Guards, shipped_config_path
from ..errors import ToolError, UserError
from ..laws.base import ReferenceController
from ..sim import SCENARIOS, make_plant, simulate

SHIPPED = ("asmc", "lqr", "adrc", "ardrone2")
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


def build_harness(work: Path, guards: bool = False) -> Path:
    """The harness over the shipped asmc.toml, its guards off unless `guards`."""
    cfg = laws.load_config(shipped_config_path("asmc"))
    program, files = pipeline.generate(cfg if guards else paper_law(cfg))
    src = work / "asmc"
    write_atomically(files, src)
    (work / "law.c").write_text(casadi_source(program))
    exe = work / "harness"
    cmd = [host_compiler(), C_STANDARD, C_OPTIMIZE, f"-I{src}", str(_here() / "harness.c"),
           str(_here() / "asmc_hand.c"), str(src / "asmc.c"), str(work / "law.c"), "-o",
           str(exe), "-lm"]
    tools.run(cmd, what="building the benchmark harness")
    return exe


def instructions(exe: Path, impl: str, steps: int = 2000) -> float:
    """Instructions per step: callgrind's total for `steps` steps minus that for none."""
    totals = []
    for n in (steps, 0):
        proc = tools.run(["valgrind", "--tool=callgrind", "--callgrind-out-file=/dev/null",
                          str(exe), impl, str(n)], what="callgrind")
        m = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
        if m is None:
            raise ToolError(f"valgrind (callgrind) printed no instruction count: "
                            f"{' '.join(proc.stderr.split())[-300:]}")
        totals.append(int(m.group(1)))
    return (totals[0] - totals[1]) / steps


def checksum(exe: Path, impl: str, steps: int = 20000) -> str:
    return tools.run([str(exe), impl, str(steps)], what="checksum").stdout.strip()


def ns_per_step(exe: Path, impl: str, steps: int = 1_000_000, repeats: int = 7) -> float:
    out = tools.run([str(exe), impl, str(steps), "time", str(repeats)], what="timing").stdout
    return float(out)


def closed_loop_rates(work: Path) -> dict[str, float]:
    """Steps per second of the three ways to fly the paper scenario, on one core."""
    cfg = laws.load_config()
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
    for name, law_cfg in (("batch C loop", paper_law(cfg)),
                          ("batch C loop, default guards", cfg)):
        runner = batch.BatchRunner(batch.sources(law_cfg), work / "batch")
        times = []
        for _ in range(5):
            start = time.perf_counter()
            runner.run(steps, 10000, v, d, sc.reference(0.0), np.array([50.0, 1.5, 1.5, 1.5]))
            times.append(time.perf_counter() - start)
        rates[name] = n * (steps + 1) / float(np.median(times))
    return rates


def generate_compile_times(work: Path) -> dict[str, float]:
    out = {}
    for name in SHIPPED:
        start = time.perf_counter()
        cfg = laws.load_config(shipped_config_path(name))
        _, files = pipeline.generate(cfg)
        write_atomically(files, work / "gen" / name)
        compile_shared(work / "gen" / name, name, work / "gen" / f"{name}-build")
        out[name] = time.perf_counter() - start
    return out


def run(progress=lambda what: None) -> dict:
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


def table(r: dict) -> list[str]:
    i, ns, rates = r["instructions_per_step"], r["ns_per_step"], r["closed_loop_steps_per_s"]
    lines = [f"{'ASMC step (asmc.toml, guards off, gcc -O2)':<44} {'instructions':>12} "
             f"{'ns':>8}"]
    for impl, label in (("generated", "generated by asmcgen"),
                        ("casadi", "CasADi Function.generate (cse)"),
                        ("hand", "hand-written C")):
        lines.append(f"  {label:<42} {i[impl]:12.1f} {ns[impl]:8.2f}")
    lines.append(f"  (the three print the same checksum: {r['checksum']})")
    lines.append(f"  {'generated, with the default guards':<42} "
                 f"{i['generated, default guards']:12.1f}")
    lines.append(f"{'closed loop, paper scenario, one core':<44} {'steps/s':>12}")
    for k, v in rates.items():
        lines.append(f"  {k:<42} {v:12.4g}")
    lines.append(f"{'generate + compile':<44} {'s':>12}")
    for k, v in r["generate_compile_s"].items():
        lines.append(f"  {k:<42} {v:12.2f}")
    lines.append(f"{'target':<44} {'measured':>12} {'target':>8}")
    for k, v in r["ratios"].items():
        t = TARGETS[k]
        ok = v <= t if "instructions" in k else v >= t
        cmp = "<=" if "instructions" in k else ">="
        lines.append(f"  {k:<42} {v:12.4g} {cmp}{t:<7g} {'met' if ok else 'NOT MET'}")
    return lines
