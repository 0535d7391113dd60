"""`fan_ros dataset export`: demonstration bags as a LeRobot v3.0 dataset. LeRobot itself (and its torch and
datasets stack) is not installed in the test environment, so the layout is checked here against the facts of
LeRobot's v3.0 writer and loader (fan_ros/bagio/lerobot_write.py names them); that LeRobot 0.4.0's own
`LeRobotDataset` loads such a dataset offline, frames equal to the bag's, was checked by hand (issue 26 note).
The frames equal the bags' samples, and `stats verify --against` passes on it by name."""

from __future__ import annotations

import io
import json

import numpy as np
import pyarrow.parquet as pq
import pytest

from conftest import ROOT, run_fan_ros
from fan_ros.bagio.dataset import load_episodes
from fan_ros.config import load_embodiment
from fan_ros.core.stats_file import NormStats

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
BAGS = [ROOT / "bags" / "tasks" / "press_button.mcap", ROOT / "bags" / "tasks" / "push_box.mcap"]


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    out = tmp_path_factory.mktemp("export") / "lerobot"
    code, stdout, err = run_fan_ros("dataset", "export", *BAGS, "--stats", SAMPLE, "-o", out,
                                    "--task-text", "press_button=press the button")
    assert code == 0, err
    return out, stdout


def test_the_layout_is_lerobots_v30(exported):
    root, stdout = exported
    embodiment = load_embodiment()
    episodes = [e for bag in BAGS for e in load_episodes(bag, embodiment, at_actions=True)]
    frames = sum(len(e.actions) for e in episodes)
    assert f"wrote {root}: LeRobot v3.0, {len(episodes)} episodes, {frames} frames at 30 fps" in stdout
    info = json.loads((root / "meta" / "info.json").read_text())
    assert list(info) == ["codebase_version", "robot_type", "total_episodes", "total_frames", "total_tasks",
                          "chunks_size", "data_files_size_in_mb", "video_files_size_in_mb", "fps", "splits",
                          "data_path", "video_path", "features"]
    assert info["codebase_version"] == "v3.0" and info["fps"] == 30 and info["video_path"] is None
    assert (info["total_episodes"], info["total_frames"], info["total_tasks"]) == (len(episodes), frames, 2)
    assert info["splits"] == {"train": f"0:{len(episodes)}"}
    assert info["features"]["action"] == {"dtype": "float32", "shape": [14], "names": list(embodiment.names)}
    for name in ("timestamp", "frame_index", "episode_index", "index", "task_index"):
        assert info["features"][name]["shape"] == [1] and "names" in info["features"][name]
    data = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    assert set(data.column_names) == set(info["features"])  # LeRobot's loader refuses any other column
    assert str(data.schema.field("action").type) == "fixed_size_list<element: float>[14]"  # as LeRobot writes it
    assert data.column("index").to_pylist() == list(range(frames))  # the global row
    frame_index = np.array(data.column("frame_index").to_pylist())
    assert np.allclose(data.column("timestamp").to_numpy(), frame_index / 30, atol=1e-6)
    episodes_table = pq.read_table(root / "meta" / "episodes" / "chunk-000" / "file-000.parquet").to_pylist()
    assert [r["episode_index"] for r in episodes_table] == list(range(len(episodes)))
    assert episodes_table[1]["dataset_from_index"] == episodes_table[0]["dataset_to_index"] == len(episodes[0].actions)
    assert episodes_table[-1]["dataset_to_index"] == frames and episodes_table[0]["tasks"] == ["press the button"]
    tasks = pq.read_table(root / "meta" / "tasks.parquet")
    pandas = json.loads(tasks.schema.metadata[b"pandas"])
    assert pandas["index_columns"] == ["__index_level_0__"]  # the task strings are the pandas index
    assert tasks.column("__index_level_0__").to_pylist() == ["press the button", "push_box"]
    assert tasks.column("task_index").to_pylist() == [0, 1]


def test_the_frames_are_the_bags_samples_and_the_statistics_verify_by_name(exported):
    root, _ = exported
    embodiment = load_embodiment()
    episodes = [e for bag in BAGS for e in load_episodes(bag, embodiment, at_actions=True)]
    data = pq.read_table(root / "data" / "chunk-000" / "file-000.parquet")
    action = np.array(data.column("action").to_pylist(), dtype=np.float32)
    state = np.array(data.column("observation.state").to_pylist(), dtype=np.float32)
    assert np.array_equal(action, np.concatenate([e.actions for e in episodes]).astype(np.float32))
    assert np.array_equal(state, np.concatenate([e.states for e in episodes]).astype(np.float32))
    task_index = np.array(data.column("task_index").to_pylist())
    assert set(task_index[:len(episodes[0].actions)]) == {0} and task_index[-1] == 1
    code, out, err = run_fan_ros("stats", "verify", SAMPLE, "--against", root)
    assert code == 0 and "holds exactly the frozen statistics" in out and "mapped by the feature names" in out, err
    assert NormStats.load(root / "meta" / "fan_ros_norm_stats.json").fingerprint == NormStats.load(SAMPLE).fingerprint
    export = json.loads((root / "meta" / "fan_ros_export.json").read_text())
    assert [s["path"] for s in export["sources"]] == [str(b) for b in BAGS] and export["frames"] == len(action)
    code, _, err = run_fan_ros("dataset", "export", BAGS[0], "--stats", SAMPLE, "-o", root)
    assert code == 2 and "exists and is not an empty folder" in err  # never written over


def test_camera_frames_are_png_images_of_the_recorded_frames(tmp_path):
    from PIL import Image

    from fan_ros.demos.load import load_demos

    code, _, err = run_fan_ros("sim", "demos", "--task", "press_button", "-n", "2", "--cameras", "cam_head",
                               "--image-size", "32", "-o", tmp_path / "demos", timeout=300)
    assert code == 0, err
    bag = tmp_path / "demos" / "press_button.mcap"
    code, _, err = run_fan_ros("dataset", "export", bag, "--stats", SAMPLE, "-o", tmp_path / "ds", "--cameras", "cam_head")
    assert code == 0, err
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.cam_head"] == {"dtype": "image", "shape": [32, 32, 3],
                                                               "names": ["height", "width", "channels"]}
    data = pq.read_table(tmp_path / "ds" / "data" / "chunk-000" / "file-000.parquet")
    cells = data.column("observation.images.cam_head").to_pylist()
    recorded = np.concatenate([e.images[:, 0] for e in load_demos(bag, load_embodiment(), ("cam_head",), context=False)])
    assert len(cells) == len(recorded) and cells[0]["path"] == "frame-000000.png"
    for k in (0, len(cells) // 2, len(cells) - 1):
        assert np.array_equal(np.asarray(Image.open(io.BytesIO(cells[k]["bytes"]))), recorded[k])
    stats = json.loads((tmp_path / "ds" / "meta" / "stats.json").read_text())["observation.images.cam_head"]
    assert np.asarray(stats["mean"]).shape == (3, 1, 1) and 0 <= np.asarray(stats["min"]).min() <= np.asarray(stats["max"]).max() <= 1
    code, _, err = run_fan_ros("dataset", "export", BAGS[0], "--stats", SAMPLE, "-o", tmp_path / "no", "--cameras", "cam_head")
    assert code == 2 and "not a `fan_ros sim demos` bag" in err


def test_the_v21_layout_for_the_lerobot_openpi_pins(tmp_path):
    """--lerobot-version v2.1: one parquet per episode carrying datasets' feature metadata (the v2.1 loader reads
    the parquet without info.json's features), episodes, tasks and per-episode statistics as JSON lines."""
    root = tmp_path / "v21"
    code, out, err = run_fan_ros("dataset", "export", BAGS[0], "--stats", SAMPLE, "-o", root, "--lerobot-version", "v2.1")
    assert code == 0 and "LeRobot v2.1" in out and "LeRobot v2.1 never reads meta/stats.json" in out, err
    episodes = load_episodes(BAGS[0], load_embodiment(), at_actions=True)
    info = json.loads((root / "meta" / "info.json").read_text())
    assert info["codebase_version"] == "v2.1" and info["total_chunks"] == 1 and info["total_videos"] == 0
    assert info["data_path"] == "data/chunk-{episode_chunk:03d}/episode_{episode_index:06d}.parquet"
    files = sorted((root / "data" / "chunk-000").glob("episode_*.parquet"))
    assert [f.name for f in files] == [f"episode_{i:06d}.parquet" for i in range(len(episodes))]
    second = pq.read_table(files[1])
    assert np.array_equal(np.array(second.column("action").to_pylist(), np.float32), episodes[1].actions.astype(np.float32))
    assert second.column("index").to_pylist()[0] == len(episodes[0].actions)  # the global row
    hf = json.loads(second.schema.metadata[b"huggingface"])["info"]["features"]
    assert hf["action"] == {"feature": {"dtype": "float32", "_type": "Value"}, "length": 14, "_type": "Sequence"}
    assert hf["timestamp"] == {"dtype": "float32", "_type": "Value"}
    lines = [json.loads(x) for x in (root / "meta" / "episodes.jsonl").read_text().splitlines()]
    assert lines[0] == {"episode_index": 0, "tasks": ["press_button"], "length": len(episodes[0].actions)}
    assert [json.loads(x) for x in (root / "meta" / "tasks.jsonl").read_text().splitlines()] == [
        {"task_index": 0, "task": "press_button"}]
    stats = [json.loads(x) for x in (root / "meta" / "episodes_stats.jsonl").read_text().splitlines()]
    assert len(stats) == len(episodes) and stats[0]["stats"]["action"]["count"] == [len(episodes[0].actions)]
    assert stats[0]["stats"]["action"]["max"] == episodes[0].actions.astype(np.float32).astype(np.float64).max(0).tolist()
    assert not (root / "meta" / "stats.json").exists()
    assert NormStats.load(root / "meta" / "fan_ros_norm_stats.json").fingerprint == NormStats.load(SAMPLE).fingerprint
