"""The machines generated code is built for: compiler, flags, and how to run the result.

Plain data, shared by the templates (the CMake toolchain file next to the generated code), the
firmware build and the processor-in-the-loop runner, so the flags exist in one place.
"""

from __future__ import annotations

from dataclasses import dataclass

from .registry import Registry


@dataclass(frozen=True)
class Target:
    name: str
    doc: str
    cc: str  # the C compiler driver
    prefix: str  # of the binutils (`size`); "" for the host's
    cflags: tuple[str, ...]
    ldflags: tuple[str, ...]
    runner: tuple[str, ...]  # prepended to run a binary on this machine; () runs natively
    packages: tuple[str, ...]  # Debian packages that provide the toolchain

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

# The registry of targets (`registry.Registry`): the command line's --target choices iterate it.
TARGETS: Registry[Target] = Registry(
    "target",
    (
        Target("host", "this machine, gcc", "gcc", "", (), (), (), ("gcc",)),
        Target(
            "ardrone2",
            "AR.Drone 2.0: ARMv7-A Cortex-A8, hard-float VFPv3, static",
            "arm-linux-gnueabihf-gcc",
            "arm-linux-gnueabihf-",
            _CORTEX_A8 + ("-mfloat-abi=hard",),
            ("-static",),
            _QEMU,
            ("gcc-arm-linux-gnueabihf", "libc6-dev-armhf-cross"),
        ),
        Target(
            "ardrone2-armel",
            "AR.Drone 2.0 with the drone's own armel ABI (soft-float calls), static",
            "arm-linux-gnueabi-gcc",
            "arm-linux-gnueabi-",
            _CORTEX_A8 + ("-mfloat-abi=softfp",),
            ("-static",),
            _QEMU,
            ("gcc-arm-linux-gnueabi", "libc6-dev-armel-cross"),
        ),
    ),
)
