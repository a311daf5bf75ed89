"""The control laws, one module each, and the configuration loader that knows all their sections.

Adding a law means adding one module with `TITLE`, `SCHEMA` (its configuration section),
`build(config) -> Program` and `check(config) -> list[Finding]` (its design checks at the
configured step), and naming it in `LAWS`.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from types import ModuleType

from .. import config as _config
from . import adrc, asmc, lqr

LAWS: dict[str, ModuleType] = {"asmc": asmc, "lqr": lqr, "adrc": adrc}


def load_config(path: str | Path | None = None) -> _config.Config:
    """Read and validate a configuration file; None means the shipped default (Tables 1-2)."""
    p = Path(path) if path is not None else _config.shipped_config_path("asmc")
    raw = _config.read_toml(p)
    return _config.parse(raw, str(p), {name: law.SCHEMA for name, law in LAWS.items()})


def with_law(cfg: _config.Config, law: str, name: str | None = None) -> _config.Config:
    """The same vehicle and step under another law (its section's defaults if the file has none),
    optionally under another C name."""
    out = _config.with_law(cfg, law, LAWS[law].SCHEMA)
    return replace(out, name=name) if name else out


def build(cfg: _config.Config):
    """The configured law as a `Program`."""
    return LAWS[cfg.law].build(cfg)


def check(cfg: _config.Config):
    """The design checks of the configured law: an empty list when it is stable at its step."""
    return LAWS[cfg.law].check(cfg)
