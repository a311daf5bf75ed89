"""asmcgen: a controller compiler for quadrotors.

The adaptive sliding mode control of Huang et al. (2021) is built symbolically in CasADi and
emitted as fixed-step, allocation-free C. The public Python API (`asmcgen.api`):

    cfg = asmcgen.load_config(path)
    controller = asmcgen.compile(cfg)
    command, status = controller.step(measurement, reference)
"""

__version__ = "0.1.0"

# `compile` shadows the builtin inside this namespace only: it is the API's name for the step
# from a configuration to a loaded controller.
from .api import (  # noqa: E402
    Command,
    Controller,
    Measurement,
    Reference,
    Status,
    compile,  # noqa: A004
    load_config,
)
from .errors import UserError  # noqa: E402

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
