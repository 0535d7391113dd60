# FAN's own conventions on openpi's wire (the identity layout): joint signs as on PiPER-X, gripper in metres.
# Use it with `fan_ros serve` (its default) and with any model trained on FAN-layout data.
format: fan_ros/peer_layout@1
name: fan
signs: [1, 1, 1, 1, 1, 1, 1,  1, 1, 1, 1, 1, 1, 1]
gripper:
  kind: identity
cameras:
  cam_head: cam_high
  cam_front: cam_low
  cam_left_wrist: cam_left_wrist
  cam_right_wrist: cam_right_wrist
# Sent as captured (the sim's 96x96 or the camera's own size); set [224, 224] for a pi0-style model.
image_size: null
