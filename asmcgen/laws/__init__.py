"""The registry of control laws, and the configuration loader that knows all their sections.

Adding a law means adding one module that defines a `base.Law` (its name, title, the params class
of its configuration section, `build(config) -> Program`, `check(config) -> list[Finding]` and
whether it must meet the scenario's bounds) and registering it in `LAWS`. The configuration's `law`
key, the command line and the tests iterate `LAWS`; `LAWS.temporarily(law)` plugs in a law for a
`with` block.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from .. import config as _config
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


def build(cfg: _config.Config) -> Program:
    """The configured law as a `Program`."""
    return LAWS[cfg.law].build(cfg)


def check(cfg: _config.Config) -> list[Finding]:
    """The design checks of the configured law: an empty list when it is stable at its step."""
    return LAWS[cfg.law].check(cfg)
