"""`fan_ros stats`: compute, show, verify, export, import, protocols."""

from __future__ import annotations

import argparse
import json
import math
import warnings
from pathlib import Path


from ..config import DEFAULT_EMBODIMENT, load_embodiment
from ..core.errors import ConfigurationError, DegenerateDimensionWarning, ProtocolError, StatsFileError
from ..core.interop import from_lerobot, from_openpi, to_lerobot, to_openpi
from ..core.jsonio import read_json, write_text_atomic
from ..core.normalizer import DEGENERATE_WIDTH
from ..core.plausibility import stats_problems
from ..core.stats_file import NormStats
from .commands import add_command

FORMATS = {"openpi": "norm_stats.json", "lerobot": "stats.json"}
#: Written beside an export: the full frozen file, so the fingerprint travels with the training assets.
SIDECAR = "fan_ros_norm_stats.json"


def register(sub: argparse._SubParsersAction) -> None:
    stats = sub.add_parser("stats", help="compute, inspect, verify and convert frozen normalization statistics",
                           description="Frozen FAN statistics: one JSON file (format fan_ros/norm_stats@1) per coordinate system.")
    ssub = stats.add_subparsers(dest="stats_command", metavar="ACTION", required=True)

    p = add_command(ssub, "compute", cmd_compute)
    p.add_argument("bags", nargs="+", metavar="BAG_OR_DIR", help="calibration bags (.mcap, rosbag2 folders, folders "
                   "of them) or one LeRobot dataset folder")
    p.add_argument("-o", "--output", required=True, help="new stats file (an existing file is never overwritten)")
    p.add_argument("--action-topic", help="action topic (default: the bag's only action topic, else per-arm commands)")
    p.add_argument("--state-topic", help="JointState topic (default: the only 14-joint one, else the per-arm topics)")
    p.add_argument("--state-at-actions", action="store_true",
                   help="sample the latest state at each action instead of every state message")
    p.add_argument("--protocol", help="label: FAN (default when every bag is a calibration recording) or dataset")
    p.add_argument("--force", action="store_true", help="allow --protocol FAN on bags not marked as calibration")
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT, help="embodiment name or YAML path (default piper_x_bimanual)")
    p.add_argument("--episodes", help="LeRobot dataset: only these episodes, e.g. 0-49,60 (default all)")
    p.add_argument("--task", action="append", metavar="NAME",
                   help="LeRobot dataset: only the frames of this task (from meta/tasks; repeat for several)")
    p.add_argument("--max-memory-mb", type=float, default=400.0,
                   help="buffer for exact quantiles per key; beyond it two more passes select exactly (default 400)")

    p = add_command(ssub, "show", cmd_show)
    p.add_argument("stats", metavar="STATS.json", help="a frozen statistics file")
    p.add_argument("--json", action="store_true", help="print the file's provenance as JSON too")

    p = add_command(ssub, "verify", cmd_verify)
    p.add_argument("stats", metavar="STATS.json", help="the frozen statistics file to check")
    p.add_argument("--fingerprint", help="also require this fingerprint (e.g. from a checkpoint)")
    p.add_argument("--against", metavar="DIR", help="a training asset folder that must hold exactly these statistics")
    p.add_argument("--layout", default="fan", help="layout the assets are in (config/openpi/<name>_layout.yaml; default fan)")
    _model_view_arguments(p)
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT,
                   help="the robot whose dimensions the file must name, in its order (default piper_x_bimanual)")

    p = add_command(ssub, "export", cmd_export)
    p.add_argument("stats", metavar="STATS.json", help="the frozen statistics file to export")
    p.add_argument("--format", choices=sorted(FORMATS), required=True, help="openpi (norm_stats.json) or lerobot "
                   "(stats.json)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="a new or empty folder (an export of the same "
                   "statistics is left as it is; other files there are never overwritten)")
    p.add_argument("--layout", default="fan", help="openpi: the layout the model is trained in (config/openpi/<name>_layout.yaml:"
                   " fan, aloha, aloha_delta); default fan, FAN's own numbers (the frozen file as it is)")
    p.add_argument("--dataset", metavar="DATASET", help="LeRobot: write each vector in this dataset's feature order (the "
                   "names in its meta/info.json; default: that of DIR/../meta/info.json when DIR is a dataset's meta/, "
                   "else the embodiment's order)")
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT, help="maps the dataset's feature names (default "
                   "piper_x_bimanual)")
    _model_view_arguments(p)

    p = add_command(ssub, "import", cmd_import)
    p.add_argument("source", metavar="FILE_OR_DIR", help="norm_stats.json, stats.json, an export folder, openpi's "
                   "asset folder or a LeRobot dataset")
    p.add_argument("--format", choices=sorted(FORMATS), help="default: from the file name")
    p.add_argument("-o", "--output", required=True, help="new stats file")
    p.add_argument("--protocol", default="FAN", help="label of the imported statistics (default FAN)")
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT, help="names the dimensions (openpi files carry none; a LeRobot dataset's are mapped onto these; default piper_x_bimanual)")

    p = add_command(ssub, "protocols", cmd_protocols)
    p.add_argument("--calibration", required=True, metavar="BAG_OR_STATS", help="the calibration set: its bags (a "
                   "folder) or the stats file frozen from it")
    p.add_argument("--stream", nargs="+", required=True, metavar="TASK_BAG", help="one bag (or folder of episode "
                   "bags) per task, in stream order")
    p.add_argument("-o", "--output", required=True, metavar="OUT_DIR", help="folder for report.json, report.md, "
                   "intervals.png and stats/")
    p.add_argument("--seed", type=int, default=0, help="seed of the replay-buffer episode choice (ANS-IV)")
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT, help="embodiment name or YAML path (default "
                   "piper_x_bimanual)")


def _model_view_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--calibration", nargs="+", metavar="BAG_OR_DIR",
                   help="layouts other than fan: the calibration bags the file was frozen from; openpi's statistics are "
                   "those of these samples after the layout's openpi transforms (checked to give back the frozen file)")
    p.add_argument("--action-horizon", type=int, metavar="H",
                   help="layouts with openpi's use_delta_joint_actions: the model config's action_horizon (50 for "
                   "pi0 and pi0.5), the length of the chunks whose steps are deltas to the chunk's first state")


def _assets_statistics(args: argparse.Namespace, stats: NormStats, layout) -> NormStats:
    """The statistics a training asset in `layout` holds: the frozen file where the model sees FAN's numbers,
    else those of the calibration samples as openpi's transforms make them (bagio.openpi_stats)."""
    if layout.model_sees_fan_values:
        return stats
    what = (f"--layout {layout.name}: openpi's model does not see FAN's numbers (action_space {layout.action_space}, "
            f"adapt_to_pi {layout.openpi.adapt_to_pi}, use_delta_joint_actions {layout.openpi.use_delta_joint_actions})")
    if getattr(args, "format", "openpi") != "openpi":
        raise ConfigurationError(f"{what}; its statistics describe openpi's transforms: export LeRobot stats in the fan layout")
    if not args.calibration:
        raise ConfigurationError(f"{what}, so its statistics are computed from the calibration samples: pass "
                                 "--calibration with the bags the file was frozen from")
    horizon = args.action_horizon
    if layout.openpi.use_delta_joint_actions and horizon is None:
        raise ConfigurationError(f"{what}: its action samples are chunk steps relative to the chunk's first state; "
                                 "pass --action-horizon (the model config's action_horizon, 50 for pi0 and pi0.5)")
    if horizon is not None and horizon < 1:
        raise ConfigurationError(f"--action-horizon must be a positive number of steps, got {horizon}")
    from ..bagio.openpi_stats import openpi_model_stats

    return openpi_model_stats(stats, layout, args.calibration, load_embodiment(getattr(args, "embodiment", DEFAULT_EMBODIMENT)), horizon or 1)


def _table(stats: NormStats) -> str:
    lines = [
        f"fingerprint {stats.fingerprint}",
        f"protocol    {stats.protocol}    eps {stats.eps:g}    source {stats.provenance.get('source', '?')}",
    ]
    for key in ("action", "state"):
        k = stats.key(key)
        lines.append(f"\n{key} ({k.count} samples)")
        lines.append(f"  {'dim':<15}{'q01':>11}{'q99':>11}{'mean':>11}{'std':>11}{'min':>11}{'max':>11}")
        for i, name in enumerate(k.names):
            flag = "  near-constant" if k.width[i] < DEGENERATE_WIDTH else ""
            lines.append(
                f"  {name:<15}" + "".join(f"{getattr(k, f)[i]:>11.5f}" for f in ("q01", "q99", "mean", "std", "min", "max")) + flag
            )
    return "\n".join(lines)


def cmd_compute(args: argparse.Namespace) -> int:
    """exact statistics of the actions and states in bags or a LeRobot dataset

    Exact per-dimension q01/q99 (numpy's linear percentiles), mean/std, min/max, count of the actions and states in
    BAGs (.mcap files, rosbag2 folders, or folders of them) or in one LeRobot dataset folder (v3.0 or v2.x parquet;
    only its action and observation.state columns are read), written as a new frozen stats file.

    after the options:
    actions: fan_ros_msgs/HybridAction (mapped by name), std_msgs/Float32MultiArray or Float64MultiArray (14
    values, embodiment order), or derived from the real driver's left|right/joint_ctrl_single commands paired with
    left|right/joint_states_single (delta = command - latest state of that arm; see fan_ros/bagio/samples.py).
    states: sensor_msgs/JointState with the 14 names in any order, or the per-arm driver topics.
    LeRobot: a folder with meta/info.json; dims mapped by the names info.json gives (see fan_ros/bagio/lerobot.py).

    examples:
      fan_ros stats compute bags/calibration/sample -o config/stats/cal.json
      fan_ros stats compute foreign.mcap --action-topic /action --state-topic /joint_states -o d.json --protocol dataset
      fan_ros stats compute ~/lerobot/my_dataset --task "stack the bowls" --episodes 0-49 -o stack_bowls.json
    """
    from ..bagio.dataset import compute_bag_stats
    from ..bagio.lerobot import is_lerobot_dataset
    from .progress import progress_bar

    output = Path(args.output)
    if output.exists():
        raise StatsFileError(f"{output}: exists already; frozen statistics are never overwritten (choose a new name)")
    if not (math.isfinite(args.max_memory_mb) and args.max_memory_mb > 0):
        raise ConfigurationError(f"--max-memory-mb must be a positive number of megabytes, got {args.max_memory_mb}")
    embodiment = load_embodiment(args.embodiment)
    if len(args.bags) == 1 and is_lerobot_dataset(args.bags[0]):
        from ..bagio.lerobot import compute_lerobot_stats, parse_episodes

        if args.action_topic or args.state_topic:
            raise ProtocolError(f"{args.bags[0]}: a LeRobot dataset has no topics; its 'action' and "
                                "'observation.state' columns are read")

        with progress_bar("reading parquet files", unit="file") as bar:
            stats = compute_lerobot_stats(
                args.bags[0], embodiment, episodes=parse_episodes(args.episodes) if args.episodes else None,
                tasks=args.task, protocol=args.protocol, allow_non_calibration=args.force,
                max_buffer_values=int(args.max_memory_mb * 1e6 / 8),
                progress=lambda path: (bar.set_postfix_str(path.name), bar.update(1)),
            )
    elif any(is_lerobot_dataset(b) for b in args.bags):
        raise ProtocolError(f"{next(b for b in args.bags if is_lerobot_dataset(b))}: a LeRobot dataset is read alone, "
                            "not together with bags or other datasets")
    elif args.episodes or args.task:
        raise ProtocolError("--episodes and --task select frames of one LeRobot dataset (give it alone); "
                            "bags are selected by naming them")
    else:
        with progress_bar("reading bags", unit="bag") as bar:
            stats = compute_bag_stats(
            args.bags, embodiment, protocol=args.protocol, action_topic=args.action_topic, state_topic=args.state_topic,
                at_actions=args.state_at_actions, allow_non_calibration=args.force,
                max_buffer_values=int(args.max_memory_mb * 1e6 / 8),
                progress=lambda path: (bar.set_postfix_str(path.name), bar.update(1)),
            )
    stats.save(output)
    print(_table(stats))
    for line in stats_problems(stats, embodiment).flagged:  # (what recorded data makes is never refused)
        print(f"\nnote: {line}")
    for key in ("action", "state"):
        degenerate = stats.normalizer(key, warn=False).degenerate_names
        if degenerate:
            print(f"\nnote: {key} dims {list(degenerate)} are near-constant (q99 - q01 < {DEGENERATE_WIDTH}); "
                  "normalized values there explode for any change (a clamped arm?)")
    print(f"\nwrote {output}")
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    """print a stats file as a per-dimension table

    examples:
      fan_ros stats show config/stats/sample_calibration.json
      fan_ros stats show build/demo/<time>/stats/demo_calibration.json --json
    """
    stats = NormStats.load(args.stats)
    print(_table(stats))
    if args.json:
        print(json.dumps(dict(stats.provenance), indent=2))
    return 0


def cmd_verify(args: argparse.Namespace) -> int:
    """check a stats file's fingerprint (refuses edited files); exit 0 when intact

    after the options:
    --against DIR: a training asset folder (openpi: DIR/norm_stats.json, LeRobot: DIR/stats.json or DIR/meta/stats.json)
    must hold exactly these statistics (every number, bit for bit, as `stats export` writes them); otherwise exit 1
    naming each differing key, field and dimension. Give the --layout the export used (default fan), and for a
    layout other than fan the same --calibration and --action-horizon.

    examples:
      fan_ros stats verify config/stats/sample_calibration.json --against assets/pi05_piper/piper
      fan_ros stats verify config/stats/sample_calibration.json --against assets/pi05_piper/piper --layout aloha \\
          --calibration bags/calibration/sample --action-horizon 50
    """
    stats = NormStats.load(args.stats)  # refuses a file whose numbers do not match its fingerprint
    names = load_embodiment(args.embodiment).names
    for key in ("action", "state"):
        got = stats.key(key).names
        if tuple(got) != tuple(names):
            raise StatsFileError(f"{args.stats}: {key} names {list(got)} are not the {args.embodiment} dimensions "
                                 f"{list(names)} in order (a recomputed fingerprint does not make a file fit a robot)")
    implausible = stats_problems(stats, load_embodiment(args.embodiment))
    if implausible.refused:  # intact hashes prove the file is the one frozen, not that a robot made its numbers
        raise StatsFileError(f"{args.stats}: intact but implausible: {implausible.summary()}")
    if args.fingerprint:
        stats.require_fingerprint(args.fingerprint, "--fingerprint")
    print(f"{args.stats}: OK {stats.fingerprint} ({stats.protocol}, {stats.action.count} action samples)")
    if stats.loaded_content_hash:
        print(f"  content {stats.loaded_content_hash}: intact (covers every number, the protocol and the provenance)")
    else:
        print("  no content hash (written before content hashes): only the coordinate fingerprint (names, q01, q99, "
              "eps) is checked; mean, std, min, max, count and provenance are not covered")
    for line in implausible.flagged:
        print(f"  note: {line}")
    for key in ("action", "state"):
        degenerate = stats.normalizer(key, warn=False).degenerate_names
        if degenerate:
            print(f"  note: {key} dims {list(degenerate)} are near-constant (q99 - q01 < {DEGENERATE_WIDTH}); "
                  "normalized values there explode for any change")
    if args.against:
        from ..config import load_layout
        from ..core.interop import compare_assets

        target, fmt = _asset_file(Path(args.against))
        data = read_json(target, StatsFileError)
        layout = load_layout(args.layout)
        expected = _assets_statistics(args, stats, layout)
        columns = _lerobot_columns(target, args.embodiment) if fmt == "lerobot" else None
        differences = compare_assets(expected, data, fmt, columns.names if columns else None)
        if differences:
            print(f"{target}: does NOT hold the frozen statistics {stats.fingerprint} (layout {layout.name}); "
                  f"{len(differences)} difference(s):")
            for line in differences:
                print(f"  {line}")
            return 1
        seen = "" if expected is stats else ": its calibration samples as openpi's model sees them"
        print(f"{target}: holds exactly the frozen statistics {stats.fingerprint} ({fmt} format, layout {layout.name}{seen})")
        if fmt == "lerobot":
            print(f"  {_order_note(columns)}")
    return 0


def _lerobot_columns(stats_json: Path, embodiment: str, dataset: str | None = None):
    """The dataset feature order a LeRobot stats.json is read or written in (bagio.lerobot.DatasetColumns), or None."""
    from ..bagio.lerobot import columns_for_stats_file, dataset_columns

    if dataset is not None:
        return dataset_columns(dataset, load_embodiment(embodiment))
    return columns_for_stats_file(stats_json, load_embodiment(embodiment))


def _order_note(columns) -> str:
    if columns is None:
        return ("dimensions in the embodiment's order: no meta/info.json beside the file names them (a dataset's "
                "meta/stats.json is mapped by its feature names)")
    return columns.describe()


def _asset_file(folder: Path, fmt: str | None = None) -> tuple[Path, str]:
    """The statistics file of a training asset folder (or LeRobot dataset) and its format; only `fmt`'s if given."""
    candidates = [(folder / "norm_stats.json", "openpi"), (folder / "stats.json", "lerobot"), (folder / "meta" / "stats.json", "lerobot")]
    found = [(p, f) for p, f in candidates if p.is_file() and fmt in (None, f)]
    if not folder.is_dir():
        raise StatsFileError(f"{folder}: " + ("not a folder; --against takes the training asset folder" if folder.exists()
                                               else "no such folder"))
    if len(found) != 1:
        raise StatsFileError(f"{folder}: expected exactly one of norm_stats.json (openpi), stats.json or meta/stats.json "
                             f"(LeRobot){f' in {fmt} format' if fmt else ''}; found {[str(p) for p, _ in found] or 'none'}")
    return found[0]


def cmd_export(args: argparse.Namespace) -> int:
    """write openpi's norm_stats.json or LeRobot's stats.json

    after the options:
    openpi: put DIR/norm_stats.json at <assets_dir>/<asset_id>/norm_stats.json.
    LeRobot: copy DIR/stats.json to the dataset's meta/stats.json (observation.state and action); a policy set to
    NormalizationMode.QUANTILES for STATE and ACTION then normalizes exactly as FAN does (its q99 is written so that
    LeRobot's q99 - q01 is FAN's q99 - q01 + 1e-6; FAN's q99 travels beside it as fan_ros_q99). LeRobot's dataset
    writer rewrites meta/stats.json on every save_episode: copy it again after recording.
    Both get DIR/fan_ros_norm_stats.json beside them, the frozen file with its fingerprint.
    """
    from ..config import load_layout

    stats = NormStats.load(args.stats)
    layout = load_layout(args.layout)
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise StatsFileError(f"{out}: exists and is not a folder; export into a new or empty folder")
    peer = _assets_statistics(args, stats, layout)
    target, sidecar = out / FORMATS[args.format], out / SIDECAR
    if args.dataset is not None and args.format != "lerobot":
        raise ConfigurationError("--dataset: only for --format lerobot (openpi's files are in the embodiment's order)")
    columns = _lerobot_columns(target, args.embodiment, args.dataset) if args.format == "lerobot" else None
    data = to_openpi(peer) if args.format == "openpi" else to_lerobot(peer, columns.names if columns else None)
    files = {target: json.dumps(data, indent=2) + "\n", sidecar: stats.dumps()}
    if peer is not stats:  # how these numbers were made from the frozen ones
        described = {**layout.to_json(), "fingerprint": layout.fingerprint, "statistics": dict(peer.provenance)}
        files[out / "fan_ros_layout.json"] = json.dumps(described, indent=2) + "\n"
    # check everything first: an existing export of other statistics (or another layout) is never touched
    if sidecar.exists():
        existing = NormStats.load(sidecar)
        if existing.fingerprint != stats.fingerprint:
            raise StatsFileError(f"{sidecar}: holds other statistics; export into a new or empty folder")
        if existing.to_json() == stats.to_json():
            del files[sidecar]  # the same statistics (an export from before content hashes lacks only the hash)
    for path, text in files.items():
        if path.exists() and path.read_text(errors="replace") != text:
            raise StatsFileError(f"{path}: exists with other contents (another layout or format version); export "
                                 "into a new or empty folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for path, text in files.items():
            write_text_atomic(path, text)
    except OSError as exc:
        raise StatsFileError(f"{out}: cannot write the export ({exc.strerror or exc}: {exc.filename or out})") from exc
    print(f"wrote {target} and {sidecar} ({stats.fingerprint}, layout {layout.name})")
    if args.format == "lerobot":
        print(f"  {_order_note(columns)}" + ("; pass --dataset DATASET to write a dataset's feature order" if columns is None else ""))
    if args.format == "openpi":  # what the robot checks in the server's metadata (TrainConfig.policy_metadata)
        print("policy_metadata: " + json.dumps({"fan_stats_fingerprint": stats.fingerprint, "fan_action_space": layout.action_space,
                                                "fan_layout": layout.name, "fan_layout_fingerprint": layout.fingerprint}))
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    """turn an openpi norm_stats.json or LeRobot stats.json into a stats file

    after the options:
    FILE_OR_DIR: the file, an export folder, openpi's asset folder or a LeRobot dataset (its meta/stats.json).
    A fan_ros export comes back with the same fingerprint; a stats.json LeRobot wrote is taken as written, with a
    note on how FAN's values then differ from LeRobot's.

    examples:
      fan_ros stats import build/openpi/norm_stats.json -o build/from_openpi.json
      fan_ros stats import build/lerobot -o build/from_lerobot.json --format lerobot
      fan_ros stats import ~/lerobot/my_dataset -o build/from_dataset.json
    """
    source = Path(args.source)
    fmt = args.format
    if source.is_dir():  # an export folder, openpi's asset folder or a LeRobot dataset (its meta/stats.json)
        source, fmt = _asset_file(source, fmt)
    elif fmt is None:
        fmt = next((f for f, name in FORMATS.items() if source.name == name), None)
        if fmt is None:
            raise StatsFileError(f"{source}: cannot tell the format from the name; pass --format openpi|lerobot")
    data = read_json(source, StatsFileError)
    names = load_embodiment(args.embodiment).names
    if fmt == "openpi":
        stats = from_openpi(data, names, str(source), args.protocol)
    else:
        columns = _lerobot_columns(source, args.embodiment)
        stats = from_lerobot(data, names, str(source), args.protocol, columns.names if columns else None)
    stats.save(args.output)
    print(f"wrote {args.output} ({stats.fingerprint}) from {fmt} {source}")
    if fmt == "lerobot":
        print(f"  {_order_note(columns)}")
    for note in stats.provenance.get("differs_from_lerobot", {}).values():
        print(f"note: {note}")
    return 0


def cmd_protocols(args: argparse.Namespace) -> int:
    """every protocol's statistics per stage of a task stream, with a coverage report

    For a task stream, the statistics each protocol (ANS-I..IV, FAN, FAN-exp) uses at each stage for current-task
    training, replay and evaluation, plus a coverage report (JSON + Markdown + PNG).

    after the options:
    each TASK_BAG is one task, in stream order: a bag whose episodes are split at fan/episode markers, or a
    folder with one bag per episode. --calibration is the calibration set (bags) or a frozen stats file.

    example:
      fan_ros stats protocols --calibration bags/calibration/sample \\
          --stream bags/tasks/press_button.mcap bags/tasks/stack_bowls.mcap bags/tasks/push_box.mcap -o out/protocols
    """
    from ..calibration.report import protocols_report

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DegenerateDimensionWarning)
        report = protocols_report(Path(args.calibration), [Path(s) for s in args.stream], Path(args.output),
                                  load_embodiment(args.embodiment), seed=args.seed)
    print(Path(report["markdown_path"]).read_text())
    print(f"wrote {args.output}/report.json, report.md, intervals.png and stats/")
    return 0
