"""`fan_ros serve` as a real process, spoken to with the real openpi-client: metadata with the fingerprint,
actions equal to the model run in-process (both normalization modes, FAN and ALOHA layouts), GET /healthz,
errors as a text frame, refused configurations."""

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from conftest import ROOT, make_mlp_checkpoint, run_fan_ros

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


@pytest.fixture(scope="module")
def stats():
    from fan_ros.core.stats_file import NormStats

    return NormStats.load(SAMPLE)


@pytest.fixture(scope="module")
def mlp(tmp_path_factory, stats):
    return make_mlp_checkpoint(tmp_path_factory.mktemp("serve") / "mlp", stats.fingerprint)


def observation(state, size=(3, 16, 16)):
    cams = ("cam_high", "cam_low", "cam_left_wrist", "cam_right_wrist")
    return {"state": state, "images": {c: np.zeros(size, np.uint8) for c in cams}, "prompt": "press_button"}


def local_chunk(checkpoint, normalized_state):
    from fan_ros.policy.backends import make_backend

    return make_backend("torch", checkpoint=str(checkpoint)).infer({"state": normalized_state})


def test_node_mode_serves_the_models_own_chunk(fan_serve, mlp, stats):
    server = fan_serve(mlp)
    client = WebsocketClientPolicy(host=server.url)
    meta = client.get_server_metadata()
    assert meta["fan_stats_fingerprint"] == stats.fingerprint
    assert (meta["fan_normalization"], meta["fan_layout"], meta["action_horizon"], meta["action_dim"]) == ("node", "fan", 4, 14)
    normalized = np.linspace(-0.9, 0.9, 14)
    reply = client.infer(observation(normalized))
    assert reply["actions"].shape == (4, 14)
    assert np.allclose(reply["actions"], local_chunk(mlp, normalized), rtol=0, atol=1e-6)
    assert reply["server_timing"]["infer_ms"] > 0
    assert server.healthy()


def test_server_mode_with_the_aloha_layout_speaks_physical_peer_values(fan_serve, mlp, stats, embodiment):
    from fan_ros.config import load_layout

    layout = load_layout("aloha_delta", embodiment)
    server = fan_serve(mlp, "--normalization", "server", "--stats", str(SAMPLE), "--layout", "aloha_delta")
    client = WebsocketClientPolicy(host=server.url)
    meta = client.get_server_metadata()
    assert (meta["fan_normalization"], meta["fan_layout"], meta["fan_layout_fingerprint"], meta["fan_action_space"]) == (
        "server", "aloha_delta", layout.fingerprint, "delta")
    physical = 0.5 * (embodiment.lower_limits + embodiment.upper_limits)
    reply = client.infer(observation(layout.to_peer(physical)))
    fan_chunk = local_chunk(mlp, stats.normalizer("state", warn=False).normalize(physical))
    expected = layout.to_peer(stats.normalizer("action", warn=False).denormalize(fan_chunk))
    assert np.allclose(reply["actions"], expected, rtol=0, atol=1e-6)


def test_a_bad_observation_comes_back_as_a_text_frame_and_the_server_keeps_serving(fan_serve, mlp):
    server = fan_serve(mlp)
    client = WebsocketClientPolicy(host=server.url)
    with pytest.raises(RuntimeError, match="observation has no 'state'"):
        client.infer({"images": {}})
    assert server.proc.poll() is None and server.healthy()
    again = WebsocketClientPolicy(host=server.url)  # a new connection is served as before
    assert again.infer(observation(np.zeros(14)))["actions"].shape == (4, 14)


def test_a_policy_with_an_image_encoder_is_served_from_openpi_frames(fan_serve, vision_checkpoint):
    """openpi sends CHW frames under its camera keys (cam_high = our cam_head); the encoder gets them as ours."""
    server = fan_serve(vision_checkpoint)
    client = WebsocketClientPolicy(host=server.url)
    rng = np.random.default_rng(1)
    frames = {c: rng.integers(0, 256, (3, 48, 48), dtype=np.uint8) for c in ("cam_high", "cam_right_wrist")}
    reply = client.infer({"state": np.zeros(14), "images": frames, "prompt": "press_button"})
    assert reply["actions"].shape == (8, 14) and np.all(np.isfinite(reply["actions"]))
    with pytest.raises(RuntimeError, match="cam_right_wrist"):
        client.infer({"state": np.zeros(14), "images": {"cam_high": frames["cam_high"]}, "prompt": "press_button"})


def test_refused_configurations(mlp, tmp_path, stats):
    from fan_ros.core.stats_file import NormStats

    other = NormStats(stats.action.expanded(2.5), stats.state, "FAN-exp", {"derived_from": stats.fingerprint})
    other_path = other.save(tmp_path / "other.json")
    code, _, err = run_fan_ros("serve", mlp, "--normalization", "server", "--stats", other_path, "--port", "0")
    assert code == 2 and "refusing to mix coordinate systems" in err and other.fingerprint in err
    code, _, err = run_fan_ros("serve", mlp, "--normalization", "server", "--port", "0")
    assert code == 2 and "needs --stats" in err
    code, _, err = run_fan_ros("serve", mlp, "--layout", "aloha_delta", "--port", "0")
    assert code == 2 and "needs --stats" in err
    # openpi's own ALOHA layout replies joint targets, which a fan_ros model's deltas cannot be turned into
    code, _, err = run_fan_ros("serve", mlp, "--normalization", "server", "--stats", SAMPLE, "--layout", "aloha", "--port", "0")
    assert code == 2 and "action_space is 'absolute'" in err and "aloha_delta" in err
    code, _, err = run_fan_ros("serve", tmp_path / "nothing", "--port", "0")
    assert code == 2 and "metadata.json" in err


def test_edited_or_unbounded_checkpoints_are_refused_on_load(mlp, tmp_path, stats):
    """Editing only metadata.json's fingerprint made `serve --stats other.json` serve the model under other
    statistics; a metadata.json asking for 1e8 flow integration steps made every request hang. Both are refused
    on load with one line naming the file."""
    import json
    import shutil

    from fan_ros.core.stats_file import NormStats

    other = NormStats(stats.action.expanded(2.5), stats.state, "FAN-exp", {"derived_from": stats.fingerprint})
    other_path = other.save(tmp_path / "other.json")
    forged = tmp_path / "forged"
    shutil.copytree(mlp, forged)
    meta = json.loads((forged / "metadata.json").read_text())
    (forged / "metadata.json").write_text(json.dumps({**meta, "fingerprint": other.fingerprint}))
    code, _, err = run_fan_ros("serve", forged, "--normalization", "server", "--stats", other_path, "--port", "0")
    assert code == 2 and "the checkpoint was edited" in err and stats.fingerprint in err and "Traceback" not in err, err
    for edit, message in (({"integration_steps": 100_000_000, "kind": "flow"}, "integration_steps = 100000000"),
                          ({"hidden": 200_000}, "hidden = 200000"), ({"chunk": -4}, "chunk = -4"),
                          ({"kind": "transformer"}, "unknown model kind 'transformer'")):
        bad = tmp_path / f"bad_{len(list(tmp_path.iterdir()))}"
        shutil.copytree(mlp, bad)
        (bad / "metadata.json").write_text(json.dumps({**meta, "model": {**meta["model"], **edit}}))
        code, _, err = run_fan_ros("serve", bad, "--port", "0")
        assert code == 2 and message in err and "metadata.json" in err and "Traceback" not in err, err


def test_errors_reach_the_client_as_one_line_without_traceback_or_paths(fan_serve, mlp):
    import websockets.sync.client as ws

    server = fan_serve(mlp)
    with ws.connect(server.url, max_size=None) as conn:
        conn.recv()  # the metadata
        from openpi_client import msgpack_numpy

        conn.send(msgpack_numpy.Packer().pack({"images": {}}))
        reply = conn.recv()
    assert isinstance(reply, str) and "\n" not in reply and reply.startswith("error: ")
    assert "state" in reply and "Traceback" not in reply and str(ROOT) not in reply and ".py" not in reply


def test_an_oversized_frame_is_refused_before_it_is_read_and_others_are_still_served(fan_serve, mlp):
    import websockets
    import websockets.sync.client as ws
    from openpi_client import msgpack_numpy

    from fan_ros.policy.serving import MAX_FRAME_BYTES, REQUEST_OVERHEAD_BYTES

    server = fan_serve(mlp)
    limit = REQUEST_OVERHEAD_BYTES + 4 * MAX_FRAME_BYTES  # the fan layout's four cameras at 640 x 480
    huge = {"state": np.zeros(14), "images": {"cam_high": np.zeros(limit + 1, np.uint8)}, "prompt": "x"}
    with ws.connect(server.url, max_size=None) as conn:
        conn.recv()
        conn.send(msgpack_numpy.Packer().pack(huge))
        with pytest.raises(websockets.ConnectionClosed) as closed:
            conn.recv()
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1009  # message too big
    normal = WebsocketClientPolicy(host=server.url)  # full-size frames of every camera still pass
    assert normal.infer(observation(np.zeros(14), size=(3, 480, 640)))["actions"].shape == (4, 14)
    assert server.healthy()


def test_serve_binds_this_machine_only_by_default_and_warns_when_opened(tmp_path, mlp):
    import subprocess
    import sys

    import re

    code, _, err = run_fan_ros("serve", mlp, "--port", "70000")
    assert code == 2 and "--port" in err and "Traceback" not in err
    for host, warned in (("127.0.0.1", False), ("0.0.0.0", True)):
        argv = [sys.executable, "-m", "fan_ros.cli.main", "serve", str(mlp), "--port", "0"]  # any free port, printed
        if host != "127.0.0.1":
            argv += ["--host", host]
        proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            line = proc.stdout.readline()
            found = re.search(rf"ws://{re.escape(host)}:(\d+) ", line)
            assert found and int(found.group(1)) > 0, line
            port = int(found.group(1))
            # a second server on the same port: one line, exit 2
            code, _, err = run_fan_ros("serve", mlp, "--port", port, *(["--host", host] if host != "127.0.0.1" else []))
            assert code == 2 and "cannot listen" in err and "Traceback" not in err, err
        finally:
            proc.terminate()
            _, stderr = proc.communicate(timeout=30)
        assert ("warning: listening on 0.0.0.0" in stderr) == warned, stderr


def test_only_loopback_peers_skip_the_api_key():
    from fan_ros.policy.serving import is_loopback

    assert is_loopback(("127.0.0.1", 5)) and is_loopback(("::1", 5, 0, 0)) and is_loopback("localhost")
    assert not is_loopback(("192.168.1.20", 5)) and not is_loopback(("10.0.0.1", 5)) and not is_loopback("garbage")
    assert not is_loopback("0.0.0.0")  # every interface


def _local_address() -> str | None:
    """This machine's own non-loopback IPv4 address, if it has one (no packet is sent)."""
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("10.254.254.254", 1))
            address = s.getsockname()[0]
        except OSError:
            return None
    return None if address.startswith("127.") else address


#: Set (to NETNS_PEER_ADDRESS) only for the run inside a network namespace of its own, below.
PEER_ADDRESS_VARIABLE = "FAN_ROS_TEST_PEER_ADDRESS"
#: The namespace's non-loopback address (RFC 2544's benchmarking range: never anyone's real peer).
NETNS_PEER_ADDRESS = "198.18.0.1"


def test_clients_from_other_addresses_need_the_api_key(fan_serve, mlp):
    address = os.environ.get(PEER_ADDRESS_VARIABLE) or _local_address()
    if address is None:  # (the namespace test below still checks it, where user namespaces exist)
        pytest.skip("this machine has no non-loopback address to connect from")
    server = fan_serve(mlp, "--host", "0.0.0.0", "--api-key", "s3cret")
    # through the machine's own network address the peer is not loopback: the key is asked for
    url = f"ws://{address}:{server.port}"
    from websockets.exceptions import InvalidStatus

    with pytest.raises(InvalidStatus, match="401"):
        WebsocketClientPolicy(host=url)
    with pytest.raises(InvalidStatus, match="401"):
        WebsocketClientPolicy(host=url, api_key="wrong")
    keyed = WebsocketClientPolicy(host=url, api_key="s3cret")
    assert keyed.infer(observation(np.zeros(14)))["actions"].shape == (4, 14)
    assert WebsocketClientPolicy(host=server.url).get_server_metadata()["fan_layout"] == "fan"  # loopback: no key


def test_the_api_key_is_asked_of_a_peer_in_a_network_namespace_of_its_own():
    """The test above, run where the peer's address is known to be non-loopback whatever the machine's network:
    in a private (user + network) namespace whose loopback device also carries NETNS_PEER_ADDRESS, so the server
    and the client meet on an address that is not 127.x (a machine with no network at all skips the test above)."""
    unshare = shutil.which("unshare")
    if unshare is None or subprocess.run([unshare, "-rn", "true"], capture_output=True).returncode != 0:
        pytest.skip("no user network namespaces here (unshare -rn); the api-key test used the machine's address")
    test = f"{__file__}::test_clients_from_other_addresses_need_the_api_key"
    script = (f"ip link set lo up && ip addr add {NETNS_PEER_ADDRESS}/32 dev lo && "
              f"exec {sys.executable} -m pytest -q -p no:cacheprovider -n 0 -rs {test}")
    proc = subprocess.run([unshare, "-rn", "bash", "-c", script], cwd=ROOT, capture_output=True, text=True, timeout=280,
                          env={**os.environ, PEER_ADDRESS_VARIABLE: NETNS_PEER_ADDRESS})
    assert proc.returncode == 0 and "1 passed" in proc.stdout and "skipped" not in proc.stdout, proc.stdout[-3000:] + proc.stderr[-2000:]
