"""The demonstration cache keys every bag by its first initial state: the study's seeds and their held-out
episodes never share a bag, and seed 0's bag is the one studies before per-seed demonstrations shared."""

from __future__ import annotations

from fan_ros.study.demos import demo_bag_path, simulator_key
from fan_ros.study.runner import StudyConfig, demonstration_seeds, heldout_seeds


def test_every_seed_and_its_held_out_episodes_have_their_own_bag(tmp_path):
    config = StudyConfig()
    paths = {}
    for seed in config.seeds:
        paths[("demos", seed)] = demo_bag_path(tmp_path, "press_button", config.demos,
                                               demonstration_seeds(config.demos, seed)[0])
        paths[("heldout", seed)] = demo_bag_path(tmp_path, "press_button", config.heldout,
                                                 heldout_seeds(config.heldout, seed)[0])
    assert len(set(paths.values())) == len(paths)
    assert paths[("demos", 0)] == tmp_path / f"demos-{simulator_key()}" / "press_button-n100-s0.mcap"
    assert paths[("demos", 1)].name == "press_button-n100-s10000.mcap"
    assert paths[("heldout", 2)].name == "press_button-n3-s29000.mcap"
    # and the task, the count and the hand still name it
    assert demo_bag_path(tmp_path, "push_box", 100, 0) != paths[("demos", 0)]
    assert demo_bag_path(tmp_path, "press_button", 99, 0) != paths[("demos", 0)]
    assert demo_bag_path(tmp_path, "press_button", 100, 0, hand=0.5).name == "press_button-n100-s0-hand0.5.mcap"
