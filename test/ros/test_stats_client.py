"""fan_ros.ros.stats_client over real rclpy (the test's own node serves `fan/get_norm_stats` and is the client):
the service is asked again each second until statistics are accepted, a reply that cannot be read is refused,
and a reply whose `success` is false is refused with the server's reason, never accepted."""

from __future__ import annotations

import time

from fan_ros_msgs.msg import NormStats as NormStatsMsg
from fan_ros_msgs.srv import GetNormStats
from rclpy.parameter import Parameter

from conftest import ROOT
from fan_ros.core.interfaces import NORM_STATS_SERVICE, NORM_STATS_TOPIC
from fan_ros.core.stats_file import NormStats
from fan_ros.ros import qos
from fan_ros.ros.conversions import norm_stats_msg
from fan_ros.ros.stats_client import StatsClient

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def serve(probe, replies, times=None):
    """A GetNormStats service answering with `replies` in turn (the last one from then on); returns the requests
    (and appends the monotonic time of each to `times`)."""
    requests = []

    def answer(request, response):
        requests.append(request.expected_fingerprint)
        if times is not None:
            times.append(time.monotonic())
        success, message, msg = replies[min(len(requests) - 1, len(replies) - 1)]
        response.success, response.message, response.stats = success, message, msg
        return response

    probe.node.create_service(GetNormStats, NORM_STATS_SERVICE, answer)
    return requests


def client(probe, expected=None):
    events = {"accepted": [], "refused": [], "waiting": 0, "recorded": []}

    def waiting():
        events["waiting"] += 1

    StatsClient(probe.node, accept=lambda stats, where: events["accepted"].append((stats.fingerprint, where)),
                refuse=events["refused"].append, waiting=waiting, accepted=lambda: bool(events["accepted"]),
                record=lambda topic, msg: events["recorded"].append((topic, msg.fingerprint)),
                **({} if expected is None else {"expected": expected}))
    return events


def test_the_service_is_asked_again_after_a_reply_that_cannot_be_read(probe):
    stats = NormStats.load(SAMPLE)
    good = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    tampered = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    tampered.action.q99 = [v + 0.5 for v in tampered.action.q99]  # the numbers no longer match the fingerprint
    times = []
    requests = serve(probe, [(True, "", tampered), (True, "", good)], times)
    events = client(probe, expected=stats.fingerprint)
    probe.spin_until(lambda: events["accepted"], 20, "statistics accepted on a second request")
    assert len(requests) == 2 and requests == [stats.fingerprint] * 2
    assert 0.5 < times[1] - times[0] < 1.8  # asked again a second later (the timer's period)
    assert len(events["refused"]) == 1
    assert events["refused"][0].startswith(f"{NORM_STATS_SERVICE}: numbers do not match the fingerprint")
    assert events["accepted"] == [(stats.fingerprint, "the stats server")]
    probe.spin_for(2.5)
    assert len(requests) == 2  # accepted: no more asking


def test_a_reply_without_success_is_refused_with_the_servers_reason(probe):
    stats = NormStats.load(SAMPLE)
    msg = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    reason = f"serving {stats.fingerprint}, not the expected sha256:{'0' * 64}"
    requests = serve(probe, [(False, reason, msg)])
    events = client(probe, expected="sha256:" + "0" * 64)
    probe.spin_until(lambda: len(requests) >= 2, 20, "two requests")
    assert events["accepted"] == []  # readable statistics, but not the ones asked for
    assert events["refused"][0] == f"the stats server: {reason}"


def test_the_latched_topic_is_accepted_recorded_and_a_tampered_message_refused(probe):
    """`fan/norm_stats` (what the stats server latches): every message is recorded; one whose numbers match its
    fingerprint is accepted naming the topic, a tampered one refused naming it."""
    stats = NormStats.load(SAMPLE)
    good = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    tampered = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    tampered.action.q01 = [v - 0.5 for v in tampered.action.q01]
    publisher = probe.node.create_publisher(NormStatsMsg, NORM_STATS_TOPIC, qos.LATCHED)
    events = client(probe)
    publisher.publish(tampered)
    probe.spin_until(lambda: events["refused"], 20, "the tampered message refused")
    assert events["refused"][0].startswith(f"{NORM_STATS_TOPIC}: numbers do not match the fingerprint {stats.fingerprint}")
    assert events["accepted"] == []
    publisher.publish(good)
    probe.spin_until(lambda: events["accepted"], 20, "the message accepted")
    assert events["accepted"] == [(stats.fingerprint, NORM_STATS_TOPIC)] and len(events["refused"]) == 1
    assert events["recorded"] == [(NORM_STATS_TOPIC, stats.fingerprint)] * 2


def test_without_an_expected_fingerprint_it_asks_for_any_and_a_bare_refusal_says_no_reason(probe):
    stats = NormStats.load(SAMPLE)
    msg = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    requests = serve(probe, [(False, "", msg)])
    events = client(probe)
    probe.spin_until(lambda: requests and events["refused"], 20, "a refused reply")
    assert requests[0] == ""  # no fingerprint asked for: whatever the server serves
    assert events["refused"][0] == "the stats server: no success, no reason given" and events["accepted"] == []


def test_it_asks_on_the_steady_clock_even_while_sim_time_has_not_started(probe):
    """A node on sim time (use_sim_time, no /clock yet: ROS time stands at 0) still asks once a second: the
    policy node runs on the bridge's clock, which may start after the stats server is up."""
    probe.node.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
    stats = NormStats.load(SAMPLE)
    msg = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    requests = serve(probe, [(True, "", msg)])
    events = client(probe)
    probe.spin_until(lambda: events["accepted"], 20, "statistics accepted with sim time standing still")
    assert requests == [""] and events["accepted"] == [(stats.fingerprint, "the stats server")]
