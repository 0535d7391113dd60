"""`pip install .` (and colcon, which runs the same setup.py) installs every package of the source tree: a wheel
built from the checkout holds each folder of fan_ros/ and sim_bridge/ that holds Python files, and the config/
and launch/ files under share/fan_ros/. (A package folder without __init__.py is left out of find_packages:
fan_ros/bagio was, and an installed fan_ros could not read a bag.)"""

from __future__ import annotations

import subprocess
import sys
import zipfile

from conftest import ROOT


def test_a_wheel_of_the_checkout_holds_every_package_and_the_share_files(tmp_path):
    # built from a copy of what git has (setuptools builds in the source folder: a stale build/lib there would
    # hide a package that is no longer found)
    import shutil

    files = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=ROOT, capture_output=True, text=True,
                           check=True).stdout.split()
    source = tmp_path / "source"
    for name in files:
        if (ROOT / name).is_file():
            (source / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, source / name)
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w",
                           str(tmp_path), str(source)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    [wheel] = tmp_path.glob("fan_ros-*.whl")
    names = set(zipfile.ZipFile(wheel).namelist())
    for top in ("fan_ros", "sim_bridge"):
        for folder in sorted(p.parent for p in (ROOT / top).rglob("*.py") if "__pycache__" not in p.parts):
            init = folder.relative_to(ROOT) / "__init__.py"
            assert init.as_posix() in names, f"{folder.relative_to(ROOT)} is not in the wheel (no __init__.py?)"
    data = {n.split(".data/data/", 1)[1] for n in names if ".data/data/" in n}
    assert "share/fan_ros/launch/real_robot.launch.py" in data and "share/fan_ros/config/drivers/piper_ros_main.yaml" in data
    assert "share/fan_ros/msg_specs/msg/HybridAction.msg" in data  # what the bag readers decode with
