"""Calibrate on a ROS 2 install: the sim bridge (or your real drivers), `calibrate`, and `teleop`.

    ros2 launch fan_ros calibrate.launch.py session:=lab1 freeze_name:=lab1 [sim:=false] [source:=keyboard]

With source:=scripted (default) teleop walks the 8-trajectory calibration routine through calibrate's
services and freezes q(C) into config/stats/<freeze_name>.json at the end. With sim:=false, start the real
PiPER drivers under the `left` and `right` namespaces yourself (topics joint_states_single / joint_ctrl_single).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import EnvironmentVariable, LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from fan_ros.ros.launch_arguments import launch_arguments


def generate_launch_description() -> LaunchDescription:
    profile = PathJoinSubstitution([FindPackageShare("fan_ros"), "config", "fastdds_profile.xml"])
    session = LaunchConfiguration("session")
    return LaunchDescription([
        *[DeclareLaunchArgument(**a) for a in launch_arguments("session", "freeze_name", "sim", "source", "bag_root",
                                                               "stats_dir", sim="true")],
        # a profile the user set wins; ours (16 MiB shared memory for camera frames: the file says why) is the default
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE",
                               EnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", default_value=profile)),
        Node(package="fan_ros", executable="sim_bridge", name="sim_bridge", condition=IfCondition(LaunchConfiguration("sim")),
             parameters=[{"scene": "tabletop", "camera_width": 160, "camera_height": 120, "camera_rate_hz": 30.0,
                          "record_dir": PathJoinSubstitution([LaunchConfiguration("bag_root"), session, "sim"])}]),
        Node(package="fan_ros", executable="calibrate", name="calibrate",
             parameters=[{"session": session, "bag_root": LaunchConfiguration("bag_root"),
                          "stats_dir": LaunchConfiguration("stats_dir")}]),
        Node(package="fan_ros", executable="teleop", name="teleop",
             parameters=[{"source": LaunchConfiguration("source"), "drive_calibration": True,
                          "freeze_name": LaunchConfiguration("freeze_name"), "exit_when_done": True}]),
    ])
