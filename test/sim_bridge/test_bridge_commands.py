"""The bridge's command handling without ROS (sim_bridge.commands): by-name mapping, refusals, clamp names and
the diagnostics window."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_bridge.commands import ArmCommandCounters, clamped_joints, targets_from_command
from sim_bridge.errors import CommandError, ScheduleError
from sim_bridge.schedule import Schedule
from sim_bridge.world import JOINT_NAMES

CURRENT = np.arange(7, dtype=np.float64) / 10


def test_a_command_may_name_a_subset_in_any_order_and_the_rest_keep_their_targets():
    targets = targets_from_command(["gripper", "joint2"], [0.05, -1.5], CURRENT)
    expected = CURRENT.copy()
    expected[6], expected[1] = 0.05, -1.5
    np.testing.assert_array_equal(targets, expected)
    np.testing.assert_array_equal(CURRENT, np.arange(7) / 10)  # the caller's targets are not written to


@pytest.mark.parametrize("names, positions, words", [
    (["joint1", "joint2"], [0.1], "2 names but 1 positions"),
    (["joint1", "joint1"], [0.1, 0.2], "duplicate joint names"),
    (["joint1", "elbow"], [0.1, 0.2], "unknown joint name(s) ['elbow']"),
    ([], [], "no joint names"),
    (["joint3"], [math.nan], "non-finite position nan for joint3"),
    (["joint3"], [math.inf], "non-finite position inf for joint3"),
])
def test_malformed_commands_are_refused_naming_the_cause(names, positions, words):
    with pytest.raises(CommandError) as caught:
        targets_from_command(names, positions, CURRENT)
    assert words in str(caught.value)


def test_clamped_joints_names_both_sides_and_only_those_outside():
    limits = np.array([[-1.0, 1.0]] * 7)
    targets = np.zeros(7)
    targets[0], targets[4], targets[5] = 1.5, -1.0001, 1.0  # above, below, exactly at the limit
    assert clamped_joints(targets, limits) == [JOINT_NAMES[0], JOINT_NAMES[4]]


def test_counters_report_the_window_and_keep_the_totals():
    counters = ArmCommandCounters()
    assert counters.status() == ("ok", "ok")
    counters.clamped(2, ["joint1", "gripper"])
    assert counters.status() == ("warn", "1 command(s) clamped to the joint limits")
    assert counters.status() == ("ok", "ok")  # a new window
    counters.clamped(1, ["joint4"])
    counters.refused(CommandError("no joint names"))
    assert counters.status() == ("error", "1 command(s) rejected: no joint names")  # a refusal outranks a clamp
    assert (counters.rejected, counters.clamped_commands, counters.clamped_values) == (1, 2, 3)
    assert counters.last_clamped == ["joint4"]


def test_a_rate_the_physics_cannot_schedule_is_refused():
    for rate in (0.0, -1.0, 200.5):
        with pytest.raises(ScheduleError, match="must be in"):
            Schedule(rate)
