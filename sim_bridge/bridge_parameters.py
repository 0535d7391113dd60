"""The sim_bridge node's parameters: names, defaults, descriptions and their checks (sim_bridge.node's
docstring says what each mode does)."""

from __future__ import annotations

from rclpy.node import Node

from fan_ros.ros.errors import ParameterError
from fan_ros.ros.params import declare

from .scenes import DEFAULT_SCENE, SCENES
from .tasks import TASKS
from .world import ARMS, CAMERAS, PHYSICS_HZ, camera_namespace

__all__ = ["declare_bridge_parameters"]


def declare_bridge_parameters(node: Node) -> dict:
    """Declare the bridge's parameters on `node` (all read once, at start) and return their values, checked:
    a value out of range is a ParameterError naming the parameter."""
    d = {
        "camera_width": declare(node, "camera_width", 160, "Width of every camera image, pixels"),
        "camera_height": declare(node, "camera_height", 120, "Height of every camera image, pixels"),
        "camera_rate_hz": declare(node, "camera_rate_hz", 30.0,
                                  "Camera frame rate in sim time, Hz (0 = no cameras)"),
        "cameras": declare(node, "cameras", [camera_namespace(c) for c in CAMERAS],
                           "Camera namespaces to render and publish (a subset of the four; fewer cameras "
                           "leave more of the frame-rate budget to the others)"),
        "perception_rate_hz": declare(node, "perception_rate_hz", 30.0,
                                      "Rate of the perception/<object>/pose topics in sim time, Hz (0 = publish "
                                      "no perception: neither these nor <arm>/tcp_pose, which comes with every "
                                      "joint state)"),
        "state_rate_hz": declare(node, "state_rate_hz", 200.0,
                                 "Joint state rate in sim time, Hz (at most the 200 Hz physics rate)"),
        "scene": declare(node, "scene", DEFAULT_SCENE, f"Scene on the table, one of {sorted(SCENES)}"),
        "seed": declare(node, "seed", 0, "Seed of the object layout (same seed, same commands: same run)"),
        "real_time_factor": declare(node, "real_time_factor", 1.0,
                                    "Sim seconds per wall second (0 = as fast as possible)"),
        "lockstep": declare(node, "lockstep", False,
                            "Deterministic mode: advance one control period only after a command from every "
                            "active arm (or lockstep_timeout_s); see the module docstring for the exact rule"),
        "control_rate_hz": declare(node, "control_rate_hz", 30.0, "Control period of lockstep mode, Hz"),
        "lockstep_timeout_s": declare(node, "lockstep_timeout_s", 1.0,
                                      "Lockstep: wall seconds to wait for commands before advancing anyway "
                                      "(0 = wait forever)"),
        "active_arms": declare(node, "active_arms", list(ARMS),
                               "Lockstep: the arms whose commands release each control period"),
        "record_dir": declare(node, "record_dir", "",
                              "Folder for the MCAP recordings ('' = do not record): sim_bridge.mcap (states, "
                              "commands, clock, diagnostics) and sim_bridge_images.mcap (cameras)"),
        "task": declare(node, "task", "", f"Task to reset the world with and score on sim/score ('' = no task), "
                                          f"one of {sorted(TASKS)}; it picks its own scene"),
        "renderer": declare(node, "renderer", "auto", "Camera renderer: auto (TINY up to 160x120, where it is "
                                                       "faster; EGL above if it loads, else TINY), egl or tiny"),
    }
    if d["camera_width"] <= 0 or d["camera_height"] <= 0:
        raise ParameterError(f"camera_width and camera_height must be positive, got "
                             f"{d['camera_width']}x{d['camera_height']}")
    for name in ("camera_rate_hz", "perception_rate_hz"):
        if not 0 <= d[name] <= PHYSICS_HZ:
            raise ParameterError(f"{name} must be in [0, {PHYSICS_HZ}], got {d[name]}")
    known = [camera_namespace(c) for c in CAMERAS]
    d["cameras"] = [c for c in d["cameras"] or () if c]  # `cameras:=[]` arrives as None (an untyped empty array)
    if unknown_cameras := [c for c in d["cameras"] if c not in known]:
        raise ParameterError(f"cameras: unknown namespace(s) {unknown_cameras}; the simulator has {known}")
    for name in ("state_rate_hz", "control_rate_hz"):
        if not 0 < d[name] <= PHYSICS_HZ:
            raise ParameterError(f"{name} must be in (0, {PHYSICS_HZ}], got {d[name]}")
    if d["real_time_factor"] < 0 or d["lockstep_timeout_s"] < 0:
        raise ParameterError("real_time_factor and lockstep_timeout_s must be >= 0")
    unknown = [a for a in d["active_arms"] if a not in ARMS]
    if unknown or not d["active_arms"]:
        raise ParameterError(f"active_arms must be a non-empty subset of {list(ARMS)}, got {d['active_arms']}")
    if d["scene"] not in SCENES:
        raise ParameterError(f"scene must be one of {sorted(SCENES)}, got {d['scene']!r}")
    if d["task"] and d["task"] not in TASKS:
        raise ParameterError(f"task must be '' or one of {sorted(TASKS)}, got {d['task']!r}")
    return d
