"""`python -m asmcgen.mutation [--sample N] [--seed S] [--jobs J] [--files PATH ...]`: a seeded
mutation campaign over the files of `targets.toml`; prints the score per file and the survivors.
Exit status 0 at or above the threshold of `targets.toml`, 1 under it, 2 when no score can be
given (a red baseline, a copy that would run other code, a bad argument)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from . import campaign, python_operators

ROOT = Path(__file__).resolve().parents[2]


MAX_JOBS = 64


def main(argv: list[str] | None = None) -> int:
    settings = campaign.load_settings()
    ap = argparse.ArgumentParser(prog="python -m asmcgen.mutation", description=__doc__)
    ap.add_argument(
        "--sample",
        type=int,
        default=settings.sample,
        help=f"number of mutants (default {settings.sample})",
    )
    ap.add_argument("--seed", type=int, default=settings.seed)
    ap.add_argument(
        "--jobs",
        type=int,
        default=settings.jobs,
        help="mutants run at once, each in its own copy of the tree",
    )
    ap.add_argument("--files", nargs="+", metavar="PATH", help="only these files of targets.toml")
    args = ap.parse_args(argv)
    known = {t.path: t for t in settings.targets}
    targets = settings.targets
    if args.files:
        unknown = [f for f in args.files if f not in known]
        if unknown:
            print(
                f"asmcgen.mutation: error: {unknown[0]} is not a file of {campaign.SETTINGS}",
                file=sys.stderr,
            )
            return 2
        targets = tuple(known[f] for f in dict.fromkeys(args.files))  # each file once
    if not (ROOT / "tests").is_dir():
        print(
            f"asmcgen.mutation: error: {ROOT} is not a source checkout (no tests/ beside the "
            f"package)",
            file=sys.stderr,
        )
        return 2
    missing = [t.path for t in targets if not (ROOT / t.path).is_file()]
    if missing:
        print(
            f"asmcgen.mutation: error: {campaign.SETTINGS} names {missing[0]}, which does not "
            f"exist; update its [files]",
            file=sys.stderr,
        )
        return 2
    if args.sample < 1 or not 1 <= args.jobs <= MAX_JOBS:
        print(
            f"asmcgen.mutation: error: --sample must be at least 1 and --jobs from 1 to "
            f"{MAX_JOBS} (each job copies the tree)",
            file=sys.stderr,
        )
        return 2
    if any(t.kind == "python" for t in targets) and not python_operators.available():
        print(
            "asmcgen.mutation: error: the Python mutants need cosmic-ray: pip install -e '.[test]'",
            file=sys.stderr,
        )
        return 2
    t0 = time.monotonic()
    mutants = campaign.sample(ROOT, targets, args.sample, args.seed)
    print(
        f"{len(mutants)} mutants of {len(targets)} files, seed {args.seed}, {args.jobs} at a time",
        flush=True,
    )
    try:
        report = campaign.run(
            ROOT,
            mutants,
            settings.deselect,
            settings.threshold,
            args.jobs,
            settings.max_equivalent,
            progress=lambda s: print(s, flush=True),
        )
    except campaign.CampaignError as exc:
        print(f"asmcgen.mutation: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # its processes killed and its copies removed by campaign.run
        print("asmcgen.mutation: interrupted", file=sys.stderr)
        return 130
    print()
    print(report.text())
    print(f"({time.monotonic() - t0:.0f} s)")
    return 0 if report.passed else 1


if __name__ == "__main__":
    sys.exit(main())
