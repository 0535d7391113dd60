"""LeRobot datasets as a statistics source: exact statistics of their action and state columns.

A LeRobot dataset is a folder with `meta/info.json` (features, shapes, names, the `data_path` template) and
the frames in parquet files: `data/chunk-*/file-*.parquet` holding many episodes each (v3.0), or
`data/chunk-*/episode_*.parquet`, one per episode (v2.x). Only the two columns the statistics need (`action`
and `observation.state`, lists of floats) are read, with pyarrow, a record batch at a time; images and videos
are never opened (videos/ is not even listed). Episodes (`--episodes`) and tasks (`--task`, by name from
meta/tasks.parquet or meta/tasks.jsonl, matched against each frame's `task_index`) select frames, which is how
per-task statistics (ANS-I style q(D_t)) come out of one multi-task dataset.

Statistics are those of `fan_ros.core.statistics`, exact (equal to np.quantile of the float64 values), through
`dataset.ExactAccumulator` as for bags: while the selected frames fit the buffer (`max_buffer_values` per key,
the CLI's `--max-memory-mb`), each key is held once, dimension by dimension in the column's own dtype (float32
for LeRobot's usual columns: 3.8M frames of 14 dims take 212 MB per key) and `compute_key_stats` runs on one
dimension at a time in float64; otherwise `StreamingStats` (its exact selection passes re-read one column
each), so memory stays bounded whatever the dataset size: the buffer plus one record batch.

Dimensions are mapped by name when meta/info.json names them (any order of the embodiment's names); a
dataset that names none is taken in the embodiment's order, and the provenance says which. Errors are
`DatasetError`s naming the file, the column and the cause.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import os
import re
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import numpy as np

from ..core.embodiment import Embodiment
from ..core.errors import FanError, MissingKeyError
from ..core.interop import LEROBOT_KEYS, column_order
from ..core.protocols import statistics_label
from ..core.jsonio import read_json
from ..core.statistics import KeyStats
from ..core.stats_file import NormStats, sha256_file
from .dataset import DEFAULT_BUFFER_VALUES, ExactAccumulator
from .errors import DatasetColumnError, DatasetError, DatasetLayoutError, DatasetValueError

__all__ = [
    "DatasetError",
    "DatasetLayoutError",
    "DatasetColumnError",
    "DatasetValueError",
    "LeRobotDataset",
    "is_lerobot_dataset",
    "open_lerobot",
    "parse_episodes",
    "compute_lerobot_stats",
    "DatasetColumns",
    "dataset_columns",
    "columns_for_stats_file",
]

#: Rows per record batch read from a parquet file (with 14-D float32 action and state: about 30 MB).
BATCH_ROWS = 1 << 18
ACTION_KEY = "action"
STATE_KEY = "observation.state"
_DATA_PATTERNS = {"v3": "data/chunk-*/file-*.parquet", "v2": "data/chunk-*/episode_*.parquet"}


@dataclass
class LeRobotDataset:
    """A LeRobot dataset's layout: what meta/info.json says and which parquet files hold the frames."""

    root: Path
    info: dict[str, Any]
    version: str
    files: list[Path]
    features: dict[str, Any] = field(default_factory=dict)

    @property
    def info_path(self) -> Path:
        return self.root / "meta" / "info.json"

    @property
    def kind(self) -> str:
        """'calibration' when meta/info.json carries fan_ros's mark ({"fan_ros": {"kind": "calibration"}})."""
        mark = self.info.get("fan_ros")
        return str(mark.get("kind", "unknown")) if isinstance(mark, dict) else "unknown"

    def tasks(self) -> dict[str, int]:
        """Task name -> task_index, from meta/tasks.parquet (v3.0) or meta/tasks.jsonl (v2.x)."""
        parquet, jsonl = self.root / "meta" / "tasks.parquet", self.root / "meta" / "tasks.jsonl"
        if parquet.is_file():
            import pyarrow.parquet as pq

            try:
                table = pq.read_table(parquet)
            except Exception as exc:
                raise DatasetLayoutError(f"{parquet}: cannot read ({exc})") from exc
            if "task_index" not in table.column_names:
                raise DatasetColumnError(f"{parquet}: no column 'task_index' (columns: {table.column_names})")
            text_columns = [n for n in ("task", "__index_level_0__") if n in table.column_names]
            if not text_columns:
                text_columns = [f.name for f in table.schema if str(f.type) in ("string", "large_string")]
            if not text_columns:
                raise DatasetColumnError(f"{parquet}: no column of task names (columns: {table.column_names})")
            names = table.column(text_columns[0]).to_pylist()
            return {str(n): int(i) for n, i in zip(names, table.column("task_index").to_pylist())}
        if jsonl.is_file():
            tasks: dict[str, int] = {}
            for number, line in enumerate(jsonl.read_text(encoding="utf-8").splitlines(), 1):
                if not line.strip():
                    continue
                try:
                    entry = json.loads(line)
                    tasks[str(entry["task"])] = int(entry["task_index"])
                except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
                    raise DatasetLayoutError(f"{jsonl}:{number}: not a task entry ({exc})") from exc
            return tasks
        raise DatasetLayoutError(f"{self.root}: no meta/tasks.parquet or meta/tasks.jsonl to select tasks by name")


def is_lerobot_dataset(path: str | os.PathLike[str]) -> bool:
    """A folder that looks like a LeRobot dataset (meta/info.json, or parquet files under data/chunk-*/)."""
    path = Path(path)
    if not path.is_dir():
        return False
    if (path / "meta" / "info.json").exists():
        return True
    return any(path.glob("data/chunk-*/*.parquet"))


def open_lerobot(path: str | os.PathLike[str]) -> LeRobotDataset:
    """The layout of the LeRobot dataset at `path` (its parquet files in path order)."""
    root = Path(path)
    info_path = root / "meta" / "info.json"
    if not info_path.exists():
        raise DatasetLayoutError(f"{root}: no meta/info.json; a LeRobot dataset describes its features there")
    info = read_json(info_path, DatasetLayoutError)
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict):
        raise DatasetLayoutError(f"{info_path}: no 'features' mapping; not a LeRobot meta/info.json")
    version = str(info.get("codebase_version") or "") or "unknown"  # absent, null or "" alike
    template = info.get("data_path")
    if isinstance(template, str) and template.endswith(".parquet"):
        if Path(template).is_absolute() or ".." in Path(template).parts:
            # (another folder's frames would be read under this dataset's provenance)
            raise DatasetLayoutError(f"{info_path}: data_path {template!r} leads outside the dataset; it must be "
                                     "relative to the dataset folder")
        pattern = re.sub(r"\{[^}]*\}", "*", template)
    else:
        pattern = _DATA_PATTERNS["v2" if version.startswith("v2") else "v3"]
    matched = sorted(root.glob(pattern))
    resolved_root = root.resolve()
    for p in matched:
        if not p.is_file() or p.is_symlink() and resolved_root not in p.resolve().parents:
            what = "not a regular file" if not p.is_file() else f"a link to {p.resolve()}, outside the dataset"
            raise DatasetLayoutError(f"{p}: a data file of {root} that is {what}; refusing to skip or follow it")
    files = matched
    if not files:
        raise DatasetLayoutError(f"{root}: no parquet files matching {pattern} (meta/info.json data_path {template!r})")
    return LeRobotDataset(root, info, version, files, info["features"])


#: The most episodes one selection may name (LeRobot's largest datasets hold about 10^5), and the largest index:
#: a selection is expanded to its indices, so an unbounded range would exhaust memory before anything is read.
MAX_SELECTED_EPISODES = 1_000_000
MAX_EPISODE_INDEX = 2**63 - 1


def parse_episodes(text: str) -> list[int]:
    """'0-9,12,20-21' -> [0, ..., 9, 12, 20, 21]."""
    spans: list[tuple[int, int]] = []
    for part in text.split(","):
        part = part.strip()
        match = re.fullmatch(r"(\d+)(?:\s*-\s*(\d+))?", part)
        if not match:
            raise DatasetError(f"--episodes: {part!r} is not an episode index or a range like 0-9")
        lo = int(match.group(1))
        hi = int(match.group(2)) if match.group(2) else lo
        if hi > MAX_EPISODE_INDEX:
            raise DatasetError(f"--episodes: {part!r} names an index beyond {MAX_EPISODE_INDEX} (episode indices are int64)")
        if hi < lo:
            raise DatasetError(f"--episodes: range {part!r} runs backwards")
        spans.append((lo, hi))
    count = sum(hi - lo + 1 for lo, hi in spans)
    if count > MAX_SELECTED_EPISODES:
        raise DatasetError(f"--episodes {text!r} names {count} episodes; at most {MAX_SELECTED_EPISODES:,} can be selected")
    return sorted({i for lo, hi in spans for i in range(lo, hi + 1)})


def _ranges(values: Sequence[int]) -> str:
    """[0, 1, 2, 5] -> '0-2,5'."""
    values = sorted(values)
    parts, start = [], None
    for i, v in enumerate(values):
        if start is None:
            start = v
        if i + 1 == len(values) or values[i + 1] != v + 1:
            parts.append(str(start) if start == v else f"{start}-{v}")
            start = None
    return ",".join(parts)


# -- columns ----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Column:
    """How one key is read: its column, width, the permutation onto the embodiment's names, the value dtype."""

    key: str
    dim: int
    permutation: np.ndarray | None  # dataset column of each embodiment dimension; None: already in order
    order: str  # 'by name' or 'positional (...)'
    dtype: np.dtype


def _feature_names(spec: Any) -> list[str] | None:
    names = spec.get("names") if isinstance(spec, dict) else None
    if isinstance(names, dict) and len(names) == 1:
        names = next(iter(names.values()))
    if names is None:
        return None
    if isinstance(names, list) and all(isinstance(n, str) for n in names):
        return list(names)
    return []  # present but not a list of names


#: How a key's dimensions are ordered when meta/info.json names none of them.
POSITIONAL = "positional (meta/info.json names none)"


def _named_dims(info_path: Path, features: dict[str, Any], key: str, embodiment: Embodiment) -> list[str] | None:
    """The names meta/info.json gives `key`'s dimensions, in column order (each an embodiment name, each once),
    or None where it names none; DatasetColumnError naming the file and the columns where they cannot be mapped."""
    spec = features.get(key)
    if spec is None:
        raise DatasetColumnError(f"{info_path}: no feature '{key}' (features: {sorted(features)})")
    shape = spec.get("shape") if isinstance(spec, dict) else None
    if not (isinstance(shape, list) and len(shape) == 1 and isinstance(shape[0], int)):
        raise DatasetColumnError(f"{info_path}: feature '{key}' has shape {shape!r}; statistics need a 1-D vector")
    if shape[0] != embodiment.dim:
        raise DatasetColumnError(f"{info_path}: feature '{key}' has {shape[0]} dims; the embodiment "
                                 f"{embodiment.name} has {embodiment.dim} ({', '.join(embodiment.names)})")
    names = _feature_names(spec)
    if names is None:
        return None
    if len(names) != shape[0] or len(set(names)) != len(names) or set(names) != set(embodiment.names):
        found = [f"{what} {listed}" for what, listed in (
            ("unknown", [n for n in names if n not in set(embodiment.names)]),
            ("absent", [n for n in embodiment.names if n not in set(names)]),
            ("repeated", sorted({n for n in names if names.count(n) > 1}))) if listed and names]  # [] = not names
        raise DatasetColumnError(
            f"{info_path}: feature '{key}' names {spec.get('names')}, not the {embodiment.dim} dimensions "
            f"of the embodiment {embodiment.name} ({', '.join(embodiment.names)}{''.join('; ' + f for f in found)}); "
            "dimensions are matched by name: pass --embodiment with a YAML whose names are the dataset's")
    return names


def _column(dataset: LeRobotDataset, key: str, embodiment: Embodiment) -> _Column:
    names = _named_dims(dataset.info_path, dataset.features, key, embodiment)
    if names is None:
        return _Column(key, embodiment.dim, None, POSITIONAL, np.dtype(np.float64))
    permutation = column_order(embodiment.names, names, f"{dataset.info_path}: feature '{key}'")
    if np.array_equal(permutation, np.arange(embodiment.dim)):
        permutation = None
    return _Column(key, embodiment.dim, permutation, "by name", np.dtype(np.float64))


@dataclass(frozen=True)
class DatasetColumns:
    """The order of a LeRobot dataset's state and action dimensions, from its meta/info.json alone."""

    info_path: Path
    names: dict[str, tuple[str, ...]]  # "state"/"action" -> the embodiment's names in the dataset's column order
    order: dict[str, str]  # "state"/"action" -> "by name" or POSITIONAL

    def describe(self) -> str:
        if all(o == "by name" for o in self.order.values()):
            return f"dimensions mapped by the feature names in {self.info_path}"
        return "; ".join(f"{LEROBOT_KEYS[k]} {o}" for k, o in self.order.items()) + \
            f" in {self.info_path}: taken in the embodiment's order"


def dataset_columns(root: str | os.PathLike[str], embodiment: Embodiment) -> DatasetColumns:
    """How the statistics vectors of the dataset at `root` are ordered: by the feature names of its
    meta/info.json (any order of the embodiment's names), or the embodiment's order where it names none.
    Unlike open_lerobot it needs no parquet files (an asset folder holding only meta/ is enough)."""
    info_path = Path(root) / "meta" / "info.json"
    info = read_json(info_path, DatasetLayoutError)
    if not isinstance(info, dict) or not isinstance(info.get("features"), dict):
        raise DatasetLayoutError(f"{info_path}: no 'features' mapping; not a LeRobot meta/info.json")
    names, order = {}, {}
    for key, feature in LEROBOT_KEYS.items():
        named = _named_dims(info_path, info["features"], feature, embodiment)
        names[key] = tuple(named) if named is not None else tuple(embodiment.names)
        order[key] = "by name" if named is not None else POSITIONAL
    return DatasetColumns(info_path, names, order)


def columns_for_stats_file(path: str | os.PathLike[str], embodiment: Embodiment) -> DatasetColumns | None:
    """The column order of the dataset a LeRobot stats.json belongs to: a `meta/stats.json` beside a
    meta/info.json (the dataset's own, or an export into DATASET/meta); None for a file standing alone."""
    path = Path(path)
    if path.parent.name == "meta" and (path.parent / "info.json").is_file():
        return dataset_columns(path.parent.parent, embodiment)
    return None


def _value_dtype(files: Sequence[Path], columns: list[_Column]) -> list[_Column]:
    """Check every file has the columns as lists of floats of the right size (parquet footers only), and
    choose the dtype to hold each key in: float32 when every file's values are float32 or narrower."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    narrow = {c.key: True for c in columns}
    for path in files:
        try:
            schema = pq.read_schema(path)
        except Exception as exc:
            raise DatasetLayoutError(f"{path}: not a readable parquet file ({exc})") from exc
        for c in columns:
            index = schema.get_field_index(c.key)
            if index < 0:
                raise DatasetColumnError(f"{path}: no column '{c.key}' (columns: {schema.names})")
            kind = schema.field(index).type
            if not (pa.types.is_list(kind) or pa.types.is_large_list(kind) or pa.types.is_fixed_size_list(kind)):
                raise DatasetColumnError(f"{path}: column '{c.key}' is {kind}, not a list of numbers")
            if pa.types.is_fixed_size_list(kind) and kind.list_size != c.dim:
                raise DatasetColumnError(f"{path}: column '{c.key}' holds {kind.list_size} values per frame; "
                                         f"expected {c.dim}")
            value = kind.value_type
            if not pa.types.is_floating(value):
                raise DatasetColumnError(f"{path}: column '{c.key}' holds {value}, not floating-point numbers")
            narrow[c.key] &= value.bit_width <= 32
    return [_Column(c.key, c.dim, c.permutation, c.order, np.dtype(np.float32 if narrow[c.key] else np.float64))
            for c in columns]


def _values(array, path: Path, column: _Column, first_row: int, names: Sequence[str]) -> np.ndarray:
    """(m, dim) values of a list column of a record batch, in the embodiment's order; refuses nulls, ragged
    rows and non-finite values, naming the file, the column and the row (0-based, within the file)."""
    import pyarrow as pa

    where = f"{path}: column '{column.key}'"
    if array.null_count:
        row = int(np.flatnonzero(~np.asarray(array.is_valid()))[0])
        raise DatasetValueError(f"{where} row {first_row + row}: null instead of {column.dim} values")
    if not pa.types.is_fixed_size_list(array.type):
        lengths = np.diff(np.asarray(array.offsets))
        ragged = np.flatnonzero(lengths != column.dim)
        if ragged.size:
            row = int(ragged[0])
            raise DatasetColumnError(f"{where} row {first_row + row}: {int(lengths[row])} values, expected {column.dim} "
                                     f"(ragged lists: {ragged.size} of {len(lengths)} rows in this batch)")
    flat = array.flatten()
    if flat.null_count:
        row = int(np.flatnonzero(~np.asarray(flat.is_valid()))[0]) // column.dim
        raise DatasetValueError(f"{where} row {first_row + row}: a null value")
    values = flat.to_numpy(zero_copy_only=False).reshape(-1, column.dim)
    if column.permutation is not None:
        values = values[:, column.permutation]
    finite = np.isfinite(values)
    if not finite.all():
        rows, dims = np.nonzero(~finite)
        raise DatasetValueError(f"{where} row {first_row + int(rows[0])}: {values[rows[0], dims[0]]} in '{names[dims[0]]}' "
                                f"({len(np.unique(rows))} non-finite row(s) in this batch)")
    return values


# -- the frames ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Selection:
    episodes: frozenset[int] | None
    task_indices: frozenset[int] | None

    @property
    def columns(self) -> list[str]:
        return (["episode_index"] if self.episodes is not None else []) + (["task_index"] if self.task_indices is not None else [])

    def mask(self, batch, path: Path) -> np.ndarray | None:
        keep = None
        for name, wanted in (("episode_index", self.episodes), ("task_index", self.task_indices)):
            if wanted is None:
                continue
            values = np.asarray(batch.column(name).to_numpy(zero_copy_only=False))
            hit = np.isin(values, np.fromiter(wanted, dtype=np.int64, count=len(wanted)))
            keep = hit if keep is None else keep & hit
        return keep


_EPISODE_FILE = re.compile(r"episode_(\d+)\.parquet")


def _files_for(dataset: LeRobotDataset, selection: _Selection) -> list[Path]:
    """The parquet files to read: all, less the v2.x per-episode files of episodes not selected."""
    if selection.episodes is None:
        return list(dataset.files)
    out = []
    for path in dataset.files:
        match = _EPISODE_FILE.fullmatch(path.name)
        if match is None or int(match.group(1)) in selection.episodes:
            out.append(path)
    return out


def _batches(files: Sequence[Path], columns: list[str], selection: _Selection) -> Iterator[tuple[Path, int, Any, np.ndarray | None]]:
    """(file, first row of the batch in the file, record batch, selected rows or None for all)."""
    import pyarrow.parquet as pq

    wanted = list(dict.fromkeys([*columns, *selection.columns]))
    for path in files:
        try:
            reader = pq.ParquetFile(path)
        except Exception as exc:
            raise DatasetLayoutError(f"{path}: not a readable parquet file ({exc})") from exc
        missing = [c for c in selection.columns if reader.schema_arrow.get_field_index(c) < 0]
        if missing:
            raise DatasetColumnError(f"{path}: no column {missing[0]!r} to select frames by (columns: "
                                     f"{reader.schema_arrow.names})")
        row = 0
        try:
            # pyarrow's own threads only contend with ours on small machines (measured 2.7x slower on 2 cores)
            for batch in reader.iter_batches(batch_size=BATCH_ROWS, columns=wanted, use_threads=False):
                yield path, row, batch, selection.mask(batch, path)
                row += batch.num_rows
        except (OSError, ValueError) as exc:
            if isinstance(exc, FanError):
                raise
            raise DatasetLayoutError(f"{path}: cannot read it from row {row} on ({exc})") from exc
        finally:
            reader.close()


def _count(files: Sequence[Path], selection: _Selection) -> tuple[int, set[int]]:
    """How many frames the selection holds (from the parquet footers when nothing is selected), and which of
    the asked-for episodes have frames."""
    import pyarrow.parquet as pq

    if not selection.columns:
        total = 0
        for path in files:
            try:
                total += pq.ParquetFile(path).metadata.num_rows
            except Exception as exc:
                raise DatasetLayoutError(f"{path}: not a readable parquet file ({exc})") from exc
        return total, set()
    total, found = 0, set()
    for _, _, batch, mask in _batches(files, [], selection):
        total += int(mask.sum())
        if selection.episodes is not None:
            episodes = np.asarray(batch.column("episode_index").to_numpy(zero_copy_only=False))
            found.update(np.unique(episodes[np.isin(episodes, list(selection.episodes))]).tolist())
    return total, found


def _content_hash(root: Path, paths: Sequence[Path]) -> str:
    """sha256 over '<path relative to the dataset>\\t<sha256 of the file>\\n' of every file, in path order."""
    digest = hashlib.sha256()
    for path in sorted(paths, key=lambda p: p.relative_to(root).as_posix()):
        digest.update(f"{path.relative_to(root).as_posix()}\t{sha256_file(path)}\n".encode())
    return "sha256:" + digest.hexdigest()


def compute_lerobot_stats(
    path: str | os.PathLike[str],
    embodiment: Embodiment,
    *,
    episodes: Sequence[int] | None = None,
    tasks: Sequence[str] | None = None,
    protocol: str | None = None,
    allow_non_calibration: bool = False,
    max_buffer_values: int = DEFAULT_BUFFER_VALUES,
    action_key: str = ACTION_KEY,
    state_key: str = STATE_KEY,
    progress: Callable[[Path], None] | None = None,
) -> NormStats:
    """Exact statistics of the action and state of the selected frames of a LeRobot dataset.

    Protocol as for bags: FAN only for a dataset marked as calibration (meta/info.json `fan_ros.kind`) unless
    `allow_non_calibration`; by default `dataset`, i.e. q(D) of the selected frames. `progress` is called with
    each parquet file as it is read.
    """
    dataset = open_lerobot(path)
    calibration = dataset.kind == "calibration"
    protocol = statistics_label(
        protocol, from_calibration=calibration, force=allow_non_calibration,
        source=f"the LeRobot dataset {dataset.root} is not marked as calibration (its meta/info.json has no "
               f"\"fan_ros\": {{\"kind\": \"calibration\"}})")
    task_indices = None
    hashed = [dataset.info_path]
    if tasks:
        known = dataset.tasks()
        hashed.append(next(p for p in (dataset.root / "meta" / "tasks.parquet", dataset.root / "meta" / "tasks.jsonl")
                           if p.is_file()))
        unknown = [t for t in tasks if t not in known]
        if unknown:
            shown = sorted(known)[:10]
            raise MissingKeyError(f"{dataset.root}: task(s) {unknown} not in its meta/tasks; it has {len(known)}: "
                                  f"{shown}{' ...' if len(known) > 10 else ''}")
        task_indices = frozenset(known[t] for t in tasks)
    selection = _Selection(frozenset(int(e) for e in episodes) if episodes is not None else None, task_indices)
    files = _files_for(dataset, selection)
    if not files:
        raise DatasetError(f"{dataset.root}: no parquet file holds episodes {_ranges(episodes or [])}")
    columns = _value_dtype(files, [_column(dataset, action_key, embodiment), _column(dataset, state_key, embodiment)])
    hasher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fan_ros-sha256")
    content = hasher.submit(_content_hash, dataset.root, [*hashed, *files])
    hasher.shutdown(wait=False)
    try:
        count, found = _count(files, selection)
        missing = sorted(selection.episodes - found) if selection.episodes is not None else []
        if missing:  # a typo in --episodes is an error, not a smaller sample
            raise DatasetError(f"{dataset.root}: episodes {_ranges(missing)} asked for are not in the dataset")
        if count == 0:
            raise DatasetError(f"{dataset.root}: the selection ({_describe(selection, tasks)}) holds no frames")
        action, state, passes = _accumulate(dataset.root, files, columns, selection, count, embodiment.names,
                                            max_buffer_values, progress)
        how = "in memory, one pass" if passes == 1 else f"bounded memory, {passes} passes"
    except BaseException:
        content.cancel()
        raise
    provenance = {
        "source": "calibration dataset (LeRobot)" if calibration else "non-calibration dataset: LeRobot",
        "dataset": {
            "path": str(dataset.root),
            "format": f"LeRobot {dataset.version}",
            "sha256": content.result(),
            "sha256_of": "'<relative path>\\t<sha256 of the file>\\n' of meta/info.json (and meta/tasks when "
                         "selecting tasks) and every parquet file read, in path order",
            "files_read": len(files),
            "kind": dataset.kind,
            "action_column": action_key,
            "state_column": state_key,
            "dimension_order": {c.key: c.order for c in columns},
            "episodes": "all" if selection.episodes is None else _ranges(sorted(selection.episodes)),
            "tasks": "all" if not tasks else list(tasks),
            "computed": how,
        },
        "action_samples": action.count,
        "state_samples": state.count,
        "state_sampling": "the state of each frame (the observation its action was taken from)",
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "embodiment": embodiment.name,
        "tool": "fan_ros stats compute",
    }
    return NormStats(action, state, protocol, provenance)


def _describe(selection: _Selection, tasks: Sequence[str] | None) -> str:
    parts = []
    if selection.episodes is not None:
        parts.append(f"episodes {_ranges(sorted(selection.episodes))}")
    if tasks:
        parts.append(f"tasks {list(tasks)}")
    return ", ".join(parts) or "every frame"


def _accumulate(root: Path, files, columns: list[_Column], selection: _Selection, count: int, names,
                max_buffer_values: int, progress) -> tuple[KeyStats, KeyStats, int]:
    """Both keys' statistics in one pass over the two columns (more, one column each, past the buffer)."""
    accumulators = [ExactAccumulator(names, count, max_buffer_values=max_buffer_values, what=c.key, dtype=c.dtype)
                    for c in columns]
    last = None
    for path, row, batch, mask in _batches(files, [c.key for c in columns], selection):
        if progress and path != last:
            progress(path)
            last = path
        for c, acc in zip(columns, accumulators):
            values = _values(batch.column(c.key), path, c, row, names)
            acc.add(values if mask is None else values[mask])
    if accumulators[0].count != count:  # the files changed under us
        # the count is over all the files, so the dataset is named, not one of its files
        raise DatasetError(f"{root}: {accumulators[0].count} frames read where {count} were counted in its "
                           f"{len(files)} data file(s); was the dataset being written?")

    def source(column: _Column) -> Callable[[], Iterator[np.ndarray]]:
        def again() -> Iterator[np.ndarray]:
            for path, row, batch, mask in _batches(files, [column.key], selection):
                values = _values(batch.column(column.key), path, column, row, names)
                yield values if mask is None else values[mask]
        return again

    action = accumulators[0].finish(source(columns[0]))
    state = accumulators[1].finish(source(columns[1]))
    return action, state, max(acc.passes for acc in accumulators)
