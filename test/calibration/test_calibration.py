"""The calibration checklist, live coverage and the scripted routine (fan_ros.calibration)."""

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.config import load_embodiment, read_yaml
from fan_ros.calibration.checklist import Checklist
from fan_ros.calibration.coverage import LiveCoverage
from fan_ros.calibration.routine import RoutinePoses, calibration_routine, rest_pose, routine_coverage
from fan_ros.core.errors import CalibrationError, DimensionError, NonFiniteError

CHECKLIST_FILE = ROOT / "config" / "calibration" / "checklist.yaml"
HOME = rest_pose(load_embodiment())
PAPER_PRIMITIVES = {"reach", "grasp", "push", "pick", "place", "rotate"}


@pytest.fixture(scope="module")
def checklist():
    return Checklist.from_mapping(read_yaml(CHECKLIST_FILE), str(CHECKLIST_FILE))


@pytest.fixture(scope="module")
def routine(embodiment):
    return calibration_routine(embodiment)


# -- checklist ------------------------------------------------------------------------------------------------
def test_config_checklist_is_the_papers(checklist):
    primitives = {i.id for i in checklist.items if i.kind == "primitive"}
    assert primitives == PAPER_PRIMITIVES
    groups = {i.group for i in checklist.items if i.kind == "range"}
    assert groups == {"workspace", "heights", "directions", "wrist", "gripper", "coordination"}
    assert checklist.trajectories == 8
    assert {"single_arm", "bimanual_symmetric", "gripper_open_close"} <= set(checklist.required_ids)
    assert set(checklist.ids) - set(checklist.required_ids)  # some items are optional


def test_checklist_rejects_malformed_definitions():
    good = {"id": "reach", "kind": "primitive", "description": "reach", "required": True}
    cases = [
        ([], "non-empty list"),
        ([{**good, "kind": "gesture"}], "kind 'gesture'"),
        ([good, good], "duplicate id 'reach'"),
        ([{**good, "required": "yes"}], "'required' must be true or false"),
        ([{k: v for k, v in good.items() if k != "description"}], "'description' is missing"),
        ([{**good, "id": "Reach Out"}], "lower_snake_case"),
        ([{**good, "colour": "red"}], "unknown key"),
    ]
    for items, reason in cases:
        with pytest.raises(CalibrationError, match=reason) as info:
            Checklist.from_mapping({"items": items}, "my.yaml")
        assert "my.yaml" in str(info.value)


def test_progress_covered_and_missing(checklist):
    progress = checklist.progress()
    assert progress.covered == () and progress.missing_required == checklist.required_ids and not progress.complete
    assert progress.mark("grasp", trajectory=0, time_s=1.5) is True
    assert progress.mark("reach", trajectory=1, time_s=0.2) is True
    assert progress.mark("grasp", trajectory=2, time_s=3.0) is False  # covered before
    assert progress.covered == ("reach", "grasp")  # checklist order, not marking order
    assert "grasp" not in progress.missing_required and "push" in progress.missing_required
    assert [m.trajectory for m in progress.marks("grasp")] == [0, 2]
    with pytest.raises(CalibrationError, match="'wave' is not an item .*reach, grasp"):
        progress.mark("wave")
    for item in checklist.required_ids:
        progress.mark(item)
    assert progress.complete and progress.missing_optional  # optional items do not block
    summary = progress.summary()
    assert summary["complete"] and summary["required_covered"] == summary["required"] == len(checklist.required_ids)
    assert summary["marks"]["grasp"][0] == {"trajectory": 0, "time_s": 1.5}


# -- live coverage --------------------------------------------------------------------------------------------
def test_live_coverage_intervals_and_range_share(embodiment):
    cov = LiveCoverage(embodiment)
    assert np.all(np.isnan(cov.state_interval[0])) and np.all(cov.range_share == 0)
    lower, upper = embodiment.lower_limits, embodiment.upper_limits
    mid = (lower + upper) / 2
    quarter = (upper - lower) / 4
    cov.add_states(mid)
    cov.add_states(np.stack([mid - quarter, mid + quarter / 2]))
    np.testing.assert_allclose(cov.range_share, 0.375)
    cov.add_states(upper + 1.0)  # beyond the limits: the share is of [lower, upper] only
    np.testing.assert_allclose(cov.range_share, 0.75)
    cov.add_actions(np.zeros(14))
    cov.add_actions(np.full(14, 0.02))
    lo, hi = cov.action_interval
    assert np.all(lo == 0.0) and np.all(hi == 0.02)
    assert cov.state_count == 4 and cov.action_count == 2
    summary = cov.summary()["dims"]["right_joint1"]
    assert summary["range_share"] == pytest.approx(0.75) and summary["action_interval"] == [0.0, 0.02]
    with pytest.raises(DimensionError):
        cov.add_states(np.zeros(13))
    with pytest.raises(NonFiniteError, match="left_joint1"):
        cov.add_actions(np.r_[np.nan, np.zeros(13)])


# -- the scripted routine -------------------------------------------------------------------------------------
def test_eight_trajectories_cover_every_checklist_item(routine, checklist):
    assert len(routine) == 8 == checklist.trajectories
    progress = routine_coverage(routine, checklist)
    assert progress.covered == checklist.ids  # every item, optional ones too
    for traj in routine:
        assert set(traj.items) <= set(checklist.ids)
        assert len({i for i in traj.items if i in PAPER_PRIMITIVES}) >= 3, f"{traj.name} combines too few primitives"
        for tag in traj.tags:
            assert 0.0 <= tag.start_s <= tag.end_s <= traj.duration_s + 1e-9
    coordination = [t.coordination for t in routine]
    assert coordination.count("single_arm") == 4 and coordination.count("bimanual") == 4


def test_targets_stay_inside_the_joint_limits_with_a_margin(routine, embodiment):
    grip = embodiment.gripper_mask
    lower, upper = embodiment.lower_limits, embodiment.upper_limits
    for traj in routine:
        q = traj.positions
        assert q.shape[1] == 14 and np.all(np.isfinite(q))
        assert np.all(q[:, ~grip] >= lower[~grip] + 0.1 - 1e-12) and np.all(q[:, ~grip] <= upper[~grip] - 0.1 + 1e-12)
        assert np.all(q[:, grip] >= lower[grip]) and np.all(q[:, grip] <= upper[grip])
        # smooth: no 30 Hz step larger than the policy's per-step limit
        assert np.abs(np.diff(q, axis=0)).max() < embodiment.max_joint_delta_per_step
        assert traj.rate_hz == embodiment.action_rate_hz
        # each starts and ends at rest, grippers closed
        rest = np.r_[HOME, 0.0, HOME, 0.0]
        np.testing.assert_allclose(q[0], rest)
        np.testing.assert_allclose(q[-1], rest)
    # both grippers go through their full stroke somewhere, the left one in bimanual trajectories only
    all_q = np.concatenate([t.positions for t in routine])
    assert all_q[:, 13].max() == upper[13] and all_q[:, 6].max() == upper[6]


def test_single_arm_trajectories_keep_the_left_arm_still(routine, embodiment):
    left = embodiment.arm_slice("left")
    for traj in routine:
        moved = np.ptp(traj.positions[:, left], axis=0).max()
        if traj.single_arm:
            assert moved == 0.0 and np.all(traj.positions[:, left][:, :6] == HOME) and np.all(traj.positions[:, 6] == 0.0)
        else:
            assert moved > 0.5


def test_the_ranges_the_checklist_promises_are_visited(routine, embodiment):
    """Workspace regions, wrist motions and heights as joint excursions (PiPER-X kinematics in the comments)."""
    q = np.concatenate([t.positions for t in routine])
    right = q[:, embodiment.arm_slice("right")]
    assert right[:, 0].min() < -0.8 and right[:, 0].max() > 0.8  # region_right / region_left (base yaw)
    assert right[:, 3].min() < -1.2 and right[:, 3].max() > 1.2  # forearm roll
    assert right[:, 4].min() < -1.1 and right[:, 4].max() > 1.2  # wrist pitch
    assert right[:, 5].min() < -1.5 and right[:, 5].max() > 1.5  # wrist roll
    assert right[:, 1].max() > 2.0 and right[:, 1].min() < 0.6  # far/low versus near/high shoulder
    assert right[:, 2].max() > -0.6 and right[:, 2].min() < -1.4  # near/low versus far elbow


def test_routine_is_deterministic_and_seeded(embodiment, routine):
    again = calibration_routine(embodiment)
    for a, b in zip(routine, again):
        assert np.array_equal(a.positions, b.positions) and a.tags == b.tags
    other = calibration_routine(embodiment, seed=1)
    assert not np.array_equal(other[0].positions[:50], routine[0].positions[:50])
    assert [t.items for t in other] == [t.items for t in routine]  # a seed varies poses, not the checklist


def test_duration_scale_shortens_every_trajectory(embodiment, routine):
    quick = calibration_routine(embodiment, duration_scale=0.1)
    for slow, fast in zip(routine, quick):
        assert fast.duration_s < 0.2 * slow.duration_s
        assert fast.items == slow.items
        np.testing.assert_allclose(fast.positions[-1], slow.positions[-1])
    assert 60 < sum(t.duration_s for t in routine) < 300  # a few minutes of calibration, as teleoperated
    with pytest.raises(CalibrationError, match="duration_scale"):
        calibration_routine(embodiment, duration_scale=0.0)


#: How far the routine computed here may lie from the one recorded (rad, m). Its numbers come out of numpy's
#: elementwise math (the min-jerk powers), whose last bits differ between CPUs (AVX-512 or not): measured at most
#: 1.1e-14 between the recording (an AVX-512 machine) and an AVX2 AMD EPYC. 1e-9 is 5 orders of magnitude above
#: that and far below any change of the routine (its YAML numbers are given to 0.01 rad, the seed's jitter is
#: +-0.05 rad, one 30 Hz step of a move ~1e-2 rad).
ROUTINE_TOLERANCE = 1e-9


def recorded_routine(embodiment):
    """The routine's positions as tools/make_sample_bags.py recorded them in bags/calibration/sample/ (where the
    study's calibration was recorded): per trajectory, row k is the joint state the bag stamps k action periods
    after its start (both arms). The bag holds states up to the last action's time, so the final row, the rest
    pose, is not in it: it is the last move's end, q0 + (q1 - q0) x 1 (IEEE basic arithmetic, the same on every
    CPU), taken from the routine computed here."""
    from fan_ros.bagio.reader import bag_info, decode, read_messages

    routine = calibration_routine(embodiment, 0)
    out = []
    for trajectory in routine:
        path = ROOT / "bags" / "calibration" / "sample" / f"trajectory_{trajectory.index:02d}.mcap"
        assert bag_info(path).metadata["fan_ros"]["name"] == trajectory.name
        start, period = None, int(1e9 / trajectory.rate_hz)
        states: dict[int, dict[str, np.ndarray]] = {}
        for message in read_messages(path, [f"{arm}/joint_states_single" for arm in embodiment.arms]):
            start = message.log_time_ns if start is None else start
            states.setdefault(message.log_time_ns, {})[message.topic.split("/")[0]] = np.asarray(decode(message).position)
        rows = {}
        for stamp, arms in states.items():
            row = np.concatenate([arms[arm] for arm in embodiment.arms])
            k = round((stamp - start) / period)
            assert k not in rows or np.array_equal(rows[k], row)
            rows[k] = row
        assert sorted(rows) == list(range(len(rows)))
        out.append(np.array([rows[k] for k in range(len(rows))] + [trajectory.positions[-1]]))
    return out


def test_the_routine_poses_are_data_and_give_the_routine_the_study_recorded(embodiment):
    """The PiPER-X numbers come from config/calibration/piper_x_bimanual_routine.yaml; seed 0 gives the very
    trajectories the study recorded as its calibration set (calibration-s0-7860e914: the hash of those positions,
    as recorded in bags/calibration/sample), within ROUTINE_TOLERANCE, with the same lengths."""
    import hashlib

    poses = RoutinePoses.of(embodiment)
    assert poses.home.tolist() == [0.0, 1.2, -1.2, 0.0, 0.3, 0.0] and poses.reach["low"] == (1.71, -0.94)
    recorded = recorded_routine(embodiment)
    # the committed numbers are the study's routine: their hash is the one that named its recording (a hash of
    # committed numbers, recomputed from the same numbers, is the same on any CPU)
    assert hashlib.sha256(b"".join(r.tobytes() for r in recorded)).hexdigest()[:8] == "7860e914"
    routine = calibration_routine(embodiment, 0)
    assert [len(t.positions) for t in routine] == [len(r) for r in recorded]
    for trajectory, positions in zip(routine, recorded):
        gap = np.abs(trajectory.positions - positions).max()
        assert gap <= ROUTINE_TOLERANCE, f"{trajectory.name}: {gap:.3g} from the recorded routine"


@pytest.mark.parametrize("edit, reason", [
    (lambda d: d.pop("home"), "'home' must be a list of 6"),
    (lambda d: d.update(home=[0.0] * 5), "'home' must be a list of 6 finite"),
    (lambda d: d.update(home=[0.0, 1.2, float("nan"), 0.0, 0.3, 0.0]), "'home' must be a list of 6 finite"),
    (lambda d: d["reach"].pop("mid"), "'reach' must name exactly"),
    (lambda d: d["reach"].update(low=[1.0]), r"'reach.low' must be 2 finite"),
    (lambda d: d["yaw"].update(left="west"), r"'yaw.left' must be 1 finite"),
    (lambda d: d.update(joint_speed=0), "'joint_speed' must be a positive number"),
    (lambda d: d.update(gripper_speed=True), "'gripper_speed' must be a positive number"),
])
def test_malformed_routine_poses_are_refused_naming_the_key(edit, reason):
    import copy

    from fan_ros.config import config_dir

    data = copy.deepcopy(read_yaml(config_dir() / "calibration" / "piper_x_bimanual_routine.yaml"))
    edit(data)
    with pytest.raises(CalibrationError, match=reason):
        RoutinePoses.from_mapping(data, "poses.yaml", 6)


def test_a_checklist_without_a_name_is_named_by_its_file_and_a_blank_description_is_refused():
    items = [{"id": "reach", "kind": "primitive", "description": "reach out", "required": True}]
    assert Checklist.from_mapping({"items": items}, "my.yaml").name == "my.yaml"
    assert Checklist.from_mapping({"items": items, "name": "lab"}, "my.yaml").name == "lab"
    with pytest.raises(CalibrationError, match=r"^my.yaml: items\[0\] \('reach'\): 'description' must be a non-empty string$"):
        Checklist.from_mapping({"items": [dict(items[0], description="  ")]}, "my.yaml")


def test_live_coverage_names_a_wrong_state_and_summarises_both_intervals(embodiment):
    cov = LiveCoverage(embodiment)
    with pytest.raises(DimensionError, match=r"^coverage state: expected shape \(\.\.\., 14\), got \(13,\)$"):
        cov.add_states(np.zeros(13))
    with pytest.raises(DimensionError, match="^coverage action: "):
        cov.add_actions(np.zeros(13))
    cov.add_states(np.zeros(14))
    dims = cov.summary()["dims"]["left_joint2"]
    assert set(dims) >= {"range_share", "state_interval", "action_interval", "limits"}
    assert dims["state_interval"] == [0.0, 0.0] and dims["action_interval"] is None


#: What each trajectory of the scripted routine covers, in the order its moves mark them (calibrate's marks; the
#: operator's checklist). A move that no longer marks its items would leave its trajectory's list shorter.
ROUTINE_ITEMS = {
    "pick_place_center": ("reach", "region_center", "direction_vertical", "height_low", "grasp", "gripper_open_close",
                          "pick", "height_high", "region_far", "place", "single_arm"),
    "sweep_push": ("reach", "region_right", "height_low", "grasp", "push", "direction_lateral", "region_left",
                   "region_near", "direction_forward_back", "region_far", "single_arm"),
    "wrist_workout": ("reach", "forearm_roll", "wrist_pitch", "wrist_roll", "gripper_partial", "grasp", "rotate",
                      "single_arm"),
    "mirror_lift": ("reach", "height_low", "grasp", "pick", "direction_vertical", "height_high", "place", "push",
                    "direction_forward_back", "bimanual_symmetric"),
    "hold_and_work": ("grasp", "reach", "region_center", "rotate", "wrist_roll", "push", "direction_forward_back",
                      "bimanual_asymmetric"),
    "handover": ("reach", "region_right", "grasp", "gripper_open_close", "pick", "direction_lateral", "height_high",
                 "bimanual_handover", "rotate", "region_left", "place"),
    "reach_envelope": ("reach", "region_far", "height_high", "direction_vertical", "height_low", "direction_forward_back",
                       "region_near", "grasp", "pick", "direction_lateral", "place", "gripper_partial", "single_arm"),
    "mirror_wrists": ("reach", "forearm_roll", "wrist_pitch", "grasp", "gripper_open_close", "rotate", "wrist_roll",
                      "direction_lateral", "region_left", "region_right", "bimanual_symmetric"),
}


def test_each_trajectory_of_the_routine_marks_its_items(routine):
    assert {t.name: t.items for t in routine} == ROUTINE_ITEMS


def test_amplification_leaves_out_a_dimension_degenerate_in_either_statistics():
    import dataclasses

    from fan_ros.calibration.coverage import amplification
    from fan_ros.core.normalizer import DEGENERATE_WIDTH
    from fan_ros.core.stats_file import NormStats

    base = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json")

    def with_widths(widths):
        q01 = np.zeros(14)
        action = dataclasses.replace(base.action, q01=q01, q99=q01 + np.asarray(widths, dtype=np.float64),
                                     min=q01 - 1.0, max=q01 + 1.0)
        return NormStats(action, base.state, base.protocol, dict(base.provenance), base.eps)

    widths = np.full(14, 0.5)
    mine, reference = widths.copy(), widths.copy()
    mine[0] = 0.0  # degenerate here only
    reference[1] = 0.0  # degenerate in the reference only
    mine[2] = reference[3] = DEGENERATE_WIDTH  # exactly at the limit: not degenerate
    a = amplification(with_widths(mine), with_widths(reference))
    names = base.action.names
    assert a.degenerate == (names[0], names[1])
    assert np.isnan(a.ratio[:2]).all() and a.ratio[2] == pytest.approx(0.5 / DEGENERATE_WIDTH)
    assert a.ratio[3] == pytest.approx(DEGENERATE_WIDTH / 0.5) and np.all(a.ratio[4:] == 1.0)
