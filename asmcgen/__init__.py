"""asmcgen: a controller compiler for quadrotors.

The adaptive sliding mode control of Huang et al. (2021) is built symbolically in CasADi and
emitted as fixed-step, allocation-free C. The public Python API (`asmcgen.api`):

    cfg = asmcgen.load_config(path)
    controller = asmcgen.compile(cfg)
    command, status = controller.step(measurement, reference)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

# The API's names load CasADi and NumPy (seconds): they are imported on first use, so that
# `import asmcgen` alone (the command line's entry, `asmcgen.__main__`) is instant and a Ctrl-C
# while the libraries load is the command line's to report.
__all__ = [
    "Command",
    "Controller",
    "Measurement",
    "Reference",
    "Status",
    "UserError",
    "__version__",
    "compile",
    "load_config",
]
_API = frozenset(__all__) - {"UserError", "__version__"}

if TYPE_CHECKING:
    # `compile` shadows the builtin inside this namespace only: it is the API's name for the
    # step from a configuration to a loaded controller.
    from .api import (
        Command,
        Controller,
        Measurement,
        Reference,
        Status,
        compile,  # noqa: A004
        load_config,
    )
    from .errors import UserError


def __getattr__(name: str):
    if name in _API:
        from . import api

        return getattr(api, name)
    if name == "UserError":
        from .errors import UserError

        return UserError
    raise AttributeError(f"module 'asmcgen' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
