"""The task suite: scripted experts, randomised initial states and stepwise score rubrics (no rclpy).

A `Task` names a scene, says whether it is single-arm (the right arm works, the left stays at READY_POSE and
its seven action dims are clamped to zero) and its horizon in control steps at CONTROL_HZ = 30. Per episode:

    task.reset(world, seed)      # world.reset(seed, task.scene): objects placed from the seed (see perturbation)
    task.expert(world)           # the next 14-D joint-position target [joint1..6 rad, gripper m] x (left, right)
    task.observe(world)          # a Frame: what the rubric looks at, taken at every control step
    task.score(world, history)   # [0, 100] from the stepwise rubric over the frames, plus the world's final state

`rollout(world, task, seed, controller)` is the one control loop for experts and learned policies alike: at each
control boundary t_k (physics step ceil(k * 200 / 30), as the bridge's lockstep mode) the controller maps an
observation dict to 14 targets, which go through `world.set_joint_targets` (clamped to the limits), and physics
runs at 200 Hz to t_{k+1}. Single-arm tasks hold the left arm at READY_POSE whatever the controller says, as
the policy node does. Same world, task, seed and controller: the same trajectory, bitwise.

The experts move the tool centre point (`tcp`, between the fingertips, pointing down) along minimum-jerk
Cartesian segments, solving IK (`BimanualWorld.inverse_kinematics`, PyBullet's solver seeded with the previous
target, not the measured state) at every control step, and use joint-space segments to return to READY_POSE.
Goals that depend on where an object is are read from the world when their segment starts, and a held object
is carried by where it sits in the fingers then (`_carry_to`: the grasp offset measured at the segment's start),
so an inexact grasp does not carry over into the placement. Objects leave the open gripper a centimetre or more
of clearance and grips give where the hand must follow a hinge, so the experts still do their tasks when the
executed commands carry correlated noise of 0.01 rad (NoisyExpert; bench/expert_noise.py measures it), as a
cloned policy's will.

Rubrics are stepwise as in the paper: stage i counts only once stage i-1 has been reached (in an earlier frame),
and the score is the sum of the points of the stages reached.

The suite is the paper's ten tasks as rigid-body analogues (deformables become hinged plates). Single-arm:
stack_bowls, hang_cup, press_button, fold_towel, push_box; bimanual: cook_bread, place_cola, place_fruits,
fold_tshirt, pack_bag. They differ in their motion ranges the way real ones do: press_button moves the right arm
a few centimetres with a fixed wrist; push_box and cook_bread (left) turn the wrist (joint6) a quarter turn;
hang_cup and pack_bag (right) roll the forearm (joint4) 60 deg with the object they hold (`tool_orientation`'s
roll), stack_bowls 20 deg; fold_towel sweeps shoulder and elbow through a half circle in the arm's own plane,
fold_tshirt and place_fruits sweep both arms' joint1; place_cola does both. Hinged objects report their joint
angles in `Frame.joints` and their moving plates as extra object poses (at most four poses per scene).
"""

from __future__ import annotations

from ..errors import TaskError
from .base import (CONTROL_HZ, TIP_BELOW_TCP, Frame, Move, Pose, Rubric, Stage, Task, control_step, down_orientation,
                   tool_orientation)
from .contact import PressButton, PushBox
from .folding import FoldTowel, FoldTShirt
from .pick_place import CookBread, HangCup, PackBag, PlaceCola, PlaceFruits, StackBowls
from .rollout import Controller, Trajectory, expert_controller, hold_controller, ready_controller, rollout

__all__ = [
    "CONTROL_HZ", "Frame", "Stage", "Rubric", "Task", "TASKS", "get_task", "Trajectory", "rollout",
    "control_step", "expert_controller", "hold_controller", "ready_controller", "down_orientation",
    "tool_orientation", "Controller", "Move", "Pose", "TIP_BELOW_TCP",
    "PressButton", "PushBox", "PlaceCola", "HangCup", "StackBowls", "PlaceFruits", "CookBread", "PackBag",
    "FoldTowel", "FoldTShirt",
]

#: The suite: name -> task class.
#: The paper's five single-arm tasks, then its five bimanual ones (each in Stream 1's order).
TASKS: dict[str, type[Task]] = {t.name: t for t in (StackBowls, HangCup, PressButton, FoldTowel, PushBox,
                                                     CookBread, PlaceCola, PlaceFruits, FoldTShirt, PackBag)}


def get_task(name: str) -> Task:
    """A fresh task by name: a benchmark task (TASKS) or a pretraining motion (sim_bridge.pretraining)."""
    from ..pretraining import PRETRAINING_TASKS

    if name in TASKS:
        return TASKS[name]()
    if name in PRETRAINING_TASKS:
        return PRETRAINING_TASKS[name]()
    raise TaskError(f"unknown task {name!r}; tasks are {sorted(TASKS)} (pretraining: {sorted(PRETRAINING_TASKS)})")
