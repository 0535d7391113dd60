"""The action heads learn, the checkpoint carries the observation spec, and the continual trainer draws
batches and normalizes data exactly as the paper's experience-replay setup."""

import numpy as np
import pytest
import torch

from fan_ros.core.protocols import Episode, Protocol, ProtocolPlanner
from fan_ros.policy.backends import TorchBackend
from fan_ros.policy.checkpoint import load_metadata
from fan_ros.policy.continual import ContinualTrainer
from fan_ros.policy.features import ObservationSpec, chunk_targets, encode_observations, episode_arrays
from fan_ros.policy.models import FlowMatchingPolicy, build_model
from fan_ros.policy.train import Learner, TrainConfig, train_bc
from fan_ros.core.errors import DimensionError

NAMES = [f"{arm}_{j}" for arm in ("left", "right") for j in (*(f"joint{i}" for i in range(1, 7)), "gripper")]


def _episodes(task, n, scale, offset, seed, context_dim=0):
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        states = rng.uniform(-1, 1, size=(30, 14))
        actions = offset + scale * np.tanh(states @ np.eye(14)[::-1])  # a deterministic map of the state
        context = rng.normal(size=(30, context_dim)) if context_dim else None
        out.append(Episode(task, actions, states, f"{task}-{i}", context))
    return out


@pytest.mark.parametrize("head", ["flow", "mlp"])
def test_each_head_fits_a_deterministic_map_far_better_than_its_start(head):
    episodes = _episodes("a", 20, 0.5, 0.0, 0)
    planner = ProtocolPlanner("ANS-I", [episodes], NAMES, NAMES)
    stats = planner.plan(1).train
    spec = ObservationSpec(14)
    x, y = episode_arrays(episodes, stats, spec, chunk=1)  # (states are i.i.d.: only the first action is predictable)
    learner = Learner(spec, TrainConfig(head=head, chunk=1, hidden=64, layers=2, steps=0, seed=3))
    before = np.sqrt(((learner.act(x) - y) ** 2).mean())
    learner.fit((x, y), 800)
    after = np.sqrt(((learner.act(x, torch.Generator().manual_seed(0)) - y) ** 2).mean())
    assert after < 0.15 * before, (before, after)
    assert learner.total_steps == 800


def test_flow_head_samples_from_unit_noise_and_is_seeded():
    model = FlowMatchingPolicy(5, 3, chunk=4, hidden=32, layers=1, integration_steps=4)
    obs = torch.zeros(2, 5)
    a = model.act(obs, torch.Generator().manual_seed(1))
    b = model.act(obs, torch.Generator().manual_seed(1))
    c = model.act(obs, torch.Generator().manual_seed(2))
    assert a.shape == (2, 4, 3) and torch.equal(a, b) and not torch.equal(a, c)
    assert build_model(model.config()).config() == model.config()
    with pytest.raises(ValueError, match="prediction"):
        FlowMatchingPolicy(5, 3, prediction="score")


def test_checkpoint_carries_the_observation_spec_and_the_backend_rebuilds_the_input(tmp_path):
    episodes = _episodes("press_button", 4, 0.2, 0.1, 1, context_dim=3)
    stats = ProtocolPlanner("ANS-I", [episodes], NAMES, NAMES).plan(1).train
    spec = ObservationSpec(14, 3, "three numbers", ("press_button", "push_box"))
    learner, _ = train_bc(episodes, stats, TrainConfig(head="flow", chunk=3, hidden=32, layers=1, steps=20), "ANS-I",
                          str(tmp_path / "ckpt"), tasks=("press_button",), spec=spec)
    meta = load_metadata(tmp_path / "ckpt")
    assert meta.fingerprint == stats.fingerprint and meta.model["observation"]["tasks"] == ["press_button", "push_box"]
    assert meta.training["config"]["head"] == "flow" and meta.training["optimizer_steps"] == 20
    backend = TorchBackend(str(tmp_path / "ckpt"))
    out = backend.infer({"state": np.zeros(14), "context": np.ones(3)})
    assert out.shape == (3, 14) and np.all(np.isfinite(out))
    with pytest.raises(DimensionError, match="context"):
        backend.infer({"state": np.zeros(14)})  # the model needs its context: no silent zeros
    with pytest.raises(DimensionError, match="vocabulary"):
        encode_observations(spec, np.zeros((1, 14)), np.zeros((1, 3)), "stack_bowls")


def test_chunk_targets_repeat_the_last_action_and_unaligned_episodes_are_refused():
    actions = np.arange(4.0)[:, None]
    assert chunk_targets(actions, 3)[:, :, 0].tolist() == [[0, 1, 2], [1, 2, 3], [2, 3, 3], [3, 3, 3]]
    episode = Episode("a", np.zeros((5, 14)), np.zeros((40, 14)))
    stats = ProtocolPlanner("ANS-I", [_episodes("a", 2, 1, 0, 0)], NAMES, NAMES).plan(1).train
    with pytest.raises(DimensionError, match="at_actions"):
        episode_arrays([episode], stats, ObservationSpec(14), 2)


def test_continual_trainer_replays_previous_tasks_under_their_replay_statistics():
    tasks = [_episodes("a", 10, 0.1, 0.0, 10), _episodes("b", 10, 1.0, 0.5, 11), _episodes("c", 10, 0.3, -0.4, 12)]
    planner = ProtocolPlanner(Protocol.ANS_I, tasks, NAMES, NAMES, seed=5)
    spec = ObservationSpec(14)
    trainer = ContinualTrainer(planner, spec, TrainConfig(head="mlp", chunk=2, hidden=16, layers=1, steps=500), seed=5)
    first = trainer.train_stage(1)
    assert first.buffer_samples == 0 and first.fit.replay_batches == 0
    with pytest.raises(ValueError, match="in order"):
        trainer.train_stage(3)
    second = trainer.train_stage(2)
    # capacity 0.2 x 10 demos = 2 episodes of task a, drawn with probability 0.2
    assert second.buffer_episodes == {"a": 2} and second.buffer_samples == 2 * 30
    assert 60 <= second.fit.replay_batches <= 140
    third = trainer.train_stage(3)
    assert third.buffer_episodes == {"a": 1, "b": 1}
    # ANS-I: the buffer's task-a data is normalized with q(D_a), the current data with q(D_c)
    plan = third.plan
    assert plan.replay[0].fingerprint == planner.task_stats(0).fingerprint
    assert plan.train.fingerprint == planner.task_stats(2).fingerprint != plan.replay[0].fingerprint


def test_ema_weights_act_and_are_saved_while_the_raw_weights_keep_training(tmp_path):
    """With ema_decay the learner acts with (and checkpoints) the running average of its weights: after training
    they differ from the optimizer's weights, sit between the start and the end, and fit the data as well."""
    from fan_ros.policy.checkpoint import load_tensors

    episodes = _episodes("a", 20, 0.5, 0.0, 0)
    stats = ProtocolPlanner("ANS-I", [episodes], NAMES, NAMES).plan(1).train
    spec = ObservationSpec(14)
    x, y = episode_arrays(episodes, stats, spec, chunk=1)
    learner = Learner(spec, TrainConfig(head="mlp", chunk=1, hidden=64, layers=2, steps=0, seed=3, ema_decay=0.99))
    start = {k: v.clone() for k, v in learner.model.state_dict().items()}
    learner.fit((x, y), 600)
    raw, ema = learner.model.state_dict(), learner.ema.state_dict()
    assert learner.acting_model is learner.ema
    assert any(not torch.equal(raw[k], ema[k]) for k in raw)
    assert not any(torch.equal(start[k], ema[k]) for k in raw if start[k].dtype.is_floating_point)
    with torch.inference_mode():
        raw_out = learner.model.act(torch.from_numpy(x)).numpy()
    assert np.array_equal(learner.act(x), learner.ema.act(torch.from_numpy(x)).numpy().astype(np.float64))
    assert not np.allclose(learner.act(x), raw_out)
    assert np.sqrt(((learner.act(x) - y) ** 2).mean()) < 1.2 * np.sqrt(((raw_out - y) ** 2).mean())
    from fan_ros.policy.train import save_learner

    saved = load_tensors(save_learner(learner, str(tmp_path / "ckpt"), stats, "ANS-I"))
    assert all(torch.equal(saved[k], ema[k]) for k in ema)
    with pytest.raises(Exception, match="ema_decay"):
        TrainConfig(ema_decay=1.0)


def test_a_learner_starts_from_given_weights_and_refuses_ones_that_do_not_fit():
    from fan_ros.core.errors import FanError

    spec = ObservationSpec(14)
    config = TrainConfig(head="flow", chunk=2, hidden=32, layers=1, steps=0, seed=1)
    base = Learner(spec, config)
    obs = np.random.default_rng(0).normal(size=(3, 14))
    copy = Learner(spec, TrainConfig(head="flow", chunk=2, hidden=32, layers=1, steps=0, seed=9),
                   init=base.model.state_dict())
    fresh = Learner(spec, TrainConfig(head="flow", chunk=2, hidden=32, layers=1, steps=0, seed=9))
    act = lambda learner: learner.act(obs, torch.Generator().manual_seed(0))  # noqa: E731
    assert np.array_equal(act(copy), act(base)) and not np.array_equal(act(fresh), act(base))
    with pytest.raises(FanError, match="do not fit this model"):
        Learner(spec, TrainConfig(head="flow", chunk=4, hidden=32, layers=1, steps=0), init=base.model.state_dict())


def test_a_fit_in_pieces_follows_the_schedule_of_one_fit():
    episodes = _episodes("a", 6, 0.5, 0.0, 0)
    stats = ProtocolPlanner("ANS-I", [episodes], NAMES, NAMES).plan(1).train
    spec = ObservationSpec(14)
    arrays = episode_arrays(episodes, stats, spec, chunk=1)
    config = TrainConfig(head="mlp", chunk=1, hidden=16, layers=1, steps=0, seed=2)
    whole, pieces = Learner(spec, config), Learner(spec, config)
    whole.fit(arrays, 60)
    pieces.fit(arrays, 25, schedule=(0, 60))
    pieces.fit(arrays, 35, schedule=(25, 60))
    assert all(torch.equal(a, b) for a, b in zip(whole.model.state_dict().values(), pieces.model.state_dict().values()))
    other = Learner(spec, config)
    other.fit(arrays, 25)
    other.fit(arrays, 35)  # two schedules: other learning rates, other weights
    assert not all(torch.equal(a, b) for a, b in zip(whole.model.state_dict().values(), other.model.state_dict().values()))


def test_adopting_the_single_task_reference_as_stage_1_continues_exactly_as_training_it(tmp_path):
    """What lets the study train stage 1 of ANS-I/II/IV once: the reference of task 1 (a Learner fitted alone on
    it under q(D_1), the same seed and config) is the stream's stage 1 bit for bit, and a trainer that adopts
    its saved training state goes on through stage 2 exactly as one that trained stage 1 itself."""
    from fan_ros.policy.train import FitReport

    tasks = [_episodes("a", 10, 0.1, 0.0, 10), _episodes("b", 10, 1.0, 0.5, 11)]
    config = TrainConfig(head="flow", chunk=2, hidden=16, layers=1, steps=120, seed=4, ema_decay=0.9)
    spec = ObservationSpec(14)
    base = Learner(spec, replace_seed(config, 99)).model.state_dict()

    trained = ContinualTrainer(ProtocolPlanner(Protocol.ANS_II, tasks, NAMES, NAMES, seed=4), spec, config, 4, init=base)
    trained.train_stage(1)
    reference = Learner(spec, config, init=base)
    q_d1 = ProtocolPlanner(Protocol.ANS_I, [tasks[0]], NAMES, NAMES, seed=4).plan(1).train
    reference.fit(episode_arrays(tasks[0], q_d1, spec, 2), 60, schedule=(0, 120))
    reference.fit(episode_arrays(tasks[0], q_d1, spec, 2), 60, schedule=(60, 120))
    same = lambda a, b: all(torch.equal(x, y) for x, y in zip(a.values(), b.values()))  # noqa: E731
    assert same(trained.learner.model.state_dict(), reference.model.state_dict())
    assert same(trained.learner.ema.state_dict(), reference.ema.state_dict())

    torch.save(reference.training_state(), tmp_path / "state.pt")
    adopted = ContinualTrainer(ProtocolPlanner(Protocol.ANS_II, tasks, NAMES, NAMES, seed=4), spec, config, 4, init=base)
    adopted.adopt_stage(1, torch.load(tmp_path / "state.pt", weights_only=True), FitReport(120, 0, 0.0, 0.0, 0))
    trained.train_stage(2)
    adopted.train_stage(2)
    assert same(trained.learner.model.state_dict(), adopted.learner.model.state_dict())
    assert same(trained.learner.ema.state_dict(), adopted.learner.ema.state_dict())
    with pytest.raises(ValueError, match="in order"):
        adopted.adopt_stage(1, reference.training_state(), FitReport(120, 0, 0.0, 0.0, 0))


def replace_seed(config, seed):
    from dataclasses import replace

    return replace(config, seed=seed)


def test_a_gpu_device_where_torch_sees_none_is_a_clear_error_and_cpu_is_explicit():
    from fan_ros.core.errors import FanError

    spec = ObservationSpec(14)
    learner = Learner(spec, TrainConfig(head="flow", chunk=2, hidden=16, layers=1, steps=0, device="cpu"))
    assert learner.act(np.zeros((1, 14))).shape == (1, 2, 14)
    assert "device" not in TrainConfig(device="cpu").to_json()  # where it ran is not part of what was trained
    with pytest.raises(FanError, match="device"):
        TrainConfig(device="tpu")
    if not torch.cuda.is_available():
        with pytest.raises(FanError, match="sees no GPU"):
            Learner(spec, TrainConfig(head="flow", chunk=2, hidden=16, layers=1, steps=0, device="cuda"))
