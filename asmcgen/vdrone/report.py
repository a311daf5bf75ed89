"""`asmcgen vdrone`: build the firmware of each law on the drone's vehicle, fly a scenario on
the virtual drone, write the CSVs, figures and metrics table, and say what was flown."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

from .. import firmware, laws
from ..errors import UserError
from . import scenarios
from .fly import prepare

BENCH_LAWS = ("asmc", "lqr", "adrc")


def law_config(cfg, law: str):
    """The configuration's vehicle and step under `law` (its own section, or the law's defaults)."""
    return cfg if law == cfg.law else laws.with_law(cfg, law, name=f"{cfg.name}_{law}")


def run(cfg, target: str, scenario: str, out: Path, build=None, relink=None) -> list[str]:
    """`build(cfg, target, folder) -> FirmwareBuild` (default `asmcgen.firmware.build`)."""
    build = build or firmware.build
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: exists and is not a folder")
    firmware.require(firmware.TARGETS[target], run=True)
    lines = []
    with tempfile.TemporaryDirectory(prefix="asmcgen-vdrone-") as work:
        work = Path(work)
        final, out = out, work / "out"     # written here, moved into place at the end
        out.mkdir()

        def flyable(c):
            b = build(c, target, work / c.name / target)
            f = prepare(b, work / c.name, relink=relink)
            lines.append(f"{c.name} ({c.law}): flew {f.binary} (sha256 {f.sha256()[:16]})"
                         + ("" if f.binary == f.shipped else ", the test link of the shipped "
                            "objects with the GPIO shim"))
            return f
        if scenario == "hover":
            f = scenarios.fly_hover(flyable(cfg), cfg, work / "hover")
            scenarios.write_csv(f, out / "hover.csv")
            scenarios.plot_hover(f, out)
            rows = [("hover", scenarios.hover_metrics(f))]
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
                    rows.append((f"{law} {case}", scenarios.bench_metrics(f)))
                    _board_errors(f, lines, f"{law} {case}")
                scenarios.plot_bench(flights, cfg, out, case)
        table = scenarios.metrics_table(rows)
        (out / "metrics.md").write_text(table)
        final.parent.mkdir(parents=True, exist_ok=True)
        staged = final.with_name(f".{final.name}.new")
        shutil.rmtree(staged, ignore_errors=True)
        shutil.move(str(out), staged)
        if final.exists():
            shutil.rmtree(final)
        os.replace(staged, final)
    lines.append(table.rstrip())
    lines.append(f"CSV, figures and metrics.md in {final}/")
    return lines


def _board_errors(f, lines, label=""):
    for e in f.run.errors[:20]:
        lines.append(f"  {label} {e}".rstrip())
    if f.run.returncode not in (0, None):
        lines.append(f"  {label} firmware exit status {f.run.returncode}: "
                     f"{f.run.stderr.strip().splitlines()[-1:]}")
