#!/bin/sh
# Installs everything asmcgen and its tests need on a bare Debian machine with Python >= 3.11:
# the C toolchains from Debian's packages (only what is missing): gcc for the host, the ARM cross
# compilers of the AR.Drone 2.0 (armhf, the one the firmware uses, and armel, the drone's own ABI,
# for comparison), qemu-user to run ARM binaries, cppcheck, cmake and valgrind (the instruction
# counts of `asmcgen bench`); then asmcgen itself with its
# Python dependencies, in editable mode so that `asmcgen` runs this checkout.
set -eu
cd "$(dirname "$0")"

PYTHON=${PYTHON:-python3}
need=""
command -v gcc >/dev/null 2>&1 || need="$need gcc libc6-dev"
command -v make >/dev/null 2>&1 || need="$need make"
# A cross compiler is usable only with its C library headers, which --no-install-recommends omits.
[ -f /usr/arm-linux-gnueabihf/include/stdio.h ] && command -v arm-linux-gnueabihf-gcc >/dev/null 2>&1 \
    || need="$need gcc-arm-linux-gnueabihf libc6-dev-armhf-cross"
[ -f /usr/arm-linux-gnueabi/include/stdio.h ] && command -v arm-linux-gnueabi-gcc >/dev/null 2>&1 \
    || need="$need gcc-arm-linux-gnueabi libc6-dev-armel-cross"
command -v qemu-arm >/dev/null 2>&1 || need="$need qemu-user"
command -v cppcheck >/dev/null 2>&1 || need="$need cppcheck"
command -v cmake >/dev/null 2>&1 || need="$need cmake"
command -v valgrind >/dev/null 2>&1 || need="$need valgrind"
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
