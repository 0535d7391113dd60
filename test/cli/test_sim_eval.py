"""`fan_ros sim eval`: a saved checkpoint scored offline through the deployed runtime, per seed, with GIFs on
request, refusing statistics the checkpoint was not trained under and seeds it cannot read."""

import json
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


@pytest.fixture(scope="module")
def tiny_policy(tmp_path_factory):
    """A press_button policy trained for a few steps under the sample q(C) (what it scores does not matter here)."""
    from fan_ros.cli.main import main as fan_ros

    folder = tmp_path_factory.mktemp("sim_eval")
    assert fan_ros(["sim", "demos", "--task", "press_button", "-n", "2", "-o", str(folder / "demos")]) == 0
    assert fan_ros(["train", str(folder / "demos" / "press_button.mcap"), "--stats", str(SAMPLE), "-o",
                    str(folder / "policy"), "--steps", "30", "--chunk", "8"]) == 0
    return folder / "policy"


def test_eval_scores_each_seed_the_same_way_twice_and_writes_gifs(fan_ros_cli, tiny_policy, tmp_path):
    from PIL import Image

    runs = []
    for _ in range(2):
        code, out, err = fan_ros_cli("sim", "eval", tiny_policy, "--stats", SAMPLE, "--seeds", "1000-1001", "--json")
        assert code == 0, err
        runs.append(json.loads(out[out.index("{"):]))
    first = runs[0]
    assert first["task"] == "press_button" and first["seeds"] == [1000, 1001]
    assert len(first["scores"]) == 2 and all(0.0 <= s <= 100.0 for s in first["scores"])
    assert first["mean"] == pytest.approx(sum(first["scores"]) / 2)
    assert runs[1]["scores"] == first["scores"]  # fresh world per seed, seeded sampling noise: repeatable

    code, out, err = fan_ros_cli("sim", "eval", tiny_policy, "--stats", SAMPLE, "--seeds", "1000", "--gifs", tmp_path / "gifs")
    assert code == 0, err
    assert "seed 1000: " in out and "mean over 1 seeds" in out
    with Image.open(tmp_path / "gifs" / "seed_1000.gif") as gif:
        # played to the horizon (165 control steps) with a frame every third step
        assert gif.n_frames == 55 and gif.size == (240, 180)


def test_eval_refuses_other_statistics_and_unreadable_seeds(fan_ros_cli, tiny_policy, tmp_path):
    from fan_ros.core.stats_file import NormStats

    other = tmp_path / "q_demos.json"  # the demonstrations' own statistics: another coordinate system
    code, _, err = fan_ros_cli("stats", "compute", tiny_policy.parent / "demos" / "press_button.mcap", "--protocol",
                               "dataset", "-o", other)
    assert code == 0, err
    code, _, err = fan_ros_cli("sim", "eval", tiny_policy, "--stats", other)
    assert code == 2 and NormStats.load(other).fingerprint in err and "trained under" in err
    for seeds, why in (("5-3", "runs backwards"), ("a-b", "whole numbers"), ("1,,2", "whole numbers")):
        code, _, err = fan_ros_cli("sim", "eval", tiny_policy, "--stats", SAMPLE, "--seeds", seeds)
        assert code == 2 and why in err, (seeds, err)


def test_parse_seeds_reads_ranges_and_lists():
    from fan_ros.cli.sim_cmd import parse_seeds

    assert parse_seeds("1000-1002") == [1000, 1001, 1002]
    assert parse_seeds("3,5,9") == [3, 5, 9]
    assert parse_seeds("1-3,7") == [1, 2, 3, 7]
    assert parse_seeds(" 4 ") == [4]
