"""`fan_ros run NODE [ROS ARGS]`: start a node the way `ros2 run fan_ros NODE` does (for pip/venv users)."""

from __future__ import annotations

import argparse
import importlib

from .commands import add_command

#: executable -> module with main(args); the same table as setup.py's console_scripts.
NODES = {
    "calibrate": "fan_ros.nodes.calibrate",
    "stats_server": "fan_ros.nodes.stats_server",
    "policy": "fan_ros.nodes.policy",
    "teleop": "fan_ros.nodes.teleop",
    "sim_bridge": "sim_bridge.node",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "run", cmd_run)
    p.add_argument("node", choices=sorted(NODES), help="the node to start; `fan_ros run NODE --help` lists its "
                   "parameters without starting it")
    p.add_argument("ros_args", nargs=argparse.REMAINDER, help="passed to the node (e.g. --ros-args -p name:=value)")


def cmd_run(args: argparse.Namespace) -> int:
    """start a node (calibrate, stats_server, policy, teleop, sim_bridge)

    Start one of fan_ros's nodes, as `ros2 run fan_ros NODE` does on a ROS install.

    example:
      fan_ros run stats_server --ros-args -p stats_file:=config/stats/sample_calibration.json
    """
    module = importlib.import_module(NODES[args.node])
    return int(module.main([args.node, *args.ros_args]) or 0)
