"""teleop as a real process: the scripted calibration driving calibrate end to end, replay of a recorded bag,
and the keyboard source (refused without a TTY, driven through a pseudo-terminal)."""

import hashlib
import importlib.util
import os
import subprocess
import sys

import numpy as np

from conftest import ROOT, Follower, ros_env, run_fan_ros


def _sim_bridge_available() -> bool:
    try:
        return importlib.util.find_spec("sim_bridge.node") is not None
    except ImportError:
        return False


def test_scripted_calibration_drives_calibrate_to_a_frozen_stats_file(launch, probe, tmp_path, embodiment):
    """The 8 trajectories through calibrate's services, on the sim bridge (or, where it is absent, the
    follower), to a frozen file whose fingerprint is `fan_ros stats compute` of the session folder."""
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction
    from fan_ros_msgs.srv import FreezeStats
    from sensor_msgs.msg import JointState

    from fan_ros.bagio.reader import bag_info
    from fan_ros.calibration.routine import calibration_routine
    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    if _sim_bridge_available():
        launch("sim_bridge.node", "-p", "camera_rate_hz:=0.0", "-p", "real_time_factor:=1.0")
    else:
        Follower(probe, embodiment)
    actions = probe.collect(HybridAction, "teleop/action", qos.ACTION)
    commands = probe.collect(JointState, "right/joint_ctrl_single", qos.COMMAND)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    bags, stats_dir = tmp_path / "bags", tmp_path / "stats"
    calibrate = launch("fan_ros.nodes.calibrate", "-p", f"bag_root:={bags}", "-p", "session:=scripted",
                       "-p", f"stats_dir:={stats_dir}")
    teleop = launch("fan_ros.nodes.teleop", "-p", "source:=scripted", "-p", "drive_calibration:=true",
                    "-p", "freeze_name:=scripted_cal", "-p", "duration_scale:=0.1")
    probe.spin_until(lambda: teleop.proc.poll() is not None, 60, "teleop to finish")
    assert teleop.proc.returncode == 0, teleop.output()
    assert "calibration done" in teleop.output()

    # 8 trajectory bags, each with the items its trajectory covers
    routine = calibration_routine(embodiment)
    session = bags / "scripted"
    files = sorted(session.glob("*.mcap"))
    assert [f.name for f in files] == [f"trajectory_{i:02d}.mcap" for i in range(8)]
    for f, traj in zip(files, routine):
        meta = bag_info(f).metadata["fan_ros"]
        assert meta["checklist"] == list(traj.items) and meta["kind"] == "calibration"
    # commands stayed inside the joint limits; single-arm actions clamp the left arm
    sent = np.array([list(m.position) for m in commands])
    right = embodiment.arm_slice("right")
    played = sum(len(t.positions) for t in calibration_routine(embodiment, duration_scale=0.1))  # at 30 Hz
    assert len(sent) >= 0.8 * played  # (a loaded machine may drop a few on the way to the probe)
    assert np.all(sent >= embodiment.lower_limits[right]) and np.all(sent <= embodiment.upper_limits[right])
    assert any(np.all(np.array(a.values[:7]) == 0.0) for a in actions) and any(np.any(np.array(a.values[:7]) != 0.0) for a in actions)
    assert all(not a.normalized and list(a.names) == list(embodiment.names) for a in actions)

    # the frozen file: a complete checklist, the same coordinate system as `fan_ros stats compute`
    frozen = stats_dir / "scripted_cal.json"
    stats = NormStats.load(frozen)
    assert stats.provenance["calibration"]["checklist"]["complete"] and not stats.provenance["calibration"]["forced"]
    code, _, err = run_fan_ros("stats", "compute", session, "-o", tmp_path / "recomputed.json")
    assert code == 0, err
    assert NormStats.load(tmp_path / "recomputed.json").fingerprint == stats.fingerprint
    # calibrate still runs: the name is taken now, and the file stays as it is
    before = hashlib.sha256(frozen.read_bytes()).hexdigest()
    client = probe.node.create_client(FreezeStats, "calibrate/freeze")
    probe.spin_until(client.service_is_ready, 10, "calibrate/freeze")
    future = client.call_async(FreezeStats.Request(name="scripted_cal", force=True))
    probe.spin_until(future.done, 10, "the freeze response")
    assert not future.result().success and "exists already" in future.result().message
    assert hashlib.sha256(frozen.read_bytes()).hexdigest() == before
    probe.spin_until(lambda: diagnostics and any(s.name == "calibrate: checklist" and s.level == b"\x00" for s in diagnostics[-1].status),
                     5, "a complete checklist on diagnostics")
    assert calibrate.stop() == 0, calibrate.output()
    # and the stats server serves exactly that coordinate system
    from fan_ros_msgs.srv import GetNormStats

    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={frozen}")
    server = probe.node.create_client(GetNormStats, "fan/get_norm_stats")
    probe.spin_until(server.service_is_ready, 20, "fan/get_norm_stats")
    served = server.call_async(GetNormStats.Request(expected_fingerprint=stats.fingerprint))
    probe.spin_until(served.done, 10, "the stats server's answer")
    assert served.result().success and served.result().stats.fingerprint == stats.fingerprint


def test_scripted_waits_for_joint_states_and_holds_when_they_go_stale(launch, probe, embodiment):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction

    from fan_ros.ros import qos

    follower = Follower(probe, embodiment, publish=False)  # the robot is not up yet
    actions = probe.collect(HybridAction, "teleop/action", qos.ACTION)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    teleop = launch("fan_ros.nodes.teleop", "-p", "source:=scripted", "-p", "trajectories:=2", "-p", "duration_scale:=0.1")

    def teleop_says(text):
        return any(s.name == "teleop" and text in s.message for a in diagnostics for s in a.status)

    probe.spin_until(lambda: teleop_says("waiting for joint states"), 20, "teleop waiting for joint states")
    assert follower.commands == [] and actions == []  # never commands from nothing
    follower.paused = False
    probe.spin_until(lambda: teleop_says("playing trajectory 2"), 10, "trajectory 2")
    # stale joint states: teleop re-sends the measured position, sends no action, and resumes afterwards
    follower.paused = True
    held_state = follower.states[-1][1]
    probe.spin_until(lambda: teleop_says("holding the measured position"), 10, "teleop holding on stale joint states")
    # from the hold on: commands re-send the last measured position, and no action goes out
    n_actions, n_commands = len(actions), len(follower.commands)
    probe.spin_until(lambda: len(follower.commands) >= n_commands + 10, 10, "10 more (held) commands")
    held = [(arm, q) for _, arm, q in follower.commands[n_commands:]]
    assert all(np.array_equal(q, held_state[embodiment.arm_slice(arm)]) for arm, q in held)
    assert len(actions) == n_actions
    follower.paused = False
    probe.spin_until(lambda: teleop.proc.poll() is not None, 20, "teleop to finish")
    assert teleop.proc.returncode == 0, teleop.output()
    out = teleop.output()
    assert "holding the measured position" in out and "resuming" in out and "played 1 calibration trajectories" in out


def test_replay_republishes_a_recorded_command_bag_in_time(launch, probe, tmp_path, embodiment):
    from fan_ros_msgs.msg import HybridAction

    from fan_ros.bagio.typestore import fan_typestore
    from fan_ros.bagio.writer import BagWriter
    from fan_ros.calibration.routine import rest_pose
    from fan_ros.config import load_embodiment
    from fan_ros.ros import qos

    T = fan_typestore().types
    bag = tmp_path / "commands.mcap"
    recorded = []
    with BagWriter(bag, metadata={"kind": "teleop"}) as writer:
        for k in range(50):  # 1 s of right-arm commands at 50 Hz
            t = 10**18 + k * 20_000_000
            q = np.r_[rest_pose(load_embodiment()), 0.03]
            q[0] = 0.2 + 0.004 * k
            recorded.append(q)
            stamp = T["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
            writer.write("/right/joint_ctrl_single", T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""), name=list(embodiment.arm_joint_names),
                position=q, velocity=np.zeros(0), effort=np.zeros(0)), t)
    follower = Follower(probe, embodiment)
    actions = probe.collect(HybridAction, "teleop/action", qos.ACTION)
    teleop = launch("fan_ros.nodes.teleop", "-p", "source:=replay", "-p", f"bag:={bag}")
    probe.spin_until(lambda: teleop.proc.poll() is not None, 30, "the replay to finish")
    assert teleop.proc.returncode == 0, teleop.output()
    def replayed_commands():
        right = [(t, q) for t, arm, q in follower.commands if arm == "right"]
        return right, [(t, q) for t, q in right if any(np.array_equal(q, r) for r in recorded)][-len(recorded):]

    probe.spin_until(lambda: len(replayed_commands()[1]) == len(recorded), 10, "every replayed command")
    right, replayed = replayed_commands()
    # the approach ends at the first recorded command; then every recorded command follows
    assert [q[0] for _, q in replayed] == [r[0] for r in recorded]  # every command, in order
    # in time: the replay's own stamps span the recording's 0.98 s (as fast as possible would be ~0; wall-clock
    # arrival times are not compared, they depend on the machine's load)
    stamps = [s for s, q in follower.stamped["right"] if any(np.array_equal(q, r) for r in recorded)][-len(recorded):]
    span = stamps[-1] - stamps[0]
    assert 0.95 <= span < 3.0, span
    first = right.index(replayed[0])
    assert first > 0  # an approach from the measured position came first, not a jump
    assert len(actions) >= 40 and all(not a.normalized for a in actions)

    # a calibration bag (teleop/action only): the same actions again, applied to the measured position
    from fan_ros.bagio.reader import decode, read_messages

    sample = ROOT / "bags" / "calibration" / "sample" / "trajectory_03.mcap"
    recorded_actions = [list(decode(m).values) for m in read_messages(sample, ["teleop/action"])]
    del actions[:]
    teleop = launch("fan_ros.nodes.teleop", "-p", "source:=replay", "-p", f"bag:={sample}", "-p", "replay_speed:=8", name="replay_actions")
    probe.spin_until(lambda: teleop.proc.poll() is not None, 30, "the action replay to finish")
    assert teleop.proc.returncode == 0, teleop.output()
    probe.spin_until(lambda: len(actions) >= len(recorded_actions), 10, "every replayed action")
    assert [list(a.values) for a in actions] == recorded_actions


def test_keyboard_needs_a_terminal(ros_domain):
    proc = subprocess.run([sys.executable, "-m", "fan_ros.nodes.teleop", "--ros-args", "-p", "source:=keyboard"],
                          cwd=ROOT, env=ros_env(ros_domain), stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=30)
    assert proc.returncode == 1
    assert "needs an interactive terminal" in proc.stderr and "not a TTY" in proc.stderr
    help_proc = subprocess.run([sys.executable, "-m", "fan_ros.nodes.teleop", "--help"], cwd=ROOT, capture_output=True,
                               text=True, timeout=30)
    assert help_proc.returncode == 0 and "keyboard" in help_proc.stdout and "switch arm" in help_proc.stdout


def test_keyboard_moves_the_selected_joint_through_a_pty(probe, ros_domain, tmp_path, embodiment):
    import pty

    follower = Follower(probe, embodiment)
    master, slave = pty.openpty()
    log = open(tmp_path / "keyboard.log", "wb")
    proc = subprocess.Popen([sys.executable, "-m", "fan_ros.nodes.teleop", "--ros-args", "-p", "source:=keyboard"],
                            cwd=ROOT, env=ros_env(ros_domain), stdin=slave, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    os.close(slave)
    try:
        probe.spin_until(lambda: any(arm == "right" for _, arm, _ in follower.commands), 20, "keyboard teleop commanding")
        start = [q for _, arm, q in follower.commands if arm == "right"][-1].copy()
        os.write(master, b"6+++")  # right joint6 up three steps of 0.05 rad

        def right_joint6():
            right = [q for _, arm, q in follower.commands if arm == "right"]
            return right[-1][5] if right else float("nan")

        probe.spin_until(lambda: abs(right_joint6() - (start[5] + 0.15)) < 0.02, 10, "right joint6 up by 0.15 rad")
        seen = len(follower.commands)
        probe.spin_until(lambda: len(follower.commands) >= seen + 20, 5, "20 more commands")
        assert abs(right_joint6() - (start[5] + 0.15)) < 0.02  # and it stays there (no fourth step)
        os.write(master, b"q")
        assert proc.wait(timeout=10) == 0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
        os.close(master)
        log.close()

