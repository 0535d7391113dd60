"""The big-model path end to end: `fan_ros serve` and `policy` (backend openpi, on openpi-client) as separate
processes with the simulated robot. Actions flow under the served statistics, a server whose model was trained
under other statistics is refused, a killed server makes the node hold and reconnect."""


import numpy as np
import pytest

from conftest import make_mlp_checkpoint
from test_policy import SAMPLE, diagnostics_of, subscribe_all

pytestmark = pytest.mark.slow  # (make test-fast skips it; make test and CI run it)


def status_of(probe, diagnostics, predicate, what, timeout=30):
    return diagnostics_of(probe, diagnostics, timeout=timeout, predicate=predicate, what=what)


def test_served_policy_drives_the_sim_refuses_a_mismatch_and_survives_a_killed_server(
        launch, probe, fan_serve, checkpoint, tmp_path):  # noqa: F811
    from sensor_msgs.msg import JointState

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    fingerprint = NormStats.load(SAMPLE).fingerprint
    # a model trained under other statistics (editing a checkpoint's metadata.json alone is refused on load)
    other = make_mlp_checkpoint(tmp_path / "other_stats_model", "sha256:" + "0" * 64)

    actions, diagnostics = subscribe_all(probe)
    commands = probe.collect(JointState, "right/joint_ctrl_single", qos.COMMAND)
    mismatched = fan_serve(other)  # port 0: the port it got comes from its log
    port = mismatched.port
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    launch("sim_bridge.node", "-p", "task:=press_button", "-p", "seed:=3", "-p", "camera_width:=96", "-p", "camera_height:=96",
           "-p", "camera_rate_hz:=10.0")
    launch("fan_ros.nodes.policy", "-p", "backend:=openpi", "-p", f"server_url:=ws://127.0.0.1:{port}",
           "-p", "normalization:=node", "-p", "layout:=fan", "-p", "prompt:=press_button", "-p", "use_sim_time:=true",
           "-p", "stale_after_s:=1.0", "-p", "replan_every:=2", "-p", "reconnect_max_s:=1.0")

    # 1. the mismatched server is refused: the node holds (commands the measured position) and never acts
    status, kv = status_of(probe, diagnostics, lambda s: "refusing to act" in s.message, "a refused server", timeout=60)
    assert "sha256:" + "0" * 64 in status.message and fingerprint in status.message and status.level == b"\x02"
    probe.spin_until(lambda: len(commands) >= 10, 20, "hold commands while refused")
    assert actions == []

    # 2. the right model on the same address: the node reconnects and acts under the served statistics
    mismatched.stop()
    server = fan_serve(checkpoint, port=port)
    probe.spin_until(lambda: len(actions) >= 30, 60, "30 actions from the served policy")
    assert {a.stats_fingerprint for a in actions} == {fingerprint}
    assert all(np.all(np.isfinite(a.values)) for a in actions)
    status, kv = status_of(probe, diagnostics, lambda s: dict((v.key, v.value) for v in s.values).get("acting") == "True",
                           "acting diagnostics")
    assert kv["backend"] == "openpi" and kv["server_fingerprint"] == fingerprint and int(kv["server_connections"]) >= 2
    assert float(kv["round_trip_ms_median"]) > 0

    # 3. the server is killed: the node holds (no actions, hold commands go on) and says why
    del diagnostics[:]  # only what is said from now on (phase 2 had "not connected" while it reconnected)
    server.stop(sig=9)
    status, _ = status_of(probe, diagnostics, lambda s: "not connected" in s.message, "a hold on the lost server")
    assert status.level == b"\x02"
    count, held_from = len(actions), len(commands)
    seen = len(diagnostics)
    probe.spin_until(lambda: len(diagnostics) >= seen + 2 and len(commands) > held_from + 10, 20,
                     "two more diagnostics and ten held commands")
    assert len(actions) == count  # no policy actions while the server is away
    assert len(commands) > held_from  # the arm is still commanded: held where it is
    status, kv = status_of(probe, diagnostics, lambda s: "not connected" in s.message, "reconnect attempts")
    assert int(kv["server_failed_attempts"]) >= 1

    # 4. it comes back: reconnect, act again
    fan_serve(checkpoint, port=port)
    probe.spin_until(lambda: len(actions) > count + 20, 60, "acting again after the server came back")
    status, kv = status_of(probe, diagnostics, lambda s: dict((v.key, v.value) for v in s.values).get("acting") == "True"
                           and int(dict((v.key, v.value) for v in s.values)["server_connections"]) >= 3, "a third connection")
    assert kv["server_fingerprint"] == fingerprint


def test_server_normalization_with_the_aloha_layout_acts_and_a_mode_mismatch_is_refused(
        launch, probe, follower, fan_serve, tmp_path):
    from sensor_msgs.msg import Image

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    fingerprint = NormStats.load(SAMPLE).fingerprint
    model = make_mlp_checkpoint(tmp_path / "mlp", fingerprint)
    publishers = {c: probe.node.create_publisher(Image, f"{c}/color/image_raw", qos.IMAGE)
                  for c in ("cam_head", "cam_front", "cam_left_wrist", "cam_right_wrist")}

    def frames():
        for pub in publishers.values():
            msg = Image(width=8, height=6, encoding="rgb8", step=24)
            msg.data = bytes(range(144))
            pub.publish(msg)

    probe.node.create_timer(0.05, frames)
    actions, diagnostics = subscribe_all(probe)
    server = fan_serve(model, "--normalization", "server", "--stats", str(SAMPLE), "--layout", "aloha_delta")
    node_mode = fan_serve(model, "--normalization", "node", "--stats", str(SAMPLE), "--layout", "aloha_delta")
    refused = launch("fan_ros.nodes.policy", "-p", "backend:=openpi", "-p", f"server_url:={node_mode.url}",
                     "-p", "normalization:=server", "-p", "layout:=aloha_delta", "-p", "stats_source:=file", "-p", f"stats_file:={SAMPLE}",
                     name="policy_mode_mismatch")
    status, _ = status_of(probe, diagnostics, lambda s: "normalizes in mode 'node'" in s.message, "a normalization refusal", timeout=60)
    assert status.level == b"\x02" and actions == []
    assert refused.stop() == 0, refused.output()
    # openpi's own ALOHA layout expects absolute joint targets; this server says it replies deltas
    refused = launch("fan_ros.nodes.policy", "-p", "backend:=openpi", "-p", f"server_url:={server.url}",
                     "-p", "normalization:=server", "-p", "layout:=aloha", "-p", "stats_source:=file", "-p", f"stats_file:={SAMPLE}",
                     name="policy_action_space_mismatch")
    status, _ = status_of(probe, diagnostics, lambda s: "replies 'delta' joint actions (fan_action_space)" in s.message,
                          "an action-space refusal", timeout=60)
    assert status.level == b"\x02" and actions == []
    assert refused.stop() == 0, refused.output()
    launch("fan_ros.nodes.policy", "-p", "backend:=openpi", "-p", f"server_url:={server.url}", "-p", "normalization:=server",
           "-p", "layout:=aloha_delta", "-p", "stats_source:=file", "-p", f"stats_file:={SAMPLE}")
    probe.spin_until(lambda: len(actions) >= 20, 60, "actions in server-normalization mode")
    assert {a.stats_fingerprint for a in actions} == {fingerprint}
    values = np.array([a.values for a in actions])
    assert np.all(np.isfinite(values)) and np.all(values[:, :6] == 0.0)  # single-arm model (metadata): left arm held
