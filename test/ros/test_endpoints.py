"""fan_ros.ros.endpoints over real rclpy (the test's own node, publishing to and hearing itself): joint states by
name with bad ones dropped, per-arm commands with the driver's fields, one stamp shared by a tick's messages,
diagnostics, and everything published landing in the recorder's bag."""

from __future__ import annotations

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fan_ros_msgs.msg import HybridAction
from sensor_msgs.msg import JointState

from fan_ros.bagio.reader import decode, read_messages
from fan_ros.core.interfaces import DIAGNOSTICS_TOPIC, POLICY_ACTION_TOPIC, joint_command_topic, joint_states_topic
from fan_ros.ros import qos
from fan_ros.ros.conversions import diagnostic_status
from fan_ros.ros.endpoints import ActionPublisher, ArmCommands, Diagnostics, subscribe_joint_states
from fan_ros.ros.recorder import NodeRecorder


def test_joint_states_arrive_by_name_and_bad_ones_are_dropped(probe, embodiment):
    got = []
    subscribe_joint_states(probe.node, embodiment, lambda arm, position, msg: got.append((arm, position.tolist())))
    publish = {arm: probe.node.create_publisher(JointState, joint_states_topic(arm), qos.STATE) for arm in embodiment.arms}
    names = list(embodiment.arm_joint_names)
    probe.spin_until(lambda: all(p.get_subscription_count() for p in publish.values()), 10, "the subscriptions")
    publish["right"].publish(JointState(name=names[:-1], position=[0.1] * 6))  # no gripper
    publish["right"].publish(JointState(name=names, position=[0.1] * 6 + [float("nan")]))  # not finite
    publish["left"].publish(JointState(name=names[::-1], position=[float(i) for i in range(7)]))  # reversed order
    # a last valid message on the right: reliable, in order per publisher, so when it is here the two invalid
    # ones before it were delivered too (and dropped), with no wall-clock wait
    publish["right"].publish(JointState(name=names, position=[9.0] * 7))
    probe.spin_until(lambda: ("right", [9.0] * 7) in got and len(got) >= 2, 10, "the valid joint states")
    assert sorted(got) == [("left", [6.0, 5.0, 4.0, 3.0, 2.0, 1.0, 0.0]), ("right", [9.0] * 7)]


def test_arm_commands_actions_and_diagnostics_are_published_and_recorded(probe, embodiment, tmp_path):
    recorder = NodeRecorder(probe.node, tmp_path / "node.mcap", {"kind": "test"})
    commands = ArmCommands(probe.node, embodiment, recorder, speed_percent=40, gripper_effort=1.5)
    actions = ActionPublisher(probe.node, POLICY_ACTION_TOPIC, embodiment.names, recorder)
    diagnostics = Diagnostics(probe.node, recorder)
    heard = {arm: probe.collect(JointState, joint_command_topic(arm), qos.COMMAND) for arm in embodiment.arms}
    heard_actions = probe.collect(HybridAction, POLICY_ACTION_TOPIC, qos.ACTION)
    heard_diagnostics = probe.collect(DiagnosticArray, DIAGNOSTICS_TOPIC, qos.DIAGNOSTICS)
    probe.spin_until(lambda: actions.publisher.get_subscription_count() and diagnostics.publisher.get_subscription_count()
                     and all(p.get_subscription_count() for p in commands.publishers.values()), 10, "the subscriptions")

    targets = np.arange(14, dtype=np.float64) / 10
    stamp = Time(sec=12, nanosec=345)
    commands.publish(targets, ["right"], stamp)
    actions.publish(targets, fingerprint="sha256:x", stamp=stamp)
    diagnostics.publish(diagnostic_status("a", "hw", DiagnosticStatus.OK, "fine", {"k": 1}),
                        diagnostic_status("b", "hw", DiagnosticStatus.WARN, "not quite", {}))
    probe.spin_until(lambda: heard["right"] and heard_actions and heard_diagnostics, 10, "the messages")
    later = targets + 1.0
    commands.publish(later, ["left"], stamp)  # in order per publisher: when it is here, nothing came before it
    probe.spin_until(lambda: heard["left"], 10, "the later left command")
    assert [m.position.tolist() for m in heard["left"]] == [later[:7].tolist()]  # only the arm asked for
    right = heard["right"][0]
    assert list(right.name) == list(embodiment.arm_joint_names) and right.position.tolist() == targets[7:].tolist()
    assert right.velocity.tolist()[-1] == 40 and right.effort.tolist()[-1] == 1.5 and right.header.stamp == stamp
    action = heard_actions[0]
    assert action.header.stamp == stamp and action.values.tolist() == targets.tolist() and not action.normalized
    assert action.stats_fingerprint == "sha256:x" and list(action.names) == list(embodiment.names)
    array = heard_diagnostics[0]
    assert [(s.name, s.level, s.message) for s in array.status] == [("a", b"\x00", "fine"), ("b", b"\x01", "not quite")]
    assert array.header.stamp.sec > 0  # stamped with the node's clock

    recorder.close()
    recorded = [m.topic for m in read_messages(tmp_path / "node.mcap")]
    assert sorted(recorded) == sorted(["/right/joint_ctrl_single", "/left/joint_ctrl_single", "/" + POLICY_ACTION_TOPIC,
                                       "/" + DIAGNOSTICS_TOPIC])
    by_topic = {m.topic: decode(m) for m in read_messages(tmp_path / "node.mcap")}
    assert list(by_topic["/right/joint_ctrl_single"].position) == targets[7:].tolist()


def test_an_action_of_the_wrong_length_is_refused_before_publishing(probe, embodiment):
    from fan_ros.core.errors import DimensionError
    from fan_ros.ros.recorder import NotRecording

    actions = ActionPublisher(probe.node, POLICY_ACTION_TOPIC, embodiment.names, NotRecording())
    with pytest.raises(DimensionError, match="13 values for 14 names|\\(13,\\) values for 14 names"):
        actions.publish(np.zeros(13))


def test_physical_action_values_refuse_a_normalized_action_and_map_by_name(embodiment):
    from fan_ros.core.errors import DimensionError
    from fan_ros.ros.conversions import hybrid_action_msg, hybrid_action_values

    names = list(embodiment.names)
    values = np.arange(14, dtype=np.float64)
    reordered = hybrid_action_msg(values[::-1], names[::-1], normalized=False, fingerprint="", stamp=Time())
    assert hybrid_action_values(reordered, names, "teleop/action", physical=True).tolist() == values.tolist()
    normalized = hybrid_action_msg(values, names, normalized=True, fingerprint="", stamp=Time())
    assert hybrid_action_values(normalized, names, "teleop/action").tolist() == values.tolist()  # allowed unless physical
    with pytest.raises(DimensionError, match=r"teleop/action: the action is normalized \(normalized=true\)"):
        hybrid_action_values(normalized, names, "teleop/action", physical=True)
