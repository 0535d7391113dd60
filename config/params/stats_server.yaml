# stats_server's parameters at their defaults (fan_ros run stats_server --help says the same). Copy, edit, then:
#   fan_ros run stats_server --ros-args --params-file <this file>    (or ros2 run / a launch file's parameters)
stats_server:
  ros__parameters:
    # Frozen statistics file (fan_ros/norm_stats@1) to serve; required (read at start)
    stats_file: ""
    # Folder for this node's MCAP recording ('' = do not record) (read at start)
    record_dir: ""
    # true: start unconfigured and wait for a lifecycle manager (ros2 lifecycle set NODE configure, then activate; nav2's lifecycle_manager); false: configure and activate at startup, a refusal ending the node. The lifecycle services (~/change_state, ~/get_state) exist either way (read at start)
    lifecycle: false
