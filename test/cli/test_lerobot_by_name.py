"""LeRobot statistics are mapped by the feature names of the dataset's meta/info.json on every path: compute,
export, import and verify. Two datasets hold the same frames, one with its columns (and names) in the
embodiment's order, one permuted; each gets the same statistics, the same import and the same verdicts. The
datasets are written here with pyarrow in LeRobot's v3.0 layout (meta/info.json features with names, frames in
data/chunk-000/file-000.parquet, stats in meta/stats.json, one vector per feature in column order), as LeRobot's
own writer lays them out: LeRobot itself (and its torch stack) is not installed in the test environment."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from conftest import run_fan_ros
from fan_ros.config import load_embodiment
from fan_ros.core.stats_file import NormStats

EMBODIMENT = load_embodiment("piper_x_bimanual")
NAMES = list(EMBODIMENT.names)
#: The second dataset's column order: the right arm first, each arm's joints reversed, grippers last.
PERMUTED = [NAMES[i] for i in (12, 11, 10, 9, 8, 7, 5, 4, 3, 2, 1, 0, 13, 6)]


def _lists(values: np.ndarray) -> pa.Array:
    return pa.FixedSizeListArray.from_arrays(pa.array(values.reshape(-1)), values.shape[1])


def write_dataset(root: Path, action: np.ndarray, state: np.ndarray, names: list[str]) -> Path:
    """The frames (columns in the embodiment's order) as a dataset whose columns are `names`, in that order, and
    a meta/stats.json as LeRobot's writer makes it: per column, in the dataset's order (no fan_ros_q99)."""
    order = [NAMES.index(n) for n in names]
    action, state = action[:, order], state[:, order]
    feature = {"dtype": "float32", "shape": [len(names)], "names": names}
    info = {"codebase_version": "v3.0", "fps": 30, "data_path": "data/chunk-{chunk_index:03d}/file-{file_index:03d}.parquet",
            "features": {"action": feature, "observation.state": dict(feature)}}
    (root / "meta").mkdir(parents=True)
    (root / "meta" / "info.json").write_text(json.dumps(info))
    n = len(action)
    (root / "data" / "chunk-000").mkdir(parents=True)
    pq.write_table(pa.table({"action": _lists(action), "observation.state": _lists(state),
                             "episode_index": pa.array(np.arange(n) // 50), "frame_index": pa.array(np.arange(n) % 50),
                             "index": pa.array(np.arange(n)), "task_index": pa.array(np.zeros(n, dtype=np.int64))}),
                   root / "data" / "chunk-000" / "file-000.parquet")
    stats = {}
    for feature_name, values in (("action", action), ("observation.state", state)):
        x = values.astype(np.float64)
        stats[feature_name] = {"min": x.min(0).tolist(), "max": x.max(0).tolist(), "mean": x.mean(0).tolist(),
                               "std": x.std(0).tolist(), "count": [n], "q01": np.quantile(x, 0.01, axis=0).tolist(),
                               "q99": np.quantile(x, 0.99, axis=0).tolist()}
    (root / "meta" / "stats.json").write_text(json.dumps(stats))
    return root


@pytest.fixture(scope="module")
def datasets(tmp_path_factory):
    rng = np.random.default_rng(7)
    scale = np.linspace(0.01, 0.3, 14)  # every dim its own width and centre, so a wrong mapping always shows
    action = (rng.normal(0, 1, size=(400, 14)) * scale).astype(np.float32)
    state = (rng.normal(0, 1, size=(400, 14)) * scale[::-1] + np.linspace(-0.5, 0.5, 14)).astype(np.float32)
    for gripper in (NAMES.index("left_gripper"), NAMES.index("right_gripper")):  # opening in metres
        action[:, gripper] = rng.uniform(0, 0.07, 400) * (1 + gripper / 20)
        state[:, gripper] = rng.uniform(0, 0.07, 400) * (1 - gripper / 20)
    root = tmp_path_factory.mktemp("lerobot")
    return write_dataset(root / "ordered", action, state, NAMES), write_dataset(root / "permuted", action, state, PERMUTED)


def fan_ros(*args):
    code, out, err = run_fan_ros(*args)
    assert code == 0, (args, out, err)
    return out


def test_compute_and_import_give_the_same_statistics_in_either_column_order(datasets, tmp_path):
    ordered, permuted = datasets
    for name, root in (("ordered", ordered), ("permuted", permuted)):
        fan_ros("stats", "compute", root, "-o", tmp_path / f"computed_{name}.json")
        out = fan_ros("stats", "import", root, "-o", tmp_path / f"imported_{name}.json", "--protocol", "dataset")
        assert f"dimensions mapped by the feature names in {root / 'meta' / 'info.json'}" in out
    computed = [NormStats.load(tmp_path / f"computed_{n}.json") for n in ("ordered", "permuted")]
    imported = [NormStats.load(tmp_path / f"imported_{n}.json") for n in ("ordered", "permuted")]
    assert computed[0].fingerprint == computed[1].fingerprint
    assert imported[0].fingerprint == imported[1].fingerprint
    for key in ("action", "state"):  # LeRobot's own quantiles are the exact ones here: the import is the compute
        for field in ("q01", "q99", "min", "max"):
            assert np.array_equal(getattr(imported[1].key(key), field), getattr(computed[0].key(key), field)), (key, field)
    # the right joint 6 of the permuted file sits in column 0: by name, not by position
    assert imported[1].key("action").q99[NAMES.index("right_joint6")] == json.loads(
        (permuted / "meta" / "stats.json").read_text())["action"]["q99"][0]


def test_export_into_a_dataset_writes_its_column_order_and_verify_and_import_agree(datasets, tmp_path):
    frozen = tmp_path / "frozen.json"
    fan_ros("stats", "compute", datasets[0], "-o", frozen)
    stats = NormStats.load(frozen)
    verdicts = {}
    for root in datasets:
        copy = tmp_path / root.name
        shutil.copytree(root, copy)
        (copy / "meta" / "stats.json").unlink()
        out = fan_ros("stats", "export", frozen, "--format", "lerobot", "-o", copy / "meta")
        assert "dimensions mapped by the feature names" in out
        written = json.loads((copy / "meta" / "stats.json").read_text())
        column = [NAMES.index(n) for n in json.loads((copy / "meta" / "info.json").read_text())["features"]["action"]["names"]]
        assert written["action"]["q01"] == stats.action.q01[column].tolist()
        code, out, err = run_fan_ros("stats", "verify", frozen, "--against", copy)
        verdicts[root.name] = code
        assert "holds exactly the frozen statistics" in out, (out, err)
        back = tmp_path / f"back_{root.name}.json"
        fan_ros("stats", "import", copy, "-o", back)
        assert NormStats.load(back).fingerprint == stats.fingerprint
    assert verdicts == {"ordered": 0, "permuted": 0}
    # the ordered dataset's file in the permuted dataset: right numbers, wrong columns, named by the dataset's names
    shutil.copy(tmp_path / "ordered" / "meta" / "stats.json", tmp_path / "permuted" / "meta" / "stats.json")
    code, out, _ = run_fan_ros("stats", "verify", frozen, "--against", tmp_path / "permuted")
    assert code == 1 and "does NOT hold" in out and "action.q01[right_joint6]" in out
    # --dataset writes another dataset's order into a folder of its own
    out = fan_ros("stats", "export", frozen, "--format", "lerobot", "-o", tmp_path / "for_permuted", "--dataset", datasets[1])
    exported = json.loads((tmp_path / "for_permuted" / "stats.json").read_text())
    assert exported["action"]["q01"] == [float(stats.action.q01[NAMES.index(n)]) for n in PERMUTED]
    assert exported["observation.state"]["fan_ros_q99"] == [float(stats.state.q99[NAMES.index(n)]) for n in PERMUTED]
    out = fan_ros("stats", "export", frozen, "--format", "lerobot", "-o", tmp_path / "plain")
    assert "dimensions in the embodiment's order" in out and "--dataset" in out


def test_names_that_do_not_map_are_refused_naming_the_columns(datasets, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(datasets[1], broken)
    info = json.loads((broken / "meta" / "info.json").read_text())
    info["features"]["action"]["names"][3] = "right_wrist_roll"
    (broken / "meta" / "info.json").write_text(json.dumps(info))
    for args in (("stats", "import", broken, "-o", tmp_path / "x.json"),
                 ("stats", "verify", Path("config/stats/sample_calibration.json"), "--against", broken),
                 ("stats", "export", Path("config/stats/sample_calibration.json"), "--format", "lerobot", "-o",
                  tmp_path / "y", "--dataset", broken)):
        code, out, err = run_fan_ros(*args)
        assert code == 2, (args, out, err)
        assert f"{broken / 'meta' / 'info.json'}: feature 'action' names" in err and "unknown ['right_wrist_roll']" in err
        assert "absent ['right_joint3']" in err
    assert not (tmp_path / "x.json").exists() and not (tmp_path / "y").exists()
