"""Errors of sim_bridge; every message says what was wrong and why."""

from __future__ import annotations

from fan_ros.core.errors import FanError

__all__ = ["SimError", "SceneError", "RendererError", "TaskError", "ScheduleError", "CommandError"]


class SimError(FanError):
    """The simulated world was asked for something it cannot do."""


class SceneError(SimError, ValueError):
    """An unknown scene, or one whose objects cannot be placed."""


class RendererError(SimError, RuntimeError):
    """The requested renderer cannot be used here (for example EGL without its libraries)."""


class TaskError(SimError, ValueError):
    """An unknown task, or a controller that returned something other than 14 finite joint targets."""


class ScheduleError(SimError, ValueError):
    """A rate the 200 Hz physics cannot schedule (not in (0, 200] Hz)."""


class CommandError(SimError, ValueError):
    """A joint command the bridge refuses: unknown or duplicate names, names and positions of different lengths,
    or a non-finite position."""
