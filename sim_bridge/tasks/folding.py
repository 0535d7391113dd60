"""Folding tasks: deformables as hinged plates (`_Hinge`), folded by dragging a plate's edge round its hinge:
fold_towel and fold_tshirt."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from ..assets_gen import FOLD_THICKNESS, GRIP_GAP, TOWEL, TSHIRT_SLEEVE, TSHIRT_TORSO
from ..world import BimanualWorld
from .base import TIP_BELOW_TCP, Frame, Move, Pose, Stage, Task, _ready_joints
from .geometry import _joint_values, _local_to_world, _objects, _rotate, _yaw_of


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
