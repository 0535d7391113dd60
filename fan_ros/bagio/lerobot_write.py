"""Demonstration bags as a LeRobot dataset (codebase_version v3.0) that LeRobot's `LeRobotDataset` and openpi's
LeRobot data configs load, with FAN's frozen statistics in it.

The layout is LeRobot's v3.0 one, as its own writer lays it out (facts read in huggingface/lerobot v0.4.4,
src/lerobot/datasets/utils.py; the loader checked at v0.4.0 and v0.4.4):
- meta/info.json: codebase_version, robot_type, totals, chunks_size, file sizes, fps, splits, data_path,
  video_path (null: frames are stored as images, not videos), features (dtype, shape, names), with the five
  default features (timestamp float32, frame_index, episode_index, index, task_index int64; shape [1]);
- data/chunk-000/file-000.parquet: exactly one column per feature (the loader refuses any other column):
  `action` and `observation.state` as fixed-size lists of float32 named by the embodiment, camera frames
  `observation.images.<camera>` as struct<bytes, path> holding PNG bytes (LeRobot's "image" dtype); `index` is
  the global row 0..N-1 and timestamps are frame_index / fps (LeRobot's delta_timestamps assume that grid);
- meta/tasks.parquet: the task strings as its pandas index and a task_index column (written with the pandas
  metadata that makes them the index: without it LeRobot returns the task's number as its text);
- meta/episodes/chunk-000/file-000.parquet: one row per episode in episode order (episode_index, tasks,
  length, data/chunk_index, data/file_index, dataset_from_index, dataset_to_index (exclusive),
  meta/episodes/chunk_index, meta/episodes/file_index);
- meta/stats.json: FAN's frozen statistics for action and observation.state, as `fan_ros stats export --format
  lerobot` writes them (LeRobot's QUANTILES mode then normalizes as FAN does), and per-channel statistics of
  each camera's frames on LeRobot's 0..1 scale (its trainer overwrites camera mean/std with ImageNet's in place,
  so the entries must exist); beside it meta/fan_ros_norm_stats.json, the frozen file with its fingerprint, and
  meta/fan_ros_export.json, what was exported from which bags.
So `fan_ros stats verify FROZEN --against DIR` checks the dataset by its feature names.
"""

from __future__ import annotations

import io
import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Mapping, Sequence

import numpy as np

from ..core.embodiment import Embodiment
from ..core.interop import to_lerobot
from ..core.jsonio import write_text_atomic
from ..core.protocols import Episode
from ..core.stats_file import NormStats, sha256_file
from .errors import DatasetError

__all__ = ["export_lerobot", "ExportSummary", "CODEBASE_VERSION"]

CODEBASE_VERSION = "v3.0"
DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
CHUNKS_SIZE = 1000
DATA_FILES_SIZE_IN_MB = 100
VIDEO_FILES_SIZE_IN_MB = 200
_QUANTILES = (1, 10, 50, 90, 99)
_DEFAULT_FEATURES = {name: {"dtype": dtype, "shape": [1], "names": None} for name, dtype in (
    ("timestamp", "float32"), ("frame_index", "int64"), ("episode_index", "int64"), ("index", "int64"),
    ("task_index", "int64"))}


def camera_feature(camera: str) -> str:
    return f"observation.images.{camera}"


@dataclass(frozen=True)
class ExportSummary:
    root: Path
    episodes: int
    frames: int
    tasks: tuple[str, ...]
    cameras: tuple[str, ...]
    fps: float


def _png(frame: np.ndarray) -> bytes:
    from PIL import Image

    buffer = io.BytesIO()
    Image.fromarray(frame).save(buffer, format="PNG")
    return buffer.getvalue()


def _camera_stats(frames: np.ndarray) -> dict[str, list]:
    """Per-channel statistics of (N, H, W, 3) uint8 frames on LeRobot's 0..1 scale, each (3, 1, 1)."""
    x = frames.reshape(-1, 3).astype(np.float64) / 255.0

    def shaped(values: np.ndarray) -> list:
        return [[[float(v)]] for v in values]

    out = {"min": shaped(x.min(0)), "max": shaped(x.max(0)), "mean": shaped(x.mean(0)), "std": shaped(x.std(0)),
           "count": [int(len(frames))]}
    for q in _QUANTILES:
        out[f"q{q:02d}"] = shaped(np.quantile(x, q / 100, axis=0))
    return out


def _tasks_table(tasks: Sequence[str]):
    """meta/tasks.parquet: task_index with the task strings as the pandas index (pandas metadata by hand:
    pandas is not a dependency of fan_ros)."""
    import pyarrow as pa

    table = pa.table({"task_index": pa.array(np.arange(len(tasks), dtype=np.int64)),
                      "__index_level_0__": pa.array(list(tasks), pa.string())})
    pandas_meta = {
        "index_columns": ["__index_level_0__"],
        "column_indexes": [{"name": None, "field_name": None, "pandas_type": "unicode", "numpy_type": "object",
                            "metadata": {"encoding": "UTF-8"}}],
        "columns": [{"name": "task_index", "field_name": "task_index", "pandas_type": "int64", "numpy_type": "int64",
                     "metadata": None},
                    {"name": None, "field_name": "__index_level_0__", "pandas_type": "unicode", "numpy_type": "object",
                     "metadata": None}],
        "creator": {"library": "pyarrow", "version": pa.__version__}, "pandas_version": "2.2.3"}
    return table.replace_schema_metadata({b"pandas": json.dumps(pandas_meta).encode()})


def export_lerobot(episodes: Sequence[Episode], out: str | os.PathLike[str], stats: NormStats, embodiment: Embodiment, *,
                   fps: float, cameras: Sequence[str] = (), task_text: Mapping[str, str] | None = None,
                   sources: Sequence[str | os.PathLike[str]] = (), progress: Callable[[int], None] | None = None) -> ExportSummary:
    """Write `episodes` (one state per action; with `cameras`, their frames per action) as a LeRobot v3.0
    dataset in the new or empty folder `out`, under the frozen `stats` (which must name the embodiment's
    dimensions). `task_text` maps a task name to the text stored for it (a prompt); `sources` are the bags, named
    with their sha256 in meta/fan_ros_export.json. DatasetError naming the folder or episode otherwise."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    root = Path(out)
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise DatasetError(f"{root}: exists and is not an empty folder; a dataset is written into a new one")
    if not episodes:
        raise DatasetError(f"{root}: no episodes to export")
    names = list(embodiment.names)
    for key in ("action", "state"):
        if list(stats.key(key).names) != names:
            raise DatasetError(f"the frozen statistics' {key} names {list(stats.key(key).names)} are not the embodiment "
                               f"{embodiment.name}'s {names}")
    if not (isinstance(fps, (int, float)) and 0 < fps <= 1000):
        raise DatasetError(f"fps must be in (0, 1000], got {fps!r}")
    task_text = dict(task_text or {})
    tasks = list(dict.fromkeys(task_text.get(e.task, e.task) for e in episodes))
    columns: dict[str, list] = {k: [] for k in ("action", "observation.state", "timestamp", "frame_index",
                                                "episode_index", "index", "task_index")}
    images: dict[str, list] = {camera_feature(c): [] for c in cameras}
    camera_frames: dict[str, list[np.ndarray]] = {c: [] for c in cameras}
    shapes: dict[str, tuple[int, int]] = {}
    rows: list[dict] = []
    start = 0
    for e_index, episode in enumerate(episodes):
        n = len(episode.actions)
        where = f"episode {e_index} ({episode.source or episode.task})"
        if episode.states.shape != (n, len(names)) or episode.actions.shape != (n, len(names)):
            raise DatasetError(f"{where}: {episode.actions.shape} actions and {episode.states.shape} states; the "
                               f"dataset needs one {len(names)}-D state per action")
        for what, values in (("actions", episode.actions), ("states", episode.states)):
            if not np.all(np.isfinite(values)):
                raise DatasetError(f"{where}: non-finite {what}")
        if cameras:
            if episode.images is None or episode.images.shape[:2] != (n, len(cameras)):
                raise DatasetError(f"{where}: no frames of {list(cameras)} per action (record the bags with "
                                   "`fan_ros sim demos --cameras ...`)")
            for c_index, camera in enumerate(cameras):
                frames = np.ascontiguousarray(episode.images[:, c_index])
                size = frames.shape[1:3]
                if shapes.setdefault(camera, size) != size:
                    raise DatasetError(f"{where}: {camera} frames are {size}, earlier ones {shapes[camera]}")
                camera_frames[camera].append(frames)
                images[camera_feature(camera)] += [{"bytes": _png(f), "path": f"frame-{k:06d}.png"} for k, f in enumerate(frames)]
        columns["action"].append(episode.actions.astype(np.float32))
        columns["observation.state"].append(episode.states.astype(np.float32))
        columns["timestamp"].append((np.arange(n) / fps).astype(np.float32))
        columns["frame_index"].append(np.arange(n, dtype=np.int64))
        columns["episode_index"].append(np.full(n, e_index, dtype=np.int64))
        columns["index"].append(np.arange(start, start + n, dtype=np.int64))
        columns["task_index"].append(np.full(n, tasks.index(task_text.get(episode.task, episode.task)), dtype=np.int64))
        rows.append({"episode_index": e_index, "tasks": [task_text.get(episode.task, episode.task)], "length": n,
                     "data/chunk_index": 0, "data/file_index": 0, "dataset_from_index": start,
                     "dataset_to_index": start + n, "meta/episodes/chunk_index": 0, "meta/episodes/file_index": 0})
        start += n
        if progress is not None:
            progress(e_index + 1)

    def vectors(key: str) -> pa.Array:
        flat = np.concatenate(columns[key])
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])

    image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    data = pa.table({"action": vectors("action"), "observation.state": vectors("observation.state"),
                     **{k: pa.array(np.concatenate(columns[k])) for k in ("timestamp", "frame_index", "episode_index",
                                                                           "index", "task_index")},
                     **{k: pa.array(v, image_type) for k, v in images.items()}})
    episodes_table = pa.table({k: pa.array([r[k] for r in rows], pa.list_(pa.string()) if k == "tasks" else pa.int64())
                               for k in rows[0]})
    vector = {"dtype": "float32", "shape": [len(names)], "names": names}
    features = {"action": dict(vector), "observation.state": dict(vector),
                **{camera_feature(c): {"dtype": "image", "shape": [*shapes[c], 3], "names": ["height", "width", "channels"]}
                   for c in cameras}, **_DEFAULT_FEATURES}
    fps_value = int(fps) if float(fps).is_integer() else float(fps)
    info = {"codebase_version": CODEBASE_VERSION, "robot_type": embodiment.name, "total_episodes": len(episodes),
            "total_frames": start, "total_tasks": len(tasks), "chunks_size": CHUNKS_SIZE,
            "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB, "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
            "fps": fps_value, "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH, "video_path": None,
            "features": features}
    lerobot_stats = {**to_lerobot(stats), **{camera_feature(c): _camera_stats(np.concatenate(camera_frames[c])) for c in cameras}}
    export = {"format": "fan_ros/lerobot_export@1", "frozen_statistics": stats.fingerprint, "protocol": stats.protocol,
              "episodes": len(episodes), "frames": start, "fps": fps_value, "tasks": tasks, "cameras": list(cameras),
              "timestamps": "frame_index / fps (the recorded stamps are not stored)",
              "sources": [{"path": str(s), "sha256": sha256_file(s)} for s in sources]}
    try:
        for sub in ("data/chunk-000", "meta/episodes/chunk-000"):
            (root / sub).mkdir(parents=True, exist_ok=True)
        pq.write_table(data, root / DATA_FILE)
        pq.write_table(episodes_table, root / EPISODES_FILE)
        pq.write_table(_tasks_table(tasks), root / "meta" / "tasks.parquet")
        write_text_atomic(root / "meta" / "info.json", json.dumps(info, indent=4) + "\n")
        write_text_atomic(root / "meta" / "stats.json", json.dumps(lerobot_stats, indent=2) + "\n")
        write_text_atomic(root / "meta" / "fan_ros_norm_stats.json", stats.dumps())
        write_text_atomic(root / "meta" / "fan_ros_export.json", json.dumps(export, indent=2) + "\n")
    except OSError as exc:
        raise DatasetError(f"{root}: cannot write the dataset ({exc.strerror or exc}: {exc.filename or root})") from exc
    return ExportSummary(root, len(episodes), start, tuple(tasks), tuple(cameras), float(fps))
