"""`fan_ros`: Foresight Action Normalization tools for ROS 2 bags and robots.

Every subcommand has its own --help with examples. Errors print one line naming the file, topic or
parameter and the cause, and exit with status 2.
"""

from __future__ import annotations

import argparse
import sys
from typing import Sequence

from ..core.errors import FanError

EPILOG = """\
typical session:
  fan_ros stats compute bags/calibration/sample -o build/stats/my_cal.json     # freeze q(C) once
  fan_ros stats verify build/stats/my_cal.json                                 # fingerprint intact?
  fan_ros stats protocols --calibration bags/calibration/sample \\
      --stream bags/tasks/press_button.mcap bags/tasks/stack_bowls.mcap -o build/protocols  # why FAN
  fan_ros stats export build/stats/my_cal.json --format openpi -o build/assets/piper   # train under FAN
  fan_ros bag info bags/tasks/push_box.mcap
  fan_ros bag recover <crashed.mcap> -o build/recovered.mcap
  fan_ros bag plot <a node's recording>.mcap -o build/joints.png
  fan_ros sim demos --task press_button -n 20 -o build/demos                    # expert demonstrations
  fan_ros train build/demos/press_button.mcap --stats build/stats/my_cal.json -o build/policies/pb
  fan_ros serve build/policies/pb --port 8000                                   # openpi protocol server
  fan_ros study --quick --out build/study/quick                                 # the continual-learning study
  fan_ros demo                                     # the live pipeline on the simulated robot (`make demo`)
"""


def build_parser() -> argparse.ArgumentParser:
    from . import bag_cmd, dataset_cmd, demo, run_cmd, serve_cmd, sim_cmd, stats_cmd, study_cmd

    parser = argparse.ArgumentParser(
        prog="fan_ros",
        description="Foresight Action Normalization (FAN): calibrate once, freeze the statistics, and use the same "
        "action coordinate system for training, replay and deployment.",
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    stats_cmd.register(sub)
    bag_cmd.register(sub)
    dataset_cmd.register(sub)
    run_cmd.register(sub)
    sim_cmd.register(sub)
    serve_cmd.register(sub)
    study_cmd.register(sub)
    demo.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except BrokenPipeError:  # e.g. `fan_ros stats show X | head`: the reader left, which is not an error
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except FanError as exc:
        print(f"fan_ros {args.command}: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 2
    except OSError as exc:  # what the machine refused (no such file, not a directory, permission, disk full)
        where = f"{exc.filename}: " if exc.filename else ""
        print(f"fan_ros {args.command}: error: {where}{exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fan_ros {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
