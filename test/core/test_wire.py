"""core.wire: the robot's and the server's ends of openpi's observation/action dicts are mirror images, in
both normalization modes and under a non-identity layout; bad replies and observations are errors."""

import numpy as np
import pytest

from fan_ros.config import load_layout
from fan_ros.core.errors import DimensionError, MissingKeyError, NonFiniteError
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


@pytest.mark.parametrize("layout_name", ["fan", "aloha"])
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
        OpenpiCodec(None, load_layout("aloha", embodiment), "node")
    with pytest.raises(ValueError, match="statistics are needed"):
        OpenpiCodec(None, load_layout("fan", embodiment), "server")


def test_bad_replies_and_observations_are_named_errors(stats, embodiment):
    codec = OpenpiCodec(stats, load_layout("aloha", embodiment), "server")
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
            "fan_layout_fingerprint": layout.fingerprint}
    check = lambda md, mode="server": check_server_metadata(md, stats_fingerprint=stats.fingerprint, normalization=mode, layout=layout)  # noqa: E731
    assert check(good) == ""
    assert check({"fan_stats_fingerprint": stats.fingerprint}) == ""  # an openpi server need not state the rest
    assert "no 'fan_stats_fingerprint'" in check({})
    assert "trained under sha256:other" in check({**good, "fan_stats_fingerprint": "sha256:other"})
    assert "mode 'server'" in check(good, mode="node")
    other = PeerLayout.identity(embodiment.names, embodiment.gripper_mask, dict(layout.cameras), "fan")
    assert "speaks layout 'fan'" in check({**good, "fan_layout": "fan", "fan_layout_fingerprint": other.fingerprint})
