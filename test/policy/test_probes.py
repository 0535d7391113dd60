"""Held-out probes (fan_ros.policy.probes) measure without disturbing: the training they watch is exactly the
training without them, they come at the steps asked for (once per boundary of a fit in pieces), each task is
measured under the statistics the stage trains it under, and a probe's flow noise is fixed by (seed, task)."""

from __future__ import annotations

import time

import numpy as np
import pytest
import torch

from fan_ros.core.protocols import Episode, ProtocolPlanner
from fan_ros.policy.continual import ContinualTrainer
from fan_ros.policy.features import ObservationSpec, episode_arrays
from fan_ros.policy.probes import HeldoutProbe, probe_seed
from fan_ros.policy.train import Learner, TrainConfig

NAMES = [f"{arm}_{j}" for arm in ("left", "right") for j in (*(f"joint{i}" for i in range(1, 7)), "gripper")]
CONFIG = TrainConfig(head="flow", chunk=2, hidden=16, layers=1, steps=30, batch_size=8, ema_decay=0.9, seed=4)


def _episodes(task, n, scale, offset, seed):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        states = rng.uniform(-1, 1, size=(12, 14))
        out.append(Episode(task, offset + scale * np.tanh(states[:, ::-1]), states, f"{task}-{i}"))
    return out


def _arrays(episodes):
    stats = ProtocolPlanner("ANS-I", [episodes], NAMES, NAMES).plan(1).train
    return stats, episode_arrays(episodes, stats, ObservationSpec(14), CONFIG.chunk)


def test_probes_come_at_the_asked_steps_and_leave_the_training_as_it_was():
    stats, arrays = _arrays(_episodes("a", 3, 0.5, 0.1, 0))
    plain = Learner(ObservationSpec(14), CONFIG)
    plain.fit(arrays, 35)
    probed = Learner(ObservationSpec(14), CONFIG)
    steps, losses = [], []

    def probe(step):
        steps.append(step)
        losses.append(probed.heldout_loss(arrays, 7))

    probed.fit(arrays, 35, probe=probe, probe_every=10)
    assert steps == [0, 10, 20, 30, 35]
    assert np.isfinite(losses).all() and losses[-1] < losses[0]
    for a, b in zip(plain.training_state()["model"].values(), probed.training_state()["model"].values()):
        assert torch.equal(a, b)
    assert torch.equal(plain.generator.get_state(), probed.generator.get_state())
    assert plain.rng.bit_generator.state == probed.rng.bit_generator.state
    # a fit in pieces probes on the schedule's steps, each boundary once
    pieces = Learner(ObservationSpec(14), CONFIG)
    steps.clear()
    pieces.fit(arrays, 20, schedule=(0, 35), probe=steps.append, probe_every=10)
    pieces.fit(arrays, 15, schedule=(20, 35), probe=steps.append, probe_every=10)
    assert steps == [0, 10, 20, 30, 35]
    steps.clear()
    Learner(ObservationSpec(14), CONFIG).fit(arrays, 35, probe=steps.append, probe_every=0)
    assert steps == []


def test_the_probes_time_is_not_training_time():
    _, arrays = _arrays(_episodes("a", 3, 0.5, 0.1, 0))
    fit = Learner(ObservationSpec(14), CONFIG).fit(arrays, 10, probe=lambda step: time.sleep(0.3), probe_every=2)
    assert fit.probe_seconds >= 6 * 0.3 and fit.seconds < fit.probe_seconds  # 0, 2, .., 10: six probes


def test_a_probes_noise_is_fixed_by_seed_and_task():
    _, arrays = _arrays(_episodes("a", 3, 0.5, 0.1, 0))
    learner = Learner(ObservationSpec(14), CONFIG)
    state = learner.generator.get_state()
    assert learner.heldout_loss(arrays, 1) == learner.heldout_loss(arrays, 1) != learner.heldout_loss(arrays, 2)
    assert torch.equal(learner.generator.get_state(), state)
    assert probe_seed(0, "a") == probe_seed(0, "a") and len({probe_seed(0, "a"), probe_seed(1, "a"),
                                                              probe_seed(0, "b")}) == 3
    with pytest.raises(ValueError, match="at least one episode"):
        HeldoutProbe({"a": []}, ObservationSpec(14), 2, 0)


@pytest.mark.parametrize("protocol", ["ANS-I", "ANS-IV"])
def test_each_stage_probes_every_task_seen_under_the_statistics_it_trains_it_under(protocol):
    tasks = [_episodes("a", 5, 0.5, 0.1, 0), _episodes("b", 5, 0.2, -0.3, 1)]
    heldout = [_episodes("a", 2, 0.5, 0.1, 10), _episodes("b", 2, 0.2, -0.3, 11)]
    planner = ProtocolPlanner(protocol, tasks, NAMES, NAMES, seed=4)
    trainer = ContinualTrainer(planner, ObservationSpec(14), CONFIG, seed=4, heldout=heldout, probe_every=10)
    first = trainer.train_stage(1)
    assert [(p["stage"], p["step"], p["task"]) for p in first.probes] == [(1, s, "a") for s in (0, 10, 20, 30)]
    second = trainer.train_stage(2)
    assert [(p["step"], p["task"]) for p in second.probes] == [(s, t) for s in (0, 10, 20, 30) for t in "ab"]
    plan = planner.plan(2)
    # the stage's last probes are the final weights' losses: earlier task under its replay statistics, the
    # current one under the training statistics, each with its own fixed noise
    probe = HeldoutProbe({"a": heldout[0], "b": heldout[1]}, ObservationSpec(14), CONFIG.chunk, 4)
    final = {p["task"]: p["heldout_loss"] for p in second.probes if p["step"] == 30}
    assert final["a"] == trainer.learner.heldout_loss(probe.arrays("a", plan.replay[0]), probe_seed(4, "a"))
    assert final["b"] == trainer.learner.heldout_loss(probe.arrays("b", plan.train), probe_seed(4, "b"))
    # stage 2 starts from stage 1's weights: task a's first probe repeats its last unless its statistics changed
    changed = plan.replay[0].fingerprint != planner.plan(1).train.fingerprint
    assert changed == (protocol == "ANS-IV")
    start, end = second.probes[0]["heldout_loss"], first.probes[-1]["heldout_loss"]
    assert (start != end) if changed else (start == end)
