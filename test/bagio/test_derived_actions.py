"""Actions derived from the real driver's per-arm topics, by the pairing rule documented in
fan_ros/bagio/samples.py, checked against values worked out by hand."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fan_ros.bagio.samples import choose_topics, extract_samples
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter

T0 = 1_700_000_000 * 10**9
JOINTS = ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "gripper"]
MS = 10**6


def _js(values, order=None):
    T = fan_typestore().types
    order = order or list(range(7))
    return T["sensor_msgs/msg/JointState"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""),
        name=[JOINTS[i] for i in order], position=np.asarray(values, dtype=np.float64)[order],
        velocity=np.zeros(0), effort=np.zeros(0),
    )


def write_bag(path: Path, events) -> Path:
    """events: (ms, topic, 7 values in joint1..gripper order); names are stored in a scrambled order."""
    scramble = [6, 3, 0, 5, 1, 4, 2]
    with BagWriter(path, flush_interval_s=3600.0) as w:
        for k, (ms, topic, values) in enumerate(events):
            w.write(topic, _js(values, scramble if k % 2 else None), T0 + ms * MS)
    return path


# Hand-picked arm vectors [j1..j6, gripper]; grippers are openings in metres.
L0 = [0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.010]
L1 = [0.15, 0.25, 0.35, 0.45, 0.55, 0.65, 0.020]
R0 = [1.00, 1.10, 1.20, 1.30, 1.40, 1.50, 0.030]
R1 = [1.05, 1.15, 1.25, 1.35, 1.45, 1.55, 0.040]
R2 = [1.07, 1.17, 1.27, 1.37, 1.47, 1.57, 0.045]
C_EARLY = [9.0, 9.0, 9.0, 9.0, 9.0, 9.0, 0.09]  # right command before any right state: skipped
C0 = [1.01, 1.12, 1.23, 1.34, 1.45, 1.56, 0.060]
C1 = [1.00, 1.20, 1.20, 1.40, 1.40, 1.60, 0.050]
C2 = [1.10, 1.10, 1.30, 1.30, 1.50, 1.50, 0.000]
D0 = [0.12, 0.18, 0.33, 0.40, 0.47, 0.66, 0.070]
D1 = [0.20, 0.20, 0.40, 0.40, 0.60, 0.60, 0.005]

S = "{}/joint_states_single"
C = "{}/joint_ctrl_single"


def sub(cmd, state):
    """Hand rule for one arm: delta for joints 1..6, commanded opening for the gripper."""
    return [c - s for c, s in zip(cmd[:6], state[:6])] + [cmd[6]]


@pytest.fixture
def both_arms_bag(tmp_path):
    events = [
        (0, C.format("right"), C_EARLY),
        (1, S.format("left"), L0),
        (2, S.format("right"), R0),
        (3, C.format("right"), C0),   # sample 1: left has no command yet
        (4, C.format("left"), D0),    # paired with L0; no sample (left is not the pacing arm)
        (5, S.format("left"), L1),
        (6, S.format("right"), R1),
        (7, C.format("right"), C1),   # sample 2: left uses D0 - L0 (state at D0's own time), right C1 - R1
        (8, S.format("right"), R2),
        (9, C.format("left"), D1),    # paired with L1
        (10, C.format("right"), C2),  # sample 3: left D1 - L1, right C2 - R2
    ]
    return write_bag(tmp_path / "driver.mcap", events)


def test_topics_are_derived_from_the_driver(both_arms_bag, embodiment):
    choice = choose_topics(both_arms_bag, embodiment)
    assert choice.derived
    assert set(choice.action_topics) == {"left/joint_ctrl_single", "right/joint_ctrl_single"}
    assert set(choice.state_topics) == {"left/joint_states_single", "right/joint_states_single"}


def test_pairing_rule_both_arms(both_arms_bag, embodiment):
    s = extract_samples(both_arms_bag, embodiment)
    zeros = [0.0] * 7
    want = np.array([
        zeros + sub(C0, R0),
        sub(D0, L0) + sub(C1, R1),
        sub(D1, L1) + sub(C2, R2),
    ])
    assert s.actions.shape == (3, 14)
    np.testing.assert_allclose(s.actions, want, rtol=0, atol=1e-15)
    # spot checks written out in full, so the rule cannot be re-implemented wrong twice
    assert s.actions[1, 0] == pytest.approx(0.12 - 0.10)       # left_joint1 = D0 - L0, not D0 - L1
    assert s.actions[1, 6] == pytest.approx(0.070)             # left_gripper = commanded opening
    assert s.actions[2, 13] == 0.0                             # right_gripper commanded closed
    assert s.actions[0, 7] == pytest.approx(1.01 - 1.00)       # right_joint1 = C0 - R0
    assert list(s.action_times) == [T0 + 3 * MS, T0 + 7 * MS, T0 + 10 * MS]  # one per right command
    assert s.skipped == {"right commands before its first state": 1}

    # states: one combined 14-D state per right-arm state message, with the left arm's latest
    np.testing.assert_array_equal(s.states, np.array([L0 + R0, L1 + R1, L1 + R2]))
    assert list(s.state_times) == [T0 + 2 * MS, T0 + 6 * MS, T0 + 8 * MS]


def test_states_at_actions(both_arms_bag, embodiment):
    s = extract_samples(both_arms_bag, embodiment, at_actions=True)
    np.testing.assert_array_equal(s.states, np.array([L0 + R0, L1 + R1, L1 + R2]))
    assert list(s.state_times) == list(s.action_times)


def test_left_arm_without_commands_contributes_zeros(tmp_path, embodiment):
    events = [
        (1, S.format("left"), L0), (2, S.format("right"), R0), (3, C.format("right"), C0),
        (5, S.format("left"), L1), (6, S.format("right"), R1), (7, C.format("right"), C1),
    ]
    s = extract_samples(write_bag(tmp_path / "right_only.mcap", events), embodiment)
    want = np.array([[0.0] * 7 + sub(C0, R0), [0.0] * 7 + sub(C1, R1)])
    np.testing.assert_allclose(s.actions, want, rtol=0, atol=1e-15)
    assert np.all(s.actions[:, embodiment.arm_slice("left")] == 0.0)


def test_left_commands_pace_when_right_has_none(tmp_path, embodiment):
    events = [
        (1, S.format("left"), L0), (2, S.format("right"), R0), (3, C.format("left"), D0),
        (5, S.format("left"), L1), (6, S.format("right"), R1), (7, C.format("left"), D1),
    ]
    s = extract_samples(write_bag(tmp_path / "left_only.mcap", events), embodiment)
    want = np.array([sub(D0, L0) + [0.0] * 7, sub(D1, L1) + [0.0] * 7])
    np.testing.assert_allclose(s.actions, want, rtol=0, atol=1e-15)
    assert list(s.action_times) == [T0 + 3 * MS, T0 + 7 * MS]


def test_a_driver_that_names_its_joints_otherwise_is_read_through_the_bags_driver_joint_names(both_arms_bag, tmp_path,
                                                                                            embodiment):
    """Piper_ros's no-aloha branch names the joints joint0..joint6 (its driver profile); the nodes write those names
    into the bag's metadata (driver_joint_names), and the same recording then gives the same samples."""
    from fan_ros.bagio.errors import BagError
    from fan_ros.bagio.reader import decode, read_messages
    from fan_ros.config import load_driver

    other = list(load_driver("piper_ros_no_aloha").names_for(JOINTS))
    rename = dict(zip(JOINTS, other))

    def rewrite(path, metadata):
        with BagWriter(path, metadata=metadata, flush_interval_s=3600.0) as w:
            for raw in read_messages(both_arms_bag):
                msg = decode(raw)
                msg.name = [rename[n] for n in msg.name]
                w.write(raw.topic, msg, raw.log_time_ns)
        return path

    renamed = rewrite(tmp_path / "no_aloha.mcap", {"kind": "teleop", "driver_joint_names": other})
    assert choose_topics(renamed, embodiment).arm_joint_names == tuple(other)
    want, got = extract_samples(both_arms_bag, embodiment), extract_samples(renamed, embodiment)
    assert np.array_equal(got.actions, want.actions) and np.array_equal(got.states, want.states)
    unnamed = rewrite(tmp_path / "unnamed.mcap", {"kind": "teleop"})  # joint0.. without saying so: a clear error
    with pytest.raises(Exception, match=r"missing"):
        extract_samples(unnamed, embodiment)
    bad = rewrite(tmp_path / "bad.mcap", {"kind": "teleop", "driver_joint_names": other[:-1]})
    with pytest.raises(BagError, match=r"metadata driver_joint_names .* must be 7 distinct names"):
        choose_topics(bad, embodiment)
