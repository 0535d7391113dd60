"""Statistics that verify but mean nothing (issue 27: resealed files with quantiles outside [min, max], count 0,
a mean out of range, widths of 2e300, q01/q99 = -/+1.7e308) are refused by meaning, before verify passes them,
the stats server serves them or the deploy pipeline acts (and returned NaN targets) under them."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from fan_ros.config import load_embodiment
from fan_ros.core.deploy import ActionPipeline
from fan_ros.core.errors import NonFiniteError, StatsFileError
from fan_ros.core.plausibility import WIDTH_FLAGGED, WIDTH_REFUSED, stats_problems
from fan_ros.core.stats_file import NormStats
from fan_ros.core.statistics import KeyStats

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


@pytest.fixture(scope="module")
def emb():
    return load_embodiment()


@pytest.fixture(scope="module")
def sample():
    return NormStats.load(SAMPLE)


def edited(stats: NormStats, key: str, **fields) -> NormStats:
    k = stats.key(key)
    values = {f: np.array(getattr(k, f), dtype=np.float64) for f in ("q01", "q99", "mean", "std", "min", "max")}
    count = fields.pop("count", k.count)
    for name, change in fields.items():
        values[name] = change(values[name])
    new = KeyStats(k.names, count=count, **values)
    return dataclasses.replace(stats, **{key: new})


def test_the_sample_calibration_is_plausible(sample, emb):
    problems = stats_problems(sample, emb)
    assert problems.refused == [] and problems.flagged == []


@pytest.mark.parametrize("key, fields, cause", [
    ("action", {"count": 0}, r"action: count 0: no samples"),
    ("state", {"mean": lambda v: v + 50.0}, r"state: mean outside \[min, max\] for \['left_joint1'"),
    ("action", {"q01": lambda v: v - 1.0}, r"action: quantiles outside \[min, max\]"),
    ("action", {"q99": lambda v: v + 1.0}, r"action: quantiles outside \[min, max\]"),
    ("action", {"q01": lambda v: v - 1e300, "q99": lambda v: v + 1e300, "min": lambda v: v - 1e300,
                "max": lambda v: v + 1e300}, r"action: values beyond \+/-10000"),
    ("action", {"q01": lambda v: np.full_like(v, -1.7e308), "q99": lambda v: np.full_like(v, 1.7e308),
                "min": lambda v: np.full_like(v, -1.7e308), "max": lambda v: np.full_like(v, 1.7e308)},
     r"action: values beyond"),
])
def test_numbers_that_contradict_each_other_are_refused(sample, emb, key, fields, cause):
    import re

    bad = edited(sample, key, **fields)
    problems = stats_problems(bad, emb)
    assert problems.refused and re.search(cause, problems.summary()), problems.refused
    with pytest.raises(StatsFileError, match=f"cannot be acted under: .*{cause}"):
        ActionPipeline(bad, emb)


def test_widths_are_judged_against_the_joint_range(sample, emb):
    span = emb.upper_limits - emb.lower_limits
    wide = edited(sample, "state", q01=lambda v: v * 0 + emb.lower_limits - 1.5 * span,
                  q99=lambda v: v * 0 + emb.upper_limits + 1.5 * span,
                  min=lambda v: v * 0 + emb.lower_limits - 2 * span, max=lambda v: v * 0 + emb.upper_limits + 2 * span,
                  mean=lambda v: v * 0 + (emb.lower_limits + emb.upper_limits) / 2)
    problems = stats_problems(wide, emb)  # 4x the range: flagged, not refused
    assert problems.refused == [] and any(f"over {WIDTH_FLAGGED:g}x the joint range" in f for f in problems.flagged)
    assert any("beyond the joint limits" in f for f in problems.flagged)
    wider = edited(sample, "state", q01=lambda v: v * 0 - 60 * span, q99=lambda v: v * 0 + 60 * span,
                   min=lambda v: v * 0 - 60 * span, max=lambda v: v * 0 + 60 * span, mean=lambda v: v * 0)
    assert any(f"over {WIDTH_REFUSED:g}x" in r for r in stats_problems(wider, emb).refused)
    assert stats_problems(wider).refused == []  # without an embodiment there is no range to judge by


def test_fan_exp_is_judged_before_its_expansion(sample, emb):
    cal = sample
    exp = NormStats(cal.action.expanded(2.5), cal.state.expanded(2.5), "FAN-exp",
                    {"derived_from": cal.fingerprint, "expansion": 2.5}, cal.eps)
    assert stats_problems(exp, emb).refused == []
    unstated = dataclasses.replace(exp, provenance={"derived_from": cal.fingerprint})  # the ablation's 2.5 then
    assert stats_problems(unstated, emb).refused == []
    wider = NormStats(cal.action.expanded(4.0), cal.state, "FAN-exp", {}, cal.eps)
    assert "quantiles before the 2.5x expansion outside [min, max]" in stats_problems(wider, emb).summary()
    relabelled = dataclasses.replace(exp, protocol="FAN")
    assert "quantiles outside [min, max]" in stats_problems(relabelled, emb).summary()
    lying = dataclasses.replace(exp, provenance={"expansion": 1e9})
    assert "is not a factor in [1, 100]" in stats_problems(lying, emb).summary()


def test_no_target_is_ever_non_finite(sample, emb):
    """q01/q99 = -/+1.7e308 gave NaN joint targets; plausible statistics and any output give finite targets or a
    NonFiniteError (the runtime holds on it)."""
    measured = np.clip(np.zeros(emb.dim), emb.lower_limits, emb.upper_limits)
    big = 49.0 * (emb.upper_limits - emb.lower_limits)  # the widest intervals acted under (98x the range)
    widest = edited(sample, "action", q01=lambda v: -big, q99=lambda v: big, min=lambda v: -big, max=lambda v: big,
                    mean=lambda v: v * 0)
    assert stats_problems(widest, emb).refused == [] and stats_problems(widest, emb).flagged
    for stats in (sample, widest):
        pipeline = ActionPipeline(stats, emb)
        for value in (0.0, 1.0, -1.0, 1e3, 1e200, -1e308, 1.7e308):
            try:
                with np.errstate(over="ignore"):  # (the overflow is the point: it must not reach a target)
                    targets = pipeline.command(np.full(emb.dim, value), measured).targets
            except NonFiniteError:
                continue
            assert np.all(np.isfinite(targets)) and np.all(targets >= emb.lower_limits - 1e-12), value
