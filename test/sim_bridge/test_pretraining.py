"""The pretraining mixture: generic motions whose experts do what they say under the simulated teleoperator's
hand, disjoint from the benchmark (no benchmark task, scene or object), and a cached pretrained base that a
fine-tuned policy starts from exactly."""

from __future__ import annotations

import numpy as np
import pytest

from sim_bridge.pretraining import PRETRAINING_TASKS
from sim_bridge.scenes import SCENES
from sim_bridge.tasks import TASKS, expert_controller, get_task, rollout
from sim_bridge.teleoperator import TeleoperatedExpert



@pytest.mark.parametrize("name", sorted(PRETRAINING_TASKS))
def test_each_pretraining_expert_does_its_motion_through_the_teleoperators_hand(world, name):
    task = get_task(name)
    scores = [rollout(world, task, seed, TeleoperatedExpert(expert_controller(task, world), single_arm=task.single_arm,
                                                            seed=seed))[0] for seed in range(300, 303)]
    assert np.mean(scores) >= 65, scores  # pt_push misses about 1 seed in 20; the rest score 100


def test_the_mixture_is_disjoint_from_the_benchmark():
    benchmark_objects = {o.urdf for t in TASKS.values() for o in SCENES[t.scene]} - {"cube.urdf"}
    for name, cls in PRETRAINING_TASKS.items():
        assert name not in TASKS and cls.scene not in {t.scene for t in TASKS.values()}
        assert not {o.urdf for o in SCENES[cls.scene]} & benchmark_objects
    kinds = {cls.single_arm for cls in PRETRAINING_TASKS.values()}
    assert kinds == {True, False}  # single-arm and bimanual motions, as the streams have


def test_the_pretrained_base_is_cached_carries_its_own_statistics_and_seeds_fine_tuning(tmp_path, embodiment):
    import torch

    from fan_ros.core.stats_file import NormStats
    from fan_ros.policy.checkpoint import load_metadata
    from fan_ros.policy.train import Learner, TrainConfig
    from fan_ros.study.pretrain import PRETRAINING_STATS_FILE, PretrainConfig, load_base_weights, pretrained_base
    from fan_ros.study.runner import study_observation_spec

    spec = study_observation_spec()
    assert set(PRETRAINING_TASKS) <= set(spec.tasks)  # the base and its fine-tuned copies read one layout
    train = TrainConfig(head="flow", chunk=4, hidden=32, layers=1, steps=0, ema_decay=0.9)
    pretrain = PretrainConfig(episodes=1, steps=20)
    lines: list[str] = []
    base = pretrained_base(tmp_path, pretrain, train, 0, spec, embodiment, log=lines.append)
    assert any("pretrained base" in line for line in lines)
    meta = load_metadata(base)
    stats = NormStats.load(base / PRETRAINING_STATS_FILE)
    assert meta.fingerprint == stats.fingerprint and sorted(meta.tasks) == sorted(PRETRAINING_TASKS)
    assert meta.training["pretraining"]["steps"] == 20
    again: list[str] = []
    assert pretrained_base(tmp_path, pretrain, train, 0, spec, embodiment, log=again.append) == base and not again
    assert pretrained_base(tmp_path, pretrain, train, 1, spec, embodiment, log=again.append) != base  # per seed
    weights = load_base_weights(base)
    tuned = Learner(spec, TrainConfig(head="flow", chunk=4, hidden=32, layers=1, steps=0, seed=5), init=weights)
    assert all(torch.equal(weights[k], v) for k, v in tuned.model.state_dict().items())
