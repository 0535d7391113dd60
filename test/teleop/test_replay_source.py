"""The replay source on real MCAP files written with the project's BagWriter: commands and actions republished
at their recorded times (scaled by the speed), a pause not counted as playback, and bags it refuses."""

import numpy as np
import pytest

from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter
from fan_ros.calibration.routine import rest_pose
from fan_ros.config import load_embodiment

HOME = rest_pose(load_embodiment())
from fan_ros.teleop import ReplayError, ReplaySource, read_recording

T = fan_typestore().types
T0 = 10**18  # an arbitrary start of the recording (ns)


def _stamp(t_ns):
    return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                                     frame_id="")


def write_commands(path, embodiment, n=50, period_ns=20_000_000):
    """`n` right-arm commands, 50 Hz: joint1 rising 4 mrad a command; [(seconds since the first, positions)]."""
    recorded = []
    with BagWriter(path, metadata={"kind": "teleop"}) as writer:
        for k in range(n):
            q = np.r_[HOME, 0.03]
            q[0] = 0.2 + 0.004 * k
            recorded.append((k * period_ns / 1e9, q))
            writer.write("/right/joint_ctrl_single", T["sensor_msgs/msg/JointState"](
                header=_stamp(T0 + k * period_ns), name=list(embodiment.arm_joint_names), position=q,
                velocity=np.zeros(0), effort=np.zeros(0)), T0 + k * period_ns)
    return recorded


def write_actions(path, embodiment, values, period_ns=100_000_000, normalized=False):
    with BagWriter(path, metadata={"kind": "calibration"}) as writer:
        for k, v in enumerate(values):
            writer.write("teleop/action", T["fan_ros_msgs/msg/HybridAction"](
                header=_stamp(T0 + k * period_ns), names=list(embodiment.names), values=np.asarray(v, dtype=np.float64),
                normalized=normalized, stats_fingerprint=""), T0 + k * period_ns)


def measured_at_home(embodiment):
    return np.concatenate([np.r_[HOME + 0.05, 0.01] for _ in embodiment.arms])


def play(source, measured, rate_hz=100.0, start=5.0):
    """Tick at `rate_hz` until the source finishes; [(now, command)] of every command published."""
    out, k = [], 0
    while not source.finished:
        now = start + k / rate_hz
        out += [(now, c) for c in source.tick(measured, now, None)]
        k += 1
        assert k < 10_000
    return out


def test_commands_are_republished_at_their_recorded_times(tmp_path, embodiment):
    bag = tmp_path / "commands.mcap"
    recorded = write_commands(bag, embodiment)
    recording = read_recording(bag, embodiment)
    assert recording.mode == "commands" and len(recording.events) == 50
    assert [t for t, _, _ in recording.events] == pytest.approx([t for t, _ in recorded])
    source = ReplaySource(embodiment, recording, speed=1.0, rate_hz=30.0)
    assert source.description == f"50 commands from {bag} (1.0 s at speed 1.0)"
    measured = measured_at_home(embodiment)
    published = play(source, measured)
    assert source.finished.code == 0 and source.finished.message == "replayed 50 commands"
    right = embodiment.arm_slice("right")
    replayed = [(now, c) for now, c in published if c.arms == ("right",)]
    assert [c.positions[right][0] for _, c in replayed] == pytest.approx([q[0] for _, q in recorded])  # all, in order
    # in time: each one in the first tick at or after its recorded offset from the first
    began = replayed[0][0]
    lateness = [now - began - t for (now, _), (t, _) in zip(replayed, recorded)]
    assert min(lateness) > -1e-9 and max(lateness) < 0.01 + 1e-9
    # before it: an approach (both arms, with actions) ending at the first command; the left arm stays put
    approach = [c for _, c in published if c.arms == tuple(embodiment.arms)]
    assert len(approach) > 1 and all(c.arms == tuple(embodiment.arms) for c in approach)
    assert np.allclose(approach[-1].positions[right], recorded[0][1])
    assert np.allclose(approach[-1].positions[embodiment.arm_slice("left")], measured[embodiment.arm_slice("left")])
    # each tick that replays ends with one action: the commanded position now, against the measured one
    actions = [c for now, c in published if now >= began and c.arms == ()]
    assert len(actions) == len({now for now, _ in replayed})
    last = actions[-1]
    assert np.allclose(last.positions[right], recorded[-1][1])
    assert np.allclose(last.action, embodiment.hybrid_action(last.positions, measured))


def test_speed_scales_the_times_and_a_pause_is_not_playback(tmp_path, embodiment):
    bag = tmp_path / "commands.mcap"
    write_commands(bag, embodiment)
    measured = measured_at_home(embodiment)
    fast = ReplaySource(embodiment, read_recording(bag, embodiment), speed=2.0, rate_hz=30.0)
    replayed = [now for now, c in play(fast, measured) if c.arms == ("right",)]
    assert replayed[-1] - replayed[0] == pytest.approx(0.98 / 2, abs=0.011)

    paused = ReplaySource(embodiment, read_recording(bag, embodiment), speed=1.0, rate_hz=30.0)
    now = 0.0
    while paused.status != "replaying":
        paused.tick(measured, now, None)
        now += 0.01
    paused.tick(measured, now + 10.0, None)  # ten seconds without a tick (teleop held): 2 / 30 s of playback
    assert paused.index == 1 + sum(1 for t, _, _ in paused.events if 0 < t <= 2 / 30)
    assert not paused.finished


def test_actions_are_applied_to_the_measured_position(tmp_path, embodiment):
    bag = tmp_path / "calibration.mcap"
    values = np.zeros((5, embodiment.dim))
    values[:, embodiment.index("right_joint2")] = 0.05 * np.arange(5)
    values[:, embodiment.index("right_gripper")] = 0.04
    values[:, embodiment.index("left_joint1")] = 0.02
    write_actions(bag, embodiment, values)
    recording = read_recording(bag, embodiment)
    assert recording.mode == "actions" and [arm for _, arm, _ in recording.events] == [None] * 5
    measured = measured_at_home(embodiment)
    source = ReplaySource(embodiment, recording, speed=4.0, rate_hz=30.0, single_arm=True)
    published = play(source, measured)
    assert source.finished.message == "replayed 5 actions"
    assert len(published) == 5  # no approach: the first action is applied to the measured position at once
    for (_now, command), recorded in zip(published, values):
        assert command.arms == tuple(embodiment.arms)
        assert np.allclose(command.positions, embodiment.within_limits(embodiment.joint_targets(recorded, measured)))
        assert np.array_equal(command.action, embodiment.clamp_single_arm(recorded))  # as recorded, left dims zeroed
    times = [now - published[0][0] for now, _ in published]
    assert times == pytest.approx([0.025 * k for k in range(5)], abs=0.011)  # 0.1 s apart at speed 4


def test_bags_it_cannot_replay(tmp_path, embodiment):
    normalized = tmp_path / "normalized.mcap"
    write_actions(normalized, embodiment, np.zeros((2, embodiment.dim)), normalized=True)
    with pytest.raises(ReplayError, match="holds normalized actions; replay needs physical ones"):
        read_recording(normalized, embodiment)
    other = tmp_path / "other.mcap"
    with BagWriter(other) as writer:
        writer.write("/chatter", T["std_msgs/msg/String"](data="hi"), T0)
    with pytest.raises(ReplayError) as err:
        read_recording(other, embodiment)
    assert str(err.value) == (f"{other} has neither left/joint_ctrl_single nor right/joint_ctrl_single nor teleop/action; "
                              "its topics are ['/chatter']")
    with pytest.raises(ReplayError, match=f"^cannot replay {tmp_path / 'missing.mcap'}: "):
        read_recording(tmp_path / "missing.mcap", embodiment)
    wrong = tmp_path / "wrong_names.mcap"
    with BagWriter(wrong) as writer:
        writer.write("right/joint_ctrl_single", T["sensor_msgs/msg/JointState"](
            header=_stamp(T0), name=["a", "b"], position=np.zeros(2), velocity=np.zeros(0), effort=np.zeros(0)), T0)
    with pytest.raises(ReplayError, match="^cannot replay .*right/joint_ctrl_single: dimension"):
        read_recording(wrong, embodiment)
