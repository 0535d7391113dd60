"""stats_server as a real process: serves the verified file, refuses missing/malformed/tampered ones."""

import json

from conftest import ROOT

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def test_serves_the_frozen_file_latched_and_by_service(launch, probe, tmp_path):
    from fan_ros_msgs.msg import NormStats as NormStatsMsg
    from fan_ros_msgs.srv import GetNormStats

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos
    from fan_ros.ros.conversions import norm_stats_from_msg

    expected = NormStats.load(SAMPLE)
    server = launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}", "-p", f"record_dir:={tmp_path / 'rec'}")
    client = probe.node.create_client(GetNormStats, "fan/get_norm_stats")
    probe.spin_until(lambda: client.service_is_ready(), 20, "the get_norm_stats service")
    # latched: a subscriber that joins after the publish still gets the statistics
    received = probe.collect(NormStatsMsg, "fan/norm_stats", qos.LATCHED)
    probe.spin_until(lambda: received, 10, "fan/norm_stats")
    served = norm_stats_from_msg(received[0])
    assert served.fingerprint == expected.fingerprint == received[0].fingerprint
    assert received[0].source_path == str(SAMPLE.resolve())

    def call(expected_fingerprint):
        future = client.call_async(GetNormStats.Request(expected_fingerprint=expected_fingerprint))
        probe.spin_until(future.done, 10, "the service response")
        return future.result()

    ok = call(expected.fingerprint)
    assert ok.success and ok.stats.fingerprint == expected.fingerprint
    wrong = call("sha256:" + "0" * 64)
    assert not wrong.success and expected.fingerprint in wrong.message
    assert server.stop() == 0, server.output()
    from fan_ros.bagio.reader import bag_info

    info = bag_info(tmp_path / "rec" / "stats_server.mcap")
    assert info.topics["/fan/norm_stats"].count == 1 and info.kind == "stats_server"


def test_refuses_missing_malformed_and_tampered_files(launch, tmp_path):
    tampered = tmp_path / "tampered.json"
    data = json.loads(SAMPLE.read_text())
    data["action"]["q99"][8] *= 1.5
    tampered.write_text(json.dumps(data))
    malformed = tmp_path / "malformed.json"
    malformed.write_text("{")
    cases = {
        "missing": (tmp_path / "absent.json", "no such statistics file"),
        "malformed": (malformed, "not valid JSON"),
        "tampered": (tampered, "edited after freezing"),
    }
    for name, (path, reason) in cases.items():
        node = launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={path}", name=name)
        assert node.wait(timeout=30) == 1, node.output()
        out = node.output()
        assert reason in out and str(path) in out, out
