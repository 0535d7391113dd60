# PiPER-X bimanual embodiment: the one definition of the 14-D state and hybrid action layout.
# Joint limits are the SDK limits the controller enforces (AgileX piper_sdk, PiPER-X config; the public URDFs
# disagree on joints 4-6, and the SDK's are what the arm obeys).
name: piper_x_bimanual
arms: [left, right]
# Per-arm joint names (left/joint_states_single, right/joint_ctrl_single, ...) as Piper_ros main names them;
# another driver's names map onto these through its profile (config/drivers/).
arm_joint_names: [joint1, joint2, joint3, joint4, joint5, joint6, gripper]
gripper_joint: gripper
# Limits per arm joint: [lower, upper] in rad for joints, metres for the gripper opening.
joint_limits:
  joint1: [-2.6179, 2.6179]
  joint2: [0.0, 3.14]
  joint3: [-2.967, 0.0]
  joint4: [-1.553343, 1.553343]
  joint5: [-1.553343, 1.553343]
  joint6: [-2.0944, 2.0944]
  gripper: [0.0, 0.07]
# Largest delta-joint command a single 30 Hz policy step may apply, rad (safety limit of the policy node).
max_joint_delta_per_step: 0.1
# The arm that stays active in single-arm tasks; the other arm's seven action dims are clamped to zero.
single_arm_active: right
# Control rate of the hybrid action, Hz.
action_rate_hz: 30.0
