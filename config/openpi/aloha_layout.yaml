# openpi's ALOHA layout, for pi0/pi0.5 checkpoints fine-tuned with openpi's Aloha transforms (adapt_to_pi).
# Loaded by `policy` (parameter layout:=aloha), `fan_ros serve --layout aloha`, `fan_ros stats export/verify
# --layout aloha`. Every convention that differs from FAN's is written here; nothing is inferred.
format: fan_ros/peer_layout@1
name: aloha
# One sign per dim, FAN order: left joint1..6, left gripper, right joint1..6, right gripper.
# openpi's joint flip mask (aloha_policy._joint_flip_mask): joints 2 and 3 of each arm point the other way.
# Applied to joint positions (state) and joint deltas (actions) alike; gripper dims must stay 1.
signs: [1, -1, -1, 1, 1, 1, 1,  1, -1, -1, 1, 1, 1, 1]
# FAN: gripper opening in metres (PiPER-X: 0.0 closed .. 0.07 open). Peer: 0 = open .. 1 = closed.
# Affine on absolute values (the state's gripper and the action's gripper target are both absolute).
gripper:
  kind: linear
  open_m: 0.07
  closed_m: 0.0
  open: 0.0
  closed: 1.0
# Our camera namespaces -> openpi's ALOHA image keys (images go as uint8 CHW).
cameras:
  cam_head: cam_high
  cam_front: cam_low
  cam_left_wrist: cam_left_wrist
  cam_right_wrist: cam_right_wrist
# The robot side resizes with padding (openpi_client.image_tools.resize_with_pad) before sending; null = as captured.
image_size: [224, 224]
