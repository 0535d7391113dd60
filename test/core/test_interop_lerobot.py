"""LeRobot's QUANTILES normalization, reproduced from its published definition, gives FAN's normalized values
from the stats.json fan_ros exports, and `stats import` brings the frozen file back exactly.

LeRobot's definition, as facts (huggingface/lerobot main, src/lerobot/processor/normalize_processor.py,
`_NormalizationMixin._apply_transform`, NormalizationMode.QUANTILES; read at commit 7427f31):
- it reads the feature's "q01" and "q99" from meta/stats.json (QUANTILE10 reads "q10"/"q90" instead);
- denom = q99 - q01, replaced by the processor's eps (default 1e-8) only where denom is exactly 0;
- normalize 2 (x - q01) / denom - 1; unnormalize (y + 1) denom / 2 + q01;
- it computes in the input's dtype, float32 by default (stats become float32 tensors). The 1e-12 figures here are
  float64's; in float32 the agreement is float32's rounding (measured in test_float32_agreement_is_float32s).
LeRobot's dataset writer (src/lerobot/datasets/dataset_metadata.py save_episode -> compute_stats.aggregate_stats)
rewrites meta/stats.json from the old file and the new episode: min of the mins, max of the maxes, count-weighted
mean and pooled variance, summed counts, and for every key named q<digits> the min (<= q50) or max (> q50) of the
inputs; no other key survives.
"""

from __future__ import annotations

import json

import numpy as np
import pytest

from fan_ros.bagio.dataset import compute_bag_stats
from fan_ros.bagio.samples import extract_samples
from fan_ros.core.interop import LEROBOT_FAN_Q99, LEROBOT_KEYS, from_lerobot, lerobot_q99, to_lerobot
from fan_ros.core.stats_file import NormStats

LEROBOT_EPS = 1e-8  # NormalizerProcessorStep's default eps


def lerobot_normalize(x, q01, q99, eps=LEROBOT_EPS):
    denom = q99 - q01
    denom = np.where(denom == 0, eps, denom)
    return 2.0 * (x - q01) / denom - 1.0


def lerobot_unnormalize(y, q01, q99, eps=LEROBOT_EPS):
    denom = q99 - q01
    denom = np.where(denom == 0, eps, denom)
    return (y + 1.0) * denom / 2.0 + q01


def lerobot_save_episode(stats: dict, episode: dict) -> dict:
    """meta/stats.json after LeRobot's dataset writer saved one more episode (the facts in the module docstring)."""
    out = {}
    for feature, old in stats.items():
        new = episode[feature]
        old_n, new_n = old["count"][0], new["count"][0]
        n = old_n + new_n
        mean = (np.array(old["mean"]) * old_n + np.array(new["mean"]) * new_n) / n
        var = sum((np.array(s["std"]) ** 2 + (np.array(s["mean"]) - mean) ** 2) * c
                  for s, c in ((old, old_n), (new, new_n))) / n
        entry = {"min": np.minimum(old["min"], new["min"]).tolist(), "max": np.maximum(old["max"], new["max"]).tolist(),
                 "mean": mean.tolist(), "std": np.sqrt(var).tolist(), "count": [n]}
        for q in (k for k in old if k[0] == "q" and k[1:].isdigit() and k in new):
            pick = np.minimum if int(q[1:]) <= 50 else np.maximum
            entry[q] = pick(old[q], new[q]).tolist()
        out[feature] = entry
    return out


def as_lerobot_reads_it(stats: NormStats) -> dict:
    """The exported stats.json as JSON text and back, which is what LeRobot's load_stats reads."""
    return json.loads(json.dumps(to_lerobot(stats)))


@pytest.fixture(scope="module")
def recorded(sample_bags, embodiment):
    """(name, frozen statistics, {key: every recorded sample}) for the sample calibration set and for press_button
    (a single-arm task: its left arm never moves, so seven action dims and the left arm's state are constant)."""
    sets = {"calibration": sorted((sample_bags / "calibration" / "sample").glob("*.mcap")),
            "press_button": [sample_bags / "tasks" / "press_button.mcap"]}
    out = []
    for name, bags in sets.items():
        stats = compute_bag_stats(bags, embodiment, protocol="dataset")
        samples = [extract_samples(b, embodiment) for b in bags]
        out.append((name, stats, {"action": np.concatenate([s.actions for s in samples]),
                                  "state": np.concatenate([s.states for s in samples])}))
    return out


def test_fans_own_q01_q99_through_lerobots_formula_differ_as_measured(recorded):
    """Why the export cannot write q99 as it is: LeRobot's formula then differs from FAN's (the issue measured
    7.95e-5 and 1.2e-3 with LeRobot's own normalizer) and is 100x FAN's scale on constant dims."""
    worst = {}
    for name, stats, samples in recorded:
        for key, x in samples.items():
            k = stats.key(key)
            fan = stats.normalizer(key, warn=False).normalize(x)
            worst[name, key] = np.abs(lerobot_normalize(x, k.q01, k.q99) - fan).max()
    assert all(d > 1e-5 for d in worst.values()), worst
    _, stats, _ = recorded[1]
    k = stats.action
    constant = k.q99 == k.q01
    assert constant.sum() >= 7  # press_button's left arm
    x = k.q01 + 5e-9  # a hair off the constant value
    ratio = (lerobot_normalize(x, k.q01, k.q99) + 1) / (stats.normalizer("action", warn=False).normalize(x) + 1)
    np.testing.assert_allclose(ratio[constant], 100.0, rtol=1e-9)


def test_exported_stats_give_fans_normalized_values_through_lerobots_formula(recorded):
    for name, stats, samples in recorded:
        data = as_lerobot_reads_it(stats)
        for key, x in samples.items():
            entry = data[LEROBOT_KEYS[key]]
            q01, q99 = np.array(entry["q01"]), np.array(entry["q99"])
            normalizer = stats.normalizer(key, warn=False)
            fan = normalizer.normalize(x)
            theirs = lerobot_normalize(x, q01, q99)
            assert np.abs(theirs - fan).max() <= 1e-12, (name, key, np.abs(theirs - fan).max())
            # bit for bit wherever LeRobot's denominator is FAN's: 26 of the calibration set's 28 dims, 22 of
            # press_button's (not where |q01| is large against the width: test_lerobot_q99_is_the_best_float64_allows)
            same_denominator = (q99 - q01) == (stats.key(key).q99 - stats.key(key).q01 + stats.eps)
            assert same_denominator.sum() >= {"action": 14, "state": 12 if name == "calibration" else 8}[key], (name, key)
            np.testing.assert_array_equal(theirs[:, same_denominator], fan[:, same_denominator])
            # and back: LeRobot's unnormalize of FAN's values is FAN's denormalize
            back = lerobot_unnormalize(fan, q01, q99)
            assert np.abs(back - normalizer.denormalize(fan)).max() <= 1e-12
            np.testing.assert_array_equal(back[:, same_denominator], normalizer.denormalize(fan)[:, same_denominator])


def test_constant_dims_are_fans_and_the_rest_is_one_ulp_of_q99(recorded):
    """On a constant dim LeRobot never sees width 0 (so never its 1e-8): the denominator is FAN's 1e-6, exactly
    where q01 allows it (0.0); at q01 = 1.2 rad no float64 difference is 1e-6, and the nearest moves a value a
    hair off the constant by what one ulp of q99 in FAN's own file would move it."""
    _, stats, _ = recorded[1]
    for key in ("action", "state"):
        k = stats.key(key)
        entry = as_lerobot_reads_it(stats)[LEROBOT_KEYS[key]]
        q01, q99 = np.array(entry["q01"]), np.array(entry["q99"])
        constant = k.q99 == k.q01
        assert constant.any() and (q99 - q01)[constant].min() > 0
        fan = stats.normalizer(key, warn=False)
        assert (lerobot_normalize(k.q01, q01, q99) == -1.0).all()  # where a constant dim's values sit
        for offset in (1e-8, 1e-7, 1e-6, 1e-4):
            x = k.q01 + offset
            one_ulp = (fan.normalize(x) + 1) * np.spacing(np.maximum(np.abs(k.q01), np.abs(q99))) / (k.q99 - k.q01 + stats.eps)
            assert (np.abs(lerobot_normalize(x, q01, q99) - fan.normalize(x)) <= one_ulp + 1e-15).all(), (key, offset)
            exact = constant & (k.q01 == 0)
            np.testing.assert_array_equal(lerobot_normalize(x, q01, q99)[exact], fan.normalize(x)[exact])


def test_lerobot_q99_is_the_best_float64_allows():
    """Over joint-like and wider magnitudes: LeRobot's denominator is within one ulp of FAN's, and where it is not
    equal no float within 64 ulps of q01 + width + eps would have made it equal."""
    rng = np.random.default_rng(7)
    n = 20000
    q01 = rng.choice([-1.0, 1.0], n) * 10.0 ** rng.uniform(-4, 3, n)
    q01[:1000] = 0.0
    width = 10.0 ** rng.uniform(-7, 1, n)
    width[1000:3000] = 0.0
    q99, eps = q01 + width, 1e-6
    target = q99 - q01 + eps
    written = lerobot_q99(q01, q99, eps)
    denominator = written - q01
    assert (np.abs(denominator - target) <= np.spacing(np.maximum(np.abs(q01), np.abs(written)))).all()
    assert (denominator[:1000] == target[:1000]).all()  # q01 = 0
    missed = np.flatnonzero(denominator != target)
    assert 0 < missed.size < n
    for i in missed[:300]:
        candidates = q01[i] + target[i] + np.spacing(q01[i] + target[i]) * np.arange(-64, 65)
        assert not ((candidates - q01[i]) == target[i]).any(), i


def test_import_of_the_export_is_the_frozen_file(recorded):
    for name, stats, _ in recorded:
        data = as_lerobot_reads_it(stats)
        for key in ("action", "state"):
            assert data[LEROBOT_KEYS[key]][LEROBOT_FAN_Q99] == [float(v) for v in stats.key(key).q99]
        back = from_lerobot(data, stats.action.names, "stats.json")
        assert back.fingerprint == stats.fingerprint, name
        for key in ("action", "state"):
            for field in ("q01", "q99", "mean", "std", "min", "max"):
                np.testing.assert_array_equal(getattr(back.key(key), field), getattr(stats.key(key), field))
        assert "differs_from_lerobot" not in back.provenance
        assert back.provenance["q99_restored_from"] == ["observation.state.fan_ros_q99", "action.fan_ros_q99"]


def test_a_stats_json_lerobot_rewrote_is_lerobots_own_numbers_with_the_difference_said(recorded):
    _, calibration, _ = recorded[0]
    _, press_button, _ = recorded[1]
    rewritten = lerobot_save_episode(as_lerobot_reads_it(calibration), as_lerobot_reads_it(press_button))
    assert all(LEROBOT_FAN_Q99 not in entry for entry in rewritten.values())  # LeRobot dropped it
    imported = from_lerobot(rewritten, calibration.action.names, "meta/stats.json", protocol="dataset")
    np.testing.assert_array_equal(imported.action.q99, rewritten["action"]["q99"])  # as written: the envelope
    notes = imported.provenance["differs_from_lerobot"]
    assert set(notes) == {"action", "state"}
    assert "no fan_ros_q99" in notes["action"] and "q99 - q01 + 1e-06" in notes["action"]
    # a fan_ros export whose q99 was edited (by hand, or by a tool that kept the other keys) is refused
    edited = as_lerobot_reads_it(calibration)
    edited["action"]["q99"][3] += 1e-9
    with pytest.raises(Exception, match=r"stats.json: action.q99: differs from what fan_ros exports .*left_joint4"):
        from_lerobot(edited, calibration.action.names, "stats.json")


def test_constant_dims_of_lerobots_own_file_are_named(recorded):
    _, press_button, _ = recorded[1]
    data = as_lerobot_reads_it(press_button)
    for entry in data.values():
        entry["q99"] = entry.pop(LEROBOT_FAN_Q99)  # what LeRobot itself would hold: the plain percentiles
    notes = from_lerobot(data, press_button.action.names, "stats.json", protocol="dataset").provenance["differs_from_lerobot"]
    assert "constant dims ['left_joint1'" in notes["action"] and "100x" in notes["action"]


def test_float32_agreement_is_float32s(recorded):
    """LeRobot's default float32 processor: the exported file agrees with FAN to float32 rounding on the recorded
    values (FAN's own q99 there differs 100x more on the calibration set)."""
    f32 = np.float32
    for name, stats, samples in recorded:
        data = as_lerobot_reads_it(stats)
        for key, x in samples.items():
            entry = data[LEROBOT_KEYS[key]]
            fan = stats.normalizer(key, warn=False).normalize(x)
            theirs = lerobot_normalize(x.astype(f32), np.array(entry["q01"], f32), np.array(entry["q99"], f32), f32(LEROBOT_EPS))
            assert np.abs(theirs - fan).max() < 2e-6, (name, key)


def test_columns_map_every_vector_by_name_both_ways(recorded):
    """A dataset whose features list the dims in another order: the export writes each vector in that order, the
    import maps it back by name (same fingerprint), and a comparison names the dataset's column."""
    from fan_ros.core.errors import DimensionError
    from fan_ros.core.interop import column_order, compare_assets

    _, stats, _ = recorded[0]
    names = list(stats.action.names)
    reversed_names = names[::-1]
    columns = {"action": reversed_names, "state": names[7:] + names[:7]}
    data = json.loads(json.dumps(to_lerobot(stats, columns)))
    for key, peer in LEROBOT_KEYS.items():
        order = [names.index(n) for n in columns[key]]
        for field in ("q01", "mean", "std", "min", "max", LEROBOT_FAN_Q99):
            source = stats.key(key).q99 if field == LEROBOT_FAN_Q99 else getattr(stats.key(key), field)
            assert data[peer][field] == [float(v) for v in source[order]], (key, field)
    back = from_lerobot(data, names, "ds/meta/stats.json", columns=columns)
    assert back.fingerprint == stats.fingerprint and back.action.names == stats.action.names
    assert back.provenance["dimensions"] == "mapped by the dataset's feature names"
    assert compare_assets(stats, data, "lerobot", columns) == []
    positional = from_lerobot(data, names, "ds/meta/stats.json")  # what reading it by position gave before
    assert positional.fingerprint != stats.fingerprint
    differences = compare_assets(stats, to_lerobot(stats), "lerobot", columns)  # right numbers, wrong columns
    assert f"action.q01[{reversed_names[0]}]: {stats.action.q01[0]!r} in the assets, {stats.action.q01[-1]!r} expected" \
        in differences
    assert column_order(names, reversed_names, "x").tolist() == list(range(13, -1, -1))
    with pytest.raises(DimensionError, match=r"x: names .* are not .* in some order \(unknown \['gripper'\]\)"):
        column_order(names, names[:-1] + ["gripper"], "x")
    with pytest.raises(DimensionError, match=r"x: dimension name\(s\) \['left_joint1'\] given more than once"):
        column_order(names, ["left_joint1"] + names[1:-1] + ["left_joint1"], "x")
    with pytest.raises(DimensionError, match=r"x: names .* \(unknown \[\]\)"):
        column_order(names, names[1:], "x")
