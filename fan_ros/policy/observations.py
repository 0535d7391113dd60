"""What a deployed policy knows of the robot between ticks, with no ROS in it: the latest joint state of each
arm, camera frame and perceived pose, when each arrived, and so whether the observation can be trusted; and
when the next control tick is due.

Staleness is judged by arrival on a steady clock (it is about messages that stopped coming); ticks are paced by
the measurements' own stamps (a burst of states from a lockstep simulator or a backlog ticks at the state of each
period boundary, not at whichever state is processed after the clock moved on).
"""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np

from ..core.errors import ConfigurationError, DimensionError
from ..core.images import frame_problem, rgb_frame
from ..core.pacing import TickPacer

__all__ = ["RobotObservations", "TickPacer"]


class RobotObservations:
    """The latest measurement of every arm, camera and perceived pose, and why it cannot be trusted, if so."""

    def __init__(self, arms: Sequence[str], cameras: Sequence[str], stale_after_s: float, perceived: Any = None) -> None:
        self.arms, self.cameras = list(arms), list(cameras)
        self.perceived = perceived  # policy.context.PerceivedContext, for a policy with context features
        self.stale_after = stale_after_s
        self.arm_states: dict[str, tuple[np.ndarray, float]] = {}
        self.camera_seen: dict[str, float] = {}
        self.images: dict[str, Any] = {}
        #: the latest refused message of each arm or camera and why: a stale input's hold says it
        self.refused: dict[str, str] = {}
        self.refused_count = 0

    @property
    def stale_after(self) -> float:
        return self._stale_after

    @stale_after.setter
    def stale_after(self, seconds: float) -> None:
        """How old a joint state, frame or perceived pose may be (s); the perceived context judges by it too."""
        if not seconds > 0:
            raise ConfigurationError(f"stale_after_s must be > 0, got {seconds}")
        self._stale_after = float(seconds)
        if self.perceived is not None:
            self.perceived.stale_after_s = self._stale_after

    def joint_state(self, arm: str, position: np.ndarray, now: float) -> None:
        self.arm_states[arm] = (np.asarray(position, dtype=np.float64), now)

    def image(self, camera: str, frame: Any, now: float) -> None:
        """Keep `camera`'s latest frame (anything with sensor_msgs/Image's width, height, step, encoding and data:
        it is decoded only when the policy asks for it); a frame that cannot be read as colour (core.images:
        another encoding, sizes and bytes that disagree) is refused, and the camera's previous frame stays."""
        problem = frame_problem(frame.height, frame.width, frame.step, frame.encoding, len(frame.data))
        if problem:
            self.refuse(camera, f"malformed image ({problem})")
            raise DimensionError(f"{camera}: malformed image ({problem})")
        self.camera_seen[camera] = now
        self.images[camera] = frame

    def take_image(self, camera: str, frame: Any, now: float) -> str:
        """`image`, for a callback: "" when the frame was kept, else why it was dropped (any failure: no frame
        may end the node; the camera then goes stale and its hold says why)."""
        try:
            self.image(camera, frame, now)
        except DimensionError as exc:
            return str(exc)
        except Exception as exc:  # noqa: BLE001 - an Image whose fields are not what they claim
            self.refuse(camera, f"{type(exc).__name__}: {exc}")
            return f"{camera}: {type(exc).__name__}: {exc}"
        return ""

    def take_pose(self, topic: str, frame_id: str, position: Sequence[float], orientation: Sequence[float],
                  now: float) -> str:
        """The perceived pose on `topic`, for a callback: "" when it was kept, else why it was dropped."""
        try:
            self.perceived.update(topic, frame_id, tuple(position), tuple(orientation), now)
        except Exception as exc:  # noqa: BLE001 - a pose that cannot be used is dropped; perception goes stale
            self.refuse(topic, str(exc))
            return f"{topic}: refused: {exc}"
        return ""

    def refuse(self, source: str, why: str) -> None:
        """A message of `source` (an arm or camera) was dropped: if its input goes stale, the hold says why."""
        self.refused[source] = why
        self.refused_count += 1

    def _why(self, source: str) -> str:
        return f"; its last message was refused: {self.refused[source]}" if source in self.refused else ""

    def frames(self) -> dict[str, np.ndarray]:
        """Every camera's latest frame as (height, width, 3) uint8 RGB."""
        return {c: rgb_frame(m.data, m.height, m.width, m.step, m.encoding) for c, m in self.images.items()}

    def silent_arm(self, now: float) -> str | None:
        """The first arm whose joint states never came or stopped more than stale_after_s ago."""
        for arm in self.arms:
            if arm not in self.arm_states or now - self.arm_states[arm][1] > self.stale_after:
                return arm
        return None

    def measured(self, now: float) -> tuple[np.ndarray | None, str]:
        """(the joint state of all arms, "" or why it cannot be trusted). The state is None while an arm was
        never heard from; the reason then starts "no joint"."""
        # every arm never heard from before any stale one: a stale left arm must not hide a right arm that never
        # spoke (there is no state to join then)
        for arm in self.arms:
            if arm not in self.arm_states:
                return None, f"no joint states from {arm} yet{self._why(arm)}"
        silent = self.silent_arm(now)
        measured = np.concatenate([self.arm_states[a][0] for a in self.arms])
        if silent is not None:
            return measured, f"{silent} joint states stale ({now - self.arm_states[silent][1]:.2f} s{self._why(silent)})"
        for camera in self.cameras:
            if camera not in self.camera_seen:
                return measured, f"no images from {camera} yet{self._why(camera)}"
            if now - self.camera_seen[camera] > self.stale_after:
                return measured, f"{camera} images stale ({now - self.camera_seen[camera]:.2f} s{self._why(camera)})"
        if self.perceived is not None and (problem := self.perceived.problem(now)):
            return measured, problem
        return measured, ""
