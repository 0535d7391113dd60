"""The committed sample bags, the frozen sample statistics and the demo agree with the code that makes them."""

import hashlib
import re
import json
import subprocess
import sys

import numpy as np

from conftest import ROOT, run_fan_ros
from fan_ros.bagio.dataset import compute_bag_stats, load_episodes
from fan_ros.bagio.reader import bag_info
from fan_ros.core.stats_file import NormStats


def digest(folder):
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.rglob("*.mcap"))}


def test_sample_bags_are_deterministic_and_match_the_committed_ones(sample_bags, tmp_path):
    again = tmp_path / "again"
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "make_sample_bags.py"), "-o", str(again)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert digest(again) == digest(sample_bags)
    assert digest(ROOT / "bags") == digest(sample_bags), "bags/ is stale: run `make bags` and commit"


def test_committed_sample_stats_are_q_of_the_sample_calibration_set(embodiment):
    frozen = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json")
    recomputed = compute_bag_stats([ROOT / "bags" / "calibration" / "sample"], embodiment)
    assert recomputed.protocol == frozen.protocol == "FAN"
    assert recomputed.fingerprint == frozen.fingerprint
    assert [b["sha256"] for b in recomputed.provenance["bags"]] == [b["sha256"] for b in frozen.provenance["bags"]]


def test_tasks_differ_in_motion_ranges_and_single_arm_tasks_keep_the_left_arm_still(embodiment):
    widths = {}
    for task in ("press_button", "stack_bowls", "push_box", "place_cola"):
        path = ROOT / "bags" / "tasks" / f"{task}.mcap"
        assert bag_info(path).kind == "demonstrations"
        episodes = load_episodes(path, embodiment)
        assert len(episodes) == 10
        actions = np.concatenate([e.actions for e in episodes])
        if task != "place_cola":
            assert np.all(actions[:, :7] == 0.0)
        widths[task] = np.quantile(actions, 0.99, axis=0) - np.quantile(actions, 0.01, axis=0)
    right_joints = slice(7, 13)
    # press_button is narrow where push_box is wide (joint1), the kind of difference the protocols react to
    assert widths["push_box"][7] > 4 * widths["press_button"][7]
    assert np.all(widths["press_button"][right_joints] < widths["stack_bowls"][right_joints])


def test_streaming_selection_gives_the_same_file_as_in_memory(tmp_path):
    small = tmp_path / "bounded.json"
    code, out, err = run_fan_ros("stats", "compute", ROOT / "bags" / "calibration" / "sample", "-o", small,
                                 "--max-memory-mb", "0.01")
    assert code == 0, err
    frozen = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json")
    assert NormStats.load(small).fingerprint == frozen.fingerprint


def test_demo_runs_the_offline_path(tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "fan_ros.cli.main", "demo", "--offline", "-o", str(out)], capture_output=True, text=True,
                          timeout=300, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    assert "identical after openpi and LeRobot round trips" in proc.stdout
    fingerprints = {json.loads(p.read_text())["fingerprint"] for p in (out / "stats").glob("*.json")}
    assert len(fingerprints) == 1
    assert (out / "protocols" / "intervals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "openpi" / "norm_stats.json").is_file() and (out / "lerobot" / "stats.json").is_file()


def test_bag_info_describes_a_recording(fan_ros_cli):
    code, out, err = fan_ros_cli("bag", "info", ROOT / "bags" / "tasks" / "place_cola.mcap")
    assert code == 0, err
    assert "kind      demonstrations" in out
    assert "teleop/action" in out and "fan_ros_msgs/msg/HybridAction" in out
    assert re.search(r"^teleop/action\s+1000\s+fan_ros_msgs/msg/HybridAction", out, re.M)
    assert re.search(r"^left/joint_states_single\s+3305\s+sensor_msgs/msg/JointState", out, re.M)


def test_episodes_at_actions_pair_each_action_with_its_state(embodiment):
    path = ROOT / "bags" / "tasks" / "press_button.mcap"
    every = load_episodes(path, embodiment)
    paired = load_episodes(path, embodiment, at_actions=True)
    assert len(paired) == len(every) == 10
    for a, b in zip(every, paired):
        np.testing.assert_array_equal(a.actions, b.actions)
        assert len(b.states) == len(b.actions) < len(a.states)
        # each paired state is one of the recorded states of that episode
        assert all((a.states == row).all(axis=1).any() for row in b.states[:: max(1, len(b.states) // 10)])
