"""The lane loop (W vehicles in lockstep, structure of arrays) against the one-vehicle-at-a-time
batch loop, the second implementation of the same closed loop: the scalar lanes exactly, the
vector lanes identical from call to call and within a measured tolerance, with the same runs
diverging at the same sample."""

import errno
import re
import shutil
import subprocess

import numpy as np
import pytest

from asmcgen import batch, montecarlo, pipeline
from asmcgen.build import host_command
from asmcgen.errors import UserError

from conftest import make_config, run_cli

REF = montecarlo.SCENARIOS["paper"].reference(0.0)
BOUNDS = np.array(montecarlo.DIVERGENCE)
MANGLING = {"sse2": "bN2", "avx2": "dN4", "avx512": "eN8"}  # the x86-64 vector ABI's names
VECTOR = [
    isa
    for isa in ("sse2", "avx2", "avx512")
    if isa in batch.ISAS and batch.ISAS[isa][2] in batch.cpu_flags()
]


def _runs(cfg, n, seed):
    """n sampled runs (n not a multiple of any lane width), the last one violently disturbed
    so that it diverges part way."""
    vehicles, dist = montecarlo.sample(cfg, montecarlo.Campaign(n, 1.0, seed=seed, spread=0.5))
    dist[-1, :, 0] = 1e4
    return vehicles, dist


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    cfg = make_config()
    work = tmp_path_factory.mktemp("lanes")
    vehicles, dist = _runs(cfg, 21, 5)
    scalar = batch.BatchRunner(batch.sources(cfg, "paper", 1, "off"), work)
    reference = scalar.run(1000, 300, vehicles, dist, REF, BOUNDS, loop="batch")
    assert reference[-1, 16] == 1 and reference[-1, 17] < 1000  # the last run diverges
    assert reference[:-1, 16].sum() == 0
    return cfg, work, vehicles, dist, scalar, reference


def test_scalar_lanes_are_bit_identical_to_the_batch_loop(cases):
    _, _, vehicles, dist, scalar, reference = cases
    np.testing.assert_array_equal(scalar.run(1000, 300, vehicles, dist, REF, BOUNDS), reference)


def test_scalar_lanes_of_the_rigid_plant_and_of_an_unguarded_law(tmp_path):
    cfg = make_config()
    vehicles, _ = _runs(cfg, 5, 6)
    dist = np.tile([1.0, 1.0, 0.3], (5, 6, 1))
    r = batch.BatchRunner(batch.sources(cfg, "rigid", 1, "off"), tmp_path)
    np.testing.assert_array_equal(
        r.run(500, 100, vehicles, dist, REF, BOUNDS),
        r.run(500, 100, vehicles, dist, REF, BOUNDS, loop="batch"),
    )
    cfg = make_config(**{"guards.nonfinite": False, "guards.cos_floor": 0.0})
    vehicles, dist = _runs(cfg, 5, 7)
    r = batch.BatchRunner(batch.sources(cfg, "paper", 2, "off"), tmp_path)
    np.testing.assert_array_equal(
        r.run(500, 100, vehicles, dist, REF, BOUNDS),
        r.run(500, 100, vehicles, dist, REF, BOUNDS, loop="batch"),
    )


@pytest.mark.skipif(not VECTOR, reason="no x86-64 vector unit")
@pytest.mark.parametrize("isa", VECTOR)
def test_vector_lanes_agree_with_the_scalar_loop(cases, isa):
    cfg, work, vehicles, dist, _, reference = cases
    r = batch.BatchRunner(batch.sources(cfg, "paper", 1, isa), work)
    symbols = subprocess.run(["nm", "-D", str(r.library)], capture_output=True, text=True).stdout
    assert re.search(rf"_ZGV{MANGLING[isa]}v_cos", symbols)  # vectorized: libmvec's cos
    out = r.run(1000, 300, vehicles, dist, REF, BOUNDS)
    np.testing.assert_array_equal(
        r.run(1000, 300, vehicles[::-1], dist[::-1], REF, BOUNDS), out[::-1]
    )  # a run's figures do not depend on its lane
    np.testing.assert_array_equal(out[:, 16:], reference[:, 16:])  # diverged, steps flown
    ok = reference[:, 16] == 0
    scale = np.maximum(np.abs(reference[ok]), 1e-300)
    rel = np.abs(out[ok] - reference[ok]) / scale
    print(f"{isa}: max relative difference from the scalar loop {rel.max():.3g}")
    assert rel.max() <= 1e-9


def test_a_choice_this_machine_cannot_run_is_refused():
    assert batch.resolve_simd("off") == "off"
    assert batch.resolve_simd("auto") in batch.ISAS
    with pytest.raises(UserError, match="--simd 'neon'"):
        batch.resolve_simd("neon")


def test_montecarlo_refuses_an_unknown_simd_choice_in_one_line(tmp_path):
    proc = run_cli(
        "montecarlo", "--runs", 8, "--duration", 12, "--simd", "neon", "--out", tmp_path / "r.npz"
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "--simd 'neon'" in proc.stderr
    assert not (tmp_path / "r.npz").exists()


def test_noisy_runs_fly_the_one_vehicle_loop(cases):
    """The lane loop has no noise generator: with measurement noise the runner flies the
    one-vehicle-at-a-time loop, whose noise streams the campaigns record."""
    _, _, vehicles, dist, scalar, reference = cases
    sigma = np.full(8, 1e-3)
    noisy = scalar.run(1000, 300, vehicles[:4], dist[:4], REF, BOUNDS, sigma, 7)
    np.testing.assert_array_equal(
        noisy, scalar.run(1000, 300, vehicles[:4], dist[:4], REF, BOUNDS, sigma, 7, loop="batch")
    )
    assert not np.array_equal(noisy, reference[:4])


@pytest.mark.parametrize("isa", ["sse2", "avx2", "avx512"])
def test_an_instruction_set_is_refused_where_the_cpu_lacks_it_or_is_not_x86(monkeypatch, isa):
    """On x86-64 a CPU without the set's flag cannot run its lanes; on another architecture no
    x86 set runs, whatever /proc/cpuinfo says."""
    need = batch.ISAS[isa][2]
    monkeypatch.setattr(batch.platform, "machine", lambda: "x86_64")
    monkeypatch.setattr(batch, "cpu_flags", lambda: {"fpu", "sse"})
    with pytest.raises(UserError, match=f"--simd {isa}: this machine has no {need}"):
        batch.resolve_simd(isa)
    monkeypatch.setattr(batch, "cpu_flags", lambda: {need})
    assert batch.resolve_simd(isa) == isa
    monkeypatch.setattr(batch.platform, "machine", lambda: "aarch64")
    with pytest.raises(UserError, match=f"--simd {isa}: this machine has no {need}"):
        batch.resolve_simd(isa)


X86_FLAGS = (
    "fpu vme de pse tsc msr pae mce cx8 apic sep mtrr pge mca cmov pat pse36 clflush mmx fxsr "
    "sse sse2 ht syscall nx lm"
)
X86_CPUINFO = (
    f"processor\t: 0\nvendor_id\t: GenuineIntel\nflags\t\t: {X86_FLAGS}\nbogomips\t: 4800.00\n\n"
    f"processor\t: 1\nvendor_id\t: GenuineIntel\nflags\t\t: {X86_FLAGS}\n"
)
# An aarch64 kernel's /proc/cpuinfo: its CPU flags are the `Features` line, and none is x86's.
ARM_CPUINFO = """processor\t: 0
BogoMIPS\t: 108.00
Features\t: fp asimd evtstrm crc32 cpuid
CPU implementer\t: 0x41
CPU architecture: 8
CPU variant\t: 0x0
CPU part\t: 0xd08
CPU revision\t: 3
"""


def test_cpu_flags_are_the_flags_line_and_none_without_one(monkeypatch, tmp_path):
    """The flags of x86's `flags` line; no flags at all (an empty set, which the instruction
    set choice then reads) from a cpuinfo without that line, or from none at all."""
    info = tmp_path / "cpuinfo"
    monkeypatch.setattr(batch, "CPUINFO", info)
    info.write_text(X86_CPUINFO)
    flags = batch.cpu_flags()
    assert flags == set(X86_FLAGS.split()) and "sse2" in flags and "avx2" not in flags
    for text in (ARM_CPUINFO, ""):
        info.write_text(text)
        assert batch.cpu_flags() == set()
    info.unlink()
    assert batch.cpu_flags() == set()


@pytest.mark.parametrize("text", [X86_CPUINFO, ARM_CPUINFO, None], ids=["x86", "arm", "none"])
def test_an_x86_machine_without_vector_flags_runs_the_scalar_lanes(monkeypatch, tmp_path, text):
    """`auto` picks the widest set whose flag the CPU lists: SSE2 from the flags line above; on
    x86-64 without a flags line (or without /proc/cpuinfo), the portable scalar lanes, and an
    explicit vector choice is refused in words rather than failing on the flags."""
    info = tmp_path / "cpuinfo"
    if text is not None:
        info.write_text(text)
    monkeypatch.setattr(batch, "CPUINFO", info)
    monkeypatch.setattr(batch.platform, "machine", lambda: "x86_64")
    if text is X86_CPUINFO:
        assert batch.machine_isa() == "sse2" and batch.resolve_simd("auto") == "sse2"
        with pytest.raises(UserError, match="--simd avx2: this machine has no avx2"):
            batch.resolve_simd("avx2")
        return
    assert batch.machine_isa() == "off" and batch.resolve_simd("auto") == "off"
    with pytest.raises(UserError, match="--simd sse2: this machine has no sse2"):
        batch.resolve_simd("sse2")


def test_a_runner_builds_into_a_cache_folder_whose_parents_do_not_exist_yet(tmp_path):
    """The cache folder of a campaign is made with its parents, holds the library alone once
    it is built (the build's own folder is removed), and the library flies."""
    cfg = make_config()
    work = tmp_path / "cache" / "runners" / "asmc"
    r = batch.BatchRunner(batch.sources(cfg, "paper", 1, "off"), work)
    assert r.library.parent == work and sorted(work.iterdir()) == [r.library]
    vehicles, dist = _runs(cfg, 2, 8)
    out = r.run(200, 0, vehicles[:1], dist[:1] * 0, REF, BOUNDS)
    assert out[0, 16] == 0 and out[0, 17] == 200  # flown to the end, not diverged


def test_a_build_folder_the_file_system_will_not_remove_leaves_a_working_runner(
    monkeypatch, tmp_path
):
    """Where the file system refuses to remove the build's own folder (an NFS cache holding a
    file open), the folder stays behind and the runner built in it still loads and flies; the
    next runner of the same sources loads the library without building it again."""

    def refusing(path, ignore_errors=False, **kw):
        if ignore_errors:
            return
        raise OSError(errno.EBUSY, "Device or resource busy", str(path))

    monkeypatch.setattr(shutil, "rmtree", refusing)
    cfg = make_config()
    src = batch.sources(cfg, "paper", 1, "off")
    r = batch.BatchRunner(src, tmp_path)
    left = sorted(p.name for p in tmp_path.iterdir() if p != r.library)
    assert len(left) == 1 and left[0].startswith(".build-"), left
    vehicles, dist = _runs(cfg, 2, 8)
    out = r.run(200, 0, vehicles[:1], dist[:1] * 0, REF, BOUNDS)
    assert out[0, 16] == 0 and out[0, 17] == 200
    again = batch.BatchRunner(src, tmp_path)
    assert again.library == r.library and len(list(tmp_path.iterdir())) == 2
    np.testing.assert_array_equal(again.run(200, 0, vehicles[:1], dist[:1] * 0, REF, BOUNDS), out)


class _Calls:
    """A runner's library, recording which of its functions are called."""

    def __init__(self, lib):
        self.lib, self.called = lib, []

    def __getattr__(self, name):
        self.called.append(name)
        return getattr(self.lib, name)


def test_the_lane_loop_flies_unless_there_is_noise_or_the_batch_loop_is_asked_for(cases, tmp_path):
    """Sources with a lane loop fly it; with measurement noise, or loop="batch", the runner
    flies the one-vehicle loop, as it always does for sources without lanes. Both give the
    same figures, a run of no samples included (no final error: NaN)."""
    cfg, _, vehicles, dist, scalar, reference = cases
    plain = batch.BatchRunner(batch.sources(cfg), tmp_path)
    sigma = np.full(8, 1e-3)
    for runner, kwargs, loop in (
        (scalar, {}, "lanes"),
        (scalar, {"loop": "batch"}, "batch"),
        (scalar, {"sigma": sigma}, "batch"),
        (plain, {}, "batch"),
        (plain, {"loop": "batch"}, "batch"),
    ):
        runner.lib = _Calls(runner.lib)
        try:
            out = runner.run(1000, 300, vehicles[:3], dist[:3], REF, BOUNDS, **kwargs)
            assert runner.lib.called == [f"{cfg.name}_{loop}"], (kwargs, runner.lib.called)
        finally:
            runner.lib = runner.lib.lib
        if "sigma" not in kwargs:
            np.testing.assert_array_equal(out, reference[:3])
    for runner in (scalar, plain):
        none = runner.run(-1, 0, vehicles[:2], dist[:2], REF, BOUNDS)
        assert np.all(np.isnan(none[:, 4:8])) and np.all(none[:, :4] == 0), none
        assert np.all(none[:, 8:] == 0), none


def test_the_cache_key_covers_every_file_and_the_compiler_flags():
    """Runners share a cache folder by key: sources that differ in a file's text, a file's
    name, an extra file or the instruction set they are compiled for never share a library."""
    files = {"a_batch.c": "int a;\n", "a.h": "int b;\n"}
    key = batch.Sources("a", files, "off").key()
    assert key == batch.Sources("a", dict(files), "off").key()
    others = [
        batch.Sources("a", {**files, "a.h": "int c;\n"}, "off"),
        batch.Sources("a", {"b_batch.c": "int a;\n", "a.h": "int b;\n"}, "off"),
        batch.Sources("a", {**files, "a_lanes.c": "int d;\n"}, "off"),
        batch.Sources("a", files, "sse2"),
        batch.Sources("a", files, None),
    ]
    keys = [s.key() for s in others]
    assert key not in keys and len(set(keys)) == len(keys)
    assert re.fullmatch(r"[0-9a-f]{64}", key)  # the whole SHA-256


# x86-64 vector registers: SSE2's xmm hold 128 bits, AVX2's ymm 256, AVX-512's zmm 512
REGISTER_BITS = {"sse2": 128, "avx2": 256, "avx512": 512}


@pytest.mark.parametrize("isa", sorted(REGISTER_BITS))
def test_each_instruction_set_flies_as_many_vehicles_as_its_registers_hold_doubles(isa, tmp_path):
    """A lane group is one vector register of doubles, and its lane loop compiles (on any
    x86-64 host, whether or not this CPU runs it) to calls of libmvec's cos of that width."""
    lanes = REGISTER_BITS[isa] // 64
    assert batch.ISAS[isa][0] == lanes and batch.ISAS["off"][0] == 1
    cfg = make_config()
    program, _ = pipeline.generate(cfg)
    source = tmp_path / "lanes.c"
    source.write_text(batch.lanes_source(cfg, program, "paper", 1, isa))
    obj = tmp_path / "lanes.o"
    flags = batch.Sources(cfg.name, {}, isa).flags()
    cmd = host_command(["-c", str(source)], str(obj), flags=flags)
    subprocess.run([c for c in cmd if c != "-lm"], check=True)  # compiled, not linked
    symbols = subprocess.run(["nm", str(obj)], capture_output=True, text=True).stdout
    assert re.search(rf"_ZGV{MANGLING[isa]}v_cos", symbols), symbols  # W lanes of cos
