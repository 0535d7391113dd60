"""Bring up the real bimanual PiPER-X with four D435 cameras and deploy a policy (docs/real_robot.md).

    ros2 launch fan_ros real_robot.launch.py stats_file:=config/stats/lab1.json checkpoint:=policies/pick \
        can_left:=can_left can_right:=can_right serial_front:=_123... serial_head:=_234... \
        serial_left_wrist:=_345... serial_right_wrist:=_456... speed_percent:=30

- Each arm's driver (Piper_ros `piper_single_ctrl`) runs in its own namespace, `left/` or `right/`, with no
  remapping, so it listens on `<arm>/joint_ctrl_single` and publishes `<arm>/joint_states_single`: the interface
  the sim bridge mirrors. (Piper_ros's own single-arm launch remaps `joint_ctrl_single` to the absolute
  `/joint_states`; started twice, both drivers would listen there.)
- Each camera (realsense-ros `realsense2_camera_node`) is named after the sim bridge's camera namespace with an
  empty namespace, so it publishes `/<name>/color/image_raw` (realsense-ros's default is `/camera/camera/...`).
- `driver:=piper_ros_main` (default) or `driver:=piper_ros_no_aloha`: the Piper_ros version the arms run
  (config/drivers/; docs/real_robot.md): its parameter spellings here, its joint names in the policy node.
- `speed_percent` goes into every joint command (the driver reads the command's last velocity as its speed
  percent; without it the arm moves at full speed). Start slow.
- With `deploy:=false` only the drivers and cameras start (calibrate on the real robot: see the guide).
- The four serial numbers are required, non-empty and distinct: the launch refuses to start otherwise
  (realsense-ros would attach every node without one to the first camera it finds).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, GroupAction, OpaqueFunction, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import EnvironmentVariable, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node, PushRosNamespace
from launch_ros.substitutions import FindPackageShare

from fan_ros.config import load_driver
from fan_ros.ros.launch_arguments import REAL_CAMERAS as CAMERAS
from fan_ros.ros.launch_arguments import camera_serial_arguments, check_camera_serials, launch_arguments


def arm_driver(arm: str, profile) -> GroupAction:
    """The arm's Piper_ros node, its parameters spelled as the driver profile says (gripper_exist on main,
    girpper_exist on the no-aloha branch; a gripper scale only where the driver has one)."""
    gripper = {profile.gripper_parameter: True}
    if profile.gripper_scale_parameter:
        gripper[profile.gripper_scale_parameter] = LaunchConfiguration("gripper_val_multiple")
    return GroupAction([
        PushRosNamespace(arm),
        Node(package="piper", executable="piper_single_ctrl", name="piper_ctrl", output="screen",
             parameters=[{"can_port": LaunchConfiguration(f"can_{arm}"),
                          profile.enable["auto_enable_parameter"]: LaunchConfiguration("auto_enable"),
                          **gripper}]),
    ])


def arm_drivers(context) -> list:
    """Both arms' drivers under the profile the `driver` argument names (config/drivers/<name>.yaml)."""
    profile = load_driver(LaunchConfiguration("driver").perform(context))
    return [arm_driver("left", profile), arm_driver("right", profile)]


def camera(name: str) -> Node:
    serial = name.removeprefix("cam_")
    return Node(package="realsense2_camera", executable="realsense2_camera_node", name=name, namespace="",
                output="screen",
                parameters=[{"serial_no": LaunchConfiguration(f"serial_{serial}"),
                             "camera_name": name,
                             "rgb_camera.color_profile": LaunchConfiguration("color_profile"),
                             "enable_color": True,
                             "enable_depth": False}])


def refuse_bad_serials(context) -> list:
    check_camera_serials({name: LaunchConfiguration(name).perform(context) for name in camera_serial_arguments()})
    return []


def generate_launch_description() -> LaunchDescription:
    profile = PathJoinSubstitution([FindPackageShare("fan_ros"), "config", "fastdds_profile.xml"])
    deploy = LaunchConfiguration("deploy")
    return LaunchDescription([
        # stats_file and checkpoint are needed only with deploy:=true
        *[DeclareLaunchArgument(**a) for a in launch_arguments(
            "stats_file", "checkpoint", "deploy", "driver", "can_left", "can_right", "auto_enable", "gripper_val_multiple",
            *camera_serial_arguments(), "color_profile", "speed_percent", "record_dir",
            **{name: None for name in camera_serial_arguments()})],
        OpaqueFunction(function=refuse_bad_serials),
        # a profile the user set wins; ours (16 MiB shared memory for camera frames) is the default
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE",
                               EnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", default_value=profile)),
        OpaqueFunction(function=arm_drivers),
        *[camera(c) for c in CAMERAS],
        Node(package="fan_ros", executable="stats_server", name="stats_server", condition=IfCondition(deploy),
             parameters=[{"stats_file": LaunchConfiguration("stats_file"), "record_dir": LaunchConfiguration("record_dir")}]),
        Node(package="fan_ros", executable="policy", name="policy", condition=IfCondition(deploy),
             parameters=[{"checkpoint": LaunchConfiguration("checkpoint"), "driver": LaunchConfiguration("driver"),
                          "speed_percent": LaunchConfiguration("speed_percent"),
                          "record_dir": LaunchConfiguration("record_dir")}]),
    ])
