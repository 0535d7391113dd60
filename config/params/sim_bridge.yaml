# sim_bridge's parameters at their defaults (fan_ros run sim_bridge --help says the same). Copy, edit, then:
#   fan_ros run sim_bridge --ros-args --params-file <this file>    (or ros2 run / a launch file's parameters)
sim_bridge:
  ros__parameters:
    # Width of every camera image, pixels (read at start [1, inf])
    camera_width: 160
    # Height of every camera image, pixels (read at start [1, inf])
    camera_height: 120
    # Camera frame rate in sim time, Hz (0 = no cameras; on 2 cores four cameras at 30 Hz do not keep real time: fewer cameras, a lower rate or real_time_factor < 1 do) (read at start [0, 200])
    camera_rate_hz: 30.0
    # Camera namespaces to render and publish (a subset of the four; fewer cameras leave more of the frame-rate budget to the others) (read at start)
    cameras: ["cam_front", "cam_head", "cam_left_wrist", "cam_right_wrist"]
    # Rate of the perception/<object>/pose topics in sim time, Hz (0 = publish no perception: neither these nor <arm>/tcp_pose, which comes with every joint state) (read at start [0, 200])
    perception_rate_hz: 30.0
    # Joint state rate in sim time, Hz (above 0, at most the 200 Hz physics rate) (read at start [-inf, 200])
    state_rate_hz: 200.0
    # Scene on the table, one of ['cook_bread', 'empty', 'fold_towel', 'fold_tshirt', 'hang_cup', 'pack_bag', 'place_cola', 'place_fruits', 'press_button', 'pretrain_blocks', 'push_box', 'stack_bowls', 'tabletop'] (read at start)
    scene: "tabletop"
    # Seed of the object layout (same seed, same commands: same run) (read at start)
    seed: 0
    # Sim seconds per wall second (0 = as fast as possible) (read at start [0, inf])
    real_time_factor: 1.0
    # Deterministic mode: advance one control period only after a command from every active arm (or lockstep_timeout_s); see the module docstring for the exact rule (read at start)
    lockstep: false
    # Control period of lockstep mode, Hz (above 0, at most 200) (read at start [-inf, 200])
    control_rate_hz: 30.0
    # Lockstep: wall seconds to wait for commands before advancing anyway (0 = wait forever) (read at start [0, inf])
    lockstep_timeout_s: 1.0
    # Lockstep: the arms whose commands release each control period (read at start)
    active_arms: ["left", "right"]
    # Folder for the MCAP recordings ('' = do not record): sim_bridge.mcap (states, commands, clock, diagnostics) and sim_bridge_images.mcap (cameras) (read at start)
    record_dir: ""
    # Task to reset the world with and score on sim/score ('' = no task), one of ['cook_bread', 'fold_towel', 'fold_tshirt', 'hang_cup', 'pack_bag', 'place_cola', 'place_fruits', 'press_button', 'push_box', 'stack_bowls']; it picks its own scene (read at start)
    task: ""
    # Camera renderer: auto (TINY up to 160x120, where it is faster; EGL above if it loads, else TINY), egl or tiny (read at start)
    renderer: "auto"
