"""The machines generated code is built for: compiler, flags, the files generated beside the
controller, how to run the result, and the firmware's platform layer.

Plain data, shared by the templates (a CMake toolchain file next to the generated code), the
firmware build and the processor-in-the-loop runner, so each target is spelled in one place. A
new board is one `Target` registered in `TARGETS`.
"""

from __future__ import annotations

from dataclasses import dataclass

from .registry import Registry


@dataclass(frozen=True)
class Target:
    name: str
    doc: str  # one line: the machine and its ABI
    cc: str  # the C compiler driver
    prefix: str  # of the binutils (`size`, `ar`); "" for the host's
    cflags: tuple[str, ...]
    ldflags: tuple[str, ...]
    emulator: tuple[str, ...]  # prepended to run a binary on this machine; () runs natively
    packages: tuple[str, ...]  # Debian packages that provide the toolchain (and the emulator)
    # The firmware's platform file (firmware_stub/platform.h under the HAL: the OS, the clock,
    # the HALs the build offers): a file of firmware_stub/, or an absolute path.
    platform: str = "platform_linux.c"
    # Hz at which the board's sensors deliver a measurement; a firmware whose controller steps
    # at another rate is refused by `asmcgen build`. None: any rate.
    sensor_rate: float | None = None
    # (template of templates/, file name) generated beside the controller's own files for this
    # target; the file name may use {name} (the configuration's) and {target}.
    templates: tuple[tuple[str, str], ...] = ()
    title: str = ""  # how the generated files' comments name the board ("the AR.Drone 2.0")

    def tool(self, name: str) -> str:
        return f"{self.prefix}{name}"


# The drone's Cortex-A8 runs ARMv7-A with VFPv3. Linked statically, a hard-float (armhf) binary
# depends on none of the drone's armel libraries, and its float math runs on the VFP instead of
# armel libm's soft-float double emulation (260 against 867 instructions per ASMC step of
# ardrone2.toml, measured by `asmcgen build`). -mfpu=vfpv3, not neon: NEON flushes subnormals
# to zero, and gcc would use it for vectorized float code, so host and target results could
# differ.
_CORTEX_A8 = ("-march=armv7-a", "-mtune=cortex-a8", "-mfpu=vfpv3")
# `qemu-arm -r` reports the drone's kernel release to the program.
_QEMU = ("qemu-arm", "-r", "2.6.32.9")
# The navigation board sends its frames at 200 Hz (../shared/target/ardrone2.md): a controller
# stepped at another rate would integrate its adaptation with the wrong Ts.
_NAVBOARD_RATE = 200.0
_TOOLCHAIN = (("toolchain-arm-linux.cmake.j2", "toolchain-{target}.cmake"),)

# The registry of targets (`registry.Registry`): the command line's --target choices iterate it.
TARGETS: Registry[Target] = Registry(
    "target",
    (
        Target("host", "this machine, gcc", "gcc", "", (), (), (), ("gcc",), title="this machine"),
        Target(
            "ardrone2",
            "AR.Drone 2.0: ARMv7-A Cortex-A8, hard-float VFPv3, static",
            "arm-linux-gnueabihf-gcc",
            "arm-linux-gnueabihf-",
            _CORTEX_A8 + ("-mfloat-abi=hard",),
            ("-static",),
            _QEMU,
            ("gcc-arm-linux-gnueabihf", "libc6-dev-armhf-cross", "qemu-user"),
            sensor_rate=_NAVBOARD_RATE,
            templates=_TOOLCHAIN,
            title="the AR.Drone 2.0",
        ),
        Target(
            "ardrone2-armel",
            "AR.Drone 2.0 with the drone's own armel ABI (soft-float calls), static",
            "arm-linux-gnueabi-gcc",
            "arm-linux-gnueabi-",
            _CORTEX_A8 + ("-mfloat-abi=softfp",),
            ("-static",),
            _QEMU,
            ("gcc-arm-linux-gnueabi", "libc6-dev-armel-cross", "qemu-user"),
            sensor_rate=_NAVBOARD_RATE,
            templates=_TOOLCHAIN,
            title="the AR.Drone 2.0 (armel)",
        ),
    ),
)

# What `asmcgen generate` and `asmcgen build` generate for when no target is named: the one real
# board. The committed generated/<name>/ folders are its output.
DEFAULT_TARGET = "ardrone2"
