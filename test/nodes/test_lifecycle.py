"""stats_server and policy as managed nodes, driven as `ros2 lifecycle` (or nav2's lifecycle_manager) drives them:
real processes with `-p lifecycle:=true`, and lifecycle_msgs ChangeState/GetState/GetAvailableTransitions calls
from the test's own rclpy node. What each state publishes is judged by what the test received: the node's own
diagnostics (one a second) say which state it is in, and nothing from a state may arrive after them."""

import json
import shutil
import time

import pytest

from conftest import ROOT

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
#: generous: torch loads the checkpoint inside the configure call, on a loaded 2-core machine
TRANSITION_S = 120


class Manager:
    """The test's lifecycle manager for one node (fan_ros.ros.lifecycle.LifecycleClient, spun by the probe)."""

    def __init__(self, probe, node: str) -> None:
        from fan_ros.ros.lifecycle import LifecycleClient

        self.probe, self.node = probe, node
        self.client = LifecycleClient(probe.node, node)
        probe.spin_until(self.client.ready, 60, f"{node}'s lifecycle services")
        # a service just discovered can lose the replies to its first requests (its reply writer has not matched
        # this client yet: a loaded machine showed it); one answered get_state proves the way back before any
        # change_state, which is not safe to send twice
        self._answered(self.client.state, "get_state")

    def _result(self, future, what: str):
        self.probe.spin_until(future.done, TRANSITION_S, f"{self.node}: {what}")
        return future.result()

    def _answered(self, call, what: str, resend_s: float = 5.0):
        """The reply to an idempotent `call()`, re-sent every resend_s until one is answered."""
        deadline = time.monotonic() + TRANSITION_S
        while True:
            future = call()
            try:
                self.probe.spin_until(future.done, max(0.1, min(resend_s, deadline - time.monotonic())),
                                      f"{self.node}: {what}")
                return future.result()
            except TimeoutError:
                if time.monotonic() >= deadline:
                    raise

    def state(self) -> str:
        return self._answered(self.client.state, "get_state").current_state.label

    def change(self, transition: str) -> bool:
        return self._result(self.client.change(transition), f"change_state {transition}").success

    def transitions(self) -> set[str]:
        reply = self._answered(self.client.transitions, "get_available_transitions")
        return {t.transition.label for t in reply.available_transitions}


def statuses(received, name):
    return [status for array in received for status in array.status if status.name == name]


def wait_for_status(probe, received, name, predicate, what, timeout=60):
    """The first `name` diagnostics status received after this call that satisfies `predicate`."""
    start = len(statuses(received, name))
    found = []

    def arrived():
        found[:] = [s for s in statuses(received, name)[start:] if predicate(s)]
        return bool(found)

    probe.spin_until(arrived, timeout, what)
    return found[0]


def values(status):
    return {kv.key: kv.value for kv in status.values}


def more_statuses(probe, received, name, n, timeout=30):
    """Wait for n more of `name`'s diagnostics (one a second): time for anything in flight to arrive, counted in
    messages from the node itself."""
    start = len(statuses(received, name))
    probe.spin_until(lambda: len(statuses(received, name)) >= start + n, timeout, f"{n} more {name} diagnostics")


def tampered_stats(tmp_path):
    path = tmp_path / "stats.json"
    data = json.loads(SAMPLE.read_text())
    data["action"]["q99"][8] *= 1.5
    path.write_text(json.dumps(data))
    return path


def test_stats_server_configure_activate_deactivate_cleanup_shutdown(launch, probe, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import NormStats as NormStatsMsg
    from fan_ros_msgs.srv import GetNormStats

    from fan_ros.bagio.reader import bag_info
    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    fingerprint = NormStats.load(SAMPLE).fingerprint
    served = probe.collect(NormStatsMsg, "fan/norm_stats", qos.LATCHED)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    service = probe.node.create_client(GetNormStats, "fan/get_norm_stats")
    server = launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}", "-p", "lifecycle:=true",
                    "-p", f"record_dir:={tmp_path / 'rec'}")
    manager = Manager(probe, "stats_server")
    assert manager.state() == "unconfigured"
    assert {"configure", "shutdown"} <= manager.transitions()

    assert manager.change("configure"), server.output()
    assert manager.state() == "inactive"
    assert {"activate", "cleanup", "shutdown"} <= manager.transitions()
    status = wait_for_status(probe, diagnostics, "stats_server", lambda s: s.message.startswith("inactive"),
                             "an inactive stats_server's diagnostics")
    assert values(status)["fingerprint"] == fingerprint and values(status)["lifecycle_state"] == "inactive"
    more_statuses(probe, diagnostics, "stats_server", 1)  # (from the same process as any statistics would be)
    assert served == [] and not service.service_is_ready()  # inactive: verified, not served

    assert manager.change("activate"), server.output()
    assert manager.state() == "active"
    probe.spin_until(lambda: served and service.service_is_ready(), 30, "fan/norm_stats and fan/get_norm_stats")
    assert served[0].fingerprint == fingerprint
    future = service.call_async(GetNormStats.Request(expected_fingerprint=fingerprint))
    probe.spin_until(future.done, 30, "the get_norm_stats reply")
    assert future.result().success

    assert manager.change("deactivate") and manager.state() == "inactive"
    probe.spin_until(lambda: not service.service_is_ready(), 30, "fan/get_norm_stats withdrawn")
    assert manager.change("cleanup") and manager.state() == "unconfigured"
    info = bag_info(tmp_path / "rec" / "stats_server.mcap")  # closed by the cleanup, the process still running
    assert info.topics["/fan/norm_stats"].count == 1 and info.kind == "stats_server"
    # configured again (into a recording of its own) and shut down from active
    assert manager.change("configure") and manager.change("activate") and manager.state() == "active"
    probe.spin_until(lambda: len(served) >= 2, 30, "the statistics served again")
    assert manager.change("shutdown") and manager.state() == "finalized"
    assert bag_info(tmp_path / "rec" / "stats_server_2.mcap").topics["/fan/norm_stats"].count == 1
    assert server.returncode is None
    assert server.stop() == 0, server.output()


def test_policy_commands_nothing_until_activated_and_stops_when_deactivated(launch, probe, follower, checkpoint):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction

    from fan_ros.ros import qos

    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")  # lifecycle false: active at once
    assert Manager(probe, "stats_server").state() == "active"
    policy = launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "lifecycle:=true")
    manager = Manager(probe, "policy")
    assert manager.state() == "unconfigured"

    assert manager.change("configure"), policy.output()
    assert manager.state() == "inactive"
    # inactive with statistics and fresh joint states: it would act now, and commands nothing
    status = wait_for_status(probe, diagnostics, "policy", lambda s: values(s).get("ready") == "True",
                             "an inactive policy ready to act (statistics accepted, joint states fresh)")
    assert status.message == "inactive: not commanding (ready to act)", status.message
    assert values(status)["lifecycle_state"] == "inactive"
    more_statuses(probe, diagnostics, "policy", 2)  # two more seconds of joint states at 100 Hz
    assert follower.commands == [] and actions == []
    assert len(follower.states) > 100

    assert manager.change("activate"), policy.output()
    assert manager.state() == "active"
    probe.spin_until(lambda: len(actions) >= 10 and min(len(follower.commanded(arm)) for arm in ("left", "right")) >= 10,
                     60, "10 actions and 10 commands per arm once active")

    assert manager.change("deactivate"), policy.output()
    assert manager.state() == "inactive"
    wait_for_status(probe, diagnostics, "policy", lambda s: s.message.startswith("inactive"),
                    "the deactivated policy's diagnostics")
    commanded, acted = len(follower.commands), len(actions)
    more_statuses(probe, diagnostics, "policy", 2)
    assert len(follower.commands) == commanded and len(actions) == acted  # holds: commands nothing more
    assert policy.stop() == 0, policy.output()


def test_stats_server_configure_refuses_a_tampered_file_and_stays_unconfigured(launch, probe, tmp_path):
    stats_file = tampered_stats(tmp_path)
    server = launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={stats_file}", "-p", "lifecycle:=true")
    manager = Manager(probe, "stats_server")
    assert manager.change("configure") is False
    assert manager.state() == "unconfigured"
    probe.spin_until(lambda: "edited after freezing" in server.output(), 30, "the refusal on the log")
    line = next(line for line in server.output().splitlines() if "edited after freezing" in line)
    assert "configure failed" in line and str(stats_file) in line and "[ERROR]" in line, line
    assert server.returncode is None  # a refused configure ends nothing
    shutil.copyfile(SAMPLE, stats_file)  # the file mended, configure again
    assert manager.change("configure"), server.output()
    assert manager.state() == "inactive"


@pytest.mark.parametrize("broken", ["checkpoint", "stats_file"])
def test_policy_configure_refuses_a_broken_file_and_stays_unconfigured(broken, launch, probe, checkpoint, tmp_path):
    """A checkpoint whose weights are not a safetensors file, or (stats_source file) a tampered stats file."""
    args = ["-p", f"checkpoint:={checkpoint}", "-p", "lifecycle:=true"]
    if broken == "checkpoint":
        bad = tmp_path / "broken"
        shutil.copytree(checkpoint, bad)
        (bad / "model.safetensors").write_bytes(b"not a safetensors file")
        args[1], reason = f"checkpoint:={bad}", "not a safetensors file"
    else:
        bad = tampered_stats(tmp_path)
        args += ["-p", "stats_source:=file", "-p", f"stats_file:={bad}"]
        reason = "edited after freezing"
    policy = launch("fan_ros.nodes.policy", *args)
    manager = Manager(probe, "policy")
    assert manager.change("configure") is False
    assert manager.state() == "unconfigured"
    probe.spin_until(lambda: "configure failed" in policy.output(), 60, "the refusal on the log")
    line = next(line for line in policy.output().splitlines() if "configure failed" in line)
    assert str(bad) in line and reason in line and "[ERROR]" in line, line
    assert policy.returncode is None
