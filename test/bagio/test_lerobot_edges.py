"""fan_ros/bagio/lerobot.py in-process, on small LeRobot-layout datasets written here with pyarrow: the
provenance key by key, every refusal word for word (file, column, row, cause), meta/tasks in each of its shapes,
data_path templates and version defaults, names given as a one-entry mapping, the dtype each key is held in
(float32 fits twice the frames of float64 in the buffer), rows past the first record batch, columns the
statistics must never read, a dataset that grows while it is read, and selections at the edges (int64's largest
episode index, bounded memory).

The CLI tests reach these only through `fan_ros` subprocesses, which mutation testing cannot map.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from test_lerobot_source import TASKS, _info, _lists, _table, assert_exact, frames, write_v3, write_v21

from fan_ros.bagio import lerobot as lerobot_module
from fan_ros.bagio.errors import DatasetColumnError, DatasetError, DatasetLayoutError, DatasetValueError
from fan_ros.bagio.lerobot import (MAX_EPISODE_INDEX, compute_lerobot_stats, is_lerobot_dataset, open_lerobot,
                                   parse_episodes)
from fan_ros.core.errors import MissingKeyError, ProtocolError

V3_PATH = "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet"
SHA256_OF = ("'<relative path>\\t<sha256 of the file>\\n' of meta/info.json (and meta/tasks when selecting tasks) and "
             "every parquet file read, in path order")


def write_dataset(root: Path, embodiment, tables, *, paths=None, version="v3.0", data_path=V3_PATH, names="ours",
                  row_group_size=None, **extra) -> Path:
    """A dataset of the given parquet tables (at `paths`, relative; v3.0 file names by default)."""
    (root / "meta").mkdir(parents=True)
    info = _info(version, list(embodiment.names) if names == "ours" else names, data_path=data_path, **extra)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    pq.write_table(pa.table({"task_index": pa.array(np.arange(len(TASKS))), "__index_level_0__": pa.array(TASKS)}),
                   root / "meta" / "tasks.parquet")
    paths = paths or [f"data/chunk-000/file-{k:03d}.parquet" for k in range(len(tables))]
    for rel, table in zip(paths, tables):
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        pq.write_table(table, root / rel, row_group_size=row_group_size)
    return root


def content_hash(root: Path, relative: list[str]) -> str:
    digest = hashlib.sha256()
    for rel in sorted(relative):  # by the relative path as text
        digest.update(f"{rel}\t{'sha256:' + hashlib.sha256((root / rel).read_bytes()).hexdigest()}\n".encode())
    return "sha256:" + digest.hexdigest()


def data_files(root: Path) -> list[Path]:
    return sorted(root.glob("data/*/*.parquet"))


def set_info(root: Path, change) -> Path:
    path = root / "meta" / "info.json"
    info = json.loads(path.read_text())
    change(info)
    path.write_text(json.dumps(info))
    return path


def created_is_utc_now(provenance) -> None:
    created = dt.datetime.fromisoformat(provenance["created"])
    assert created.utcoffset() == dt.timedelta(0) and created.microsecond == 0, provenance["created"]
    assert abs((dt.datetime.now(dt.UTC) - created).total_seconds()) < 120


# -- the provenance -------------------------------------------------------------------------------------------


def test_provenance_of_a_selection_names_what_was_read(tmp_path, embodiment, monkeypatch):
    monkeypatch.setattr(lerobot_module, "BATCH_ROWS", 16)  # many record batches per file
    root, action, state, episode, task = write_v3(tmp_path / "ds", embodiment)
    calls: list[Path] = []
    stats = compute_lerobot_stats(root, embodiment, episodes=[1, 2, 3, 7], tasks=["stack the bowls"],
                                  progress=calls.append)
    files = data_files(root)
    assert calls == files  # each file once, when its first batch is read
    sel = np.isin(episode, [1, 2, 3, 7]) & (task == TASKS.index("stack the bowls"))
    assert np.array_equal(sel, np.isin(episode, [1, 7]))  # task 1 is episode % 3 == 1: episodes 1 and 7, 2 x 50 frames
    assert_exact(stats, action[sel], state[sel])
    assert stats.protocol == "dataset"
    provenance = dict(stats.provenance)
    created_is_utc_now(provenance)
    del provenance["created"]
    relative = ["meta/info.json", "meta/tasks.parquet", *(f.relative_to(root).as_posix() for f in files)]
    assert provenance == {
        "source": "non-calibration dataset: LeRobot",
        "dataset": {
            "path": str(root), "format": "LeRobot v3.0", "sha256": content_hash(root, relative), "sha256_of": SHA256_OF,
            "files_read": 3, "kind": "unknown", "action_column": "action", "state_column": "observation.state",
            "dimension_order": {"action": "by name", "observation.state": "by name"},
            "episodes": "1-3,7", "tasks": ["stack the bowls"], "computed": "in memory, one pass",
        },
        "action_samples": 100,
        "state_samples": 100,
        "state_sampling": "the state of each frame (the observation its action was taken from)",
        "embodiment": "piper_x_bimanual",
        "tool": "fan_ros stats compute",
    }


def test_provenance_of_a_calibration_dataset_read_whole(tmp_path, embodiment):
    root, action, state, _, _ = write_v3(tmp_path / "cal", embodiment, names=None, fan_ros={"kind": "calibration"})
    stats = compute_lerobot_stats(root, embodiment)
    assert stats.protocol == "FAN"
    assert_exact(stats, action, state)
    p = stats.provenance
    assert p["source"] == "calibration dataset (LeRobot)"
    relative = ["meta/info.json", *(f.relative_to(root).as_posix() for f in data_files(root))]
    positional = "positional (meta/info.json names none)"
    assert p["dataset"] == {
        "path": str(root), "format": "LeRobot v3.0", "sha256": content_hash(root, relative), "sha256_of": SHA256_OF,
        "files_read": 3, "kind": "calibration", "action_column": "action", "state_column": "observation.state",
        "dimension_order": {"action": positional, "observation.state": positional},
        "episodes": "all", "tasks": "all", "computed": "in memory, one pass",
    }
    assert p["action_samples"] == p["state_samples"] == 600


def test_content_hash_orders_files_by_their_relative_path_text(tmp_path, embodiment):
    action, state, episode, task = frames(4, 5)
    root = write_dataset(tmp_path / "ds", embodiment, [_table(action[:10], state[:10], episode[:10], task[:10], False),
                                                       _table(action[10:], state[10:], episode[10:], task[10:], False)],
                         paths=["data/x.parquet", "data-2/y.parquet"], data_path="d{dir}/{name}.parquet")
    calls: list[Path] = []
    stats = compute_lerobot_stats(root, embodiment, progress=calls.append)
    assert calls == [root / "data" / "x.parquet", root / "data-2" / "y.parquet"]  # read in path order
    assert_exact(stats, action, state)
    # '-' sorts before '/': data-2/y.parquet comes first in the hash, unlike in path order
    assert stats.provenance["dataset"]["sha256"] == content_hash(root, ["meta/info.json", "data/x.parquet",
                                                                       "data-2/y.parquet"])


# -- refusals of the selection --------------------------------------------------------------------------------


def test_fan_protocols_are_refused_for_an_unmarked_dataset_word_for_word(tmp_path, embodiment):
    root, *_ = write_v3(tmp_path / "ds", embodiment, episodes=3, length=4, files=1)
    for protocol in ("FAN", "FAN-exp"):
        with pytest.raises(ProtocolError) as info:
            compute_lerobot_stats(root, embodiment, protocol=protocol)
        assert str(info.value) == (
            f"FAN statistics come only from calibration data, but the LeRobot dataset {root} is not marked as "
            "calibration (its meta/info.json has no \"fan_ros\": {\"kind\": \"calibration\"}); pass --force to "
            "label them FAN anyway")
    assert compute_lerobot_stats(root, embodiment, protocol="FAN-exp", allow_non_calibration=True).protocol == "FAN-exp"


def test_an_unknown_task_shows_at_most_ten_of_the_known_ones(tmp_path, embodiment):
    root, *_ = write_v21(tmp_path / "ds", embodiment, episodes=2, length=4)
    jsonl = root / "meta" / "tasks.jsonl"
    for count, more in ((11, " ..."), (10, "")):
        names = [f"task {i:02d}" for i in range(count)]
        jsonl.write_text("".join(json.dumps({"task_index": i, "task": t}) + "\n" for i, t in enumerate(names)))
        with pytest.raises(MissingKeyError) as info:
            compute_lerobot_stats(root, embodiment, tasks=["task 03", "nope"])
        assert str(info.value) == f"{root}: task(s) ['nope'] not in its meta/tasks; it has {count}: {names[:10]}{more}"


def test_selections_that_hold_no_frames_say_which(tmp_path, embodiment):
    root, *_ = write_v3(tmp_path / "ds", embodiment, episodes=3, length=4, files=1)
    with pytest.raises(DatasetError) as info:
        compute_lerobot_stats(root, embodiment, tasks=["push the box"], episodes=[0])
    assert str(info.value) == f"{root}: the selection (episodes 0, tasks ['push the box']) holds no frames"
    pq.write_table(pa.table({"task_index": pa.array(np.arange(4)), "__index_level_0__": pa.array(TASKS + ["sort"])}),
                   root / "meta" / "tasks.parquet")
    with pytest.raises(DatasetError) as info:
        compute_lerobot_stats(root, embodiment, tasks=["sort"])  # a known task no frame has
    assert str(info.value) == f"{root}: the selection (tasks ['sort']) holds no frames"
    for path in data_files(root):  # no frames at all
        pq.write_table(pq.read_table(path).slice(0, 0), path)
    with pytest.raises(DatasetError) as info:
        compute_lerobot_stats(root, embodiment)
    assert str(info.value) == f"{root}: the selection (every frame) holds no frames"
    v21, *_ = write_v21(tmp_path / "v21", embodiment, episodes=3, length=4)
    with pytest.raises(DatasetError) as info:
        compute_lerobot_stats(v21, embodiment, episodes=[40, 41, 45])  # no per-episode file of any of them
    assert str(info.value) == f"{v21}: no parquet file holds episodes 40-41,45"


def test_parse_episodes_bounds_and_wording():
    assert parse_episodes(" 0-3, 2-5 ,9") == [0, 1, 2, 3, 4, 5, 9]
    assert parse_episodes(str(MAX_EPISODE_INDEX)) == [2**63 - 1]  # int64's largest index is one
    many = parse_episodes("1-1000000")  # exactly the most that may be selected
    assert len(many) == 1_000_000 and many[0] == 1 and many[-1] == 1_000_000
    refusals = {
        "0-2,x": "--episodes: 'x' is not an episode index or a range like 0-9",
        str(2**63): f"--episodes: '{2**63}' names an index beyond {2**63 - 1} (episode indices are int64)",
        "3,9-4": "--episodes: range '9-4' runs backwards",
        "0-1000000": "--episodes '0-1000000' names 1000001 episodes; at most 1,000,000 can be selected",
        "0-499999,500000-1000000": "--episodes '0-499999,500000-1000000' names 1000001 episodes; at most 1,000,000 "
                                   "can be selected",
    }
    for text, message in refusals.items():
        with pytest.raises(DatasetError) as info:
            parse_episodes(text)
        assert str(info.value) == message, text


# -- meta/tasks -------------------------------------------------------------------------------------------------


def test_tasks_from_each_shape_of_meta_tasks(tmp_path, embodiment):
    root, *_ = write_v3(tmp_path / "ds", embodiment, episodes=3, length=4, files=1)
    parquet, jsonl = root / "meta" / "tasks.parquet", root / "meta" / "tasks.jsonl"

    def tasks_of(table: dict) -> dict:
        pq.write_table(pa.table(table), parquet)
        return open_lerobot(root).tasks()

    index = pa.array([0, 1])
    # 'task' first, then pandas' index column, then the first column of text
    assert tasks_of({"note": ["x", "y"], "task": ["a", "b"], "task_index": index}) == {"a": 0, "b": 1}
    assert tasks_of({"note": ["x", "y"], "__index_level_0__": ["a", "b"], "task_index": index}) == {"a": 0, "b": 1}
    assert tasks_of({"task_index": index, "name": pa.array(["a", "b"], pa.string())}) == {"a": 0, "b": 1}
    assert tasks_of({"task_index": index, "name": pa.array(["a", "b"], pa.large_string())}) == {"a": 0, "b": 1}
    with pytest.raises(DatasetColumnError) as info:
        tasks_of({"task_index": index, "weight": pa.array([3, 4])})
    assert str(info.value) == f"{parquet}: no column of task names (columns: ['task_index', 'weight'])"
    with pytest.raises(DatasetColumnError) as info:
        tasks_of({"task": ["a", "b"]})
    assert str(info.value) == f"{parquet}: no column 'task_index' (columns: ['task'])"
    parquet.write_bytes(b"PAR1 not really")
    with pytest.raises(DatasetLayoutError) as info:
        open_lerobot(root).tasks()
    assert str(info.value).startswith(f"{parquet}: cannot read (")
    parquet.unlink()
    # tasks.jsonl: blank lines are skipped, lines are counted from 1, the text is UTF-8
    jsonl.write_text('{"task_index": 0, "task": "pousser la boîte"}\n\n{"task_index": 1, "task": "b"}\n',
                     encoding="utf-8")
    assert open_lerobot(root).tasks() == {"pousser la boîte": 0, "b": 1}
    jsonl.write_text('{"task_index": 0, "task": "a"}\n\n{"task": "b"}\n')
    with pytest.raises(DatasetLayoutError) as info:
        open_lerobot(root).tasks()
    assert str(info.value) == f"{jsonl}:3: not a task entry ('task_index')"
    jsonl.unlink()
    with pytest.raises(DatasetLayoutError) as info:
        open_lerobot(root).tasks()
    assert str(info.value) == f"{root}: no meta/tasks.parquet or meta/tasks.jsonl to select tasks by name"


# -- layout -----------------------------------------------------------------------------------------------------


def test_what_looks_like_a_lerobot_dataset(tmp_path):
    (tmp_path / "file").write_text("x")
    assert not is_lerobot_dataset(tmp_path / "file") and not is_lerobot_dataset(tmp_path / "absent")
    (tmp_path / "empty").mkdir()
    assert not is_lerobot_dataset(tmp_path / "empty")
    (tmp_path / "meta_only" / "meta").mkdir(parents=True)
    (tmp_path / "meta_only" / "meta" / "info.json").write_text("{}")
    assert is_lerobot_dataset(tmp_path / "meta_only")


def test_open_lerobot_templates_versions_and_malformed_info(tmp_path, embodiment):
    action, state, episode, task = frames(2, 5)
    halves = [_table(action[:5], state[:5], episode[:5], task[:5], False),
              _table(action[5:], state[5:], episode[5:], task[5:], False)]
    custom = write_dataset(tmp_path / "custom", embodiment, halves, paths=["frames/000000.parquet", "frames/000001.parquet"],
                           data_path="frames/{episode_index:06d}.parquet")
    assert open_lerobot(custom).files == [custom / "frames" / "000000.parquet", custom / "frames" / "000001.parquet"]
    assert_exact(compute_lerobot_stats(custom, embodiment), action, state)
    # no data_path: the version's own layout
    v2 = write_dataset(tmp_path / "v2", embodiment, halves, version="v2.0", data_path=None,
                       paths=["data/chunk-000/episode_000000.parquet", "data/chunk-000/episode_000001.parquet"])
    assert [p.name for p in open_lerobot(v2).files] == ["episode_000000.parquet", "episode_000001.parquet"]
    assert open_lerobot(v2).version == "v2.0"
    # no codebase_version: 'unknown', read as v3.0
    info = set_info(custom, lambda i: (i.pop("codebase_version"), i.pop("data_path")))
    (custom / "data" / "chunk-000").mkdir(parents=True)
    pq.write_table(halves[0], custom / "data" / "chunk-000" / "file-000.parquet")
    dataset = open_lerobot(custom)
    assert dataset.version == "unknown" and [p.name for p in dataset.files] == ["file-000.parquet"]
    assert compute_lerobot_stats(custom, embodiment).provenance["dataset"]["format"] == "LeRobot unknown"
    set_info(custom, lambda i: i.update(codebase_version=None))  # null, as a hand-written info.json may have
    assert open_lerobot(custom).version == "unknown"
    info.write_text("{not json")
    with pytest.raises(DatasetLayoutError) as raised:
        open_lerobot(custom)
    assert str(raised.value).startswith(f"{info}: not valid JSON (")
    for text in ('{"codebase_version": "v3.0"}', "[1, 2]", '{"features": [1]}'):
        info.write_text(text)
        with pytest.raises(DatasetLayoutError) as raised:
            open_lerobot(custom)
        assert str(raised.value) == f"{info}: no 'features' mapping; not a LeRobot meta/info.json", text


# -- the features and columns ---------------------------------------------------------------------------------


def test_names_under_one_key_are_the_names(tmp_path, embodiment):
    shuffled = list(np.random.default_rng(2).permutation(list(embodiment.names)))
    root, action, state, _, _ = write_v3(tmp_path / "ds", embodiment, names={"motors": shuffled})
    stats = compute_lerobot_stats(root, embodiment)
    order = [shuffled.index(n) for n in embodiment.names]
    assert_exact(stats, action[:, order], state[:, order])
    assert stats.provenance["dataset"]["dimension_order"] == {"action": "by name", "observation.state": "by name"}


def test_features_the_statistics_cannot_use_are_refused_word_for_word(tmp_path, embodiment):
    root, *_ = write_v3(tmp_path / "ds", embodiment, episodes=3, length=4, files=1)
    listed = ", ".join(embodiment.names)
    mapping = {n: i for i, n in enumerate(embodiment.names)}  # 14 keys that are the names, but not a list of them
    info = set_info(root, lambda i: i["features"]["action"].update(names=mapping))
    with pytest.raises(DatasetColumnError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == (
        f"{info}: feature 'action' names {mapping}, not the 14 dimensions of the embodiment piper_x_bimanual "
        f"({listed}); dimensions are matched by name: pass --embodiment with a YAML whose names are the dataset's")
    set_info(root, lambda i: i["features"].update(action=[14]))
    with pytest.raises(DatasetColumnError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == f"{info}: feature 'action' has shape None; statistics need a 1-D vector"
    set_info(root, lambda i: i["features"].update(action={"dtype": "float32", "shape": [14, 2], "names": None}))
    with pytest.raises(DatasetColumnError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == f"{info}: feature 'action' has shape [14, 2]; statistics need a 1-D vector"
    set_info(root, lambda i: i["features"].update(action={"dtype": "float32", "shape": [7], "names": None}))
    with pytest.raises(DatasetColumnError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == f"{info}: feature 'action' has 7 dims; the embodiment piper_x_bimanual has 14 ({listed})"


def test_columns_that_are_not_lists_of_floats_are_refused(tmp_path, embodiment):
    action, state, episode, task = frames(2, 3)
    table = _table(action, state, episode, task, False)
    root = write_dataset(tmp_path / "ds", embodiment, [table])
    path = data_files(root)[0]
    pq.write_table(table.set_column(0, "action", pa.array(np.arange(6, dtype=np.float64))), path)
    with pytest.raises(DatasetColumnError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == f"{path}: column 'action' is double, not a list of numbers"
    pq.write_table(table.set_column(0, "action", _lists(np.arange(6 * 14).reshape(6, 14), False)), path)
    with pytest.raises(DatasetColumnError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == f"{path}: column 'action' holds int64, not floating-point numbers"


# -- the dtype a key is held in -------------------------------------------------------------------------------


def test_float32_columns_take_half_the_buffer_of_float64_ones(tmp_path, embodiment):
    # 600 frames of 14 float32 values: 600 * 14 * 4 / 8 = 4200 float64 values, plus one float64 row of 600
    root, action, state, _, _ = write_v3(tmp_path / "f32", embodiment)
    held = compute_lerobot_stats(root, embodiment, max_buffer_values=4800)
    assert held.provenance["dataset"]["computed"] == "in memory, one pass"
    assert_exact(held, action, state)
    bounded = compute_lerobot_stats(root, embodiment, max_buffer_values=4799)
    assert bounded.provenance["dataset"]["computed"].startswith("bounded memory, ")
    assert_exact(bounded, action, state)
    # float64 values (not float32's): held in float64, so 4800 is too small, and never rounded to float32
    rng = np.random.default_rng(7)
    wide_action = action.astype(np.float64) + rng.normal(0, 1e-9, action.shape)
    wide_state = state.astype(np.float64) + rng.normal(0, 1e-9, state.shape)
    _, _, episode, task = frames(12, 50)
    wide = write_dataset(tmp_path / "f64", embodiment, [_table(wide_action, wide_state, episode, task, False)])
    assert compute_lerobot_stats(wide, embodiment, max_buffer_values=4800).provenance["dataset"]["computed"] \
        .startswith("bounded memory, ")
    assert_exact(compute_lerobot_stats(wide, embodiment), wide_action, wide_state)
    # one float64 file among float32 ones: the key is held in float64
    mixed = write_dataset(tmp_path / "mixed", embodiment,
                          [_table(wide_action[:300], wide_state[:300], episode[:300], task[:300], False),
                           _table(action[300:], state[300:], episode[300:], task[300:], False)])
    stats = compute_lerobot_stats(mixed, embodiment, max_buffer_values=4800)
    assert stats.provenance["dataset"]["computed"].startswith("bounded memory, ")
    expected = [np.concatenate([w[:300], f[300:].astype(np.float64)]) for w, f in ((wide_action, action), (wide_state, state))]
    assert_exact(stats, *expected)
    assert_exact(compute_lerobot_stats(mixed, embodiment), *expected)


# -- rows, batches and columns read ---------------------------------------------------------------------------


def test_rows_are_counted_across_record_batches(tmp_path, embodiment, monkeypatch):
    root, *_ = write_v3(tmp_path / "ds", embodiment, files=1)
    path = data_files(root)[0]
    table = pq.read_table(path)
    rows = table.column("action").to_pylist()
    rows[150][embodiment.names.index("right_joint3")] = float("nan")
    pq.write_table(table.set_column(0, "action", pa.array(rows, pa.list_(pa.float32()))), path, row_group_size=70)
    monkeypatch.setattr(lerobot_module, "BATCH_ROWS", 64)  # row 150 is in the third batch
    with pytest.raises(DatasetValueError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == f"{path}: column 'action' row 150: nan in 'right_joint3' (1 non-finite row(s) in this batch)"
    # a null inside a list: the row of the first null value
    rows[150][embodiment.names.index("right_joint3")] = 0.0
    rows[5][3] = None
    rows[6][0] = None
    pq.write_table(table.set_column(0, "action", pa.array(rows, pa.list_(pa.float32()))), path)
    monkeypatch.setattr(lerobot_module, "BATCH_ROWS", 4)  # rows 4-7 are the second batch
    with pytest.raises(DatasetValueError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value) == f"{path}: column 'action' row 5: a null value"


def _damage(path: Path, row_group: int, column: str) -> None:
    """Overwrite one column chunk of one row group (the footer stays intact)."""
    meta = pq.ParquetFile(path).metadata
    index = meta.schema.to_arrow_schema().get_field_index(column)
    chunk = meta.row_group(row_group).column(index)
    start = chunk.dictionary_page_offset if chunk.has_dictionary_page else chunk.data_page_offset
    with open(path, "r+b") as f:
        f.seek(start)
        f.write(b"\xff" * chunk.total_compressed_size)


def test_only_the_two_columns_are_read_and_a_damaged_one_names_the_row(tmp_path, embodiment, monkeypatch):
    root, action, state, _, _ = write_v3(tmp_path / "ds", embodiment, files=1)
    path = data_files(root)[0]
    for group in range(pq.ParquetFile(path).metadata.num_row_groups):
        _damage(path, group, "observation.images.cam_head")  # the image column cannot be read at all
    assert_exact(compute_lerobot_stats(root, embodiment), action, state)
    _damage(path, 1, "action")  # rows 70-139 of the action column
    monkeypatch.setattr(lerobot_module, "BATCH_ROWS", 70)
    with pytest.raises(DatasetLayoutError) as raised:
        compute_lerobot_stats(root, embodiment)
    assert str(raised.value).startswith(f"{path}: cannot read it from row 70 on (")


def test_the_columns_frames_are_selected_by(tmp_path, embodiment):
    action, state, episode, task = frames(3, 4)
    table = _table(action, state, episode, task, False)
    first = table.select(["episode_index", "action", "observation.state", "task_index"])  # at column 0
    root = write_dataset(tmp_path / "ds", embodiment, [first])
    sel = episode == 1
    assert_exact(compute_lerobot_stats(root, embodiment, episodes=[1]), action[sel], state[sel])
    path = data_files(root)[0]
    pq.write_table(table.drop_columns(["episode_index"]), path)
    with pytest.raises(DatasetColumnError) as raised:
        compute_lerobot_stats(root, embodiment, episodes=[1])
    names = table.drop_columns(["episode_index"]).column_names
    assert str(raised.value) == f"{path}: no column 'episode_index' to select frames by (columns: {names})"


def test_a_dataset_written_while_it_is_read_is_refused(tmp_path, embodiment):
    root, *_ = write_v3(tmp_path / "ds", embodiment, files=2)
    first, second = data_files(root)

    def grow(path: Path) -> None:  # a writer appends ten frames to the second file after they were counted
        if path == first:
            table = pq.read_table(second)
            pq.write_table(pa.concat_tables([table, table.slice(0, 10)]), second)

    with pytest.raises(DatasetError) as raised:
        compute_lerobot_stats(root, embodiment, progress=grow)
    assert str(raised.value) == (f"{root}: 610 frames read where 600 were counted in its 2 data file(s); was the "
                                 "dataset being written?")


def test_a_selection_past_the_buffer_reads_only_its_frames_again(tmp_path, embodiment):
    root, action, state, episode, _ = write_v3(tmp_path / "ds", embodiment)
    sel = np.isin(episode, [1, 2, 3, 7])
    stats = compute_lerobot_stats(root, embodiment, episodes=[1, 2, 3, 7], max_buffer_values=1000)
    assert stats.provenance["dataset"]["computed"].startswith("bounded memory, ")
    assert_exact(stats, action[sel], state[sel])


def test_episode_indices_up_to_int64s_largest_select_exactly(tmp_path, embodiment):
    action, state, _, task = frames(2, 6)
    episode = np.array([MAX_EPISODE_INDEX - 1] * 5 + [MAX_EPISODE_INDEX] * 7, dtype=np.int64)  # one float64 apart: none
    root = write_dataset(tmp_path / "ds", embodiment, [_table(action, state, episode, task, False)])
    stats = compute_lerobot_stats(root, embodiment, episodes=[MAX_EPISODE_INDEX])
    assert stats.action.count == 7
    assert_exact(stats, action[5:], state[5:])
    assert stats.provenance["dataset"]["episodes"] == str(MAX_EPISODE_INDEX)
