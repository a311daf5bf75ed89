"""The AR.Drone 2.0 target: the shipped configuration's sampled loop is stable, the firmware
cross-compiles -Werror clean and static for both ARM ABIs, the generated CMake files build it, and
the ARM build, under qemu-arm, flies the plant exactly as the host build does (PIL)."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

from asmcgen import cflags, firmware, flags_mk, laws
from asmcgen.config import shipped_config_path
from asmcgen.targets import TARGETS

from conftest import ROOT, make_config, run_cli


def _nominal_betas(v):
    return (v.m, v.Jx / v.L, v.Jy / v.L, v.Jz / v.f)  # beta1, beta3, beta5, beta7 (Sec. 3)


def test_shipped_drone_gains_contract_at_200_hz_where_the_papers_diverge():
    """The sampled sliding dynamics of channel i contract by 1 - Ts k_i / beta_i per step."""
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    assert cfg.sample_time <= 1 / 200 and cfg.precision == "float"
    for k, beta in zip(cfg.params.k, _nominal_betas(cfg.vehicle)):
        assert abs(1 - cfg.sample_time * k / beta) < 0.6
    paper = make_config()  # Tables 1-2
    assert 1 - 0.005 * paper.params.k[0] / paper.vehicle.m < -1


@pytest.fixture(scope="module")
def arm_builds(tmp_path_factory):
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    return {
        t: firmware.build(cfg, t, tmp_path_factory.mktemp(t))
        for t in ("ardrone2", "ardrone2-armel")
    }


@pytest.mark.parametrize("target", ["ardrone2", "ardrone2-armel"])
def test_firmware_is_a_static_arm_binary(arm_builds, target):
    b = arm_builds[target]
    header = subprocess.run(
        [b.target.tool("readelf"), "-h", "-l", str(b.binary)],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "Machine:                           ARM" in header
    assert "INTERP" not in header and "DYNAMIC" not in header  # no loader, no shared libs
    flags = "hard-float ABI" if target == "ardrone2" else "soft-float ABI"
    assert flags in header
    out = subprocess.run(b.command("--bench", "100"), capture_output=True, text=True, check=True)
    assert out.stdout.startswith("bench 100 steps")


def test_arm_and_host_builds_compute_the_same(arm_builds, tmp_path):
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    host = firmware.build(cfg, "host", tmp_path)
    outs = {
        subprocess.run(
            b.command("--bench", "3000"), capture_output=True, text=True, check=True
        ).stdout
        for b in (host, *arm_builds.values())
    }
    assert len(outs) == 1, outs  # the checksum of 3000 steps' commands, bit for bit


def test_sizes_stack_and_instructions_are_measured(arm_builds):
    b = arm_builds["ardrone2"]
    assert 0 < b.controller_text() < 4096 < b.firmware_text()
    assert 0 < b.step_stack() <= 512
    hf, el = b.instructions_per_step(), arm_builds["ardrone2-armel"].instructions_per_step()
    assert 50 < hf < el  # armel's libm emulates its float math in double soft-float


def test_build_command_reports_the_figures(tmp_path):
    proc = run_cli("build", "--target", "ardrone2", "-o", tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "ardrone2" / "asmc-firmware").is_file()
    for what in (
        ".text of the controller",
        ".text of the firmware",
        "stack of ardrone2_step",
        "instructions per controller step",
    ):
        assert what in proc.stdout


def test_cppcheck_finds_nothing():
    cfg = laws.load_config(shipped_config_path("ardrone2"))
    files = [str(p) for p in (ROOT / "firmware_stub").glob("*.c")]
    files += [str(p) for p in (ROOT / "generated").glob("*/*.c")]
    proc = subprocess.run(
        [
            "cppcheck",
            "--enable=warning,style,performance,portability",
            "--error-exitcode=1",
            "--inline-suppr",
            "--quiet",
            "--std=c99",
            "-DCONTROLLER=ardrone2_",
            "-DCONTROLLER_UPPER=ARDRONE2_",
            '-DCONTROLLER_HEADER="ardrone2.h"',
            *firmware.motor_defines(cfg),
            f"-I{ROOT / 'generated' / 'ardrone2'}",
            *files,
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is installed by ./setup.sh")
def test_generated_cmake_files_cross_compile_the_controller(tmp_path):
    src = ROOT / "generated" / "ardrone2"
    subprocess.run(
        [
            "cmake",
            f"-DCMAKE_TOOLCHAIN_FILE={src / 'toolchain-ardrone2.cmake'}",
            "-S",
            str(src),
            "-B",
            str(tmp_path),
        ],
        check=True,
        capture_output=True,
    )
    subprocess.run(["cmake", "--build", str(tmp_path)], check=True, capture_output=True)
    objdump = subprocess.run(
        [TARGETS["ardrone2"].tool("objdump"), "-d", str(tmp_path / "libardrone2.a")],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert "ardrone2_step" in objdump and "vmul.f32" in objdump


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is installed by ./setup.sh")
def test_each_arm_target_generates_its_own_toolchain_file(tmp_path):
    """`generate --target ardrone2-armel` writes that target's toolchain file, and CMake builds
    the controller with it for the drone's soft-float calling convention."""
    cfg = shipped_config_path("ardrone2")
    assert run_cli("generate", cfg, "--target", "ardrone2-armel", "-o", tmp_path).returncode == 0
    src = tmp_path / "ardrone2"
    assert sorted(p.name for p in src.iterdir()) == [
        "CMakeLists.txt",
        "Makefile",
        "ardrone2.c",
        "ardrone2.h",
        "toolchain-ardrone2-armel.cmake",
    ]
    assert (src / "ardrone2.c").read_text() == (ROOT / "generated/ardrone2/ardrone2.c").read_text()
    build = tmp_path / "build"
    toolchain = f"-DCMAKE_TOOLCHAIN_FILE={src / 'toolchain-ardrone2-armel.cmake'}"
    subprocess.run(
        ["cmake", toolchain, "-S", str(src), "-B", str(build)], check=True, capture_output=True
    )
    subprocess.run(["cmake", "--build", str(build)], check=True, capture_output=True)
    armel = TARGETS["ardrone2-armel"]
    subprocess.run([armel.tool("ar"), "x", str(build / "libardrone2.a")], cwd=build, check=True)
    (obj,) = build.glob("*.o")
    attributes = subprocess.run(
        [armel.tool("readelf"), "-A", str(obj)], capture_output=True, text=True, check=True
    ).stdout
    # the Cortex-A8's VFPv3 for the arithmetic, the core registers for float arguments (softfp)
    assert 'Tag_CPU_name: "7-A"' in attributes and "Tag_FP_arch: VFPv3" in attributes
    assert "Tag_ABI_VFP_args" not in attributes


def test_pil_agrees_tick_by_tick_and_tracks():
    proc = run_cli("pil")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "PIL passed" in proc.stdout
    assert "ticks with bit-identical commands: 4001 of 4001" in proc.stdout


# Every way a program can touch the OS, wait or tell the time that the firmware might call
# directly (libc wrappers); only the platform layer may reference any of them.
OS_CALLS = {
    "open",
    "open64",
    "openat",
    "close",
    "read",
    "write",
    "ioctl",
    "poll",
    "ppoll",
    "select",
    "pselect",
    "epoll_wait",
    "fcntl",
    "fcntl64",
    "flock",
    "lockf",
    "tcgetattr",
    "tcsetattr",
    "cfsetispeed",
    "cfsetospeed",
    "cfmakeraw",
    "clock_gettime",
    "clock_nanosleep",
    "nanosleep",
    "usleep",
    "sleep",
    "time",
    "gettimeofday",
    "alarm",
    "setitimer",
    "timer_create",
    "signal",
    "sigaction",
    "pthread_create",
    "mmap",
    "__clock_gettime64",
    "__clock_nanosleep_time64",
    "__ioctl_time64",
    "__poll_chk",
}
# What only platform_linux.c may call, and what it does call (platform.h lists the same).
PLATFORM_CALLS = {
    "open",
    "close",
    "read",
    "write",
    "ioctl",
    "poll",
    "flock",
    "tcgetattr",
    "tcsetattr",
    "cfsetispeed",
    "cfsetospeed",
    "cfmakeraw",
    "clock_gettime",
    "clock_nanosleep",
    "sigaction",
}


def _undefined(b, obj):
    out = subprocess.run(
        [b.target.tool("nm"), "-u", str(obj)], capture_output=True, text=True, check=True
    ).stdout.split()
    return {s for s in out if s != "U"}


def test_only_the_platform_layer_calls_the_os(arm_builds):
    b = arm_builds["ardrone2"]
    objs = {o.stem: o for o in b.objects()}
    platform = Path(b.target.platform).stem  # the platform file the target names
    assert platform == "platform_linux" and platform in objs and len(objs) > 10
    for name, obj in objs.items():
        calls = _undefined(b, obj) & OS_CALLS
        if name == platform:
            assert calls == PLATFORM_CALLS, calls ^ PLATFORM_CALLS
        else:
            assert not calls, (name, calls)


SHIM = r"""
#include <time.h>
/* a virtual clock: every reading 1 ms after the one before; sleeping returns at once */
static long long fake_ns = 0;
int __wrap_clock_gettime(clockid_t c, struct timespec *t)
{
    (void)c;
    fake_ns += 1000000;
    t->tv_sec = (time_t)(fake_ns / 1000000000);
    t->tv_nsec = (long)(fake_ns % 1000000000);
    return 0;
}
int __wrap_clock_nanosleep(clockid_t c, int f, const struct timespec *r, struct timespec *m)
{
    (void)c; (void)f; (void)m;
    long long target = (long long)r->tv_sec * 1000000000 + r->tv_nsec;
    if (target > fake_ns) fake_ns = target;
    return 0;
}
"""


@pytest.mark.parametrize("target", ["host", "ardrone2"])
def test_relink_wrapped_puts_a_shim_under_the_same_objects(arm_builds, tmp_path, target):
    b = (
        arm_builds[target]
        if target in arm_builds
        else firmware.build(
            laws.load_config(shipped_config_path("ardrone2")), "host", tmp_path / "host"
        )
    )
    (tmp_path / "shim.c").write_text(SHIM)
    shim = tmp_path / "shim.o"
    subprocess.run(
        [b.target.cc, *b.target.cflags, "-c", str(tmp_path / "shim.c"), "-o", str(shim)], check=True
    )
    out = firmware.relink_wrapped(
        b, [shim], tmp_path / "wrapped", wrapped=("clock_gettime", "clock_nanosleep")
    )
    # 10 s of loop on the shim's clock: it returns at once, and the loop saw virtual time
    line = subprocess.run(
        [*b.target.emulator, str(out), "--loop-test", "2000"],
        capture_output=True,
        text=True,
        check=True,
        timeout=20,
    ).stdout.split()
    elapsed = float(line[line.index("elapsed") + 1])
    assert elapsed == pytest.approx(10.0, abs=0.01)
    assert int(line[line.index("overruns") + 1]) == 0
    assert b.binary.is_file() and out != b.binary  # the shipped binary is untouched


# The files that spell the project's flags from cflags.py rather than on their own.
GENERATED_FLAGS = ("firmware_stub/flags.mk",)


def test_the_warning_flags_are_spelled_only_in_cflags():
    """Every build takes its warnings from asmcgen/cflags.py: no other file of the code (Python,
    C, templates, Makefiles, scripts) spells one. Documentation and the tests' expectations are
    not builds; generated files are checked fresh (below, and by `make check`)."""
    tracked = subprocess.run(
        ["git", "-C", str(ROOT), "ls-files"], capture_output=True, text=True, check=True
    ).stdout.split()
    pattern = re.compile("|".join(rf"(?<![\w-]){re.escape(w)}(?![\w-])" for w in cflags.C_WARNINGS))
    code = [
        f
        for f in tracked
        if not f.startswith(("generated/", "tests/"))
        and not f.endswith(".md")
        and f not in ("asmcgen/cflags.py", *GENERATED_FLAGS)
    ]
    assert "firmware_stub/Makefile" in code and "asmcgen/vdrone/shim.py" in code
    found = [
        f"{f}:{n}: {line.strip()}"
        for f in code
        for n, line in enumerate((ROOT / f).read_text(errors="replace").splitlines(), 1)
        if pattern.search(line)
    ]
    assert not found, "\n".join(found)


def test_the_firmware_makefile_takes_its_flags_from_cflags():
    """firmware_stub/flags.mk is what cflags.py writes, and the Makefile compiles with it."""
    assert (ROOT / "firmware_stub" / "flags.mk").read_text() == flags_mk.flags_mk()
    assert "include flags.mk" in (ROOT / "firmware_stub" / "Makefile").read_text()
    dry = subprocess.run(
        ["make", "-n", "-C", str(ROOT / "firmware_stub"), "proto", "BUILD=/nonexistent"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert " ".join((cflags.C_STANDARD, *cflags.C_WARNINGS, cflags.C_OPTIMIZE)) in dry
