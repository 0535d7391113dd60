"""issue 27: no input ends the policy node or drives its rate. A live policy node (real process, real stats
server) gets a 1 kHz stream of every malformed input kind for FLOOD_S seconds (60 by default): joint states with
a joint named twice, a joint missing, lengths that disagree, NaN, valid positions whose stamps jump +/-1000 s;
camera frames of another encoding, size or step; statistics messages that cannot be parsed; parameter sets of
the wrong type or range. During the flood the command rate stays at or under the control rate; afterwards the
node is alive and acting at 30 Hz again."""

from __future__ import annotations

import os
import time

import numpy as np
import pytest

from conftest import ROOT

pytestmark = pytest.mark.slow

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
FLOOD_S = float(os.environ.get("FAN_ROS_FLOOD_S", "60"))
RATE_HZ = 30.0


def hostile_inputs(probe, follower, embodiment):
    """(name, publish) for each malformed input kind; publish() sends one message of it."""
    from builtin_interfaces.msg import Time
    from fan_ros_msgs.msg import NormStats as NormStatsMsg
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters
    from sensor_msgs.msg import Image, JointState

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos
    from fan_ros.ros.conversions import norm_stats_msg

    node = probe.node
    joints = list(embodiment.arm_joint_names)
    states = {arm: node.create_publisher(JointState, f"{arm}/joint_states_single", qos.STATE) for arm in embodiment.arms}
    camera = node.create_publisher(Image, "cam_test/color/image_raw", qos.IMAGE)
    stats = node.create_publisher(NormStatsMsg, "fan/norm_stats", qos.LATCHED)
    parameters = node.create_client(SetParameters, "policy/set_parameters")
    bad_stats = norm_stats_msg(NormStats.load(SAMPLE), Time())
    bad_stats.provenance_json = "[" * 5000 + "]" * 5000
    nan_stats = norm_stats_msg(NormStats.load(SAMPLE), Time())
    nan_stats.action.q01 = [float("nan")] * len(nan_stats.action.q01)
    flip = {"n": 0}

    def state(arm, names, positions, stamp=None):
        def send():
            msg = JointState(name=names, position=[float(p) for p in positions])
            msg.header.stamp = stamp() if stamp else node.get_clock().now().to_msg()
            states[arm].publish(msg)
        return send

    def jumping_stamp():
        flip["n"] += 1
        now = node.get_clock().now().nanoseconds / 1e9 + (1000.0 if flip["n"] % 2 else -1000.0)
        return Time(sec=int(now), nanosec=int((now % 1) * 1e9))

    def right_now():  # valid positions (where the arm is), only the stamp lies
        return follower.q[embodiment.arm_slice("right")]

    def image(encoding, width, height, step, size):
        def send():
            camera.publish(Image(width=width, height=height, step=step, encoding=encoding, data=bytes(size)))
        return send

    def parameter(name, value):
        def send():
            if parameters.service_is_ready():
                request = SetParameters.Request(parameters=[Parameter(name=name, value=value)])
                parameters.call_async(request)
        return send

    right = lambda: follower.q[embodiment.arm_slice("right")]  # noqa: E731
    return [
        ("joint named twice", state("left", joints[:1] + joints[:-1], np.zeros(7))),
        ("joint missing", state("right", joints[:-1], np.zeros(6))),
        ("names and positions disagree", state("left", joints, np.zeros(6))),
        ("NaN position", state("right", joints, [float("nan")] * 7)),
        ("stamps jumping +/-1000 s", lambda: state("right", joints, right_now(), jumping_stamp)()),
        ("mono8 frame", image("mono8", 32, 32, 32, 1024)),
        ("frame bytes short", image("rgb8", 4, 2, 12, 7)),
        ("frame step short", image("rgb8", 4, 2, 8, 16)),
        ("frame without pixels", image("rgb8", 0, 0, 0, 0)),
        ("16-bit depth frame", image("16UC1", 4, 2, 8, 16)),
        ("statistics nested 5000 deep", lambda: stats.publish(bad_stats)),
        ("statistics with NaN", lambda: stats.publish(nan_stats)),
        ("control rate a string", parameter("control_rate_hz", ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="fast"))),
        ("control rate negative", parameter("control_rate_hz", ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=-30.0))),
        ("replan_every zero", parameter("replan_every", ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=0))),
    ], right


def commands_per_second(follower, since: float, until: float) -> float:
    times = [t for t, arm, _ in follower.commands if arm == "right" and since <= t < until]
    return len(times) / (until - since)


def test_a_policy_node_under_a_1khz_flood_of_malformed_inputs_keeps_its_rate_and_acts_afterwards(
        launch, probe, follower, checkpoint, embodiment):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction
    from sensor_msgs.msg import Image

    from fan_ros.ros import qos

    good_camera = probe.node.create_publisher(Image, "cam_test/color/image_raw", qos.IMAGE)
    probe.node.create_timer(0.05, lambda: good_camera.publish(Image(width=4, height=2, encoding="rgb8", step=12, data=bytes(24))))
    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    policy = launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "cameras:=['cam_test']",
                    "-p", "stale_after_s:=0.5", "-p", f"control_rate_hz:={RATE_HZ}")
    probe.spin_until(lambda: len(actions) >= 30, 60, "the policy acting before the flood")

    kinds, _ = hostile_inputs(probe, follower, embodiment)
    sent = {name: 0 for name, _ in kinds}
    turn = {"i": 0}

    def flood():  # 10 messages every 10 ms: 1 kHz, the kinds in turn
        for _ in range(10):
            name, send = kinds[turn["i"] % len(kinds)]
            turn["i"] += 1
            send()
            sent[name] += 1

    timer = probe.node.create_timer(0.01, flood)
    started = time.monotonic()
    probe.spin_for(FLOOD_S)
    timer.cancel()
    ended = time.monotonic()
    assert policy.proc.poll() is None, f"the policy node ended under the flood:\n{policy.output()}"
    total = sum(sent.values())
    assert total >= 0.5 * 1000 * FLOOD_S, f"only {total} hostile messages sent in {FLOOD_S} s"  # (a loaded probe)
    during = commands_per_second(follower, started + 1.0, ended)
    assert during <= RATE_HZ * 1.05, f"{during:.1f} commands/s during the flood (control rate {RATE_HZ} Hz)"

    # afterwards: the statistics come back from the server (asked once a second) and the node acts at its rate
    count = len(actions)
    probe.spin_until(lambda: len(actions) >= count + 30, 30, "acting again after the flood")
    window = time.monotonic()
    probe.spin_for(3.0)
    after = commands_per_second(follower, window, window + 3.0)
    acted = sum(1 for a in actions[count:])
    assert RATE_HZ * 0.8 <= after <= RATE_HZ * 1.05, f"{after:.1f} commands/s after the flood"
    assert acted > 30 and policy.proc.poll() is None
    assert "Traceback" not in policy.output()
    # the node saw the flood: the malformed joint states and frames counted as refused, holds by kind
    refused = [int(kv.value) for array in diagnostics for status in array.status if status.name == "policy"
               for kv in status.values if kv.key == "inputs_refused"]
    assert refused and max(refused) >= 0.2 * total, (max(refused, default=0), total)


HOSTILE_REPLIES = [
    {"actions": [[0.0] * 14, [0.0] * 13]},  # ragged (numpy's ValueError ended the node)
    {"actions": "fourteen"},
    {"actions": [[True] * 14]},
    {"actions": np.zeros((4, 13))},
    {"actions": np.full((4, 14), np.nan)},
    {"actions": np.zeros((0, 14))},
    {"no_actions": 1},
    [1, 2, 3],
    {"actions": {"a": 1}},
]


def test_a_policy_node_fed_every_malformed_server_reply_holds_on_each_and_acts_on_the_good_ones(
        launch, probe, follower, checkpoint, websocket_servers):
    """backend openpi against a server (in this process, speaking openpi's protocol with the real ServedPolicy's
    metadata) whose replies cycle through malformed ones and good ones: the node survives each and acts."""
    from fan_ros_msgs.msg import HybridAction
    from openpi_client import msgpack_numpy

    from fan_ros.config import load_layout
    from fan_ros.policy.serving import ServedPolicy
    from fan_ros.ros import qos

    served = ServedPolicy(str(checkpoint), "node", load_layout("fan"))
    packer = msgpack_numpy.Packer()
    answered = {"good": 0, "bad": 0}

    def handler(websocket):
        websocket.send(packer.pack(served.metadata))
        for i, message in enumerate(websocket):
            if i % 2:
                websocket.send(packer.pack(served.infer(msgpack_numpy.unpackb(message))))
                answered["good"] += 1
            else:
                websocket.send(packer.pack(HOSTILE_REPLIES[(i // 2) % len(HOSTILE_REPLIES)]))
                answered["bad"] += 1

    url = websocket_servers(handler)
    from sensor_msgs.msg import Image

    cameras = [probe.node.create_publisher(Image, f"{camera}/color/image_raw", qos.IMAGE)
               for camera in ("cam_head", "cam_front", "cam_left_wrist", "cam_right_wrist")]  # (the fan layout sends four)
    probe.node.create_timer(0.05, lambda: [c.publish(Image(width=8, height=8, encoding="rgb8", step=24, data=bytes(192)))
                                           for c in cameras])
    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    policy = launch("fan_ros.nodes.policy", "-p", "backend:=openpi", "-p", f"server_url:={url}", "-p", "normalization:=node",
                    "-p", "layout:=fan", "-p", "reconnect_min_s:=0.05", "-p", "reconnect_max_s:=0.2")
    probe.spin_until(lambda: answered["bad"] >= 3 * len(HOSTILE_REPLIES) and len(actions) >= 30, 120,
                     "every malformed reply three times, and 30 actions from the good ones")
    assert policy.proc.poll() is None, policy.output()
    assert all(np.all(np.isfinite(a.values)) for a in actions)
    assert "Traceback" not in policy.output() and "[FATAL]" not in policy.output()
