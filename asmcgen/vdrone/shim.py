"""Builds of the interposer `shim.c`: an LD_PRELOAD library for the host build of the firmware,
and an object for the test link of the ARM build (`asmcgen.firmware.relink_wrapped`)."""

from __future__ import annotations

import hashlib
import os
import tempfile
from importlib import resources
from pathlib import Path

from .. import tools
from ..cflags import C_OPTIMIZE, POSIX_WARNINGS

WRAPPED = ("ioctl", "clock_gettime", "clock_nanosleep", "poll")


def source() -> Path:
    return Path(str(resources.files("asmcgen.vdrone") / "shim.c"))


def _cached(kind: str, cc: str, flags: list[str]) -> tuple[Path, bool]:
    text = source().read_bytes()
    key = hashlib.sha256(text + repr((kind, cc, flags)).encode()).hexdigest()[:16]
    out = Path(tempfile.gettempdir()) / f"asmcgen-vdrone-{os.getuid()}" / f"{kind}-{key}"
    return out, out.is_file()


def _compile(out: Path, cmd: list[str]) -> Path:
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + f".{os.getpid()}.tmp")
    try:
        tools.run([*cmd, "-o", str(tmp)], what="building the virtual drone's shim")
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def host_preload() -> Path:
    """The LD_PRELOAD library for the host build."""
    flags = [C_OPTIMIZE, *POSIX_WARNINGS, "-shared", "-fPIC", "-DVDRONE_PRELOAD"]
    out, ok = _cached("preload.so", "gcc", flags)
    return out if ok else _compile(out, ["gcc", *flags, str(source()), "-ldl"])


def wrap_object(target) -> Path:
    """The shim as an object of `target`'s compiler and flags, defining __wrap_SYMBOL."""
    flags = [C_OPTIMIZE, *POSIX_WARNINGS, "-c", *target.cflags]
    out, ok = _cached("wrap.o", target.cc, flags)
    return out if ok else _compile(out, [target.cc, *flags, str(source())])
