"""openpi's ALOHA pipeline, reproduced here from its published definitions (the formulas and constants of
openpi's aloha_policy.py, transforms.py, training/config.py and examples/aloha_real/constants.py, restated
element by element below, not its code and not fan_ros's), against fan_ros's implementation
(core.openpi_transforms) and against what `fan_ros stats export --layout ...` writes: openpi's own Normalize
formula over the exported norm_stats.json gives FAN's normalized values of what the model sees (1e-12), and in
the fan layout FAN's frozen values themselves."""

import json
import math

import numpy as np
import pytest

from fan_ros.bagio.reader import bag_files
from fan_ros.bagio.samples import episode_slices, extract_samples
from fan_ros.config import load_layout
from fan_ros.core.openpi_transforms import OpenpiAloha, gripper_action_from_pi, gripper_action_to_pi, gripper_state_to_pi
from fan_ros.core.statistics import compute_key_stats
from fan_ros.core.stats_file import NormStats

from conftest import ROOT, run_fan_ros

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
CALIBRATION = ROOT / "bags" / "calibration" / "sample"
HORIZON = 50  # Pi0Config.action_horizon

# -- the published facts, one scalar at a time ---------------------------------------------------------------
FLIP = [1, -1, -1, 1, 1, 1, 1, 1, -1, -1, 1, 1, 1, 1]  # aloha_policy._joint_flip_mask
GRIPPERS = (6, 13)
SHIFTED = [i not in GRIPPERS for i in range(14)]  # make_bool_mask(6, -1, 6, -1)


def state_gripper_to_pi(g: float) -> float:
    """aloha_policy._gripper_to_angular: finger position (0.01844 .. 0.05800 m), Interbotix linkage
    (arm 0.036 m, horn 0.022 m), pi0's angular range 0.5476 .. 1.6296 rad."""
    x = g * (0.05800 - 0.01844) + 0.01844
    ratio = (0.022 ** 2 + x ** 2 - 0.036 ** 2) / (2 * 0.022 * x)
    return (math.asin(max(-1.0, min(1.0, ratio))) - 0.5476) / (1.6296 - 0.5476)


def action_gripper_to_pi(g: float) -> float:
    """_gripper_from_angular_inv: gripper joint -0.6213 .. 1.4910 rad, minus 0.5476."""
    return g * (1.4910 - -0.6213) + -0.6213 - 0.5476


def action_gripper_from_pi(v: float) -> float:
    """_gripper_from_angular: plus 0.5476, normalized over the gripper joint's -0.6213 .. 1.4910 rad."""
    return (v + 0.5476 - -0.6213) / (1.4910 - -0.6213)


def oracle_state(state, adapt):
    """AlohaInputs on a state (_decode_state)."""
    if not adapt:
        return list(state)
    out = [s * f for s, f in zip(state, FLIP)]
    for i in GRIPPERS:
        out[i] = state_gripper_to_pi(out[i])
    return out


def oracle_chunk(chunk, state, adapt, delta):
    """AlohaInputs on an action chunk (_encode_actions_inv), then DeltaActions against the transformed state."""
    seen = oracle_state(state, adapt)
    out = []
    for step in chunk:
        row = [a * f for a, f in zip(step, FLIP)] if adapt else list(step)
        if adapt:
            for i in GRIPPERS:
                row[i] = action_gripper_to_pi(row[i])
        if delta:
            row = [a - s if m else a for a, s, m in zip(row, seen, SHIFTED)]
        out.append(row)
    return out


def openpi_normalize(x, entry):
    """transforms.Normalize._normalize_quantile: (x - q01) / (q99 - q01 + 1e-6) * 2 - 1."""
    q01, q99 = np.asarray(entry["q01"]), np.asarray(entry["q99"])
    return (x - q01) / (q99 - q01 + 1e-6) * 2.0 - 1.0


# -- the transforms ------------------------------------------------------------------------------------------
def test_the_gripper_maps_are_openpis():
    grid = np.linspace(-0.05, 1.05, 221)
    assert np.allclose(gripper_state_to_pi(grid), [state_gripper_to_pi(g) for g in grid], rtol=0, atol=1e-15)
    assert np.allclose(gripper_action_to_pi(grid), [action_gripper_to_pi(g) for g in grid], rtol=0, atol=1e-15)
    assert np.allclose(gripper_action_from_pi(grid), [action_gripper_from_pi(g) for g in grid], rtol=0, atol=1e-15)
    assert np.allclose(gripper_action_from_pi(gripper_action_to_pi(grid)), grid, rtol=0, atol=1e-15)
    # anchors: ALOHA's fully open finger (0.058 m) is where the linkage is straight, arcsin(1) = pi / 2
    assert gripper_state_to_pi(1.0) == pytest.approx((math.pi / 2 - 0.5476) / 1.082, abs=1e-15)
    assert np.all(np.diff(gripper_state_to_pi(np.linspace(0, 1, 101))) > 0)  # increasing: open stays the larger
    # and it is not affine: a percentile of mapped samples is not the map of a percentile
    mid = gripper_state_to_pi(0.5)
    assert abs(mid - (gripper_state_to_pi(0.0) + gripper_state_to_pi(1.0)) / 2) > 0.05


@pytest.mark.parametrize("adapt, delta", [(True, True), (True, False), (False, True), (False, False)])
def test_the_input_transforms_are_openpis_and_the_outputs_undo_them(adapt, delta):
    rng = np.random.default_rng(4)
    state = np.concatenate([rng.uniform(-1.5, 1.5, 6), [0.4], rng.uniform(-1.5, 1.5, 6), [0.9]])
    chunk = rng.uniform(-1.5, 1.5, size=(5, 14))
    chunk[:, GRIPPERS] = rng.uniform(0, 1, size=(5, 2))
    openpi = OpenpiAloha(adapt, delta)
    assert np.allclose(openpi.state_in(state), oracle_state(state, adapt), rtol=0, atol=1e-15)
    seen = openpi.actions_in(chunk, state)
    assert np.allclose(seen, oracle_chunk(chunk, state, adapt, delta), rtol=0, atol=1e-15)
    # the server's mirror (AbsoluteActions, then AlohaOutputs) gives the dataset's actions back
    assert np.allclose(openpi.actions_out(seen, openpi.state_in(state)), chunk, rtol=0, atol=1e-13)
    assert np.array_equal(openpi.state_in(state[None]), openpi.state_in(state)[None])  # batches alike


# -- the export through openpi's pipeline --------------------------------------------------------------------
def calibration_frames(embodiment):
    """Per episode, the state at each action and the action, read from the sample calibration bags; and every
    state message (the frozen file's state samples)."""
    episodes, states = [], []
    for path in bag_files([CALIBRATION]):
        paired = extract_samples(path, embodiment, at_actions=True)
        episodes += [(paired.states[lo:hi], paired.actions[lo:hi]) for lo, hi in episode_slices(paired)]
        states.append(extract_samples(path, embodiment).states)
    return episodes, np.concatenate(states)


def aloha_dataset_rows(states, actions, absolute):
    """The documented PiPER -> ALOHA choice (config/openpi/aloha_layout.yaml): grippers opening / 0.07, joints
    as measured, absolute targets `state + delta` on the joints when the dataset holds targets."""
    rows_s = np.array(states, dtype=np.float64)
    rows_a = np.array(actions, dtype=np.float64)
    if absolute:
        rows_a[:, SHIFTED] += rows_s[:, SHIFTED]
    rows_s[:, GRIPPERS] /= 0.07
    rows_a[:, GRIPPERS] /= 0.07
    return rows_s, rows_a


def openpi_view(layout_name, episodes, states):
    """What openpi's compute_norm_stats-style pipeline hands Normalize, built here from the facts: LeRobot's
    chunk (frame index clamped to the episode's last), AlohaInputs, DeltaActions."""
    layout = load_layout(layout_name)
    adapt, delta = layout.openpi.adapt_to_pi, layout.openpi.use_delta_joint_actions
    horizon = HORIZON if delta else 1  # without DeltaActions a step is its own frame's action: each frame once
    seen_actions = []
    for frame_states, actions in episodes:
        rows_s, rows_a = aloha_dataset_rows(frame_states, actions, layout.action_space == "absolute")
        n = len(rows_a)
        for i in range(n):
            chunk = [rows_a[max(0, min(n - 1, i + k))] for k in range(horizon)]
            seen_actions += oracle_chunk(chunk, rows_s[i], adapt, delta)
    rows_s, _ = aloha_dataset_rows(states, states, False)
    return np.array([oracle_state(s, adapt) for s in rows_s]), np.array(seen_actions)


@pytest.fixture(scope="module")
def frames(embodiment):
    return calibration_frames(embodiment)


@pytest.mark.parametrize("layout_name", ["aloha", "aloha_delta"])
def test_exported_statistics_give_fans_normalized_values_through_openpis_pipeline(tmp_path, frames, embodiment, layout_name):
    """FAN's coordinate system where the model looks: exact q01/q99 (numpy's linear percentiles) of the
    calibration samples as openpi's transforms make them; openpi's Normalize over the exported file equals
    FAN's normalizer over those statistics, on every sample (and what pi0's mean/std would use is theirs too)."""
    out = tmp_path / "assets" / "pi05_piper" / "piper"
    code, printed, err = run_fan_ros("stats", "export", SAMPLE, "--format", "openpi", "--layout", layout_name,
                                     "--calibration", CALIBRATION, "--action-horizon", HORIZON, "-o", out)
    assert code == 0, err
    exported = json.loads((out / "norm_stats.json").read_text())["norm_stats"]
    seen_states, seen_actions = openpi_view(layout_name, *frames)
    for key, samples in (("state", seen_states), ("actions", seen_actions)):
        entry = exported[key]
        q01, q99 = np.percentile(samples, [1, 99], axis=0)
        assert np.allclose(entry["q01"], q01, rtol=0, atol=1e-12) and np.allclose(entry["q99"], q99, rtol=0, atol=1e-12), key
        # what pi0 z-scores with: the same samples' mean/std (summed in another order: 1.2e-12 of float64 rounding
        # over 174,750 chunk steps)
        assert np.allclose(entry["mean"], samples.mean(axis=0), rtol=0, atol=1e-11), key
        assert np.allclose(entry["std"], samples.std(axis=0), rtol=0, atol=1e-11), key
        fan = compute_key_stats(samples, embodiment.names)
        fan_values = NormStats(fan, fan, "FAN", {}).normalizer("action", warn=False).normalize(samples)
        assert np.max(np.abs(openpi_normalize(samples, entry) - fan_values)) <= 1e-12, key
    assert len(seen_actions) == sum(len(a) for _, a in frames[0]) * (HORIZON if layout_name == "aloha" else 1)
    described = json.loads((out / "fan_ros_layout.json").read_text())
    assert described["fingerprint"] == load_layout(layout_name).fingerprint
    assert described["statistics"]["derived_from"] == NormStats.load(SAMPLE).fingerprint
    assert described["statistics"]["frame_rate_hz"] == pytest.approx(30.0)
    code, printed, err = run_fan_ros("stats", "verify", SAMPLE, "--against", out, "--layout", layout_name,
                                     "--calibration", CALIBRATION, "--action-horizon", HORIZON)
    assert code == 0 and "holds exactly" in printed, printed + err


def test_in_the_fan_layout_openpi_normalizes_to_fans_frozen_values_bit_for_bit(tmp_path, frames, embodiment):
    """adapt_to_pi=False, use_delta_joint_actions=False on FAN's own vectors: the model sees FAN's numbers and
    the export is the frozen file's; openpi's Normalize of every calibration sample is FAN's own value."""
    code, _, err = run_fan_ros("stats", "export", SAMPLE, "--format", "openpi", "-o", tmp_path / "fan")
    assert code == 0, err
    exported = json.loads((tmp_path / "fan" / "norm_stats.json").read_text())["norm_stats"]
    frozen = NormStats.load(SAMPLE)
    episodes, states = frames
    actions = np.concatenate([a for _, a in episodes])
    for key, ours, samples in (("state", "state", states), ("actions", "action", actions)):
        assert np.array_equal(openpi_normalize(samples, exported[key]), frozen.normalizer(ours, warn=False).normalize(samples))


def test_the_old_shortcut_is_far_off_and_bags_other_than_the_calibration_set_are_refused(tmp_path, frames, embodiment):
    """Mapping q01/q99 instead of the samples: the chunk-relative deltas and the state gripper's curve make it
    wrong by whole normalized units; and an export from other bags would be other statistics, refused."""
    layout = load_layout("aloha")
    frozen = NormStats.load(SAMPLE)
    seen_states, seen_actions = openpi_view("aloha", *frames)
    # linear percentiles interpolate between order statistics, which the curved gripper map bends (the sample
    # set's grippers sit at 0 and 0.07 at both percentiles, so here it happens to agree; sparse samples show it)
    openings = np.array([0.0, 0.1, 0.35, 0.4, 0.8, 1.0])
    assert abs(gripper_state_to_pi(np.percentile(openings, 99)) - np.percentile(gripper_state_to_pi(openings), 99)) > 1e-4
    assert np.allclose(np.percentile(seen_states[:, [6, 13]], [1, 99], axis=0),
                       gripper_state_to_pi(np.stack([frozen.state.q01, frozen.state.q99])[:, [6, 13]] / 0.07), atol=1e-12)
    shortcut = layout.openpi.actions_in(layout.to_peer(frozen.action.q99)[None], np.zeros(14))[0]
    assert np.max(np.abs(shortcut - np.percentile(seen_actions, 99, axis=0))) > 0.5
    code, _, err = run_fan_ros("stats", "export", SAMPLE, "--format", "openpi", "--layout", "aloha", "--calibration",
                               *bag_files([CALIBRATION])[:3], "--action-horizon", HORIZON, "-o", tmp_path / "x")
    assert code == 2 and "not the frozen" in err and "very samples" in err
    code, _, err = run_fan_ros("stats", "export", SAMPLE, "--format", "openpi", "--layout", "aloha", "-o", tmp_path / "y")
    assert code == 2 and "pass --calibration" in err
    code, _, err = run_fan_ros("stats", "export", SAMPLE, "--format", "openpi", "--layout", "aloha",
                               "--calibration", CALIBRATION, "-o", tmp_path / "z")
    assert code == 2 and "pass --action-horizon" in err
