"""`fan_ros bag`: info, recover, and pictures of a rollout (plot, video)."""

from __future__ import annotations

import argparse
import datetime as _dt
import math

from ..bagio.reader import bag_info, recover
from .commands import add_command
from .errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    bag = sub.add_parser("bag", help="inspect and recover MCAP bags")
    bsub = bag.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    add_command(bsub, "info", cmd_info).add_argument("bag", metavar="BAG", help="an .mcap file or a rosbag2 folder")
    p = add_command(bsub, "recover", cmd_recover)
    p.add_argument("source", metavar="IN.mcap", help="the damaged or unfinished recording (never changed)")
    p.add_argument("-o", "--output", required=True, metavar="OUT.mcap", help="the recovered bag (a new file)")
    p = add_command(bsub, "plot", cmd_plot)
    _bags_to(p, "OUT.png")
    p.add_argument("--title", default="", help="the figure's title")
    p = add_command(bsub, "video", cmd_video)
    _bags_to(p, "OUT.gif")
    p.add_argument("--camera", required=True, help="camera namespace, e.g. cam_front")
    p.add_argument("--scale", type=int, default=0, help="enlarge frames by this integer factor (default: to >= 320 px wide)")
    p.add_argument("--fps", type=float, default=0.0, help="playback rate (default: the recorded rate, real time)")


def _bags_to(parser: argparse.ArgumentParser, output: str) -> None:
    """The bags a picture is drawn from, and the file it goes to."""
    parser.add_argument("bags", nargs="+", metavar="BAG", help="the bags to draw from (.mcap files or rosbag2 folders)")
    parser.add_argument("-o", "--output", required=True, metavar=output, help=f"the picture ({output.split('.')[-1]})")


def _time(ns: int | None) -> str:
    if ns is None:
        return "-"
    return _dt.datetime.fromtimestamp(ns / 1e9, _dt.timezone.utc).isoformat(timespec="milliseconds")


def cmd_info(args: argparse.Namespace) -> int:
    """topics, types, counts, duration and what the recording says it is

    examples:
      fan_ros bag info bags/calibration/sample/trajectory_00.mcap
      fan_ros bag info build/live/policy.mcap      # a node's recording (record_dir)
    """
    info = bag_info(args.bag)
    print(f"bag       {info.path}")
    print(f"kind      {info.kind}")
    print(f"messages  {info.message_count}")
    print(f"duration  {info.duration_s:.3f} s  ({_time(info.start_ns)} .. {_time(info.end_ns)})")
    for name, values in info.metadata.items():
        print(f"metadata  {name}: {values}")
    width = max((len(t) for t in info.topics), default=5)
    print(f"\n{'topic':<{width}}  {'count':>8}  type")
    for topic in sorted(info.topics):
        t = info.topics[topic]
        rate = f"  ({t.count / info.duration_s:.1f} Hz)" if info.duration_s > 0 else ""
        print(f"{topic:<{width}}  {t.count:>8}  {t.typename}{rate}")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    """rewrite every complete chunk of a crashed (truncated) MCAP file into a valid file

    A recorder killed mid-write leaves a file without its footer. This keeps every complete, CRC-valid chunk
    (fan_ros recorders close a chunk at least every second) and writes a valid file.

    examples:
      head -c 200000 build/live/sim_bridge.mcap > build/crashed.mcap    # what a kill -9 leaves
      fan_ros bag recover build/crashed.mcap -o build/recovered.mcap
    """
    report = recover(args.source, args.output)
    print(f"recovered {report.messages} messages into {report.output} (stopped at: {report.stopped_by})")
    print(f"last message logged at {_time(report.last_log_time_ns)}")
    for topic, count in sorted(report.topics.items()):
        print(f"  {topic}: {count}")
    return 0 if report.messages else 1


def cmd_plot(args: argparse.Namespace) -> int:
    """PNG of commanded vs measured joints and the normalized actions against [-1, 1]

    Per arm and joint the commanded (joint_ctrl_single) against the measured (joint_states_single) position, and
    per dimension the policy's normalized actions (fan/action_normalized) against the [-1, 1] band, from the bags
    given (each series from the first bag that has it).

    examples:
      fan_ros bag plot build/demo/<time>/bags/deployment_0/policy.mcap -o rollout0.png
      fan_ros bag plot <your recording>.mcap -o joints.png --title 'pick, take 3'
    """
    from ..viz import plot_rollout

    plot = plot_rollout(args.bags, args.output, args.title)
    print(f"wrote {plot.path} ({', '.join(f'{name}: {count}' for name, count in plot.samples.items())} samples)")
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    """animated GIF of a camera with the time, the score so far and hold reasons

    The camera's color/image_raw frames as a GIF at the recorded rate, with the time, the task's score so far
    (sim/score) and the policy's hold reason (its diagnostics) drawn under each frame; pass the images bag and,
    for the overlay, the bags that hold the score and the policy's diagnostics.

    examples:
      d=build/demo/<time>/bags/deployment_0
      fan_ros bag video $d/sim_bridge_images.mcap $d/sim_bridge.mcap $d/policy.mcap --camera cam_front -o r0.gif
    """
    from ..viz import write_video

    if not (args.scale >= 0 and args.fps >= 0) or not math.isfinite(args.scale + args.fps) or not args.output.lower().endswith(".gif"):
        # (written so that NaN fails: NaN < 0 is False)
        raise UsageError("bag video: --scale and --fps must be finite numbers >= 0 and the output a .gif file")
    video = write_video(args.bags, args.camera, args.output, scale=args.scale, fps=args.fps)
    print(f"wrote {video.path} ({video.frames} frames, {video.size[0]}x{video.size[1]}, {video.duration_s:.1f} s)")
    return 0
