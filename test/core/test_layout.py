"""Layout conventions (core.layout): the ALOHA wire's gripper map and action spaces, both ways, on states,
actions and statistics; malformed layout files are refused naming the key."""

import re

import numpy as np
import pytest

from fan_ros.config import load_layout
from fan_ros.core.errors import LayoutError
from fan_ros.core.layout import PeerLayout
from fan_ros.core.statistics import compute_key_stats
from fan_ros.core.stats_file import NormStats

from conftest import ROOT

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


@pytest.fixture(scope="module")
def aloha(embodiment):
    return load_layout("aloha", embodiment)


@pytest.fixture(scope="module")
def aloha_delta(embodiment):
    return load_layout("aloha_delta", embodiment)


def test_aloha_wire_is_standard_aloha_space(aloha, aloha_delta, embodiment):
    """Joints as measured (openpi flips joints 2 and 3 itself, in its server), the gripper 0 = closed .. 1 = open
    (ALOHA's real_env) as PiPER's opening / 0.07; the two ALOHA layouts differ only in their action space."""
    state = np.array([0.1, 0.2, -0.3, 0.4, 0.5, 0.6, 0.07, -0.1, 1.0, -1.5, 0.0, 0.2, -0.4, 0.0])
    peer = aloha.to_peer(state)
    assert np.array_equal(peer[:6], state[:6]) and np.array_equal(peer[7:13], state[7:13])
    assert peer[6] == pytest.approx(1.0, abs=1e-12)  # fully open (0.07 m) -> 1
    assert peer[13] == pytest.approx(0.0, abs=1e-12)  # closed (0 m) -> 0
    assert aloha.to_peer(np.full(14, 0.035))[6] == pytest.approx(0.5)
    assert np.allclose(aloha.from_peer(peer), state, rtol=0, atol=1e-15)
    assert list(aloha.cameras) == [("cam_head", "cam_high"), ("cam_front", "cam_low"), ("cam_left_wrist", "cam_left_wrist"),
                                   ("cam_right_wrist", "cam_right_wrist")]
    assert (aloha.action_space, aloha.openpi.adapt_to_pi, aloha.openpi.use_delta_joint_actions) == ("absolute", True, True)
    assert (aloha_delta.action_space, aloha_delta.openpi.adapt_to_pi, aloha_delta.openpi.use_delta_joint_actions) == (
        "delta", True, False)
    assert np.array_equal(aloha_delta.to_peer(state), peer)
    fan = load_layout("fan", embodiment)
    assert not aloha.is_identity and fan.is_identity and fan.model_sees_fan_values


def test_wire_actions_are_deltas_or_the_targets_they_reach(aloha, aloha_delta, embodiment):
    """A delta layout converts a hybrid action like its targets (the peer's delta of the peer's targets); an
    absolute layout sends the targets themselves, `measured + delta` on the joints."""
    rng = np.random.default_rng(0)
    measured = rng.uniform(embodiment.lower_limits, embodiment.upper_limits, size=(5, 14))
    action = np.stack([embodiment.hybrid_action(rng.uniform(embodiment.lower_limits, embodiment.upper_limits), m)
                       for m in measured])
    targets = np.stack([embodiment.joint_targets(a, m) for a, m in zip(action, measured)])
    peer_targets, peer_measured = aloha_delta.to_peer(targets), aloha_delta.to_peer(measured)
    expected = np.where(embodiment.gripper_mask, peer_targets, peer_targets - peer_measured)
    assert np.allclose(aloha_delta.wire_actions(action, measured), expected, rtol=0, atol=1e-12)
    assert np.allclose(aloha.wire_actions(action, measured), peer_targets, rtol=0, atol=1e-12)
    chunk = rng.normal(size=(5, 14))
    assert np.allclose(aloha.from_peer(aloha.to_peer(chunk)), chunk, rtol=0, atol=1e-14)


def test_wire_statistics_are_the_exact_image_of_the_frozen_ones(aloha_delta, embodiment):
    """Percentiles of the mapped samples equal the mapped percentiles under a per-dim affine map (q01 <-> q99
    where it decreases): the normalized wire of normalization 'node'. Not what openpi normalizes with (see
    test_openpi_transforms)."""
    flipped = PeerLayout.from_mapping({**aloha_delta.to_json(), "signs": [1, -1, -1, 1, 1, 1, 1] * 2},
                                      embodiment.names, embodiment.gripper_mask, "flipped.yaml")
    rng = np.random.default_rng(1)
    samples = np.column_stack([rng.normal(size=2001) * 0.3 for _ in range(6)] + [rng.uniform(0, 0.07, 2001)]
                              + [rng.normal(size=2001) for _ in range(6)] + [rng.uniform(0, 0.07, 2001)])
    names = flipped.names
    ours = compute_key_stats(samples, names)
    direct = compute_key_stats(flipped.to_peer(samples), names)
    mapped = flipped.peer_key_stats(ours)
    for field in ("q01", "q99", "mean", "std", "min", "max"):
        assert np.allclose(getattr(mapped, field), getattr(direct, field), rtol=1e-12, atol=1e-12), field
    stats = NormStats.load(SAMPLE)
    peer = flipped.peer_stats(stats)
    assert peer.fingerprint != stats.fingerprint and peer.provenance["derived_from"] == stats.fingerprint
    assert peer.state.q01[1] == -stats.state.q99[1] and peer.state.q99[1] == -stats.state.q01[1]
    assert load_layout("fan").peer_stats(stats) is stats
    with pytest.raises(LayoutError, match="absolute joint targets have no image"):
        load_layout("aloha").peer_stats(stats)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(signs=[1] * 13), "'signs' must list 14"),
    (lambda d: d.update(signs=[1, 2] + [1] * 12), "must be 1 or -1"),
    (lambda d: d["signs"].__setitem__(6, -1), "gripper dims ['left_gripper'] must be 1"),
    (lambda d: d.update(gripper={"kind": "angular"}), "gripper.kind must be 'identity' or 'linear'"),
    (lambda d: d["gripper"].pop("closed_m"), "gripper.closed_m is missing"),
    (lambda d: d["gripper"].update(closed_m=0.07), "open and closed must differ"),
    (lambda d: d["cameras"].update(cam_front="cam_high"), "two cameras to one peer key"),
    (lambda d: d.update(image_size=[224]), "'image_size' must be [height, width]"),
    (lambda d: d.update(format="other"), "'format' must be"),
    (lambda d: d.update(format="fan_ros/peer_layout@1"), "predates 'action_space' and 'openpi'"),
    (lambda d: d.update(action_space="relative"), "'action_space' must be one of ('delta', 'absolute')"),
    (lambda d: d.update(openpi={"adapt_to_pi": True}), "'openpi' must give exactly ['adapt_to_pi', 'use_delta_joint_actions']"),
    (lambda d: d["openpi"].update(adapt_to_pi="yes"), "openpi.adapt_to_pi must be true or false"),
    (lambda d: d.update(action_space="delta"), "use_delta_joint_actions needs action_space 'absolute'"),
])
def test_malformed_layouts_are_refused(aloha, embodiment, edit, message):
    data = aloha.to_json()
    data["gripper"] = dict(data["gripper"])
    data["cameras"] = dict(data["cameras"])
    data["openpi"] = dict(data["openpi"])
    edit(data)
    with pytest.raises(LayoutError, match=re.escape(message)):
        PeerLayout.from_mapping(data, embodiment.names, embodiment.gripper_mask, "bad_layout.yaml")


def test_layout_fingerprint_ignores_the_name_but_not_the_conventions(aloha, embodiment):
    data = aloha.to_json()
    renamed = PeerLayout.from_mapping({**data, "name": "other"}, embodiment.names, embodiment.gripper_mask, "x")
    assert renamed.fingerprint == aloha.fingerprint
    for change in ({"signs": [1, -1] + [1] * 12}, {"openpi": {"adapt_to_pi": False, "use_delta_joint_actions": True}}):
        other = PeerLayout.from_mapping({**data, **change}, embodiment.names, embodiment.gripper_mask, "x")
        assert other.fingerprint != aloha.fingerprint, change
    assert load_layout("aloha_delta").fingerprint != aloha.fingerprint  # the action space alone
    with pytest.raises(FileNotFoundError, match="known layouts"):
        load_layout("nonexistent")
