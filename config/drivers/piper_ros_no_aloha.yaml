# Piper_ros's no-aloha ROS 2 trees (ros-humble-no-aloha, the branch many users run; there is no jazzy branch):
# the node declares `girpper_exist` (sic). Facts read from the driver's source, not copied code.
name: piper_ros_no_aloha
description: >-
  Piper_ros ros-humble-no-aloha: piper_single_ctrl publishes joint0..joint6 (joint6 is the gripper, m of opening)
  on joint_states_single at 200 Hz, stamped with the ROS clock; it reads joint commands by position (it needs
  all 7: joint1..joint6 then the gripper) and ignores their names.
checked_against: agilexrobotics/Piper_ros src/piper/piper/piper_ctrl_single_node.py @ e65c265dec5091972cbb0d41365251c29408a818
joint_names: {joint1: joint0, joint2: joint1, joint3: joint2, joint4: joint3, joint5: joint4, joint6: joint5, gripper: joint6}
commands_by: position
gripper_parameter: girpper_exist
gripper_scale_parameter: ''    # none; the gripper command is clamped to 0..0.08 m
default_speed_percent: 30      # a command without a 7-entry velocity moves at 30 %
enable:
  auto_enable_parameter: auto_enable   # default false in the node; its launch file sets true
  auto_enable_timeout_s: 5             # then its publishing thread exits: joint states stop, the process may stay
  service: enable_srv                  # piper_msgs/srv/Enable, 5 s timeout
  topic: enable_flag                   # std_msgs/Bool
python_dependencies: [piper_sdk, python-can, scipy]
