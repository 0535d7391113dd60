"""`pip install .` (and colcon, which runs the same setup.py) installs every package of the source tree: a wheel
built from the checkout holds each folder of fan_ros/ and sim_bridge/ that holds Python files, and the config/
and launch/ files under share/fan_ros/. (A package folder without __init__.py is left out of find_packages:
fan_ros/bagio was, and an installed fan_ros could not read a bag.)"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from conftest import ROOT


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """A wheel of what git has (built from a copy: setuptools builds in the source folder, where a stale build/lib
    would hide a package that is no longer found, and it would leave build products in the checkout)."""
    folder = tmp_path_factory.mktemp("wheel")
    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    source = folder / "source"
    for name in files:
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                           str(folder), str(source)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    [built] = folder.glob("fan_ros-*.whl")
    return built


def test_a_wheel_of_the_checkout_holds_every_package_and_the_share_files(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for top in ("fan_ros", "sim_bridge"):
        for folder in sorted(p.parent for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts):
            init = folder.relative_to(ROOT) / "__init__.py"
            assert init.as_posix() in names, f"{folder.relative_to(ROOT)} is not in the wheel (no __init__.py?)"
    data = {n.split(".data/data/", 1)[1] for n in names if ".data/data/" in n}
    assert "share/fan_ros/launch/real_robot.launch.py" in data and "share/fan_ros/config/drivers/piper_ros_main.yaml" in data
    assert "share/fan_ros/msg_specs/msg/HybridAction.msg" in data  # what the bag readers decode with


def _base_python() -> str:
    """The interpreter the venv was made from (a venv made from a venv's python would see its packages)."""
    return getattr(sys, "_base_executable", None) or shutil.which("python3")


@pytest.mark.slow
def test_pip_install_into_a_clean_venv_gives_the_statistics_without_ros_torch_or_pybullet(wheel, tmp_path):
    venv = tmp_path / "venv"
    subprocess.run([_base_python(), "-m", "venv", str(venv)], check=True, timeout=120)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV", "AMENT_PREFIX_PATH")}
    env["PATH"] = f"{venv / 'bin'}:{env.get('PATH', '')}"
    # the dependencies at the versions make venv pins (from the pip cache make venv filled, or the registry)
    proc = subprocess.run([str(venv / "bin" / "pip"), "install", "-q", "--disable-pip-version-check", "-c",
                           str(ROOT / "requirements" / "python.txt"), str(wheel)], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    python = str(venv / "bin" / "python")
    absent = subprocess.run([python, "-c", "import importlib.util as u; print([m for m in ('rclpy', 'torch', 'pybullet') "
                             "if u.find_spec(m)])"], env=env, cwd=tmp_path, capture_output=True, text=True, check=True)
    assert absent.stdout.strip() == "[]", absent.stdout
    # the stats command of the clean install freezes the sample calibration bags into the sample file's numbers
    out = tmp_path / "stats.json"
    computed = subprocess.run([str(venv / "bin" / "fan_ros"), "stats", "compute", str(ROOT / "bags" / "calibration" / "sample"),
                               "-o", str(out)], env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert computed.returncode == 0, computed.stdout[-2000:] + computed.stderr[-3000:]
    # ... the same numbers the full install computes on this machine (not a file written on another CPU)
    full = tmp_path / "full.json"
    subprocess.run([str(Path(sys.executable).parent / "fan_ros"), "stats", "compute", str(ROOT / "bags" / "calibration" / "sample"),
                    "-o", str(full)], cwd=tmp_path, capture_output=True, text=True, timeout=300, check=True)
    fingerprint = json.loads(full.read_text())["fingerprint"]
    verified = subprocess.run([str(venv / "bin" / "fan_ros"), "stats", "verify", str(out), "--fingerprint", fingerprint],
                              env=env, cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert verified.returncode == 0, verified.stdout[-2000:] + verified.stderr[-3000:]
    # and the README's Python API works there: load, normalize, denormalize (the installed package, not the checkout)
    api = subprocess.run([python, "-c", (
        "import json, sys, numpy as np, fan_ros\n"
        "from fan_ros.core import NormStats\n"
        "stats = NormStats.load(sys.argv[1])\n"
        "a = np.random.default_rng(0).normal(0, 0.02, (5, 14))\n"
        "n = stats.normalizer('action')\n"
        "print(json.dumps({'file': fan_ros.__file__, 'fingerprint': stats.fingerprint,"
        " 'error': float(np.abs(n.denormalize(n.normalize(a)) - a).max())}))"), str(out)],
        env=env, cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert api.returncode == 0, api.stderr[-3000:]
    seen = json.loads(api.stdout)
    assert seen["file"].startswith(str(venv)) and seen["error"] < 1e-12
    assert seen["fingerprint"] == json.loads(out.read_text())["fingerprint"]
