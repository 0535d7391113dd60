# policy's parameters at their defaults (fan_ros run policy --help says the same). Copy, edit, then:
#   fan_ros run policy --ros-args --params-file <this file>    (or ros2 run / a launch file's parameters)
policy:
  ros__parameters:
    # Policy checkpoint folder (model.safetensors + metadata.json); backend torch (read at start)
    checkpoint: ""
    # Policy backend: torch (a checkpoint in this process) | openpi (a policy server speaking openpi's websocket protocol: openpi's serve_policy or fan_ros serve) (read at start)
    backend: "torch"
    # openpi: the policy server, ws://HOST:PORT (read at start)
    server_url: ""
    # openpi: the key `fan_ros serve --api-key` asks of clients on other machines (never recorded) (read at start)
    server_api_key: ""
    # openpi, required: node (this node normalizes, the server is identity) | server (physical values on the wire, the server normalizes with the frozen statistics) (read at start)
    normalization: ""
    # openpi: wire conventions, config/openpi/<name>_layout.yaml or a path: fan (FAN's own) | aloha (openpi's ALOHA servers: gripper 0=closed..1=open, absolute joint targets) | aloha_delta (ALOHA gripper, FAN's delta joints; fan_ros serve); its action_space must equal the server's fan_action_space (read at start)
    layout: "fan"
    # openpi: the prompt sent with every observation (fan_ros serve: the task name) (read at start)
    prompt: ""
    # openpi: first reconnect delay [s]; doubles per failed attempt (read at start [0, inf])
    reconnect_min_s: 0.25
    # openpi: largest reconnect delay [s] (read at start [0, inf])
    reconnect_max_s: 5.0
    # openpi: a reply later than this drops the connection (hold, reconnect) [s] (read at start [0, inf])
    request_timeout_s: 2.0
    # Where the statistics come from: server | file (read at start)
    stats_source: "server"
    # Statistics file when stats_source is 'file' (read at start)
    stats_file: ""
    # Control rate [Hz]: ticks follow the robot's joint states, one per period of their stamps (sim time under use_sim_time) (live [0.001, 1000])
    control_rate_hz: 30.0
    # Joint states that stopped arriving this long ago [s, wall clock] make the node hold (live [0.001, inf])
    stale_after_s: 0.2
    # Run the policy every N ticks, executing its action chunk in between (live [1, inf])
    replan_every: 1
    # Joint commands' speed for the PiPER driver, 1-100 % (sent as the command's last velocity); 0 = not sent: the driver's default (its profile's default_speed_percent: 100 for piper_ros_main, 30 for piper_ros_no_aloha) (read at start [0, 100])
    speed_percent: 0.0
    # Gripper force for the PiPER driver, 0.5-3 N (sent as the command's last effort); 0 = not sent (read at start [0, 3])
    gripper_effort: 0.0
    # Embodiment name or YAML path (read at start)
    embodiment: "piper_x_bimanual"
    # Driver profile, config/drivers/<name>.yaml or a path: how the arm driver names its joints (piper_ros_main, piper_ros_no_aloha; the sim bridge is piper_ros_main) (read at start)
    driver: "piper_ros_main"
    # auto (from the checkpoint, or the policy server's metadata 'single_arm') | true | false: keep the left arm still (read at start)
    single_arm: "auto"
    # Folder for this node's MCAP recording ('' = do not record) (read at start)
    record_dir: ""
    # Camera namespaces whose color/image_raw must be fresh to act (e.g. ['cam_head', 'cam_left_wrist']); [''] = none. A stale camera holds like a stale joint topic (read at start)
    cameras: [""]
    # The task to perform, from the checkpoint's task vocabulary ('' = its first task) (read at start)
    task: ""
    # A checkpoint or policy server with context: the perceived objects in its slot order ([''] = the ones the checkpoint's observation spec names; a server's metadata fan_context names them, and backend openpi needs them set) (read at start)
    perception_objects: [""]
    # A checkpoint or policy server with context: the task's horizon [s], the phase's denominator (0 = the checkpoint's observation spec's; backend openpi needs it set) (read at start [0, inf])
    horizon_s: 0.0
    # true: start unconfigured and wait for a lifecycle manager (ros2 lifecycle set NODE configure, then activate; nav2's lifecycle_manager); false: configure and activate at startup, a refusal ending the node. The lifecycle services (~/change_state, ~/get_state) exist either way (read at start)
    lifecycle: false
