"""fan_ros.ros.conversions without a ROS graph: the statistics message read back checks its fingerprint against
its numbers (a tampered or mislabelled `fan/norm_stats` is refused, never acted under)."""

from __future__ import annotations

import pytest

from conftest import ROOT
from fan_ros.core.errors import StatsFileError
from fan_ros.core.interfaces import NORM_STATS_TOPIC
from fan_ros.core.stats_file import NormStats
from fan_ros.ros.conversions import norm_stats_from_msg, norm_stats_msg

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def message():
    from builtin_interfaces.msg import Time

    stats = NormStats.load(SAMPLE)
    return stats, norm_stats_msg(stats, Time(sec=1))


def test_a_statistics_message_reads_back_with_its_fingerprint():
    stats, msg = message()
    back = norm_stats_from_msg(msg)
    assert back.fingerprint == stats.fingerprint == msg.fingerprint


def test_numbers_that_do_not_match_the_fingerprint_are_refused():
    stats, msg = message()
    msg.action.q99 = [v + 0.5 for v in msg.action.q99]
    with pytest.raises(StatsFileError, match=f"^{NORM_STATS_TOPIC}: numbers do not match the fingerprint "
                                             f"{stats.fingerprint} \\(got sha256:"):
        norm_stats_from_msg(msg)


def test_a_message_claiming_another_fingerprint_is_refused_naming_where_it_came_from():
    stats, msg = message()
    msg.fingerprint = "sha256:" + "1" * 64
    with pytest.raises(StatsFileError, match=f"^the service: numbers do not match the fingerprint sha256:1{{64}} "
                                             f"\\(got {stats.fingerprint}\\)"):
        norm_stats_from_msg(msg, "the service")
