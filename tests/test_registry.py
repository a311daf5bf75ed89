"""The registries: a law, a plant and a target added as one entry each, in temporary
registries, flow through configuration, `generate`, `sil` and `build` (command line included)
with no other module touched; the registered entries are what the command line offers."""

import struct
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

import asmcgen
from asmcgen import cli, firmware, laws, pipeline
from asmcgen.config import Section, key, section
from asmcgen.errors import UserError
from asmcgen.laws.base import Finding, Law, Program, StateArray
from asmcgen.plants import PLANTS, PlantModel
from asmcgen.targets import TARGETS, Target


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

[motors]
pwm_max = 500
thrust_k2 = 9.594e-6
thrust_k1 = 0.0
"""

# A second board on the host's compiler: its own platform file (a simulated clock that only
# sleeping moves; the simulation HAL as its one HAL), its sensors at 100 Hz, no file of its own
# beside the controller's.
TOY_TARGET = Target(
    "toy",
    "a toy board: this machine's gcc, a simulated clock",
    "gcc",
    "",
    (),
    (),
    (),
    ("gcc",),
    platform=str(Path(__file__).with_name("platform_toy.c")),
    sensor_rate=100.0,
    title="the toy board",
)
IN_FRAME = struct.Struct("<4sIII8d12d")  # firmware_stub/README.md, the simulation HAL's frames
OUT_FRAME = struct.Struct("<4sIII4d4H")


def test_a_toy_law_plant_and_target_flow_through_generate_sil_and_build(tmp_path, capsys):
    path = tmp_path / "toy.toml"
    path.write_text(TOML.format(law="pd"))
    with (
        laws.LAWS.temporarily(TOY_LAW),
        PLANTS.temporarily(TOY_PLANT),
        TARGETS.temporarily(TOY_TARGET),
    ):
        cfg = asmcgen.load_config(path)
        assert cfg.law == "pd" and cfg.params == PDParams(kp=4.0, kd=4.0)  # default filled in
        _, files = pipeline.generate(cfg)
        assert "Toy PD law" in files["toy.c"] and "toy_step" in files["toy.h"]
        assert "toolchain-ardrone2.cmake" in files  # the default target's file
        assert cli.main(["generate", str(path), "-o", str(tmp_path / "out")]) == 0
        assert (tmp_path / "out" / "toy" / "toy.c").read_text() == files["toy.c"]
        # The toy target's files: the controller's own, and nothing of the drone's.
        toy_out = tmp_path / "out-toy"
        assert cli.main(["generate", str(path), "--target", "toy", "-o", str(toy_out)]) == 0
        assert sorted(p.name for p in (toy_out / "toy").iterdir()) == [
            "CMakeLists.txt",
            "Makefile",
            "toy.c",
            "toy.h",
        ]
        assert (toy_out / "toy" / "toy.c").read_text() == files["toy.c"]
        assert "arm-linux" not in (toy_out / "toy" / "Makefile").read_text()
        _fly_the_toy_firmware(path, tmp_path / "build", capsys)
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
    # Outside the block none exists any more: [pd] is an unknown section again.
    with pytest.raises(UserError, match="toy.toml: pd: unknown key 'pd'"):
        asmcgen.load_config(path)
    assert "decoupled" not in PLANTS and "toy" not in TARGETS


def _fly_the_toy_firmware(path, out, capsys):
    """`asmcgen build --target toy`, then the binary: its clock and its HALs are the toy
    platform's, and it steps the controller exactly as the cffi build of the same C does."""
    capsys.readouterr()
    # the toy board's sensors run at 100 Hz: a 50 Hz controller is refused before any build
    slow = path.with_name("slow.toml")
    slow.write_text(path.read_text().replace("sample_time = 0.01", "sample_time = 0.02"))
    assert cli.main(["build", str(slow), "--target", "toy", "-o", str(out)]) == 2
    assert "does not match the 100 Hz of the toy's sensors" in capsys.readouterr().err
    assert not out.exists()
    assert cli.main(["build", str(path), "--target", "toy", "-o", str(out)]) == 0
    assert "for a toy board: this machine's gcc" in capsys.readouterr().out
    binary = out / "toy" / "asmc-firmware"

    def run(*args, data=b""):
        return subprocess.run(
            [str(binary), *args], input=data, capture_output=True, timeout=60, check=False
        )

    # The loop's timing is the platform's: 1000 ticks of 10 ms take 10 s of its clock, none late,
    # and return at once (the clock moves only by sleeping).
    start = time.monotonic()
    line = run("--loop-test", "1000").stdout.decode().split()
    assert time.monotonic() - start < 5
    assert line[line.index("elapsed") + 1] == "10.000000"
    assert line[line.index("overruns") + 1] == "0"
    # The HALs are the platform's: the simulation frames only, the default; the drone's HAL is
    # neither offered nor linked, and nothing calls the OS's clocks.
    assert "HALs of this build: sim\n" in run("--help").stdout.decode()
    refused = run("--hal", "ardrone2")
    assert refused.returncode == 2 and len(refused.stderr.splitlines()) == 1
    symbols = subprocess.run(["nm", str(binary)], capture_output=True, text=True).stdout
    assert " hal_sim" in symbols and "hal_ardrone2" not in symbols
    assert "clock_nanosleep" not in symbols and "clock_gettime" not in symbols
    # 200 frames on the default HAL, armed: the commands are those of the controller's cffi
    # build stepped on the same inputs, bit for bit (the integral state carried tick to tick).
    rng = np.random.default_rng(3)
    ys = rng.uniform(-0.3, 0.3, (200, 8)) + np.eye(8)[0]  # about 1 m up
    refs = rng.uniform(-0.3, 0.3, (200, 12)) + 1.5 * np.eye(12)[0]  # to 1.5 m
    frames = b"".join(IN_FRAME.pack(b"ASMI", k, 1, 0, *ys[k], *refs[k]) for k in range(200))
    flown = run(data=frames)
    assert flown.returncode == 0, flown.stderr
    got = np.array(
        [OUT_FRAME.unpack_from(flown.stdout, OUT_FRAME.size * k)[4:8] for k in range(200)]
    )
    assert len(flown.stdout) == 200 * OUT_FRAME.size
    cfg = asmcgen.load_config(path)
    _, controller = pipeline.c_controller(cfg, out / "cffi")
    want = np.array([controller.step(y, r) for y, r in zip(ys, refs)])
    assert np.array_equal(got, want)
    assert np.ptp(got[:, 0]) > 1.0  # the thrust moved with the inputs: not a constant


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
    generate = next(a for a in sub["generate"]._actions if a.dest == "target")
    assert set(generate.choices) == set(TARGETS.names()) and generate.default == "ardrone2"


def test_registering_a_name_twice_is_refused():
    with pytest.raises(ValueError, match="registered twice"):
        laws.LAWS.add(laws.LAWS["asmc"])
    with pytest.raises(KeyError, match="did you mean 'asmc'"):
        laws.LAWS["asmcc"]


def test_a_target_whose_platform_file_is_missing_is_refused_before_building(tmp_path):
    lost = replace(TOY_TARGET, name="lost", platform=str(tmp_path / "platform_lost.c"))
    with pytest.raises(UserError, match=r"target lost: .*platform_lost.c: no such platform file"):
        firmware.require(lost)
    firmware.require(TOY_TARGET)  # the toy's is there
