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

import math
import os
import re
import shutil
import tempfile
import time
from dataclasses import replace
from importlib import resources
from pathlib import Path

import casadi as ca
import numpy as np

from .. import batch, laws, montecarlo, pipeline, tools
from ..build import compile_shared, host_command
from ..codegen.render import write_atomically
from ..config import Config, Guards, shipped_config_path
from ..errors import ToolError, UserError
from ..laws.base import ReferenceController
from ..sim import SCENARIOS, make_plant, simulate

SHIPPED = pipeline.shipped_configs()
IMPLEMENTATIONS = ("generated", "casadi", "hand")
IMPLEMENTATIONS_C = ("generated", "hand", "casadi")  # harness.c's IMPL 0, 1, 2
TARGETS = {
    "generated/hand instructions": 1.05,
    "generated/casadi instructions": 0.7,
    "batch steps/s (one core)": 5e6,
    "batch / Python reference": 300.0,
    "batch scalar lanes/scalar loop instructions": 1.0,
    "batch AVX2/scalar loop instructions": 0.25,
    "batch widest/scalar loop vehicle-steps/s": 3.0,
}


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
    flags = [
        f"-I{src}",
        f"-DCONTROLLER={cfg.name}_",
        f'-DCONTROLLER_HEADER="{cfg.name}.h"',
        f"-DNSTATE={program.state_size()}",
    ]
    if cfg.precision == "float":
        flags.append("-DREAL_IS_FLOAT")
    for k, impl in enumerate(IMPLEMENTATIONS_C):
        if impl == "hand" and not hand:
            continue
        sources = [_here() / "harness.c", src / f"{cfg.name}.c", work / "law.c"]
        extra = [f"-DIMPL={k}"]
        if impl == "hand":
            sources.append(_here() / "asmc_hand.c")
            extra.append("-DWITH_HAND")
        cmd = host_command(
            [str(s) for s in sources], f"{exe}-{impl}", warnings=False, flags=(*flags, *extra)
        )
        tools.run(cmd, what="building the benchmark harness")
    return exe


def instructions(exe: Path, impl: str, steps: int = 2000) -> float:
    """Instructions per step: callgrind's total for `steps` steps minus that for none."""
    totals = []
    for n in (steps, 0):
        proc = tools.run(
            [
                "valgrind",
                "--tool=callgrind",
                "--callgrind-out-file=/dev/null",
                f"{exe}-{impl}",
                str(n),
            ],
            what="callgrind",
        )
        m = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
        if m is None:
            raise ToolError(
                f"valgrind (callgrind) printed no instruction count: "
                f"{' '.join(proc.stderr.split())[-300:]}"
            )
        totals.append(int(m.group(1)))
    return (totals[0] - totals[1]) / steps


def checksum(exe: Path, impl: str, steps: int = 20000) -> str:
    return tools.run([f"{exe}-{impl}", str(steps)], what="checksum").stdout.strip()


def ns_per_step(exe: Path, impl: str, steps: int = 1_000_000, repeats: int = 7) -> float:
    """The fastest of `repeats` runs of `steps` steps, on one core."""
    core = _one_core()
    out = tools.run(
        [f"{exe}-{impl}", str(steps), "time", str(repeats)], core=core, what="timing"
    ).stdout
    try:
        return float(out)
    except ValueError:
        raise ToolError(f"{exe.name}-{impl} (timing) printed no time: {out[-200:]!r}") from None


def closed_loop_rates(work: Path, user: Config | None = None) -> dict[str, float]:
    """Steps per second of CPU time of the Python reference loop and of the generated C called
    per step through cffi, flying the paper scenario: the shipped asmc.toml, or the user's
    configuration."""
    cfg = user or laws.load_config()
    sc = SCENARIOS["paper"]
    plant = make_plant(cfg, sc)
    program, controller = pipeline.c_controller(cfg, work / "cffi")
    short = type(sc)(sc.name, 2.0, sc.reference, sc.disturbance, sc.window, sc.bounds)
    rates = {}
    for name, ctrl in (
        ("Python reference", ReferenceController(program)),
        ("per-step cffi", controller),
    ):
        start = time.thread_time()  # CPU time, as for the batch loops
        simulate(ctrl, plant, short, cfg.sample_time, program.state_names())
        rates[name] = (int(short.duration / cfg.sample_time) + 1) / (time.thread_time() - start)
    return rates


def _one_core() -> int:
    return min(os.sched_getaffinity(0))


def batch_loops() -> tuple[str, ...]:
    """The batch loops measured: the one-vehicle-at-a-time loop ("scalar loop"), the scalar
    lanes ("off", the portable path) and every vector width this machine runs."""
    have = batch.cpu_flags() if batch.machine_isa() != "off" else set()
    return ("scalar loop", "off") + tuple(
        i for i in ("sse2", "avx2", "avx512") if batch.ISAS[i][2] in have
    )


def _campaign_data(cfg, n: int, steps: int):
    vehicles, dist = montecarlo.sample(cfg, montecarlo.Campaign(n, steps * cfg.sample_time, seed=1))
    return vehicles, dist, SCENARIOS["paper"].reference, np.array(montecarlo.DIVERGENCE)


def batch_runners(cfg, work: Path) -> dict[str, tuple[batch.BatchRunner, str | None]]:
    """loop -> (its runner, the `loop` argument of BatchRunner.run)."""
    out = {}
    for loop in batch_loops():
        isa = "off" if loop == "scalar loop" else loop
        runner = batch.BatchRunner(batch.sources(cfg, "paper", 1, isa), work)
        out[loop] = (runner, "batch" if loop == "scalar loop" else None)
    return out


def batch_rates(cfg, work: Path, n: int = 96, steps: int = 5000, repeats: int = 5) -> dict:
    """Vehicle-steps per second of each batch loop on the same n sampled Monte Carlo runs, this
    process pinned to one core, each the fastest of `repeats` runs taken in turn (so that load
    from elsewhere falls on every loop alike): per second of the thread's CPU time (what a core
    delivers, whatever else shares it) and, also recorded, per wall-clock second; and each
    loop's largest relative difference from the scalar loop's results."""
    vehicles, dist, ref, bounds = _campaign_data(cfg, n, steps)
    runners = batch_runners(cfg, work)
    best = {k: math.inf for k in runners}
    wall = {k: math.inf for k in runners}
    outs = {}
    old = os.sched_getaffinity(0)
    os.sched_setaffinity(0, {_one_core()})
    try:
        for _ in range(repeats):
            for k, (runner, loop) in runners.items():
                start, cpu = time.perf_counter(), time.thread_time()
                outs[k] = runner.run(steps, steps // 2, vehicles, dist, ref, bounds, loop=loop)
                best[k] = min(best[k], time.thread_time() - cpu)
                wall[k] = min(wall[k], time.perf_counter() - start)
    finally:
        os.sched_setaffinity(0, old)
    scalar = outs["scalar loop"]
    vehicle_steps = float((scalar[:, 17] + 1).sum())
    ok = scalar[:, 16] == 0
    rel = {
        k: float((np.abs(o[ok] - scalar[ok]) / np.maximum(np.abs(scalar[ok]), 1e-300)).max())
        for k, o in outs.items()
    }
    same_fate = {k: bool(np.array_equal(o[:, 16:], scalar[:, 16:])) for k, o in outs.items()}
    return {
        "vehicle_steps_per_s": {k: vehicle_steps / t for k, t in best.items()},
        "vehicle_steps_per_wall_s": {k: vehicle_steps / t for k, t in wall.items()},
        "max_relative_difference": rel,
        "same_divergence": same_fate,
        "runs": n,
        "steps": steps,
        "repeats": repeats,
        "core": _one_core(),
    }


def build_batch_driver(work: Path) -> Path:
    exe = work / "batch-driver"
    cmd = host_command([str(_here() / "batch_driver.c")], str(exe), warnings=False) + ["-ldl"]
    tools.run(cmd, what="building the batch driver")
    return exe


def batch_instructions(cfg, work: Path, n: int = 16, steps: int = 400) -> dict[str, float]:
    """Instructions per vehicle-step (callgrind, libm and libmvec included) of the scalar loop,
    the scalar lanes and the AVX2 lanes; valgrind 3.19 stops at AVX-512 instructions, so that
    width is timed only."""
    vehicles, dist, ref, bounds = _campaign_data(cfg, n, steps)
    work.mkdir(parents=True, exist_ok=True)
    data = work / "batch-data.bin"
    np.concatenate(
        [
            [n, vehicles.shape[1], dist.shape[1]],
            vehicles.ravel(),
            dist.ravel(),
            batch.reference_parameters(ref),
            bounds,
        ]
    ).astype(float).tofile(data)
    exe = build_batch_driver(work)
    runners = batch_runners(cfg, work)
    out = {}
    for loop in [k for k in runners if k in ("scalar loop", "off", "avx2")]:
        runner, how = runners[loop]
        fn = f"{cfg.name}_{'batch' if how == 'batch' else 'lanes'}"
        totals = []
        for s in (steps, 0):
            proc = tools.run(
                [
                    "valgrind",
                    "--tool=callgrind",
                    "--callgrind-out-file=/dev/null",
                    str(exe),
                    str(runner.library),
                    fn,
                    str(data),
                    str(s),
                ],
                what=f"callgrind of the batch driver, {loop}",
            )
            m = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
            if m is None:
                raise ToolError(
                    f"valgrind (callgrind of the batch driver, {loop}) printed no instruction "
                    f"count: {' '.join(proc.stderr.split())[-300:]}"
                )
            totals.append(int(m.group(1)))
        out[loop] = (totals[0] - totals[1]) / (n * steps)
    return out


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
        raise UserError(
            "asmcgen bench needs valgrind (callgrind): apt-get install valgrind "
            "(the README's set-up does)"
        )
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
            build_harness(work / "guarded", guards=True), "generated"
        )
        progress("timing steps")
        ns = {i: ns_per_step(exe, i) for i in IMPLEMENTATIONS}
        progress("timing closed loops")
        rates = closed_loop_rates(work)
        cfg = laws.load_config()
        progress("counting the batch loops' instructions (callgrind)")
        batch_instr = batch_instructions(cfg, work / "batch")
        progress("timing the batch loops, pinned to one core")
        loops = batch_rates(cfg, work / "batch")
        rates.update({f"batch C loop: {k}": v for k, v in loops["vehicle_steps_per_s"].items()})
        progress("generating and compiling the shipped configurations")
        times = generate_compile_times(work)
    vs = loops["vehicle_steps_per_s"]
    widest = batch_loops()[-1]
    rates["batch C loop"] = vs[widest]
    ratios = {}
    if "avx2" in batch_instr:
        ratios["batch AVX2/scalar loop instructions"] = (
            batch_instr["avx2"] / batch_instr["scalar loop"]
        )
    return {
        "instructions_per_step": instr,
        "ns_per_step": ns,
        "checksum": sums["generated"],
        "closed_loop_steps_per_s": rates,
        "generate_compile_s": times,
        "batch_instructions_per_vehicle_step": batch_instr,
        "batch_loops": loops,
        "batch_widest": widest,
        "ratios": {
            "batch scalar lanes/scalar loop instructions": batch_instr["off"]
            / batch_instr["scalar loop"],
            **ratios,
            "batch widest/scalar loop vehicle-steps/s": vs[widest] / vs["scalar loop"],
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
        raise UserError(
            "asmcgen bench needs valgrind (callgrind): apt-get install valgrind "
            "(the README's set-up does)"
        )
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
        progress("timing the batch loops, pinned to one core")
        loops = batch_rates(cfg, work / "batch")
        rates.update({f"batch C loop: {k}": v for k, v in loops["vehicle_steps_per_s"].items()})
        widest = batch_loops()[-1]
        rates["batch C loop"] = loops["vehicle_steps_per_s"][widest]
        progress("generating and compiling")
        times = generate_compile_times(work, cfg)
    return {
        "config": cfg.name,
        "source": cfg.source,
        "instructions_per_step": instr,
        "ns_per_step": ns,
        "checksum": sums["generated"],
        "closed_loop_steps_per_s": rates,
        "generate_compile_s": times,
        "batch_instructions_per_vehicle_step": {},
        "batch_loops": loops,
        "batch_widest": widest,
        "ratios": {
            "generated/casadi instructions": instr["generated"] / instr["casadi"],
            "batch / Python reference": rates["batch C loop"] / rates["Python reference"],
        },
        "targets": {},
    }


def table(r: dict) -> list[str]:
    i, ns, rates = r["instructions_per_step"], r["ns_per_step"], r["closed_loop_steps_per_s"]
    what = (
        f"step of {r['config']} (as configured, gcc -O2)"
        if "config" in r
        else "ASMC step (asmc.toml, guards off, gcc -O2)"
    )
    lines = [f"{what:<44} {'instructions':>12} {'ns':>8}"]
    for impl, label in (
        ("generated", "generated by asmcgen"),
        ("casadi", "CasADi Function.generate (cse)"),
        ("hand", "hand-written C"),
    ):
        if impl in i:
            lines.append(f"  {label:<42} {i[impl]:12.1f} {ns[impl]:8.2f}")
    lines.append(
        f"  (the three print the same checksum: {r['checksum']})"
        if "hand" in i
        else f"  (checksum of the generated code: {r['checksum']})"
    )
    if "generated, default guards" in i:
        lines.append(
            f"  {'generated, with the default guards':<42} {i['generated, default guards']:12.1f}"
        )
    lines.append(f"{'closed loop, paper scenario, one core':<44} {'steps/s':>12}")
    for k, v in rates.items():
        lines.append(f"  {k:<42} {v:12.4g}")
    b = r["batch_loops"]
    of = r.get("config", "asmc.toml")
    lines.append(
        f"{f'batch loop, paper scenario ({of})':<44} {'vehicle-steps/s':>15} "
        f"{'ratio':>6} {'instr/step':>10} {'max rel diff':>12}"
    )
    scalar = b["vehicle_steps_per_s"]["scalar loop"]
    for k, v in b["vehicle_steps_per_s"].items():
        n = r["batch_instructions_per_vehicle_step"].get(k)
        label = {
            "scalar loop": "scalar loop (one vehicle at a time)",
            "off": "scalar lanes (--simd off, W = 1)",
        }.get(k) or f"{k} lanes (W = {batch.ISAS[k][0]})"
        lines.append(
            f"  {label:<42} {v:15.4g} {v / scalar:6.2f} "
            f"{(f'{n:10.1f}' if n else '   (timed)'):>10} "
            f"{b['max_relative_difference'][k]:12.3g}"
        )
    lines.append(
        f"  ({b['runs']} sampled runs x {b['steps']} steps, one process pinned to core "
        f"{b['core']}, fastest of {b['repeats']} runs taken in turn, per second of its "
        f"CPU time; max rel diff: largest relative difference of any figure from the "
        f"scalar loop's)"
    )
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
