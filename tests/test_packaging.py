"""A wheel carries everything a run needs: the MJCF files, the C callback's source and
every package (a non-editable `pip install .` once shipped no MJCF, and
`harness simulate --model mujoco` died with a traceback)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("wheel")
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                            str(tmp / "dist"), str(ROOT)], capture_output=True, text=True,
                           timeout=600)
    assert build.returncode == 0, build.stderr
    wheel = next((tmp / "dist").glob("*.whl"))
    venv = tmp / "venv"
    subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    inst = subprocess.run([str(py), "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                           str(wheel)], capture_output=True, text=True, timeout=300)
    assert inst.returncode == 0, inst.stderr
    # The dependencies come from this environment's site-packages on PYTHONPATH (its
    # .pth files, the editable install of this tree among them, are not processed
    # from there), so the `harness` imported is the wheel's.
    deps = sysconfig.get_paths()["purelib"]
    env = dict(os.environ, PYTHONPATH=deps)
    empty = tmp / "empty"
    empty.mkdir()
    return wheel, py, env, empty


def test_wheel_contents(installed):
    wheel, *_ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for path in ("harness/mjcf/ballbeam.xml", "harness/mjcf/andrews.xml",
                 "harness/mjcf/fivebar.xml", "harness/native/armature_current.c",
                 "harness/cli/validate.py", "harness/studies/validate.py",
                 "harness/pipeline/config.py", "harness/outputs/report.py",
                 "harness/mechanisms/ballbeam.py", "harness/mechanisms/andrews.py",
                 "reduced_model/mechanisms/andrews.py", "reduced_model/mechanisms/fivebar.py",
                 "reduced_model/mechanisms/ballbeam.py", "reduced_model/mjcf/__init__.py",
                 "reduced_model/parameters.py"):
        assert path in names, path
    # Every module of the source tree's packages (pyproject.toml lists the packages by
    # hand: a new one left out of the list would be missing from the wheel).
    for package in ("harness", "reduced_model"):
        for module in (ROOT / package).rglob("*.py"):
            path = module.relative_to(ROOT).as_posix()
            assert path in names, path


@pytest.mark.parametrize("argv", [
    ["simulate", "--model", "mujoco", "--ic", "r=0.2,theta=0.1", "--duration", "0.1",
     "--json"],
    ["simulate", "--mechanism", "andrews", "--model", "mujoco", "--duration", "0.005",
     "--json"],
])
def test_installed_wheel_runs_mujoco_from_an_empty_directory(installed, argv):
    _, py, env, empty = installed
    where = subprocess.run([str(py), "-c", "import harness; print(harness.__file__)"],
                           capture_output=True, text=True, env=env, cwd=empty)
    assert str(py.parent.parent) in where.stdout, where.stdout + where.stderr
    res = subprocess.run([str(py), "-m", "harness.cli", *argv], capture_output=True, text=True,
                         env=env, cwd=empty, timeout=600)
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert len(out["t"]) > 1 and out.get("failure", "") == ""
    assert not any(empty.iterdir())       # nothing written where it ran
