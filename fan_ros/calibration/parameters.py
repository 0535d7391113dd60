"""The `calibrate` node's parameters (fan_ros.core.parameters rows), without ROS. All are read once at startup
(read-only): a session's folder, checklist and embodiment cannot change under an open recording."""

from __future__ import annotations

from ..config import DEFAULT_EMBODIMENT, config_dir, driver_parameter
from ..core.parameters import Parameter

__all__ = ["calibrate_parameters"]


def default_checklist() -> str:
    """The checklist shipped in the package's config folder (a source checkout's when no install is found)."""
    try:
        return str(config_dir() / "calibration" / "checklist.yaml")
    except FileNotFoundError:
        return "config/calibration/checklist.yaml"


def calibrate_parameters(session: str) -> tuple[Parameter, ...]:
    """The table; the session defaults to `session` (the start time, made at startup)."""
    return (
        Parameter("session", session, "Calibration session: bags go to <bag_root>/<session>/ (default: the start time)"),
        Parameter("bag_root", "bags/calibration", "Folder of the calibration sessions"),
        Parameter("stats_dir", "config/stats", "Folder the frozen stats files are written to"),
        Parameter("checklist", default_checklist(), "Calibration checklist YAML"),
        Parameter("embodiment", DEFAULT_EMBODIMENT, "Embodiment name (config/embodiment/<name>.yaml) or YAML path"),
        driver_parameter(),
    )
