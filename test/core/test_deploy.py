import numpy as np
import pytest

from fan_ros.config import load_embodiment
from fan_ros.core import DimensionError, NonFiniteError, NormStats, compute_key_stats
from fan_ros.core.deploy import ActionPipeline, SafetyCounters


@pytest.fixture(scope="module")
def setup():
    e = load_embodiment()
    rng = np.random.default_rng(0)
    actions = rng.uniform(-0.05, 0.05, size=(1000, 14))
    actions[:, [6, 13]] = rng.uniform(0, 0.07, size=(1000, 2))
    states = rng.uniform(e.lower_limits, e.upper_limits, size=(1000, 14))
    stats = NormStats(compute_key_stats(actions, e.names), compute_key_stats(states, e.names), "FAN")
    home = np.array([0.0, 1.2, -1.2, 0.0, 0.3, 0.0, 0.02] * 2)
    return e, stats, home


def test_inside_the_interval_the_command_is_the_denormalized_action(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    normalized = np.linspace(-0.9, 0.9, 14)
    command = pipeline.command(normalized, home)
    expected = stats.normalizer("action").denormalize(normalized)
    np.testing.assert_allclose(command.action, expected, atol=1e-12)
    np.testing.assert_allclose(command.targets, e.joint_targets(expected, home), atol=1e-12)
    assert not command.clamped.any() and not command.saturated.any()


def test_deltas_limits_and_grippers_are_clamped_and_counted(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    near_limit = home.copy()
    near_limit[7] = e.upper_limits[7] - 0.01
    command = pipeline.command(np.full(14, 50.0), near_limit)
    assert command.saturated.all()
    delta = e.delta_joint_mask
    assert np.all(np.abs(command.action[delta]) <= e.max_joint_delta_per_step + 1e-12)
    assert command.targets[7] == e.upper_limits[7]  # the joint limit wins over the delta limit
    assert command.targets[13] == 0.07 and command.targets[6] == 0.07  # gripper opening range
    assert command.clamped.all()
    counters = SafetyCounters(14)
    counters.add(command)
    counters.add(pipeline.command(np.zeros(14), home))
    assert counters.saturation_share()[0] == 0.5 and counters.clamped[7] == 1


def test_single_arm_keeps_the_inactive_arm_exactly_still(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e, single_arm=True)
    command = pipeline.command(np.full(14, 0.8), home)
    np.testing.assert_array_equal(command.targets[:7], home[:7])
    assert np.all(command.action[:6] == 0.0)
    assert not command.clamped[:7].any()


def test_nan_and_bad_shapes_never_become_commands(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    bad = np.zeros(14)
    bad[3] = np.nan
    with pytest.raises(NonFiniteError):
        pipeline.command(bad, home)
    with pytest.raises(DimensionError):
        pipeline.command(np.zeros(13), home)
    measured = home.copy()
    measured[0] = np.inf
    with pytest.raises(NonFiniteError):
        pipeline.command(np.zeros(14), measured)
    np.testing.assert_array_equal(pipeline.hold(home), home)


def test_statistics_of_another_layout_are_refused(setup):
    e, stats, _ = setup
    names = tuple(reversed(e.names))
    wrong = NormStats(compute_key_stats(np.random.default_rng(1).normal(size=(10, 14)), names), stats.state, "FAN")
    with pytest.raises(DimensionError, match="another order"):
        ActionPipeline(wrong, e)


# -- what the mutation run over core/deploy.py showed no test noticed (bench/results/mutants.md) ---------------

def test_negative_deltas_are_clamped_to_the_per_step_maximum_too(setup):
    """Pushing the other way: every delta joint moves by exactly -max_delta (none is near its lower limit at
    home), and the grippers stop at fully closed."""
    e, stats, home = setup
    command = ActionPipeline(stats, e).command(np.full(14, -50.0), home)
    delta = e.delta_joint_mask
    free = delta & (home - e.max_joint_delta_per_step > e.lower_limits)
    np.testing.assert_allclose(command.action[free], -e.max_joint_delta_per_step, atol=1e-12)
    assert np.all(command.action[delta] >= -e.max_joint_delta_per_step - 1e-12)
    assert command.targets[6] == 0.0 and command.targets[13] == 0.0 and command.clamped.all()
    np.testing.assert_allclose(command.requested, stats.normalizer("action").denormalize(np.full(14, -50.0)))


def test_grippers_are_not_held_to_the_joints_per_step_maximum():
    """The delta limit is for the joints: a gripper opening is absolute, whatever max_joint_delta_per_step is."""
    import dataclasses

    e = dataclasses.replace(load_embodiment(), max_joint_delta_per_step=0.01)
    rng = np.random.default_rng(2)
    actions = rng.uniform(-0.005, 0.005, size=(200, 14))
    actions[:, [6, 13]] = rng.uniform(0, 0.07, size=(200, 2))
    stats = NormStats(compute_key_stats(actions, e.names), compute_key_stats(rng.uniform(e.lower_limits, e.upper_limits, (200, 14)), e.names), "FAN")
    wanted = np.zeros(14)
    wanted[[6, 13]] = 0.06
    home = np.array([0.0, 1.2, -1.2, 0.0, 0.3, 0.0, 0.02] * 2)
    command = ActionPipeline(stats, e).command(stats.normalizer("action").normalize(wanted), home)
    np.testing.assert_allclose(command.targets[[6, 13]], 0.06, atol=1e-12)
    assert not command.clamped.any()


def test_saturation_means_strictly_outside_the_unit_interval(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    edge = np.array([1.0, -1.0] * 7)
    assert not pipeline.command(edge, home).saturated.any()  # on the boundary is inside
    assert pipeline.command(np.full(14, 1.5), home).saturated.all()


def test_a_clamp_of_a_hair_is_still_a_clamp(setup):
    """A delta just beyond the per-step maximum (1e-8 rad) is clamped and counted: no relative tolerance."""
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    wanted = np.zeros(14)
    wanted[8] = e.max_joint_delta_per_step + 1e-8
    wanted[[6, 13]] = home[[6, 13]]
    command = pipeline.command(stats.normalizer("action").normalize(wanted), home)
    assert command.clamped.tolist() == [i == 8 for i in range(14)]
    assert abs(command.action[8] - e.max_joint_delta_per_step) < 1e-12  # (target - measured: rounding only)


def test_single_arm_flags_only_real_clamps_of_the_active_arm(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e, single_arm=True)
    assert not pipeline.command(np.zeros(14), home).clamped.any()  # holding the left arm is the rule
    wild = pipeline.command(np.full(14, 50.0), home)
    assert not wild.clamped[:7].any() and wild.clamped[7:].all()


def test_single_arm_keeps_an_inactive_arm_measured_beyond_its_limits_within_them(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e, single_arm=True)
    measured = home.copy()
    measured[0] = e.lower_limits[0] - 0.2  # a bad reading, or an arm pushed by hand
    measured[1] = e.upper_limits[1] + 0.2
    command = pipeline.command(np.zeros(14), measured)
    assert command.targets[0] == e.lower_limits[0] and command.targets[1] == e.upper_limits[1]
    np.testing.assert_array_equal(command.targets[2:7], home[2:7])


def test_the_state_and_absolute_targets_are_normalized_under_the_same_statistics(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    assert pipeline.fingerprint == stats.fingerprint
    np.testing.assert_array_equal(pipeline.normalize_state(home), stats.normalizer("state").normalize(home))
    with pytest.raises(DimensionError, match="state"):
        pipeline.normalize_state(home[:13])
    targets = home + np.array([0.05, -0.05, 0.03, 0.0, 0.02, -0.01, 0.03] * 2)
    normalized = pipeline.normalize_targets(targets, home)
    np.testing.assert_array_equal(normalized, stats.normalizer("action").normalize(e.hybrid_action(targets, home)))
    np.testing.assert_allclose(pipeline.command(normalized, home).targets, targets, atol=1e-12)  # and back
    with pytest.raises(DimensionError, match="joint targets"):
        pipeline.normalize_targets(targets[:13], home)


def test_errors_say_which_input_is_wrong(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    with pytest.raises(DimensionError, match=r"^policy output has shape \(13,\); expected \(14,\)$"):
        pipeline.command(np.zeros(13), home)
    with pytest.raises(DimensionError, match=r"^measured state: expected shape"):
        pipeline.command(np.zeros(14), home[:13])
    measured = home.copy()
    measured[2] = np.nan
    with pytest.raises(NonFiniteError, match="^measured state is not finite$"):
        pipeline.command(np.zeros(14), measured)
    with pytest.raises(DimensionError, match="^state: expected shape"):
        pipeline.normalize_state(home[:13])
    with pytest.raises(DimensionError, match="^joint targets: expected shape"):
        pipeline.normalize_targets(home[:13], home)
    backwards = tuple(reversed(e.names))
    reversed_state = NormStats(stats.action, compute_key_stats(np.zeros((5, 14)) + np.arange(14), backwards), "FAN")
    with pytest.raises(DimensionError, match="^state statistics: names do not match"):
        ActionPipeline(reversed_state, e)
    reversed_action = NormStats(compute_key_stats(np.zeros((5, 14)) + np.arange(14), backwards), stats.state, "FAN")
    with pytest.raises(DimensionError, match="^action statistics: names do not match"):
        ActionPipeline(reversed_action, e)


def test_a_pipeline_over_a_clamped_arm_s_statistics_warns_nothing(setup):
    """Single-arm data has a constant left arm (q01 == q99): the deployed pipeline knows and stays quiet (the
    warning is for whoever computes or inspects the statistics), in a control loop that would repeat it."""
    import warnings

    e, _, home = setup
    rng = np.random.default_rng(3)
    actions = np.zeros((300, 14))
    actions[:, 7:13] = rng.uniform(-0.05, 0.05, size=(300, 6))
    actions[:, 13] = rng.uniform(0, 0.07, 300)
    states = np.tile(home, (300, 1))
    states[:, 7:] += rng.uniform(-0.1, 0.1, size=(300, 7))
    stats = NormStats(compute_key_stats(actions, e.names), compute_key_stats(states, e.names), "FAN")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # any warning fails the test
        pipeline = ActionPipeline(stats, e, single_arm=True)
        pipeline.command(np.zeros(14), home)


def test_safety_counters_start_at_zero_and_count_in_integers(setup):
    e, stats, home = setup
    counters = SafetyCounters(14)
    assert counters.saturation_share().tolist() == [0.0] * 14 and counters.ticks == 0
    assert counters.clamped.dtype == np.int64 and counters.saturated.dtype == np.int64
    counters.add(ActionPipeline(stats, e).command(np.full(14, 50.0), home))
    assert counters.saturation_share().tolist() == [1.0] * 14  # one tick, saturated everywhere


def test_a_policy_output_of_integers_is_taken_as_floats(setup):
    e, stats, home = setup
    pipeline = ActionPipeline(stats, e)
    as_ints = pipeline.command([0] * 14, home)
    np.testing.assert_array_equal(as_ints.targets, pipeline.command(np.zeros(14), home).targets)
    assert as_ints.targets.dtype == np.float64 and as_ints.action.dtype == np.float64
