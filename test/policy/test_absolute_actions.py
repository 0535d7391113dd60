"""The policy node's runtime against a server that replies absolute joint targets, as openpi's ALOHA servers do
(use_delta_joint_actions: AbsoluteActions adds the state back, AlohaOutputs maps to ALOHA space). openpi itself
(jax) cannot be installed here, so the server is a real websocket server speaking openpi's protocol
(openpi_client's msgpack-numpy) whose outputs go through openpi's output transforms (core.openpi_transforms,
checked against openpi's published definitions in test/core/test_openpi_transforms.py).

The robot must execute each step at the target the server named, whatever the arm's position on the tick it
runs (the measured state moves between the observation and the step), and refuse a server that does not say
which action space it replies in or says the other one."""

from __future__ import annotations

import time

import numpy as np
import pytest

from fan_ros.config import load_layout
from fan_ros.core.openpi_transforms import OpenpiAloha
from fan_ros.core.stats_file import NormStats
from fan_ros.policy.remote import RemotePolicy
from fan_ros.policy.runtime import PolicyRuntime

from conftest import ROOT

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
#: what the model emits before openpi's output transforms: joints as deltas to the state it saw (in openpi's
#: internal, flipped space), grippers in its angular space; four steps
MODEL_CHUNK = np.array([[0.01 * (k + 1) * (-1) ** j for j in range(14)] for k in range(4)])
MODEL_CHUNK[:, [6, 13]] = 0.3


@pytest.fixture
def openpi_like_server(websocket_servers):
    """start(metadata) -> ws URL of a server replying what an openpi ALOHA server makes of MODEL_CHUNK."""
    from openpi_client import msgpack_numpy

    openpi = OpenpiAloha(adapt_to_pi=True, use_delta_joint_actions=True)
    seen = []

    def start(metadata: dict) -> str:
        def handler(websocket):
            packer = msgpack_numpy.Packer()
            websocket.send(packer.pack(metadata))
            for frame in websocket:
                observation = msgpack_numpy.unpackb(frame)
                seen.append(np.asarray(observation["state"], dtype=np.float64))
                actions = openpi.actions_out(MODEL_CHUNK, openpi.state_in(observation["state"]))
                websocket.send(packer.pack({"actions": actions, "server_timing": {"infer_ms": 0.1}}))

        return websocket_servers(handler)

    start.seen = seen
    return start


def run_ticks(url, embodiment, measured_per_tick, timeout=20.0):
    """Tick a runtime against the server: once to ask (it holds while the chunk is computed), then, when the reply
    is in, once per measurement. Returns ([(chunk step executed, decision)], the last hold reason)."""
    layout = load_layout("aloha", embodiment)
    runner = RemotePolicy(url, layout, "server", backoff_min_s=0.05, backoff_max_s=0.2)
    runtime = PolicyRuntime(runner, embodiment, expected=None, single_arm=False, replan_every=4)
    runtime.accept(NormStats.load(SAMPLE), "test")
    frames = {cam: np.zeros((6, 8, 3), dtype=np.uint8) for cam, _ in layout.cameras}
    deadline = time.monotonic() + timeout
    try:
        hold = ""
        while not runner.connection.round_trips and time.monotonic() < deadline:  # until one reply is in
            if not runner.pending:  # asks once connected and not refused
                hold = runtime.tick(measured_per_tick[0], images=lambda: frames).hold
            time.sleep(0.01)
        assert not runner.last_error, runner.last_error
        executed = []
        for measured in measured_per_tick:
            decision = runtime.tick(measured, images=lambda: frames)
            hold = decision.hold or hold
            if decision.acting:
                executed.append((runtime.chunk_step - 1, decision))
        return executed, hold
    finally:
        runner.close()


def test_absolute_targets_are_executed_as_targets_from_wherever_the_arm_is(openpi_like_server, embodiment):
    stats = NormStats.load(SAMPLE)
    layout = load_layout("aloha", embodiment)
    url = openpi_like_server({"fan_stats_fingerprint": stats.fingerprint, "fan_action_space": "absolute",
                              "fan_layout": "aloha", "fan_layout_fingerprint": layout.fingerprint})
    start = np.clip(np.array([0.1, 0.9, -1.0, 0.2, 0.3, -0.1, 0.04] * 2), embodiment.lower_limits, embodiment.upper_limits)
    drift = np.array([0.004, -0.003, 0.002, 0.0, 0.001, -0.002, 0.0] * 2)  # the arm moves between ticks
    measured = [start + k * drift for k in range(4)]
    executed, hold = run_ticks(url, embodiment, measured)
    # one tick passed while the chunk was computed; after its last step the runtime waits for the next chunk
    assert [step for step, _ in executed] == [1, 2, 3] and hold == "waiting for the policy's next chunk", hold
    sent = openpi_like_server.seen[0]
    assert np.allclose(sent, layout.to_peer(start), rtol=0, atol=1e-12)  # the observation, in ALOHA space
    openpi = OpenpiAloha(True, True)
    replied = layout.from_peer(openpi.actions_out(MODEL_CHUNK, openpi.state_in(sent)))  # FAN units: rad, metres
    for (step, decision), now in zip(executed, measured):
        # the command is the target itself: the delta was taken against this tick's measurement
        assert np.allclose(decision.targets, embodiment.within_limits(replied[step]), rtol=0, atol=1e-9), step
        assert np.allclose(decision.command.requested, embodiment.hybrid_action(replied[step], now), atol=1e-9)
    # read as deltas instead, step 0 would have gone to about twice the state: the bug this prevents
    assert np.max(np.abs(replied[0][:6] - start[:6])) < 0.05


@pytest.mark.parametrize("metadata_space, says", [
    (None, "no 'fan_action_space'"),
    ("delta", "replies 'delta' joint actions (fan_action_space)"),
])
def test_a_server_that_does_not_say_absolute_is_refused(openpi_like_server, embodiment, metadata_space, says):
    stats = NormStats.load(SAMPLE)
    metadata = {"fan_stats_fingerprint": stats.fingerprint}
    if metadata_space:
        metadata["fan_action_space"] = metadata_space
    url = openpi_like_server(metadata)
    start = np.clip(np.zeros(14), embodiment.lower_limits, embodiment.upper_limits)
    executed, hold = run_ticks(url, embodiment, [start], timeout=3.0)
    assert executed == [] and says in hold, hold
    assert openpi_like_server.seen == []  # nothing was asked of it


def test_a_server_trained_under_other_statistics_is_refused(openpi_like_server, embodiment):
    """A server whose metadata states another stats fingerprint than the statistics this node acts under: the
    runtime holds saying both fingerprints and never asks it for an action (make test-fast's guard of the refusal
    test/nodes/test_openpi_deploy.py checks end to end)."""
    stats = NormStats.load(SAMPLE)
    layout = load_layout("aloha", embodiment)
    other = "sha256:" + "1" * 64
    url = openpi_like_server({"fan_stats_fingerprint": other, "fan_action_space": "absolute",
                              "fan_layout": "aloha", "fan_layout_fingerprint": layout.fingerprint})
    start = np.clip(np.zeros(14), embodiment.lower_limits, embodiment.upper_limits)
    executed, hold = run_ticks(url, embodiment, [start], timeout=3.0)
    assert executed == [] and hold.startswith("refusing to act: policy server ws://"), hold
    assert f"server's model was trained under {other} but the statistics here are {stats.fingerprint}" in hold, hold
    assert openpi_like_server.seen == []  # nothing was asked of it
