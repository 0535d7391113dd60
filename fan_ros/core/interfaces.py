"""Names on the wire that several programs must agree on, in one place (relative names, so namespaces and remaps
work): topics, services, per-arm leaves and bag metadata. DESIGN.md's interface table lists the same.

Perception, what a deployed policy with context features subscribes to and what the sim bridge publishes
(on a robot: a perception stack and the arm drivers' forward kinematics): each object's pose and each arm's
tool-centre-point pose as geometry_msgs/PoseStamped in PERCEPTION_FRAME.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = [
    "NamespacedTopic", "joint_states_topic", "joint_command_topic",
    "TELEOP_ACTION_TOPIC", "POLICY_ACTION_TOPIC", "NORMALIZED_ACTION_TOPIC", "EPISODE_TOPIC",
    "NORM_STATS_TOPIC", "NORM_STATS_SERVICE", "DIAGNOSTICS_TOPIC", "CLOCK_TOPIC",
    "CALIBRATE_START_SERVICE", "CALIBRATE_STOP_SERVICE", "CALIBRATE_MARK_SERVICE", "CALIBRATE_FREEZE_SERVICE",
    "CHECKLIST_TOPIC", "RESET_EPISODE_SERVICE",
    "SCORE_TOPIC", "OBJECT_POSES_TOPIC", "camera_image_topic",
    "PERCEPTION_FRAME", "object_pose_topic", "tcp_pose_topic",
    "BAG_METADATA_NAME",
]

@dataclass(frozen=True)
class NamespacedTopic:
    """A topic of which there is one per arm, camera or object: `prefix` + name + `leaf`, e.g.
    joint_states_topic("left") == "left/joint_states_single"."""

    leaf: str
    prefix: str = ""

    def __call__(self, name: str) -> str:
        return f"{self.prefix}{name}/{self.leaf}"


# ---- the arm drivers (bridge or real PiPER-X driver), one pair per arm namespace ----------------------------
#: An arm driver's feedback (sensor_msgs/JointState joint1..6, gripper in metres), 200 Hz.
joint_states_topic = NamespacedTopic("joint_states_single")
#: An arm driver's command input (sensor_msgs/JointState).
joint_command_topic = NamespacedTopic("joint_ctrl_single")


# ---- actions and episodes ------------------------------------------------------------------------------------
#: What the operator commands, fan_ros_msgs/HybridAction in physical units (the calibration set's source).
TELEOP_ACTION_TOPIC = "teleop/action"
#: What the deployed policy commands, fan_ros_msgs/HybridAction in physical units with the stats fingerprint.
POLICY_ACTION_TOPIC = "fan/action"
#: The same actions in the frozen normalized coordinates, before denormalization (saturation is read here).
NORMALIZED_ACTION_TOPIC = "fan/action_normalized"
#: Episode boundaries in demonstration and policy bags.
EPISODE_TOPIC = "fan/episode"

# ---- the frozen statistics -----------------------------------------------------------------------------------
#: fan_ros_msgs/NormStats, reliable + transient local (stats_server).
NORM_STATS_TOPIC = "fan/norm_stats"
#: fan_ros_msgs/srv/GetNormStats (stats_server).
NORM_STATS_SERVICE = "fan/get_norm_stats"

# ---- calibration -----------------------------------------------------------------------------------------------
CALIBRATE_START_SERVICE = "calibrate/start_trajectory"
CALIBRATE_STOP_SERVICE = "calibrate/stop_trajectory"
CALIBRATE_MARK_SERVICE = "calibrate/mark_item"
CALIBRATE_FREEZE_SERVICE = "calibrate/freeze"
#: std_msgs/String JSON events: checklist marks and trajectory starts/stops (recorded into the session's bags).
CHECKLIST_TOPIC = "calibrate/checklist"

# ---- the policy node -----------------------------------------------------------------------------------------
#: std_srvs/Trigger: the next acting tick starts a new episode (the context's phase counts from it).
RESET_EPISODE_SERVICE = "~/reset_episode"

# ---- every node -------------------------------------------------------------------------------------------
DIAGNOSTICS_TOPIC = "diagnostics"
#: rosgraph_msgs/Clock, published by the bridge (sim time).
CLOCK_TOPIC = "/clock"

# ---- the simulated robot and its recordings ----------------------------------------------------------------
#: std_msgs/Float64, the task rubric's score (latched; the sim bridge).
SCORE_TOPIC = "sim/score"
#: The scene's object poses at each control step in a demonstrations bag (geometry_msgs/PoseArray, order = the
#: bag metadata's `objects`).
OBJECT_POSES_TOPIC = "sim/object_poses"


#: A camera's colour frames (sensor_msgs/Image), under its namespace (e.g. cam_front).
camera_image_topic = NamespacedTopic("color/image_raw")


# ---- perception ----------------------------------------------------------------------------------------------
#: The frame every perceived pose is expressed in: the sim's world frame (on a robot, the frame in which the
#: calibration of the arms' mounting and of the cameras puts both arms and the objects).
PERCEPTION_FRAME = "world"


#: Where a perceived object's pose arrives (geometry_msgs/PoseStamped).
object_pose_topic = NamespacedTopic("pose", prefix="perception/")
#: Where an arm's tool-centre-point pose arrives (geometry_msgs/PoseStamped, the arm's forward kinematics).
tcp_pose_topic = NamespacedTopic("tcp_pose")


# ---- bags ----------------------------------------------------------------------------------------------------
#: The MCAP metadata record every fan_ros bag carries (what recorded it, the stats fingerprint, ...).
BAG_METADATA_NAME = "fan_ros"
