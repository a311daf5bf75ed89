"""`python -m asmcgen.flags_mk [--check] PATH`: writes the firmware Makefile's flags
(`firmware_stub/flags.mk`) from `cflags`, or with --check exits 1 when PATH differs. `make
generate` writes it and `make check` checks it, like the generated controllers.
"""

from __future__ import annotations

import sys
from pathlib import Path

from .cflags import make_variables


def flags_mk() -> str:
    """The text of `firmware_stub/flags.mk`, which the firmware's Makefile includes."""
    lines = [
        "# Generated from asmcgen/cflags.py by `python -m asmcgen.flags_mk` (`make generate`);",
        "# `make check` fails when it is stale. Do not edit: edit asmcgen/cflags.py.",
    ]
    lines += [f"{k} = {v}" for k, v in make_variables().items()]
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    check = "--check" in argv
    paths = [a for a in argv if a != "--check"]
    if len(paths) != 1:
        print("usage: python -m asmcgen.flags_mk [--check] PATH", file=sys.stderr)
        return 2
    path = Path(paths[0])
    if check:
        current = path.read_text() if path.is_file() else ""
        if current != flags_mk():
            print(f"{path}: stale; run `make generate` to refresh it", file=sys.stderr)
            return 1
        print(f"{path}: up to date")
        return 0
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(flags_mk())
    tmp.replace(path)  # a reader sees the old file or the new one, never half of it
    print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
