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

import math
from dataclasses import dataclass, field
from typing import Callable, Mapping, Sequence

import numpy as np

from .assets_gen import (APPLE_RADIUS, BAG, BAG_FIN, BAG_FLAP_T, BAG_WALL, BOWL_FLOOR_R, BOWL_HEIGHT, BOWL_WALL,
                         BREAD, BUTTON_BASE, BUTTON_CAP, COLA, CUBE, FINGER, FOLD_THICKNESS, GRIPPER_BODY, GRIP_GAP,
                         LEVER_TOP_Z, LEVER_TRAVEL, ORANGE_RADIUS, RACK_PEG, RACK_PEG_TILT, RACK_PEG_Z, RACK_POST,
                         RING_RADIUS, RING_SEGMENTS, RING_WIRE, TABLE_HEIGHT, TCP_X, TOASTER, TOASTER_LEVER,
                         TOASTER_SLOT, TOWEL, TSHIRT_SLEEVE, TSHIRT_TORSO)
from .errors import TaskError
from .scenes import SCENES
from .world import ARM_BASES, ARMS, BUTTON_PRESSED_DEPTH, PHYSICS_HZ, READY_POSE, BimanualWorld

__all__ = [
    "CONTROL_HZ", "Frame", "Stage", "Rubric", "Task", "TASKS", "get_task", "Trajectory", "rollout",
    "control_step", "expert_controller", "hold_controller", "ready_controller", "down_orientation",
    "tool_orientation",
]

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


class PressButton(Task):
    """Single-arm: the right arm closes its gripper, hovers above the button, presses it and retreats."""

    name, scene, single_arm = "press_button", "press_button", True
    horizon = 165  # 5.5 s
    description = "right arm presses the button with closed fingers and retreats; left arm stays at ready"
    CAP_TOP = BUTTON_BASE[2] + BUTTON_CAP[1]  # above the table
    PRESS = 0.009  # how far the expert pushes the cap down (travel 0.01, pressed at 0.006)

    def _cap(self, frame_or_world) -> np.ndarray:
        objects = frame_or_world.objects if isinstance(frame_or_world, Frame) else frame_or_world.object_poses()
        x, y = objects["button"][0][:2]
        return np.array([x, y, _T + self.CAP_TOP])

    def _plan(self, world):
        cap = self._cap(world)
        yaw = _facing("right", cap[:2])
        above = (cap + [0, 0, 0.06 + TIP_BELOW_TCP], yaw, 0.0)
        press = (cap + [0, 0, TIP_BELOW_TCP - self.PRESS], yaw, 0.0)
        retreat = (cap + [0, 0, 0.08 + TIP_BELOW_TCP], yaw, 0.0)
        return {"right": [Move(1.2, above), Move(0.4), Move(1.0, press), Move(0.4), Move(0.8, retreat),
                          Move(1.2, joints=_ready_joints())]}

    def stages(self):
        def tip(f: Frame) -> np.ndarray:
            return f.tcp["right"] - [0, 0, TIP_BELOW_TCP]

        def reach(f: Frame) -> bool:
            cap, t = self._cap(f), tip(f)
            return (f.gripper("right") < 0.01 and np.hypot(*(t[:2] - cap[:2])) < 0.015
                    and cap[2] - 0.002 <= t[2] <= cap[2] + 0.08)

        def pressed(f: Frame) -> bool:
            return f.button_depth is not None and f.button_depth >= BUTTON_PRESSED_DEPTH

        def released(f: Frame) -> bool:
            return f.button_depth is not None and f.button_depth < 0.002 and tip(f)[2] >= self._cap(f)[2] + 0.03

        return (Stage("reach", 25, reach, "closed fingertips within 1.5 cm (xy) above the cap"),
                Stage("press", 50, pressed, f"cap pushed down >= {BUTTON_PRESSED_DEPTH * 1000:g} mm"),
                Stage("release", 25, released, "cap back up (< 2 mm) and fingertips >= 3 cm above it"))


class PlaceCola(Task):
    """Bimanual: the right arm pushes the bowl from its side of the table to the middle while the left arm
    picks up the cola; the left arm then places the cola in the bowl, releases it, and both arms retreat."""

    name, scene, single_arm = "place_cola", "place_cola", False
    horizon = 360  # 12 s
    description = "right arm pushes the bowl to the middle, left arm picks the cola and places it in the bowl"
    BOWL_GOAL_Y = 0.0
    PUSH_Z = 0.03  # tcp height above the table while pushing (fingertips 1.5 cm up)
    PUSH_GAP = 0.072  # tcp behind the bowl's centre at contact (outer wall + half the closed fingers)
    GRASP_Z = 0.075  # tcp height above the table at the grasp: fingertips at mid-can, gripper body clear of the top
    CARRY_Z = 0.20
    PLACE_Z = 0.087  # bowl floor (1 cm) + the can's grasp offset + 2 mm
    CLEAR_Z = 0.25  # tcp height above the table after letting go (> 5 cm above the can's top)
    HOLD = 0.02  # gripper target while holding the 4.8 cm can (squeezes it)

    def _plan(self, world):
        objects = world.object_poses()
        bowl = objects["bowl"][0]
        bx, by = float(bowl[0]), float(bowl[1])
        push_yaw = _facing("right", (bx, by))
        start = np.array([bx, by - self.PUSH_GAP - 0.03, _T + self.PUSH_Z])
        end = np.array([bx, self.BOWL_GOAL_Y - self.PUSH_GAP, _T + self.PUSH_Z])
        right = [Move(1.5, (start + [0, 0, 0.07], push_yaw, 0.0)), Move(0.8, (start, push_yaw, 0.0)),
                 Move(3.0, (end, push_yaw, 0.0)), Move(0.5, (end + [0, -0.02, 0.09], push_yaw, 0.0)),
                 Move(1.5, joints=_ready_joints())]
        def cola_at(z: float, gripper: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:  # where the can is when the segment starts
                x, y = w.object_poses()["cola"][0][:2]
                return (np.array([x, y, _T + z]), _facing("left", (x, y)), gripper)
            return goal

        def bowl_at(z: float) -> Callable[[BimanualWorld], Pose]:
            """The can's centre over the bowl's with its bottom z above the table, the can carried from where
            it sits in the fingers when the segment starts."""
            def goal(w: BimanualWorld) -> Pose:
                x, y = w.object_poses()["bowl"][0][:2]
                yaw = _facing("left", (x, y))
                return _carry_to("left", "cola", lambda _: (x, y, _T + z + COLA[1] / 2), yaw, self.HOLD)(w)
            return goal

        def opened(w: BimanualWorld) -> Pose:
            pos, yaw, _, _ = self._scripts["left"].pose
            return (pos, yaw, 0.07)

        def lifted(w: BimanualWorld) -> Pose:
            pos, yaw, _, _ = self._scripts["left"].pose
            return (np.array([pos[0], pos[1], _T + self.CLEAR_Z]), yaw, 0.07)

        ready_tcp = world.link_pose("left", "tcp")[0]
        left = [Move(0.6, (ready_tcp + [0, 0, _T + self.CARRY_Z - ready_tcp[2]], 0.0, 0.07)),  # up, clear of the can
                Move(1.0, goal=cola_at(self.CARRY_Z, 0.07)), Move(1.0, goal=cola_at(self.GRASP_Z, 0.07)),
                Move(0.3), Move(0.6, goal=cola_at(self.GRASP_Z, self.HOLD)),
                Move(1.0, goal=cola_at(self.CARRY_Z, self.HOLD)), Move(1.3),
                Move(1.5, goal=bowl_at(self.CARRY_Z - self.GRASP_Z)),
                Move(1.2, goal=bowl_at(self.PLACE_Z - self.GRASP_Z)), Move(0.3),
                Move(0.5, goal=opened), Move(0.7, goal=lifted), Move(1.5, joints=_ready_joints())]
        return {"left": left, "right": right}

    def stages(self):
        half_h = COLA[1] / 2

        def cola(f: Frame) -> tuple[np.ndarray, float]:
            pos, orn = f.objects["cola"]
            x, y, z, w = orn
            up_z = 1 - 2 * (x * x + y * y)  # world z of the can's axis
            return pos, math.degrees(math.acos(max(-1.0, min(1.0, up_z))))

        def in_bowl(f: Frame) -> bool:
            (pos, tilt), bowl = cola(f), f.objects["bowl"][0]
            return (np.hypot(*(pos[:2] - bowl[:2])) < 0.03 and tilt < 15
                    and pos[2] - half_h < _T + 0.03)

        def bowl_moved(f: Frame) -> bool:
            return abs(f.objects["bowl"][0][1] - self.BOWL_GOAL_Y) < 0.08

        def lifted(f: Frame) -> bool:
            pos, _ = cola(f)
            return pos[2] - half_h > _T + 0.03 and np.hypot(*(f.tcp["left"][:2] - pos[:2])) < 0.03

        def released(f: Frame) -> bool:
            pos, _ = cola(f)
            return in_bowl(f) and f.gripper("left") > 0.06 and f.tcp["left"][2] > pos[2] + half_h + 0.05

        return (Stage("bowl_to_middle", 15, bowl_moved, "bowl pushed to within 8 cm of the table's midline"),
                Stage("grasp_lift", 25, lifted, "cola lifted > 3 cm off the table in the left gripper"),
                Stage("in_bowl", 40, in_bowl, "cola upright (< 15 deg) resting in the bowl (< 3 cm off-centre)"),
                Stage("release", 20, released, "still in the bowl, left gripper open, tcp > 5 cm above the can"))


class PushBox(Task):
    """Single-arm: the right arm turns its wrist a quarter turn so the open fingers make a wide pusher, and
    pushes the box sideways (+y) to the goal line near the table's midline, then retreats."""

    name, scene, single_arm = "push_box", "push_box", True
    horizon = 240  # 8 s
    description = "right arm pushes the box 15-35 cm sideways to a goal line, wrist turned 90 deg; left stays at ready"
    GOAL_Y = -0.05  # where the box's centre is pushed to
    MOVED_Y = -0.19  # the box starts at y <= -0.22
    HALF = 0.03  # the box's half size (the 4 cm cube at scale 1.5)
    PUSH_Z = 0.03  # tcp height while pushing (fingertips 1.5 cm above the table)
    FINGER_DEPTH = FINGER[1] / 2
    OPENING = 0.04  # the 6 cm box (or its corner) cannot slip between the fingers

    def _plan(self, world):
        bx, by = world.object_poses()["box"][0][:2]
        yaw = _facing("right", (bx, by)) + math.pi / 2  # fingers close along x: a two-point pusher 8 cm wide
        behind = self.HALF * math.sqrt(2) + self.FINGER_DEPTH + 0.03  # clear of a corner, 3 cm gap
        start = np.array([bx, by - behind, _T + self.PUSH_Z])
        end = np.array([bx, self.GOAL_Y - self.HALF - self.FINGER_DEPTH, _T + self.PUSH_Z])
        g = self.OPENING

        def push(w: BimanualWorld) -> Callable[[float], Pose]:
            # along y to the goal line, keeping the pusher's middle on the box's x as it is now: a box pushed a
            # little off its middle turns and slides along the fingers, and would slip off their end
            return lambda s_: (np.array([float(w.object_poses()["box"][0][0]), start[1] + s_ * (end[1] - start[1]),
                                         end[2]]), yaw, g)

        return {"right": [Move(1.5, (start + [0, 0, 0.08], yaw, g)), Move(0.8, (start, yaw, g)),
                          Move(3.0, path=push), Move(0.6, goal=self._off(yaw, g)),
                          Move(1.5, joints=_ready_joints())]}

    def _off(self, yaw: float, g: float) -> Callable[[BimanualWorld], Pose]:
        def goal(w: BimanualWorld) -> Pose:
            return (self._scripts["right"].pose[0] + [0, -0.03, 0.08], yaw, g)
        return goal

    def stages(self):
        def box(f: Frame) -> np.ndarray:
            return f.objects["box"][0]

        def behind(f: Frame) -> bool:
            b, tcp = box(f), f.tcp["right"]
            return (abs(tcp[0] - b[0]) < 0.02 and tcp[1] < b[1] - self.HALF and tcp[2] < _T + 0.05
                    and 0.03 < f.gripper("right") < 0.05)

        def moving(f: Frame) -> bool:
            return box(f)[1] > self.MOVED_Y

        def at_goal(f: Frame) -> bool:
            b = box(f)
            return abs(b[1] - self.GOAL_Y) < 0.03 and b[2] < _T + self.HALF + 0.01

        def retreated(f: Frame) -> bool:
            return at_goal(f) and np.linalg.norm(f.tcp["right"] - box(f)) > 0.12

        return (Stage("approach", 20, behind, "half-open fingers low behind the box (-y side), wrist turned"),
                Stage("push", 30, moving, f"box pushed past y = {self.MOVED_Y} m (3 cm beyond where it may start)"),
                Stage("at_goal", 40, at_goal, f"box centre within 3 cm of the goal line y = {self.GOAL_Y} m, on the table"),
                Stage("retreat", 10, retreated, "box at the goal and the tcp > 12 cm from it"))


def _axis(orn: Sequence[float], k: int) -> np.ndarray:
    """World direction of the local axis k (0 x, 1 y, 2 z) of a body with quaternion `orn` (xyzw)."""
    x, y, z, w = orn
    if k == 0:
        return np.array([1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)])
    if k == 1:
        return np.array([2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)])
    return np.array([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])


def _objects(frame_or_world) -> Mapping[str, tuple[np.ndarray, np.ndarray]]:
    return frame_or_world.objects if isinstance(frame_or_world, Frame) else frame_or_world.object_poses()


def _rotation(orn: Sequence[float]) -> np.ndarray:
    """3x3 rotation matrix of a quaternion (xyzw): its columns are the local axes in the world."""
    return np.stack([_axis(orn, k) for k in range(3)], axis=1)


def _held_offset(world: BimanualWorld, arm: str, obj: str) -> np.ndarray:
    """Where the held object's origin is in the arm's tcp frame, measured now (the grasp is never exact)."""
    tcp, orn = world.link_pose(arm, "tcp")
    return _rotation(orn).T @ (np.asarray(world.object_poses()[obj][0]) - tcp)


def _carry_to(arm: str, obj: str, at: Callable[[BimanualWorld], Sequence[float]], yaw: float, grip: float,
              roll: float = 0.0, min_z: float | None = None) -> Callable[[BimanualWorld], Pose]:
    """A goal putting the held object's origin at `at(world)` with the tcp at (yaw, roll), from the grasp offset
    measured when the segment starts: the tcp goes where the object needs it, not where a perfect grasp would
    have it (the tcp's height at least `min_z`, e.g. to keep the fingertips above a rim)."""
    def goal(w: BimanualWorld) -> Pose:
        offset = _rotation(tool_orientation(yaw, roll)) @ _held_offset(w, arm, obj)
        pos = np.asarray(at(w), dtype=np.float64) - offset
        if min_z is not None:
            pos[2] = max(pos[2], min_z)
        return (pos, yaw, grip, roll)
    return goal


def _yaw_of(orn: Sequence[float]) -> float:
    ax = _axis(orn, 0)
    return math.atan2(ax[1], ax[0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class HangCup(Task):
    """Single-arm: the right arm pinches the cup's ring (its handle) at the rim, lifts it, rolls the forearm
    60 deg so the ring stands square to the rack's upward-tilted peg (held at its bottom, the ring above the
    fingers), threads it onto the peg, lets it drop onto the peg and backs off along the peg."""

    name, scene, single_arm = "hang_cup", "hang_cup", True
    horizon = 300  # 10 s
    description = "right arm lifts the cup by its ring handle, rolls it 60 deg and hangs it on the rack's peg"
    GRASP_Z = TIP_BELOW_TCP + 0.005  # tcp above the table at the grasp: fingertips 5 mm up, across the wire
    ROLL = math.pi / 2 - RACK_PEG_TILT  # the ring's axis then lies along the peg (+60 deg: fingers to +y)
    ON_PEG = 0.075  # where along the peg (from the post's axis) the ring is threaded to
    PAST_CENTRE = 0.05  # the peg passes this far above the grasp point (the ring's centre: 0.035, top: 0.066)

    def _peg(self, frame_or_world) -> tuple[np.ndarray, np.ndarray]:
        """(root on the post's axis, unit direction) of the peg, in the world."""
        pos, orn = _objects(frame_or_world)["rack"]
        yaw = _yaw_of(orn)
        t = RACK_PEG_TILT
        d = np.array([-math.sin(yaw) * math.cos(t), math.cos(yaw) * math.cos(t), math.sin(t)])  # rack's +y, up
        return np.asarray(pos) + [0, 0, RACK_PEG_Z], d

    def _plan(self, world):
        objects = world.object_poses()
        centre, orn = objects["cup"]
        ring_yaw = _yaw_of(orn)
        # the segment (a flat face to pinch) nearest the ring's -y side
        step = 2 * math.pi / RING_SEGMENTS
        k = round(_wrap(-math.pi / 2 - ring_yaw) / step)
        a = ring_yaw + k * step
        rim = np.array([centre[0] + RING_RADIUS * math.cos(a), centre[1] + RING_RADIUS * math.sin(a),
                        _T + self.GRASP_Z])
        yaw = _wrap(a + math.pi / 2)  # fingers close along the ring's radius there
        root, d = self._peg(world)
        r = self.ROLL
        # carried at yaw 0, the ring's centre is +y of the grasp point; rolled by r about x it is at
        # R * (0, cos r, sin r) from it (above), and the ring's axis lies along the peg
        towards = np.array([0.0, math.cos(r), math.sin(r)])
        # the ring's centre this far short of the peg (the peg passes PAST_CENTRE beyond the grasp point); the
        # tcp goes where the ring, as it sits in the fingers when the segment starts, needs it
        hang_c = root + self.ON_PEG * d - (self.PAST_CENTRE - RING_RADIUS) * towards
        before = _carry_to("right", "cup", lambda w: hang_c + 0.06 * d, 0.0, 0.0, r)
        hang = _carry_to("right", "cup", lambda w: hang_c, 0.0, 0.0, r)

        def then(offset: Sequence[float], grip: float, roll: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                pos, _, _, _ = self._scripts["right"].pose
                return (pos + np.asarray(offset, dtype=np.float64), 0.0, grip, roll)
            return goal

        g_open, g_closed = 0.045, 0.0
        lift = rim + [0, 0, 0.10]
        return {"right": [
            Move(1.2, (rim + [0, 0, 0.06], yaw, g_open)), Move(0.8, (rim, yaw, g_open)), Move(0.2),
            Move(0.6, (rim, yaw, g_closed)), Move(0.2),
            Move(1.0, (lift, 0.0, g_closed)),
            Move(1.5, goal=before), Move(0.3),
            Move(1.0, goal=hang), Move(0.2),
            Move(0.5, goal=then((0, 0, 0), 0.05, r)), Move(0.3),
            Move(0.8, goal=then(0.07 * d, 0.05, r)),
            Move(0.6, goal=then((0, -0.03, 0.05), 0.05, 0.0)),
            Move(1.2, joints=_ready_joints())]}

    def stages(self):
        def ring(f: Frame) -> tuple[np.ndarray, np.ndarray]:
            pos, orn = f.objects["cup"]
            return np.asarray(pos), _axis(orn, 2)

        def lifted(f: Frame) -> bool:
            c, _ = ring(f)
            return c[2] > _T + RING_WIRE[1] / 2 + 0.03 and np.linalg.norm(f.tcp["right"] - c) < RING_RADIUS + 0.02

        def threaded(f: Frame) -> bool:
            """The peg's axis passes through the ring's hole, between the post and the peg's tip."""
            c, n = ring(f)
            root, d = self._peg(f)
            dn = float(d @ n)
            if abs(dn) < 0.2:
                return False
            t = float((c - root) @ n) / dn
            x = root + t * d
            return RACK_POST[0] < t < RACK_PEG[1] and np.linalg.norm(x - c) < RING_RADIUS

        def hung(f: Frame) -> bool:
            c, _ = ring(f)
            return (threaded(f) and f.gripper("right") > 0.02 and c[2] - RING_RADIUS > _T + 0.01
                    and np.linalg.norm(f.tcp["right"] - c) > RING_RADIUS + 0.01)

        def retreated(f: Frame) -> bool:
            return hung(f) and np.linalg.norm(f.tcp["right"] - ring(f)[0]) > 0.10

        return (Stage("grasp_lift", 25, lifted, "ring lifted > 3 cm off the table at the right tcp"),
                Stage("threaded", 25, threaded, "the peg passes through the ring's hole"),
                Stage("hung", 35, hung, "ring on the peg, off the table, gripper open and clear of it"),
                Stage("retreat", 15, retreated, "still hanging, tcp > 10 cm from the ring"))


class StackBowls(Task):
    """Single-arm: the right arm pinches the small bowl's wall (one finger inside, one outside), lifts it over
    the big bowl, lowers it until it is just above the big bowl's rim, lets it drop in and retreats."""

    name, scene, single_arm = "stack_bowls", "stack_bowls", True
    horizon = 240  # 8 s
    description = "right arm picks the small bowl by its wall and stacks it into the big bowl; left stays at ready"
    SCALE = 0.85  # the small bowl's scale in the scene
    TIP_Z = 0.02  # fingertips above the small bowl's base at the grasp (its floor is 8.5 mm thick)
    CARRY = 0.09  # the small bowl's base above the table while carried (the big one is 5 cm tall)
    DROP = 0.04  # its base above the table when let go: 3 cm above the big bowl's floor, fingers above its rim
    LEAN = math.radians(20)  # the bowls' walls lean out this much

    def _wall_radius(self, h: float) -> float:
        """Radius of the small bowl's wall centre line at height h above its base (scaled, the slabs lean 20 deg)."""
        slant = math.radians(20)
        rc = BOWL_FLOOR_R + BOWL_HEIGHT / 2 * math.sin(slant) + BOWL_WALL / 2
        return self.SCALE * rc + (h - self.SCALE * BOWL_HEIGHT / 2) * math.tan(slant)

    def _plan(self, world):
        objects = world.object_poses()
        (a, orn_a), (b, _) = objects["bowl_a"], objects["bowl_b"]
        bowl_yaw = _yaw_of(orn_a)
        facing = _facing("right", a[:2])
        step = 2 * math.pi / 12  # the bowl's 12 wall slabs: pinch the one on the bowl's right, seen from the arm
        k = round(_wrap(facing - math.pi / 2 - bowl_yaw) / step)
        ang = bowl_yaw + k * step
        yaw = _wrap(ang + math.pi / 2)
        # the fingers tip inwards by the wall's lean (a roll about the wall's tangent), so the pads lie flat on
        # the slab and hold the bowl level instead of letting it swing about the pinch
        roll = self.LEAN
        z0 = self.TIP_Z + TIP_BELOW_TCP * math.cos(roll)  # tcp above the bowl's base at the grasp
        offset = self._wall_radius(z0) * np.array([math.cos(ang), math.sin(ang), 0.0])
        grasp = np.array([a[0], a[1], _T]) + offset + [0, 0, z0]
        # let go and back off along the wall's lean (the fingers' axis), so the inner finger does not drag it
        back = 0.06 * np.array([math.sin(roll) * math.cos(ang), math.sin(roll) * math.sin(ang), math.cos(roll)])
        # the small bowl (its reported centre of mass), not the tcp, is carried over the big one and lowered
        # into it, from where it sits in the fingers when each segment starts
        com = float(a[2]) - _T  # its centre of mass above its base
        over = _carry_to("right", "bowl_a", lambda w: (b[0], b[1], _T + self.CARRY + com), yaw, 0.0, roll)
        drop = _carry_to("right", "bowl_a", lambda w: (b[0], b[1], _T + self.DROP + com), yaw, 0.0, roll)

        def then(offset: Sequence[float], grip: float, roll_: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                return (self._scripts["right"].pose[0] + np.asarray(offset, dtype=np.float64), yaw, grip, roll_)
            return goal

        g = 0.045  # open across the 7 mm wall: 1.9 cm clear a side (wider, the inner finger meets the floor)
        return {"right": [
            Move(1.2, (grasp + [0, 0, 0.06], yaw, g, roll)), Move(0.8, (grasp, yaw, g, roll)), Move(0.2),
            Move(0.6, (grasp, yaw, 0.0, roll)), Move(0.2),
            Move(0.8, (grasp + [0, 0, self.CARRY + 0.01], yaw, 0.0, roll)),
            Move(1.2, goal=over), Move(0.8, goal=drop), Move(0.2),
            Move(0.5, goal=then((0, 0, 0), 0.05, roll)), Move(0.5, goal=then(back, 0.05, roll)),
            Move(0.3, goal=then((0, 0, 0.03), 0.05, 0.0)),
            Move(1.2, joints=_ready_joints())]}

    def stages(self):
        def bowls(f: Frame) -> tuple[np.ndarray, np.ndarray, float]:
            (a, orn), (b, _) = f.objects["bowl_a"], f.objects["bowl_b"]
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(_axis(orn, 2)[2])))))
            return np.asarray(a), np.asarray(b), tilt

        def lifted(f: Frame) -> bool:  # level-ish: a bowl tipped onto its side by a finger raises its centre too
            a, _, tilt = bowls(f)
            return a[2] > _T + 0.03 and np.linalg.norm(f.tcp["right"] - a) < 0.09 and tilt < 30

        def above(f: Frame) -> bool:
            a, b, _ = bowls(f)
            return np.hypot(*(a[:2] - b[:2])) < 0.025 and a[2] > b[2] + 0.03

        def stacked(f: Frame) -> bool:
            a, b, tilt = bowls(f)
            return np.hypot(*(a[:2] - b[:2])) < 0.02 and b[2] + 0.004 < a[2] < b[2] + 0.03 and tilt < 20

        def released(f: Frame) -> bool:
            a, _, _ = bowls(f)
            return stacked(f) and f.gripper("right") > 0.03 and f.tcp["right"][2] > a[2] + 0.08

        return (Stage("grasp_lift", 25, lifted,
                      "small bowl lifted > 3 cm off the table at the right tcp, tilted < 30 deg"),
                Stage("above", 20, above, "small bowl carried over the big one (< 2.5 cm off-centre)"),
                Stage("stacked", 40, stacked,
                      "small bowl resting in the big one, upright (< 20 deg), < 2 cm off-centre"),
                Stage("release", 15, released, "still stacked, gripper open, tcp > 8 cm above the small bowl's base"))


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """v turned by `angle` about the unit `axis` (Rodrigues)."""
    c, s_ = math.cos(angle), math.sin(angle)
    return v * c + np.cross(axis, v) * s_ + axis * float(axis @ v) * (1 - c)


def _local_to_world(pos: np.ndarray, yaw: float, local: Sequence[float]) -> np.ndarray:
    c, s_ = math.cos(yaw), math.sin(yaw)
    x, y, z = local
    return np.asarray(pos, dtype=np.float64) + [c * x - s_ * y, s_ * x + c * y, z]


@dataclass(frozen=True)
class _Hinge:
    """A folding plate of a fold asset, in the asset's frame: its hinge line (a point and the axis, positive
    angles fold), the swivel's axis point on its free edge at angle 0 (slide at 0), the joint's and the flap
    part's names; the swivel rides on the plate's `prefix`slide, along the plate's outward direction."""

    joint: str
    part: str
    point: tuple[float, float, float]
    axis: tuple[float, float, float]
    swivel: tuple[float, float, float]

    @property
    def slide(self) -> str:
        return self.joint.replace("hinge", "slide")

    def world(self, frame_or_world, obj: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(hinge point, unit axis, swivel point at angle 0 where the slide is now) in the world, from the
        object's base pose."""
        pos, orn = _objects(frame_or_world)[obj]
        yaw = _yaw_of(orn)
        h = _local_to_world(pos, yaw, self.point)
        a = _local_to_world(np.zeros(3), yaw, self.axis)
        out = np.array(self.swivel[:2]) - self.point[:2]
        out = out / np.linalg.norm(out)
        s_ = _joint_values(frame_or_world).get(f"{obj}.{self.slide}", 0.0)
        return h, a, _local_to_world(pos, yaw, (self.swivel[0] + s_ * out[0], self.swivel[1] + s_ * out[1],
                                                self.swivel[2]))

    def swivel_at(self, frame: Frame, obj: str) -> np.ndarray:
        """Where the swivel (the grip's foot) is now, from the hinge's angle and the slide."""
        h, a, j0 = self.world(frame, obj)
        return h + _rotate(j0 - h, a, frame.joints[f"{obj}.{self.joint}"])


def _joint_values(frame_or_world) -> Mapping[str, float]:
    return frame_or_world.joints if isinstance(frame_or_world, Frame) else frame_or_world.object_joints()


#: The fingertips this far above the swivel's axis when holding a grip (the tab stands 4 cm above it).
_GRIP_TIP = 0.008
_GRIP_TCP = _GRIP_TIP + TIP_BELOW_TCP


def _fold_moves(task: Task, obj: str, hinge: _Hinge, arm: str, fold_s: float, *, lead: float = 0.0,
                wait: float = 0.0, yaw: float | None = None, away: Sequence[float] | None = None) -> list[Move]:
    """Reach the grip, close on it, carry it round the hinge from angle 0 to pi in `fold_s` seconds (the tcp
    on the half circle the swivel runs on, pointing down), let go, lift off and return to READY_POSE.
    `lead` waits before reaching, `wait` after the grasp (to let the other arm go first); `away` (a world
    offset) takes the tcp out of the other arm's way as it lifts off."""
    def at(theta: float, grip: float) -> Callable[[BimanualWorld], Pose]:
        def goal(w: BimanualWorld) -> Pose:
            h, a, j0 = hinge.world(w, obj)
            g_yaw = _yaw_of(_objects(w)[obj][1]) if yaw is None else yaw
            return (h + _rotate(j0 - h, a, theta) + [0, 0, _GRIP_TCP], g_yaw, grip)
        return goal

    def fold(w: BimanualWorld) -> Callable[[float], Pose]:
        h, a, j0 = hinge.world(w, obj)
        g_yaw = _yaw_of(_objects(w)[obj][1]) if yaw is None else yaw
        return lambda s: (h + _rotate(j0 - h, a, math.pi * s) + [0, 0, _GRIP_TCP], g_yaw, 0.0)

    def lifted(dz: float, side: Sequence[float] | None = None) -> Callable[[BimanualWorld], Pose]:
        def goal(w: BimanualWorld) -> Pose:
            pos, y, g, r = task._scripts[arm].pose
            return (pos + [0, 0, dz] + (np.zeros(3) if side is None else np.asarray(side, dtype=np.float64)),
                    y, 0.045, r)
        return goal

    moves = [Move(lead)] if lead > 0 else []
    above = at(0.0, 0.045)
    moves += [Move(1.2, goal=lambda w: (above(w)[0] + [0, 0, 0.05],) + above(w)[1:]), Move(0.7, goal=above),
              Move(0.2), Move(0.5, goal=at(0.0, 0.0)), Move(0.2 + wait),
              Move(fold_s, path=fold), Move(0.3), Move(0.4, goal=at(math.pi, 0.045)),
              *([Move(0.6, goal=lifted(0.06))] if away is None else
                # straight up until the fingertips clear the tab's top, then aside (a diagonal dragged the tab)
                [Move(0.3, goal=lifted(0.05)), Move(0.4, goal=lifted(0.01, away))]),
              Move(1.2, joints=_ready_joints())]
    return moves


def _fold_stages(obj: str, hinges: Sequence[tuple[str, _Hinge]]) -> dict[str, Callable[[Frame], bool]]:
    """Per arm: 'lifted', 'past_vertical', 'folded', 'clear' checks of its plate."""
    out: dict[str, Callable[[Frame], bool]] = {}
    for arm, hinge in hinges:
        key = f"{obj}.{hinge.joint}"

        def lifted(f: Frame, key=key, hinge=hinge, arm=arm) -> bool:
            near = np.linalg.norm(f.tcp[arm] - hinge.swivel_at(f, obj) - [0, 0, _GRIP_TCP]) < 0.03
            return f.joints[key] > 0.3 and near

        def past_vertical(f: Frame, key=key) -> bool:
            return f.joints[key] > math.pi / 2

        def folded(f: Frame, key=key) -> bool:
            return f.joints[key] > math.pi - 0.1

        def clear(f: Frame, key=key, hinge=hinge, arm=arm) -> bool:
            return (folded(f) and f.gripper(arm) > 0.03
                    and np.linalg.norm(f.tcp[arm] - hinge.swivel_at(f, obj)) > 0.07)

        for name, fn in (("lifted", lifted), ("past_vertical", past_vertical), ("folded", folded), ("clear", clear)):
            out[f"{arm}_{name}"] = fn
    return out


class FoldTowel(Task):
    """Single-arm: the right arm takes the grip on the towel's free edge (the half nearer the arm), carries it
    up and over the hinge on a half circle away from the arm, lays the half down on the other, lets go."""

    name, scene, single_arm = "fold_towel", "fold_towel", True
    horizon = 270  # 9 s
    description = "right arm folds the towel's near half over onto its far half by the edge's grip; left at ready"
    HINGE = _Hinge("hinge", "towel_flap", (0.0, 0.0, FOLD_THICKNESS), (0.0, 1.0, 0.0),
                   (-(TOWEL[0] + GRIP_GAP), 0.0, FOLD_THICKNESS / 2))

    def _plan(self, world):
        return {"right": _fold_moves(self, "towel", self.HINGE, "right", 3.0)}

    def stages(self):
        c = _fold_stages("towel", [("right", self.HINGE)])
        return (Stage("grasp_lift", 20, c["right_lifted"], "flap lifted > 17 deg by its grip in the right gripper"),
                Stage("past_vertical", 25, c["right_past_vertical"], "flap carried past vertical"),
                Stage("folded", 35, c["right_folded"], "flap folded flat onto the other half (> 174 deg)"),
                Stage("release", 20, c["right_clear"], "still folded, gripper open, tcp > 7 cm from the grip's foot"))


class FoldTShirt(Task):
    """Bimanual: each arm takes the grip on its sleeve's edge; the right folds its sleeve over the torso first,
    lets go and lifts off to its side; the left follows (the two grips end a centimetre apart)."""

    name, scene, single_arm = "fold_tshirt", "fold_tshirt", False
    horizon = 330  # 11 s
    description = "both arms fold the T-shirt's sleeves in over its torso by their grips, right first, then left"
    _TY = TSHIRT_TORSO[1] / 2
    _OUT = TSHIRT_TORSO[1] / 2 + TSHIRT_SLEEVE[0] + GRIP_GAP
    HINGES = {"left": _Hinge("left_hinge", "tshirt_left_flap", (0.0, _TY, FOLD_THICKNESS), (1.0, 0.0, 0.0),
                             (0.0, _OUT, FOLD_THICKNESS / 2)),
              "right": _Hinge("right_hinge", "tshirt_right_flap", (0.0, -_TY, FOLD_THICKNESS), (-1.0, 0.0, 0.0),
                              (0.0, -_OUT, FOLD_THICKNESS / 2))}

    def _plan(self, world):
        # the right arm, done first, lifts off towards its own side before the left one comes over the middle
        return {"right": _fold_moves(self, "tshirt", self.HINGES["right"], "right", 2.5, away=(0.0, -0.12, 0.0)),
                "left": _fold_moves(self, "tshirt", self.HINGES["left"], "left", 2.5, wait=3.0)}

    def stages(self):
        c = _fold_stages("tshirt", list(self.HINGES.items()))

        def held(f: Frame) -> bool:
            return all(f.gripper(arm) < 0.02 and np.linalg.norm(
                f.tcp[arm] - h.swivel_at(f, "tshirt") - [0, 0, _GRIP_TCP]) < 0.03 for arm, h in self.HINGES.items())

        def both(f: Frame) -> bool:
            return c["right_folded"](f) and c["left_folded"](f)

        return (Stage("grasp", 20, held, "both sleeves' grips closed on, each in its arm's gripper"),
                Stage("right_folded", 25, c["right_folded"], "right sleeve folded flat over the torso (> 174 deg)"),
                Stage("left_folded", 35, both, "left sleeve folded too, the right one still folded"),
                Stage("release", 20, lambda f: c["right_clear"](f) and c["left_clear"](f),
                      "both folded, both grippers open and > 7 cm from the grips' feet"))


class PlaceFruits(Task):
    """Bimanual: each arm picks the fruit in front of it; the right puts the orange in the basket's -y half and
    backs off, then the left puts the apple in the +y half; both return to READY_POSE."""

    name, scene, single_arm = "place_fruits", "place_fruits", False
    horizon = 330  # 11 s
    description = "both arms pick a fruit each and place them in the basket, right then left"
    BASKET_SCALE = 1.3
    RIM = BOWL_HEIGHT * 1.3  # the basket's rim above the table
    OFFSET = 0.035  # each fruit's drop point from the basket's centre, towards its arm

    def _plan(self, world):
        def fruit_at(name: str, arm: str, dz: float, grip: float) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                c = w.object_poses()[name][0]
                return (np.array([c[0], c[1], c[2] + dz]), _facing(arm, c[:2]), grip)
            return goal

        def basket_at(arm: str, radius: float, grip: float, dz: float = 0.0) -> Callable[[BimanualWorld], Pose]:
            side = 1.0 if arm == "left" else -1.0

            def goal(w: BimanualWorld) -> Pose:
                b = w.object_poses()["basket"][0]
                xy = np.array([b[0], b[1] + side * self.OFFSET])
                # the fruit's centre above the rim by 1.5 cm + the fingertips' drop below the centre
                return (np.array([xy[0], xy[1], _T + self.RIM + radius + 0.01 + dz]), _facing(arm, xy), grip)
            return goal

        def script(arm: str, fruit: str, radius: float, wait: float) -> list[Move]:
            hold = 0.02
            return [Move(1.2, goal=fruit_at(fruit, arm, 0.07, 0.07)),
                    Move(0.8, goal=fruit_at(fruit, arm, 0.0, 0.07)), Move(0.2),
                    Move(0.6, goal=fruit_at(fruit, arm, 0.0, hold)), Move(0.2),
                    Move(0.8, goal=fruit_at(fruit, arm, 0.12, hold)), Move(wait),
                    Move(1.4, goal=basket_at(arm, radius, hold, 0.03)), Move(0.6, goal=basket_at(arm, radius, hold)),
                    Move(0.2), Move(0.4, goal=basket_at(arm, radius, 0.06)),
                    Move(0.6, goal=basket_at(arm, radius, 0.06, 0.08)), Move(1.2, joints=_ready_joints())]

        return {"right": script("right", "orange", ORANGE_RADIUS, 0.1),
                "left": script("left", "apple", APPLE_RADIUS, 2.6)}

    def stages(self):
        fruits = (("orange", ORANGE_RADIUS, "right"), ("apple", APPLE_RADIUS, "left"))

        def lifted(f: Frame) -> bool:
            return all(f.objects[n][0][2] > _T + r + 0.03 for n, r, _ in fruits)

        def inside(f: Frame, name: str, radius: float) -> bool:
            c, b = f.objects[name][0], f.objects["basket"][0]
            return np.hypot(*(c[:2] - b[:2])) < 0.065 and c[2] - radius < b[2] + 0.03

        def clear(f: Frame) -> bool:
            return all(inside(f, n, r) and f.gripper(arm) > 0.05 and np.linalg.norm(f.tcp[arm] - f.objects[n][0]) > 0.08
                       for n, r, arm in fruits)

        return (Stage("grasp_lift", 20, lifted, "both fruits lifted > 3 cm off the table at once"),
                Stage("orange_in", 30, lambda f: inside(f, "orange", ORANGE_RADIUS),
                      "orange resting in the basket (< 6.5 cm off-centre, < 3 cm over its floor)"),
                Stage("both_in", 30, lambda f: inside(f, "orange", ORANGE_RADIUS) and inside(f, "apple", APPLE_RADIUS),
                      "the apple in the basket too"),
                Stage("release", 20, clear, "both in, both grippers open, each tcp > 8 cm from its fruit"))


class CookBread(Task):
    """Bimanual: the left arm, its wrist turned a quarter turn, pinches the standing slice across its faces at
    its centre, carries it over the toaster, turns it along the slot, lowers its bottom into the slot and lets
    it drop in; then the right arm pushes the toaster's lever down with closed fingers; both return to READY_POSE."""

    name, scene, single_arm = "cook_bread", "cook_bread", False
    horizon = 330  # 11 s
    description = "left arm drops the bread slice into the toaster's slot, then the right arm pushes the lever down"
    HOLD = BREAD[2] / 2  # the tcp at the slice's centre: pinched through its centre of mass, it does not swing
    CLEAR = 0.02  # the slice's bottom above the toaster's top while carried
    INTO = 0.012  # the slice's bottom this far into the slot when let go (the fingertips 3 mm above the top)
    LEVER_DOWN = 0.025  # counts as pressed (travel 0.035)
    PRESS_OUT = 0.028  # where the fingers press the knob: this far out from the toaster's -y face (knob: 4.5 cm)

    def _plan(self, world):
        objects = world.object_poses()
        bread, b_orn = objects["bread"]
        toaster = objects["toaster"][0]
        half = BREAD[2] / 2
        b_yaw = _yaw_of(b_orn)
        grasp = np.asarray(bread) + [0, 0, half - self.HOLD]
        top = _T + TOASTER[2]
        g_open, g_hold, g_let = 0.05, 0.0, 0.05
        b_yaw = _wrap(b_yaw - math.pi / 2)  # the fingers close across the slice's faces (its local x)
        slot_yaw = -math.pi / 2  # the slot runs along y: the fingers close along x
        over_c = np.array([toaster[0], toaster[1], top + self.CLEAR + half])  # the slice's centre over the slot
        into_c = over_c - [0, 0, self.CLEAR + self.INTO]
        # the slice sits in the pinch wherever the fingers left it (up to 1 cm off along the closing direction):
        # carry the slice, not the tcp, over the slot; the fingertips stay 3 mm above the toaster's top
        tips_clear = top + 0.003 + TIP_BELOW_TCP
        over = _carry_to("left", "bread", lambda w: over_c, slot_yaw, g_hold)
        into = _carry_to("left", "bread", lambda w: into_c, slot_yaw, g_hold, min_z=tips_clear)

        def let(grip: float, dz: float = 0.0) -> Callable[[BimanualWorld], Pose]:
            def goal(w: BimanualWorld) -> Pose:
                pos, yaw, _, _ = self._scripts["left"].pose
                return (pos + [0, 0, dz], yaw, grip)
            return goal

        ready_tcp = world.link_pose("left", "tcp")[0]
        lift = grasp + [0, 0, over_c[2] + self.HOLD - half - grasp[2]]
        left = [Move(0.5, (ready_tcp + [0, 0, 0.05], 0.0, g_open)),  # up first: the slice is taller than the fingertips
                Move(1.0, (grasp + [0, 0, 0.05], b_yaw, g_open)), Move(0.7, (grasp, b_yaw, g_open)), Move(0.2),
                Move(0.5, (grasp, b_yaw, g_hold)), Move(0.2),
                Move(0.9, (lift, b_yaw, g_hold)),
                Move(1.3, goal=over), Move(0.7, goal=into), Move(0.2),
                Move(0.4, goal=let(g_let)), Move(0.8, goal=let(g_let, 0.09)),
                Move(1.2, joints=_ready_joints())]
        # the closed fingers press the knob's outer half, 2.8 cm out from the toaster's face (1.4 cm clear of it)
        knob = _local_to_world(toaster, 0.0,
                               (0.0, -(TOASTER[1] / 2 + self.PRESS_OUT), LEVER_TOP_Z + TOASTER_LEVER[2] / 2))
        yaw = _facing("right", knob[:2])
        above = knob + [0, 0, TIP_BELOW_TCP + 0.04]
        press = knob + [0, 0, TIP_BELOW_TCP - LEVER_TRAVEL - 0.002]
        right = [Move(4.6), Move(1.3, (above, yaw, 0.0)), Move(0.3), Move(1.0, (press, yaw, 0.0)), Move(0.3),
                 Move(0.8, (above + [0, 0, 0.03], yaw, 0.0)), Move(1.2, joints=_ready_joints())]
        return {"left": left, "right": right}

    def stages(self):
        def bread(f: Frame) -> tuple[np.ndarray, float]:
            pos, orn = f.objects["bread"]
            tilt = math.degrees(math.acos(max(-1.0, min(1.0, float(_axis(orn, 2)[2])))))
            return np.asarray(pos), tilt

        def lifted(f: Frame) -> bool:
            c, _ = bread(f)
            return c[2] - BREAD[2] / 2 > _T + 0.03

        def in_slot(f: Frame) -> bool:
            (c, tilt), t = bread(f), f.objects["toaster"][0]
            return (abs(c[0] - t[0]) < 0.015 and abs(c[1] - t[1]) < 0.03 and tilt < 20
                    and c[2] - BREAD[2] / 2 < t[2] + TOASTER_SLOT[2] + 0.01)

        def lever(f: Frame) -> bool:
            return in_slot(f) and f.joints["toaster.lever_joint"] < -self.LEVER_DOWN

        def clear(f: Frame) -> bool:
            c = f.objects["bread"][0]
            return lever(f) and f.gripper("left") > 0.04 and all(np.linalg.norm(f.tcp[a] - c) > 0.10 for a in ARMS)

        return (Stage("grasp_lift", 20, lifted, "slice lifted > 3 cm off the table"),
                Stage("in_slot", 35, in_slot, "slice down in the slot, upright (< 20 deg)"),
                Stage("lever_down", 30, lever,
                      f"lever pushed down >= {self.LEVER_DOWN * 100:g} cm, the slice in the slot"),
                Stage("release", 15, clear,
                      "still in, lever down, left gripper open, both tcps > 10 cm from the slice"))


class PackBag(Task):
    """Bimanual: the right arm takes the fin on the bag's flap and lifts the flap 60 deg about its hinge, the
    wrist rolling with it (the fin is rigid), and holds it there; the left arm picks the item and drops it into
    the uncovered half of the opening; the right arm lowers the flap shut, lets go, and both retreat."""

    name, scene, single_arm = "pack_bag", "pack_bag", False
    horizon = 390  # 13 s
    description = "right arm holds the bag's flap open (wrist rolled 60 deg), left drops the item in, right closes it"
    OPEN = math.radians(60)
    FIN_TCP = 0.02  # the tcp this far above the flap along the fin (the fingertips 5 mm above the flap)
    IS_OPEN = math.radians(45)
    IS_SHUT = 0.1

    def _flap_tcp(self, world_or_frame, theta: float) -> np.ndarray:
        """The right tcp on the fin with the flap at `theta`."""
        pos, orn = _objects(world_or_frame)["bag"]
        yaw = _yaw_of(orn)
        hinge = _local_to_world(pos, yaw, (0.0, -BAG[1] / 2, BAG[2]))
        axis = _local_to_world(np.zeros(3), yaw, (1.0, 0.0, 0.0))
        grip = _local_to_world(np.zeros(3), yaw, (0.0, BAG[1] - BAG_FIN[1] / 2, BAG_FLAP_T + self.FIN_TCP))
        return hinge + _rotate(grip, axis, theta)

    def _plan(self, world):
        objects = world.object_poses()
        yaw = _yaw_of(objects["bag"][1])

        def flap_path(theta0: float, theta1: float) -> Callable[[BimanualWorld], Callable[[float], Pose]]:
            def make(w: BimanualWorld) -> Callable[[float], Pose]:
                def at(s_: float) -> Pose:
                    theta = theta0 + s_ * (theta1 - theta0)
                    return (self._flap_tcp(w, theta), yaw, 0.0, theta)
                return at
            return make

        fin = self._flap_tcp(world, 0.0)
        ready_r = world.link_pose("right", "tcp")[0]
        g_fin = 0.05  # open across the 2 cm fin: 1.5 cm clear a side
        right = [Move(0.6, (ready_r + [0, 0, fin[2] + 0.05 - ready_r[2]], 0.0, g_fin)),
                 Move(1.0, (fin + [0, 0, 0.05], yaw, g_fin)), Move(0.6, (fin, yaw, g_fin)), Move(0.2),
                 Move(0.5, (fin, yaw, 0.0)), Move(0.2),
                 Move(2.0, path=flap_path(0.0, self.OPEN)),  # ends at 5.1 s
                 Move(3.1),  # holds while the left arm drops the item in and lifts off
                 Move(2.0, path=flap_path(self.OPEN, 0.0)), Move(0.2),
                 Move(0.4, (fin, yaw, g_fin)), Move(0.6, (fin + [0, 0, 0.06], yaw, g_fin)),
                 Move(1.2, joints=_ready_joints())]

        item, i_orn = objects["item"]
        facing = _facing("left", item[:2])
        quarter = math.pi / 2  # the cube can be pinched on any pair of faces: take the one nearest facing - 90 deg
        i_yaw = _yaw_of(i_orn)
        g_yaw = i_yaw + quarter * round(_wrap(facing - quarter - i_yaw) / quarter)
        bag = objects["bag"][0]
        drop_xy = _local_to_world(bag, yaw, (0.0, BAG[1] / 4, 0.0))[:2]  # the middle of the uncovered half
        drop = np.array([drop_xy[0], drop_xy[1], _T + BAG[2] + 0.01 + CUBE / 2])
        ready_l = world.link_pose("left", "tcp")[0]
        left = [Move(0.5, (ready_l + [0, 0, 0.04], 0.0, 0.07)),
                Move(1.0, (np.asarray(item) + [0, 0, 0.06], g_yaw, 0.07)), Move(0.7, (np.asarray(item), g_yaw, 0.07)),
                Move(0.2), Move(0.5, (np.asarray(item), g_yaw, 0.0)), Move(0.2),
                Move(0.8, (np.asarray(item) + [0, 0, 0.12], g_yaw, 0.0)), Move(1.2),  # ready at 5.1 s
                Move(1.3, (drop + [0, 0, 0.05], -quarter, 0.0)), Move(0.6, (drop, -quarter, 0.0)), Move(0.1),
                # let go wide open: a cube turned in the fingers wedges them 5.5 cm apart
                Move(0.4, (drop, -quarter, 0.07)), Move(0.6, (drop + [0, 0, 0.08], -quarter, 0.07)),
                Move(1.2, joints=_ready_joints())]
        return {"left": left, "right": right}

    def stages(self):
        def flap(f: Frame) -> float:
            return f.joints["bag.flap_hinge"]

        def opened(f: Frame) -> bool:
            return flap(f) > self.IS_OPEN

        def in_bag(f: Frame) -> bool:
            (c, _), (b, orn) = f.objects["item"], f.objects["bag"]
            d = np.asarray(c) - b
            yaw = _yaw_of(orn)
            lx = math.cos(yaw) * d[0] + math.sin(yaw) * d[1]
            ly = -math.sin(yaw) * d[0] + math.cos(yaw) * d[1]
            inner = (BAG[0] / 2 - BAG_WALL, BAG[1] / 2 - BAG_WALL)
            return abs(lx) < inner[0] and abs(ly) < inner[1] and d[2] < BAG[2] - CUBE / 2

        def shut(f: Frame) -> bool:
            return in_bag(f) and flap(f) < self.IS_SHUT

        def clear(f: Frame) -> bool:
            return (shut(f) and f.gripper("right") > 0.03
                    and np.linalg.norm(f.tcp["right"] - self._flap_tcp(f, flap(f))) > 0.05)

        return (Stage("open", 20, opened, "flap lifted > 45 deg by its fin"),
                Stage("in_bag", 35, in_bag, "item inside the bag, below its rim"),
                Stage("closed", 30, shut, "flap lowered shut (< 6 deg) over the item"),
                Stage("release", 15, clear, "still shut, right gripper open and > 5 cm from the fin"))


#: The suite: name -> task class.
#: The paper's five single-arm tasks, then its five bimanual ones (each in Stream 1's order).
TASKS: dict[str, type[Task]] = {t.name: t for t in (StackBowls, HangCup, PressButton, FoldTowel, PushBox,
                                                     CookBread, PlaceCola, PlaceFruits, FoldTShirt, PackBag)}


def get_task(name: str) -> Task:
    """A fresh task by name: a benchmark task (TASKS) or a pretraining motion (sim_bridge.pretraining)."""
    from .pretraining import PRETRAINING_TASKS

    if name in TASKS:
        return TASKS[name]()
    if name in PRETRAINING_TASKS:
        return PRETRAINING_TASKS[name]()
    raise TaskError(f"unknown task {name!r}; tasks are {sorted(TASKS)} (pretraining: {sorted(PRETRAINING_TASKS)})")


# -- the control loop ---------------------------------------------------------------------------------------
Controller = Callable[[dict], np.ndarray]


def expert_controller(task: Task, world: BimanualWorld) -> Controller:
    """The task's scripted expert as a controller (it looks at the world, not only the observation)."""
    return lambda obs: task.expert(world)


def hold_controller(obs: dict) -> np.ndarray:
    """Do nothing: command the measured position (the arms hold still)."""
    return np.asarray(obs["q"], dtype=np.float64).copy()


def ready_controller(obs: dict) -> np.ndarray:
    """Do nothing: command READY_POSE for both arms."""
    return _READY14.copy()


@dataclass
class Trajectory:
    """One rollout. Control step k: `q[k]` measured at t_k (`times[k]`), `targets[k]` the clamped targets sent
    then; `q` and `times` have one more row, the state at the end. With record_states, `states` (N, 3, 14:
    position, velocity, effort) at every physics step, `state_steps` their step numbers (0 = reset)."""

    task: str
    seed: int
    single_arm: bool
    times: np.ndarray
    q: np.ndarray
    targets: np.ndarray
    frames: list[Frame]
    score: float
    stages: list[tuple[str, float]]
    clamped: int = 0
    states: np.ndarray | None = None
    state_steps: np.ndarray | None = None
    images: list[dict[str, np.ndarray]] = field(default_factory=list)

    @property
    def steps(self) -> int:
        return len(self.targets)


def _joint_state14(world: BimanualWorld) -> np.ndarray:
    parts = [world.joint_state(arm) for arm in ARMS]
    return np.stack([np.concatenate([p[i] for p in parts]) for i in range(3)])


def rollout(world: BimanualWorld, task: Task, seed: int, controller: Controller, *,
            horizon: int | None = None, record_states: bool = False,
            cameras: Sequence[str] = (), stop_at_full_score: bool = False) -> tuple[float, Trajectory]:
    """Reset the world for `task` from `seed` and run `controller` for the task's horizon (or `horizon`)
    control steps. The observation is {'q': (14,) measured positions, 't': sim time, 'step': k} plus 'images'
    (camera -> RGB array) when `cameras` are named. With `stop_at_full_score` the episode ends at the first
    frame where the rubric reaches 100 (it only rises, so the score is final; evaluation saves the rest).
    Returns (score, trajectory)."""
    task.reset(world, seed)
    steps = task.horizon if horizon is None else int(horizon)
    rubric = task.rubric()
    times, qs, targets, frames, images = [], [], [], [], []
    states: list[np.ndarray] = []
    clamped = 0
    if record_states:
        states.append(_joint_state14(world))
    for k in range(steps):
        frame = task.observe(world)
        rubric.update(frame)
        if stop_at_full_score and rubric.score >= 100.0:
            break
        frames.append(frame)
        obs: dict = {"q": frame.q.copy(), "t": world.sim_time, "step": k}
        if cameras:
            obs["images"] = {cam: world.render(cam) for cam in cameras}
            images.append(obs["images"])
        target = np.asarray(controller(obs), dtype=np.float64)
        if target.shape != (14,) or not np.all(np.isfinite(target)):
            raise TaskError(f"{task.name}: the controller must return 14 finite joint targets, got "
                            f"shape {target.shape}" + ("" if target.shape != (14,) else " with non-finite values"))
        if task.single_arm:
            target = np.concatenate([READY_POSE, target[7:]])
        sent = []
        for i, arm in enumerate(ARMS):
            values, n = world.set_joint_targets(arm, target[7 * i:7 * i + 7])
            sent.append(values)
            clamped += n
        times.append(world.sim_time)
        qs.append(frame.q)
        targets.append(np.concatenate(sent))
        while world.steps < control_step(k + 1):
            world.step()
            if record_states:
                states.append(_joint_state14(world))
    final = task.observe(world)
    rubric.update(final)
    frames.append(final)
    times.append(world.sim_time)
    qs.append(final.q)
    traj = Trajectory(task.name, int(seed), task.single_arm, np.array(times), np.array(qs), np.array(targets),
                      frames, rubric.score, list(rubric.reached), clamped,
                      np.array(states) if record_states else None,
                      np.arange(len(states)) if record_states else None, images)
    return rubric.score, traj
