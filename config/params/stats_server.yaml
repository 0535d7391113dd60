# stats_server's parameters at their defaults (fan_ros run stats_server --help says the same). Copy, edit, then:
#   fan_ros run stats_server --ros-args --params-file <this file>    (or ros2 run / a launch file's parameters)
stats_server:
  ros__parameters:
    # Frozen statistics file (fan_ros/norm_stats@1) to serve; required (read at start)
    stats_file: ""
    # Folder for this node's MCAP recording ('' = do not record) (read at start)
    record_dir: ""
