#!/bin/sh
# Installs everything asmcgen and its tests need on a bare Debian machine with Python >= 3.11:
# the C toolchains and tools from Debian's packages (only what is missing; the list is
# asmcgen/system_packages.py): gcc for the host, the ARM cross compilers of the AR.Drone 2.0
# (armhf, the one the firmware uses, and armel, the drone's own ABI, for comparison), qemu-user
# to run ARM binaries, cppcheck, cmake and valgrind (the instruction counts of `asmcgen bench`);
# then asmcgen itself with its Python dependencies, in editable mode so that `asmcgen` runs this
# checkout.
set -eu
cd "$(dirname "$0")"

PYTHON=${PYTHON:-python3}
# The list is asmcgen's own (asmcgen/system_packages.py: the host's tools and every target's
# toolchain); a package counts as present only when dpkg has it installed (a cross compiler
# without its C library headers is not usable).
# (PYTHONPATH: found even under PYTHONSAFEPATH; stdlib only, before pip has run)
packages=$(PYTHONPATH=. "$PYTHON" -m asmcgen.system_packages)
need=""
if command -v dpkg-query >/dev/null 2>&1; then
    for pkg in $packages; do
        dpkg-query -W -f='${db:Status-Abbrev}' "$pkg" 2>/dev/null | grep -q '^ii' || need="$need $pkg"
    done
else
    echo "setup.sh: no dpkg on this machine: install the equivalents of: $packages" >&2
fi
if [ -n "$need" ]; then
    SUDO=""
    [ "$(id -u)" -eq 0 ] || SUDO=sudo
    $SUDO apt-get update -q
    # shellcheck disable=SC2086
    $SUDO env DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends $need
fi

"$PYTHON" -m pip install -q --disable-pip-version-check --root-user-action=ignore -e '.[test]'
# Under pyenv, new console scripts are reached through shims made by a rehash.
if command -v pyenv >/dev/null 2>&1; then pyenv rehash; fi
scripts=$("$PYTHON" -c 'import sysconfig; print(sysconfig.get_path("scripts"))')
echo "asmcgen set up: $scripts/asmcgen"
