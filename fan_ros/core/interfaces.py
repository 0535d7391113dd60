"""Names on the wire that several programs must agree on (relative names, so namespaces and remaps work).

Perception, what a deployed policy with context features subscribes to and what the sim bridge publishes
(on a robot: a perception stack and the arm drivers' forward kinematics): each object's pose and each arm's
tool-centre-point pose as geometry_msgs/PoseStamped in PERCEPTION_FRAME.
"""

from __future__ import annotations

__all__ = ["PERCEPTION_FRAME", "object_pose_topic", "tcp_pose_topic", "joint_states_topic", "joint_command_topic"]

#: The frame every perceived pose is expressed in: the sim's world frame (on a robot, the frame in which the
#: calibration of the arms' mounting and of the cameras puts both arms and the objects).
PERCEPTION_FRAME = "world"


def object_pose_topic(name: str) -> str:
    """Where a perceived object's pose arrives (geometry_msgs/PoseStamped)."""
    return f"perception/{name}/pose"


def tcp_pose_topic(arm: str) -> str:
    """Where an arm's tool-centre-point pose arrives (geometry_msgs/PoseStamped, the arm's forward kinematics)."""
    return f"{arm}/tcp_pose"


def joint_states_topic(arm: str) -> str:
    """An arm driver's feedback (sensor_msgs/JointState joint1..6, gripper in metres), 200 Hz."""
    return f"{arm}/joint_states_single"


def joint_command_topic(arm: str) -> str:
    """An arm driver's command input (sensor_msgs/JointState)."""
    return f"{arm}/joint_ctrl_single"
