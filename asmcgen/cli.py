"""`asmcgen ...`: the command line. It only wires the stages together and prints."""

from __future__ import annotations

import argparse
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from . import __version__, atomic, laws, pipeline, sil
from .atomic import check_file_target, check_folder_target, write_file
from .codegen.render import (
    check_generated_folder,
    check_replaceable,
    stale_diff,
    write_atomically,
)
from .config import shipped_config_path
from .errors import UserError
from .plants import PLANTS
from .sim import DIVERGENCE, SCENARIOS, make_plant, scenario_of, simulate
from .targets import DEFAULT_TARGET, TARGETS

AXES = ("z", "phi", "theta", "psi")


def _progress(label: str):
    if not sys.stderr.isatty():
        return None

    def show(frac: float) -> None:
        end = "\n" if frac >= 1 else ""
        print(f"\r{label}: {100 * frac:5.1f} %", end=end, file=sys.stderr, flush=True)

    return show


def cmd_generate(args) -> int:
    cfg = laws.load_config(args.config)
    target = Path(args.output) / cfg.name
    if not args.check:
        check_folder_target(target)
    _, files = pipeline.generate(cfg, target=args.target)
    if args.check:
        diff = stale_diff(files, target)
        if diff:
            sys.stdout.write(diff)
            print(f"{target}: stale; run `asmcgen generate` to refresh it", file=sys.stderr)
            return 1
        print(f"{target}: up to date ({len(files)} files)")
        return 0
    check_generated_folder(target, files)
    write_atomically(files, target, replace_foreign=True)
    for name in files:
        print(target / name)
    return 0


def _with_controller(cfg, fn):
    with tempfile.TemporaryDirectory(prefix="asmcgen-") as work:
        program, controller = pipeline.c_controller(cfg, Path(work))
        return fn(program, controller)


def cmd_sil(args) -> int:
    cfg = laws.load_config(args.config)
    scenario = scenario_of(cfg, args.scenario)

    def run(program, controller):
        report = sil.run(
            cfg,
            program,
            controller,
            make_plant(cfg, scenario, args.plant),
            scenario,
            args.samples,
            args.seed,
            _progress("closed loop"),
        )
        for line in report.lines():
            print(line)
        return 0 if report.passed else 1

    return _with_controller(cfg, run)


def cmd_simulate(args) -> int:
    # matplotlib is slow to import; only this command needs it
    from .plots import paper_figures, projection_bounds

    cfg = laws.load_config(args.config)
    scenario = scenario_of(cfg, args.scenario)
    out = Path(args.output) if args.output else Path("out") / f"{cfg.name}-{scenario.name}"
    check_folder_target(out, "-o")

    def run(program, controller):
        plant = make_plant(cfg, scenario, args.plant)
        tr = simulate(
            controller,
            plant,
            scenario,
            cfg.sample_time,
            program.state_names(),
            _progress(f"simulating {scenario.name}"),
            stop_beyond=DIVERGENCE,
        )
        files = {}
        with tempfile.TemporaryDirectory(prefix="asmcgen-plots-") as tmp:
            csv_path = Path(tmp) / f"{scenario.name}.csv"
            tr.write_csv(csv_path)
            paths = [csv_path] + paper_figures(
                tr,
                Path(tmp),
                f"{cfg.name} ({cfg.law}, C)",
                cfg.vehicle if cfg.law == "asmc" else None,
                estimate_bounds=projection_bounds(cfg.params.as_dict())
                if cfg.law == "asmc"
                else None,
                limits=(cfg.guards.u_min, cfg.guards.u_max),
                bounds=scenario.bounds,
                window=scenario.window,
            )
            files = {p.name: p.read_bytes() for p in paths}
        write_atomically(files, out)
        w = scenario.window
        print(
            f"{scenario.name}: {tr.t[-1]:g} s at Ts = {cfg.sample_time} s on the {plant.name} "
            f"plant, generated C controller '{cfg.name}'"
        )
        if tr.stopped is None:
            err = tr.max_tracking_error(scenario.window)
            for axis, e, b in zip(AXES, err, scenario.bounds):
                print(f"  max |e_{axis}| for t in [{w[0]:g}, {w[1]:g}] s: {e:.3e}  (bound {b:g})")
        print(f"  max |U| = {', '.join(f'{v:.4g}' for v in np.abs(tr.u).max(axis=0))} N")
        for name in files:
            print(out / name)
        if tr.stopped is not None:
            print(
                f"simulate: the flight diverged in {tr.stopped.channel} "
                f"({tr.stopped.describe()}); stopped there, the data and figures end at "
                f"t = {tr.t[-1]:g} s",
                file=sys.stderr,
            )
            return 1
        # The scenario's bounds are what the paper claims for ASMC; a baseline's are reported.
        missed = [a for a, e, b in zip(AXES, err, scenario.bounds) if not e <= b]
        if cfg.law == "asmc" and missed:
            print(
                f"simulate: the flight leaves the scenario's bounds in {', '.join(missed)} "
                f"for t in [{w[0]:g}, {w[1]:g}] s",
                file=sys.stderr,
            )
            return 1
        return 0

    return _with_controller(cfg, run)


def cmd_tune(args) -> int:
    import tomllib

    from . import config, tune

    out = Path(args.output)
    check_file_target(out, "-o", not_same_as=Path(args.input))
    text = tune.tune_file(args.input)
    # The tuned file must load and pass every design check before it is written.
    # a refusal names IN: its values are what the tuned file holds
    cfg = config.parse(tomllib.loads(text), str(args.input), laws.sections())
    warnings: list[str] = []
    pipeline.generate(cfg, warn=warnings.append)
    write_file(out, text)
    for w in warnings:
        print(f"asmcgen: warning: {w}", file=sys.stderr)
    p = cfg.params.as_dict()
    print(
        f"{out}: ASMC of {cfg.name} at Ts = {cfg.sample_time:g} s, rotors "
        f"[{cfg.vehicle.thrust_min:g}, {cfg.vehicle.thrust_max:g}] N"
    )
    for key in ("c", "k", "gamma", "lambda"):
        print(f"  {key} = {', '.join(f'{x:.4g}' for x in p[key])}")
    return 0


def cmd_paper(args) -> int:
    from . import study

    base = laws.load_config(args.config)
    scenario = SCENARIOS["paper"]
    out = Path(args.output)
    check_folder_target(out, "-o")
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="asmcgen-paper-") as work:
        print(
            f"sweeping every law's front{' (quick)' if args.quick else ''}, matching the "
            f"baselines to ASMC and flying {len(study.RUNS)} runs of {scenario.duration:g} s",
            file=sys.stderr,
            flush=True,
        )
        st = study.fly(
            base,
            scenario,
            args.plant,
            args.seed,
            Path(work),
            lambda line: print(line, file=sys.stderr, flush=True),
            quick=args.quick,
        )
        results = Path(work) / "results"
        results.mkdir()
        metrics = study.write_outputs(st, scenario, args.plant, args.seed, results)
        write_atomically({p.name: p.read_bytes() for p in sorted(results.iterdir())}, out)
    for tuning in study.TUNINGS:
        for claim in study.claims(metrics, scenario.window, tuning):
            print(f"{claim.verdict:>16}: {claim.text}")
    print(
        f"{out}/report.md, {len(st.runs) + 2} CSV files and {len(study.FIGURES)} figures in "
        f"{time.perf_counter() - start:.1f} s"
    )
    return 0


def _drone_config(path):
    """The configuration of the drone commands: the file given, or the shipped ardrone2.toml."""
    return laws.load_config(path if path else shipped_config_path("ardrone2"))


INSTRUCTIONS_TARGET = 300  # per ASMC step on the drone


def _check_rate(cfg, target: str, rate: float | None, any_rate: bool) -> None:
    """A controller stepped at another rate than the sensors' would integrate its adaptation
    with the wrong Ts: refused unless --any-rate."""
    if rate and not any_rate and abs(cfg.sample_time * rate - 1) > 1e-9:
        raise UserError(
            f"{cfg.source}: sample_time: {cfg.sample_time:g} s ({1 / cfg.sample_time:g}"
            f" Hz) does not match the {rate:g} Hz of the {target}'s sensors; "
            f"set sample_time = {1 / rate:g}, or pass --any-rate to fly it anyway"
        )


def cmd_build(args) -> int:
    from . import firmware

    cfg = _drone_config(args.config)
    target = firmware.TARGETS[args.target]
    _check_rate(cfg, args.target, target.sensor_rate, args.any_rate)
    out = Path(args.output) / args.target
    check_folder_target(out)
    firmware.require(target, run=bool(target.emulator))  # before anything is written
    b = firmware.build(cfg, args.target, out)
    print(
        f"{b.binary}: firmware of controller '{cfg.name}' ({cfg.law}, {cfg.precision}, "
        f"Ts = {cfg.sample_time} s) for {b.target.doc}"
    )
    print(f"  .text of the controller ({cfg.name}.o): {b.controller_text()} bytes")
    print(f"  .text of the firmware:                {b.firmware_text()} bytes")
    print(f"  stack of {cfg.name}_step:               {b.step_stack()} bytes (-fstack-usage)")
    if b.target.emulator:
        n = b.instructions_per_step()
        verdict = "met" if n <= INSTRUCTIONS_TARGET else "NOT MET"
        print(
            f"  instructions per controller step:     {n:.0f} (libm included; "
            f"qemu-arm -singlestep, target <= {INSTRUCTIONS_TARGET}: {verdict})"
        )
    return 0


def cmd_pil(args) -> int:
    from . import firmware, pil

    cfg = _drone_config(args.config)
    scenario = scenario_of(cfg, args.scenario)
    target = firmware.TARGETS[args.target]
    firmware.require(target, run=True)
    with tempfile.TemporaryDirectory(prefix="asmcgen-pil-") as work:
        tb = firmware.build(cfg, args.target, Path(work) / args.target)
        hb = firmware.build(cfg, "host", Path(work) / "host")
        r = pil.run(
            tb,
            hb,
            make_plant(cfg, scenario, args.plant),
            scenario,
            cfg.sample_time,
            _progress("PIL"),
        )
    mark = {True: "ok", False: "FAIL"}
    print(
        f"PIL of {cfg.name} ({cfg.law}, {cfg.precision}, Ts = {cfg.sample_time} s): "
        f"{' '.join(tb.command('--hal', 'sim'))}"
    )
    print(
        f"  {r.ticks} ticks of scenario '{scenario.name}' on the {args.plant} plant, "
        f"flown by the {args.target} build; the host build got the same frames"
    )
    print(f"  ticks with bit-identical commands: {r.bit_identical_ticks} of {r.ticks}")
    for i, a in enumerate(r.agreement()):
        print(
            f"  max |U{i + 1} {args.target} - U{i + 1} host| / max |U{i + 1}|: {a:.3e} "
            f"(limit {pil.AGREEMENT_TOL:g})  {mark[bool(a <= pil.AGREEMENT_TOL)]}"
        )
    w = scenario.window
    for axis, e, b in zip(AXES, r.tracking_error, scenario.bounds):
        print(
            f"  max |e_{axis}| for t in [{w[0]:g}, {w[1]:g}] s: {e:.3e} (bound {b:g})  "
            f"{mark[bool(e <= b)]}"
        )
    print("PIL passed" if r.passed else "PIL FAILED")
    return 0 if r.passed else 1


def cmd_deploy(args) -> int:
    from . import deploy

    drone = deploy.Drone(args.host, args.ftp_port, args.telnet_port)
    deploy.deploy(drone, Path(args.binary))
    return 0


def cmd_montecarlo(args) -> int:
    from . import batch, montecarlo
    from .plots import MONTECARLO_FIGURES, montecarlo_figures

    cfg = laws.load_config(args.config)
    if not 0 <= args.spread < 1:
        raise UserError(f"--spread: expected a number in [0, 1), got {args.spread}")
    window = scenario_of(cfg, args.scenario).window
    if not (math.isfinite(args.duration) and window[0] < args.duration <= MAX_DURATION):
        raise UserError(
            f"--duration: expected seconds above {window[0]:g} (success is judged "
            f"over t >= {window[0]:g} s) and at most {MAX_DURATION:g}, got "
            f"{args.duration:g}"
        )
    if args.scheduler is not None:
        _check_scheduler(args.scheduler)
    out = Path(args.out)
    if out.suffix != ".npz":
        raise UserError(
            f"--out {out}: expected a file name ending in .npz (the figures go to "
            f"the folder of the same name without it)"
        )
    check_file_target(out, "--out")
    figures = Path(args.plots) if args.plots else out.with_suffix("")
    if os.path.abspath(figures) == os.path.abspath(out):
        raise UserError(f"--plots {figures}: the same path as --out; choose another folder")
    check_folder_target(figures, "--plots")
    if Path(os.path.abspath(figures)) in Path(os.path.abspath(out)).parents:
        # the figures replace their folder whole: the results file would go with it
        raise UserError(
            f"--out {out}: inside the figures folder {figures}, which each run replaces whole; "
            f"put the results beside it"
        )
    check_replaceable(figures, MONTECARLO_FIGURES)  # before the campaign, not after
    noise: tuple[float, ...] = ()
    if args.noise:  # the measurement noise of the paper study (Fig. 7)
        from .laws.base import MEASUREMENT_FIELDS
        from .study import NOISE_SIGMA

        noise = tuple(NOISE_SIGMA[f] for f in MEASUREMENT_FIELDS)
    c = montecarlo.Campaign(
        args.runs,
        args.duration,
        args.seed,
        args.spread,
        substeps=args.substeps,
        noise=noise,
        simd=batch.resolve_simd(args.simd),
        perturbed=montecarlo.parse_perturb(args.perturb),
        scenario=args.scenario,
    )
    where = (
        f"the Dask cluster at {args.scheduler}"
        if args.scheduler
        else f"{args.workers} worker{'s' if args.workers > 1 else ''}"
    )
    print(
        f"Monte Carlo: {c.runs} runs of {cfg.name} ({cfg.law}, Ts = {cfg.sample_time} s) on "
        f"{where}",
        file=sys.stderr,
    )
    with tempfile.TemporaryDirectory(prefix="asmcgen-mc-") as tmp:
        r = montecarlo.run(cfg, c, args.workers, args.scheduler, _progress("runs"), Path(tmp))
        r.save(out)
        for line in montecarlo.summary(r):
            print(line)
        worst = montecarlo.worst_runs(cfg, r, Path(tmp))
        paths = montecarlo_figures(r.block("iae"), r.success(), r.diverged, worst, Path(tmp))
        write_atomically({p.name: p.read_bytes() for p in paths}, figures)
    print(out)
    for p in paths:
        print(figures / p.name)
    return 0


def cmd_bench(args) -> int:
    import json

    from . import benchmarks

    if args.json:
        same = Path(args.config) if args.config else None
        check_file_target(Path(args.json), "--json", not_same_as=same)
    cfg = laws.load_config(args.config) if args.config else None
    r = benchmarks.run(lambda what: print(f"bench: {what}", file=sys.stderr, flush=True), cfg)
    for line in benchmarks.table(r):
        print(line)
    if args.json:
        write_file(Path(args.json), json.dumps(r, indent=2, sort_keys=True) + "\n")
        print(args.json)
    return 0


def cmd_fuzz(args) -> int:
    from . import fuzzing

    cfg = laws.load_config(args.config) if args.config else None
    with tempfile.TemporaryDirectory(prefix="asmcgen-fuzz-") as work:
        outcomes = fuzzing.run(
            args.iterations,
            args.seed,
            Path(work),
            lambda what: print(f"fuzz: {what}", file=sys.stderr, flush=True),
            cfg,
        )
    for o in outcomes:
        print(f"{'ok' if o.passed else 'FAIL':<5} {o.what}: {o.iterations} inputs; {o.detail}")
    ok = all(o.passed for o in outcomes)
    print("fuzzing passed" if ok else "fuzzing FAILED")
    return 0 if ok else 1


def cmd_vdrone(args) -> int:
    from .vdrone import report

    out = Path(f"out/vdrone-{args.scenario}" if args.output is None else args.output)
    report.check_output(out)
    check_folder_target(out, "-o")
    cfg = _drone_config(args.config)
    # the virtual drone's navigation board sends at the real one's rate, whatever the build
    _check_rate(cfg, "ardrone2", TARGETS["ardrone2"].sensor_rate, args.any_rate)
    try:
        lines = report.run(cfg, args.target, args.scenario, out)
    except report.FlightFailed as exc:
        print(f"asmcgen vdrone: {exc}; nothing written", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("asmcgen vdrone: interrupted; nothing written", file=sys.stderr)
        return 130
    for line in lines:
        print(line)
    return 0


SCENARIO_HELP = (
    "paper (section 4.1), or the name of one of the configuration's [scenario] tables; "
    "default: the configuration's (the first of [[scenario]]) if it has one, else paper"
)


def _parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="asmcgen",
        description=(
            "Compile the adaptive sliding mode control of Huang et al. (2021), and its LQR and "
            "ADRC baselines, into fixed-step C, and check it against its Python reference."
        ),
    )
    p.add_argument("--version", action="version", version=f"asmcgen {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    cfg_help = "configuration file (TOML); default: the paper's Tables 1-2"

    g = sub.add_parser("generate", help="write the C code of a configuration")
    g.add_argument("config", nargs="?", type=_path, help=cfg_help)
    g.add_argument(
        "-o",
        "--output",
        type=_path,
        default="generated",
        help="parent folder; files go to OUTPUT/<name>/ (default: generated)",
    )
    g.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit 1 with a diff if OUTPUT/<name>/ is stale",
    )
    g.add_argument(
        "--target",
        choices=sorted(TARGETS),
        default=DEFAULT_TARGET,
        help="the files of this target beside the controller's, e.g. its CMake toolchain file "
        f"(default: {DEFAULT_TARGET})",
    )
    g.set_defaults(func=cmd_generate)

    s = sub.add_parser("sil", help="software-in-the-loop: generated C against the reference")
    s.add_argument("config", nargs="?", type=_path, help=cfg_help)
    s.add_argument(
        "--samples",
        type=_count(10**7),
        default=10_000,
        help="random samples of the per-step check (default 10000)",
    )
    s.add_argument("--seed", type=_seed, default=1, help="seed of the random samples")
    s.add_argument("--scenario", default=None, help=SCENARIO_HELP)
    _plant_argument(s)
    s.set_defaults(func=cmd_sil)

    m = sub.add_parser("simulate", help="fly a scenario with the generated C; CSV and plots")
    m.add_argument("config", nargs="?", type=_path, help=cfg_help)
    m.add_argument("--scenario", default=None, help=SCENARIO_HELP)
    _plant_argument(m)
    m.add_argument(
        "-o", "--output", type=_path, help="output folder (default: out/<name>-<scenario>)"
    )
    m.set_defaults(func=cmd_simulate)

    tu = sub.add_parser(
        "tune",
        help="every ASMC gain, bound and limit from [vehicle], its "
        "rotors (thrust_max) and the step, each with its derivation",
    )
    tu.add_argument(
        "input",
        type=_path,
        help="configuration with [vehicle] (thrust_max required), "
        "name, sample_time; [asmc] and [tuning] optional",
    )
    tu.add_argument(
        "-o", "--output", type=_path, required=True, help="the tuned configuration to write"
    )
    tu.set_defaults(func=cmd_tune)

    r = sub.add_parser(
        "paper",
        help="section 4.1 with ASMC, LQR and ADRC as generated C: figures, CSVs and report.md",
    )
    r.add_argument(
        "config",
        nargs="?",
        type=_path,
        help=cfg_help + "; its vehicle, step and ASMC gains "
        "serve all three laws, the baselines' gains coming from their fronts",
    )
    _plant_argument(r)
    r.add_argument("--seed", type=_seed, default=1, help="seed of the measurement noise")
    r.add_argument(
        "--quick", action="store_true", help="a few points per front instead of the full sweep"
    )
    r.add_argument(
        "-o", "--output", type=_path, default="out/paper", help="output folder (default: out/paper)"
    )
    r.set_defaults(func=cmd_paper)

    mc = sub.add_parser(
        "montecarlo",
        help="the configuration's scenario flown by many perturbed vehicles, in C, on all cores",
    )
    mc.add_argument("config", nargs="?", type=_path, help=cfg_help)
    mc.add_argument("--runs", type=_count(10**7), default=1000)
    mc.add_argument("--scenario", default=None, help=SCENARIO_HELP)
    mc.add_argument("--duration", type=float, default=20.0, help="s per run (default 20)")
    mc.add_argument("--seed", type=_seed, default=1)
    mc.add_argument(
        "--spread",
        type=float,
        default=0.5,
        help="relative spread of each perturbed parameter (default 0.5: +-50 %%)",
    )
    mc.add_argument(
        "--perturb",
        default="all",
        help="which Table 1 parameters each run draws within --spread: a comma-separated "
        "subset of m,L,Jx,Jy,Jz,kx,ky,kz,f, or 'all' (default), or 'mass-inertia' (m,Jx,Jy,Jz)",
    )
    mc.add_argument(
        "--substeps",
        type=_count(1000),
        default=1,
        help="RK4 steps of the plant per controller sample (default 1)",
    )
    mc.add_argument(
        "--simd",
        default="auto",
        help="the batch loop's instruction set: auto (the widest this machine has), "
        "off (scalar, portable), sse2, avx2, avx512 (default auto)",
    )
    mc.add_argument(
        "--noise",
        action="store_true",
        help="the controller reads the measurement noise of `asmcgen paper` (Fig. 7)",
    )
    mc.add_argument(
        "--out", type=_path, default="results.npz", help="results file (default results.npz)"
    )
    mc.add_argument(
        "--plots", type=_path, help="folder of the figures (default: --out without .npz)"
    )
    mc.add_argument(
        "--workers",
        type=_count(1024),
        default=os.cpu_count() or 1,
        help="local worker processes (default: one per core)",
    )
    mc.add_argument("--scheduler", help="address of a Dask scheduler to run on instead")
    mc.set_defaults(func=cmd_montecarlo)

    be = sub.add_parser(
        "bench",
        help="instructions and time per step of the generated code "
        "against CasADi's and hand-written C; closed-loop rates",
    )
    be.add_argument(
        "config",
        nargs="?",
        type=_path,
        help="configuration file (TOML) to measure as "
        "configured; default: the shipped asmc.toml against CasADi's and "
        "hand-written C, with the targets",
    )
    be.add_argument("--json", type=_path, help="also write the figures to this JSON file")
    be.set_defaults(func=cmd_bench)

    fz = sub.add_parser(
        "fuzz",
        help="every law's step and the firmware's parsers under "
        "AddressSanitizer and UBSan on hostile inputs",
    )
    fz.add_argument(
        "config",
        nargs="?",
        type=_path,
        help="configuration file (TOML) whose step to fuzz; "
        "default: every law in both precisions, ardrone2.toml and the firmware",
    )
    fz.add_argument("--iterations", type=_count(10**9), default=100_000)
    fz.add_argument("--seed", type=_seed, default=1)
    fz.set_defaults(func=cmd_fuzz)

    drone_help = "configuration file (TOML); default: the shipped ardrone2.toml"
    b = sub.add_parser("build", help="the firmware of a configuration for a target")
    b.add_argument("config", nargs="?", type=_path, help=drone_help)
    b.add_argument("--target", choices=sorted(TARGETS), default=DEFAULT_TARGET)
    b.add_argument(
        "-o",
        "--output",
        type=_path,
        default="build",
        help="parent folder; the firmware goes to OUTPUT/<target>/ (default: build)",
    )
    b.add_argument(
        "--any-rate",
        action="store_true",
        help="build even when sample_time does not match the target's sensor rate",
    )
    b.set_defaults(func=cmd_build)

    q = sub.add_parser(
        "pil",
        help="processor-in-the-loop: the ARM firmware under qemu-arm flies "
        "the plant, the host build shadows it",
    )
    q.add_argument("config", nargs="?", type=_path, help=drone_help)
    q.add_argument(
        "--target",
        choices=[t for t in sorted(TARGETS) if TARGETS[t].emulator],
        default=DEFAULT_TARGET,
    )
    q.add_argument("--scenario", default=None, help=SCENARIO_HELP)
    _plant_argument(q)
    q.set_defaults(func=cmd_pil)

    v = sub.add_parser(
        "vdrone",
        help="fly the firmware, unchanged, on the virtual AR.Drone 2.0: "
        "its boards on pseudo-terminals, a virtual clock",
    )
    v.add_argument("config", nargs="?", type=_path, help=drone_help)
    # ardrone2-armel is not offered: the virtual drone flies the hard-float build's test link
    v.add_argument(
        "--target",
        choices=("host", "ardrone2"),
        default="host",
        help="host: the host build of the firmware's sources (the file `asmcgen build "
        "--target host` writes); ardrone2: the ARM objects linked a second time "
        "with the GPIO shim, under qemu-arm (a test link, not the file you flash)",
    )
    v.add_argument("--scenario", choices=("bench", "hover", "motor-test"), default="hover")
    v.add_argument(
        "--any-rate",
        action="store_true",
        help="fly even when sample_time does not match the navigation board's rate",
    )
    v.add_argument(
        "-o", "--output", type=_path, help="output folder (default: out/vdrone-<scenario>)"
    )
    v.set_defaults(func=cmd_vdrone)

    d = sub.add_parser("deploy", help="FTP the firmware to the drone and start it over telnet")
    d.add_argument(
        "--host", type=_host, default="192.168.1.1", help="the drone (default 192.168.1.1)"
    )
    d.add_argument("--ftp-port", type=_port, default=21)
    d.add_argument("--telnet-port", type=_port, default=23)
    d.add_argument(
        "--binary",
        type=_path,
        default="build/ardrone2/asmc-firmware",
        help="the firmware (default: build/ardrone2/asmc-firmware)",
    )
    d.set_defaults(func=cmd_deploy)
    return p


def _plant_argument(p: argparse.ArgumentParser) -> None:
    """--plant, one of the registered plants."""
    p.add_argument(
        "--plant",
        choices=PLANTS.names(),
        default="paper",
        help="; ".join(f"{m.name}: {m.doc}" for m in PLANTS.values()),
    )


# A campaign longer than this is a typo (10^8 steps per run at 1 kHz).
MAX_DURATION = 1e5


_SCHEDULER = re.compile(
    r"((tcp|tls|ucx|ws|wss)://)?(\[[0-9a-fA-F:]+\]|[A-Za-z0-9_.-]+):"
    r"(\d{1,5})/?\Z|inproc://\S+\Z"
)


def _check_scheduler(address: str) -> None:
    m = _SCHEDULER.match(address)
    if m is None or (m.group(4) and not 1 <= int(m.group(4)) <= 65535):
        raise UserError(
            f"--scheduler {address!r}: expected the address of a Dask scheduler, "
            f"HOST:PORT or tcp://HOST:PORT"
        )


def _path(text: str) -> str:
    """A path argument: an empty one would name the working folder (or nothing) by accident."""
    if not text:
        raise argparse.ArgumentTypeError("expected a path, got an empty string")
    return text


def _host(text: str) -> str:
    if not text.strip() or any(c.isspace() or ord(c) < 32 for c in text):
        raise argparse.ArgumentTypeError(f"expected a host name or address, got {text!r}")
    return text


def _seed(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}") from None
    if not 0 <= n < 2**63:
        raise argparse.ArgumentTypeError(
            f"expected a non-negative integer below 2^63, got {text!r}"
        )
    return n


def _port(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a port number, got {text!r}") from None
    if not 1 <= n <= 65535:
        raise argparse.ArgumentTypeError(f"expected a port number in 1-65535, got {text!r}")
    return n


def _count(most: int):
    """A positive integer of at most `most`: beyond, a typo that would exhaust the memory or
    run for days (10^7 samples or runs, 1000 RK4 substeps, 1024 workers, 10^9 iterations)."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
        if not 1 <= n <= most:
            raise argparse.ArgumentTypeError(
                f"expected a positive integer of at most {most:_}, got {text!r}"
            )
        return n

    parse.__name__ = "count"  # what argparse names in "invalid count value"
    return parse


class _Parser(argparse.ArgumentParser):
    """argparse with its refusals on one line, like every other error of asmcgen, and no
    abbreviated options: `--sample 10` is refused rather than read as `--samples`."""

    def __init__(self, *args, **kwargs):
        kwargs["allow_abbrev"] = False
        super().__init__(*args, **kwargs)

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see `{self.prog} --help`)\n")


REPORT = (
    "asmcgen: internal error: this is a bug of asmcgen, not of your input; please report "
    "it with the command line and the traceback above"
)


def main(argv: list[str] | None = None) -> int:
    """Run one command. The boundary of every error: what a user or the machine can cause (a
    `UserError`, an `OSError`, a missing or failing tool) is one line and status 2; anything
    else is a bug, shown with its traceback, and status 1."""
    try:
        args = _parser().parse_args(argv)
    except KeyboardInterrupt:
        print("asmcgen: interrupted", file=sys.stderr)
        return 130
    atomic.clear_interrupt()
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, atomic.on_sigint)  # an interrupt a library swallows counts
    try:
        status = args.func(args)
        sys.stdout.flush()
        if atomic.interrupted():  # swallowed on the way, after the last write
            raise KeyboardInterrupt
        return status
    except UserError as exc:
        return _refuse(str(exc))
    except OSError as exc:
        if isinstance(exc, BrokenPipeError):
            return _reader_gone()
        where = f"{exc.filename}: " if exc.filename is not None else ""
        return _refuse(f"{where}{exc.strerror or exc}")
    except KeyboardInterrupt:
        print("asmcgen: interrupted", file=sys.stderr)
        return 130
    except Exception:
        import traceback

        traceback.print_exc()
        print(REPORT, file=sys.stderr)
        return 1
    finally:
        atomic.clear_interrupt()


def _refuse(message: str) -> int:
    print(f"asmcgen: error: {' '.join(message.split())}", file=sys.stderr)
    return 2


def _reader_gone() -> int:
    """The reader of our output left (`asmcgen ... | head`): stop quietly, as `cat` does. The
    standard output is pointed at /dev/null so that the interpreter's final flush is silent."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())
    return 141  # 128 + SIGPIPE, what the shell reports for a tool stopped this way


if __name__ == "__main__":
    sys.exit(main())
