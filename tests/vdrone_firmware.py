"""Firmware builds for the virtual-drone tests: `asmcgen build` of the drone's configuration,
the file it ships flown as it is (host) or through the ARM test link.

VDRONE_FIRMWARE_REPO=/path/to/a/checkout builds that checkout's firmware instead of this one's
(its own `python -m asmcgen build`), to fly a firmware developed elsewhere against this emulator.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def config_file(law: str, out: Path) -> Path:
    """ardrone2.toml, or the same vehicle and step under another law."""
    base = Path(os.environ.get("VDRONE_FIRMWARE_REPO") or ROOT) / "asmcgen" / "configs"
    src = (base / "ardrone2.toml").read_text()
    if law == "asmc":
        return base / "ardrone2.toml"
    text = src.replace('name = "ardrone2"', f'name = "ardrone2_{law}"', 1)
    text = text.replace('law = "asmc"', f'law = "{law}"', 1)
    path = out / f"ardrone2_{law}.toml"
    path.write_text(text)
    return path


def build(law: str, target: str, out: Path):
    """(FirmwareBuild-like object with .binary, .target, and the build folder) via the CLI."""
    from asmcgen import firmware
    from asmcgen.targets import TARGETS

    out.mkdir(parents=True, exist_ok=True)
    cfg_path = config_file(law, out)
    repo = os.environ.get("VDRONE_FIRMWARE_REPO")
    name = "ardrone2" if law == "asmc" else f"ardrone2_{law}"
    if not repo:
        from asmcgen import laws

        return firmware.build(laws.load_config(cfg_path), target, out / target)
    env = {**os.environ, "PYTHONPATH": repo}
    subprocess.run(
        [
            sys.executable,
            "-m",
            "asmcgen",
            "build",
            str(cfg_path),
            "--target",
            target,
            "-o",
            str(out),
        ],
        check=True,
        capture_output=True,
        env=env,
        cwd=repo or ROOT,
    )
    return firmware.FirmwareBuild(TARGETS[target], name, out / target)


def relink(build, shim_objects, out, wrapped):
    """asmcgen.firmware.relink_wrapped of the checkout that built `build`."""
    repo = os.environ.get("VDRONE_FIRMWARE_REPO")
    if not repo:
        from asmcgen import firmware

        return firmware.relink_wrapped(build, shim_objects, out, wrapped=wrapped)
    code = (
        "import sys; from pathlib import Path; from asmcgen import firmware; "
        "from asmcgen.targets import TARGETS; "
        f"b = firmware.FirmwareBuild(TARGETS[{build.target.name!r}], {build.name!r}, "
        f"Path({str(build.build_dir)!r})); "
        f"objs = [Path(p) for p in {[str(p) for p in shim_objects]!r}]; "
        f"print(firmware.relink_wrapped(b, objs, Path({str(out)!r}), "
        f"wrapped={tuple(wrapped)!r}))"
    )
    res = subprocess.run(
        [sys.executable, "-c", code],
        check=True,
        capture_output=True,
        text=True,
        env={**os.environ, "PYTHONPATH": repo},
        cwd=repo,
    )
    return Path(res.stdout.strip().splitlines()[-1])
