# teleop's parameters at their defaults (fan_ros run teleop --help says the same). Copy, edit, then:
#   fan_ros run teleop --ros-args --params-file <this file>    (or ros2 run / a launch file's parameters)
teleop:
  ros__parameters:
    # Command source: one of scripted, replay, keyboard (read at start)
    source: "scripted"
    # Embodiment name or YAML path (read at start)
    embodiment: "piper_x_bimanual"
    # Driver profile, config/drivers/<name>.yaml or a path: how the arm driver names its joints (piper_ros_main, piper_ros_no_aloha; the sim bridge is piper_ros_main) (read at start)
    driver: "piper_ros_main"
    # Command and action rate (Hz; 0 = the embodiment's action rate) (read at start)
    rate_hz: 0.0
    # Joint states older than this (s) make teleop hold the measured position (read at start)
    stale_s: 0.25
    # scripted: seed of the calibration routine (read at start)
    seed: 0
    # scripted: stretch (>1) or shorten (<1) the trajectories (read at start)
    duration_scale: 1.0
    # scripted: which trajectories to play: an index, a list [0, 3] or '0,3' ('' = all 8) (read at start)
    trajectories: ""
    # scripted: call calibrate's start/mark/stop services and freeze at the end (read at start)
    drive_calibration: false
    # freeze_name: made at startup (scripted: name of the stats file calibrate/freeze writes (<stats_dir>/<name>.json))
    # scripted: freeze even if calibrate reports missing checklist items (read at start)
    force_freeze: false
    # scripted/replay: exit when done (else hold the last command) (read at start)
    exit_when_done: true
    # scripted: how long to wait for calibrate's services (s) (read at start)
    service_timeout_s: 15.0
    # scripted: how long calibrate/freeze may take (s); it reads the whole session (read at start)
    freeze_timeout_s: 300.0
    # replay: the bag whose commands (or teleop/action) to replay (read at start)
    bag: ""
    # replay: playback speed (2.0 = twice as fast) (read at start)
    replay_speed: 1.0
    # replay/keyboard: clamp the left arm's seven action dims to zero (read at start)
    single_arm: false
    # keyboard: joint step per key press (rad) (read at start)
    key_step: 0.05
    # Folder for this node's MCAP recording ('' = do not record) (read at start)
    record_dir: ""
    # Joint commands' speed for the PiPER driver, 1-100 % (sent as the command's last velocity); 0 = not sent: the driver's default (its profile's default_speed_percent: 100 for piper_ros_main, 30 for piper_ros_no_aloha) (read at start [0, 100])
    speed_percent: 0.0
    # Gripper force for the PiPER driver, 0.5-3 N (sent as the command's last effort); 0 = not sent (read at start [0, 3])
    gripper_effort: 0.0
