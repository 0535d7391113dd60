# Piper_ros (agilexrobotics/Piper_ros) as on its main ROS 2 tree: the node declares `gripper_exist`.
# Facts read from the driver's source (src/piper/piper/piper_ctrl_single_node.py), not copied code.
name: piper_ros_main
description: >-
  Piper_ros main (ROS 2): piper_single_ctrl publishes joint1..joint6 and gripper (m of opening) on
  joint_states_single at 200 Hz, stamped with the CAN feedback time, and stops publishing while any position is
  beyond +-3.5; it reads joint commands by name (a missing joint is sent as 0) and the gripper as position[6].
checked_against: agilexrobotics/Piper_ros src/piper/piper/piper_ctrl_single_node.py @ 95330bca1ca5ccd72b8a0aea5670fa09194a4573
joint_names: {joint1: joint1, joint2: joint2, joint3: joint3, joint4: joint4, joint5: joint5, joint6: joint6, gripper: gripper}
commands_by: name
gripper_parameter: gripper_exist
gripper_scale_parameter: gripper_val_mutiple   # (sic) an integer 0..10, multiplies the gripper command
default_speed_percent: 100    # a command without a 7-entry velocity moves at full speed
enable:
  auto_enable_parameter: auto_enable   # default false in the node; its launch files set true
  auto_enable_timeout_s: 5             # then it logs "Automatic enable timeout, exiting program" and shuts down
  service: enable_srv                  # piper_msgs/srv/Enable (bool enable_request -> bool enable_response), 5 s timeout
  topic: enable_flag                   # std_msgs/Bool: true enables at once, without checking the motors
python_dependencies: [piper_sdk, python-can, scipy]
