"""The arguments of the package's launch files (launch/*.launch.py), each defined once with its description, so
one name means one thing in every launch file. Plain data: the launch files wrap it in DeclareLaunchArgument
(the launch packages come with a ROS install, not from PyPI)."""

from __future__ import annotations

from typing import Any

from ..core.errors import ConfigurationError

__all__ = ["ARGUMENTS", "REAL_CAMERAS", "launch_arguments", "camera_serial_arguments", "check_camera_serials"]

#: the sim bridge's camera namespaces (sim_bridge.world.camera_namespace), one D435 each on the real robot
REAL_CAMERAS = ("cam_front", "cam_head", "cam_left_wrist", "cam_right_wrist")

#: name -> (default, description); a launch file can make one required (launch_arguments)
ARGUMENTS: dict[str, tuple[str, str]] = {
    "session": ("calibration", "calibration session name"),
    "freeze_name": ("calibration", "stats file name to freeze into"),
    "source": ("scripted", "teleop source: scripted | replay | keyboard"),
    "bag_root": ("bags/calibration", "where calibration bags go"),
    "stats_dir": ("config/stats", "where frozen stats files go"),
    "sim": ("false", "start the PyBullet stand-in robot"),
    "task": ("press_button", "simulated task (with sim:=true)"),
    "stats_file": ("", "frozen statistics file to serve"),
    "checkpoint": ("", "policy checkpoint folder"),
    "record_dir": ("bags/deployment", "where every node records"),
    "deploy": ("true", "start stats_server and policy"),
    "driver": ("piper_ros_main", "arm driver profile (config/drivers/<name>.yaml): piper_ros_main | piper_ros_no_aloha"),
    "can_left": ("can_left", "CAN interface of the left arm"),
    "can_right": ("can_right", "CAN interface of the right arm"),
    "auto_enable": ("true", "drivers enable the arms at start"),
    "gripper_val_multiple": ("1", "Piper_ros gripper scale"),
    "color_profile": ("640x480x30", "D435 colour stream"),
    "speed_percent": ("30.0", "arm speed, 1-100 %"),
    **{f"serial_{camera.removeprefix('cam_')}": ("", f"serial number of the {camera} D435 (e.g. _123456789012)")
       for camera in REAL_CAMERAS},
}


def launch_arguments(*names: str, **defaults: str | None) -> list[dict[str, Any]]:
    """DeclareLaunchArgument's keyword arguments for each of `names`, in that order; `defaults` replaces an
    argument's default in this launch file (None: required there, the launch refuses to start without it)."""
    unknown = sorted({*names, *defaults} - set(ARGUMENTS))
    if unknown:
        raise ConfigurationError(f"launch arguments {unknown} are not defined in fan_ros.ros.launch_arguments.ARGUMENTS")
    out = []
    for name in names:
        default, description = ARGUMENTS[name]
        default = defaults.get(name, default)
        out.append({"name": name, "description": description, **({"default_value": default} if default is not None else {})})
    return out


def camera_serial_arguments() -> list[str]:
    """The launch argument naming each real camera's serial number, in REAL_CAMERAS' order."""
    return [f"serial_{camera.removeprefix('cam_')}" for camera in REAL_CAMERAS]


def check_camera_serials(serials: dict[str, str]) -> None:
    """Refuse (ConfigurationError naming the arguments) a missing, empty or repeated camera serial number:
    realsense-ros attaches a node with no serial_no to the first device it finds, so four nodes would share one
    camera (or fight over it) and the policy would see one view under four names."""
    missing = [name for name in camera_serial_arguments() if not serials.get(name, "").strip()]
    if missing:
        raise ConfigurationError(f"launch arguments {missing}: no serial number; give each D435's serial "
                                 "(`rs-enumerate-devices -s` lists them), e.g. serial_front:=_123456789012")
    seen: dict[str, list[str]] = {}
    for name in camera_serial_arguments():
        seen.setdefault(serials[name].strip().lstrip("_"), []).append(name)
    repeated = [names for names in seen.values() if len(names) > 1]
    if repeated:
        raise ConfigurationError(f"launch arguments {repeated[0]} give the same serial number "
                                 f"{serials[repeated[0][0]]!r}; each camera needs its own")
