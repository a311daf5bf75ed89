"""The registries: a law and a plant added as one entry each, in a temporary registry, flow
through configuration, `generate` and `sil` (command line included) with no other module
touched; the registered entries are what the command line offers."""

import casadi as ca
import pytest

import asmcgen
from asmcgen import cli, laws, pipeline
from asmcgen.config import Section, key, section
from asmcgen.errors import UserError
from asmcgen.laws.base import Finding, Law, Program, StateArray
from asmcgen.plants import PLANTS, PlantModel
from asmcgen.targets import TARGETS


@section
class PDParams(Section):
    """[pd]: the toy law's two gains."""

    kp: float = key("1/s^2, proportional gain", domain="positive", default=4.0)
    kd: float = key("1/s, derivative gain", domain="positive", default=4.0)


def _build(cfg) -> Program:
    """A PD law per channel on the nominal inertias, with an integral of the altitude error."""
    p, v = cfg.params, cfg.vehicle
    prog = Program("Toy PD law", [StateArray("xi", ("xi_z",), (0.0,), "integral of e_z")])
    y, ref, xi = prog.y, prog.ref, prog.state["xi"]
    kp, kd = prog.constant("kp", p.kp, "1/s^2"), prog.constant("kd", p.kd, "1/s")
    tilt = prog.thrust_tilt(cfg.guards.cos_floor)
    for axis, command, inertia in (
        ("z", "U1", v.m),
        ("phi", "U2", v.Jx / v.L),
        ("theta", "U3", v.Jy / v.L),
        ("psi", "U4", v.Jz / v.f),
    ):
        e = prog.let(f"e_{axis}", ref[axis] - y[axis])
        pd = kp * e + kd * (ref["d" + axis] - y["d" + axis])
        if axis == "z":
            prog.command(command, inertia * (v.g + pd + 0.5 * xi[0]) / tilt)
            prog.update("xi", 0, xi[0] + cfg.sample_time * e)
        else:
            prog.command(command, inertia * pd)
    return prog


def _check(cfg) -> list[Finding]:
    kd = cfg.params.kd
    return [] if kd * cfg.sample_time < 1 else [Finding("pd.kd", "too fast for the step")]


TOY_LAW = Law("pd", "Toy PD law", PDParams, _build, _check)


def _decoupled(v, x, U, d):
    """Four double integrators, thrust tilted: the paper's model without drag and coupling."""
    _, dz, phi, dphi, theta, dtheta, _, dpsi = ca.vertsplit(x)
    return ca.vertcat(
        dz,
        U[0] * ca.cos(phi) * ca.cos(theta) / v.m - v.g + d[0],
        dphi,
        v.L * U[1] / v.Jx + d[1],
        dtheta,
        v.L * U[2] / v.Jy + d[2],
        dpsi,
        v.f * U[3] / v.Jz + d[3],
    )


TOY_PLANT = PlantModel(
    "decoupled",
    "four double integrators",
    ("z", "dz", "phi", "dphi", "theta", "dtheta", "psi", "dpsi"),
    _decoupled,
    lambda x: x[[0, 2, 4, 6, 1, 3, 5, 7]],
    ("z", "phi", "theta", "psi"),
    "four double integrators",
)

TOML = """name = "toy"
law = "{law}"
sample_time = 0.01

[vehicle]
m = 2.33
g = 9.8
L = 0.4
Jx = 0.16
Jy = 0.16
Jz = 0.32
kx = 0.008
ky = 0.008
kz = 0.012
f = 0.05

[pd]
kp = 4.0
"""


def test_a_toy_law_and_plant_flow_through_generate_and_sil(tmp_path, capsys):
    path = tmp_path / "toy.toml"
    path.write_text(TOML.format(law="pd"))
    with laws.LAWS.temporarily(TOY_LAW), PLANTS.temporarily(TOY_PLANT):
        cfg = asmcgen.load_config(path)
        assert cfg.law == "pd" and cfg.params == PDParams(kp=4.0, kd=4.0)  # default filled in
        _, files = pipeline.generate(cfg)
        assert "Toy PD law" in files["toy.c"] and "toy_step" in files["toy.h"]
        assert cli.main(["generate", str(path), "-o", str(tmp_path / "out")]) == 0
        assert (tmp_path / "out" / "toy" / "toy.c").read_text() == files["toy.c"]
        capsys.readouterr()
        assert cli.main(["sil", str(path), "--plant", "decoupled", "--samples", "300"]) == 0
        out = capsys.readouterr().out
        assert "SIL of toy (pd, double" in out and "on the decoupled plant" in out
        assert "(reported)" in out  # not held to the paper's claims for ASMC
        assert out.rstrip().endswith("SIL passed")
        # It really flew: of the paper's 8 m step, less than half a metre is left for t >= 10 s
        # (the sin(t) disturbance alone leaves 1/|kp - 1 + j kd| = 0.2 m with these gains).
        e_z = next(line for line in out.splitlines() if line.startswith("(c) C loop, max |e_z|"))
        assert 0.2 * 0.9 < float(e_z.split()[-3]) < 0.5
        with pytest.raises(SystemExit):  # argparse refuses an unregistered plant
            cli.main(["sil", str(path), "--plant", "rigidd"])
    # Outside the block neither exists any more: [pd] is an unknown section again.
    with pytest.raises(UserError, match="toy.toml: pd: unknown key 'pd'"):
        asmcgen.load_config(path)
    assert "decoupled" not in PLANTS


def test_a_misspelt_law_is_refused_with_a_did_you_mean(tmp_path):
    path = tmp_path / "toy.toml"
    path.write_text(TOML.format(law="pdd"))
    with laws.LAWS.temporarily(TOY_LAW), pytest.raises(UserError, match="toy.toml: law"):
        asmcgen.load_config(path)


def test_the_toy_laws_design_check_refuses_through_generate(tmp_path):
    path = tmp_path / "toy.toml"
    path.write_text(TOML.format(law="pd").replace("kp = 4.0", "kd = 150.0"))
    with laws.LAWS.temporarily(TOY_LAW), pytest.raises(UserError, match="pd.kd: too fast"):
        pipeline.generate(asmcgen.load_config(path))


def test_the_command_line_offers_the_registered_entries():
    parser = cli._parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices
    for command in ("sil", "simulate", "paper", "pil"):
        plant = next(a for a in sub[command]._actions if a.dest == "plant")
        assert tuple(plant.choices) == PLANTS.names() == ("paper", "rigid")
    assert laws.LAWS.names() == ("asmc", "lqr", "adrc")
    build = next(a for a in sub["build"]._actions if a.dest == "target")
    assert set(build.choices) == set(TARGETS.names()) == {"host", "ardrone2", "ardrone2-armel"}


def test_registering_a_name_twice_is_refused():
    with pytest.raises(ValueError, match="registered twice"):
        laws.LAWS.add(laws.LAWS["asmc"])
    with pytest.raises(KeyError, match="did you mean 'asmc'"):
        laws.LAWS["asmcc"]
