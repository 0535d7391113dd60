"""`fan_ros serve` of a perception policy, the README's train -> serve example: its observation has context features
(tool-centre-point and object poses, the episode phase), which travel in the openpi request under `context`, as the
server's metadata `fan_context` says. Spoken to with the real openpi-client and the policy node's own client
(RemotePolicy through PolicyRuntime); a request without the context is answered with an error naming the key."""

from __future__ import annotations

import time

import numpy as np
import pytest
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from conftest import ROOT, run_fan_ros

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


@pytest.fixture(scope="module")
def stats():
    from fan_ros.core.stats_file import NormStats

    return NormStats.load(SAMPLE)


@pytest.fixture(scope="module")
def readme_policies(tmp_path_factory):
    """The README's session, smaller: `fan_ros sim demos --task press_button -n 3` then `fan_ros train` (the
    default head, a perception policy) for 50 steps; beside it a deterministic MLP head on the same demos, whose
    served chunk can be compared with the checkpoint run in process. -> (demos bag, flow policy, mlp policy)"""
    build = tmp_path_factory.mktemp("readme")
    code, _, err = run_fan_ros("sim", "demos", "--task", "press_button", "-n", "3", "-o", build / "demos", timeout=300)
    assert code == 0, err
    bag = build / "demos" / "press_button.mcap"
    policies = {}
    for name, extra in (("pb", ()), ("pb_mlp", ("--head", "mlp", "--hidden", "32", "--layers", "1"))):
        code, stdout, err = run_fan_ros("train", bag, "--stats", SAMPLE, "-o", build / "policies" / name,
                                        "--steps", "50", *extra, timeout=300)
        assert code == 0, err
        assert "observation 83 dims" in stdout, stdout  # 14 state + 59 context + 10 task one-hot
        policies[name] = build / "policies" / name
    return bag, policies["pb"], policies["pb_mlp"]


@pytest.fixture(scope="module")
def demo_episode(readme_policies):
    from fan_ros.config import load_embodiment
    from fan_ros.demos.load import load_demos

    episode = load_demos(readme_policies[0], load_embodiment())[0]
    assert episode.context is not None and episode.context.shape[1] == 59
    return episode


def request(stats, episode, step: int, **extra) -> dict:
    """The episode's observation at `step` as the wire carries it in normalization 'node' (the robot normalizes)."""
    state = stats.normalizer("state", warn=False).normalize(episode.states[step])
    return {"state": state, "prompt": "press_button", **extra}


def test_the_readme_train_then_serve_example_answers_openpi_client(fan_serve, readme_policies, demo_episode, stats):
    from fan_ros.policy.context import CONTEXT_LAYOUT

    server = fan_serve(readme_policies[1])
    startup = server.log.read_text()
    assert ("fan_ros serve: the policy sees 59 context features: every request carries 'context' (59,), the row "
            "fan_ros.policy.context.context_row builds from the tcp poses, the objects (button) and the phase over "
            "5.5 s; metadata 'fan_context' describes it") in startup, startup
    client = WebsocketClientPolicy(host=server.url)
    needs = client.get_server_metadata()["fan_context"]
    assert (needs["key"], needs["dim"], needs["layout"], needs["objects"], needs["horizon_s"], needs["frame"]) == (
        "context", 59, CONTEXT_LAYOUT, ["button"], 5.5, "world")
    for step in (0, len(demo_episode.states) // 2, len(demo_episode.states) - 1):
        reply = client.infer(request(stats, demo_episode, step, context=demo_episode.context[step]))
        assert reply["actions"].shape == (8, 14) and np.all(np.isfinite(reply["actions"])), step
    assert server.healthy()


def test_a_policy_without_context_says_so_in_its_metadata(fan_serve, tmp_path, stats):
    from conftest import make_mlp_checkpoint

    server = fan_serve(make_mlp_checkpoint(tmp_path / "state_only", stats.fingerprint))
    assert WebsocketClientPolicy(host=server.url).get_server_metadata()["fan_context"] is None
    assert "context features" not in server.log.read_text()


def test_the_served_chunk_is_the_checkpoint_run_in_process_on_the_context_sent(fan_serve, readme_policies,
                                                                               demo_episode, stats):
    from fan_ros.policy.backends import make_backend

    checkpoint = readme_policies[2]
    server = fan_serve(checkpoint)
    client = WebsocketClientPolicy(host=server.url)
    local = make_backend("torch", checkpoint=str(checkpoint))
    observation = request(stats, demo_episode, 10, context=demo_episode.context[10])
    served = client.infer(observation)["actions"]
    assert np.allclose(served, local.infer({**observation, "task": "press_button"}), rtol=0, atol=1e-6)
    moved = demo_episode.context[10].copy()
    moved[-1] = 1.0  # the episode's end instead of its start: the model sees it
    assert not np.allclose(client.infer({**observation, "context": moved})["actions"], served, atol=1e-4)


def test_a_request_without_or_with_a_bad_context_gets_an_error_naming_the_key(fan_serve, readme_policies,
                                                                               demo_episode, stats):
    server = fan_serve(readme_policies[1])
    row = demo_episode.context[0]
    nan_row = row.copy()
    nan_row[3] = np.nan
    for extra, says in (({}, "observation has no 'context' (keys: ['prompt', 'state']): this policy needs 59 context "
                             "features"),
                        ({"context": row[:58]}, "observation 'context': expected 59 context features, got shape (58,)"),
                        ({"context": nan_row}, "non-finite value nan in dimension 'context[3]'"),
                        ({"context": np.array(["x"] * 59)}, "observation 'context': expected 59 real numbers")):
        client = WebsocketClientPolicy(host=server.url)  # an error closes the connection, as openpi's server does
        with pytest.raises(RuntimeError, match="Error in inference server") as error:
            client.infer(request(stats, demo_episode, 0, **extra))
        assert says in str(error.value) and "Traceback" not in str(error.value), error.value
        assert server.proc.poll() is None and server.healthy()  # the server keeps serving
    reply = WebsocketClientPolicy(host=server.url).infer(request(stats, demo_episode, 0, context=row))
    assert reply["actions"].shape == (8, 14)


def _runtime(url, embodiment, stats, perceived):
    from fan_ros.config import load_layout
    from fan_ros.policy.remote import RemotePolicy
    from fan_ros.policy.runtime import PolicyRuntime

    runner = RemotePolicy(url, load_layout("fan", embodiment), "node", perceived=perceived, backoff_min_s=0.05,
                          backoff_max_s=0.2)
    runtime = PolicyRuntime(runner, embodiment, expected=None, single_arm=True, replan_every=4)
    runtime.accept(stats, "test")
    return runner, runtime


def _tick_until(runtime, runner, measured, context, done, timeout=30.0):
    # the fan layout's wire carries its four cameras whatever the model sees (this one sees none)
    frames = {camera: np.zeros((6, 8, 3), dtype=np.uint8) for camera in runner.cameras}
    deadline = time.monotonic() + timeout
    decision = None
    while time.monotonic() < deadline:
        decision = runtime.tick(measured, images=lambda: frames, context=context)
        if done(decision):
            return decision
        time.sleep(0.02)
    raise AssertionError(f"timed out; last hold: {decision.hold if decision else None!r}, server error "
                         f"{runner.connection.last_error!r}, request error {runner.last_error!r}, round trips "
                         f"{list(runner.connection.round_trips)}")


def test_the_policy_nodes_openpi_client_sends_its_perceived_context(fan_serve, readme_policies, demo_episode,
                                                                     stats, embodiment):
    from fan_ros.policy.context import PerceivedContext

    server = fan_serve(readme_policies[1])
    measured = demo_episode.states[0]
    rows = []

    def context():
        rows.append(demo_episode.context[0])
        return demo_episode.context[0]

    runner, runtime = _runtime(server.url, embodiment, stats, PerceivedContext(["button"], 5.5, 0.2))
    try:
        acting = _tick_until(runtime, runner, measured, context, lambda d: d.acting)
        assert acting.normalized.shape == (14,) and np.all(np.isfinite(acting.normalized)) and rows
        assert runner.status()["server_context_dim"] == 59 and runner.errors == 0
    finally:
        runner.close()


@pytest.mark.parametrize("perceived, says", [
    (None, "the server's policy needs 59 context features under 'context' (tcp and object poses ['button'], the phase "
           "over 5.5 s: metadata 'fan_context') but this node sends none: set parameters perception_objects and "
           "horizon_s"),
    ((["cup"], 5.5), "the server's policy sees the objects ['button'] in this slot order, but parameter "
                     "perception_objects is ['cup']"),
    ((["button"], 9.0), "the server's policy counts the episode phase over 5.5 s, but parameter horizon_s is 9 s"),
])
def test_the_policy_node_refuses_a_context_server_it_cannot_feed(fan_serve, readme_policies, demo_episode, stats,
                                                                 embodiment, perceived, says):
    from fan_ros.policy.context import PerceivedContext

    server = fan_serve(readme_policies[1])
    runner, runtime = _runtime(server.url, embodiment, stats,
                               None if perceived is None else PerceivedContext(*perceived, 0.2))
    try:
        hold = _tick_until(runtime, runner, demo_episode.states[0], lambda: demo_episode.context[0],
                           lambda d: says in d.hold).hold
        assert hold.startswith(f"refusing to act: policy server {server.url}: "), hold
        assert not runner.connection.round_trips  # nothing was asked of the server
    finally:
        runner.close()
