"""What every task is made of: the control clock, tool orientations, observation frames, stepwise rubrics,
the scripted expert's moves and per-arm scripts, and the Task base class."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from ..assets_gen import FINGER, GRIPPER_BODY, TABLE_HEIGHT, TCP_X
from ..errors import TaskError
from ..scenes import SCENES
from ..world import ARM_BASES, ARMS, PHYSICS_HZ, READY_POSE, BimanualWorld

CONTROL_HZ = 30


#: The fingertips are this far below the tcp when the gripper points down (m).
TIP_BELOW_TCP = GRIPPER_BODY[0] + FINGER[0] - TCP_X


_T = TABLE_HEIGHT


_READY14 = np.concatenate([READY_POSE, READY_POSE])


def control_step(k: int) -> int:
    """The physics step of control boundary k: ceil(k * 200 / 30), exact."""
    return -(-k * PHYSICS_HZ // CONTROL_HZ)


def down_orientation(yaw: float) -> tuple[float, float, float, float]:
    """Quaternion (xyzw) of the tcp pointing straight down, its approach direction (-y axis) at `yaw` about
    world z (yaw 0: facing +x, as at READY_POSE); the fingers then close along (-sin yaw, cos yaw, 0)."""
    c, s = math.cos(yaw), math.sin(yaw)
    m = np.array([[0.0, -c, -s], [0.0, -s, c], [-1.0, 0.0, 0.0]])  # columns: tcp x, y, z in the world
    w = math.sqrt(max(0.0, 1.0 + m[0, 0] + m[1, 1] + m[2, 2])) / 2
    x = math.copysign(math.sqrt(max(0.0, 1.0 + m[0, 0] - m[1, 1] - m[2, 2])) / 2, m[2, 1] - m[1, 2])
    y = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] + m[1, 1] - m[2, 2])) / 2, m[0, 2] - m[2, 0])
    z = math.copysign(math.sqrt(max(0.0, 1.0 - m[0, 0] - m[1, 1] + m[2, 2])) / 2, m[1, 0] - m[0, 1])
    return (x, y, z, w)


def tool_orientation(yaw: float, roll: float = 0.0) -> tuple[float, float, float, float]:
    """`down_orientation(yaw)` turned by `roll` (rad) about the horizontal approach direction (cos yaw,
    sin yaw, 0): positive roll tips the fingers' pointing direction towards +90 deg of yaw (to the left of the
    approach). About the radial direction this is the forearm roll, joint4's motion."""
    down = down_orientation(yaw)
    if roll == 0.0:
        return down
    c, s = math.cos(yaw), math.sin(yaw)
    h = math.sin(roll / 2)
    r = (c * h, s * h, 0.0, math.cos(roll / 2))  # axis-angle quaternion
    x1, y1, z1, w1 = r
    x2, y2, z2, w2 = down
    return (w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2, w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2, w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2)


def _facing(arm: str, xy: Sequence[float]) -> float:
    """Yaw that faces the point xy from the arm's base (the natural wrist orientation there)."""
    bx, by, _ = ARM_BASES[arm]
    return math.atan2(xy[1] - by, xy[0] - bx)


def _min_jerk(s: float) -> float:
    s = min(1.0, max(0.0, s))
    return s * s * s * (10 - 15 * s + 6 * s * s)


# -- observation frames and rubrics -------------------------------------------------------------------------
@dataclass(frozen=True)
class Frame:
    """What a rubric sees at one control step."""

    t: float  # sim time since reset (s)
    q: np.ndarray  # (14,) measured joint positions, left then right
    tcp: Mapping[str, np.ndarray]  # arm -> world tcp position
    objects: Mapping[str, tuple[np.ndarray, np.ndarray]]  # name -> (position of its base/COM, quaternion xyzw)
    button_depth: float | None
    joints: Mapping[str, float] = field(default_factory=dict)  # 'object.joint' -> angle (rad) / position (m)

    def gripper(self, arm: str) -> float:
        return float(self.q[6 if arm == "left" else 13])


@dataclass(frozen=True)
class Stage:
    name: str
    points: float
    reached: Callable[[Frame], bool]
    description: str


class Rubric:
    """Stepwise: stages are reached in order, at most one per frame; O(1) memory, so a node can run it live."""

    def __init__(self, stages: Sequence[Stage]) -> None:
        self.stages = tuple(stages)
        self.reached: list[tuple[str, float]] = []  # (stage name, sim time reached)

    def update(self, frame: Frame) -> None:
        k = len(self.reached)
        if k < len(self.stages) and self.stages[k].reached(frame):
            self.reached.append((self.stages[k].name, frame.t))

    @property
    def score(self) -> float:
        return float(sum(s.points for s in self.stages[:len(self.reached)]))

    def summary(self) -> str:
        return ", ".join(f"{s.name} {'+' if i < len(self.reached) else '-'}{s.points:g}"
                         for i, s in enumerate(self.stages))


# -- the scripted expert ------------------------------------------------------------------------------------
Pose = tuple  # (position (3,), yaw, gripper opening) or (position, yaw, gripper, roll): see tool_orientation


@dataclass(frozen=True)
class Move:
    """One segment of an arm's script: to a Cartesian tcp pose (`pose`, or `goal(world)` evaluated when the
    segment starts), along a Cartesian curve (`path(world)`, made when the segment starts, maps the
    minimum-jerk phase s in [0, 1] to a pose; it should start where the tcp is, and may follow the world as it
    goes, e.g. an object it pushes), to joint positions
    (`joints`, 7 values), or a hold (none of them) for `duration` seconds.
    A Cartesian segment may follow a joint segment only when that one ends at READY_POSE (whose tcp pose the
    script knows)."""

    duration: float
    pose: Pose | None = None
    goal: Callable[[BimanualWorld], Pose] | None = None
    joints: np.ndarray | None = None
    path: Callable[[BimanualWorld], Callable[[float], Pose]] | None = None


def _pose4(pose: Pose) -> Pose:
    """(position float64 (3,), yaw, gripper, roll) of a 3- or 4-tuple pose."""
    roll = float(pose[3]) if len(pose) > 3 else 0.0
    return (np.asarray(pose[0], dtype=np.float64), float(pose[1]), float(pose[2]), roll)


class _ArmScript:
    def __init__(self, world: BimanualWorld, arm: str, moves: Sequence[Move]) -> None:
        self.world, self.arm, self.moves = world, arm, list(moves)
        pos, _ = world.link_pose(arm, "tcp")
        ready_pose = (pos, 0.0, float(READY_POSE[6]), 0.0)  # READY_POSE faces +x
        self._ready_pose = ready_pose
        self.q = READY_POSE.copy()  # the last target (7,)
        self.pose: Pose = ready_pose  # where the tcp is meant to be (Cartesian segments start here)
        self.index = -1
        self.t0 = self.t1 = 0.0
        self._from_q = self.q.copy()
        self._from_pose: Pose = ready_pose
        self._to_pose: Pose | None = None
        self._to_q: np.ndarray | None = None
        self._path: Callable[[float], Pose] | None = None

    def _begin(self, index: int, t0: float) -> None:
        move = self.moves[index]
        self.index, self.t0, self.t1 = index, t0, t0 + move.duration
        self._from_q, self._from_pose = self.q.copy(), self.pose
        self._to_q, self._to_pose, self._path = None, None, None
        if move.joints is not None:
            self._to_q = np.asarray(move.joints, dtype=np.float64)
        elif move.path is not None:
            self._path = move.path(self.world)
            self._to_pose = _pose4(self._path(1.0))
        elif move.goal is not None or move.pose is not None:
            pose = move.goal(self.world) if move.goal is not None else move.pose
            self._to_pose = _pose4(pose)

    def target(self, t: float) -> np.ndarray:
        while t >= self.t1 and self.index + 1 < len(self.moves):
            if self.index >= 0:
                self._finish()
            self._begin(self.index + 1, self.t1)
        if self.index < 0:
            return self.q.copy()
        s = _min_jerk((t - self.t0) / max(self.t1 - self.t0, 1e-9))
        if self._to_q is not None:
            self.q = self._from_q + s * (self._to_q - self._from_q)
        elif self._to_pose is not None:
            if self._path is not None:
                pos, yaw, grip, roll = _pose4(self._path(s))
            else:
                (p0, y0, g0, r0), (p1, y1, g1, r1) = self._from_pose, self._to_pose
                pos, yaw, grip, roll = p0 + s * (p1 - p0), y0 + s * (y1 - y0), g0 + s * (g1 - g0), r0 + s * (r1 - r0)
            joints = self.world.inverse_kinematics(self.arm, pos, tool_orientation(yaw, roll), self.q[:6])
            self.q = np.append(joints, grip)
            self.pose = (pos, yaw, grip, roll)
        if t >= self.t1 and self.index + 1 == len(self.moves):
            self._finish()
        return self.q.copy()

    def _finish(self) -> None:
        if self._to_q is not None:
            self.q = self._to_q.copy()
            if np.allclose(self._to_q, READY_POSE):
                self.pose = self._ready_pose
        elif self._path is not None:  # where the path ends now (a path may follow the world as it goes)
            self.pose = _pose4(self._path(1.0))
        elif self._to_pose is not None:
            self.pose = self._to_pose


# -- tasks --------------------------------------------------------------------------------------------------
class Task:
    """A task of the suite; subclasses define the script (`_plan`) and the rubric (`stages`)."""

    name: str = ""
    scene: str = ""
    single_arm: bool = True
    horizon: int = 0  # control steps at CONTROL_HZ
    description: str = ""

    def __init__(self) -> None:
        self._scripts: dict[str, _ArmScript] = {}

    @property
    def horizon_s(self) -> float:
        return self.horizon / CONTROL_HZ

    @property
    def perturbation(self) -> dict[str, dict[str, tuple[float, float]]]:
        """Where reset may put each object: its centre's x and y (world, m) and yaw (rad) ranges, uniform."""
        return {o.name: {"x": o.region[:2], "y": o.region[2:], "yaw": o.yaw} for o in SCENES[self.scene]}

    def stages(self) -> tuple[Stage, ...]:
        raise NotImplementedError

    def rubric(self) -> Rubric:
        return Rubric(self.stages())

    def _plan(self, world: BimanualWorld) -> dict[str, list[Move]]:
        raise NotImplementedError

    def reset(self, world: BimanualWorld, seed: int) -> None:
        """Rebuild the world for this task: arms at READY_POSE, objects placed from `seed`."""
        world.reset(int(seed), self.scene)
        self._scripts = {arm: _ArmScript(world, arm, moves) for arm, moves in self._plan(world).items()}

    def expert(self, world: BimanualWorld) -> np.ndarray:
        """The 14 joint-position targets the scripted expert commands now, for the next control period."""
        if not self._scripts:
            raise TaskError(f"{self.name}: expert() before reset()")
        t = world.sim_time + 1.0 / CONTROL_HZ
        out = _READY14.copy()
        for k, arm in enumerate(ARMS):
            if arm in self._scripts and not (self.single_arm and arm == "left"):
                out[7 * k:7 * k + 7] = self._scripts[arm].target(t)
        return out

    def observe(self, world: BimanualWorld) -> Frame:
        q = np.concatenate([world.joint_positions(arm) for arm in ARMS])
        return Frame(world.sim_time, q, {arm: world.link_pose(arm, "tcp")[0] for arm in ARMS},
                     world.object_poses(), world.button_depth(), world.object_joints())

    def score(self, world: BimanualWorld, history: Sequence[Frame]) -> float:
        """Score of an episode in [0, 100]: the rubric over `history` and the world's state now."""
        rubric = self.rubric()
        for frame in history:
            rubric.update(frame)
        rubric.update(self.observe(world))
        return rubric.score

    def rubric_text(self) -> str:
        return "; ".join(f"{s.name} {s.points:g}: {s.description}" for s in self.stages())


def _ready_joints(gripper: float = float(READY_POSE[6])) -> np.ndarray:
    q = READY_POSE.copy()
    q[6] = gripper
    return q
