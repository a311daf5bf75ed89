"""The registry of control laws, and the configuration loader that knows all their sections.

Adding a law means adding one module that defines a `base.Law` (its name, title, the params class
of its configuration section, `build(config) -> Program`, `check(config) -> list[Finding]` and
whether it must meet the scenario's bounds) and registering it in `LAWS`. The configuration's `law`
key, the command line and the tests iterate `LAWS`; `LAWS.temporarily(law)` plugs in a law for a
`with` block.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np

from .. import config as _config
from ..errors import UserError
from ..registry import Registry
from . import adrc, asmc, lqr
from .base import Finding, Law, Program

LAWS: Registry[Law] = Registry("law", (asmc.LAW, lqr.LAW, adrc.LAW))


def sections() -> dict[str, type[_config.Section]]:
    """The params class (the configuration section) of every registered law."""
    return {law.name: law.params for law in LAWS.values()}


def load_config(path: str | Path | None = None) -> _config.Config:
    """Read and validate a configuration file; None means the shipped default (Tables 1-2)."""
    p = Path(path) if path is not None else _config.shipped_config_path("asmc")
    raw = _config.read_toml(p)
    return _config.parse(raw, str(p), sections())


def with_law(cfg: _config.Config, law: str, name: str | None = None) -> _config.Config:
    """The same vehicle and step under another law (its section's defaults if the file has none),
    optionally under another C name."""
    out = _config.with_law(cfg, law, LAWS[law].params)
    return replace(out, name=name) if name else out


# What a law's numerical design (a Riccati equation, an eigenvalue problem, a matrix power)
# raises when the configuration's values are finite but extreme (m = 1e-300, a weight of 1e300):
# ArithmeticError covers OverflowError, ZeroDivisionError, FloatingPointError and `exactly`'s.
_NUMERICAL_FAILURES = (np.linalg.LinAlgError, ArithmeticError)


@contextmanager
def _designing(cfg: _config.Config) -> Iterator[None]:
    try:
        with np.errstate(over="raise", divide="raise", invalid="raise"):  # inf or NaN: a failure
            yield
    except _NUMERICAL_FAILURES as exc:
        raise UserError(
            f"{cfg.source}: [{cfg.law}]: its design fails numerically for these values "
            f"({type(exc).__name__}: {exc}); check [vehicle] and [{cfg.law}] for extreme values"
        ) from None


def build(cfg: _config.Config) -> Program:
    """The configured law as a `Program`."""
    with _designing(cfg):
        return LAWS[cfg.law].build(cfg)


def check(cfg: _config.Config) -> list[Finding]:
    """The design checks of the configured law: an empty list when it is stable at its step."""
    with _designing(cfg):
        return LAWS[cfg.law].check(cfg)
