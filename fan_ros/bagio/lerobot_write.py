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

`version="v2.1"` writes the layout LeRobot used before v3.0, which the LeRobot openpi pins reads (openpi's
pyproject: lerobot at commit 0cf86487, CODEBASE_VERSION "v2.1"; facts from its lerobot/common/datasets/): one
parquet per episode, data/chunk-000/episode_{episode_index:06d}.parquet, with datasets' feature metadata in its
schema (that loader reads the parquet without info.json's features: images decode only through it);
meta/episodes.jsonl ({episode_index, tasks, length}), meta/tasks.jsonl ({task_index, task}) and
meta/episodes_stats.jsonl, per-episode statistics of the frames, from which v2.1 aggregates its own statistics
(it never reads meta/stats.json). openpi normalizes with its assets' norm_stats.json instead: `fan_ros stats
export --format openpi` writes FAN's there; meta/fan_ros_norm_stats.json is the frozen file.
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

__all__ = ["export_lerobot", "ExportSummary", "VERSIONS"]

VERSIONS = ("v3.0", "v2.1")
DATA_FILE = "data/chunk-000/file-000.parquet"
EPISODES_FILE = "meta/episodes/chunk-000/file-000.parquet"
DATA_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
DATA_PATH_V21 = "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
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


@dataclass
class _Frames:
    """The exported frames, column by column, and what the metadata says of them."""

    columns: dict[str, list[np.ndarray]]
    images: dict[str, list[dict]]  # feature -> a struct cell per frame
    camera_frames: dict[str, list[np.ndarray]]  # camera -> its frames per episode
    shapes: dict[str, tuple[int, int]]
    rows: list[dict]  # per episode
    tasks: list[str]
    frames: int


def _frames(episodes: Sequence[Episode], names: Sequence[str], fps: float, cameras: Sequence[str],
            task_text: Mapping[str, str], progress: Callable[[int], None] | None) -> _Frames:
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
        text = task_text.get(episode.task, episode.task)
        columns["action"].append(episode.actions.astype(np.float32))
        columns["observation.state"].append(episode.states.astype(np.float32))
        columns["timestamp"].append((np.arange(n) / fps).astype(np.float32))
        columns["frame_index"].append(np.arange(n, dtype=np.int64))
        columns["episode_index"].append(np.full(n, e_index, dtype=np.int64))
        columns["index"].append(np.arange(start, start + n, dtype=np.int64))
        columns["task_index"].append(np.full(n, tasks.index(text), dtype=np.int64))
        rows.append({"episode_index": e_index, "tasks": [text], "length": n, "data/chunk_index": 0, "data/file_index": 0,
                     "dataset_from_index": start, "dataset_to_index": start + n, "meta/episodes/chunk_index": 0,
                     "meta/episodes/file_index": 0})
        start += n
        if progress is not None:
            progress(e_index + 1)
    return _Frames(columns, images, camera_frames, shapes, rows, tasks, start)


def _table(f: _Frames, cameras: Sequence[str], episode: int | None = None, *, hf_features: dict | None = None):
    """The data table of every frame (or of one episode's), one column per feature."""
    import pyarrow as pa

    pick = (lambda parts: np.concatenate(parts)) if episode is None else (lambda parts: parts[episode])

    def vectors(key: str) -> pa.Array:
        flat = pick(f.columns[key])
        return pa.FixedSizeListArray.from_arrays(pa.array(flat.reshape(-1)), flat.shape[1])

    image_type = pa.struct([("bytes", pa.binary()), ("path", pa.string())])
    lo, hi = (0, f.frames) if episode is None else (f.rows[episode]["dataset_from_index"], f.rows[episode]["dataset_to_index"])
    table = pa.table({"action": vectors("action"), "observation.state": vectors("observation.state"),
                      **{k: pa.array(pick(f.columns[k])) for k in ("timestamp", "frame_index", "episode_index", "index",
                                                                      "task_index")},
                      **{camera_feature(c): pa.array(f.images[camera_feature(c)][lo:hi], image_type) for c in cameras}})
    if hf_features is not None:  # what datasets.Features.to_dict() writes, so the loader decodes the images
        table = table.replace_schema_metadata({b"huggingface": json.dumps({"info": {"features": hf_features}}).encode()})
    return table


def _hf_features(features: Mapping[str, Mapping]) -> dict:
    out = {}
    for key, ft in features.items():
        if ft["dtype"] == "image":
            out[key] = {"_type": "Image"}
        elif ft["shape"] == [1]:
            out[key] = {"dtype": ft["dtype"], "_type": "Value"}
        else:
            out[key] = {"feature": {"dtype": ft["dtype"], "_type": "Value"}, "length": ft["shape"][0], "_type": "Sequence"}
    return out


def _vector_stats(values: np.ndarray) -> dict[str, list]:
    x = values.astype(np.float64)
    return {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(), "std": x.std(0).tolist(),
            "count": [int(len(x))]}


def export_lerobot(episodes: Sequence[Episode], out: str | os.PathLike[str], stats: NormStats, embodiment: Embodiment, *,
                   fps: float, cameras: Sequence[str] = (), task_text: Mapping[str, str] | None = None,
                   sources: Sequence[str | os.PathLike[str]] = (), version: str = "v3.0",
                   progress: Callable[[int], None] | None = None) -> ExportSummary:
    """Write `episodes` (one state per action; with `cameras`, their frames per action) as a LeRobot dataset in
    LeRobot's `version` layout (v3.0, or v2.1 for openpi's pinned LeRobot) in the new or empty folder `out`,
    under the frozen `stats` (which must name the embodiment's dimensions). `task_text` maps a task name to the
    text stored for it (a prompt); `sources` are the bags, named with their sha256 in meta/fan_ros_export.json.
    DatasetError naming the folder or episode otherwise."""
    import pyarrow.parquet as pq

    root = Path(out)
    if version not in VERSIONS:
        raise DatasetError(f"LeRobot layout {version!r}: one of {list(VERSIONS)}")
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
    f = _frames(episodes, names, fps, cameras, dict(task_text or {}), progress)
    vector = {"dtype": "float32", "shape": [len(names)], "names": names}
    features = {"action": dict(vector), "observation.state": dict(vector),
                **{camera_feature(c): {"dtype": "image", "shape": [*f.shapes[c], 3], "names": ["height", "width", "channels"]}
                   for c in cameras}, **_DEFAULT_FEATURES}
    fps_value = int(fps) if float(fps).is_integer() else float(fps)
    totals = {"total_episodes": len(episodes), "total_frames": f.frames, "total_tasks": len(f.tasks)}
    export = {"format": "fan_ros/lerobot_export@1", "lerobot_layout": version, "frozen_statistics": stats.fingerprint,
              "protocol": stats.protocol, "episodes": len(episodes), "frames": f.frames, "fps": fps_value, "tasks": f.tasks,
              "cameras": list(cameras), "timestamps": "frame_index / fps (the recorded stamps are not stored)",
              "sources": [{"path": str(s), "sha256": sha256_file(s)} for s in sources]}
    texts: dict[str, str] = {"meta/fan_ros_norm_stats.json": stats.dumps(),
                             "meta/fan_ros_export.json": json.dumps(export, indent=2) + "\n"}
    try:
        if version == "v3.0":
            import pyarrow as pa

            info = {"codebase_version": "v3.0", "robot_type": embodiment.name, **totals, "chunks_size": CHUNKS_SIZE,
                    "data_files_size_in_mb": DATA_FILES_SIZE_IN_MB, "video_files_size_in_mb": VIDEO_FILES_SIZE_IN_MB,
                    "fps": fps_value, "splits": {"train": f"0:{len(episodes)}"}, "data_path": DATA_PATH,
                    "video_path": None, "features": features}
            camera_stats = {camera_feature(c): _camera_stats(np.concatenate(f.camera_frames[c])) for c in cameras}
            texts["meta/stats.json"] = json.dumps({**to_lerobot(stats), **camera_stats}, indent=2) + "\n"
            for sub in ("data/chunk-000", "meta/episodes/chunk-000"):
                (root / sub).mkdir(parents=True, exist_ok=True)
            pq.write_table(_table(f, cameras), root / DATA_FILE)
            episodes_table = pa.table({k: pa.array([r[k] for r in f.rows], pa.list_(pa.string()) if k == "tasks" else pa.int64())
                                       for k in f.rows[0]})
            pq.write_table(episodes_table, root / EPISODES_FILE)
            pq.write_table(_tasks_table(f.tasks), root / "meta" / "tasks.parquet")
        else:
            info = {"codebase_version": "v2.1", "robot_type": embodiment.name, **totals, "total_videos": 0,
                    "total_chunks": 1, "chunks_size": CHUNKS_SIZE, "fps": fps_value, "splits": {"train": f"0:{len(episodes)}"},
                    "data_path": DATA_PATH_V21, "video_path": None, "features": features}
            hf = _hf_features(features)
            (root / "data" / "chunk-000").mkdir(parents=True, exist_ok=True)
            for e in range(len(episodes)):
                pq.write_table(_table(f, cameras, e, hf_features=hf),
                               root / DATA_PATH_V21.format(episode_chunk=0, episode_index=e))
            lines = lambda items: "".join(json.dumps(i) + "\n" for i in items)  # noqa: E731
            texts["meta/episodes.jsonl"] = lines({k: r[k] for k in ("episode_index", "tasks", "length")} for r in f.rows)
            texts["meta/tasks.jsonl"] = lines({"task_index": i, "task": t} for i, t in enumerate(f.tasks))
            texts["meta/episodes_stats.jsonl"] = lines(
                {"episode_index": e, "stats": {"action": _vector_stats(f.columns["action"][e]),
                                               "observation.state": _vector_stats(f.columns["observation.state"][e]),
                                               **{camera_feature(c): _camera_stats(f.camera_frames[c][e]) for c in cameras}}}
                for e in range(len(episodes)))
        texts["meta/info.json"] = json.dumps(info, indent=4) + "\n"
        for rel, text in texts.items():
            (root / rel).parent.mkdir(parents=True, exist_ok=True)
            write_text_atomic(root / rel, text)
    except OSError as exc:
        raise DatasetError(f"{root}: cannot write the dataset ({exc.strerror or exc}: {exc.filename or root})") from exc
    return ExportSummary(root, len(episodes), f.frames, tuple(f.tasks), tuple(cameras), float(fps))
