"""A calibration recording's lag (fan_ros.calibration.quality) on synthetic streams, no ROS: a robot keeping up,
one at 0.4x, a state stream that stalls, actions without stamps, the 0.5% refusal threshold, the per-step
share; `bag_quality` on a real MCAP agreeing with the live feed; and CalibrationSession's freeze refusing,
forcing and accepting on the bags' quality."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter
from fan_ros.calibration.checklist import Checklist
from fan_ros.calibration.quality import (MAX_LAGGED_SHARE, MIN_PROGRESS, STALE_PERIODS, QualityReport,
                                         TrackingQuality, bag_quality, session_problems)
from fan_ros.calibration.session import CalibrationSession
from fan_ros.config import read_yaml
from fan_ros.core.stats_file import NormStats

CHECKLIST_FILE = ROOT / "config" / "calibration" / "checklist.yaml"
T0_NS = 1_700_000_000 * 10**9  # a wall-clock-like origin, as a real recording's stamps have
STATE_HZ, ACTION_HZ = 200, 30
#: actions fall between state instants (no ties in receive order to reason about)
ACTION_OFFSET_NS = 1_100_000


@pytest.fixture(scope="module")
def checklist():
    return Checklist.from_mapping(read_yaml(CHECKLIST_FILE), str(CHECKLIST_FILE))


def stream(embodiment, duration_s: float = 10.0, *, robot_rate: float = 1.0, stall: tuple[float, float] | None = None,
           clock_stops: bool = False, zero_action_stamps: bool = False, action_values=None):
    """Events (received_ns, kind, arm, stamp_ns, values) sorted by arrival: both arms' joint states every 1/200 s
    of robot time, actions every 1/30 s of command (wall) time stamped with the latest measurement's stamp. The robot's clock runs at
    `robot_rate` x wall time. `stall` (wall s, from the start): no states in [a, b); with `clock_stops` the
    robot's clock stood still meanwhile (a paused simulator), else it ran on (a driver whose messages stopped)."""
    events = []
    period_ns = round(1e9 / STATE_HZ / robot_rate)  # wall time per state
    paused_ns = 0
    k = 0
    while (received := k * period_ns) < duration_s * 1e9:
        k += 1
        if stall and stall[0] * 1e9 <= received < stall[1] * 1e9:
            continue
        if stall and clock_stops and received >= stall[1] * 1e9:
            paused_ns = round((stall[1] - stall[0]) * 1e9)
        robot_ns = round((received - paused_ns) * robot_rate)
        for j, arm in enumerate(embodiment.arms):
            events.append((T0_NS + received + j * 1000, "state", arm, T0_NS + robot_ns, None))
    n = 0
    while (received := n * round(1e9 / ACTION_HZ) + ACTION_OFFSET_NS) < duration_s * 1e9:
        values = np.zeros(embodiment.dim) if action_values is None else action_values(n)
        events.append((T0_NS + received, "action", None, 0, values))
        n += 1
    events.sort(key=lambda e: e[0])
    # as teleop stamps an action: with the stamp of the measurement it is a delta against (the older arm's latest)
    latest: dict[str, int] = {}
    for i, (received, kind, arm, stamp, values) in enumerate(events):
        if kind == "state":
            latest[arm] = stamp
        elif not zero_action_stamps:
            events[i] = (received, kind, arm, min(latest.values()) if len(latest) == len(embodiment.arms) else T0_NS,
                         values)
    return events


def feed(embodiment, events) -> TrackingQuality:
    """The events into a TrackingQuality as the calibrate node feeds it (seconds from integer nanoseconds)."""
    quality = TrackingQuality(embodiment)
    for _received, kind, arm, stamp, values in events:
        if kind == "state":
            quality.add_state(arm, stamp / 1e9)
        else:
            quality.add_action(stamp / 1e9, values)
    return quality


def action_times(events) -> np.ndarray:
    return np.array([e[0] for e in events if e[1] == "action"]) / 1e9 - T0_NS / 1e9


def test_a_robot_keeping_up_lags_nowhere(embodiment):
    report = feed(embodiment, stream(embodiment)).report()
    assert report.actions == 300 and report.lagged == 0 and report.unjudged == ""
    assert report.progress == pytest.approx(1.0, abs=0.01)
    assert report.state_rate_hz == pytest.approx({"left": 200.0, "right": 200.0}, rel=1e-3)
    assert report.max_state_gap_s == pytest.approx({"left": 0.005, "right": 0.005}, abs=1e-6)
    assert report.line() == "0/300 actions lagged (0.0%); lowest robot/command time progress 1.00"
    assert session_problems({"trajectory_00.mcap": report}) == []


def test_a_robot_at_0_4x_lags_in_every_window(embodiment):
    report = feed(embodiment, stream(embodiment, robot_rate=0.4)).report()
    assert report.actions == 300
    assert report.lagged_share >= 0.95, report.line()
    assert report.progress == pytest.approx(0.4, abs=0.02)
    # 200 Hz of robot time is 80 Hz of wall time: not stale (3 command periods are 0.1 s), only slow
    assert report.state_rate_hz["right"] == pytest.approx(200.0, rel=1e-3)
    problems = session_problems({"trajectory_00.mcap": report})
    assert len(problems) == 1
    assert f"{report.lagged} of 300 actions" in problems[0] and "robot lagged behind the commands" in problems[0]
    assert "trajectory_00.mcap: " in problems[0] and "lowest robot/command time progress 0.40" in problems[0]
    assert "force=true" in problems[0] and "lockstep:=true" in problems[0]


def test_a_stalled_state_stream_lags_the_actions_during_the_stall_only(embodiment):
    stall = (5.3, 5.8)
    events = stream(embodiment, stall=stall)
    acts = action_times(events)
    last_state_before = 5.295  # the last state instant before the stall
    # every action received between the states around the gap (0.505 s apart on the robot's clock, more than
    # STALE_PERIODS command periods): computed against a state that stopped being renewed
    assert stall[1] - last_state_before > STALE_PERIODS / embodiment.action_rate_hz
    expected = int(np.sum((acts > last_state_before) & (acts < stall[1])))
    assert expected >= 14  # ~0.5 s of 30 Hz actions
    report = feed(embodiment, events).report()
    assert report.lagged == expected, report.line()
    # the rest are not: the window's robot time still advanced with the commands' (the driver's clock ran on)
    assert report.progress >= MIN_PROGRESS
    assert report.max_state_gap_s["left"] == pytest.approx(stall[1] - last_state_before, abs=1e-6)
    # none before the stall (a prefix ending where it starts)
    before = feed(embodiment, [e for e in events if e[0] < T0_NS + stall[0] * 1e9]).report()
    assert before.lagged == 0 and before.actions == int(np.sum(acts < stall[0]))


def test_a_paused_robot_clock_lags_its_whole_window(embodiment):
    """A simulator that stood still for 0.5 s: that 1 s window's robot time advanced by about half its
    command time, so all its actions lagged; the windows after it (robot 0.5 s behind, but keeping pace) did not."""
    events = stream(embodiment, stall=(5.3, 5.8), clock_stops=True)
    acts = action_times(events)
    window = np.floor(acts - acts[0])
    report = feed(embodiment, events).report()
    assert report.lagged == int(np.sum(window == 5)) == 30, report.line()
    assert report.progress == pytest.approx(0.5, abs=0.02)


def test_actions_without_stamps_are_not_judged_and_refuse_nothing(embodiment):
    for robot_rate in (1.0, 0.4):  # even a lagging robot: without the commands' clock lag cannot be told
        report = feed(embodiment, stream(embodiment, robot_rate=robot_rate, zero_action_stamps=True)).report()
        assert report.actions == 300 and report.lagged == 0 and math.isnan(report.progress)
        assert report.unjudged == "the actions' stamps do not advance (zero or out of order)"
        assert report.line() == "lag not judged: the actions' stamps do not advance (zero or out of order)"
        summary = report.summary()
        assert summary["unjudged"] == report.unjudged and summary["lowest_progress"] is None
        assert session_problems({"trajectory_00.mcap": report}) == []


def _report(actions: int, lagged: int) -> QualityReport:
    return QualityReport(actions, lagged, 0.5 if lagged else 1.0, {}, {}, {})


@pytest.mark.parametrize("lagged, refused", [(4, False), (5, False), (6, True)])
def test_the_session_threshold_is_half_a_percent_of_all_actions(lagged, refused):
    assert MAX_LAGGED_SHARE == 0.005
    reports = {"trajectory_00.mcap": _report(600, 0), "trajectory_01.mcap": _report(400, lagged)}  # 1000 in all
    problems = session_problems(reports)
    assert bool(problems) is refused
    if refused:
        assert problems[0].startswith(f"{lagged} of 1000 actions (0.6%) were recorded while the robot lagged")
        assert "trajectory_01.mcap: 6/400 actions lagged" in problems[0]
        assert "trajectory_00.mcap" not in problems[0]  # only the trajectories that have lagged actions


def test_the_threshold_on_a_total_it_does_not_divide():
    # 0.5% of 310 is 1.55 actions: 1 passes, 2 do not
    assert session_problems({"a.mcap": _report(310, 1)}) == []
    assert "2 of 310 actions" in session_problems({"a.mcap": _report(310, 2)})[0]
    assert session_problems({}) == [] and session_problems({"a.mcap": _report(0, 0)}) == []


def test_beyond_step_share_counts_joint_actions_over_the_per_step_limit(embodiment):
    limit = embodiment.max_joint_delta_per_step
    names = list(embodiment.names)
    rj1, rj2, lj3, lg = (names.index(n) for n in ("right_joint1", "right_joint2", "left_joint3", "left_gripper"))

    def values(n):
        a = np.zeros(embodiment.dim)
        a[rj1] = 1.5 * limit if n % 10 < 3 else 0.5 * limit  # 30% beyond
        a[rj2] = limit  # exactly at the limit: not beyond
        a[lj3] = -1.2 * limit if n % 20 == 0 else 0.0  # 5% beyond, negative
        a[lg] = 0.5  # a gripper target, not a delta: never counted
        return a

    report = feed(embodiment, stream(embodiment, duration_s=2.0, action_values=values)).report()
    assert report.actions == 60
    assert report.beyond_step == pytest.approx({"right_joint1": 0.3, "left_joint3": 0.05})
    assert report.summary()["beyond_step_share"] == {"right_joint1": 0.3, "left_joint3": 0.05}
    assert report.lagged == 0  # only reported, never a refusal
    assert feed(embodiment, []).report().beyond_step == {}


# -- real bags --------------------------------------------------------------------------------------------
def write_bag(path: Path, embodiment, events, *, marks: tuple[str, ...] = ()) -> Path:
    """The events as calibrate records them: `/left|right/joint_states_single` and `/teleop/action`, log time =
    receive time, header stamps as given; checklist mark events on `/calibrate/checklist` at the start."""
    store = fan_typestore()
    T = store.types

    def header(ns):
        return T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
                                        frame_id="")

    q = {arm: np.append(np.linspace(-0.2, 0.2, 6), 0.03) for arm in embodiment.arms}
    meta = {"kind": "calibration", "session": path.parent.name, "trajectory": 0, "complete": True}
    with BagWriter(path, metadata=meta, fsync=False) as w:
        for k, item in enumerate(marks):
            w.write("/calibrate/checklist", T["std_msgs/msg/String"](data=json.dumps(
                {"event": "mark", "item": item, "trajectory": 0, "time_s": 0.0})), events[0][0] - 1000 + k)
        for i, (received, kind, arm, stamp, values) in enumerate(events):
            if kind == "state":
                q[arm] = q[arm] + 1e-4 * np.sin(i / 50 + np.arange(7))  # some motion for the statistics
                w.write(f"/{arm}/joint_states_single", T["sensor_msgs/msg/JointState"](
                    header=header(stamp), name=list(embodiment.arm_joint_names), position=q[arm].copy(),
                    velocity=np.zeros(0), effort=np.zeros(0)), received)
            else:
                w.write("/teleop/action", T["fan_ros_msgs/msg/HybridAction"](
                    header=header(stamp), names=list(embodiment.names), values=np.asarray(values, dtype=np.float64),
                    normalized=False, stats_fingerprint=""), received)
    return path


def wavy(embodiment):
    def values(n):
        a = 0.02 * np.sin(n / 9 + np.arange(embodiment.dim))
        a[embodiment.gripper_mask] = 0.035 + 0.03 * np.sin(n / 7)
        if n % 25 == 0:
            a[7] = 0.15  # beyond the per-step limit now and then
        return a
    return values


def test_bag_quality_agrees_with_the_live_feed(tmp_path, embodiment):
    # keeping up for 3 s, then the robot at 0.5x: some lagged, some not
    first = stream(embodiment, 3.0, action_values=wavy(embodiment))
    later = stream(embodiment, 3.0, robot_rate=0.5, action_values=wavy(embodiment))
    shift = 3 * 10**9
    events = first + [(r + shift, k, a, (s + shift if k == "action" else T0_NS + 3 * 10**9 + (s - T0_NS)), v)
                      for r, k, a, s, v in later]
    live = feed(embodiment, events).report()
    assert 0 < live.lagged < live.actions and live.beyond_step, live.summary()
    from_bag = bag_quality(write_bag(tmp_path / "s" / "trajectory_00.mcap", embodiment, events), embodiment)
    assert from_bag.summary() == live.summary()
    assert (from_bag.actions, from_bag.lagged) == (live.actions, live.lagged)
    assert from_bag.progress == pytest.approx(live.progress, abs=1e-9) and from_bag.progress == pytest.approx(0.5, abs=0.03)


# -- the session's freeze ---------------------------------------------------------------------------------
def session_with(tmp_path, checklist, embodiment, name, events, marks=()):
    write_bag(tmp_path / "bags" / name / "trajectory_00.mcap", embodiment, events, marks=marks)
    return CalibrationSession(name, tmp_path / "bags", checklist, str(CHECKLIST_FILE), embodiment, warn=print)


def test_freeze_refuses_a_lagged_session_unless_forced_and_says_so_in_the_provenance(tmp_path, checklist, embodiment):
    events = stream(embodiment, 4.0, robot_rate=0.4, action_values=wavy(embodiment))
    s = session_with(tmp_path, checklist, embodiment, "lagged", events, marks=checklist.required_ids)
    assert not s.progress.missing_required  # the checklist is complete: lag alone refuses
    folder = tmp_path / "bags" / "lagged"
    refused = s.freeze("qc", tmp_path / "stats")
    assert not refused.success and refused.stats_file == ""
    assert refused.message.startswith(f"{folder}: ")
    assert "were recorded while the robot lagged behind the commands" in refused.message
    assert "trajectory_00.mcap: " in refused.message and "force=true" in refused.message
    assert "checklist" not in refused.message
    assert not (tmp_path / "stats" / "qc.json").exists()

    forced = s.freeze("qc", tmp_path / "stats", force=True)
    assert forced.success, forced.message
    assert forced.message.endswith(" (forced despite lagged actions)") and "(forced; missing" not in forced.message
    cal = NormStats.load(forced.stats_file).provenance["calibration"]
    assert cal["forced"] is True
    assert cal["forced_despite"] == [refused.message]
    quality = cal["recording_quality"]["trajectory_00.mcap"]
    assert quality["actions"] == 120 and quality["lagged_actions"] >= 0.9 * 120
    assert quality["lowest_progress"] == pytest.approx(0.4, abs=0.02)


def test_freeze_names_both_an_incomplete_checklist_and_lag(tmp_path, checklist, embodiment):
    s = session_with(tmp_path, checklist, embodiment, "both", stream(embodiment, 3.0, robot_rate=0.4,
                                                                     action_values=wavy(embodiment)))
    refused = s.freeze("qc", tmp_path / "stats")
    assert not refused.success
    incomplete, lag = refused.message.split("; and ")
    assert incomplete.startswith("checklist fan_paper_piper_x is incomplete: missing required item(s) reach")
    assert lag.startswith(f"{tmp_path / 'bags' / 'both'}: ") and "robot lagged" in lag
    forced = s.freeze("qc", tmp_path / "stats", force=True)
    assert forced.success and "(forced; missing" in forced.message and "(forced despite lagged actions)" in forced.message
    assert NormStats.load(forced.stats_file).provenance["calibration"]["forced_despite"] == [incomplete, lag]


def test_freeze_refuses_a_missing_range_item_as_a_missing_primitive_and_forced_says_so(tmp_path, checklist, embodiment):
    """Every primitive covered but one required range item (the motion range R) missing: refused like a missing
    primitive; forced, the provenance records that items were missing (not only that force was asked)."""
    range_item = next(i.id for i in checklist.items if i.kind == "range" and i.required)
    marks = [i for i in checklist.required_ids if i != range_item]
    s = session_with(tmp_path, checklist, embodiment, "norange", stream(embodiment, 4.0, action_values=wavy(embodiment)),
                     marks=marks)
    assert s.progress.missing_required == (range_item,)
    refused = s.freeze("qc", tmp_path / "stats")
    assert not refused.success
    assert refused.message.startswith(f"checklist fan_paper_piper_x is incomplete: missing required item(s) {range_item};")
    forced = s.freeze("qc", tmp_path / "stats", force=True)
    assert forced.success and forced.message.endswith(f" (forced; missing {range_item})")
    cal = NormStats.load(forced.stats_file).provenance["calibration"]
    assert cal["forced"] is True and cal["forced_despite"] == [refused.message]
    complete = session_with(tmp_path / "2", checklist, embodiment, "all", stream(embodiment, 4.0, action_values=wavy(embodiment)),
                            marks=checklist.required_ids)
    done = complete.freeze("qc", tmp_path / "2" / "stats", force=True)  # force with nothing missing: not "forced"
    assert done.success and NormStats.load(done.stats_file).provenance["calibration"]["forced"] is False


def test_freeze_accepts_a_session_that_kept_up(tmp_path, checklist, embodiment):
    events = stream(embodiment, 4.0, action_values=wavy(embodiment))
    s = session_with(tmp_path, checklist, embodiment, "good", events, marks=checklist.required_ids)
    done = s.freeze("qc", tmp_path / "stats")
    assert done.success, done.message
    assert "forced" not in done.message
    cal = NormStats.load(done.stats_file).provenance["calibration"]
    assert cal["forced"] is False and "forced_despite" not in cal
    quality = cal["recording_quality"]["trajectory_00.mcap"]
    assert quality["actions"] == 120 and quality["lagged_actions"] == 0
    assert quality["lowest_progress"] == pytest.approx(1.0, abs=0.01)
    assert quality == bag_quality(tmp_path / "bags" / "good" / "trajectory_00.mcap", embodiment).summary()


def test_forced_despite_an_incomplete_checklist_only_names_the_checklist(tmp_path, checklist, embodiment):
    s = session_with(tmp_path, checklist, embodiment, "partial", stream(embodiment, 3.0, action_values=wavy(embodiment)),
                     marks=("reach",))
    refused = s.freeze("qc", tmp_path / "stats")
    assert not refused.success and "robot lagged" not in refused.message
    forced = s.freeze("qc", tmp_path / "stats", force=True)
    assert forced.success and "(forced despite lagged actions)" not in forced.message
    despite = NormStats.load(forced.stats_file).provenance["calibration"]["forced_despite"]
    assert despite == [refused.message] and despite[0].startswith("checklist fan_paper_piper_x is incomplete")


# -- live, through the session (what the calibrate node's diagnostics show) ---------------------------------
@pytest.mark.parametrize("robot_rate, lags", [(1.0, False), (0.4, True)])
def test_the_recording_report_warns_while_the_robot_lags(tmp_path, checklist, embodiment, robot_rate, lags):
    s = CalibrationSession("live", tmp_path / "bags", checklist, str(CHECKLIST_FILE), embodiment, warn=print)
    s.opened(s.next_trajectory(now_ns=T0_NS))
    for _received, kind, arm, stamp, values in stream(embodiment, 3.0, robot_rate=robot_rate):
        if kind == "state":
            s.add_state(arm, np.zeros(7), stamp / 1e9)
        else:
            s.add_action(values, stamp / 1e9)
    ok, message, values = s.recording_report(now_ns=T0_NS + 3 * 10**9, state_age_s=0.01)
    assert ok is not lags
    assert message.startswith("recording trajectory 0")
    assert ("the robot lags behind the commands" in message) is lags
    assert values["quality actions"] == "90" and (int(values["quality lagged_actions"]) > 0) is lags
    assert float(values["quality lowest_progress"]) == pytest.approx(robot_rate, abs=0.02)
    final, _ = s.close(now_ns=T0_NS + 3 * 10**9)
    assert final["recording_quality"]["actions"] == 90 and (final["recording_quality"]["lagged_actions"] > 0) is lags


def test_a_stalled_state_stream_is_judged_even_when_the_actions_carry_no_stamps(embodiment):
    """Unstamped commands leave the progress unjudged, not the stall: that needs only the states' own stamps."""
    report = feed(embodiment, stream(embodiment, stall=(5.3, 5.8), zero_action_stamps=True)).report()
    assert report.unjudged == "the actions' stamps do not advance (zero or out of order)"
    assert report.lagged >= 14, report.summary()


def test_a_bag_of_driver_commands_only_is_not_judged_and_says_why(embodiment, tmp_path):
    """Actions derived afterwards from joint commands have no stream of their own: unjudged, with the reason."""
    store = fan_typestore()
    T = store.types
    path = tmp_path / "commands_only.mcap"
    with BagWriter(path, metadata={"kind": "calibration"}, fsync=False) as w:
        for k in range(20):
            stamp = T["builtin_interfaces/msg/Time"](sec=1, nanosec=k * 10**7)
            for arm in embodiment.arms:
                for topic in (f"/{arm}/joint_states_single", f"/{arm}/joint_ctrl_single"):
                    w.write(topic, T["sensor_msgs/msg/JointState"](
                        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=""), name=list(embodiment.arm_joint_names),
                        position=np.full(7, 0.01 * k), velocity=np.zeros(0), effort=np.zeros(0)), 10**9 + k * 10**7)
    from fan_ros.bagio.samples import choose_topics

    assert choose_topics(path, embodiment).derived
    report = bag_quality(path, embodiment)
    assert report.unjudged == "no HybridAction actions (derived from joint commands)" and report.actions == 0
    assert session_problems({"commands_only.mcap": report}) == []


def test_each_trajectory_says_how_the_driver_names_the_joints(tmp_path, checklist, embodiment):
    """What the readers map the recorded JointStates through (bagio.samples: metadata driver_joint_names)."""
    s = CalibrationSession("names", tmp_path / "bags", checklist, str(CHECKLIST_FILE), embodiment, warn=print)
    assert s.next_trajectory(0).metadata["driver_joint_names"] == list(embodiment.arm_joint_names)
    s.driver_joint_names = ("joint0", "joint1", "joint2", "joint3", "joint4", "joint5", "joint6")  # the no-aloha driver
    assert s.next_trajectory(0).metadata["driver_joint_names"][0] == "joint0"
