# FAN's own conventions on openpi's wire (the identity layout): joint signs as on PiPER-X, gripper in metres,
# FAN's hybrid actions (delta joints to the state measured at each step, absolute gripper).
# Use it with `fan_ros serve` (its default) and with an openpi model trained on FAN's own vectors under
# LeRobotAlohaDataConfig(adapt_to_pi=False, use_delta_joint_actions=False): then openpi's model sees FAN's
# numbers unchanged and the frozen file is its norm_stats.json, bit for bit.
format: fan_ros/peer_layout@2
name: fan
signs: [1, 1, 1, 1, 1, 1, 1,  1, 1, 1, 1, 1, 1, 1]
gripper:
  kind: identity
action_space: delta
openpi:
  adapt_to_pi: false
  use_delta_joint_actions: false
cameras:
  cam_head: cam_high
  cam_front: cam_low
  cam_left_wrist: cam_left_wrist
  cam_right_wrist: cam_right_wrist
# Sent as captured (the sim's 96x96 or the camera's own size); set [224, 224] for a pi0-style model.
image_size: null
