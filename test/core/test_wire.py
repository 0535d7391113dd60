"""core.wire: the robot's and the server's ends of openpi's observation/action dicts are mirror images, in
both normalization modes and under a non-identity layout; an absolute-target reply decodes to targets; bad
replies, observations and server metadata are errors."""

import re

import numpy as np
import pytest

from fan_ros.config import load_layout
from fan_ros.core.errors import ConfigurationError, DimensionError, MissingKeyError, NonFiniteError
from fan_ros.core.layout import PeerLayout
from fan_ros.core.stats_file import NormStats
from fan_ros.core.wire import OpenpiCodec, check_server_metadata

from conftest import ROOT

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


@pytest.fixture(scope="module")
def stats():
    return NormStats.load(SAMPLE)


def images(size=(8, 6)):
    rng = np.random.default_rng(0)
    return {cam: rng.integers(0, 256, size=(*size, 3), dtype=np.uint8) for cam in ("cam_head", "cam_front", "cam_left_wrist", "cam_right_wrist")}


@pytest.mark.parametrize("layout_name", ["fan", "aloha_delta"])
@pytest.mark.parametrize("mode", ["node", "server"])
def test_robot_and_server_ends_are_inverse(stats, embodiment, layout_name, mode):
    layout = load_layout(layout_name, embodiment)
    codec = OpenpiCodec(stats, layout, mode)
    state = 0.5 * (embodiment.lower_limits + embodiment.upper_limits)
    frames = images()
    wire = codec.encode_observation(state, frames, "press_button")
    assert set(wire["images"]) == {"cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist"}
    assert wire["images"]["cam_high"].shape == (3, 8, 6) and wire["images"]["cam_high"].dtype == np.uint8
    assert np.array_equal(wire["images"]["cam_low"], frames["cam_front"].transpose(2, 0, 1))
    peer_state = layout.to_peer(state)
    if mode == "server":
        assert np.allclose(wire["state"], peer_state, rtol=0, atol=1e-15)  # physical, peer conventions
    else:
        assert np.allclose(wire["state"], layout.peer_stats(stats).normalizer("state", warn=False).normalize(peer_state))
    served = codec.decode_observation({**wire, "context": [1.0]})
    fan_normalized = stats.normalizer("state", warn=False).normalize(state)
    assert np.allclose(served["state"], fan_normalized, rtol=0, atol=1e-9)
    assert served["context"] == [1.0] and np.array_equal(served["images"]["cam_head"], wire["images"]["cam_high"])
    chunk = np.random.default_rng(2).uniform(-1.2, 1.2, size=(4, 14))
    reply = codec.encode_actions(chunk)
    if mode == "server":
        expected = layout.to_peer(stats.normalizer("action", warn=False).denormalize(chunk))
        assert np.allclose(reply["actions"], expected, rtol=0, atol=1e-15)
    assert np.allclose(codec.decode_actions(reply), chunk, rtol=0, atol=1e-9)


def test_node_mode_with_fan_layout_passes_normalized_values_unchanged(stats, embodiment):
    codec = OpenpiCodec(stats, load_layout("fan", embodiment), "node")
    chunk = np.linspace(-1, 1, 28).reshape(2, 14)
    assert codec.encode_actions(chunk)["actions"] is not None
    assert np.array_equal(codec.decode_actions({"actions": chunk}), chunk)
    server_side = OpenpiCodec(None, load_layout("fan", embodiment), "node")  # no statistics needed there
    assert np.array_equal(server_side.decode_observation({"state": chunk[0]})["state"], chunk[0])
    with pytest.raises(ValueError, match="statistics are needed"):
        OpenpiCodec(None, load_layout("aloha_delta", embodiment), "node")
    with pytest.raises(ValueError, match="statistics are needed"):
        OpenpiCodec(None, load_layout("fan", embodiment), "server")


def test_an_absolute_target_reply_decodes_to_the_targets_and_only_the_server_mode_takes_it(stats, embodiment):
    """openpi's ALOHA server replies joint targets in ALOHA space: the robot gets them back in FAN's units (the
    runtime makes each a delta on the tick it runs); a FAN chunk cannot be sent as targets, and there are no
    frozen statistics of targets for the node to normalize them with."""
    layout = load_layout("aloha", embodiment)
    codec = OpenpiCodec(stats, layout, "server")
    targets = np.random.default_rng(3).uniform(embodiment.lower_limits, embodiment.upper_limits, size=(3, 14))
    assert np.allclose(codec.decode_actions({"actions": layout.to_peer(targets)}), targets, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="replies absolute joint targets"):
        codec.encode_actions(np.zeros((2, 14)))
    with pytest.raises(ValueError, match="needs normalization 'server'"):
        OpenpiCodec(stats, layout, "node")


def test_bad_replies_and_observations_are_named_errors(stats, embodiment):
    codec = OpenpiCodec(stats, load_layout("aloha_delta", embodiment), "server")
    with pytest.raises(MissingKeyError, match="no 'actions'"):
        codec.decode_actions({"action": np.zeros((2, 14))})
    with pytest.raises(DimensionError, match=r"shape \(2, 7\)"):
        codec.decode_actions({"actions": np.zeros((2, 7))})
    with pytest.raises(NonFiniteError, match="NaN"):
        codec.decode_actions({"actions": np.full((2, 14), np.nan)})
    with pytest.raises(MissingKeyError, match="no 'state'"):
        codec.decode_observation({"images": {}})
    with pytest.raises(DimensionError, match="expected 14 values"):
        codec.decode_observation({"state": np.zeros(7)})
    frames = images()
    del frames["cam_front"]
    with pytest.raises(MissingKeyError, match="camera 'cam_front'"):
        codec.encode_observation(np.zeros(14), frames, "")
    with pytest.raises(NonFiniteError):
        codec.encode_actions(np.full((1, 14), np.inf))


def test_server_metadata_check(stats, embodiment):
    layout = load_layout("aloha", embodiment)
    good = {"fan_stats_fingerprint": stats.fingerprint, "fan_normalization": "server", "fan_layout": "aloha",
            "fan_layout_fingerprint": layout.fingerprint, "fan_action_space": "absolute"}
    check = lambda md, mode="server": check_server_metadata(md, stats_fingerprint=stats.fingerprint, normalization=mode, layout=layout)  # noqa: E731
    assert check(good) == ""
    # an openpi server need not state the rest, but the statistics and the action space it must
    assert check({"fan_stats_fingerprint": stats.fingerprint, "fan_action_space": "absolute"}) == ""
    assert "no 'fan_stats_fingerprint'" in check({})
    missing = check({"fan_stats_fingerprint": stats.fingerprint})
    assert "no 'fan_action_space'" in missing and "expects action_space 'absolute'" in missing
    mismatch = check({**good, "fan_action_space": "delta"})
    assert "replies 'delta' joint actions (fan_action_space)" in mismatch and "(parameter layout)" in mismatch
    assert "trained under sha256:other" in check({**good, "fan_stats_fingerprint": "sha256:other"})
    assert "mode 'server'" in check(good, mode="node")
    other = PeerLayout.identity(embodiment.names, embodiment.gripper_mask, dict(layout.cameras), "fan")
    assert "speaks layout 'fan'" in check({**good, "fan_layout": "fan", "fan_layout_fingerprint": other.fingerprint})


def test_the_observation_dict_is_exactly_openpis_written_out_by_hand(stats, embodiment):
    """Against a wire dict written by hand, not built with the codec's own functions: an error both ends shared
    (a dropped prompt, transposed images, a wrong camera key) would pass the round trips above."""
    codec = OpenpiCodec(stats, load_layout("fan", embodiment), "node")
    pixel = lambda r, g, b: [r, g, b]  # noqa: E731
    frames = {cam: np.array([[pixel(1 + k, 2 + k, 3 + k), pixel(4 + k, 5 + k, 6 + k)]], dtype=np.uint8)  # 1 x 2 HWC
              for k, cam in enumerate(("cam_head", "cam_front", "cam_left_wrist", "cam_right_wrist"))}
    wire = codec.encode_observation(np.asarray(stats.state.q01), frames, "press the button")
    expected = {
        "state": [-1.0] * 14,  # q01 is -1 in every dimension, exactly
        "images": {  # openpi's ALOHA keys, CHW: channel, row, column
            "cam_high": [[[1, 4]], [[2, 5]], [[3, 6]]],
            "cam_low": [[[2, 5]], [[3, 6]], [[4, 7]]],
            "cam_left_wrist": [[[3, 6]], [[4, 7]], [[5, 8]]],
            "cam_right_wrist": [[[4, 7]], [[5, 8]], [[6, 9]]],
        },
        "prompt": "press the button",
    }
    assert set(wire) == set(expected) and wire["prompt"] == expected["prompt"]
    assert wire["state"].tolist() == expected["state"]
    assert {k: v.tolist() for k, v in wire["images"].items()} == expected["images"]
    assert all(v.dtype == np.uint8 for v in wire["images"].values())
    # the server-normalizes mode sends the physical state itself
    physical = OpenpiCodec(stats, load_layout("fan", embodiment), "server").encode_observation(
        np.asarray(stats.state.q01), frames, "press the button")
    assert physical["state"].tolist() == [float(v) for v in stats.state.q01] and physical["prompt"] == "press the button"


# -- the edges the mutation run over wire.py found untested (bench/results/mutants.md) -------------------------

def test_replies_of_the_wrong_kind_shape_or_emptiness_are_refused_with_what_came(stats, embodiment):
    codec = OpenpiCodec(stats, load_layout("aloha_delta", embodiment), "server")
    with pytest.raises(MissingKeyError, match=r"^server reply has no 'actions' \(keys: \['action', 'x'\]\)$"):
        codec.decode_actions({"action": 1, "x": 2})
    with pytest.raises(MissingKeyError, match=r"^server reply has no 'actions' \(keys: list\)$"):
        codec.decode_actions([1, 2])
    for bad, kind in ((np.zeros((2, 14), dtype=bool), "bool"), (np.array([["a"] * 14]), "<U1"),
                      (np.zeros((2, 14), dtype=object), "object")):
        with pytest.raises(DimensionError, match=rf"^server reply 'actions' has dtype {kind}; expected real numbers$"):
            codec.decode_actions({"actions": bad})
    with pytest.raises(DimensionError, match=r"^server reply 'actions' has shape \(0, 14\); expected \(H, 14\)$"):
        codec.decode_actions({"actions": np.zeros((0, 14))})
    with pytest.raises(DimensionError, match=r"has shape \(2, 3, 14\)"):
        codec.decode_actions({"actions": np.zeros((2, 3, 14))})
    with pytest.raises(NonFiniteError, match=r"^server reply 'actions' holds NaN or Inf$"):
        codec.decode_actions({"actions": np.full((1, 14), np.inf)})
    one = codec.decode_actions({"actions": np.zeros(14, dtype=np.int64)})  # one step, integers: (1, 14) floats
    assert one.shape == (1, 14) and one.dtype == np.float64
    single = codec.decode_actions({"actions": np.zeros((1, 14))})
    np.testing.assert_array_equal(single, one)


def test_observations_are_refused_naming_the_field_and_other_keys_pass_through(stats, embodiment):
    layout = load_layout("aloha_delta", embodiment)
    codec = OpenpiCodec(stats, layout, "server")
    with pytest.raises(DimensionError, match=r"^observation must be a mapping, got list$"):
        codec.decode_observation([1])
    with pytest.raises(DimensionError, match=r"^observation 'state': expected 14 values, got shape \(2, 14\)$"):
        codec.decode_observation({"state": np.zeros((2, 14))})
    with pytest.raises(DimensionError, match=r"^observation 'state': expected 14 real numbers, got dtype bool$"):
        codec.decode_observation({"state": np.zeros(14, dtype=bool)})
    with pytest.raises(DimensionError, match=r"^observation 'state': expected 14 values, got list \("):
        codec.decode_observation({"state": [[1.0], [1.0, 2.0]] + [0.0] * 12})
    with pytest.raises(NonFiniteError, match="observation 'state'"):
        codec.decode_observation({"state": np.full(14, np.nan)})
    with pytest.raises(DimensionError, match=r"^observation 'images' must be a mapping of camera key -> image$"):
        codec.decode_observation({"state": np.zeros(14), "images": [1]})
    image = np.zeros((3, 2, 2), dtype=np.uint8)
    out = codec.decode_observation({"state": np.zeros(14), "prompt": "p", "extra": 7,
                                    "images": {"cam_high": image, "unknown_cam": image}})
    assert sorted(out) == ["extra", "images", "prompt", "state"] and out["extra"] == 7 and out["prompt"] == "p"
    assert sorted(out["images"]) == ["cam_head", "unknown_cam"]  # ours by name; a key the layout lacks as sent
    assert out["state"].shape == (14,) and out["state"].dtype == np.float64
    no_images = codec.decode_observation({"state": np.zeros(14)})
    assert no_images["images"] == {}


def test_the_robot_end_refuses_bad_images_states_and_chunks(stats, embodiment):
    codec = OpenpiCodec(stats, load_layout("aloha_delta", embodiment), "server")
    for shape, dtype in (((8, 6), np.uint8), ((8, 6, 4), np.uint8), ((8, 6, 3), np.float32), ((1, 8, 6, 3), np.uint8)):
        frames = images()
        frames["cam_head"] = np.zeros(shape, dtype=dtype)
        with pytest.raises(DimensionError, match=rf"^camera 'cam_head': expected an \(H, W, 3\) uint8 image, got "
                                                 rf"{re.escape(str(shape))} {np.dtype(dtype)}$"):
            codec.encode_observation(np.zeros(14), frames, "")
    with pytest.raises(DimensionError, match=r"^state: expected 14 values, got shape \(13,\)$"):
        codec.encode_observation(np.zeros(13), images(), "")
    wire = codec.encode_observation(np.zeros(14, dtype=np.int64), images(), 5)
    assert wire["state"].dtype == np.float64 and wire["prompt"] == "5"
    with pytest.raises(DimensionError, match=r"^policy output has shape \(14,\); expected \(H, 14\)$"):
        codec.encode_actions(np.zeros(14))
    with pytest.raises(DimensionError, match=r"^policy output has shape \(2, 13\); expected \(H, 14\)$"):
        codec.encode_actions(np.zeros((2, 13)))
    with pytest.raises(NonFiniteError, match="policy output"):
        codec.encode_actions(np.full((1, 14), np.nan))
    assert codec.encode_actions([[0] * 14])["actions"].dtype == np.float64
    absolute = OpenpiCodec(stats, load_layout("aloha", embodiment), "server")
    with pytest.raises(ConfigurationError, match=r"^layout 'aloha' replies absolute joint targets; a FAN chunk holds "
                                                 r"deltas to the states measured when each step runs, unknown here$"):
        absolute.encode_actions(np.zeros((1, 14)))


def test_a_codec_without_statistics_says_what_it_needs(embodiment):
    fan = load_layout("fan", embodiment)
    with pytest.raises(ConfigurationError, match=r"^normalization must be one of .* not 'both'$"):
        OpenpiCodec(None, fan, "both")
    with pytest.raises(ConfigurationError, match=r"^statistics are needed for normalization 'server' with layout 'fan'$"):
        OpenpiCodec(None, fan, "server")
    bare = OpenpiCodec(None, fan, "node")  # nothing to convert: the server side needs no statistics
    assert bare.fingerprint is None
    with pytest.raises(ConfigurationError, match=r"^the robot side needs the statistics to encode observations$"):
        bare.encode_observation(np.zeros(14), {}, "")


def test_server_metadata_refusals_say_exactly_why(stats, embodiment):
    layout = load_layout("aloha", embodiment)
    check = lambda md: check_server_metadata(md, stats_fingerprint=stats.fingerprint, normalization="server", layout=layout)  # noqa: E731
    assert check(None) == "server metadata is not a mapping (NoneType)"
    assert check({}) == ("server metadata has no 'fan_stats_fingerprint': it does not say which statistics its model "
                         "was trained under (openpi: set policy_metadata in the TrainConfig)")
    good = {"fan_stats_fingerprint": stats.fingerprint, "fan_action_space": "absolute"}
    assert check({**good, "fan_action_space": "delta"}) == (
        "server replies 'delta' joint actions (fan_action_space) but this node's layout 'aloha' has action_space "
        "'absolute' (parameter layout); reading one as the other is off by the joint positions")
    assert check({**good, "fan_layout_fingerprint": "sha256:x"}) == (
        f"server speaks layout '?' (sha256:x) but this node uses 'aloha' ({layout.fingerprint})")


def test_a_state_of_one_row_is_refused_and_non_finite_output_names_the_dimension(stats, embodiment):
    codec = OpenpiCodec(stats, load_layout("aloha_delta", embodiment), "server")
    with pytest.raises(DimensionError, match=r"^observation 'state': expected 14 values, got shape \(1, 14\)$"):
        codec.decode_observation({"state": np.zeros((1, 14))})  # 14 values, but not a vector
    chunk = np.zeros((2, 14))
    chunk[1, 3] = np.nan
    with pytest.raises(NonFiniteError, match=r"^policy output: non-finite value nan in dimension "):
        codec.encode_actions(chunk)
    assert check_server_metadata([1], stats_fingerprint=stats.fingerprint, normalization="server",
                                 layout=load_layout("aloha", embodiment)) == "server metadata is not a mapping (list)"


def test_a_codec_over_a_clamped_arm_s_statistics_warns_nothing(embodiment):
    """As the deploy pipeline: a control loop must not repeat the near-constant-dimension warning."""
    import warnings

    from fan_ros.core.statistics import compute_key_stats

    rng = np.random.default_rng(4)
    actions = np.zeros((200, 14))
    actions[:, 7:] = rng.uniform(0, 0.05, size=(200, 7))
    states = np.zeros((200, 14))
    states[:, 7:] = rng.uniform(-0.5, 0.5, size=(200, 7))
    stats = NormStats(compute_key_stats(actions, embodiment.names), compute_key_stats(states, embodiment.names), "FAN")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for mode in ("node", "server"):
            OpenpiCodec(stats, load_layout("aloha_delta", embodiment), mode)
