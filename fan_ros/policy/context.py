"""A policy's context features: the tool centre points, the task's objects and the episode phase.

In the study they come from the simulator (fan_ros.study.evaluate, fan_ros.study.demos); on a robot from
perception, and the `policy` node builds the very same rows from what it subscribes to (fan_ros.core.interfaces):
each object's pose as geometry_msgs/PoseStamped on `perception/<object>/pose` and each arm's tool-centre-point
pose on `<arm>/tcp_pose`, both in the frame `PERCEPTION_FRAME`, and the phase from the time since the episode
started. A checkpoint with context names its objects and horizon in its observation spec.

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
from ..core.interfaces import PERCEPTION_FRAME, object_pose_topic, tcp_pose_topic

__all__ = ["MAX_OBJECTS", "CONTEXT_DIM", "CONTEXT_LAYOUT", "WORKSPACE_ORIGIN", "POSITION_SCALE", "context_row",
           "context_rows", "episode_phases", "PerceivedContext"]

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


def episode_phases(elapsed, horizon: float) -> np.ndarray:
    """The episode phase in [0, 1] of each `elapsed` (control steps or seconds since the episode started) for a
    horizon in the same unit: elapsed / horizon, held at 1 past the horizon."""
    if not horizon > 0:
        raise DimensionError(f"the episode horizon must be > 0, got {horizon}")
    return np.minimum(1.0, np.asarray(elapsed, dtype=np.float64) / horizon)


def context_row(tcp: Sequence[np.ndarray], objects: Mapping[str, tuple[np.ndarray, np.ndarray]],
                names: Sequence[str], phase: float) -> np.ndarray:
    """One row: the (left, right) tcp positions, the named objects' (position, quaternion xyzw) poses
    (Frame.objects, world.object_poses(), or perception) and the episode phase (episode_phases)."""
    missing = [n for n in names if n not in objects]
    if missing:
        raise DimensionError(f"objects {missing} missing from the observation (have {sorted(objects)})")
    poses = np.array([[*objects[n][0], *objects[n][1]] for n in names], dtype=np.float64).reshape(1, len(names), 7)
    return context_rows(np.asarray(tcp, dtype=np.float64).reshape(1, 2, 3), poses, np.array([phase]))[0]


def context_rows(tcp: np.ndarray, poses: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """One episode's (T, 2, 3) tcp positions, (T, n_objects, 7) object positions + quaternions and (T,) phases
    -> (T, CONTEXT_DIM)."""
    tcp, poses, phases = (np.asarray(a, dtype=np.float64) for a in (tcp, poses, phases))
    if poses.ndim != 3 or poses.shape[2] != 7 or poses.shape[1] > MAX_OBJECTS:
        raise DimensionError(f"object poses must be (T, <= {MAX_OBJECTS}, 7), got {poses.shape}")
    if tcp.shape != (len(poses), 2, 3):
        raise DimensionError(f"tcp positions must be ({len(poses)}, 2, 3), got {tcp.shape}")
    if phases.shape != (len(poses),):
        raise DimensionError(f"phases must be ({len(poses)},), got {phases.shape}")
    rows = np.zeros((len(poses), CONTEXT_DIM))
    rows[:, :TCP_DIMS] = POSITION_SCALE * (tcp - WORKSPACE_ORIGIN).reshape(len(tcp), TCP_DIMS)
    for slot in range(poses.shape[1]):
        start = TCP_DIMS + SLOT_DIMS * slot
        position = poses[:, slot, :3]
        rows[:, start:start + 3] = POSITION_SCALE * (position - WORKSPACE_ORIGIN)
        rows[:, start + 3:start + 7] = poses[:, slot, 3:]
        rows[:, start + 7:start + 10] = POSITION_SCALE * (position - tcp[:, 0])
        rows[:, start + 10:start + 13] = POSITION_SCALE * (position - tcp[:, 1])
    rows[:, -1] = phases
    return rows


class PerceivedContext:
    """The context a deployed policy sees, kept from perception messages: the latest pose of each of `objects`
    and of each arm's tcp (position, quaternion xyzw, in PERCEPTION_FRAME) with the time it arrived, and the
    start of the episode. `problem(now)` says why no row can be built (missing or stale, naming the topic);
    `row(clock_now)` builds it with the phase (clock_now - episode start) / horizon_s. Arrival times and `now`
    are seconds of the clock staleness is judged on (steady), `clock_now` of the control clock (sim time)."""

    ARMS = ("left", "right")

    def __init__(self, objects: Sequence[str], horizon_s: float, stale_after_s: float) -> None:
        if not objects:
            raise DimensionError("a perceived context needs at least one object name")
        if len(objects) > MAX_OBJECTS:
            raise DimensionError(f"at most {MAX_OBJECTS} perceived objects fit the context, got {list(objects)}")
        if not horizon_s > 0 or not stale_after_s > 0:
            raise DimensionError(f"horizon_s and stale_after_s must be > 0, got {horizon_s}, {stale_after_s}")
        self.objects, self.horizon_s, self.stale_after_s = tuple(objects), float(horizon_s), float(stale_after_s)
        self.poses: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}  # topic -> (position, quaternion, arrival)
        self.episode_start: float | None = None

    @property
    def topics(self) -> list[str]:
        return [object_pose_topic(n) for n in self.objects] + [tcp_pose_topic(a) for a in self.ARMS]

    def update(self, topic: str, frame_id: str, position: Sequence[float], quaternion: Sequence[float],
               arrival: float) -> None:
        """Keep one pose message; a pose in another frame, non-finite, or with a quaternion far from unit
        length is refused with a DimensionError naming the topic (the previous pose stays)."""
        if topic not in self.topics:
            raise DimensionError(f"{topic}: not one of the perceived topics {self.topics}")
        if frame_id != PERCEPTION_FRAME:
            raise DimensionError(f"{topic}: pose in frame {frame_id!r}; the policy's context is in {PERCEPTION_FRAME!r}")
        position, quaternion = np.asarray(position, dtype=np.float64), np.asarray(quaternion, dtype=np.float64)
        if position.shape != (3,) or quaternion.shape != (4,):
            raise DimensionError(f"{topic}: a pose needs 3 position and 4 quaternion values")
        if not (np.all(np.isfinite(position)) and np.all(np.isfinite(quaternion))):
            raise DimensionError(f"{topic}: pose is not finite ({position.tolist()}, {quaternion.tolist()})")
        if abs(np.linalg.norm(quaternion) - 1.0) > 1e-3:
            raise DimensionError(f"{topic}: orientation is not a unit quaternion (norm {np.linalg.norm(quaternion):.4f})")
        self.poses[topic] = (position, quaternion, float(arrival))

    def problem(self, now: float) -> str:
        """'' when every pose is fresh; else the first topic that has none yet or went stale."""
        for topic in self.topics:
            if topic not in self.poses:
                return f"no perception on {topic} yet"
            age = now - self.poses[topic][2]
            if age > self.stale_after_s:
                return f"perception on {topic} stale ({age:.2f} s)"
        return ""

    def start_episode(self, clock_now: float) -> None:
        self.episode_start = float(clock_now)

    def row(self, clock_now: float) -> np.ndarray:
        """The (CONTEXT_DIM,) row from the latest poses, with the phase at `clock_now` (the control clock: sim
        time under use_sim_time; the episode starts at the first row unless start_episode said otherwise).
        Check problem() first: a missing pose is a DimensionError here."""
        missing = [t for t in self.topics if t not in self.poses]
        if missing:
            raise DimensionError(f"no perception on {missing} yet")
        if self.episode_start is None:
            self.start_episode(clock_now)
        tcp = [self.poses[tcp_pose_topic(a)][0] for a in self.ARMS]
        objects = {n: self.poses[object_pose_topic(n)][:2] for n in self.objects}
        return context_row(tcp, objects, self.objects,
                           float(episode_phases(max(0.0, clock_now - self.episode_start), self.horizon_s)))
