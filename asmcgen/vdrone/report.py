"""`asmcgen vdrone`: build the firmware of each law on the drone's vehicle, fly a scenario on
the virtual drone, write the CSVs, figures and metrics table, and say what was flown."""

from __future__ import annotations

import tempfile
from pathlib import Path

from .. import firmware, laws
from ..atomic import check_folder_target
from ..codegen.render import check_replaceable, write_atomically
from . import scenarios
from .fly import fly, prepare

BENCH_LAWS = ("asmc", "lqr", "adrc")


def law_config(cfg, law: str):
    """The configuration's vehicle and step under `law` (its own section, or the law's defaults)."""
    return cfg if law == cfg.law else laws.with_law(cfg, law, name=f"{cfg.name}_{law}")


class FlightFailed(Exception):
    """The firmware exited early or with a non-zero status: one line, exit status 1."""


def check_output(out: Path) -> None:
    """Refuse, before flying, an output path that is not ours to replace: `.`, `..` or empty, a
    file or link in the way, a place that cannot be written, or a non-empty folder that no
    earlier asmcgen run wrote (it lacks `OUTPUT_MARKER`)."""
    check_folder_target(out, "-o")
    check_replaceable(out, ())


def _check_flight(f, label: str) -> None:
    rc = f.run.returncode
    last = (f.run.stderr.strip().splitlines() or ["(nothing on stderr)"])[-1]
    if rc not in (0, None):
        raise FlightFailed(f"{label}: the firmware exited with status {rc}: {last}")
    if not len(f.run.samples.get("t", ())):
        raise FlightFailed(
            f"{label}: the firmware stopped before the flight (exit status {rc}): {last}"
        )


def _metrics(metrics, f, label):
    _check_flight(f, label)
    try:
        return metrics(f)
    except ValueError:  # a flight cut short: no sample in the phase the metric reads
        raise FlightFailed(
            f"{label}: the firmware stopped before the flight's end (exit status "
            f"{f.run.returncode})"
        ) from None


MOTOR_TEST_S = 8.0  # the firmware's test: 4 motors x 1 s after the init, then exit


def _motor_test(f, cfg, work: Path, out: Path):
    """The props-off motor test (`--motor-test`) on the virtual drone: each board motor alone
    in turn, in the order 1, 2, 3, 4 (FlightFailed otherwise)."""
    import numpy as np

    run = fly(f, cfg, work, duration=MOTOR_TEST_S, args=("--motor-test",), log=False)
    if run.returncode not in (0, None):
        last = (run.stderr.strip().splitlines() or ["(nothing on stderr)"])[-1]
        raise FlightFailed(f"motor-test: the firmware exited with status {run.returncode}: {last}")
    t, pwm = run.pwm()
    with open(out / "motor-test.csv", "w") as fh:
        fh.write("t,pwm1,pwm2,pwm3,pwm4\n")
        for ti, row in zip(t, pwm):
            fh.write(f"{ti:.4f}," + ",".join(f"{int(v)}" for v in row) + "\n")
    on = pwm > 0
    spinning = [int(np.flatnonzero(r)[0]) + 1 for r in on if r.any()]
    order = [m for i, m in enumerate(spinning) if i == 0 or spinning[i - 1] != m]
    if order != [1, 2, 3, 4] or (on.sum(axis=1) > 1).any():
        raise FlightFailed(
            f"motor-test: the board motors turned in the order {order}"
            + (", two at once" if (on.sum(axis=1) > 1).any() else "")
            + "; expected 1, 2, 3, 4, one at a time"
        )
    return [
        (
            f"board motor {m + 1}",
            {
                "turn in the order": float(order.index(m + 1) + 1),
                "ticks on": float(on[:, m].sum()),
                "max PWM": float(pwm[:, m].max()),
            },
        )
        for m in range(4)
    ]


def run(cfg, target: str, scenario: str, out: Path, build=None, relink=None) -> list[str]:
    """`build(cfg, target, folder) -> FirmwareBuild` (default `asmcgen.firmware.build`)."""
    build = build or firmware.build
    out = Path(out)
    check_output(out)
    firmware.require(firmware.TARGETS[target], run=True)
    lines = []
    with tempfile.TemporaryDirectory(prefix="asmcgen-vdrone-") as tmp:
        work = Path(tmp)
        final, out = out, work / "out"  # written here, moved into place at the end
        out.mkdir()

        def flyable(c):
            b = build(c, target, work / c.name / target)
            f = prepare(b, work / c.name, relink=relink)
            lines.append(
                f"{c.name} ({c.law}): flew {f.binary} (sha256 {f.sha256()[:16]})"
                + (
                    ""
                    if f.binary == f.shipped
                    else ", the test link of the shipped objects with the GPIO shim"
                )
            )
            return f

        if scenario == "motor-test":
            rows = _motor_test(flyable(cfg), cfg, work / "motor-test", out)
        elif scenario == "hover":
            f = scenarios.fly_hover(flyable(cfg), cfg, work / "hover")
            scenarios.write_csv(f, out / "hover.csv")
            scenarios.plot_hover(f, out)
            rows = [("hover", _metrics(scenarios.hover_metrics, f, "hover"))]
            _board_errors(f, lines)
        else:
            rows = []
            fl = {law: flyable(law_config(cfg, law)) for law in BENCH_LAWS}
            for case in scenarios.WINDS:
                flights = {}
                for law in BENCH_LAWS:
                    f = scenarios.fly_bench(fl[law], cfg, work / f"{law}-{case}", case)
                    flights[law] = f
                    scenarios.write_csv(f, out / f"bench-{case}-{law}.csv")
                    rows.append(
                        (f"{law} {case}", _metrics(scenarios.bench_metrics, f, f"{law} {case}"))
                    )
                    _board_errors(f, lines, f"{law} {case}")
                scenarios.plot_bench(flights, cfg, out, case)
        table = scenarios.metrics_table(rows)
        (out / "metrics.md").write_text(table)
        written = {p.name: p.read_bytes() for p in sorted(out.iterdir())}
        # the old output or the new one in `final`, never a mix (atomic.replace_folder)
        write_atomically(written, final)
    figures = any(name.endswith(".png") for name in written)
    lines.append(table.rstrip())
    lines.append(f"CSV{', figures' if figures else ''} and metrics.md in {final}/")
    return lines


def _board_errors(f, lines, label=""):
    for e in f.run.errors[:20]:
        lines.append(f"  {label} {e}".rstrip())
    if f.run.returncode not in (0, None):
        lines.append(
            f"  {label} firmware exit status {f.run.returncode}: "
            f"{f.run.stderr.strip().splitlines()[-1:]}"
        )
