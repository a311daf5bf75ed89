"""Building generated C on the host and loading it through cffi.

The flags are the generated Makefile's (`cflags`), so what the harness checks is what a firmware
build gets; `host_command` is the one place a host gcc command line is put together.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import cffi
import numpy as np

from . import tools
from .cflags import C_OPTIMIZE, C_STANDARD, C_WARNINGS, SHARED
from .errors import UserError
from .laws.base import COMMAND_FIELDS, MEASUREMENT_FIELDS, REFERENCE_FIELDS


def host_compiler() -> str:
    cc = shutil.which("gcc") or shutil.which("cc")
    if cc is None:
        raise UserError("no C compiler found: install gcc (see the README's set-up)")
    return cc


def host_command(
    sources: list[str],
    output: str,
    *,
    shared: bool = False,
    warnings: bool = True,
    optimize: str = C_OPTIMIZE,
    flags: tuple[str, ...] = (),
) -> list[str]:
    """The gcc command line of a host build with the project's dialect and flags: `warnings` the
    generated Makefile's, `flags` anything beyond (-I, -D, sanitizers)."""
    return [
        host_compiler(),
        C_STANDARD,
        *(C_WARNINGS if warnings else ()),
        optimize,
        *(SHARED if shared else ()),
        *flags,
        *sources,
        "-o",
        output,
        "-lm",
    ]


def compile_shared(src_dir: Path, name: str, out_dir: Path) -> Path:
    """gcc the generated `NAME.c` into `out_dir/libNAME.so` with the project's flags."""
    src = Path(src_dir) / f"{name}.c"
    if not src.is_file():
        raise UserError(f"{src}: no generated source; run `asmcgen generate` first")
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"lib{name}.so"
    cmd = host_command([str(src)], str(lib), shared=True)
    tools.run(cmd, what=f"compiling {src}")
    return lib


def cdef_from_header(text: str) -> str:
    """The declarations of a generated header in the subset of C that cffi's cdef parses:
    comments, preprocessor lines and the C++ guard removed."""
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    text = re.sub(r"#ifdef __cplusplus.*?#endif", "", text, flags=re.S)
    return "\n".join(line for line in text.splitlines() if not line.lstrip().startswith("#"))


class CController:
    """A generated controller loaded through cffi, with numpy views of its structs.

    Same interface as `laws.base.ReferenceController`: `initialize()`, `step(y, ref) -> u`,
    `state()`, so the simulator cannot tell the two apart.
    """

    def __init__(self, src_dir: Path, name: str, build_dir: Path):
        self.name = name
        lib_path = compile_shared(src_dir, name, build_dir)
        self.ffi = cffi.FFI()
        self.ffi.cdef(cdef_from_header((Path(src_dir) / f"{name}.h").read_text()))
        self.lib = self.ffi.dlopen(str(lib_path))
        self.dtype = np.float32 if self.ffi.sizeof(f"{name}_real") == 4 else np.float64
        new = self.ffi.new
        self._state = new(f"{name}_state *")
        self._y = new(f"{name}_measurement *")
        self._ref = new(f"{name}_reference *")
        self._u = new(f"{name}_command *")
        real = self.ffi.sizeof(f"{name}_real")
        # The law's state arrays come first; the non-finite guard's held command, if any, last.
        fields = dict(self.ffi.typeof(f"{name}_state").fields)
        held = self.ffi.sizeof(f"{name}_command") if "held" in fields else 0
        self.state_size = (self.ffi.sizeof(f"{name}_state") - held) // real
        view = self._view
        self.y, self.ref, self.u = (
            view(self._y, MEASUREMENT_FIELDS),
            view(self._ref, REFERENCE_FIELDS),
            view(self._u, COMMAND_FIELDS),
        )
        self.x = np.frombuffer(self.ffi.buffer(self._state), dtype=self.dtype)[: self.state_size]
        self._step = getattr(self.lib, f"{name}_step")
        self._initialize = getattr(self.lib, f"{name}_initialize")
        self.last_status = 0
        self.initialize()

    def _view(self, ptr, fields) -> np.ndarray:
        arr = np.frombuffer(self.ffi.buffer(ptr), dtype=self.dtype)
        assert arr.size == len(fields), "struct layout differs from the law interface"
        return arr

    def initialize(self) -> None:
        self._initialize(self._state)

    def set_state(self, x: np.ndarray) -> None:
        self.x[:] = x

    def step(self, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        self.y[:] = y
        self.ref[:] = ref
        self.last_status = self._step(self._state, self._y, self._ref, self._u)
        return self.u.astype(float)

    def state(self) -> np.ndarray:
        return self.x.astype(float)
