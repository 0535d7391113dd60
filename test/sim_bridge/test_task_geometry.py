"""sim_bridge.tasks' shared pieces on their own, fast: quaternion axes and tool orientations against PyBullet's
own conversion, pose tuples, the task registry and its refusals, every rubric's stages (the points a score is
made of), and what a rollout records (states, images)."""

from __future__ import annotations

import math

import numpy as np
import pybullet as p
import pytest

from sim_bridge.errors import TaskError
from sim_bridge.tasks import TASKS, get_task, hold_controller, rollout
from sim_bridge.tasks.base import _pose4, down_orientation, tool_orientation
from sim_bridge.tasks.geometry import _axis, _rotation

#: Each task's stages as (name, points): what the score of a rollout is made of (sim/score, the study's scores).
STAGES = {
    "stack_bowls": [("grasp_lift", 25), ("above", 20), ("stacked", 40), ("release", 15)],
    "hang_cup": [("grasp_lift", 25), ("threaded", 25), ("hung", 35), ("retreat", 15)],
    "press_button": [("reach", 25), ("press", 50), ("release", 25)],
    "fold_towel": [("grasp_lift", 20), ("past_vertical", 25), ("folded", 35), ("release", 20)],
    "push_box": [("approach", 20), ("push", 30), ("at_goal", 40), ("retreat", 10)],
    "cook_bread": [("grasp_lift", 20), ("in_slot", 35), ("lever_down", 30), ("release", 15)],
    "place_cola": [("bowl_to_middle", 15), ("grasp_lift", 25), ("in_bowl", 40), ("release", 20)],
    "place_fruits": [("grasp_lift", 20), ("orange_in", 30), ("both_in", 30), ("release", 20)],
    "fold_tshirt": [("grasp", 20), ("right_folded", 25), ("left_folded", 35), ("release", 20)],
    "pack_bag": [("open", 20), ("in_bag", 35), ("closed", 30), ("release", 15)],
}


def _matrix(q) -> np.ndarray:
    return np.array(p.getMatrixFromQuaternion(q)).reshape(3, 3)


def _random_quaternions(n, seed=0):
    q = np.random.default_rng(seed).normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_axes_and_rotations_are_pybullets():
    for q in _random_quaternions(20):
        m = _matrix(q)
        np.testing.assert_allclose(_rotation(q), m, atol=1e-12)
        for k in range(3):
            np.testing.assert_allclose(_axis(q, k), m[:, k], atol=1e-12)


@pytest.mark.parametrize("yaw", [0.0, 0.3, -1.2, 2.0, math.pi, -2.9, -math.pi / 2])
def test_the_tool_points_down_at_its_yaw_and_rolls_about_the_approach(yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    down = np.array([[0.0, -c, -s], [0.0, -s, c], [-1.0, 0.0, 0.0]])  # tcp x, y, z in the world
    np.testing.assert_allclose(_matrix(down_orientation(yaw)), down, atol=1e-12)
    assert np.linalg.norm(down_orientation(yaw)) == pytest.approx(1.0)
    assert tool_orientation(yaw) == down_orientation(yaw)
    for roll in (0.4, -0.7, 1.5):
        axis = np.array([c, s, 0.0])
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
        turn = np.eye(3) + math.sin(roll) * k + (1 - math.cos(roll)) * k @ k  # Rodrigues about the approach
        np.testing.assert_allclose(_matrix(tool_orientation(yaw, roll)), turn @ down, atol=1e-12)


def test_a_pose_is_position_yaw_gripper_and_roll():
    pos, yaw, grip, roll = _pose4(([1, 2, 3], 0.5, 0.02))
    assert pos.dtype == np.float64 and pos.tolist() == [1.0, 2.0, 3.0] and (yaw, grip, roll) == (0.5, 0.02, 0.0)
    assert _pose4(([0, 0, 0], 0, 0, 0.25))[3] == 0.25


def test_tasks_by_name_and_a_name_that_is_none():
    from sim_bridge.pretraining import PRETRAINING_TASKS

    for name, cls in {**TASKS, **PRETRAINING_TASKS}.items():
        assert type(get_task(name)) is cls and get_task(name).name == name
    with pytest.raises(TaskError) as info:
        get_task("juggle")
    assert str(info.value) == (f"unknown task 'juggle'; tasks are {sorted(TASKS)} "
                               f"(pretraining: {sorted(PRETRAINING_TASKS)})")


def test_every_rubric_is_its_stages_worth_100_points():
    assert sorted(STAGES) == sorted(TASKS)
    for name, stages in STAGES.items():
        task = get_task(name)
        assert [(s.name, s.points) for s in task.stages()] == stages, name
        assert all(isinstance(s.description, str) and s.description for s in task.stages())
        assert task.rubric_text() == "; ".join(f"{s.name} {s.points:g}: {s.description}" for s in task.stages())


def test_a_rollout_records_states_and_images_when_asked(world):
    task = get_task("press_button")
    score, traj = rollout(world, task, 5, hold_controller, horizon=3, record_states=True,
                          cameras=["head"])
    assert score == 0.0 and traj.seed == 5 and len(traj.targets) == 3 and len(traj.q) == len(traj.times) == 4
    assert traj.states.shape[1:] == (3, 14) and traj.state_steps.tolist() == list(range(len(traj.states)))
    assert len(traj.images) == 3 and all(set(i) == {"head"} and i["head"].ndim == 3 for i in traj.images)
    # each step's targets as sent: a single-arm task holds the left arm at READY_POSE, the right one where it is
    from sim_bridge.world import READY_POSE

    assert traj.targets.shape == (3, 14) and traj.targets.dtype == np.float64
    np.testing.assert_array_equal(traj.targets[:, :7], np.tile(READY_POSE, (3, 1)))
    np.testing.assert_allclose(traj.targets[:, 7:], traj.q[:3, 7:], atol=1e-3)
    _, plain = rollout(world, task, 5, hold_controller, horizon=2)
    assert plain.states is None and plain.state_steps is None and plain.images == []
    with pytest.raises(TaskError, match=r"^press_button: the controller must return 14 finite joint targets, got "
                                        r"shape \(14,\) with non-finite values$"):
        rollout(world, task, 5, lambda obs: np.full(14, np.nan), horizon=1)
    with pytest.raises(TaskError, match=r"got shape \(15,\)$"):
        rollout(world, task, 5, lambda obs: np.zeros(15), horizon=1)
