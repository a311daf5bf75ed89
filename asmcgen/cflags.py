"""The C dialect and flags of every host build: the generated Makefile and CMake file (through
the template context), the cffi harness, the batch runner, the fuzzers and the benchmark all
take them from here.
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
