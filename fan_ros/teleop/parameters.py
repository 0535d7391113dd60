"""The `teleop` node's parameters (fan_ros.core.parameters rows), their checks, and the source they configure,
without ROS. All are read once at startup (read-only); numbers are dynamically typed so `-p rate_hz:=30` works as
well as `:=30.0`."""

from __future__ import annotations

import math
from typing import Any, Mapping

from ..calibration.routine import calibration_routine
from ..config import DEFAULT_EMBODIMENT, driver_parameter
from ..core.embodiment import Embodiment
from ..core.parameters import Parameter
from .keyboard import KeyboardSource, Terminal
from .replay import ReplaySource, read_recording
from .scripted import CalibratePort, Drive, Freeze, Log, ScriptedSource, select_trajectories
from .source import Source

__all__ = ["SOURCES", "teleop_parameters", "parameter_problems", "POSITIVE", "command_rate_hz", "source_from_parameters"]

SOURCES = ("scripted", "replay", "keyboard")
#: the parameters that must be positive numbers
POSITIVE = ("stale_s", "duration_scale", "service_timeout_s", "freeze_timeout_s", "replay_speed", "key_step")


def teleop_parameters(freeze_name: str) -> tuple[Parameter, ...]:
    """The table; the freeze name defaults to `freeze_name` (one made at startup)."""
    number = lambda name, default, text: Parameter(name, default, text, dynamic_typing=True)  # noqa: E731
    return (
        Parameter("source", "scripted", f"Command source: one of {', '.join(SOURCES)}"),
        Parameter("embodiment", DEFAULT_EMBODIMENT, "Embodiment name or YAML path"),
        driver_parameter(),
        number("rate_hz", 0.0, "Command and action rate (Hz; 0 = the embodiment's action rate)"),
        number("stale_s", 0.25, "Joint states older than this (s) make teleop hold the measured position"),
        Parameter("seed", 0, "scripted: seed of the calibration routine"),
        number("duration_scale", 1.0, "scripted: stretch (>1) or shorten (<1) the trajectories"),
        Parameter("trajectories", "", "scripted: which trajectories to play: an index, a list [0, 3] or '0,3' "
                  "('' = all 8)", dynamic_typing=True),
        Parameter("drive_calibration", False, "scripted: call calibrate's start/mark/stop services and freeze at the end"),
        Parameter("freeze_name", freeze_name, "scripted: name of the stats file calibrate/freeze writes "
                  "(<stats_dir>/<name>.json)"),
        Parameter("force_freeze", False, "scripted: freeze even if calibrate reports missing checklist items"),
        Parameter("exit_when_done", True, "scripted/replay: exit when done (else hold the last command)"),
        number("service_timeout_s", 15.0, "scripted: how long to wait for calibrate's services (s)"),
        number("freeze_timeout_s", 300.0, "scripted: how long calibrate/freeze may take (s); it reads the whole session"),
        Parameter("bag", "", "replay: the bag whose commands (or teleop/action) to replay"),
        number("replay_speed", 1.0, "replay: playback speed (2.0 = twice as fast)"),
        Parameter("single_arm", False, "replay/keyboard: clamp the left arm's seven action dims to zero"),
        number("key_step", 0.05, "keyboard: joint step per key press (rad)"),
        Parameter("record_dir", "", "Folder for this node's MCAP recording ('' = do not record)"),
        Parameter("speed_percent", 0.0, "Joint commands' speed for the PiPER driver, 1-100 % (sent as the command's last "
                  "velocity); 0 = not sent: the driver's default (its profile's default_speed_percent: 100 for piper_ros_main, "
              "30 for piper_ros_no_aloha)", at_least=0.0, at_most=100.0),
        Parameter("gripper_effort", 0.0, "Gripper force for the PiPER driver, 0.5-3 N (sent as the command's last effort); "
                  "0 = not sent", at_least=0.0, at_most=3.0),
    )


def parameter_problems(a: Mapping[str, Any]) -> dict[str, str]:
    """{parameter: what is wrong with it}, in the order a user should fix them."""
    problems: dict[str, str] = {}
    if a["source"] not in SOURCES:
        problems["source"] = f"is {a['source']!r}; use one of {', '.join(SOURCES)}"
    rate = a["rate_hz"]
    if isinstance(rate, bool) or not isinstance(rate, (int, float)) or not (math.isfinite(rate) and rate >= 0):
        problems["rate_hz"] = f"must be a positive number (or 0: the embodiment's action rate), got {rate!r}"
    for name in POSITIVE:
        value = a[name]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            problems[name] = f"must be a positive number, got {value!r}"
    if a["source"] == "replay" and not a["bag"]:
        problems["bag"] = "is needed by source 'replay' (a recorded .mcap or rosbag2 folder)"
    return problems


def command_rate_hz(a: Mapping[str, Any], embodiment: Embodiment) -> float:
    """The source's command rate: `rate_hz`, or the embodiment's action rate when it is 0."""
    return float(a["rate_hz"] or embodiment.action_rate_hz)


def source_from_parameters(a: Mapping[str, Any], embodiment: Embodiment, *, log: Log, calibrate: CalibratePort) -> Source:
    """The source the (checked) parameters `a` ask for. `calibrate` is used only when the scripted source drives
    calibration. Raises TeleopError (e.g. an unreadable replay bag, an unknown trajectory index)."""
    rate = command_rate_hz(a, embodiment)
    single_arm = bool(a["single_arm"])
    if a["source"] == "scripted":
        scale = float(a["duration_scale"])
        routine = calibration_routine(embodiment, int(a["seed"]), duration_scale=scale, rate_hz=rate)
        drive = None
        if a["drive_calibration"]:
            drive = Drive(calibrate, Freeze(a["freeze_name"], bool(a["force_freeze"])), float(a["service_timeout_s"]),
                          float(a["freeze_timeout_s"]))
        return ScriptedSource(embodiment, select_trajectories(routine, a["trajectories"]), rate_hz=rate,
                              duration_scale=scale, log=log, drive=drive)
    if a["source"] == "replay":
        return ReplaySource(embodiment, read_recording(a["bag"], embodiment), speed=float(a["replay_speed"]), rate_hz=rate,
                            single_arm=single_arm)
    return KeyboardSource(embodiment, float(a["key_step"]), Terminal(), single_arm=single_arm)
