import numpy as np
import pytest

from fan_ros.config import load_embodiment
from fan_ros.core import DimensionError, Embodiment, EmbodimentError, MissingKeyError


def test_piper_x_layout_matches_design():
    e = load_embodiment()
    assert e.dim == 14
    assert e.names[:7] == ("left_joint1", "left_joint2", "left_joint3", "left_joint4", "left_joint5", "left_joint6", "left_gripper")
    assert e.names[7] == "right_joint1" and e.names[-1] == "right_gripper"
    assert list(np.flatnonzero(e.gripper_mask)) == [6, 13]
    assert list(np.flatnonzero(e.single_arm_mask)) == list(range(7, 14))
    # SDK limits of the PiPER-X (shared/reference/piper_x_facts.md)
    assert e.joint_limits["joint4"] == (-1.553343, 1.553343)
    assert e.joint_limits["gripper"] == (0.0, 0.07)
    assert e.lower_limits[9] == -2.967 and e.upper_limits[8] == 3.14


def test_hybrid_action_round_trip_and_single_arm_clamp():
    e = load_embodiment()
    rng = np.random.default_rng(0)
    measured = rng.uniform(e.lower_limits, e.upper_limits)
    command = rng.uniform(e.lower_limits, e.upper_limits)
    action = e.hybrid_action(command, measured)
    np.testing.assert_allclose(action[0], command[0] - measured[0])
    assert action[6] == command[6] and action[13] == command[13]  # grippers absolute
    np.testing.assert_allclose(e.joint_targets(action, measured), command)
    clamped = e.clamp_single_arm(action)
    assert np.all(clamped[:7] == 0) and np.all(clamped[7:] == action[7:])
    with pytest.raises(DimensionError, match=r"\(\.\.\., 14\)"):
        e.hybrid_action(command[:13], measured)


def test_check_names_explains_the_difference():
    e = load_embodiment()
    e.check_names(e.names, "ok")
    with pytest.raises(DimensionError, match="another order"):
        e.check_names(tuple(reversed(e.names)), "bag")
    with pytest.raises(DimensionError, match="missing \\['right_gripper'\\]"):
        e.check_names(e.names[:-1], "bag")
    with pytest.raises(MissingKeyError):
        e.index("middle_joint")


def test_malformed_embodiment_is_refused():
    good = {
        "name": "x", "arms": ["left", "right"], "arm_joint_names": ["j1", "gripper"], "gripper_joint": "gripper",
        "joint_limits": {"j1": [-1, 1], "gripper": [0, 0.07]}, "max_joint_delta_per_step": 0.1,
        "single_arm_active": "right", "action_rate_hz": 30,
    }
    assert Embodiment.from_mapping(good).dim == 4
    with pytest.raises(MissingKeyError, match="'arms' is missing"):
        Embodiment.from_mapping({k: v for k, v in good.items() if k != "arms"}, "e.yaml")
    with pytest.raises(EmbodimentError, match="lower < upper"):
        Embodiment.from_mapping({**good, "joint_limits": {"j1": [1, -1], "gripper": [0, 0.07]}})
    with pytest.raises(EmbodimentError, match="single_arm_active"):
        Embodiment.from_mapping({**good, "single_arm_active": "middle"})


def test_within_limits_clamps_both_ends_per_dimension_and_keeps_what_is_inside():
    e = load_embodiment()
    inside = (e.lower_limits + e.upper_limits) / 2
    low, high = e.lower_limits - 0.5, e.upper_limits + 0.5
    assert np.array_equal(e.within_limits(inside), inside)
    assert np.array_equal(e.within_limits(low), e.lower_limits)  # below the lower limits: up to them
    assert np.array_equal(e.within_limits(high), e.upper_limits)
    mixed = np.where(np.arange(e.dim) % 2 == 0, low, high)
    assert np.array_equal(e.within_limits(mixed), np.where(np.arange(e.dim) % 2 == 0, e.lower_limits, e.upper_limits))
    batch = e.within_limits(np.stack([low, inside, high]))
    assert np.array_equal(batch, np.stack([e.lower_limits, inside, e.upper_limits]))


# -- behaviour the mutation run (make mutants) found untested ---------------------------------------------------


def test_by_name_reorders_the_last_axis_by_name_and_names_what_is_wrong():
    from fan_ros.core.embodiment import by_name

    names, order = ["b", "c", "a"], ["a", "b", "c"]
    row = by_name(names, [2, 3, 1], order, "msg")  # integers in, float64 out
    assert row.dtype == np.float64
    np.testing.assert_array_equal(row, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(by_name(names, [[2, 3, 1], [20, 30, 10]], order, "msg"), [[1, 2, 3], [10, 20, 30]])
    np.testing.assert_array_equal(by_name(names, [2, 3, 1], ["c", "a"], "msg"), [3.0, 1.0])  # a subset, in order
    with pytest.raises(DimensionError, match=r"^msg: 3 names but 2 values$"):
        by_name(names, [1, 2], order, "msg")
    with pytest.raises(DimensionError, match=r"^msg: 3 names but 0 values$"):
        by_name(names, 5.0, order, "msg")
    with pytest.raises(MissingKeyError, match=r"msg: dimension\(s\) \['d'\] missing \(message has \['b', 'c', 'a'\]\)"):
        by_name(names, [2, 3, 1], ["a", "d"], "msg")
    # a name given twice: which is the joint? (the dict took the last: the node commanded 1.998 rad from 0.0 / 2.0)
    with pytest.raises(DimensionError, match=r"^msg: dimension name\(s\) \['joint1'\] given more than once "
                                             r"\(message has \['joint1', 'joint1', 'joint2'\]\)$"):
        by_name(["joint1", "joint1", "joint2"], [0.0, 2.0, 1.0], ["joint1", "joint2"], "msg")


def test_check_names_says_exactly_what_differs():
    e = load_embodiment()
    head = "bag: names do not match embodiment piper_x_bimanual"
    cases = {
        tuple(reversed(e.names)): head + "; same names in another order",
        e.names[:-1]: head + "; missing ['right_gripper']",
        e.names + ("extra",): head + "; unexpected ['extra']",
        e.names[:-1] + ("extra",): head + "; missing ['right_gripper']; unexpected ['extra']",
    }
    for names, message in cases.items():
        with pytest.raises(DimensionError) as info:
            e.check_names(names, "bag")
        assert str(info.value) == message


def test_lookups_vectors_and_errors_name_their_subject():
    e = load_embodiment()
    assert e.index("right_gripper") == 13 and e.index("left_joint1") == 0
    assert e.arm_slice("right") == slice(7, 14)
    with pytest.raises(MissingKeyError, match=r"'middle' is not an arm of embodiment piper_x_bimanual \(left, right\)"):
        e.arm_slice("middle")
    with pytest.raises(MissingKeyError, match=r"\(left_joint1, left_joint2, .*, right_gripper\)"):
        e.index("middle_joint")
    ints = np.zeros(14, dtype=np.int64)
    assert e.check_vector(ints, "v").dtype == np.float64
    good, bad = np.zeros(14), np.zeros(13)
    calls = {
        "action": lambda: e.joint_targets(bad, good),
        "measured state": lambda: e.joint_targets(good, bad),
        "command": lambda: e.hybrid_action(bad, good),
        "measured state ": lambda: e.hybrid_action(good, bad),
        "action  ": lambda: e.clamp_single_arm(bad),
        "joint positions": lambda: e.within_limits(bad),
    }
    for what, call in calls.items():
        with pytest.raises(DimensionError, match=rf"^{what.strip()}: expected shape \(\.\.\., 14\), got \(13,\)$"):
            call()


def test_from_mapping_keeps_every_field_and_refuses_each_malformed_one():
    good = {
        "name": "x", "arms": ["left", "right"], "arm_joint_names": ["j1", "gripper"], "gripper_joint": "gripper",
        "joint_limits": {"j1": [-1, 1], "gripper": [0, 0.07]}, "max_joint_delta_per_step": 0.1,
        "single_arm_active": "right", "action_rate_hz": 0.5,
    }
    e = Embodiment.from_mapping(good)
    assert (e.name, e.arms, e.arm_joint_names, e.gripper_joint) == ("x", ("left", "right"), ("j1", "gripper"), "gripper")
    assert dict(e.joint_limits) == {"j1": (-1.0, 1.0), "gripper": (0.0, 0.07)}
    assert (e.max_joint_delta_per_step, e.single_arm_active, e.action_rate_hz) == (0.1, "right", 0.5)
    with pytest.raises(EmbodimentError, match=r"^e.yaml: an embodiment must be a mapping, got list$"):
        Embodiment.from_mapping([good], "e.yaml")
    with pytest.raises(EmbodimentError, match=r"^<mapping>: an embodiment must be a mapping"):
        Embodiment.from_mapping("x")
    refused = [
        ("'arms' must be non-empty and unique, got \\['left', 'left'\\]", {"arms": ["left", "left"]}),
        ("'arms' must be non-empty and unique, got \\[\\]", {"arms": []}),
        ("'arm_joint_names' must be unique and contain the gripper 'gripper', got \\['j1', 'j1', 'gripper'\\]",
         {"arm_joint_names": ["j1", "j1", "gripper"]}),
        ("'arm_joint_names' must be unique and contain the gripper 'gripper', got \\['j1'\\]", {"arm_joint_names": ["j1"]}),
        ("joint_limits\\['j1'\\] must be \\[lower, upper\\] with lower < upper",
         {"joint_limits": {"j1": [1, 1], "gripper": [0, 0.07]}}),
        ("max_joint_delta_per_step and action_rate_hz must be positive", {"max_joint_delta_per_step": 0.0}),
        ("max_joint_delta_per_step and action_rate_hz must be positive", {"action_rate_hz": 0.0}),
    ]
    for message, change in refused:
        with pytest.raises(EmbodimentError, match="^e.yaml: " + message + "$"):
            Embodiment.from_mapping({**good, **change}, "e.yaml")
    with pytest.raises(MissingKeyError, match=r"e.yaml: joint_limits has no entry for 'j1'"):
        Embodiment.from_mapping({**good, "joint_limits": {"gripper": [0, 0.07]}}, "e.yaml")
