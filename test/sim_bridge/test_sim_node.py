"""The sim_bridge node: as a separate process over the wire, and its lockstep mode in-process."""

import math
import time

import numpy as np
import pytest

from conftest import ROOT  # noqa: F401  (the repo's test helpers: launch, probe, ros_domain fixtures)

SLACK = 1e-4  # PyBullet's soft joint limits (see test_sim_world)


def _stamp_ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def _status(array, name):
    status = next(s for s in array.status if s.name == name)
    return status, {kv.key: kv.value for kv in status.values}


def test_bridge_process_publishes_states_images_clamps_and_records(launch, probe, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import CameraInfo, Image, JointState

    from fan_ros.bagio.reader import bag_info
    from fan_ros.ros import qos
    from sim_bridge.world import joint_limits

    rec = tmp_path / "rec"
    bridge = launch("sim_bridge.node", "-p", "camera_width:=96", "-p", "camera_height:=96",
                    "-p", "camera_rate_hz:=10.0", "-p", f"record_dir:={rec}", "-p", "seed:=3")
    left = probe.collect(JointState, "left/joint_states_single", qos.STATE)
    right = probe.collect(JointState, "right/joint_states_single", qos.STATE)
    images = {cam: probe.collect(Image, f"cam_{cam}/color/image_raw", qos.IMAGE) for cam in ("front", "left_wrist")}
    infos = probe.collect(CameraInfo, "cam_front/color/camera_info", qos.IMAGE)
    clock = probe.collect(Clock, "/clock", qos.CLOCK)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    commands = {arm: probe.node.create_publisher(JointState, f"{arm}/joint_ctrl_single", qos.COMMAND)
                for arm in ("left", "right")}
    probe.spin_until(lambda: len(left) > 200 and all(len(v) >= 3 for v in images.values()) and infos,
                     40, "joint states and images")
    probe.spin_until(lambda: all(p.get_subscription_count() > 0 for p in commands.values()), 10, "the command subscriptions")

    # beyond the limits, by name, in an order of our own; and a NaN command that must be rejected
    beyond = JointState(name=["gripper", "joint4", "joint1"], position=[0.5, -3.0, 5.0])
    commands["right"].publish(beyond)
    commands["left"].publish(JointState(name=["joint2"], position=[math.nan]))
    limits = joint_limits()

    def clamped_and_reported():
        if not right or not diagnostics:
            return False
        q = np.array(right[-1].position)
        _, values = _status(diagnostics[-1], "sim_bridge: right arm")
        return abs(q[0] - limits[0, 1]) < 2e-3 and int(values["targets_clamped"]) >= 3
    probe.spin_until(clamped_and_reported, 30, "the clamped command to take effect and be reported")

    # joint states: 200 Hz of sim time, by the header stamps; names joint1..6 + gripper
    stamps = np.array([_stamp_ns(m.header.stamp) for m in left])
    steps = np.diff(stamps)
    assert np.all(steps % 5_000_000 == 0) and np.all(steps > 0) and np.median(steps) == 5_000_000
    assert len(stamps) - 1 >= 0.9 * (stamps[-1] - stamps[0]) / 5_000_000
    assert list(left[-1].name) == ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "gripper"]
    # measured positions of the over-commanded arm stay inside the limits
    for msg in right:
        q = np.array(msg.position)
        assert np.all(q >= limits[:, 0] - SLACK) and np.all(q <= limits[:, 1] + SLACK), q
    q = np.array(right[-1].position)
    assert q[3] == pytest.approx(limits[3, 0], abs=2e-3)
    # the NaN command was rejected and counted; the left arm kept its target
    status, values = _status(diagnostics[-1], "sim_bridge: left arm")
    assert int(values["commands_rejected"]) == 1 and "joint2" not in values["last_clamped_joints"]
    assert abs(left[-1].position[1] - 1.745) < 1e-2
    # images of the configured size, stamped with sim time at 10 Hz; camera_info to match
    for frames in images.values():
        msg = frames[-1]
        assert (msg.height, msg.width, msg.encoding, msg.step, len(msg.data)) == (96, 96, "rgb8", 288, 96 * 96 * 3)
        assert _stamp_ns(msg.header.stamp) % 100_000_000 == 0
        assert np.frombuffer(bytes(msg.data), np.uint8).std() > 5
    assert (infos[-1].width, infos[-1].height) == (96, 96) and infos[-1].k[2] == 47.5
    assert clock and _stamp_ns(clock[-1].clock) > 0

    assert bridge.stop() == 0, bridge.output()
    low, cams = bag_info(rec / "sim_bridge.mcap"), bag_info(rec / "sim_bridge_images.mcap")
    assert low.kind == cams.kind == "sim_bridge"
    assert {"/left/joint_states_single", "/right/joint_states_single", "/clock", "/diagnostics",
            "/left/joint_ctrl_single", "/right/joint_ctrl_single"} <= set(low.topics)
    assert not any("cam_" in t for t in low.topics)
    assert {f"/cam_{c}/color/{s}" for c in ("front", "head", "left_wrist", "right_wrist")
            for s in ("image_raw", "camera_info")} == set(cams.topics)
    assert low.topics["/right/joint_ctrl_single"].count == 1
    assert low.topics["/left/joint_states_single"].count >= len(left)


def test_bridge_refuses_a_bad_parameter(launch):
    bridge = launch("sim_bridge.node", "-p", "scene:=kitchen", "-p", "camera_rate_hz:=0.0")
    assert bridge.wait(timeout=30) == 1
    assert "scene must be one of" in bridge.output()
    # a declared range (listed by `fan_ros run sim_bridge --help`): rclpy refuses, the parameter named
    bridge = launch("sim_bridge.node", "-p", "camera_rate_hz:=500.0")
    assert bridge.wait(timeout=30) == 1
    assert "parameter 'camera_rate_hz'" in bridge.output()


def _lockstep_run(domain: int, commands: np.ndarray) -> tuple[np.ndarray, int]:
    """Run the bridge in lockstep in-process with a commander that answers each boundary state with
    commands[k]; returns the right arm's joint states (stamp and positions) and the timeouts counted."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from fan_ros.ros import qos
    from sim_bridge.node import Schedule, SimBridgeNode
    from sim_bridge.world import JOINT_NAMES

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    overrides = [Parameter("lockstep", value=True), Parameter("camera_rate_hz", value=0.0),
                 Parameter("lockstep_timeout_s", value=0.0), Parameter("scene", value="tabletop"),
                 Parameter("seed", value=5), Parameter("real_time_factor", value=0.0),
                 Parameter("renderer", value="tiny")]
    bridge = SimBridgeNode(context=context, parameter_overrides=overrides)
    commander = rclpy.create_node("commander", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(bridge)
    executor.add_node(commander)
    publishers = {arm: commander.create_publisher(JointState, f"{arm}/joint_ctrl_single", qos.COMMAND)
                  for arm in ("left", "right")}
    boundaries = {Schedule(30.0).step_of(k) * 5_000_000: k for k in range(len(commands))}
    rows = []

    def on_state(arm, msg):
        t = _stamp_ns(msg.header.stamp)
        if arm == "right":
            rows.append([t, *msg.position])
        k = boundaries.get(t)
        if k is not None:
            cmd = JointState(name=list(JOINT_NAMES), position=[float(v) for v in commands[k, int(arm == "right")]])
            cmd.header.stamp = msg.header.stamp
            publishers[arm].publish(cmd)

    for arm in ("left", "right"):
        commander.create_subscription(JointState, f"{arm}/joint_states_single",
                                      lambda msg, arm=arm: on_state(arm, msg), qos.STATE)
    try:
        end = Schedule(30.0).step_of(len(commands)) * 5_000_000
        deadline = time.monotonic() + 20
        while (not rows or rows[-1][0] < end) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        timeouts = bridge._lockstep_timeouts
    finally:
        executor.shutdown()
        bridge.destroy_node()
        commander.destroy_node()
        rclpy.try_shutdown(context=context)
    return np.array(rows), timeouts


def test_lockstep_runs_are_bitwise_identical(ros_domain):
    from sim_bridge.world import READY_POSE

    rng = np.random.default_rng(0)
    commands = READY_POSE + rng.normal(0, 0.2, (24, 2, 7)) * [1, 1, 1, 1, 1, 1, 0.1]
    first, t1 = _lockstep_run(ros_domain, commands)
    second, t2 = _lockstep_run(ros_domain, commands)
    assert t1 == t2 == 0
    n = min(len(first), len(second))
    assert first[-1, 0] >= 24 * 1e9 / 30 - 5e6  # it ran through all 24 control periods
    assert np.array_equal(np.diff(first[:, 0]), np.full(len(first) - 1, 5e6))  # every step, in order
    assert first[:n].tobytes() == second[:n].tobytes()
    assert np.ptp(first[:, 1]) > 0.05  # the commands moved the arm


def test_lockstep_waits_for_peers_then_advances_on_the_timeout_alone(ros_domain):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from fan_ros.ros import qos
    from sim_bridge.node import Schedule, SimBridgeNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    bridge = SimBridgeNode(context=context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("camera_rate_hz", value=0.0),
        Parameter("lockstep_timeout_s", value=0.05), Parameter("active_arms", value=["right"]),
        Parameter("real_time_factor", value=0.0), Parameter("renderer", value="tiny")])
    silent = rclpy.create_node("silent_commander", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(bridge)
    executor.add_node(silent)
    try:
        deadline = time.monotonic() + 0.5
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert bridge.world.steps == 0  # no peers yet: the sim stays at t = 0
        silent.create_publisher(JointState, "right/joint_ctrl_single", qos.COMMAND)
        seen = []
        silent.create_subscription(JointState, "right/joint_states_single", seen.append, qos.STATE)
        deadline = time.monotonic() + 10
        while bridge._lockstep_timeouts < 4 and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert bridge._lockstep_timeouts >= 4
        # each timeout released exactly one control period (7, 7, 6, ... steps: 30 Hz on 200 Hz physics)
        assert bridge.world.steps == Schedule(30.0).step_of(bridge._lockstep_timeouts)
    finally:
        executor.shutdown()
        bridge.destroy_node()
        silent.destroy_node()
        rclpy.try_shutdown(context=context)


def test_task_parameter_scores_the_run_on_sim_score_diagnostics_and_the_recording(ros_domain, tmp_path):
    """The expert drives the bridge over the wire in lockstep; sim/score climbs to what an offline rollout
    gives, at 1 Hz of sim time, and the final score is recorded at shutdown."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64

    from fan_ros.bagio.reader import read_messages
    from fan_ros.ros import qos
    from sim_bridge.node import Schedule, SimBridgeNode
    from sim_bridge.world import JOINT_NAMES

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    bridge = SimBridgeNode(context=context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("camera_rate_hz", value=0.0),
        Parameter("lockstep_timeout_s", value=0.0), Parameter("task", value="press_button"),
        Parameter("seed", value=4), Parameter("real_time_factor", value=0.0), Parameter("renderer", value="tiny"),
        Parameter("record_dir", value=str(tmp_path))])
    commander = rclpy.create_node("expert_commander", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(bridge)
    executor.add_node(commander)
    publishers = {arm: commander.create_publisher(JointState, f"{arm}/joint_ctrl_single", qos.COMMAND)
                  for arm in ("left", "right")}
    scores, diagnostics = [], []
    commander.create_subscription(Float64, "sim/score", lambda m: scores.append(m.data), qos.LATCHED)
    commander.create_subscription(DiagnosticArray, "diagnostics", diagnostics.append, qos.DIAGNOSTICS)
    periods = 181  # through sim time 6 s: the score of the 5.5 s task goes out at t = 6 s
    boundaries = {Schedule(30.0).step_of(k) * 5_000_000 for k in range(periods)}
    last = [0]

    def on_state(arm, msg):
        t = _stamp_ns(msg.header.stamp)
        last[0] = max(last[0], t)
        if t in boundaries:
            target = bridge.task.expert(bridge.world)  # in-process: the scripted expert reads the bridge's world
            i = 0 if arm == "left" else 7
            cmd = JointState(name=list(JOINT_NAMES), position=[float(v) for v in target[i:i + 7]])
            cmd.header.stamp = msg.header.stamp
            publishers[arm].publish(cmd)

    for arm in ("left", "right"):
        commander.create_subscription(JointState, f"{arm}/joint_states_single",
                                      lambda msg, arm=arm: on_state(arm, msg), qos.STATE)
    try:
        deadline = time.monotonic() + 30
        while (last[0] < 6_000_000_000 or len(scores) < 7) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert bridge._lockstep_timeouts == 0
        status = next(s for d in reversed(diagnostics) for s in d.status if s.name == "sim_bridge: task")
    finally:
        executor.shutdown()
        bridge.destroy_node()
        commander.destroy_node()
        rclpy.try_shutdown(context=context)
    assert scores[0] == 0.0 and scores[-1] == 100.0 and scores == sorted(scores)  # at t = 0, 1, ..., 6 s
    values = {kv.key: kv.value for kv in status.values}
    assert values["task"] == "press_button" and values["score"] == "100" and "press +50" in values["stages"]
    recorded = [m for m in read_messages(tmp_path / "sim_bridge.mcap", topics=["/sim/score"])]
    assert len(recorded) == len(scores) + 1  # and once more at shutdown
    from fan_ros.bagio.typestore import fan_typestore

    final = fan_typestore().deserialize_cdr(recorded[-1].data, recorded[-1].typename)
    assert final.data == 100.0
