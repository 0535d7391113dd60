"""Geometry the experts share: object axes and rotations, yaw, the grasp offset of a held object and carrying
it to a goal (`_carry_to`), points in an object's frame, hinge angles."""

from __future__ import annotations

import math
from typing import Callable, Mapping, Sequence

import numpy as np

from ..world import BimanualWorld
from .base import Frame, Pose, tool_orientation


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


def _rotate(v: np.ndarray, axis: np.ndarray, angle: float) -> np.ndarray:
    """v turned by `angle` about the unit `axis` (Rodrigues)."""
    c, s_ = math.cos(angle), math.sin(angle)
    return v * c + np.cross(axis, v) * s_ + axis * float(axis @ v) * (1 - c)


def _local_to_world(pos: np.ndarray, yaw: float, local: Sequence[float]) -> np.ndarray:
    c, s_ = math.cos(yaw), math.sin(yaw)
    x, y, z = local
    return np.asarray(pos, dtype=np.float64) + [c * x - s_ * y, s_ * x + c * y, z]


def _joint_values(frame_or_world) -> Mapping[str, float]:
    return frame_or_world.joints if isinstance(frame_or_world, Frame) else frame_or_world.object_joints()
