"""Teleoperation-like demonstrations: the simulated operator's hand wanders smoothly on every joint, the arm
reports encoder readings, and so no active action dimension of any task's demonstrations, nor of the
calibration recording, is unrealistically narrow (the ideal scripted experts held joints still to 1e-5 rad)."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.tasks import TASKS, expert_controller, get_task, rollout
from sim_bridge.teleoperator import HAND_STD, HandVariation, TeleoperatedExpert
from sim_bridge.world import ENCODER_RESOLUTION

#: The narrowest q99 - q01 an active action dimension may have (rad): a person on a master arm never holds a
#: joint to better than this, and below it q(D_j) amplifies by hundreds.
MIN_ACTIVE_WIDTH = 1e-3
EPISODES = 3  # per task; the widths come from within-episode variation, a few episodes show it


def _action_widths(world, embodiment, name: str, hand: float) -> np.ndarray:
    """q99 - q01 of the recorded hybrid actions (command minus measured) of EPISODES teleoperated episodes."""
    task = get_task(name)
    actions = []
    for seed in range(EPISODES):
        operator = TeleoperatedExpert(expert_controller(task, world), single_arm=task.single_arm, seed=seed, scale=hand)
        _, traj = rollout(world, task, seed, operator)
        for k in range(traj.steps):
            action = embodiment.hybrid_action(traj.targets[k], traj.q[k])
            actions.append(embodiment.clamp_single_arm(action) if task.single_arm else action)
    actions = np.asarray(actions)
    return np.quantile(actions, 0.99, axis=0) - np.quantile(actions, 0.01, axis=0)


def _active(embodiment, name: str) -> np.ndarray:
    return embodiment.single_arm_mask if get_task(name).single_arm else np.ones(embodiment.dim, dtype=bool)


def test_no_active_action_dimension_of_any_task_is_narrower_than_a_hand_holds(world, embodiment):
    narrowest = {}
    for name in sorted(TASKS):
        widths = _action_widths(world, embodiment, name, hand=1.0)
        active = _active(embodiment, name)
        narrowest[name] = (float(widths[active].min()), embodiment.names[int(np.flatnonzero(active)[widths[active].argmin()])])
    too_narrow = {k: v for k, v in narrowest.items() if v[0] < MIN_ACTIVE_WIDTH}
    assert not too_narrow, too_narrow


def test_the_ideal_expert_holds_joints_unrealistically_still(world, embodiment):
    """What the teleoperator fixes: the scripted targets alone leave press_button's forearm roll (right joint4)
    a width of ~5e-5 rad, which q(D_1) would stretch over [-1, 1]."""
    widths = _action_widths(world, embodiment, "press_button", hand=0.0)
    assert widths[embodiment.names.index("right_joint4")] < 2e-4


def test_the_calibration_recording_has_no_dimension_narrower_than_a_hand_holds(tmp_path, embodiment):
    from fan_ros.bagio.dataset import load_episodes
    from fan_ros.study.demos import calibration_file

    frozen = calibration_file(tmp_path, embodiment, log=lambda line: None)
    bag = frozen.with_suffix(".mcap")
    actions = np.concatenate([e.actions for e in load_episodes(bag, embodiment, at_actions=True)])
    widths = np.quantile(actions, 0.99, axis=0) - np.quantile(actions, 0.01, axis=0)
    assert widths.min() >= MIN_ACTIVE_WIDTH, dict(zip(embodiment.names, widths.round(5)))
    from fan_ros.core.stats_file import NormStats

    assert np.all(NormStats.load(frozen).action.width >= MIN_ACTIVE_WIDTH)


def test_hand_variation_is_smooth_stationary_at_its_std_and_seeded():
    std = np.array([0.004, 0.008, 0.0])
    hand = HandVariation(std, 30.0, seed=3, fade_in_s=0.0)
    x = np.array([hand() for _ in range(60_000)])
    assert np.allclose(x.std(axis=0)[:2], std[:2], rtol=0.1)
    assert np.all(x[:, 2] == 0.0)  # a dimension with std 0 stays exactly still
    steps = np.diff(x, axis=0).std(axis=0)[:2]
    # smooth: a control step moves ~0.11 of the amplitude, where one first-order stage of the same time
    # constant (rough, like white noise through an RC filter) would move sqrt(2 (1 - c)) ~ 0.46 of it
    assert np.all(steps < 0.2 * std[:2])
    again = HandVariation(std, 30.0, seed=3, fade_in_s=0.0)
    assert np.array_equal(np.array([again() for _ in range(100)]), x[:100])
    other = HandVariation(std, 30.0, seed=4, fade_in_s=0.0)
    assert not np.array_equal(np.array([other() for _ in range(100)]), x[:100])
    faded = HandVariation(std, 30.0, seed=3, fade_in_s=0.5)
    assert np.all(faded() == 0.0)  # the first step after taking the handle adds nothing


def test_teleoperated_expert_varies_only_the_active_arms_and_scale_zero_is_the_expert(world):
    task = get_task("press_button")
    task.reset(world, 0)
    base = np.arange(14, dtype=np.float64)
    operator = TeleoperatedExpert(lambda obs: base, single_arm=True, seed=0)
    offsets = np.array([operator({}) for _ in range(200)]) - base
    assert np.all(offsets[:, :7] == 0.0)  # the left arm of a single-arm task is not teleoperated
    assert np.all(offsets[20:, 7:].std(axis=0) > 0.2 * HAND_STD)
    ideal = TeleoperatedExpert(lambda obs: base, single_arm=False, seed=0, scale=0.0)
    assert np.array_equal(ideal({}), base)
    with pytest.raises(ValueError, match="scale"):
        TeleoperatedExpert(lambda obs: base, single_arm=False, seed=0, scale=-1.0)


def test_each_seed_is_another_hand_and_the_same_seed_the_same_hand():
    """Demonstrations differ by their hand (the seed), not only by the object layout: a TeleoperatedExpert that
    ignored its seed would give every demonstration of a layout one trajectory."""
    base = np.zeros(14)

    def offsets(seed):
        operator = TeleoperatedExpert(lambda obs: base, single_arm=False, seed=seed)
        return np.array([operator({}) for _ in range(60)])

    same, again, other = offsets(3), offsets(3), offsets(4)
    assert np.array_equal(same, again)
    assert np.abs(same - other).max() > 0.2 * HAND_STD.max()


def test_joint_positions_are_encoder_readings_with_one_count_of_dither(world):
    world.reset(5, "empty")
    readings, truths = [], []
    for _ in range(50):
        world.step()
        readings.append(world.joint_positions("right"))
        truths.append(world.true_joint_positions("right"))
    readings, truths = np.array(readings), np.array(truths)
    counts = readings / ENCODER_RESOLUTION
    assert np.allclose(counts, np.round(counts), atol=1e-6)  # whole counts
    assert np.all(np.abs(readings - truths) <= 1.5 * ENCODER_RESOLUTION + 1e-12)
    assert np.any(np.abs(readings - truths) > 0.6 * ENCODER_RESOLUTION)  # the dither is there
    # within one step every reading agrees; the same seed reads the same noise
    assert np.array_equal(world.joint_positions("right"), world.joint_positions("right"))
    world.reset(5, "empty")
    world.step()
    assert np.array_equal(world.joint_positions("right"), readings[0])
