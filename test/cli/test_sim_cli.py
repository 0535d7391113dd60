"""`fan_ros sim tasks` and `fan_ros sim demos`: expert demonstrations as a bag that the dataset tools read."""

import json

import numpy as np


def test_sim_demos_writes_a_bag_that_stats_and_load_episodes_read(fan_ros_cli, embodiment, tmp_path):
    from fan_ros.bagio.dataset import load_episodes
    from fan_ros.core.stats_file import NormStats

    code, out, err = fan_ros_cli("sim", "tasks", "--json")
    assert code == 0, err
    tasks = {t["name"]: t for t in json.loads(out[out.index("["):])}
    assert tasks["press_button"]["single_arm"] and not tasks["place_cola"]["single_arm"]
    assert tasks["press_button"]["horizon"] == 165

    code, out, err = fan_ros_cli("sim", "demos", "--task", "press_button", "-n", "2", "-o", tmp_path, "--seed", "5", "-v")
    assert code == 0, err
    assert "seed     5  score 100.0" in out and "seed     6  score 100.0" in out and "mean 100.0" in out
    bag = tmp_path / "press_button.mcap"
    episodes = load_episodes(bag, embodiment)
    assert len(episodes) == 2 and all(e.task == "press_button" and len(e.actions) == 165 for e in episodes)
    assert all(np.all(e.actions[:, :7] == 0.0) for e in episodes)

    stats_path = tmp_path / "q_press.json"
    code, out, err = fan_ros_cli("stats", "compute", bag, "--protocol", "dataset", "-o", stats_path)
    assert code == 0, err
    stats = NormStats.load(stats_path)
    assert stats.protocol == "dataset" and stats.action.count == 2 * 165
    assert stats.state.count == 2 * (1100 + 1)  # 200 Hz: every physics step of the 5.5 s episodes, both ends

    code, _, err = fan_ros_cli("sim", "demos", "--task", "press_button", "-n", "1", "-o", tmp_path)
    assert code == 2 and "exists already" in err  # a recording is never overwritten without --force
    code, _, err = fan_ros_cli("sim", "demos", "--task", "juggle", "-n", "1", "-o", tmp_path)
    assert code == 2 and "unknown task 'juggle'" in err


def test_the_cli_imports_sim_bridge_only_inside_the_sim_commands():
    import subprocess
    import sys

    from conftest import ROOT

    code = ("import sys; from fan_ros.cli.main import build_parser; build_parser(); "
            "bad = [m for m in ('sim_bridge', 'pybullet') if m in sys.modules]; assert not bad, bad")
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
