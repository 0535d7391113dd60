"""The statistics path needs none of ROS, torch or pybullet (setup.py's extras: policy, sim): with rclpy, torch,
pybullet and the ROS message packages blocked, `fan_ros stats` computes, verifies, exports and imports q(C) from
the sample bags, as for a user who installed only the statistics."""

from __future__ import annotations

import json

from conftest import ROOT, run_with_imports_blocked

BLOCKED = {"rclpy", "torch", "pybullet", "sensor_msgs", "fan_ros_msgs", "diagnostic_msgs", "std_msgs", "safetensors"}


def test_the_stats_commands_run_with_ros_torch_and_pybullet_blocked(tmp_path):
    calibration = ROOT / "bags" / "calibration" / "sample"
    steps = [["stats", "compute", str(calibration), "-o", str(tmp_path / "qc.json")],
             ["stats", "verify", str(tmp_path / "qc.json")],
             ["stats", "export", str(tmp_path / "qc.json"), "--format", "openpi", "-o", str(tmp_path / "openpi")],
             ["stats", "import", str(tmp_path / "openpi"), "-o", str(tmp_path / "back.json")]]
    code = ("import os, sys\n"
            f"os.chdir({str(ROOT)!r})\n"
            "from fan_ros.cli.main import main\n"
            f"for argv in {json.dumps(steps)}:\n"
            "    code = main(argv)\n"
            "    if code:\n"
            "        sys.exit(f'{argv}: exit {code}')\n"
            "print('ok')\n")
    result = run_with_imports_blocked(BLOCKED, code)
    assert result.returncode == 0 and result.stdout.strip().endswith("ok"), result.stderr[-3000:]
    computed, back = (json.loads((tmp_path / f).read_text()) for f in ("qc.json", "back.json"))
    assert computed["fingerprint"] == back["fingerprint"]
