"""fan_ros.bagio.openpi_stats in-process: what openpi's model sees of the calibration set, recomputed from the very
bags the frozen file came from, with its provenance; and the refusals of other bags and other state samplings."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.bagio.openpi_stats import openpi_model_stats
from fan_ros.bagio.samples import extract_samples
from fan_ros.config import load_layout
from fan_ros.core.errors import ProtocolError, StatsFileError
from fan_ros.core.statistics import compute_key_stats
from fan_ros.core.stats_file import NormStats

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
BAGS = ROOT / "bags" / "calibration" / "sample"


@pytest.fixture(scope="module")
def stats() -> NormStats:
    return NormStats.load(SAMPLE)


def test_the_fan_layout_gives_back_the_frozen_numbers(stats, embodiment):
    """With the identity layout and no delta transform, openpi's model sees FAN's own samples."""
    seen = openpi_model_stats(stats, load_layout("fan", embodiment), [BAGS], embodiment, 1)
    np.testing.assert_array_equal(seen.state.q01, stats.state.q01)
    np.testing.assert_array_equal(seen.state.q99, stats.state.q99)
    np.testing.assert_array_equal(seen.action.q99, stats.action.q99)
    assert seen.eps == stats.eps and seen.protocol == stats.protocol


def test_aloha_statistics_are_those_of_the_transformed_samples_with_their_provenance(stats, embodiment):
    layout = load_layout("aloha_delta", embodiment)
    seen = openpi_model_stats(stats, layout, [BAGS], embodiment, 50)
    bags = sorted(BAGS.glob("*.mcap"))
    p = seen.provenance
    assert p["derived_from"] == stats.fingerprint and p["layout"] == "aloha_delta"
    assert p["layout_fingerprint"] == layout.fingerprint and p["action_space"] == layout.action_space
    assert p["action_horizon"] == 50 and p["calibration_bags"] == [str(b) for b in bags]
    assert p["episodes"] == len(bags) and p["openpi"] == layout.to_json()["openpi"]
    assert p["frame_rate_hz"] == pytest.approx(30.0, rel=0.02)  # the teleop action rate of the sample bags
    # the state statistics are exactly those of the states through the layout and openpi's inputs
    states = np.concatenate([extract_samples(b, embodiment).states for b in bags])
    paired = extract_samples(bags[0], embodiment, at_actions=True)
    one_episode = [(paired.states[:3], paired.actions[:3])]  # the state statistics do not depend on the episodes
    expected = compute_key_stats(layout.model_samples(states, one_episode, 50)[0], embodiment.names)
    np.testing.assert_array_equal(seen.state.q01, expected.q01)
    np.testing.assert_array_equal(seen.state.q99, expected.q99)
    assert seen.action.count > 0 and seen.fingerprint != stats.fingerprint


def test_other_bags_are_refused_naming_both_fingerprints(stats, embodiment):
    some = sorted(BAGS.glob("*.mcap"))[:2]
    with pytest.raises(StatsFileError, match=rf"^--calibration {some[0]}, {some[1]}: these bags give the statistics "
                                             rf"sha256:[0-9a-f]+, not the frozen {stats.fingerprint}; the export needs"):
        openpi_model_stats(stats, load_layout("aloha", embodiment), some, embodiment, 50)


def test_statistics_sampled_another_way_are_refused(stats, embodiment):
    other = dataclasses.replace(stats, provenance={**stats.provenance, "state_sampling": "one per second"})
    with pytest.raises(ProtocolError, match=r"^the frozen statistics' states were sampled as 'one per second'; the "
                                            r"export reads bags \(every state message, or the latest state at each action\)$"):
        openpi_model_stats(other, load_layout("aloha", embodiment), [BAGS], embodiment, 50)


def test_statistics_of_the_latest_state_at_each_action_are_read_that_way(embodiment):
    from fan_ros.bagio.dataset import compute_bag_stats

    at_actions = compute_bag_stats([BAGS], embodiment, protocol="FAN", at_actions=True)
    assert at_actions.provenance["state_sampling"] == "latest state at each action"
    seen = openpi_model_stats(at_actions, load_layout("fan", embodiment), [BAGS], embodiment, 1)
    np.testing.assert_array_equal(seen.state.q99, at_actions.state.q99)  # the same samples, so the same numbers
    assert seen.state.count == at_actions.state.count


def test_a_file_that_does_not_say_how_its_states_were_sampled_is_read_as_every_state_message(stats, embodiment):
    silent = dataclasses.replace(stats, provenance={k: v for k, v in stats.provenance.items() if k != "state_sampling"})
    seen = openpi_model_stats(silent, load_layout("fan", embodiment), [BAGS], embodiment, 1)
    assert seen.state.count == stats.state.count


def test_the_provenance_says_what_the_numbers_are_and_the_frame_rate_exactly(stats, embodiment):
    seen = openpi_model_stats(stats, load_layout("aloha", embodiment), [BAGS], embodiment, 50)
    assert seen.provenance["what"] == ("exact statistics of the calibration samples as openpi's model sees them (wire "
                                       "map, then AlohaInputs and DeltaActions as configured), before Normalize")
    steps = np.concatenate([np.diff(extract_samples(b, embodiment, at_actions=True).action_times)
                            for b in sorted(BAGS.glob("*.mcap"))])
    assert seen.provenance["frame_rate_hz"] == float(1e9 / np.median(steps))
