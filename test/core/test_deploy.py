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
