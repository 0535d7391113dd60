"""HybridAction bags: actions are mapped by their `names` (a recorder may write any order, and may change it
between messages), and normalized actions are refused with the file and the message's time."""

from __future__ import annotations

import numpy as np
import pytest

from fan_ros.bagio.dataset import compute_bag_stats
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter
from fan_ros.core.errors import FanError


def _write(path, embodiment, actions, orders, normalized_at: int | None = None):
    types = fan_typestore().types
    HybridAction, JointState = types["fan_ros_msgs/msg/HybridAction"], types["sensor_msgs/msg/JointState"]
    Header, Stamp = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    names = np.array(embodiment.names)
    with BagWriter(path, metadata={"kind": "calibration"}, fsync=False) as writer:
        for i, (action, order) in enumerate(zip(actions, orders)):
            t = 10**9 + i * 10**7
            header = Header(stamp=Stamp(sec=t // 10**9, nanosec=t % 10**9), frame_id="")
            writer.write("joint_states", JointState(header=header, name=list(names), position=np.zeros(14),
                                                    velocity=np.zeros(0), effort=np.zeros(0)), t)
            writer.write("teleop/action", HybridAction(header=header, names=list(names[order]),
                                                       values=np.asarray(action[order], dtype=np.float64),
                                                       normalized=i == normalized_at, stats_fingerprint=""), t)


def test_actions_are_mapped_by_name_whatever_order_each_message_uses(tmp_path, embodiment):
    rng = np.random.default_rng(3)
    # a distinct scale per dimension, so any mix-up of dimensions changes the statistics
    actions = rng.normal(size=(300, 14)) * np.arange(1, 15)
    in_order = [np.arange(14)] * len(actions)
    shuffled = [rng.permutation(14) for _ in actions]
    assert not all(np.array_equal(o, np.arange(14)) for o in shuffled)
    _write(tmp_path / "ordered.mcap", embodiment, actions, in_order)
    _write(tmp_path / "shuffled.mcap", embodiment, actions, shuffled)
    ordered = compute_bag_stats([tmp_path / "ordered.mcap"], embodiment, protocol="FAN")
    mixed = compute_bag_stats([tmp_path / "shuffled.mcap"], embodiment, protocol="FAN")
    expected_q01, expected_q99 = np.quantile(actions, [0.01, 0.99], axis=0)
    for stats in (ordered, mixed):
        assert np.array_equal(stats.action.q01, expected_q01) and np.array_equal(stats.action.q99, expected_q99)
        assert np.allclose(stats.action.mean, actions.mean(axis=0))


def test_a_normalized_action_is_refused_naming_the_file_and_time(tmp_path, embodiment):
    actions = np.random.default_rng(4).normal(size=(50, 14))
    path = tmp_path / "normalized.mcap"
    _write(path, embodiment, actions, [np.arange(14)] * 50, normalized_at=17)
    with pytest.raises(FanError, match=r"normalized.mcap.*t=1170000000 ns.*normalized"):
        compute_bag_stats([path], embodiment, protocol="FAN")
