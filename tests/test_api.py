"""The public Python API: the README's example runs as printed, and named fields reach the right
C struct members."""

import math
import re
from pathlib import Path

import numpy as np
import pytest

import asmcgen
from asmcgen.laws.base import ReferenceController

README = Path(__file__).resolve().parents[1] / "README.md"


@pytest.fixture(scope="module")
def ctl(default_config):
    """One compiled controller; each test starts it from its initial state."""
    return asmcgen.compile(default_config)


def _readme_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text[text.index("## The Python API") :]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_example_flies_the_controller_to_its_set_point(capsys):
    scope: dict = {}
    exec(compile(_readme_example(), "README.md", "exec"), scope)  # noqa: S102
    # The user's own plant reached the set point the example asked for.
    assert abs(scope["z"] - 1.0) < 0.01 and abs(scope["psi"] - 0.2) < 0.01
    assert "after 10 s" in capsys.readouterr().out
    ctl = scope["controller"]
    # reset() returned every estimate to the configured initial value (beta0 = delta0 = 0).
    assert all(x == 0.0 for xs in ctl.state.values() for x in xs)


def test_named_fields_reach_the_c_struct_members(ctl):
    """A measurement given by name, in any order, gives the command of the reference law fed
    the same values in the C order; so does the dataclass form."""
    ctl.reset()
    ref_law = ReferenceController(ctl.program)
    rng = np.random.default_rng(3)
    for _ in range(20):
        y = dict(zip(asmcgen.Controller.measurement_fields, rng.uniform(-0.5, 0.5, 8)))
        r = dict(zip(asmcgen.Controller.reference_fields, rng.uniform(-0.5, 0.5, 12)))
        shuffled = dict(reversed(list(y.items())))
        u, status = ctl.step(shuffled, asmcgen.Reference(**r))
        expected = ref_law.step(np.array(list(y.values())), np.array(list(r.values())))
        np.testing.assert_array_equal([u.U1, u.U2, u.U3, u.U4], expected)
        assert status.ok and status.names() == ()
    assert ctl.state["beta"] == tuple(ref_law.state()[:8])


def test_status_bits_by_name(ctl):
    ctl.reset()
    level = asmcgen.Measurement(*[0.0] * 8)
    tilted = dict(vars(level), phi=1.5, theta=1.5)  # |cos phi cos theta| = 5e-3 < cos_floor
    _, status = ctl.step(tilted, {"z": 1.0})
    assert status.tilt_floor and not status.nonfinite and status.names() == ("TILT_FLOOR",)
    before = ctl.state
    u_held = ctl.step(level, {"z": 1.0})[0]
    assert ctl.state != before  # a finite step advances the state ...
    after = ctl.state
    command, status = ctl.step(dict(vars(level), z=math.nan), {"z": 1.0})
    assert status.nonfinite and command == u_held
    assert ctl.state == after  # ... a non-finite one leaves it and holds the command


def test_state_can_be_set_by_name(ctl):
    ctl.reset()
    ctl.state = {"delta": [1.0, 2.0, 3.0, 4.0]}
    assert ctl.state["delta"] == (1.0, 2.0, 3.0, 4.0) and ctl.state["beta"] == (0.0,) * 8
    ctl.reset()
    assert ctl.state["delta"] == (0.0,) * 4
    with pytest.raises(ValueError, match="delta has 4 elements"):
        ctl.state = {"delta": [1.0]}


@pytest.mark.parametrize(
    "measurement,message",
    [
        ({"z": 0.0}, "missing field"),
        (
            {**dict.fromkeys(asmcgen.Controller.measurement_fields, 0.0), "zz": 1.0},
            "unknown field 'zz'; did you mean 'z'",
        ),
    ],
)
def test_bad_fields_are_named(ctl, measurement, message):
    ctl.reset()
    with pytest.raises(ValueError, match=re.escape(message)):
        ctl.step(measurement, {})


def test_bad_configuration_raises_the_user_error(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nlaw = "asmc"\n')
    with pytest.raises(asmcgen.UserError, match="bad.toml"):
        asmcgen.load_config(bad)
