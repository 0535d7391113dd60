# calibrate's parameters at their defaults (fan_ros run calibrate --help says the same). Copy, edit, then:
#   fan_ros run calibrate --ros-args --params-file <this file>    (or ros2 run / a launch file's parameters)
calibrate:
  ros__parameters:
    # session: made at startup (Calibration session: bags go to <bag_root>/<session>/ (default: the start time))
    # Folder of the calibration sessions (read at start)
    bag_root: "bags/calibration"
    # Folder the frozen stats files are written to (read at start)
    stats_dir: "config/stats"
    # Calibration checklist YAML (read at start)
    checklist: "config/calibration/checklist.yaml"
    # Embodiment name (config/embodiment/<name>.yaml) or YAML path (read at start)
    embodiment: "piper_x_bimanual"
    # Driver profile, config/drivers/<name>.yaml or a path: how the arm driver names its joints (piper_ros_main, piper_ros_no_aloha; the sim bridge is piper_ros_main) (read at start)
    driver: "piper_ros_main"
