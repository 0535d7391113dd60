"""The study policy's context features: what the simulator knows that a camera would show.

Layout (CONTEXT_DIM = 6 + 7 * MAX_OBJECTS + 1): the left and right tool-centre-point positions relative to
WORKSPACE_ORIGIN (m; forward kinematics of the measured joints, as a robot computes them), then for each of
MAX_OBJECTS object slots, in the scene's object order (sim_bridge.scenes.SCENES), the object's position
relative to WORKSPACE_ORIGIN and its orientation quaternion (xyzw), unused slots zeros; then the episode phase
k / horizon in [0, 1]. The tcp lets a small network read "object minus gripper" as a difference instead of
learning forward kinematics; the phase disambiguates states a task passes through twice (pressing and
releasing a button look the same otherwise). Measured on press_button (regression head, 40 demos, seeds seen in
training): state alone 0/100, + object poses 25, + phase 100; on unseen seeds without the tcp 50.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..core.errors import DimensionError

__all__ = ["MAX_OBJECTS", "CONTEXT_DIM", "CONTEXT_LAYOUT", "WORKSPACE_ORIGIN", "context_row", "context_rows"]

MAX_OBJECTS = 4
TCP_DIMS = 6
CONTEXT_DIM = TCP_DIMS + 7 * MAX_OBJECTS + 1
CONTEXT_LAYOUT = (f"left, right tcp xyz - workspace origin [m]; {MAX_OBJECTS} x (object xyz - workspace origin [m], "
                  "quaternion xyzw) in scene order; phase k/horizon")
#: Subtracted from object positions so the features are centred near zero (the table top, in front of the arms).
WORKSPACE_ORIGIN = np.array([0.35, 0.0, 0.75])


def context_row(tcp: Sequence[np.ndarray], objects: Mapping[str, tuple[np.ndarray, np.ndarray]],
                names: Sequence[str], step: int, horizon: int) -> np.ndarray:
    """One row: the (left, right) tcp positions, the named objects' poses (Frame.objects /
    world.object_poses()) and the phase of control step `step`."""
    missing = [n for n in names if n not in objects]
    if missing:
        raise DimensionError(f"objects {missing} missing from the observation (have {sorted(objects)})")
    poses = np.array([[*objects[n][0], *objects[n][1]] for n in names], dtype=np.float64).reshape(1, len(names), 7)
    return context_rows(np.asarray(tcp, dtype=np.float64).reshape(1, 2, 3), poses, horizon, first_step=step)[0]


def context_rows(tcp: np.ndarray, poses: np.ndarray, horizon: int, first_step: int = 0) -> np.ndarray:
    """One episode's (T, 2, 3) tcp positions and (T, n_objects, 7) object positions + quaternions, from
    control step `first_step` on -> (T, CONTEXT_DIM)."""
    tcp, poses = np.asarray(tcp, dtype=np.float64), np.asarray(poses, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[2] != 7 or poses.shape[1] > MAX_OBJECTS:
        raise DimensionError(f"object poses must be (T, <= {MAX_OBJECTS}, 7), got {poses.shape}")
    if tcp.shape != (len(poses), 2, 3):
        raise DimensionError(f"tcp positions must be ({len(poses)}, 2, 3), got {tcp.shape}")
    rows = np.zeros((len(poses), CONTEXT_DIM))
    rows[:, :TCP_DIMS] = (tcp - WORKSPACE_ORIGIN).reshape(len(tcp), TCP_DIMS)
    for slot in range(poses.shape[1]):
        start = TCP_DIMS + 7 * slot
        rows[:, start:start + 3] = poses[:, slot, :3] - WORKSPACE_ORIGIN
        rows[:, start + 3:start + 7] = poses[:, slot, 3:]
    rows[:, -1] = np.minimum(1.0, (first_step + np.arange(len(poses))) / max(horizon, 1))
    return rows
