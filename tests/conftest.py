"""Shared fixtures: configurations and compiled controllers, built once per test session."""

from __future__ import annotations

import copy
import subprocess
import sys
from pathlib import Path

import pytest

from asmcgen import config as cfgmod
from asmcgen import laws, pipeline

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_TOML = cfgmod.shipped_config_path("asmc")


def make_config(**changes):
    """The shipped default with dotted-key changes, e.g.
    make_config(**{"asmc.switching": "sign"})."""
    raw = copy.deepcopy(cfgmod.read_toml(DEFAULT_TOML))
    for key, value in changes.items():
        *path, last = key.split(".")
        table = raw
        for part in path:
            table = table.setdefault(part, {})
        table[last] = value
    return cfgmod.parse(raw, "<test>", laws.sections())


@pytest.fixture(scope="session")
def default_config():
    return laws.load_config()


@pytest.fixture(scope="session")
def compiled(tmp_path_factory):
    """(precision, switching) -> (config, program, C controller), compiled on first use."""
    cache = {}

    def get(precision="double", switching="sat"):
        key = (precision, switching)
        if key not in cache:
            cfg = make_config(precision=precision, **{"asmc.switching": switching})
            work = tmp_path_factory.mktemp(f"c-{precision}-{switching}")
            program, controller = pipeline.c_controller(cfg, work)
            cache[key] = (cfg, program, controller)
        return cache[key]
    return get


@pytest.fixture(scope="session")
def compiled_law(tmp_path_factory):
    """(law, precision) -> (config, program, C controller) of the default vehicle under `law`."""
    cache = {}

    def get(law, precision="double"):
        if (law, precision) not in cache:
            cfg = make_config(law=law, name=law, precision=precision)
            work = tmp_path_factory.mktemp(f"c-{law}-{precision}")
            cache[law, precision] = (cfg, *pipeline.c_controller(cfg, work))
        return cache[law, precision]
    return get


def run_cli(*args, cwd=None):
    """`asmcgen ARGS` in a fresh interpreter, as a user runs it."""
    return subprocess.run([sys.executable, "-m", "asmcgen.cli", *map(str, args)],
                          capture_output=True, text=True, cwd=cwd)
