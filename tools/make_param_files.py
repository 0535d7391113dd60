#!/usr/bin/env python3
"""Write config/params/<node>.yaml, each node's parameters at their defaults as a ROS 2 parameters file, from the
nodes' own tables (so the files never say another default than the node declares; a test checks they match)."""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _portable(table):
    """The table with defaults that are paths inside this checkout made relative to it (the checklist's default
    is config_dir()'s absolute path): a committed file names no machine's folders."""
    from dataclasses import replace

    root = str(ROOT) + "/"
    return tuple(replace(p, default=p.default[len(root):]) if isinstance(p.default, str) and p.default.startswith(root)
                 else p for p in table)


def files() -> dict[str, str]:
    from fan_ros.calibration.parameters import calibrate_parameters
    from fan_ros.core.parameters import parameter_file
    from fan_ros.nodes.stats_server import STATS_SERVER_PARAMETERS
    from fan_ros.policy.parameters import POLICY_PARAMETERS
    from fan_ros.teleop.parameters import teleop_parameters
    from sim_bridge.bridge_parameters import BRIDGE_PARAMETERS

    return {"policy": parameter_file("policy", _portable(POLICY_PARAMETERS)),
            "stats_server": parameter_file("stats_server", _portable(STATS_SERVER_PARAMETERS)),
            "sim_bridge": parameter_file("sim_bridge", _portable(BRIDGE_PARAMETERS)),
            "calibrate": parameter_file("calibrate", _portable(calibrate_parameters("")), leave_out=("session",)),
            "teleop": parameter_file("teleop", _portable(teleop_parameters("")), leave_out=("freeze_name",))}


def main() -> int:
    out = ROOT / "config" / "params"
    out.mkdir(parents=True, exist_ok=True)
    for node, text in files().items():
        (out / f"{node}.yaml").write_text(text)
        print(f"wrote {out / f'{node}.yaml'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
