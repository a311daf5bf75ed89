# Generated from asmcgen/cflags.py by `python -m asmcgen.flags_mk` (`make generate`);
# `make check` fails when it is stale. Do not edit: edit asmcgen/cflags.py.
CSTD = -std=c99
WARN = -Wall -Wextra -Wpedantic -Wconversion -Wdouble-promotion -Wshadow -Werror
OPT = -O2
