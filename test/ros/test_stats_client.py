"""fan_ros.ros.stats_client over real rclpy (the test's own node serves `fan/get_norm_stats` and is the client):
the service is asked again each second until statistics are accepted, a reply that cannot be read is refused,
and a reply whose `success` is false is refused with the server's reason, never accepted."""

from __future__ import annotations

from fan_ros_msgs.srv import GetNormStats

from conftest import ROOT
from fan_ros.core.interfaces import NORM_STATS_SERVICE
from fan_ros.core.stats_file import NormStats
from fan_ros.ros.conversions import norm_stats_msg
from fan_ros.ros.stats_client import StatsClient

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def serve(probe, replies):
    """A GetNormStats service answering with `replies` in turn (the last one from then on); returns the requests."""
    requests = []

    def answer(request, response):
        requests.append(request.expected_fingerprint)
        success, message, msg = replies[min(len(requests) - 1, len(replies) - 1)]
        response.success, response.message, response.stats = success, message, msg
        return response

    probe.node.create_service(GetNormStats, NORM_STATS_SERVICE, answer)
    return requests


def client(probe, expected=""):
    events = {"accepted": [], "refused": [], "waiting": 0}

    def waiting():
        events["waiting"] += 1

    StatsClient(probe.node, accept=lambda stats, where: events["accepted"].append((stats.fingerprint, where)),
                refuse=events["refused"].append, waiting=waiting, accepted=lambda: bool(events["accepted"]),
                expected=expected)
    return events


def test_the_service_is_asked_again_after_a_reply_that_cannot_be_read(probe):
    stats = NormStats.load(SAMPLE)
    good = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    tampered = norm_stats_msg(stats, probe.node.get_clock().now().to_msg())
    tampered.action.q99 = [v + 0.5 for v in tampered.action.q99]  # the numbers no longer match the fingerprint
    requests = serve(probe, [(True, "", tampered), (True, "", good)])
    events = client(probe, expected=stats.fingerprint)
    probe.spin_until(lambda: events["accepted"], 20, "statistics accepted on a second request")
    assert len(requests) == 2 and requests == [stats.fingerprint] * 2
    assert len(events["refused"]) == 1 and "numbers do not match the fingerprint" in events["refused"][0]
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
