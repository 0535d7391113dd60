"""Errors of sim_bridge; every message says what was wrong and why."""

from __future__ import annotations

from fan_ros.core.errors import FanError

__all__ = ["SimError", "SceneError", "RendererError", "TaskError"]


class SimError(FanError):
    """The simulated world was asked for something it cannot do."""


class SceneError(SimError, ValueError):
    """An unknown scene, or one whose objects cannot be placed."""


class RendererError(SimError, RuntimeError):
    """The requested renderer cannot be used here (for example EGL without its libraries)."""


class TaskError(SimError, ValueError):
    """An unknown task, or a controller that returned something other than 14 finite joint targets."""
