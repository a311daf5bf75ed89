"""The C dialect and flags of every build, in one place: the generated Makefile and CMake file
(through the template context), the cffi harness, the batch runner, the fuzzers, the benchmark,
the virtual drone's interposer and the firmware's Makefile (`firmware_stub/flags.mk`, written
from here by `python -m asmcgen.flags_mk`, and passed again by `asmcgen build`) all take them from
here.
"""

C_STANDARD = "-std=c99"
C_WARNINGS = (
    "-Wall",
    "-Wextra",
    "-Wpedantic",
    "-Wconversion",
    "-Wdouble-promotion",
    "-Wshadow",
    "-Werror",
)
C_OPTIMIZE = "-O2"
# What a shared library for cffi needs beyond the above.
SHARED = ("-fPIC", "-shared")
# The warnings of code that must use POSIX beyond ISO C: the virtual drone's interposer takes
# the real functions from dlsym, whose `void *` ISO C forbids converting to a function pointer
# (-Wpedantic's one complaint there).
POSIX_WARNINGS = tuple(w for w in C_WARNINGS if w != "-Wpedantic")


def make_variables() -> dict[str, str]:
    """The firmware Makefile's flag variables, as `asmcgen build` passes them to make."""
    return {"CSTD": C_STANDARD, "WARN": " ".join(C_WARNINGS), "OPT": C_OPTIMIZE}
