"""Tasks of contact without grasping: press_button (a few centimetres of the right arm, a fixed wrist) and
push_box (the wrist turned a quarter turn)."""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from ..assets_gen import BUTTON_BASE, BUTTON_CAP, FINGER
from ..world import BUTTON_PRESSED_DEPTH, BimanualWorld
from .base import _T, TIP_BELOW_TCP, Frame, Move, Pose, Stage, Task, _facing, _ready_joints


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
