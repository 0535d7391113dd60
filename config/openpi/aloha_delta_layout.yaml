# ALOHA's value conventions with FAN's hybrid actions: the dataset holds FAN's delta joints (to the state
# measured at each step) and absolute gripper targets in ALOHA's units, trained with openpi's
# LeRobotAlohaDataConfig(adapt_to_pi=True, use_delta_joint_actions=False); the server replies such deltas.
# The layout `fan_ros serve` speaks ALOHA with (a fan_ros checkpoint predicts delta actions).
# Facts and their sources: fan_ros/core/openpi_transforms.py; the gripper choice: aloha_layout.yaml.
format: fan_ros/peer_layout@2
name: aloha_delta
signs: [1, 1, 1, 1, 1, 1, 1,  1, 1, 1, 1, 1, 1, 1]
gripper:
  kind: linear
  open_m: 0.07
  closed_m: 0.0
  open: 1.0
  closed: 0.0
action_space: delta
# use_delta_joint_actions must be false: openpi's DeltaActions would subtract the state from deltas.
openpi:
  adapt_to_pi: true
  use_delta_joint_actions: false
cameras:
  cam_head: cam_high
  cam_front: cam_low
  cam_left_wrist: cam_left_wrist
  cam_right_wrist: cam_right_wrist
image_size: [224, 224]
