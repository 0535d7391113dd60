# openpi's ALOHA, as openpi's own ALOHA configs use it: LeRobotAlohaDataConfig with its defaults
# (adapt_to_pi=True, use_delta_joint_actions=True), a dataset of standard ALOHA vectors with absolute joint
# targets as actions, and a server that replies absolute joint targets.
# Loaded by `policy` (parameter layout:=aloha, against an openpi server) and `fan_ros stats export/verify
# --layout aloha`. `fan_ros serve` refuses it: a fan_ros checkpoint predicts delta actions (aloha_delta).
# Every convention that differs from FAN's is written here; nothing is inferred. Facts and their sources:
# fan_ros/core/openpi_transforms.py (openpi commit 15a9616).
format: fan_ros/peer_layout@2
name: aloha
# The wire = standard ALOHA space, FAN order: left joint1..6, left gripper, right joint1..6, right gripper.
# Joints go as measured (radians, PiPER-X's signs): standard ALOHA data is not flipped; openpi's server flips
# joints 2 and 3 itself (aloha_policy._joint_flip_mask) when adapt_to_pi, so a flip here would apply twice.
signs: [1, 1, 1, 1, 1, 1, 1,  1, 1, 1, 1, 1, 1, 1]
# ALOHA's gripper is normalized, 0 = closed .. 1 = open (examples/aloha_real/real_env.py; the state is the
# finger position between PUPPET_GRIPPER_POSITION_CLOSE 0.01844 m and _OPEN 0.05800 m, the action the gripper
# joint between PUPPET_GRIPPER_JOINT_CLOSE -0.6213 rad and _OPEN 1.4910 rad).
# Our choice for PiPER-X, whose gripper is measured and commanded in the same metres (0.0 closed .. 0.07 open,
# config/embodiment): one linear map for state and action alike, opening / 0.07, so 0 and 1 are PiPER's own
# closed and open limits, as ALOHA normalizes between its own. PiPER has no linkage like ALOHA's: openpi's
# angular correction (adapt_to_pi) then bends PiPER's linear opening the way it straightens ALOHA's.
gripper:
  kind: linear
  open_m: 0.07
  closed_m: 0.0
  open: 1.0
  closed: 0.0
# The wire's actions are absolute joint targets (ALOHA's action is the arm's qpos target): the node sends
# target - measured as the delta, the measured state being the one of the tick each step runs on.
action_space: absolute
# The server's TrainConfig (LeRobotAlohaDataConfig): what openpi does before Normalize, hence what
# `stats export --layout aloha` computes the statistics of.
openpi:
  adapt_to_pi: true
  use_delta_joint_actions: true
# Our camera namespaces -> openpi's ALOHA image keys (images go as uint8 CHW).
cameras:
  cam_head: cam_high
  cam_front: cam_low
  cam_left_wrist: cam_left_wrist
  cam_right_wrist: cam_right_wrist
# The robot side resizes with padding (openpi_client.image_tools.resize_with_pad) before sending; null = as captured.
image_size: [224, 224]
