"""asmcgen: a controller compiler for quadrotors.

The adaptive sliding mode control of Huang et al. (2021) is built symbolically in CasADi and
emitted as fixed-step, allocation-free C. The public Python API (`asmcgen.api`):

    cfg = asmcgen.load_config(path)
    controller = asmcgen.compile(cfg)
    command, status = controller.step(measurement, reference)
"""

__version__ = "0.1.0"

from .api import Command, Controller, Measurement, Reference, Status, compile, load_config  # noqa: E402
from .errors import UserError  # noqa: E402

__all__ = ["Command", "Controller", "Measurement", "Reference", "Status", "UserError",
           "__version__", "compile", "load_config"]
