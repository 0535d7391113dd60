import numpy as np
import pytest

from fan_ros.core.errors import DimensionError, MissingKeyError

from fan_ros.core import (
    BatchSourceSampler,
    Episode,
    Protocol,
    ProtocolError,
    ProtocolPlanner,
    ReplayBuffer,
    average_score,
    backward_transfer,
    buffer_allocation,
    compute_key_stats,
    forward_transfer,
    task_order_sensitivity,
)
from fan_ros.core.stats_file import NormStats

NAMES = [f"d{i}" for i in range(14)]


def test_buffer_allocation_is_twenty_percent_split_uniformly():
    assert buffer_allocation(50, 1) == [10]
    assert buffer_allocation(50, 2) == [5, 5]
    assert buffer_allocation(50, 3) == [4, 3, 3]
    assert buffer_allocation(50, 4) == [3, 3, 2, 2]
    assert sum(buffer_allocation(100, 4)) == 20
    assert buffer_allocation(3, 2) == [1, 1]  # tiny datasets still replay every task
    assert buffer_allocation(50, 0) == []


def test_buffer_contents_shrink_nested_and_are_deterministic():
    buffer = ReplayBuffer.for_stream([50] * 5, seed=7)
    assert buffer.contents(1) == {}
    stages = [buffer.contents(k) for k in range(2, 6)]
    assert [len(s) for s in stages] == [1, 2, 3, 4]
    assert [len(v) for v in stages[-1].values()] == [3, 3, 2, 2]
    for earlier, later in zip(stages, stages[1:]):
        for task, kept in later.items():
            if task in earlier:
                assert set(kept) <= set(earlier[task])  # dropped episodes never come back
    assert ReplayBuffer.for_stream([50] * 5, seed=7).contents(5) == stages[-1]
    assert ReplayBuffer.for_stream([50] * 5, seed=8).contents(5) != stages[-1]


def test_batch_source_probability_and_determinism():
    draws = BatchSourceSampler(seed=1).draw(20_000)
    assert abs(draws.mean() - 0.2) < 0.015
    np.testing.assert_array_equal(draws, BatchSourceSampler(seed=1).draw(20_000))
    assert not BatchSourceSampler(seed=1).draw(100, buffer_available=False).any()
    with pytest.raises(ProtocolError):
        BatchSourceSampler(seed=0, probability=1.5)


def _task(name, scale, n_episodes=10, seed=0):
    rng = np.random.default_rng(seed)
    return [Episode(name, rng.normal(0, scale, size=(40, 14)), rng.normal(0, scale, size=(40, 14)), f"{name}.mcap")
            for _ in range(n_episodes)]


@pytest.fixture
def stream():
    return [_task("a", 0.1, seed=1), _task("b", 1.0, seed=2), _task("c", 3.0, seed=3)]


@pytest.fixture
def calibration():
    rng = np.random.default_rng(9)
    return NormStats(compute_key_stats(rng.normal(0, 2, (2000, 14)), NAMES), compute_key_stats(rng.normal(0, 2, (2000, 14)), NAMES), "FAN")


def test_each_protocol_answers_train_replay_and_evaluation(stream, calibration):
    plans = {p: ProtocolPlanner(p, stream, NAMES, NAMES, calibration=calibration, seed=0) for p in Protocol}
    q = {j: plans[Protocol.ANS_I].task_stats(j).fingerprint for j in range(3)}
    for k in (1, 2, 3):
        fan = plans[Protocol.FAN].plan(k)
        assert fan.fingerprints() == {calibration.fingerprint}
        ans2 = plans[Protocol.ANS_II].plan(k)
        assert ans2.fingerprints() == {q[0]}
        ans1 = plans[Protocol.ANS_I].plan(k)
        assert ans1.train.fingerprint == q[k - 1]
        assert {j: s.fingerprint for j, s in ans1.replay.items()} == {j: q[j] for j in ans1.buffer}
        assert {j: s.fingerprint for j, s in ans1.evaluation.items()} == {j: q[j] for j in range(k)}
        ans3 = plans[Protocol.ANS_III].plan(k)
        assert ans3.train.fingerprint == q[k - 1]
        assert {s.fingerprint for s in ans3.evaluation.values()} == {q[0]}
        ans4 = plans[Protocol.ANS_IV].plan(k)
        assert len(ans4.fingerprints()) == 1
        exp = plans[Protocol.FAN_EXP].plan(k).train
        np.testing.assert_allclose(exp.action.width, 2.5 * calibration.action.width)
    # ANS-IV at stage 1 is q(D_1); later it is q(D_k u B_{k-1}), which differs from q(D_k)
    assert plans[Protocol.ANS_IV].plan(1).train.fingerprint == q[0]
    stage3 = plans[Protocol.ANS_IV].plan(3)
    assert stage3.train.fingerprint not in q.values()
    union = np.concatenate([e.actions for e in stream[2]] + [stream[j][i].actions for j, idx in stage3.buffer.items() for i in idx])
    np.testing.assert_array_equal(stage3.train.action.q99, np.quantile(union, 0.99, axis=0))


def test_protocols_that_need_calibration_say_so(stream):
    with pytest.raises(ProtocolError, match="calibration"):
        ProtocolPlanner(Protocol.FAN, stream, NAMES, NAMES)
    with pytest.raises(ProtocolError, match="unknown protocol"):
        Protocol.parse("ANS-V")
    assert Protocol.parse("fan-EXP") is Protocol.FAN_EXP


def test_metrics_from_the_paper_definitions():
    c = [[80, None, None], [70, 90, None], [60, 85, 95]]
    assert average_score(c) == pytest.approx((60 + 85 + 95) / 3)
    assert backward_transfer(c) == pytest.approx(((60 - 80) + (85 - 90)) / 2)
    assert forward_transfer(c, [75, 80, 90]) == pytest.approx(((90 - 80) + (95 - 90)) / 2)
    mean_abs, signed = task_order_sensitivity({"a": 90, "b": 50}, {"a": 80, "b": 70})
    assert signed == {"a": -10, "b": 20} and mean_abs == 15
    with pytest.raises(DimensionError, match="K x K"):
        average_score([[1, 2]])
    with pytest.raises(MissingKeyError, match="same tasks"):
        task_order_sensitivity({"a": 1}, {"b": 1})
