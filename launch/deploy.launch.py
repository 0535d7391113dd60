"""Deploy on a ROS 2 install: `stats_server` serving the frozen statistics and `policy` acting under them.

    ros2 launch fan_ros deploy.launch.py stats_file:=config/stats/lab1.json checkpoint:=policies/press_button \
        [sim:=true task:=press_button]

The policy refuses to act unless the served fingerprint equals the one its checkpoint was trained under.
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
    sim = LaunchConfiguration("sim")
    return LaunchDescription([
        *[DeclareLaunchArgument(**a) for a in launch_arguments("stats_file", "checkpoint", "sim", "task", "record_dir",
                                                               stats_file=None, checkpoint=None)],
        # a profile the user set wins; ours (16 MiB shared memory) is the default
        SetEnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE",
                               EnvironmentVariable("FASTRTPS_DEFAULT_PROFILES_FILE", default_value=profile)),
        Node(package="fan_ros", executable="sim_bridge", name="sim_bridge", condition=IfCondition(sim),
             parameters=[{"task": LaunchConfiguration("task"), "record_dir": LaunchConfiguration("record_dir")}]),
        Node(package="fan_ros", executable="stats_server", name="stats_server",
             parameters=[{"stats_file": LaunchConfiguration("stats_file"), "record_dir": LaunchConfiguration("record_dir")}]),
        Node(package="fan_ros", executable="policy", name="policy",
             parameters=[{"checkpoint": LaunchConfiguration("checkpoint"), "use_sim_time": sim,
                          "record_dir": LaunchConfiguration("record_dir")}]),
    ])
