"""asmcgen: a controller compiler for quadrotors.

The adaptive sliding mode control of Huang et al. (2021) is built symbolically in CasADi and
emitted as fixed-step, allocation-free C.
"""

__version__ = "0.1.0"
