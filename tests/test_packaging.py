"""The wheel ships the templates, the configurations and the firmware stub, and works from them
alone."""

import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT


@pytest.fixture(scope="module")
def wheel(tmp_path_factory):
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-w",
            str(out),
            str(ROOT),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return next(out.glob("asmcgen-*.whl"))


def test_wheel_contains_templates_and_default_config(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for t in ROOT.joinpath("templates").iterdir():
        assert f"asmcgen/templates/{t.name}" in names
    for c in ("asmc", "lqr", "adrc", "ardrone2"):
        assert f"asmcgen/configs/{c}.toml" in names
    for f in ROOT.joinpath("firmware_stub").iterdir():
        if f.is_file():
            assert f"asmcgen/firmware_stub/{f.name}" in names
    assert any(n.endswith("entry_points.txt") for n in names)


def test_unpacked_wheel_generates_the_committed_code(wheel, tmp_path):
    site = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(site)
    code = (
        "import sys; from asmcgen.codegen.render import templates_dir; "
        "from asmcgen.firmware import firmware_dir; "
        "print(templates_dir()); print(firmware_dir()); from asmcgen.cli import main; "
        f"sys.exit(main(['generate', '--check', '-o', {str(ROOT / 'generated')!r}]))"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        env={"PYTHONPATH": str(site), "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.splitlines()[:2] == [
        str(site / "asmcgen" / "templates"),
        str(site / "asmcgen" / "firmware_stub"),
    ]


def test_console_script_is_installed():
    script = Path(sysconfig.get_path("scripts")) / "asmcgen"
    proc = subprocess.run([str(script), "--version"], capture_output=True, text=True)
    assert proc.returncode == 0 and proc.stdout.startswith("asmcgen ")
