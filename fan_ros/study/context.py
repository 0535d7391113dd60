"""The study policy's context features: what the simulator knows that a camera would show.

Layout (CONTEXT_DIM = 6 + SLOT_DIMS * MAX_OBJECTS + 1), positions in metres x POSITION_SCALE:
- the left and right tool-centre-point positions relative to WORKSPACE_ORIGIN (forward kinematics of the
  measured joints, as a robot computes them);
- for each of MAX_OBJECTS slots, in the order sim_bridge.scenes.observed_objects gives (objects, then their
  moving parts), the position relative to WORKSPACE_ORIGIN, the orientation quaternion (xyzw), and the
  position relative to the left and to the right tcp; unused slots are zeros;
- the episode phase k / horizon in [0, 1].
The tcp-relative positions give a small network "object minus gripper" directly instead of making it learn
forward kinematics and a subtraction from 40 demonstrations; the phase disambiguates states a task passes
through twice (pressing and releasing a button look the same otherwise). Measured on press_button (regression
head, 40 demos, seeds seen in training): state alone 0/100, + object poses 25, + phase 100; on unseen seeds,
without the tcp 50, with it 92.5.
"""

from __future__ import annotations

from typing import Mapping, Sequence

import numpy as np

from ..core.errors import DimensionError

__all__ = ["MAX_OBJECTS", "CONTEXT_DIM", "CONTEXT_LAYOUT", "WORKSPACE_ORIGIN", "POSITION_SCALE", "context_row",
           "context_rows"]

MAX_OBJECTS = 4
TCP_DIMS = 6
SLOT_DIMS = 3 + 4 + 6
CONTEXT_DIM = TCP_DIMS + SLOT_DIMS * MAX_OBJECTS + 1
CONTEXT_LAYOUT = (f"(m x 5) left, right tcp - workspace origin; {MAX_OBJECTS} x (object - workspace origin, quaternion "
                  "xyzw, object - left tcp, object - right tcp) in observed_objects order; phase k/horizon")
#: Subtracted from positions so the features are centred near zero (the table top, in front of the arms).
WORKSPACE_ORIGIN = np.array([0.35, 0.0, 0.75])
#: Positions are in metres times this: the workspace's +-0.3 m become about +-1.5, a network's comfortable range.
POSITION_SCALE = 5.0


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
    rows[:, :TCP_DIMS] = POSITION_SCALE * (tcp - WORKSPACE_ORIGIN).reshape(len(tcp), TCP_DIMS)
    for slot in range(poses.shape[1]):
        start = TCP_DIMS + SLOT_DIMS * slot
        position = poses[:, slot, :3]
        rows[:, start:start + 3] = POSITION_SCALE * (position - WORKSPACE_ORIGIN)
        rows[:, start + 3:start + 7] = poses[:, slot, 3:]
        rows[:, start + 7:start + 10] = POSITION_SCALE * (position - tcp[:, 0])
        rows[:, start + 10:start + 13] = POSITION_SCALE * (position - tcp[:, 1])
    rows[:, -1] = np.minimum(1.0, (first_step + np.arange(len(poses))) / max(horizon, 1))
    return rows
