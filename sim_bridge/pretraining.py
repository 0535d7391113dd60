"""Generic scripted motions of the simulated pair for pretraining a base policy (the stand-in for the robot data a
VLA such as pi0.5 is pretrained on): reach, grasp, lift, push, place and bimanual coordination with random
blocks, none of them one of the ten benchmark tasks (sim_bridge.tasks.TASKS). Not disjoint from the benchmark
in two ways, said here because the study's "no task knowledge in the base" rests on it: `pt_push` is a near-twin
of push_box (a block pushed with the wrist turned a quarter turn, 8-14 cm instead of 15-35 cm to a line), and the
blocks are push_box's own cube.urdf (issue 25 replaces both).

Each is a `Task` with a scripted expert and a small rubric (to check the expert, not to benchmark policies);
goals, heights, offsets and wrist angles are drawn from the episode's seed, so a mixture of many seeds covers
the workspace and the wrist's range the way broad pretraining data does. `get_task` finds them by name;
`fan_ros sim tasks` lists only the benchmark.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .assets_gen import CUBE
from .tasks.base import _T, Frame, Move, Stage, Task, _facing, _ready_joints
from .tasks.geometry import _carry_to, _wrap, _yaw_of
from .world import BimanualWorld

__all__ = ["PRETRAINING_TASKS", "PickLift", "PushBlock", "ReachAround", "PickPlaceBoth"]

_QUARTER = math.pi / 2


def _rng(world: BimanualWorld, salt: int) -> np.random.Generator:
    """The episode's own random goals: a pure function of the reset seed."""
    return np.random.default_rng([world.seed, salt])


def _grasp_yaw(arm: str, block_xy, block_orn) -> float:
    """A cube can be pinched on either pair of faces: the yaw nearest the arm's natural one there."""
    facing = _facing(arm, block_xy)
    b_yaw = _yaw_of(block_orn)
    return b_yaw + _QUARTER * round(_wrap(facing - _QUARTER - b_yaw) / _QUARTER) + _QUARTER


def _block_stages(arm: str, block: str, moved: Callable[[Frame], bool]) -> tuple[Stage, ...]:
    def lifted(f: Frame) -> bool:
        return f.objects[block][0][2] > _T + CUBE / 2 + 0.04

    def released(f: Frame) -> bool:
        return moved(f) and f.gripper(arm) > 0.05 and np.linalg.norm(f.tcp[arm] - f.objects[block][0]) > 0.06

    return (Stage("lift", 40, lifted, f"{block} lifted 4 cm"), Stage("place", 40, moved, f"{block} set down at its goal"),
            Stage("release", 20, released, "let go and clear"))


def _pick_place_moves(world: BimanualWorld, arm: str, block: str, goal_xy, lift: float, roll: float,
                      wait: float = 0.0) -> list[Move]:
    """Pick `block` from above, lift it `lift` m, carry it to goal_xy turning the forearm by `roll`, set it down,
    let go, back to READY_POSE."""
    pos, orn = world.object_poses()[block]
    pos = np.asarray(pos)
    yaw = _grasp_yaw(arm, pos[:2], orn)
    g = 0.065
    up = pos + [0, 0, lift]
    goal = np.array([goal_xy[0], goal_xy[1], _T + CUBE / 2])
    carry = _carry_to(arm, block, lambda w: goal + [0, 0, lift], yaw, 0.0, roll)
    down = _carry_to(arm, block, lambda w: goal + [0, 0, 0.003], yaw, 0.0, roll)
    ready = world.link_pose(arm, "tcp")[0]
    moves = [Move(wait)] if wait > 0 else []
    return moves + [
        Move(0.6, (ready + [0, 0, 0.03], 0.0, g)), Move(1.0, (pos + [0, 0, 0.06], yaw, g)), Move(0.6, (pos, yaw, g)),
        Move(0.2), Move(0.5, (pos, yaw, 0.0)), Move(0.2), Move(0.8, (up, yaw, 0.0)),
        Move(1.2, goal=carry), Move(0.8, goal=down), Move(0.2),
        Move(0.4, goal=lambda w: (_tcp(w, arm), yaw + 0.0, g, roll)),
        Move(0.6, goal=lambda w: (_tcp(w, arm) + [0, 0, 0.07], yaw, g, roll)), Move(1.2, joints=_ready_joints())]


def _tcp(world: BimanualWorld, arm: str) -> np.ndarray:
    return np.asarray(world.link_pose(arm, "tcp")[0])


class PickLift(Task):
    """Single-arm: the right arm picks the block, lifts it 6-14 cm, carries it up to 8 cm away turning the
    forearm up to 30 deg, sets it down and lets go."""

    name, scene, single_arm = "pt_pick_lift", "pretrain_blocks", True
    horizon = 270
    description = "pretraining: right arm picks a block, lifts, moves and sets it down (random goal, height, roll)"

    def _plan(self, world):
        rng = _rng(world, 1)
        pos = world.object_poses()["block_r"][0]
        offset = rng.uniform(-0.08, 0.08, 2)
        goal = np.clip(np.asarray(pos[:2]) + offset, [0.24, -0.40], [0.42, -0.12])
        self._goal = goal
        return {"right": _pick_place_moves(world, "right", "block_r", goal, rng.uniform(0.06, 0.14),
                                           rng.uniform(-0.5, 0.5))}

    def stages(self):
        return _block_stages("right", "block_r",
                             lambda f: np.hypot(*(f.objects["block_r"][0][:2] - self._goal)) < 0.03
                             and f.objects["block_r"][0][2] < _T + CUBE / 2 + 0.01)


class PushBlock(Task):
    """Single-arm: the right arm turns its wrist so the half-open fingers make a pusher and pushes the block
    8-14 cm in a random direction between away (+x) and sideways (+y), then retreats."""

    name, scene, single_arm = "pt_push", "pretrain_blocks", True
    horizon = 240
    description = "pretraining: right arm pushes a block 8-14 cm in a random direction"
    PUSH_Z = 0.03

    def _plan(self, world):
        rng = _rng(world, 2)
        bx, by = world.object_poses()["block_r"][0][:2]
        direction = rng.uniform(0.0, _QUARTER)  # 0: +y, pi/2: +x
        d = np.array([math.sin(direction), math.cos(direction), 0.0])
        distance = rng.uniform(0.08, 0.14)
        yaw = math.atan2(d[1], d[0]) + _QUARTER  # fingers close across the push direction
        behind = CUBE / 2 * math.sqrt(2) + 0.01 + 0.03
        start = np.array([bx, by, _T + self.PUSH_Z]) - behind * d
        end = start + distance * d
        self._start = np.array([bx, by])
        self._distance = distance
        g = 0.04
        return {"right": [Move(1.5, (start + [0, 0, 0.08], yaw, g)), Move(0.8, (start, yaw, g)),
                          Move(2.5, (end, yaw, g)), Move(0.6, (end - 0.03 * d + [0, 0, 0.08], yaw, g)),
                          Move(1.5, joints=_ready_joints())]}

    def stages(self):
        def moved(f: Frame) -> bool:
            return np.hypot(*(f.objects["block_r"][0][:2] - self._start)) > 0.5 * self._distance

        def clear(f: Frame) -> bool:
            return moved(f) and np.linalg.norm(f.tcp["right"] - f.objects["block_r"][0]) > 0.08

        return (Stage("push", 70, moved, "block pushed over half the distance"),
                Stage("retreat", 30, clear, "pusher > 8 cm from the block"))


class ReachAround(Task):
    """Bimanual: both arms reach three random points each (heights 4-20 cm above the table), yawing, rolling
    and opening or closing the gripper on the way, then go back to READY_POSE."""

    name, scene, single_arm = "pt_reach", "pretrain_blocks", False
    horizon = 240
    description = "pretraining: both arms reach random points with random wrist angles and grips"

    def _plan(self, world):
        rng = _rng(world, 3)
        plans = {}
        self._points = {}
        for arm, side in (("left", 1.0), ("right", -1.0)):
            moves, points = [], []
            for _ in range(3):
                p = np.array([rng.uniform(0.22, 0.45), side * rng.uniform(0.08, 0.40), _T + rng.uniform(0.04, 0.20)])
                yaw = _facing(arm, p[:2]) + rng.uniform(-0.8, 0.8)
                moves += [Move(rng.uniform(1.1, 1.6), (p, yaw, rng.uniform(0.0, 0.07), rng.uniform(-0.5, 0.5))),
                          Move(rng.uniform(0.1, 0.4))]
                points.append(p)
            moves.append(Move(1.2, joints=_ready_joints()))
            plans[arm], self._points[arm] = moves, points
        return plans

    def stages(self):
        def near(arm: str, i: int):
            return lambda f: np.linalg.norm(f.tcp[arm] - self._points[arm][i]) < 0.03

        points = (17, 17, 17, 17, 16, 16)  # in the order they are reached (both arms move at once)
        return tuple(Stage(f"{arm}_{i}", points[2 * i + k], near(arm, i), f"{arm} tcp within 3 cm of point {i}")
                     for i in range(3) for k, arm in enumerate(("left", "right")))


class PickPlaceBoth(Task):
    """Bimanual: each arm picks its block and places it at a random spot on its side, the left starting up to
    1 s after the right."""

    name, scene, single_arm = "pt_pick_place_both", "pretrain_blocks", False
    horizon = 300
    description = "pretraining: each arm picks its block and places it elsewhere on its side"

    def _plan(self, world):
        rng = _rng(world, 4)
        self._goals = {}
        plans = {}
        for arm, block, (y0, y1) in (("right", "block_r", (-0.40, -0.12)), ("left", "block_l", (0.12, 0.40))):
            pos = np.asarray(world.object_poses()[block][0])
            for _ in range(50):  # somewhere else on its side, at least 6 cm away
                goal = np.array([rng.uniform(0.24, 0.42), rng.uniform(y0, y1)])
                if np.hypot(*(goal - pos[:2])) > 0.06:
                    break
            self._goals[block] = goal
            plans[arm] = _pick_place_moves(world, arm, block, goal, rng.uniform(0.06, 0.12), rng.uniform(-0.4, 0.4),
                                           wait=rng.uniform(0.0, 1.0) if arm == "left" else 0.0)
        return plans

    def stages(self):
        def placed(block: str):
            return lambda f: (np.hypot(*(f.objects[block][0][:2] - self._goals[block])) < 0.03
                              and f.objects[block][0][2] < _T + CUBE / 2 + 0.01)

        def lifted(block: str):
            return lambda f: f.objects[block][0][2] > _T + CUBE / 2 + 0.04

        # in the order they happen: the left starts at most 1 s after the right, so it lifts before the right places
        return (Stage("right_lift", 20, lifted("block_r"), "right block lifted 4 cm"),
                Stage("left_lift", 20, lifted("block_l"), "left block lifted 4 cm"),
                Stage("right_place", 30, placed("block_r"), "right block at its goal"),
                Stage("left_place", 30, placed("block_l"), "left block at its goal"))


#: The pretraining mixture's tasks: name -> task class (none is a benchmark task).
PRETRAINING_TASKS: dict[str, type[Task]] = {t.name: t for t in (PickLift, PushBlock, ReachAround, PickPlaceBoth)}
