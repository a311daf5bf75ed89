"""The Debian packages asmcgen and its tests use, in one list: `./setup.sh` installs those that
are missing (`python3 -m asmcgen.system_packages` prints them; stdlib only, as it runs before
asmcgen's Python dependencies are installed).

Each target's toolchain comes from its registry entry (`targets.TARGETS`), so a new board's
packages are installed without touching the set-up."""

from __future__ import annotations

from .targets import TARGETS

# The host toolchain of SIL and of the generated Makefiles, and the tools of the checks: the
# static analysis of `make check`, the CMake files generated beside the code, the instruction
# counts of `asmcgen bench`.
HOST = ("gcc", "libc6-dev", "make", "cppcheck", "cmake", "valgrind")


def packages() -> tuple[str, ...]:
    """Every package once, in a stable order: the host's, then each target's."""
    out = list(HOST)
    for target in TARGETS.values():
        out += [p for p in target.packages if p not in out]
    return tuple(out)


if __name__ == "__main__":
    print(" ".join(packages()))
