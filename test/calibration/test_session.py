"""CalibrationSession (fan_ros.calibration.session) without a process: numbering and restore from a session
folder of real bags, marks, closing a trajectory, and freezing q(C) with its provenance."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.bagio.dataset import compute_bag_stats
from fan_ros.calibration.checklist import Checklist
from fan_ros.calibration.errors import SessionError
from fan_ros.calibration.session import CalibrationSession
from fan_ros.config import read_yaml
from fan_ros.core.stats_file import NormStats

CHECKLIST_FILE = ROOT / "config" / "calibration" / "checklist.yaml"
SAMPLE = ROOT / "bags" / "calibration" / "sample"


@pytest.fixture(scope="module")
def checklist():
    return Checklist.from_mapping(read_yaml(CHECKLIST_FILE), str(CHECKLIST_FILE))


def session(tmp_path, checklist, embodiment, name="s1", warnings=None):
    return CalibrationSession(name, tmp_path / "bags", checklist, str(CHECKLIST_FILE), embodiment,
                              warn=(warnings.append if warnings is not None else print))


def test_a_new_session_starts_at_trajectory_zero_and_refuses_folder_names(tmp_path, checklist, embodiment):
    s = session(tmp_path, checklist, embodiment)
    assert s.next_index == 0 and s.recorded == [] and s.coverage.action_count == 0
    for bad in ("../escape", ".hidden", "a/b", ""):
        with pytest.raises(SessionError, match="must be a plain name"):
            session(tmp_path, checklist, embodiment, name=bad)


def test_a_session_restarted_after_a_crash_continues_numbering_and_coverage(tmp_path, checklist, embodiment):
    folder = tmp_path / "bags" / "s1"
    folder.mkdir(parents=True)
    for index in (0, 3):
        shutil.copy(SAMPLE / f"trajectory_0{index}.mcap", folder / f"trajectory_0{index}.mcap")
    truncated = folder / "trajectory_04.mcap"
    truncated.write_bytes((SAMPLE / "trajectory_04.mcap").read_bytes()[:4000])  # what a kill -9 leaves
    warnings: list[str] = []
    s = session(tmp_path, checklist, embodiment, warnings=warnings)
    assert s.next_index == 5  # after the highest number, the truncated one included
    assert s.recorded == [str(folder / "trajectory_00.mcap"), str(folder / "trajectory_03.mcap")]
    assert len(warnings) == 1 and "trajectory_04.mcap is truncated" in warnings[0] and "fan_ros bag recover" in warnings[0]
    expected = compute_bag_stats([folder / "trajectory_00.mcap", folder / "trajectory_03.mcap"], embodiment, protocol="FAN")
    assert s.coverage.action_count == expected.action.count and s.coverage.state_count == expected.state.count


def test_a_trajectory_opens_records_marks_and_closes(tmp_path, checklist, embodiment):
    s = session(tmp_path, checklist, embodiment)
    traj = s.next_trajectory(now_ns=10**9)
    assert traj.path == tmp_path / "bags" / "s1" / "trajectory_00.mcap" and traj.metadata["trajectory"] == 0
    assert s.next_index == 0  # nothing is used until the trajectory is opened
    assert not s.mark("reach", 10**9).success  # no trajectory open yet
    s.opened(traj)
    with pytest.raises(SessionError, match="trajectory 0 is open"):
        s.next_trajectory(now_ns=2 * 10**9)
    unknown = s.mark("wave", 2 * 10**9)
    assert not unknown.success and "'wave' is not an item" in unknown.message
    first, again = s.mark("reach", 2 * 10**9), s.mark(" reach ", 3 * 10**9)
    assert first.success and first.message.startswith("reach: covered;")
    assert again.message.startswith("reach: covered again (first in trajectory 0)")
    q = np.zeros(7)
    s.add_state("right", q)  # the left arm was not heard from yet: no 14-D state
    assert s.coverage.state_count == 0
    s.add_state("left", q + 0.1)
    s.add_state("right", q)
    s.add_action(np.zeros(embodiment.dim))
    assert s.coverage.state_count == 1 and s.coverage.action_count == 1
    final, summary = s.close(now_ns=4 * 10**9)
    assert final["complete"] is True and final["checklist"] == ["reach"] and final["duration_s"] == 3.0
    assert final["actions"] == 1 and final["states"] == 3
    assert summary.startswith("trajectory 0: 3.0 s, 1 actions, 3 joint states, items reach ->")
    assert s.open is None and s.next_index == 1 and s.recorded == [str(traj.path)]
    with pytest.raises(SessionError, match="no trajectory is open"):
        s.close(now_ns=5 * 10**9)


def test_freeze_refuses_until_the_checklist_is_complete_then_writes_q_c_with_provenance(tmp_path, checklist, embodiment):
    folder = tmp_path / "bags" / "s1"
    shutil.copytree(SAMPLE, folder)
    s = session(tmp_path, checklist, embodiment)
    stats_dir = tmp_path / "stats"
    stats_dir.mkdir()
    refused = s.freeze("qc", stats_dir)
    assert not refused.success and "is incomplete: missing required item(s)" in refused.message
    assert not s.freeze("../qc", stats_dir, force=True).success
    done = s.freeze("qc.json", stats_dir, force=True)
    assert done.success and done.stats_file == str(stats_dir / "qc.json") and "(forced; missing" in done.message
    frozen = NormStats.load(done.stats_file)
    assert frozen.fingerprint == done.fingerprint == compute_bag_stats([folder], embodiment, protocol="FAN").fingerprint
    calibration = frozen.provenance["calibration"]
    assert calibration["session"] == "s1" and calibration["forced"] is True
    assert calibration["coverage"]["action_samples"] == frozen.action.count
    again = s.freeze("qc", stats_dir, force=True)
    assert not again.success and "exists already" in again.message
    assert json.loads((stats_dir / "qc.json").read_text())["fingerprint"] == frozen.fingerprint  # untouched


def test_freezing_an_empty_session_says_there_is_nothing(tmp_path, checklist, embodiment):
    s = session(tmp_path, checklist, embodiment)
    outcome = s.freeze("qc", tmp_path, force=True)
    assert not outcome.success and "nothing to freeze" in outcome.message


def test_reports_name_missing_items_and_coverage(tmp_path, checklist, embodiment):
    s = session(tmp_path, checklist, embodiment)
    complete, message, values = s.checklist_report()
    assert not complete and message.startswith(f"0/{len(checklist.required_ids)} required items covered; missing")
    assert values["item reach"] == "missing (required)"
    message, values = s.coverage_report()
    assert message == "joint range covered: mean 0%, min 0%" and values["right_joint1 state"] == "none"


def test_the_recording_report_says_idle_recording_or_silent(tmp_path, checklist, embodiment):
    s = session(tmp_path, checklist, embodiment)
    ok, message, values = s.recording_report(now_ns=10**9, state_age_s=5.0)
    assert ok and message.startswith("idle; 0 trajectories recorded") and values == {"trajectories": "0", "aborted": "0"}
    s.opened(s.next_trajectory(now_ns=10**9))
    s.add_action(np.zeros(embodiment.dim))
    ok, message, values = s.recording_report(now_ns=3 * 10**9, state_age_s=0.2)
    assert ok and message == "recording trajectory 0"
    assert values["elapsed_s"] == "2.0" and values["actions"] == "1" and values["path"].endswith("trajectory_00.mcap")
    ok, message, _ = s.recording_report(now_ns=3 * 10**9, state_age_s=1.5)  # the joint states stopped
    assert not ok and message == "recording trajectory 0 (no joint states for over 1 s)"


def test_an_aborted_trajectory_is_not_recorded_and_the_report_says_why(tmp_path, checklist, embodiment):
    s = session(tmp_path, checklist, embodiment)
    s.opened(s.next_trajectory(now_ns=10**9))
    s.add_action(np.zeros(embodiment.dim))
    line = s.abort("recording to x.mcap stopped: No space left on device")
    assert s.open is None and s.recorded == [] and s.next_index == 1
    assert line.startswith("trajectory 0 aborted after 1 actions: recording to x.mcap stopped: No space left on device")
    assert "fan_ros bag recover" in line and str(s.folder) in line
    ok, message, values = s.recording_report(now_ns=2 * 10**9, state_age_s=0.0)
    assert not ok and message == "idle; the last aborted trajectory: recording to x.mcap stopped: No space left on device"
    assert values["aborted"] == "1" and values["aborted_path"].endswith("trajectory_00.mcap")
    with pytest.raises(Exception, match="no trajectory is open"):
        s.abort("again")


@pytest.mark.parametrize("name", ["../qc", "a/b", "", " ", "qc json", ".json"])
def test_stats_names_that_are_not_plain_file_names_are_refused_with_the_name(name):
    from fan_ros.calibration.session import stats_name_problem
    problem = stats_name_problem(name)
    assert problem is not None and repr(name) in problem and "plain file name" in problem


@pytest.mark.parametrize("name", ["qc", "qc.json", " my_cal-2.v1 "])
def test_plain_stats_names_pass(name):
    from fan_ros.calibration.session import stats_name_problem
    assert stats_name_problem(name) is None


def _mark_all(s, items, now_ns=10**9):
    traj = s.next_trajectory(now_ns=now_ns)
    s.opened(traj)
    for item in items:
        assert s.mark(item, now_ns + 10**8).success
    s.close(now_ns=now_ns + 2 * 10**9)


def test_a_set_missing_only_range_items_is_refused_and_a_complete_one_is_not_forced(tmp_path, checklist, embodiment):
    """Every required item counts, the range items as much as the primitives; `forced` in the provenance says
    items were missing (or actions lagged), not that force=true was passed."""
    shutil.copytree(SAMPLE, tmp_path / "bags" / "s1")
    s = session(tmp_path, checklist, embodiment)
    stats_dir = tmp_path / "stats"
    stats_dir.mkdir()
    primitives = [i.id for i in checklist.items if i.kind == "primitive"]
    ranges = [i.id for i in checklist.items if i.kind == "range" and i.required]
    assert primitives and ranges
    _mark_all(s, primitives)
    refused = s.freeze("qc", stats_dir)
    assert not refused.success and f"missing required item(s) {', '.join(ranges)};" in refused.message
    assert not (stats_dir / "qc.json").exists()
    _mark_all(s, ranges, now_ns=5 * 10**9)
    done = s.freeze("qc", stats_dir)
    assert done.success and "(forced" not in done.message, done.message
    forced = s.freeze("qc2", stats_dir, force=True)  # force=true with nothing missing: nothing was forced
    assert forced.success and "(forced" not in forced.message
    for outcome in (done, forced):
        calibration = NormStats.load(outcome.stats_file).provenance["calibration"]
        assert calibration["forced"] is False and "forced_despite" not in calibration
        assert calibration["checklist"]["complete"] is True and calibration["checklist"]["missing_required"] == []


def test_the_coverage_message_is_over_the_joints_not_the_grippers(tmp_path, checklist, embodiment):
    s = session(tmp_path, checklist, embodiment)
    lower, upper = embodiment.lower_limits, embodiment.upper_limits
    half = lower + (upper - lower) / 2
    gripper = np.asarray(embodiment.gripper_mask, dtype=bool)
    still = np.where(gripper, lower, half)  # the joints swept over half their range, the grippers never moved
    s.coverage.add_states(np.stack([np.where(gripper, lower, lower), still]))
    message, values = s.coverage_report()
    assert message == "joint range covered: mean 50%, min 50%"
    assert values["right_gripper range_share"] == "0.000" and values["right_joint1 range_share"] == "0.500"


def test_a_frozen_set_says_which_tool_froze_it_and_the_reports_name_the_recording(tmp_path, checklist, embodiment):
    shutil.copytree(SAMPLE, tmp_path / "bags" / "s1")
    s = session(tmp_path, checklist, embodiment)
    stats_dir = tmp_path / "stats"
    stats_dir.mkdir()
    done = s.freeze("qc", stats_dir, force=True)
    provenance = NormStats.load(done.stats_file).provenance
    assert provenance["tool"] == "fan_ros calibrate (calibrate/freeze)"
    quality = provenance["calibration"]["recording_quality"]
    assert sorted(quality) == sorted(p.name for p in (tmp_path / "bags" / "s1").glob("*.mcap"))
    assert {"actions", "lagged_actions", "lagged_share", "state_rate_hz", "max_state_gap_s"} <= set(
        next(iter(quality.values())))
    traj = s.next_trajectory(now_ns=10**9)
    assert traj.metadata["started"].endswith("+00:00")  # UTC, with its offset
    s.opened(traj)
    ok, message, values = s.recording_report(2 * 10**9, 0.1)
    assert ok and message == f"recording trajectory {traj.index}" and values["quality"] == s.quality.report().line()
    final, _ = s.close(now_ns=3 * 10**9)
    assert final["stopped"].endswith("+00:00")


def test_an_empty_session_folder_starts_at_trajectory_zero_and_freezing_it_fails(tmp_path, checklist, embodiment):
    (tmp_path / "bags" / "s1").mkdir(parents=True)
    s = session(tmp_path, checklist, embodiment)
    assert s.next_index == 0
    outcome = s.freeze("qc", tmp_path, force=True)
    assert outcome.success is False and outcome.message == f"no calibration trajectories in {s.folder}: nothing to freeze"
