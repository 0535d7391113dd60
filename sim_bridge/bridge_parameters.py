"""The sim_bridge node's parameters: names, defaults, descriptions, ranges (a fan_ros.core.parameters table, so
`fan_ros run sim_bridge --help` lists them without ROS) and the checks across them (sim_bridge.node's docstring
says what each mode does)."""

from __future__ import annotations

from typing import Any

from fan_ros.core.parameters import Parameter
from fan_ros.ros.errors import ParameterError

from .scenes import DEFAULT_SCENE, SCENES
from .tasks import TASKS
from .world import ARMS, CAMERAS, PHYSICS_HZ, camera_namespace

__all__ = ["BRIDGE_PARAMETERS", "check_bridge_parameters"]

BRIDGE_PARAMETERS = (
    Parameter("camera_width", 160, "Width of every camera image, pixels", at_least=1),
    Parameter("camera_height", 120, "Height of every camera image, pixels", at_least=1),
    Parameter("camera_rate_hz", 30.0, "Camera frame rate in sim time, Hz (0 = no cameras; on 2 cores four cameras "
              "at 30 Hz do not keep real time: fewer cameras, a lower rate or real_time_factor < 1 do)",
              at_least=0.0, at_most=float(PHYSICS_HZ)),
    Parameter("cameras", [camera_namespace(c) for c in CAMERAS],
              "Camera namespaces to render and publish (a subset of the four; fewer cameras leave more of the "
              "frame-rate budget to the others)"),
    Parameter("perception_rate_hz", 30.0, "Rate of the perception/<object>/pose topics in sim time, Hz (0 = publish "
              "no perception: neither these nor <arm>/tcp_pose, which comes with every joint state)",
              at_least=0.0, at_most=float(PHYSICS_HZ)),
    Parameter("state_rate_hz", 200.0, f"Joint state rate in sim time, Hz (above 0, at most the {PHYSICS_HZ} Hz "
              "physics rate)", at_most=float(PHYSICS_HZ)),
    Parameter("scene", DEFAULT_SCENE, f"Scene on the table, one of {sorted(SCENES)}"),
    Parameter("seed", 0, "Seed of the object layout (same seed, same commands: same run)"),
    Parameter("real_time_factor", 1.0, "Sim seconds per wall second (0 = as fast as possible)", at_least=0.0),
    Parameter("lockstep", False, "Deterministic mode: advance one control period only after a command from every "
              "active arm (or lockstep_timeout_s); see the module docstring for the exact rule"),
    Parameter("control_rate_hz", 30.0, f"Control period of lockstep mode, Hz (above 0, at most {PHYSICS_HZ})",
              at_most=float(PHYSICS_HZ)),
    Parameter("lockstep_timeout_s", 1.0, "Lockstep: wall seconds to wait for commands before advancing anyway "
              "(0 = wait forever)", at_least=0.0),
    Parameter("active_arms", list(ARMS), "Lockstep: the arms whose commands release each control period"),
    Parameter("record_dir", "", "Folder for the MCAP recordings ('' = do not record): sim_bridge.mcap (states, "
              "commands, clock, diagnostics) and sim_bridge_images.mcap (cameras)"),
    Parameter("task", "", f"Task to reset the world with and score on sim/score ('' = no task), one of "
              f"{sorted(TASKS)}; it picks its own scene"),
    Parameter("renderer", "auto", "Camera renderer: auto (TINY up to 160x120, where it is faster; EGL above if it "
              "loads, else TINY), egl or tiny"),
)


def check_bridge_parameters(d: dict[str, Any]) -> dict[str, Any]:
    """The declared values `d`, checked across parameters (ranges are declared, so rclpy refuses those first):
    a value that does not fit is a ParameterError naming the parameter."""
    for name in ("state_rate_hz", "control_rate_hz"):
        if not 0 < d[name] <= PHYSICS_HZ:
            raise ParameterError(f"{name} must be in (0, {PHYSICS_HZ}], got {d[name]}")
    known = [camera_namespace(c) for c in CAMERAS]
    d["cameras"] = [c for c in d["cameras"] or () if c]  # `cameras:=[]` arrives as None (an untyped empty array)
    if unknown_cameras := [c for c in d["cameras"] if c not in known]:
        raise ParameterError(f"cameras: unknown namespace(s) {unknown_cameras}; the simulator has {known}")
    unknown = [a for a in d["active_arms"] if a not in ARMS]
    if unknown or not d["active_arms"]:
        raise ParameterError(f"active_arms must be a non-empty subset of {list(ARMS)}, got {d['active_arms']}")
    if d["scene"] not in SCENES:
        raise ParameterError(f"scene must be one of {sorted(SCENES)}, got {d['scene']!r}")
    if d["task"] and d["task"] not in TASKS:
        raise ParameterError(f"task must be '' or one of {sorted(TASKS)}, got {d['task']!r}")
    return d
