"""The cffi declarations of libfwproto.so, read from firmware_stub's own headers, so that the
tests' view of a struct or a signature cannot drift from the one the firmware is built with.

The headers go through the C preprocessor (their macros expanded, their comments dropped) with
empty stand-ins for the system headers: cffi knows `uint8_t`, `size_t` and friends itself, and
would not parse glibc's definitions of them."""

from __future__ import annotations

import functools
import subprocess
import tempfile
from pathlib import Path

from asmcgen import firmware

# What libfwproto.so is built from (firmware_stub/Makefile, PROTO), one header per source.
PROTO_HEADERS = (
    "motorboard.h",
    "navdata.h",
    "mixer.h",
    "failsafe.h",
    "estimator.h",
    "sequence.h",
)
_SYSTEM_HEADERS = ("stdint.h", "stddef.h")


@functools.cache
def proto_cdef() -> str:
    """The declarations of PROTO_HEADERS, ready for `cffi.FFI().cdef`."""
    src = firmware.firmware_dir()
    with tempfile.TemporaryDirectory() as tmp:
        stubs = Path(tmp)
        for name in _SYSTEM_HEADERS:
            (stubs / name).write_text("")
        unit = "".join(f'#include "{h}"\n' for h in PROTO_HEADERS)
        out = subprocess.run(
            ["gcc", "-E", "-P", "-nostdinc", f"-I{stubs}", f"-I{src}", "-x", "c", "-"],
            input=unit,
            capture_output=True,
            text=True,
            check=True,
        )
    return out.stdout
