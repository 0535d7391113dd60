"""Calibration a busy machine cannot spoil (issue 24), with real processes: sim_bridge, calibrate and teleop (the
scripted routine driving calibrate's services) in one ROS domain, recording real MCAP on real PyBullet.

- In lockstep on sim time (bridge lockstep:=true, calibrate and teleop use_sim_time:=true) the frozen q(C) is
  the same whether the machine is idle or a CPU hog runs beside the nodes, and no action is lagged.
- Free running at real_time_factor 0.4 with teleop on the wall clock, the robot falls behind the commands: the
  freeze is refused for lagged actions and no stats file is written.

Each run plays calibration trajectory 0 only (~10 s of sim time), so the checklist is incomplete: the lockstep
runs freeze with force_freeze:=true and their provenance must name the checklist alone."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from fan_ros.calibration.quality import MIN_PROGRESS

pytestmark = pytest.mark.slow  # (multi-process sim runs: make test-fast skips it; make test and CI run it)

#: the lockstep bridge's wait for a command before it advances anyway (live_demo.LOCKSTEP_TIMEOUT_S): long
#: enough that a loaded machine never releases a period by the timeout
LOCKSTEP_TIMEOUT_S = 5.0
#: q(C) of the idle and the loaded run may differ by at most this share of each dimension's q99 - q01
TOLERANCE = 0.01
RUN_TIMEOUT_S = 120.0


def wait_for_exit(process, timeout: float, others=(), pause=time.sleep) -> int:
    """Wait for `process` to exit (`pause(0.2)` between looks); fail early (with the logs) if one of `others`
    dies first."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.returncode is not None:
            return process.returncode
        for other in others:
            if other.returncode is not None:
                raise AssertionError(f"{other.name} exited early\n{other.output()}\n{process.output()}")
        pause(0.2)
    raise AssertionError(f"{process.name} still running after {timeout} s\n{process.output()}\n"
                         + "\n".join(o.output() for o in others))


def calibrate_trajectory_0(launch, tmp_path, tag: str, *, lockstep: bool, force: bool, pause=time.sleep):
    """Bridge + calibrate + teleop (scripted, trajectory 0, driving calibrate, freezing `tag`); returns
    (teleop's exit code, the stats file path, the processes), every process stopped."""
    if lockstep:
        bridge_args = ["lockstep:=true", f"lockstep_timeout_s:={LOCKSTEP_TIMEOUT_S}", "real_time_factor:=1.0"]
        sim_time = ["use_sim_time:=true"]
    else:
        bridge_args, sim_time = ["real_time_factor:=0.4"], []
    p = lambda *values: [arg for v in values for arg in ("-p", v)]  # noqa: E731
    stats_dir = tmp_path / f"stats_{tag}"
    bridge = launch("sim_bridge.node", *p("scene:=tabletop", "seed:=0", "camera_rate_hz:=0.0",
                                          "perception_rate_hz:=0.0", *bridge_args), name=f"sim_bridge_{tag}")
    calibrate = launch("fan_ros.nodes.calibrate", *p(f"bag_root:={tmp_path / 'bags'}", f"session:={tag}",
                                                     f"stats_dir:={stats_dir}", *sim_time), name=f"calibrate_{tag}")
    teleop = launch("fan_ros.nodes.teleop", *p("source:=scripted", "drive_calibration:=true", f"freeze_name:={tag}",
                                               "exit_when_done:=true", "trajectories:=0",
                                               f"force_freeze:={'true' if force else 'false'}", *sim_time),
                    name=f"teleop_{tag}")
    try:
        code = wait_for_exit(teleop, RUN_TIMEOUT_S, others=(bridge, calibrate), pause=pause)
    finally:
        for process in (teleop, calibrate, bridge):
            process.stop()
    return code, stats_dir / f"{tag}.json", dict(bridge=bridge, calibrate=calibrate, teleop=teleop)


def assert_forced_for_the_checklist_only(stats, tag):
    cal = stats.provenance["calibration"]
    assert cal["forced"] is True and cal["session"] == tag
    despite = cal["forced_despite"]
    assert len(despite) == 1 and despite[0].startswith("checklist fan_paper_piper_x is incomplete"), despite
    assert "lagged" not in despite[0]
    quality = cal["recording_quality"]
    assert list(quality) == ["trajectory_00.mcap"]
    q = quality["trajectory_00.mcap"]
    assert q["actions"] >= 250, q  # ~10 s of 30 Hz actions
    # Nothing lagged in lockstep, however starved calibrate itself is: the robot is judged on its own stamps (a
    # check on calibrate's receive times once counted 1 of 305 as stale beside the hog), and calibrate's 2 s queue
    # keeps every state
    assert q["lagged_actions"] == 0, q
    assert q["lowest_progress"] >= MIN_PROGRESS, q
    return q


def compare(idle, loaded, key: str) -> tuple[float, float, str]:
    """(max |dq|, its largest share of the idle run's q99 - q01, what is off, '' if nothing) over `key`'s
    dimensions: within TOLERANCE of the width, and exactly equal where the width is 0."""
    a, b = idle.key(key), loaded.key(key)
    width = np.asarray(a.q99) - np.asarray(a.q01)
    dq = np.maximum(np.abs(np.asarray(b.q01) - np.asarray(a.q01)), np.abs(np.asarray(b.q99) - np.asarray(a.q99)))
    moving = width > 1e-9  # the left arm's action dims of a single-arm trajectory are all zero: q01 = q99 = 0
    assert moving.sum() >= 7
    share = np.where(moving, dq / np.where(moving, width, 1.0), 0.0)
    worst = int(np.argmax(share))
    off = ("" if np.all(share <= TOLERANCE) and np.all(dq[~moving] <= 1e-9) else
           f"{key} {a.names[worst]}: |dq| {dq[worst]:.4g} = {share[worst]:.2%} of its width {width[worst]:.4g}; "
           f"zero-width dims off by {dq[~moving].max():.3g}")
    return float(dq.max()), float(share.max()), off


def lockstep_timeouts(diagnostics) -> list[int]:
    """The bridge's lockstep_timeouts counts, in the order its diagnostics came."""
    return [int({v.key: v.value for v in s.values}["lockstep_timeouts"])
            for a in diagnostics for s in a.status if s.name == "sim_bridge: world"]


def test_lockstep_calibration_gives_the_same_q_c_on_a_loaded_machine(launch, probe, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    started = time.monotonic()
    code, idle_file, procs = calibrate_trajectory_0(launch, tmp_path, "idle", lockstep=True, force=True,
                                                    pause=probe.spin_for)
    assert code == 0, procs["teleop"].output()
    assert "calibration done" in procs["teleop"].output()
    idle_s = time.monotonic() - started
    # every period was released by teleop's command, none by the bridge's timeout (what makes runs repeat)
    idle_timeouts = lockstep_timeouts(diagnostics)
    diagnostics.clear()

    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
    try:
        started = time.monotonic()
        code, hog_file, procs = calibrate_trajectory_0(launch, tmp_path, "hog", lockstep=True, force=True,
                                                       pause=probe.spin_for)
        hog_s = time.monotonic() - started
        assert hog.poll() is None  # it really ran beside the nodes all along
    finally:
        os.killpg(hog.pid, signal.SIGKILL)
        hog.wait(timeout=10)
    assert code == 0, procs["teleop"].output()
    hog_timeouts = lockstep_timeouts(diagnostics)
    assert len(idle_timeouts) >= 5 and len(hog_timeouts) >= 5  # one a second of sim time
    assert max(idle_timeouts) == 0 and max(hog_timeouts) == 0, (idle_timeouts, hog_timeouts)

    idle, loaded = NormStats.load(idle_file), NormStats.load(hog_file)
    q_idle = idle.provenance["calibration"]["recording_quality"]["trajectory_00.mcap"]
    q_hog = loaded.provenance["calibration"]["recording_quality"]["trajectory_00.mcap"]
    dq_action, share_action, action_off = compare(idle, loaded, "action")
    dq_state, share_state, state_off = compare(idle, loaded, "state")
    print(f"\nlockstep trajectory 0: idle {idle_s:.0f} s wall, beside a CPU hog {hog_s:.0f} s wall; actions "
          f"{q_idle['actions']} / {q_hog['actions']} ({q_idle['lagged_actions']} / {q_hog['lagged_actions']} lagged), "
          f"states {idle.state.count} / {loaded.state.count}; action q(C): max |dq| {dq_action:.3g} "
          f"({share_action:.3%} of a width); state: max |dq| {dq_state:.3g} ({share_state:.3%}); fingerprints "
          f"{'equal' if idle.fingerprint == loaded.fingerprint else 'differ'}")
    assert not action_off and not state_off, f"{action_off} {state_off}"
    assert_forced_for_the_checklist_only(idle, "idle")
    assert_forced_for_the_checklist_only(loaded, "hog")
    # the same actions were recorded (a loaded machine may only stretch the wall time)
    assert abs(q_idle["actions"] - q_hog["actions"]) <= 0.01 * q_idle["actions"]


def test_a_free_running_bridge_behind_wall_clock_commands_is_refused_for_lag(launch, probe, tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

    from fan_ros.ros import qos

    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    code, stats_file, procs = calibrate_trajectory_0(launch, tmp_path, "lag", lockstep=False, force=False,
                                                     pause=probe.spin_for)
    teleop_log, calibrate_log = procs["teleop"].log.read_text(), procs["calibrate"].log.read_text()
    assert code == 1, procs["teleop"].output()
    refusal = [line for line in teleop_log.splitlines() if "calibrate refused to freeze" in line]
    assert len(refusal) == 1, procs["teleop"].output()
    line = refusal[0]
    # the checklist (trajectory 0 alone) and the lag, both named
    assert "checklist fan_paper_piper_x is incomplete" in line
    assert f"{tmp_path / 'bags' / 'lag'}: " in line
    assert "were recorded while the robot lagged behind the commands" in line
    assert "trajectory_00.mcap: " in line and "actions lagged" in line
    lagged = re.search(r"(\d+) of (\d+) actions \(([\d.]+)%\) were recorded while", line)
    assert lagged and float(lagged.group(3)) > 50.0, line
    lowest = re.search(r"lowest robot/command time progress (\d+\.\d+)", line)
    assert lowest and 0.2 <= float(lowest.group(1)) < MIN_PROGRESS, line  # about the bridge's 0.4
    assert not stats_file.exists()
    assert not (stats_file.parent.exists() and list(stats_file.parent.iterdir()))
    assert (tmp_path / "bags" / "lag" / "trajectory_00.mcap").exists()
    assert "calibration done" not in teleop_log and "froze" not in calibrate_log
    assert "were recorded while the robot lagged behind the commands" in calibrate_log  # its error, too
    # live, while recording: calibrate's diagnostics warned that the robot lags behind the commands
    recording = [s for a in diagnostics for s in a.status if s.name == "calibrate: recording"]
    lagging = [s for s in recording if "the robot lags behind the commands" in s.message]
    assert lagging, [s.message for s in recording]
    assert all(s.level == DiagnosticStatus.WARN for s in lagging)
    values = {v.key: v.value for v in lagging[-1].values}
    assert int(values["quality lagged_actions"]) > 0 and float(values["quality lowest_progress"]) < MIN_PROGRESS
