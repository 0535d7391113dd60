"""`fan_ros run NODE --help` (and `ros2 run fan_ros NODE --help`) prints the node's description and every
parameter with its default, range and whether it can change live, and starts nothing."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT
from fan_ros.core.parameters import Parameter, describe_parameters, help_requested


def tables():
    from fan_ros.calibration.parameters import calibrate_parameters
    from fan_ros.nodes.stats_server import STATS_SERVER_PARAMETERS
    from fan_ros.policy.parameters import POLICY_PARAMETERS
    from fan_ros.teleop.parameters import teleop_parameters
    from sim_bridge.bridge_parameters import BRIDGE_PARAMETERS

    return {"policy": POLICY_PARAMETERS, "stats_server": STATS_SERVER_PARAMETERS, "sim_bridge": BRIDGE_PARAMETERS,
            "calibrate": calibrate_parameters("<date>-<time>"), "teleop": teleop_parameters("calibration_<date>_<time>")}


@pytest.mark.parametrize("node", ["policy", "stats_server", "sim_bridge", "calibrate", "teleop"])
def test_help_lists_every_parameter_and_starts_nothing(node):
    proc = subprocess.run([sys.executable, "-m", "fan_ros.cli.main", "run", node, "--help"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert f"usage: {node} [--ros-args -p NAME:=VALUE ...]   (also: fan_ros run {node} ...)" in out
    for p in tables()[node]:
        assert f"  {p.name} (" in out and f"default {p.default!r}" in out, p.name
        assert p.description[:40] in out, p.name
    assert "[FATAL]" not in proc.stderr and "required" not in proc.stderr  # the node never came up to refuse


def test_the_policy_help_shows_ranges_and_live_parameters():
    proc = subprocess.run([sys.executable, "-m", "fan_ros.nodes.policy", "--help"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "  control_rate_hz (float, default 30.0 [0.001, 1000]; live (ros2 param set applies it))" in proc.stdout
    assert "  speed_percent (float, default 0.0 [0, 100]; read at start)" in proc.stdout


def test_help_is_asked_only_before_the_ros_arguments():
    assert help_requested(["policy", "--help"]) and help_requested(["policy", "-h", "--ros-args", "-p", "a:=1"])
    assert not help_requested(["policy", "--ros-args", "-p", "prompt:=--help"])
    assert not help_requested(["policy"]) and not help_requested(None)
    text = describe_parameters([Parameter("n", 3, "how many", at_least=1), Parameter("x", 0.5, "any", at_most=2.0,
                                                                                        live=True)])
    assert text.splitlines() == ["  n (int, default 3 [1, inf]; read at start)", "      how many",
                                 "  x (float, default 0.5 [-inf, 2]; live (ros2 param set applies it))", "      any"]
