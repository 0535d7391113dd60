"""core.layout beyond the shipped ALOHA files: a gripper map with an offset (the shipped maps have none), a
negative joint sign, a non-square image size, the identity layout, the arrays a layout holds, openpi's
model samples on a small episode worked out by hand, and the wording of every refusal.

The expected numbers are written out by hand from the layout's definition (`peer = scale * ours + offset`,
`scale = (closed - open) / (closed_m - open_m)`), not computed with core.layout."""

import re

import numpy as np
import pytest

from fan_ros.config import load_layout
from fan_ros.core.errors import DimensionError, LayoutError, MissingKeyError
from fan_ros.core.layout import GripperMap, PeerLayout
from fan_ros.core.openpi_transforms import OpenpiAloha
from fan_ros.core.statistics import KeyStats
from fan_ros.core.stats_file import NormStats

NAMES = ("left_joint1", "left_joint2", "left_joint3", "left_joint4", "left_joint5", "left_joint6", "left_gripper",
         "right_joint1", "right_joint2", "right_joint3", "right_joint4", "right_joint5", "right_joint6", "right_gripper")
MASK = np.array([False] * 6 + [True] + [False] * 6 + [True])
LJ1, LJ2, LG, RG = 0, 1, 6, 13

#: A peer that reports each finger's distance from the centre line: half the opening plus 0.01 m of pad
#: (scale 0.5, offset 0.01 on the grippers), and that measures left_joint2 the other way (sign -1).
FINGER = {
    "format": "fan_ros/peer_layout@2", "name": "finger", "signs": [1, -1, 1, 1, 1, 1, 1] * 2,
    "gripper": {"kind": "linear", "open_m": 0.07, "closed_m": 0.0, "open": 0.045, "closed": 0.01},
    "action_space": "delta", "openpi": {"adapt_to_pi": False, "use_delta_joint_actions": False},
    "cameras": {"cam_head": "top", "cam_front": "front"}, "image_size": [240, 320],
}


@pytest.fixture(scope="module")
def finger():
    return PeerLayout.from_mapping(FINGER, NAMES, MASK, "finger.yaml")


@pytest.fixture(scope="module")
def aloha(embodiment):
    return load_layout("aloha", embodiment)


def refused(error, data, message):
    with pytest.raises(error) as info:
        PeerLayout.from_mapping(data, NAMES, MASK, "bad_layout.yaml")
    assert message in str(info.value), str(info.value)
    return str(info.value)


def test_a_gripper_map_with_an_offset_converts_both_ways(finger):
    assert finger.gripper == GripperMap("linear", 0.07, 0.0, 0.045, 0.01) and finger.gripper.kind == "linear"
    assert finger.gripper.scale == pytest.approx(0.5, abs=1e-15)
    assert finger.gripper.offset == pytest.approx(0.01, abs=1e-15)
    ours = np.zeros(14)
    ours[[LJ1, LJ2, LG, RG]] = [0.3, 0.3, 0.07, 0.03]
    peer = finger.to_peer(ours)
    expected = np.zeros(14)
    expected[[LJ1, LJ2, LG, RG]] = [0.3, -0.3, 0.045, 0.025]
    assert np.allclose(peer, expected, rtol=0, atol=1e-15)
    assert finger.to_peer(np.zeros(14))[[LG, RG]] == pytest.approx([0.01, 0.01], abs=1e-15)  # closed -> the pad
    assert np.array_equal(finger.offset[:6], np.zeros(6))  # joints have no offset
    assert np.allclose(finger.from_peer(expected), ours, rtol=0, atol=1e-15)
    assert finger.from_peer(np.full(14, 0.045))[LG] == pytest.approx(0.07, abs=1e-15)
    assert finger.from_peer(np.full(14, 0.01))[RG] == pytest.approx(0.0, abs=1e-15)


def test_statistics_through_an_offset_map_and_a_negative_sign(finger):
    """min/max and q01/q99 swap where the scale is negative, mean and the bounds move by the offset, std scales."""
    row = lambda joint, gripper: np.where(MASK, gripper, joint)  # noqa: E731
    ours = KeyStats(NAMES, row(-1.0, 0.0), row(2.0, 0.07), row(0.5, 0.035), row(0.3, 0.02), row(-1.5, 0.0),
                    row(2.5, 0.07), 1000)
    mapped = finger.peer_key_stats(ours)
    expected = {  # field: (left_joint1 sign +1, left_joint2 sign -1, gripper 0.5 * m + 0.01)
        "q01": (-1.0, -2.0, 0.01), "q99": (2.0, 1.0, 0.045), "mean": (0.5, -0.5, 0.0275),
        "std": (0.3, 0.3, 0.01), "min": (-1.5, -2.5, 0.01), "max": (2.5, 1.5, 0.045),
    }
    for field, (plus, minus, gripper) in expected.items():
        value = getattr(mapped, field)
        assert value[[LJ1, LJ2, LG, RG]] == pytest.approx([plus, minus, gripper, gripper], abs=1e-15), field
    assert mapped.count == 1000 and mapped.names == NAMES
    frozen = NormStats(ours, ours, "FAN", {"source": "hand"}, eps=1e-4)
    peer = finger.peer_stats(frozen)
    assert peer.eps == 1e-4 and peer.protocol == "FAN"
    assert peer.provenance == {"derived_from": frozen.fingerprint, "layout": "finger",
                               "layout_fingerprint": finger.fingerprint}
    assert peer.state.q99[LG] == pytest.approx(0.045, abs=1e-15)
    other = KeyStats(tuple("abcdefghijklmn"), *([np.zeros(14)] * 6), 1)
    with pytest.raises(DimensionError, match=re.escape(
            "layout finger: statistics dims ['a', 'b', 'c', 'd', 'e', 'f', 'g', 'h', 'i', 'j', 'k', 'l', 'm', 'n'] "
            "differ from the layout's ['left_joint1', 'left_joint2', 'left_joint3'")):
        finger.peer_key_stats(other)


def test_to_json_writes_back_the_file_it_was_read_from(finger):
    assert finger.image_size == (240, 320)  # height, width: not transposed, not dropped
    assert finger.to_json() == FINGER
    assert PeerLayout.from_mapping({**FINGER, "image_size": None}, NAMES, MASK, "x").to_json()["image_size"] is None
    assert PeerLayout.from_mapping({**FINGER, "image_size": [1, 1]}, NAMES, MASK, "x").image_size == (1, 1)
    # the image size is no convention of the numbers: the fingerprint ignores it (and the name)
    resized = PeerLayout.from_mapping({**FINGER, "image_size": [224, 224], "name": "other"}, NAMES, MASK, "x")
    assert resized.fingerprint == finger.fingerprint


def test_the_identity_layout_and_the_fan_file_carry_fans_numbers(embodiment):
    identity = PeerLayout.identity(NAMES, MASK, {"cam_head": "cam_head"})
    assert identity.name == "identity" and identity.gripper == GripperMap("identity")
    assert identity.is_identity and identity.model_sees_fan_values
    values = np.linspace(-2.0, 2.0, 28).reshape(2, 14)
    assert np.array_equal(identity.to_peer(values), values) and np.array_equal(identity.from_peer(values), values)
    assert identity.to_json()["gripper"] == {"kind": "identity"}
    assert PeerLayout.identity(NAMES, MASK, {}, "fan").name == "fan"
    assert GripperMap("identity").to_json() == {"kind": "identity"}
    fan = load_layout("fan", embodiment)
    assert fan.to_json()["gripper"] == {"kind": "identity"}
    again = PeerLayout.from_mapping(fan.to_json(), NAMES, MASK, "fan.json")
    assert again.is_identity and again.fingerprint == fan.fingerprint
    assert GripperMap.from_mapping({"kind": "identity", "open_m": 5}, "g.yaml") == GripperMap("identity")


def test_a_layout_holds_its_own_read_only_float_and_bool_arrays():
    """Built directly (not from a file): names given as a list, signs as ints, the mask as 0/1 ints."""
    layout = PeerLayout("direct", list(NAMES), [1] * 14, [int(m) for m in MASK], GripperMap(), ())
    assert layout.names == NAMES and isinstance(layout.names, tuple)
    assert layout.signs.dtype == np.float64 and layout.gripper_mask.dtype == bool
    state = np.arange(14.0)
    assert list(state[layout.gripper_mask]) == [6.0, 13.0]  # a boolean mask, not the indices 0 and 1
    for field in ("signs", "gripper_mask", "scale", "offset"):
        with pytest.raises(ValueError, match="read-only"):
            getattr(layout, field)[0] = 0
    # the statistics check compares names as tuples, so a layout built from a list of names still takes them
    stats = KeyStats(NAMES, *([np.zeros(14)] * 6), 1)
    assert layout.peer_key_stats(stats).names == NAMES


def test_direct_construction_is_checked_like_a_file():
    gm = GripperMap()
    with pytest.raises(DimensionError, match=re.escape("layout d: signs and gripper_mask need 14 entries, got (14,), (13,)")):
        PeerLayout("d", NAMES, np.ones(14), MASK[:13], gm, ())
    with pytest.raises(DimensionError, match=re.escape("layout d: signs and gripper_mask need 14 entries, got (13,), (14,)")):
        PeerLayout("d", NAMES, np.ones(13), MASK, gm, ())
    with pytest.raises(LayoutError, match=re.escape("layout d: action_space must be one of ('delta', 'absolute'), not 'relative'")):
        PeerLayout("d", NAMES, np.ones(14), MASK, gm, (), action_space="relative")
    with pytest.raises(LayoutError, match=re.escape(
            "layout d: openpi.use_delta_joint_actions needs action_space 'absolute' (DeltaActions subtracts the state "
            "from absolute targets; these actions are deltas already)")):
        PeerLayout("d", NAMES, np.ones(14), MASK, gm, (), openpi=OpenpiAloha(False, True))


def test_inputs_of_the_wrong_shape_are_refused_naming_the_conversion(aloha, embodiment):
    def shape_error(call, what, shape):
        with pytest.raises(DimensionError, match=re.escape(f"layout aloha {what}: expected shape (..., 14), got {shape}")):
            call()

    shape_error(lambda: aloha.to_peer(np.zeros(13)), "input", "(13,)")
    shape_error(lambda: aloha.to_peer(1.0), "input", "()")
    shape_error(lambda: aloha.from_peer(np.zeros((2, 13))), "peer input", "(2, 13)")
    shape_error(lambda: aloha.wire_actions(np.zeros(13), np.zeros(14)), "actions", "(13,)")
    shape_error(lambda: aloha.wire_actions(np.zeros(14), np.zeros(13)), "states", "(13,)")
    shape_error(lambda: aloha.model_samples(np.zeros((1, 14)), [(np.zeros((2, 13)), np.zeros((2, 14)))], 2),
                "episode states", "(2, 13)")
    delta = load_layout("aloha_delta", embodiment)
    with pytest.raises(DimensionError, match=re.escape("layout aloha_delta: an episode has 2 actions but 3 states")):
        delta.model_samples(np.zeros((1, 14)), [(np.zeros((3, 14)), np.zeros((2, 14)))], 2)
    with pytest.raises(DimensionError, match=re.escape("layout aloha: no episodes to take action samples from")):
        aloha.model_samples(np.zeros((1, 14)), [], 2)


@pytest.mark.parametrize("horizon", [0, -1, True, 2.5, "50"])
def test_the_action_horizon_must_be_a_positive_integer(aloha, horizon):
    with pytest.raises(LayoutError, match=re.escape(f"layout aloha: the action horizon must be a positive integer, not {horizon!r}")):
        aloha.model_samples(np.zeros((1, 14)), [(np.zeros((3, 14)), np.zeros((3, 14)))], horizon)


def test_model_samples_of_a_small_episode_worked_out_by_hand():
    """Three frames, left_joint1 measured at 0, 1, 3 with deltas 0.5, 0.25, 0.125 (targets 0.5, 1.25, 3.125),
    left_gripper commanded 0.01, 0.02, 0.03 m; no sign, no gripper map, no adapt_to_pi, so what openpi sees is
    only the action space and DeltaActions."""
    states = np.zeros((3, 14))
    states[:, LJ1] = [0.0, 1.0, 3.0]
    actions = np.zeros((3, 14))
    actions[:, LJ1] = [0.5, 0.25, 0.125]
    actions[:, LG] = [0.01, 0.02, 0.03]
    calibration_states = np.full((2, 14), 0.25)

    def layout(action_space, use_delta):
        return PeerLayout("hand", NAMES, np.ones(14), MASK, GripperMap(), (), action_space=action_space,
                          openpi=OpenpiAloha(adapt_to_pi=False, use_delta_joint_actions=use_delta))

    # absolute targets and DeltaActions: each frame's chunk of 2 steps, target[min(t + k, 2)] - state[t], the
    # last frame's second step repeating its own target (LeRobot's clamp); grippers pass as commanded
    seen_states, seen = layout("absolute", True).model_samples(calibration_states, [(states, actions)], 2)
    assert np.array_equal(seen_states, calibration_states)
    assert seen.shape == (6, 14)
    assert np.allclose(seen[:, LJ1], [0.5, 1.25, 0.25, 2.125, 0.125, 0.125], rtol=0, atol=1e-15)
    assert np.allclose(seen[:, LG], [0.01, 0.02, 0.02, 0.03, 0.03, 0.03], rtol=0, atol=1e-15)
    # without DeltaActions a step is its frame's own action, each frame once, whatever the horizon
    _, seen = layout("absolute", False).model_samples(calibration_states, [(states, actions)], 4)
    assert np.allclose(seen[:, LJ1], [0.5, 1.25, 3.125], rtol=0, atol=1e-15)
    _, seen = layout("delta", False).model_samples(calibration_states, [(states, actions), (states[:1], actions[:1])], 4)
    assert np.allclose(seen[:, LJ1], [0.5, 0.25, 0.125, 0.5], rtol=0, atol=1e-15)
    assert np.allclose(seen[:, LG], [0.01, 0.02, 0.03, 0.01], rtol=0, atol=1e-15)


# -- refusals: the message names the file and what is wrong ----------------------------------------------------
def test_the_layout_file_refusals_word_for_word():
    refused(LayoutError, ["format", "fan_ros/peer_layout@2"], "bad_layout.yaml: a layout must be a mapping")
    refused(LayoutError, {**FINGER, "format": "fan_ros/peer_layout@1"},
            "bad_layout.yaml: format fan_ros/peer_layout@1 predates 'action_space' and 'openpi' (and its aloha gripper "
            "map was reversed); write a fan_ros/peer_layout@2 file (see config/openpi/aloha_layout.yaml)")
    refused(LayoutError, {**FINGER, "format": "other"},
            "bad_layout.yaml: 'format' must be 'fan_ros/peer_layout@2', not 'other'")
    refused(LayoutError, {k: v for k, v in FINGER.items() if k != "format"}, "must be 'fan_ros/peer_layout@2', not None")
    refused(MissingKeyError, {k: v for k, v in FINGER.items() if k != "cameras"},
            "bad_layout.yaml: layout key 'cameras' is missing")
    refused(LayoutError, {**FINGER, "signs": [1] * 13},
            "bad_layout.yaml: 'signs' must list 14 values (left_joint1 .. right_gripper), got 13")
    refused(LayoutError, {**FINGER, "signs": 5}, "'signs' must list 14 values (left_joint1 .. right_gripper), got 5")
    for cameras in ({}, ["cam_high"]):
        refused(LayoutError, {**FINGER, "cameras": cameras},
                "bad_layout.yaml: 'cameras' must map our camera namespaces to the peer's image keys")


@pytest.mark.parametrize("size", [[0, 224], [224, 0], [-224, 224], [224.0, 224], [224, 224, 3], "224x224",
                                  [True, True], [224, False]])
def test_an_image_size_must_be_two_positive_integers(size):
    refused(LayoutError, {**FINGER, "image_size": size},
            f"bad_layout.yaml: 'image_size' must be [height, width] (positive integers) or null, not {size!r}")


@pytest.mark.parametrize("gripper, message", [
    ("linear", "g.yaml: 'gripper' must be a mapping with a 'kind' (identity | linear)"),
    ({"open_m": 0.07, "closed_m": 0.0, "open": 1.0, "closed": 0.0}, "g.yaml: 'gripper' must be a mapping with a 'kind'"),
    ({"kind": "linear", "open_m": "wide", "closed_m": 0.0, "open": 1.0, "closed": 0.0},
     "g.yaml: gripper.open_m must be a number, not 'wide'"),
    ({"kind": "linear", "open_m": 0.07, "closed_m": 0.0, "open": float("inf"), "closed": 0.0},
     "g.yaml: gripper.open must be finite"),
])
def test_gripper_map_refusals(gripper, message):
    with pytest.raises(LayoutError) as info:
        GripperMap.from_mapping(gripper, "g.yaml")
    assert str(info.value).startswith(message), str(info.value)


def test_a_gripper_refusal_inside_a_layout_names_the_file():
    gripper = {k: v for k, v in FINGER["gripper"].items() if k != "closed_m"}
    message = refused(LayoutError, {**FINGER, "gripper": gripper}, "gripper.closed_m is missing")
    # the file named once (GripperMap names it; the layout does not add it again)
    assert message == ("bad_layout.yaml: gripper.closed_m is missing (a linear gripper map needs open_m, closed_m, "
                       "open, closed)"), message


@pytest.mark.parametrize("layout_name", ["aloha", "aloha_delta"])
@pytest.mark.parametrize("n_actions", [1, 2])
def test_an_episode_with_fewer_actions_than_states_is_refused_not_broadcast(layout_name, n_actions):
    # an absolute layout adds each state to its action: numpy would broadcast one action over three states
    layout = load_layout(layout_name)
    with pytest.raises(DimensionError) as info:
        layout.model_samples(np.zeros((1, 14)), [(np.zeros((3, 14)), np.zeros((n_actions, 14)))], 2)
    assert str(info.value) == f"layout {layout_name}: an episode has {n_actions} actions but 3 states"


def test_absolute_wire_actions_need_one_state_per_action():
    with pytest.raises(DimensionError, match=r"layout aloha: 1 actions but 3 states \(one state per action"):
        load_layout("aloha").wire_actions(np.zeros((1, 14)), np.zeros((3, 14)))
