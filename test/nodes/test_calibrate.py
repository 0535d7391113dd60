"""calibrate as a real process: trajectory bags with the right topics and metadata, checklist services, live
coverage on diagnostics, freeze refusals (incomplete checklist, existing name), and a kill -9 mid-trajectory."""

import hashlib
import json
import signal
import time

import numpy as np
import pytest

from conftest import Follower, run_fan_ros


def call(probe, client, request, timeout=10.0):
    future = client.call_async(request)
    probe.spin_until(future.done, timeout, f"a response from {client.srv_name}")
    return future.result()


class ActionSource:
    """A leader arm stand-in in the probe: publishes teleop/action at 30 Hz and remembers when."""

    def __init__(self, probe, embodiment):
        from fan_ros_msgs.msg import HybridAction

        from fan_ros.ros import qos
        from fan_ros.ros.conversions import hybrid_action_msg

        self.sent: list[float] = []  # wall-clock time.time() of each publish
        self.running = False
        self._n = 0
        self._make = hybrid_action_msg
        self.emb = embodiment
        self.node = probe.node
        self.pub = probe.node.create_publisher(HybridAction, "teleop/action", qos.ACTION)
        probe.node.create_timer(1 / 30, self._tick)

    def _tick(self):
        if not self.running:
            return
        self._n += 1
        values = 0.01 * np.sin(self._n / 10 + np.arange(14))
        values[self.emb.gripper_mask] = 0.035 + 0.03 * np.sin(self._n / 7)
        self.pub.publish(self._make(values, self.emb.names, normalized=False, fingerprint="", stamp=self.node.get_clock().now().to_msg()))
        self.sent.append(time.time())


@pytest.fixture
def rig(launch, probe, tmp_path, embodiment):
    """calibrate with a tmp bag_root and stats_dir, a joint-state follower and an action source in the probe."""
    from fan_ros_msgs.srv import FreezeStats, MarkChecklistItem
    from std_srvs.srv import Trigger

    follower = Follower(probe, embodiment)
    source = ActionSource(probe, embodiment)

    def start_calibrate(session="manual", name=None):
        node = launch("fan_ros.nodes.calibrate", "-p", f"bag_root:={tmp_path / 'bags'}", "-p", f"session:={session}",
                      "-p", f"stats_dir:={tmp_path / 'stats'}", name=name)
        clients = {
            "start": probe.node.create_client(Trigger, "calibrate/start_trajectory"),
            "stop": probe.node.create_client(Trigger, "calibrate/stop_trajectory"),
            "mark": probe.node.create_client(MarkChecklistItem, "calibrate/mark_item"),
            "freeze": probe.node.create_client(FreezeStats, "calibrate/freeze"),
        }
        probe.spin_until(lambda: all(c.service_is_ready() for c in clients.values()), 20, "calibrate's services")
        return node, clients

    return dict(start=start_calibrate, follower=follower, source=source, bags=tmp_path / "bags", stats=tmp_path / "stats")


def test_records_trajectories_reports_coverage_and_refuses_bad_freezes(rig, probe, embodiment):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.srv import FreezeStats, MarkChecklistItem
    from std_srvs.srv import Trigger

    from fan_ros.bagio.reader import bag_info, decode, read_messages
    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    calibrate, c = rig["start"]()
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    rig["source"].running = True
    # nothing recorded yet: nothing to freeze, nothing to mark
    r = call(probe, c["freeze"], FreezeStats.Request(name="early", force=True))
    assert not r.success and "no calibration trajectories" in r.message and r.stats_file == ""
    r = call(probe, c["mark"], MarkChecklistItem.Request(item="reach"))
    assert not r.success and "no trajectory is open" in r.message

    r = call(probe, c["start"], Trigger.Request())
    assert r.success and "trajectory_00.mcap" in r.message
    assert not call(probe, c["start"], Trigger.Request()).success  # one at a time
    assert call(probe, c["mark"], MarkChecklistItem.Request(item="reach")).success
    r = call(probe, c["mark"], MarkChecklistItem.Request(item="wave"))
    assert not r.success and "'wave' is not an item" in r.message and "grasp" in r.message
    start, sent = rig["follower"].q[7], len(rig["source"].sent)
    rig["follower"].target[7] += 0.3  # the right arm's base turns (the follower stands in for the robot)
    # recorded: the turn, and well over the 30 actions the bag is checked for below
    probe.spin_until(lambda: rig["follower"].q[7] - start > 0.25 and len(rig["source"].sent) >= sent + 45, 20,
                     "the right arm turning while 45 actions are sent")
    assert call(probe, c["mark"], MarkChecklistItem.Request(item="grasp")).success
    r = call(probe, c["stop"], Trigger.Request())
    assert r.success and "items reach, grasp" in r.message
    assert not call(probe, c["stop"], Trigger.Request()).success

    # the bag: actions, per-arm joint states and the checklist events, metadata saying what it is
    path = rig["bags"] / "manual" / "trajectory_00.mcap"
    info = bag_info(path)
    assert {"/teleop/action", "/left/joint_states_single", "/right/joint_states_single", "/calibrate/checklist"} <= set(info.topics)
    assert info.topics["/teleop/action"].count >= 30 and info.topics["/right/joint_states_single"].count >= 100
    meta = info.metadata["fan_ros"]
    assert meta["kind"] == "calibration" and meta["session"] == "manual" and meta["trajectory"] == 0
    assert meta["checklist"] == ["reach", "grasp"] and meta["complete"] is True
    events = [json.loads(decode(m).data) for m in read_messages(path, ["/calibrate/checklist"])]
    assert [e["event"] for e in events] == ["start", "mark", "mark", "stop"] and events[2]["item"] == "grasp"

    # live coverage on diagnostics
    probe.spin_until(lambda: any(s.name == "calibrate: checklist" and s.message.startswith("2/") for a in diagnostics for s in a.status),
                     5, "checklist diagnostics")
    latest = {s.name: s for s in diagnostics[-1].status}
    values = {v.key: v.value for v in latest["calibrate: coverage"].values}
    assert float(values["right_joint1 range_share"]) > 0 and values["right_gripper action"].startswith("[")
    checklist_values = {v.key: v.value for v in latest["calibrate: checklist"].values}
    assert checklist_values["item reach"] == "covered (trajectory 0)" and checklist_values["item push"] == "missing (required)"

    # freeze: refused while required items are missing, unless forced; an existing name is never replaced
    r = call(probe, c["freeze"], FreezeStats.Request(name="partial", force=False))
    assert not r.success and "missing required item(s)" in r.message and "push" in r.message and "force" in r.message
    assert not (rig["stats"] / "partial.json").exists()
    r = call(probe, c["freeze"], FreezeStats.Request(name="partial", force=True))
    assert r.success, r.message
    frozen = rig["stats"] / "partial.json"
    assert r.stats_file == str(frozen) and r.fingerprint == NormStats.load(frozen).fingerprint
    stats = NormStats.load(frozen)
    assert stats.protocol == "FAN" and stats.provenance["source"] == "calibration bags"
    cal = stats.provenance["calibration"]
    assert cal["forced"] is True and cal["checklist"]["covered"] == ["reach", "grasp"] and cal["session"] == "manual"
    assert cal["coverage"]["dims"]["right_joint1"]["range_share"] > 0
    before = hashlib.sha256(frozen.read_bytes()).hexdigest()
    r = call(probe, c["freeze"], FreezeStats.Request(name="partial.json", force=True))
    assert not r.success and "exists already" in r.message and "never overwritten" in r.message
    assert hashlib.sha256(frozen.read_bytes()).hexdigest() == before
    assert calibrate.stop() == 0, calibrate.output()


def test_kill_9_mid_trajectory_loses_at_most_a_second(rig, probe, tmp_path, embodiment):
    from fan_ros_msgs.srv import MarkChecklistItem
    from std_srvs.srv import Trigger

    from fan_ros.bagio.errors import TruncatedBagError
    from fan_ros.bagio.reader import bag_info, check_complete, read_messages

    calibrate, c = rig["start"](session="crash")
    source = rig["source"]
    source.running = True
    assert call(probe, c["start"], Trigger.Request()).success
    assert call(probe, c["mark"], MarkChecklistItem.Request(item="reach")).success
    recorded_from = len(source.sent)
    probe.spin_until(lambda: len(source.sent) >= recorded_from + 90, 20, "3 s of actions (90 at 30 Hz) recorded")
    killed_at = time.time()
    calibrate.stop(signal.SIGKILL)
    sent = [t for t in source.sent if t <= killed_at]
    bag = rig["bags"] / "crash" / "trajectory_00.mcap"
    with pytest.raises(TruncatedBagError):
        check_complete(bag)

    recovered = tmp_path / "recovered.mcap"
    code, out, err = run_fan_ros("bag", "recover", bag, "-o", recovered)
    assert code == 0, err
    actions = [m.log_time_ns / 1e9 for m in read_messages(recovered, ["/teleop/action"])]
    sent_while_open = [t for t in sent if t >= actions[0] - 0.05]
    lost = len(sent_while_open) - len(actions)
    assert lost <= 33, f"lost {lost} of {len(sent_while_open)} actions"
    assert killed_at - actions[-1] <= 1.1
    assert bag_info(recovered).kind == "calibration"  # the first metadata record survives a crash

    # restarted on the same session (the recovered file in place of the truncated one), it continues the numbering
    bag.rename(tmp_path / "truncated.mcap")
    recovered.rename(bag.with_name("trajectory_00.recovered.mcap"))
    again, _ = rig["start"](session="crash", name="calibrate_again")
    # (not through the services: DDS discovery still lists the killed server for a while)
    probe.spin_until(lambda: "next trajectory 1" in again.output(), 20, "the restarted calibrate")
    assert "1/25 covered" in again.output()  # the mark made before the crash, from the recovered bag
    assert again.stop() == 0, again.output()
