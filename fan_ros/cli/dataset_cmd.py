"""`fan_ros dataset export`: the demonstration bags as a dataset the peers train on (a LeRobot v3.0 dataset, which
openpi's LeRobot data configs read too), under the frozen statistics."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..config import DEFAULT_EMBODIMENT
from .commands import add_command
from .errors import UsageError

FORMATS = ("lerobot",)


def register(sub: argparse._SubParsersAction) -> None:
    dataset = sub.add_parser("dataset", help="write the recorded demonstrations as a dataset the peers train on")
    dsub = dataset.add_subparsers(dest="dataset_command", metavar="ACTION", required=True)
    p = add_command(dsub, "export", cmd_export)
    p.add_argument("bags", nargs="+", metavar="BAG", help="demonstration bags (.mcap or rosbag2 folders), episodes split "
                   "at their fan/episode markers; each bag's task from its metadata (else its file name)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="a new or empty folder for the dataset")
    p.add_argument("--format", choices=FORMATS, default="lerobot", help="lerobot: LeRobot's v3.0 layout (default lerobot)")
    p.add_argument("--lerobot-version", choices=("v3.0", "v2.1"), default="v3.0", help="the layout: v3.0 (LeRobot "
                   ">= 0.4) or v2.1 (the LeRobot openpi pins, commit 0cf86487); default v3.0")
    p.add_argument("--stats", required=True, metavar="FROZEN.json", help="the frozen statistics (q(C)) the dataset is "
                   "trained under: written to meta/stats.json by name, with the fingerprint beside it")
    p.add_argument("--cameras", default="", metavar="CAM[,CAM..]", help="also these cameras' frames, one per action "
                   "(bags from `fan_ros sim demos --cameras`); default none")
    p.add_argument("--fps", type=float, help="frames per second of the dataset (default: the bags' control_hz, else the "
                   "embodiment's action rate)")
    p.add_argument("--task-text", action="append", default=[], metavar="TASK=TEXT", help="the text stored for a task "
                   "(the prompt a VLA is trained with), e.g. press_button='press the red button'; default the task name")
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT, help="embodiment name or YAML path (default "
                   "piper_x_bimanual)")


def cmd_export(args: argparse.Namespace) -> int:
    """export demonstration bags as a LeRobot dataset under the frozen statistics

    The dataset is LeRobot's v3.0 layout (or v2.1, what the LeRobot openpi pins reads) (meta/info.json, meta/tasks.parquet, meta/episodes/, data/, frames as PNG
    images): FAN's 14-D hybrid action and the state at each action, named by the embodiment, one frame per
    action at --fps, and meta/stats.json holding the frozen statistics as `fan_ros stats export --format lerobot`
    writes them (LeRobot's QUANTILES mode then normalizes as FAN does), with meta/fan_ros_norm_stats.json.
    `fan_ros stats verify FROZEN --against DIR` checks it; after LeRobot rewrites meta/stats.json (recording more
    episodes into it), export the statistics again (the README's LeRobot guide).

    examples:
      fan_ros sim demos --task press_button -n 20 -o build/demos
      fan_ros dataset export build/demos/press_button.mcap --stats config/stats/sample_calibration.json -o build/lerobot_pb
      fan_ros stats verify config/stats/sample_calibration.json --against build/lerobot_pb
    """
    from ..bagio.dataset import load_episodes
    from ..bagio.lerobot_write import export_lerobot
    from ..bagio.reader import bag_files, bag_info
    from ..config import load_embodiment
    from ..core.interfaces import BAG_METADATA_NAME
    from ..core.stats_file import NormStats
    from .progress import Progress

    embodiment = load_embodiment(args.embodiment)
    stats = NormStats.load(args.stats)
    cameras = tuple(c for c in args.cameras.split(",") if c)
    task_text = {}
    for item in args.task_text:
        task, sep, text = item.partition("=")
        if not sep or not task.strip() or not text.strip():
            raise UsageError(f"--task-text {item!r}: give TASK=TEXT")
        task_text[task.strip()] = text.strip()
    bags = [Path(b) for b in args.bags]
    rates = set()
    for bag in bags:
        meta = bag_info(bag_files([bag])[0]).metadata.get(BAG_METADATA_NAME, {})
        if "control_hz" in meta:
            rates.add(float(meta["control_hz"]))
    if args.fps is None and len(rates) > 1:
        raise UsageError(f"the bags were recorded at different control rates {sorted(rates)}; pass --fps")
    fps = args.fps if args.fps is not None else (rates.pop() if rates else float(embodiment.action_rate_hz))
    episodes = []
    for bag in bags:
        if cameras:
            from ..demos.load import load_demos

            episodes += load_demos(bag, embodiment, cameras, context=False)
        else:
            episodes += load_episodes(bag, embodiment, at_actions=True)
    with Progress("exporting", len(episodes), "episodes") as progress:
        summary = export_lerobot(episodes, args.output, stats, embodiment, fps=fps, cameras=cameras, task_text=task_text,
                                 sources=[f for b in bags for f in bag_files([b])], version=args.lerobot_version,
                                 progress=lambda done: progress.set(done))
    print(f"wrote {summary.root}: LeRobot {args.lerobot_version}, {summary.episodes} episodes, {summary.frames} frames at {summary.fps:g} fps, "
          f"tasks {list(summary.tasks)}" + (f", cameras {list(summary.cameras)}" if summary.cameras else "")
          + (f"; meta/stats.json holds {stats.fingerprint} ({stats.protocol})" if args.lerobot_version == "v3.0" else
             f"; the frozen {stats.fingerprint} in meta/fan_ros_norm_stats.json (LeRobot v2.1 never reads meta/stats.json; "
             "openpi normalizes with its assets: fan_ros stats export --format openpi)"))
    if stats.protocol != "FAN":
        print(f"note: {args.stats} is labelled {stats.protocol}, not FAN: FAN's statistics come from a calibration set")
    return 0
