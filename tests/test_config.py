"""Configuration: the shipped default reproduces Tables 1-2; every malformed file is refused with
one message naming the file and the key, exit status 2, and nothing written."""

import dataclasses
import re

import pytest

from asmcgen import cli, laws
from asmcgen.config import (
    Guards,
    Motors,
    ScenarioSection,
    Section,
    TopLevel,
    Vehicle,
    key,
    parse_section,
    schema,
    section,
)
from asmcgen.errors import UserError
from asmcgen.tune import Tuning

from conftest import DEFAULT_TOML, make_config, run_cli

DEFAULT_TEXT = DEFAULT_TOML.read_text()


def test_default_reproduces_tables_1_and_2(default_config):
    c = default_config
    assert (c.name, c.law, c.precision, c.sample_time) == ("asmc", "asmc", "double", 0.001)
    v = c.vehicle
    assert (v.m, v.g, v.L, v.Jx, v.Jy, v.Jz, v.kx, v.ky, v.kz, v.f) == (
        2.33,
        9.8,
        0.4,
        0.16,
        0.16,
        0.32,
        0.008,
        0.008,
        0.012,
        0.05,
    )
    p = c.params
    assert p.c == (1, 4, 4, 4) and p.k == (1000, 20, 20, 1000)
    assert p.gamma == (4, 0.005, 3.2, 10, 3.2, 15, 220, 1)
    assert p.lambda_ == (1.2, 1, 1, 1.2)
    assert p.switching == "sat" and p.boundary_layer == (0.05,) * 4
    assert p.beta0 == (0,) * 8 and p.delta0 == (0,) * 4


def test_optional_keys_take_their_documented_defaults(tmp_path):
    text = "\n".join(
        line
        for line in DEFAULT_TEXT.splitlines()
        if not line.startswith(("precision", "switching", "boundary_layer", "beta0", "delta0"))
    )
    path = tmp_path / "minimal.toml"
    path.write_text(text)
    c = laws.load_config(path)
    assert c.precision == "double" and c.params.switching == "sat"
    assert c.params.beta0 == (0.0,) * 8 and c.params.boundary_layer == (0.05,) * 4


def _replace(old, new):
    assert old in DEFAULT_TEXT, old
    return DEFAULT_TEXT.replace(old, new, 1)


_FLOAT = _replace('precision = "double"', 'precision = "float"')

# (case, file text, what the message must name)
CORPUS = [
    ("unknown top-level key", DEFAULT_TEXT + "\nsampletime = 1\n", "sampletime"),
    ("unknown key with a hint", _replace("k = [", "kk = ["), "did you mean 'k'"),
    ("unknown vehicle key", _replace("m = 2.33", "mass = 2.33"), "vehicle.mass"),
    ("unknown section", DEFAULT_TEXT + "\n[pid]\nkp = 1\n", "pid"),
    (
        "missing vehicle section",
        DEFAULT_TEXT.split("[vehicle]")[0] + "[asmc]" + DEFAULT_TEXT.split("[asmc]")[1],
        "[vehicle]",
    ),
    ("missing law section", DEFAULT_TEXT.split("[asmc]")[0], "[asmc]"),
    (
        "no law at all points at tune",
        re.sub(r"(?m)^law = .*\n", "", DEFAULT_TEXT.split("[asmc]")[0]),
        "`asmcgen tune",
    ),
    ("a tuning input is not flown", DEFAULT_TEXT + "\n[tuning]\n", "[tuning]: read only by"),
    ("a step slower than 10 Hz", _replace("sample_time = 0.001", "sample_time = 0.5"), "10 Hz"),
    (
        "a scenario shorter than one step",
        DEFAULT_TEXT + '\n[scenario]\nname = "brief"\nduration = 0.0009\n',
        "scenario.duration: 0.0009 s is 0.9 steps",
    ),
    (
        "a scenario of more steps than a flight may take",
        DEFAULT_TEXT + '\n[scenario]\nname = "endless"\nduration = 1e300\n',
        "scenario.duration",
    ),
    (
        "a window holding no step",
        DEFAULT_TEXT + '\n[scenario]\nname = "w"\nwindow = [10.0001, 10.0002]\n',
        "holds no whole step",
    ),
    (
        "a motor curve that lifts nothing",
        DEFAULT_TEXT + "\n[motors]\npwm_max = 500\nthrust_k2 = 0\n",
        "a rotor must lift something",
    ),
    (
        "a motor curve beyond a float",
        DEFAULT_TEXT + "\n[motors]\npwm_max = 500\nthrust_k2 = 1e300\n",
        "motors.thrust_k2: 1e+300 is outside the range of the firmware's float",
    ),
    ("missing required key", _replace("Jz = 0.32\n", ""), "vehicle.Jz"),
    (
        "negative gain",
        _replace("k = [1000, 20, 20, 1000]", "k = [1000, -20, 20, 1000]"),
        "asmc.k[1]",
    ),
    ("zero gain", _replace("c = [1, 4, 4, 4]", "c = [1, 4, 0, 4]"), "asmc.c[2]"),
    ("wrong length", _replace("lambda = [1.2, 1, 1, 1.2]", "lambda = [1.2, 1, 1]"), "asmc.lambda"),
    ("list where a number goes", _replace("m = 2.33", "m = [2.33]"), "vehicle.m"),
    (
        "string where a number goes",
        _replace("sample_time = 0.001", 'sample_time = "1ms"'),
        "sample_time",
    ),
    ("boolean where a number goes", _replace("g = 9.8", "g = true"), "vehicle.g"),
    ("non-positive sample time", _replace("sample_time = 0.001", "sample_time = 0"), "sample_time"),
    ("negative mass", _replace("m = 2.33", "m = -2.33"), "vehicle.m"),
    ("negative drag", _replace("kz = 0.012", "kz = -0.012"), "vehicle.kz"),
    ("NaN", _replace("Jx = 0.16", "Jx = nan"), "vehicle.Jx"),
    ("infinity", _replace("gamma = [4,", "gamma = [inf,"), "asmc.gamma[0]"),
    (
        "non-positive boundary layer",
        _replace(
            "boundary_layer = [0.05, 0.05, 0.05, 0.05]", "boundary_layer = [0.05, 0, 0.05, 0.05]"
        ),
        "asmc.boundary_layer[1]",
    ),
    ("unknown law", _replace('law = "asmc"', 'law = "pid"'), "law"),
    ("unknown switching", _replace('switching = "sat"', 'switching = "signum"'), "asmc.switching"),
    ("unknown precision", _replace('precision = "double"', 'precision = "half"'), "precision"),
    ("name not an identifier", _replace('name = "asmc"', 'name = "my-controller"'), "name"),
    ("name starting with a digit", _replace('name = "asmc"', 'name = "2asmc"'), "name"),
    ("name a C keyword", _replace('name = "asmc"', 'name = "double"'), "name"),
    ("name too long", _replace('name = "asmc"', 'name = "a_very_long_controller_name"'), "name"),
    ("section that is a value", _replace("[asmc]", "asmc = 3\n[asmc_]"), "asmc"),
    (
        "unknown key in a baseline's section",
        DEFAULT_TEXT + "\n[lqr]\nq_eror = [1, 1, 1, 1]\n",
        "did you mean 'q_error'",
    ),
    ("negative baseline weight", DEFAULT_TEXT + "\n[lqr]\nr = [1, -1, 1, 1]\n", "lqr.r[1]"),
    ("baseline list too short", DEFAULT_TEXT + "\n[adrc]\nomega_o = [10, 10]\n", "adrc.omega_o"),
    (
        "strict not a boolean",
        _replace('precision = "double"', 'precision = "double"\nstrict = 1'),
        "strict",
    ),
    ("unknown guard", DEFAULT_TEXT + "\n[guards]\nnan_guard = true\n", "guards.nan_guard"),
    ("negative cosine floor", DEFAULT_TEXT + "\n[guards]\ncos_floor = -0.1\n", "guards.cos_floor"),
    (
        "lower limits without upper ones",
        DEFAULT_TEXT + "\n[guards]\nu_min = [0, -1, -1, -1]\n",
        "guards.u_max",
    ),
    (
        "limits the wrong way round",
        DEFAULT_TEXT + "\n[guards]\nu_min = [0, -1, 1, -1]\nu_max = [10, 1, -1, 1]\n",
        "guards.u_max[2]",
    ),
    (
        "a design that diverges at its step",
        _replace("sample_time = 0.001", "sample_time = 0.005"),
        "asmc.k[0]",
    ),
    ("not TOML", "name = asmc\n[[[", "not valid TOML"),
    ("binary file", None, "not a text"),
    # The reproductions of issue 13: each was once a traceback, or accepted and then broken.
    (
        "arrays nested 3000 deep",
        _replace("c = [1, 4, 4, 4]", "c = " + "[" * 3000 + "]" * 3000),
        "nested too deep",
    ),
    ("a 400-digit integer", _replace("m = 2.33", "m = " + "9" * 400), "vehicle.m"),
    ("a 5000-digit integer", _replace("m = 2.33", "m = " + "9" * 5000), "digits"),
    ("float: g overflows", _FLOAT.replace("g = 9.8", "g = 1e39"), "vehicle.g"),
    ("float: a gain overflows", _FLOAT.replace("gamma = [4,", "gamma = [1e39,"), "asmc.gamma[0]"),
    (
        "float: a gain flushes to zero",
        _FLOAT.replace("gamma = [4,", "gamma = [1e-50,"),
        "asmc.gamma[0]",
    ),
    (
        "float: a subnormal sample time",
        _FLOAT.replace("sample_time = 0.001", "sample_time = 1e-40"),
        "sample_time",
    ),
    ("name hiding <stdint.h>'s guard", _replace('name = "asmc"', 'name = "_STDINT"'), "name"),
    ("name hiding <math.h>'s guard", _replace('name = "asmc"', 'name = "_MATH"'), "name"),
    ("name with a double underscore", _replace('name = "asmc"', 'name = "my__law"'), "name"),
    (
        "a step too short to fly",
        _replace("sample_time = 0.001", "sample_time = 1e-300"),
        "sample_time",
    ),
    ("a microsecond step", _replace("sample_time = 0.001", "sample_time = 1e-6"), "sample_time"),
    ("cosine floor above 1", DEFAULT_TEXT + "\n[guards]\ncos_floor = 5\n", "guards.cos_floor"),
    ("cosine floor of 1", DEFAULT_TEXT + "\n[guards]\ncos_floor = 1\n", "guards.cos_floor"),
    ("a typo in case only", _replace("Jx = 0.16", "jx = 0.16"), "did you mean 'Jx'"),
]


@pytest.mark.parametrize("case,text,needle", CORPUS, ids=[c[0] for c in CORPUS])
def test_malformed_configuration_is_refused(tmp_path, capsys, case, text, needle):
    path = tmp_path / "bad.toml"
    if text is None:
        path.write_bytes(b"\xff\xfe\x00\x01binary")
    else:
        path.write_text(text)
    out = tmp_path / "out"
    status = cli.main(["generate", str(path), "-o", str(out)])
    err = capsys.readouterr().err
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert str(path) in lines[0] and needle in lines[0], lines[0]
    assert "Traceback" not in err
    assert not out.exists()


def test_missing_file_and_directory_are_refused(tmp_path, capsys):
    for path, needle in (
        (tmp_path / "nope.toml", "no such configuration file"),
        (tmp_path, "is a directory"),
    ):
        assert cli.main(["generate", str(path), "-o", str(tmp_path / "out")]) == 2
        err = capsys.readouterr().err
        assert needle in err and str(path) in err
    assert not (tmp_path / "out").exists()


def test_refusal_from_a_real_process(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(_replace("k = [1000, 20, 20, 1000]", "k = [1000, 20, 20]"))
    proc = run_cli("sil", bad)
    assert proc.returncode == 2
    assert proc.stderr.startswith(
        f"asmcgen: error: {bad}: asmc.k: expected a list of 4 finite positive numbers"
    )
    assert proc.stdout == ""


# The names of the firmware's files and symbols and of the C headers it includes: each once ended
# `asmcgen build` in a traceback. The test's list is the issue's; the refusal is derived at run
# time from firmware_stub/ and the templates (asmcgen/cnames.py).
FIRMWARE_NAMES = (
    "main",
    "mixer",
    "loop",
    "hal",
    "navdata",
    "controller",
    "time",
    "stdio",
    "string",
)


@pytest.mark.parametrize("name", FIRMWARE_NAMES)
def test_a_name_of_the_firmware_or_the_c_library_is_refused(tmp_path, capsys, name):
    path = tmp_path / "bad.toml"
    path.write_text(_replace('name = "asmc"', f'name = "{name}"'))
    status = cli.main(["build", str(path), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert f"{path}: name: '{name}'" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_a_new_firmware_file_is_refused_as_a_name_without_a_list_to_edit(tmp_path, monkeypatch):
    """The refused names come from the firmware's sources: a file added there is refused too."""
    from asmcgen import cnames

    fw = tmp_path / "firmware_stub"
    fw.mkdir()
    (fw / "radio.c").write_text("#include <signal.h>\nint radio_send(int x);\n")
    real = cnames._package_dir
    monkeypatch.setattr(
        cnames, "_package_dir", lambda name: fw if name == "firmware_stub" else real(name)
    )
    cnames.taken.cache_clear()
    try:
        assert "file of the firmware" in cnames.refusal("radio")
        assert "<signal.h>" in cnames.refusal("signal")
        assert cnames.refusal("mixer") is None  # not in this firmware
    finally:
        cnames.taken.cache_clear()


@pytest.mark.parametrize("kind", ["/dev/zero", "fifo", "too large"])
def test_a_configuration_that_is_not_a_small_regular_file_is_refused(tmp_path, capsys, kind):
    import os

    if kind == "/dev/zero":
        path = "/dev/zero"
    elif kind == "fifo":
        path = tmp_path / "config.toml"
        os.mkfifo(path)  # opening it would wait for a writer forever
    else:
        path = tmp_path / "config.toml"
        path.write_text(DEFAULT_TEXT + "#" * (2 << 20))
    status = cli.main(["generate", str(path), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert str(path) in err and ("not a regular file" in err or "bytes" in err)
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "old,new,choices",
    [
        ('law = "asmc"', 'law = "pid"', ("asmc", "lqr", "adrc")),
        ('precision = "double"', 'precision = "half"', ("double", "float")),
        ('switching = "sat"', 'switching = "signum"', ("sign", "sat", "tanh")),
    ],
    ids=["law", "precision", "switching"],
)
def test_a_bad_choice_is_refused_naming_every_allowed_value(tmp_path, capsys, old, new, choices):
    """The allowed values are those the README documents for the key."""
    path = tmp_path / "bad.toml"
    path.write_text(_replace(old, new))
    assert cli.main(["generate", str(path), "-o", str(tmp_path / "out")]) == 2
    line = capsys.readouterr().err.strip()
    for choice in choices:
        assert re.search(rf"[\"']{choice}[\"']", line), (choice, line)
    assert "None" not in line


def test_a_name_of_twenty_characters_fits_and_one_more_does_not(tmp_path, capsys):
    """C99 guarantees 31 significant characters of an external identifier, and the longest
    symbol is NAME_initialize (11 more): 20 characters fit, 21 do not."""
    for name, status in (("a" * 20, 0), ("a" * 21, 2)):
        path = tmp_path / f"{len(name)}.toml"
        path.write_text(_replace('name = "asmc"', f'name = "{name}"'))
        assert cli.main(["generate", str(path), "-o", str(tmp_path / name)]) == status, name
    assert "20 characters" in capsys.readouterr().err


@pytest.mark.parametrize("value", [True, False])
def test_explicit_booleans_mean_what_they_say(value):
    cfg = make_config(strict=value, **{"guards.nonfinite": value})
    assert cfg.strict is value and cfg.guards.nonfinite is value


def test_a_name_like_a_command_keeps_its_limits_apart(tmp_path):
    """The law's constants carry the configuration's prefix, so name = "U1" with command limits
    gives the limit U1_U1_min beside the helper U1_min: it generates, compiles, and the step
    clamps U1 to u_max."""
    import numpy as np

    from asmcgen import pipeline

    cfg = make_config(
        name="U1",
        strict=False,
        **{"guards.u_min": [0.0, -1.0, -1.0, -1.0], "guards.u_max": [10.0, 1.0, 1.0, 1.0]},
    )
    _, files = pipeline.generate(cfg)
    code = files["U1.c"]
    assert "U1_U1_min =" in code and "static inline U1_real U1_min(" in code
    _, c = pipeline.c_controller(cfg, tmp_path)
    ref = np.zeros(12)
    ref[0] = 100.0  # far above: the raw thrust exceeds the limit
    u = c.step(np.zeros(8), ref)
    assert u[0] == 10.0 and np.all(np.abs(u[1:]) <= 1.0)


@pytest.mark.parametrize("t, accepted", [(-0.5, False), (0.0, True), (10.0, True), (10.5, False)])
def test_a_waypoint_must_lie_within_the_flight(t, accepted):
    """A waypoint before take-off (t < 0) or after the end of a 10 s flight is refused by name;
    the flight's first and last instants are accepted."""
    row = [t, 1.0, 0.0, 0.0, 0.0]
    scenario = {"name": "tour", "duration": 10.0, "waypoints": [row]}
    if accepted:
        assert make_config(scenario=scenario).scenario.waypoints[0][0] == t
    else:
        with pytest.raises(UserError, match=re.escape("waypoints[0][0]: t = ")):
            make_config(scenario=scenario)


# --- the configuration declared once: each section a dataclass, the file format derived from it --


@section
class _ToyParams(Section):
    """A law section with one key of each kind, declared only here."""

    gain: float = key("1/s, a gain", domain="positive", default=2.5)
    widths: tuple[float, ...] = key("m, per channel", length=4, domain="nonnegative", default=())
    mode: str = key("how it acts", choices=("soft", "hard"), default="soft")
    enabled: bool = key("whether it acts", default=True)
    lambda_: tuple[float, ...] = key("a Python keyword as a key", length=2, name="lambda")


def _toy_law():
    from asmcgen.laws.base import Law

    def never(cfg):
        raise AssertionError("only loaded, never built")

    return Law("toy", "a toy law", _ToyParams, never, never)


def _with_toy(tmp_path, body):
    path = tmp_path / "toy.toml"
    path.write_text(DEFAULT_TEXT + "\n[toy]\n" + body)
    return laws.load_config(path)


def test_a_field_declared_in_a_dataclass_is_a_key_of_the_file_with_its_default(tmp_path):
    """The parser knows a key only from its dataclass field: absent, it takes the field's
    default; given, its value is checked by the field's type, domain, length and choices; the
    file's spelling (`lambda`) differs from the attribute where Python needs it to."""
    with laws.LAWS.temporarily(_toy_law()):
        cfg = laws.with_law(_with_toy(tmp_path, "lambda = [1, 2]\n"), "toy")
        p = cfg.params
        assert p == _ToyParams(gain=2.5, widths=(), mode="soft", enabled=True, lambda_=(1.0, 2.0))
        assert cfg.normalized()["toy"] == {
            "gain": 2.5,
            "widths": (),
            "mode": "soft",
            "enabled": True,
            "lambda": (1.0, 2.0),
        }
        given = _with_toy(tmp_path, 'lambda = [1, 2]\ngain = 4\nmode = "hard"\nenabled = false\n')
        assert given.law_sections["toy"] == _ToyParams(
            gain=4.0, mode="hard", enabled=False, lambda_=(1.0, 2.0)
        )
        for body, needle in (
            ("", "toy.lambda: missing; expected a list of 2 finite numbers (a Python keyword"),
            ("lambda = [1, 2]\ngain = 0\n", "toy.gain: expected a finite positive number, got 0"),
            ("lambda = [1, 2]\nwidths = [1, 2]\n", "toy.widths: expected a list of 4 finite"),
            ("lambda = [1, 2]\nwidths = [0, 0, -1, 0]\n", "toy.widths[2]: expected a finite non"),
            ('lambda = [1, 2]\nmode = "firm"\n', 'toy.mode: expected one of "soft", "hard"'),
            ("lambda = [1, 2]\nenabled = 1\n", "toy.enabled: expected true or false"),
            ("lambda = [1, 2]\ngian = 1\n", "toy.gian: unknown key 'gian' (did you mean 'gain'?)"),
            ("lambda_ = [1, 2]\n", "toy.lambda_: unknown key 'lambda_' (did you mean 'lambda'?)"),
        ):
            with pytest.raises(UserError) as err:
                _with_toy(tmp_path, body)
            assert needle in str(err.value) and "toy.toml" in str(err.value), str(err.value)
    # every shipped section: its keys are its dataclass's fields, in their order
    for cls in (
        TopLevel,
        Vehicle,
        Guards,
        ScenarioSection,
        Motors,
        Tuning,
        *laws.sections().values(),
    ):
        names = [f.name for f in dataclasses.fields(cls) if f.name != "lambda_"]
        assert [k for k in schema(cls) if k != "lambda"] == names, cls


# (where, the change to the shipped default, what the one line says): each check involves more
# than one value (or a range beyond the key's domain) and fires in `load_config`, before any build.
_BETA = "beta_min = [0, 0, 0, 0, 0, 0, 0, 0]\n"
PAIRED = [
    (
        "vehicle",
        _replace("m = 2.33", "m = 2.33\nthrust_max = 2\nthrust_min = 3"),
        "vehicle.thrust_max: 2 is not above thrust_min = 3",
    ),
    (
        "guards",
        _replace("[asmc]", "[guards]\nu_max = [9, 1, 1, 1]\n[asmc]"),
        "guards.u_min: missing; u_min and u_max come together",
    ),
    (
        "guards",
        _replace("[asmc]", "[guards]\nu_min = [0, 1, -1, -1]\nu_max = [9, 1, 1, 1]\n[asmc]"),
        "guards.u_max[1]: 1 is not above u_min[1] = 1",
    ),
    (
        "guards",
        _replace("[asmc]", "[guards]\ncos_floor = 1.5\n[asmc]"),
        "guards.cos_floor: expected 0 (off) or a number in (0, 1), got 1.5",
    ),
    (
        "asmc",
        _replace("lambda =", _BETA + "lambda ="),
        "asmc.beta_max: missing; beta_min and beta_max come together",
    ),
    (
        "asmc",
        _replace("lambda =", _BETA + "beta_max = [1, 1, 1, 1, 1, 1, 1, 0]\nlambda ="),
        "asmc.beta_max[7]: 0 is not above beta_min[7] = 0",
    ),
    (
        "scenario",
        _replace("[vehicle]", "[scenario]\nwindow = [5, 2]\n[vehicle]"),
        "scenario.window: expected 0 <= start < end <= duration = 20, got [5.0, 2.0]",
    ),
    (
        "scenario",
        _replace("[vehicle]", "[scenario]\nduration = 4\nwindow = [1, 5]\n[vehicle]"),
        "scenario.window: expected 0 <= start < end <= duration = 4, got [1.0, 5.0]",
    ),
    (
        "scenario",
        _replace("[vehicle]", '[scenario]\nname = "paper"\n[vehicle]'),
        "scenario.name: 'paper' is the paper's scenario",
    ),
    (
        "motors",
        _replace("[vehicle]", "[motors]\npwm_max = 600\nthrust_k2 = 1e-5\n[vehicle]"),
        "motors.pwm_max: expected a whole number up to 511",
    ),
    (
        "top level",
        _replace("sample_time = 0.001", "sample_time = 1e-6"),
        "sample_time: 1e-06 s is below 1e-05 s",
    ),
    (
        "precision",
        _FLOAT + "\n[guards]\nu_min = [0, -1, -1, -1]\nu_max = [1e39, 1, 1, 1]\n",
        "guards.u_max[0]: 1e+39 overflows a float",
    ),
]


@pytest.mark.parametrize(
    "where,text,needle", PAIRED, ids=[f"{p[0]}-{i}" for i, p in enumerate(PAIRED)]
)
def test_every_paired_check_fires_when_the_file_is_loaded(tmp_path, where, text, needle):
    """`load_config` refuses the file: no build, no design check, is needed to find it."""
    path = tmp_path / "paired.toml"
    path.write_text(text)
    with pytest.raises(UserError) as err:
        laws.load_config(path)
    assert str(err.value).startswith(f"{path}: {needle}") and "\n" not in str(err.value)


def test_a_default_that_depends_on_another_key_is_resolved_when_loaded(tmp_path):
    path = tmp_path / "short.toml"
    path.write_text(_replace("[vehicle]", "[scenario]\nduration = 4\n[vehicle]"))
    assert laws.load_config(path).scenario.window == (2.0, 4.0)  # the second half


def test_the_tuning_section_checks_its_values_when_parsed():
    with pytest.raises(
        UserError, match=r"^in\.toml: tuning\.uncertainty: expected a number below 1, got 1$"
    ):
        parse_section({"uncertainty": 1}, Tuning, "tuning.", "in.toml")
    assert parse_section({}, Tuning, "tuning.", "in.toml") == Tuning()


def test_the_normalized_configuration_spells_keys_as_the_file_does(default_config):
    """The hash stamped into the C covers the file's keys, `lambda` included."""
    asmc = default_config.normalized()["asmc"]
    assert asmc["lambda"] == (1.2, 1.0, 1.0, 1.2) and "lambda_" not in asmc
    assert set(asmc) == set(schema(type(default_config.params)))


def test_the_documented_guard_defaults_and_a_rotor_range_without_motors(tmp_path):
    """The README's defaults of [guards] (nonfinite on, cos_floor 0.1, the floor of Assumption
    2's tilt compensation), and a vehicle with thrust_max but no [motors] (a vehicle with no
    firmware of ours) loads with the rotors' limits."""
    from asmcgen.config import Guards

    assert Guards().cos_floor == 0.1 and Guards().nonfinite is True
    text = DEFAULT_TEXT.replace("Jz = 0.32\n", "Jz = 0.32\nthrust_max = 20.0\n")
    assert "[motors]" not in text
    path = tmp_path / "rotors.toml"
    path.write_text(text)
    cfg = laws.load_config(path)
    assert cfg.motors is None and cfg.vehicle.thrust_max == 20.0
    assert cfg.guards.u_max[0] == 80.0  # 4 rotors at thrust_max


# --- the documented bounds, exactly at the bound ------------------------------------------------

# The largest finite IEEE 754 single (FLT_MAX of <float.h>), written out rather than imported.
_FLOAT32_MAX = (2 - 2**-23) * 2**127


@pytest.mark.parametrize("pwm_max, accepted", [(511, True), (512, False)])
def test_pwm_max_is_accepted_up_to_511_and_refused_above(pwm_max, accepted):
    """README: motors.pwm_max is a whole number in (0, 511], the board's 9-bit speed command."""
    motors = {"pwm_max": pwm_max, "thrust_k2": 1e-5}
    if accepted:
        assert make_config(motors=motors).motors.pwm_max == 511
    else:
        with pytest.raises(UserError, match=re.escape("motors.pwm_max: expected a whole number")):
            make_config(motors=motors)


@pytest.mark.parametrize("pwm_max, accepted", [(1, True), (2, False)])
def test_a_motor_curve_may_reach_the_largest_float_and_not_beyond(pwm_max, accepted):
    """The firmware computes the curve in float: a top thrust of exactly the largest finite
    float is representable, four times it is not."""
    motors = {"pwm_max": pwm_max, "thrust_k2": _FLOAT32_MAX}
    if accepted:
        assert make_config(motors=motors).motors.f_max == _FLOAT32_MAX
    else:
        with pytest.raises(UserError, match=re.escape("a rotor must lift something")):
            make_config(motors=motors)


@pytest.mark.parametrize(
    "duration, window, accepted",
    [
        (0.001, [0.0, 0.001], True),  # one step of sample_time = 0.001 s
        (0.0009, [0.0, 0.0009], False),
        (10000.0, [0.0, 10000.0], True),  # 10^7 steps
        (10000.01, [0.0, 10000.01], False),
    ],
)
def test_a_scenario_takes_one_to_ten_million_steps(duration, window, accepted):
    """A flight of exactly one step, and one of exactly 10^7 steps, at the shipped 1 ms step
    load; a shorter or longer one is refused naming scenario.duration."""
    scenario = {"name": "edge", "duration": duration, "window": window}
    if accepted:
        assert make_config(scenario=scenario).scenario.duration == duration
    else:
        with pytest.raises(UserError, match=re.escape("scenario.duration: ")):
            make_config(scenario=scenario)


def test_two_scenarios_of_one_name_are_refused():
    """`--scenario NAME` picks one: [[scenario]] tables need distinct names."""
    with pytest.raises(UserError, match=re.escape("scenario[2].name: 'a' is also the name of")):
        make_config(scenario=[{"name": "a"}, {"name": "b"}, {"name": "a"}])
    assert [s.name for s in make_config(scenario=[{"name": "a"}, {"name": "b"}]).scenarios] == [
        "a",
        "b",
    ]


@pytest.mark.parametrize("value", [5, "[[0, 1, 0, 0, 0]]", {"t": 0}])
def test_waypoints_that_are_not_a_list_of_rows_are_refused_in_one_line(value):
    with pytest.raises(UserError) as err:
        make_config(scenario={"name": "tour", "waypoints": value})
    assert "scenario.waypoints: expected a list of rows of 5 finite numbers each" in str(err.value)


def test_a_scenario_takes_the_documented_defaults():
    """README, configuration table: name custom, duration 20 s, step, ramp, amplitude and
    frequency 4 zeros each, no waypoints, disturbances of 6 zeros at 6 frequencies of 1 rad/s,
    the window the second half."""
    sc = make_config(scenario={}).scenario
    assert (sc.name, sc.duration, sc.waypoints, sc.window) == ("custom", 20.0, (), (10.0, 20.0))
    for zeros in (sc.step, sc.ramp, sc.amplitude, sc.frequency):
        assert zeros == (0.0, 0.0, 0.0, 0.0)
    assert sc.disturbance == (0.0,) * 6 and sc.disturbance_frequency == (1.0,) * 6


@pytest.mark.parametrize(
    "annotation, keyword",
    [(int, {}), (tuple[float, ...], {}), (tuple[tuple[float, ...], ...], {})],
    ids=["an int", "a list without its length", "rows without their length"],
)
def test_a_key_the_parser_cannot_read_is_refused_when_its_section_is_declared(annotation, keyword):
    """A key is a float, a bool, a str, a list of `length` floats or rows of `length` floats:
    anything else is a programming error, found when the schema is derived."""
    cls = type("_Odd", (Section,), {"__annotations__": {"x": annotation}, "x": key("odd")})
    with pytest.raises(AssertionError, match="_Odd.x"):
        schema(section(cls))


def test_a_configuration_of_exactly_one_mebibyte_loads_and_one_byte_more_does_not(tmp_path):
    """README: a file over 1 MiB is refused. One of 2^20 bytes is read to its last byte: it
    ends in the [asmc] key `switching = "tanh"`, which a shorter read would cut into invalid
    TOML."""
    body = _replace('switching = "sat"', "") + "\n"
    tail = 'switching = "tanh"'
    for size, status in ((1 << 20, 0), ((1 << 20) + 1, 2)):
        pad = size - len((body + tail).encode()) - 2
        path = tmp_path / f"{size}.toml"
        path.write_text(body + "#" + "x" * pad + "\n" + tail)
        assert path.stat().st_size == size
        if status == 0:
            assert laws.load_config(path).params.switching == "tanh"
        else:
            with pytest.raises(UserError, match=f"{size} bytes; a configuration is at most"):
                laws.load_config(path)


def test_a_motor_curve_that_lifts_half_a_newton_is_accepted():
    """A rotor must lift something: any positive top thrust, a small one included."""
    m = make_config(motors={"pwm_max": 100, "thrust_k2": 5e-5}).motors
    assert m.f_max == pytest.approx(0.5, rel=1e-15)


def test_the_hash_covers_guards_scenarios_and_motors():
    """README: the SHA-256 is that of every resolved value; a change to any section of the file
    changes it, and the normalized guards are the documented defaults."""
    base = make_config()
    assert base.normalized()["guards"] == {
        "nonfinite": True,
        "cos_floor": 0.1,
        "u_min": (),
        "u_max": (),
    }
    variants = [
        make_config(**{"guards.cos_floor": 0.2}),
        make_config(scenario={"name": "hover"}),
        make_config(scenario={"name": "hover", "duration": 10.0}),
        make_config(scenario=[{"name": "hover"}, {"name": "climb"}]),
        make_config(motors={"pwm_max": 500, "thrust_k2": 1e-5}),
        make_config(motors={"pwm_max": 400, "thrust_k2": 1e-5}),
    ]
    hashes = {c.sha256() for c in [base, *variants]}
    assert len(hashes) == 1 + len(variants)
    own = variants[2].normalized()["scenario"]
    assert own["name"] == "hover" and own["duration"] == 10.0 and own["window"] == (5.0, 10.0)
    assert [s["name"] for s in variants[3].normalized()["scenario"]] == ["hover", "climb"]
    assert variants[5].normalized()["motors"] == {
        "pwm_max": 400.0,
        "thrust_k2": 1e-5,
        "thrust_k1": 0.0,
    }


# The smallest normal IEEE 754 single (FLT_MIN of <float.h>).
_FLOAT32_MIN = 2.0**-126


@pytest.mark.parametrize(
    "step, accepted", [(1e-5, True), (0.99e-5, False), (0.1, True), (0.1001, False)]
)
def test_sample_time_is_accepted_from_10_microseconds_to_a_tenth_of_a_second(step, accepted):
    """The bounds of sample_time, each accepted exactly: a 100 kHz loop and a 10 Hz one."""
    if accepted:
        assert make_config(sample_time=step).sample_time == step
    else:
        with pytest.raises(UserError, match=re.escape("sample_time: ")):
            make_config(sample_time=step)


def test_thrust_min_must_be_below_thrust_max_not_equal_to_it():
    """README: vehicle.thrust_min is below thrust_max."""
    with pytest.raises(UserError, match=re.escape("thrust_max: 2 is not above thrust_min = 2")):
        make_config(**{"vehicle.thrust_max": 2.0, "vehicle.thrust_min": 2.0})
    v = make_config(**{"vehicle.thrust_max": 2.0, "vehicle.thrust_min": 1.999}).vehicle
    assert (v.thrust_min, v.thrust_max) == (1.999, 2.0)


def test_vehicle_and_top_level_keys_take_their_documented_defaults():
    """README: Jr 6e-5 kg m^2, kf 3.13e-5 N/(rad/s)^2, no rotor range (thrust_max absent,
    thrust_min 0), strict true."""
    cfg = make_config()
    v = cfg.vehicle
    assert (v.Jr, v.kf, v.thrust_min) == (6e-5, 3.13e-5, 0.0)
    assert not v.has_rotor_range and cfg.guards.u_min == () and cfg.strict is True


def test_a_window_of_no_length_is_refused():
    """README: scenario.window is 0 <= start < end <= duration."""
    with pytest.raises(UserError, match=re.escape("scenario.window: expected 0 <= start < end")):
        make_config(scenario={"name": "w", "window": [5.0, 5.0]})


@pytest.mark.parametrize("rows, accepted", [(256, True), (257, False)])
def test_a_scenario_lists_at_most_256_waypoints(rows, accepted):
    """README: at most 256 waypoints, t strictly increasing within the flight."""
    table = [[20.0 * j / 256, 0.0, 0.0, 0.0, 0.0] for j in range(rows)]
    scenario = {"name": "tour", "waypoints": table}
    if accepted:
        assert len(make_config(scenario=scenario).scenario.waypoints) == 256
    else:
        with pytest.raises(UserError, match=re.escape("waypoints: 257 rows, at most 256")):
            make_config(scenario=scenario)


def test_waypoint_times_must_strictly_increase_and_the_message_names_the_previous_one():
    rows = [[1.0, 0, 0, 0, 0], [2.0, 1, 0, 0, 0], [3.0, 1, 0, 0, 0]]
    assert make_config(scenario={"name": "tour", "waypoints": rows}).scenario.waypoints[2][0] == 3
    for t in (2.0, 1.5):
        bad = [rows[0], rows[1], [t, 1, 0, 0, 0], [4.0, 1, 0, 0, 0]]
        with pytest.raises(UserError) as err:
            make_config(scenario={"name": "tour", "waypoints": bad})
        assert (
            f"scenario.waypoints[2][0]: t = {t:g} s is not after the previous waypoint's 2 s"
            in str(err.value)
        )


@pytest.mark.parametrize("off, accepted", [(5e-5, True), (2e-4, False)])
def test_thrust_max_agrees_with_the_motor_curve_within_1e_4_relative(off, accepted):
    """README: with [motors], vehicle.thrust_max must be the curve at pwm_max within 1e-4,
    relative: here the curve gives 2.5 N at PWM 500."""
    changes = {
        "motors": {"pwm_max": 500, "thrust_k2": 1e-5},
        "vehicle.thrust_max": 2.5 * (1 + off),
    }
    if accepted:
        assert make_config(**changes).vehicle.thrust_max == 2.5 * (1 + off)
    else:
        with pytest.raises(UserError, match=re.escape("is not the [motors] curve's 2.5 N")):
            make_config(**changes)


def test_a_motor_coefficient_may_be_the_smallest_normal_float():
    m = make_config(motors={"pwm_max": 511, "thrust_k2": _FLOAT32_MIN}).motors
    assert m.thrust_k2 == _FLOAT32_MIN
    with pytest.raises(UserError, match=re.escape("motors.thrust_k2: ")):
        make_config(motors={"pwm_max": 511, "thrust_k2": _FLOAT32_MIN / 2})


def test_with_float_precision_the_extremes_of_a_normal_float_are_accepted():
    """README: with precision = "float" every number is 0 or of magnitude in [FLT_MIN,
    FLT_MAX]; both ends are normal floats."""
    gamma = [_FLOAT32_MIN, 0.005, 3.2, 10, 3.2, 15, 220, 1]
    cfg = make_config(
        precision="float",
        **{
            "asmc.gamma": gamma,
            "guards.u_min": [0.0, -1.0, -1.0, -_FLOAT32_MAX],
            "guards.u_max": [_FLOAT32_MAX, 1.0, 1.0, 1.0],
        },
    )
    assert cfg.params.gamma[0] == _FLOAT32_MIN and cfg.guards.u_max[0] == _FLOAT32_MAX


def test_a_misspelt_key_gets_one_suggestion():
    """`Jxy` is close to both Jx and Jy: the message suggests one key, the closest first."""
    with pytest.raises(UserError) as err:
        make_config(**{"vehicle.Jxy": 0.16})
    assert str(err.value).count("did you mean") == 1, str(err.value)
    assert "(did you mean 'J" in str(err.value)


def test_a_keys_options_are_named_in_its_declaration():
    """`key(doc, default=..., length=..., ...)`: only the doc is positional, so a declaration
    reads as the documentation does and a default cannot be taken for a length."""
    with pytest.raises(TypeError):
        key("m, a length", 4)
    f = dataclasses.fields(
        section(
            type("_One", (Section,), {"__annotations__": {"x": float}, "x": key("s", default=1.0)})
        )
    )[0]
    assert f.default == 1.0


_LISTS = {
    "step": 4,
    "ramp": 4,
    "amplitude": 4,
    "frequency": 4,
    "disturbance": 6,
    "disturbance_frequency": 6,
    "window": 2,
    "bounds": 4,
}


@pytest.mark.parametrize("name, length", _LISTS.items(), ids=list(_LISTS))
def test_a_scenario_list_has_its_documented_length(name, length):
    """README: the reference terms 4 numbers each (z, phi, theta, psi), the disturbances 6
    (x, y, z, phi, theta, psi), the window 2, the bounds 4; one more or one fewer is refused."""
    value = [0.5 + j for j in range(length)]
    if name == "window":
        value = [1.0, 2.0]
    sc = make_config(scenario={"name": "lists", name: value}).scenario
    assert getattr(sc, name) == tuple(value)
    for wrong in (value[:-1], value + [0.5]):
        with pytest.raises(UserError, match=re.escape(f"scenario.{name}: expected a list of")):
            make_config(scenario={"name": "lists", name: wrong})
