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


# -- behaviour the mutation run (make mutants) found untested ---------------------------------------------------


def test_an_episode_holds_float64_arrays_and_refuses_malformed_parts():
    actions, states = [[1, 2]] * 3, [[3, 4]] * 3  # integer lists in, float64 arrays out
    ep = Episode("t", actions, states, "t.mcap", context=[[5]] * 3,
                 images=np.full((3, 2, 4, 4, 3), 7, dtype=np.uint8))
    for part, expected in ((ep.actions, actions), (ep.states, states), (ep.context, [[5]] * 3)):
        assert isinstance(part, np.ndarray) and part.dtype == np.float64
        np.testing.assert_array_equal(part, expected)
    assert ep.images.dtype == np.uint8 and ep.images.shape == (3, 2, 4, 4, 3) and (ep.images == 7).all()
    assert Episode("t", [[1.0, 2.0]], [[3.0, 4.0]]).actions.shape == (1, 2)  # one step is an episode
    good = dict(actions=np.zeros((3, 2)), states=np.zeros((3, 2)))
    bad = {
        "no steps": dict(good, actions=np.zeros((0, 2))),
        "1-D actions": dict(good, actions=np.zeros(3)),
        "1-D states": dict(good, states=np.zeros(3)),
        "context rows": dict(good, context=np.zeros((2, 1))),
        "1-D context": dict(good, context=np.zeros(3)),
        "float images": dict(good, images=np.zeros((3, 1, 4, 4, 3))),
        "4-D images": dict(good, images=np.zeros((3, 4, 4, 3), dtype=np.uint8)),
        "image rows": dict(good, images=np.zeros((2, 1, 4, 4, 3), dtype=np.uint8)),
        "RGBA images": dict(good, images=np.zeros((3, 1, 4, 4, 4), dtype=np.uint8)),
    }
    for what, kwargs in bad.items():
        with pytest.raises(DimensionError, match=r"episode of t \(t.mcap\)"):
            Episode("t", source="t.mcap", **kwargs)
            pytest.fail(f"accepted {what}")


def test_stats_from_episodes_keeps_the_provenance_and_names_the_protocol_in_errors(stream):
    from fan_ros.core.errors import NonFiniteError
    from fan_ros.core.protocols import stats_from_episodes

    stats = stats_from_episodes(stream[0], NAMES, NAMES, "mine", {"source": "here"})
    assert stats.protocol == "mine" and dict(stats.provenance) == {"source": "here"}
    assert dict(stats_from_episodes(stream[0], NAMES, NAMES, "mine").provenance) == {}
    with pytest.raises(ProtocolError, match="mine: no episodes"):
        stats_from_episodes([], NAMES, NAMES, "mine")
    nan = np.zeros((2, 14))
    nan[1, 3] = np.nan
    for field, label in (("actions", "mine actions"), ("states", "mine states")):
        ep = Episode("t", nan if field == "actions" else np.zeros((2, 14)), nan if field == "states" else np.zeros((2, 14)))
        with pytest.raises(NonFiniteError, match=f"{label}: 1 non-finite value"):
            stats_from_episodes([ep], NAMES, NAMES, "mine")


def test_every_plan_says_its_protocol_stage_and_buffer_and_the_statistics_their_origin(stream, calibration):
    for p in Protocol:
        planner = ProtocolPlanner(p, stream, NAMES, NAMES, calibration=calibration)  # default seed is 0
        for k in (1, 2, 3):
            plan = planner.plan(k)
            assert plan.protocol is p and plan.stage == k
            assert plan.buffer == ReplayBuffer.for_stream([10, 10, 10], seed=0).contents(k)
            assert set(plan.replay) == set(plan.buffer) and set(plan.evaluation) == set(range(k))
        for stage in (0, 4):
            with pytest.raises(ProtocolError, match=r"stage must be in 1..3"):
                planner.plan(stage)
    ans1 = ProtocolPlanner(Protocol.ANS_I, stream, NAMES, NAMES)
    q2 = ans1.task_stats(1)
    assert q2.protocol == "q(D_2)"
    assert dict(q2.provenance) == {"source": "task demonstrations", "task": "b", "stage": 2, "episodes": 10,
                                   "bags": ["b.mcap"]}
    ans3 = ProtocolPlanner(Protocol.ANS_III, stream, NAMES, NAMES).plan(3)
    assert {j: s.fingerprint for j, s in ans3.replay.items()} == {j: ans1.task_stats(j).fingerprint for j in ans3.buffer}
    ans4 = ProtocolPlanner(Protocol.ANS_IV, stream, NAMES, NAMES).plan(3)
    assert ans4.train.protocol == "q_dyn_3"
    assert dict(ans4.train.provenance) == {"source": "current task and replay buffer", "stage": 3,
                                           "buffer": {"a": ans4.buffer[0], "b": ans4.buffer[1]}}


def test_fan_exp_widens_action_and_state_around_their_midpoints_and_keeps_eps(stream, calibration):
    cal = NormStats(calibration.action, calibration.state, "FAN", {"source": "calibration bags"}, eps=1e-3)
    exp = ProtocolPlanner(Protocol.FAN_EXP, stream, NAMES, NAMES, calibration=cal, expansion=2.0).plan(2).train
    for key in ("action", "state"):
        new, old = exp.key(key), cal.key(key)
        np.testing.assert_allclose(new.width, 2.0 * old.width)
        np.testing.assert_allclose(new.q01 + new.q99, old.q01 + old.q99)
    assert exp.eps == 1e-3 and exp.protocol == "FAN-exp"
    assert dict(exp.provenance) == {"derived_from": cal.fingerprint, "expansion": 2.0, "source": "calibration bags"}


def test_a_stream_needs_tasks_and_every_task_an_episode(stream):
    with pytest.raises(ProtocolError, match="every task of the stream needs at least one episode"):
        ProtocolPlanner(Protocol.ANS_I, [], NAMES, NAMES)
    with pytest.raises(ProtocolError, match="every task of the stream needs at least one episode"):
        ProtocolPlanner(Protocol.ANS_I, [stream[0], []], NAMES, NAMES)
    single = ProtocolPlanner(Protocol.ANS_I, [stream[0][:1], stream[1][:1]], NAMES, NAMES)
    assert single.task_stats(0).action.count == 40  # one episode of 40 steps is a task


def test_transfer_metrics_on_two_tasks_one_task_and_final_scores():
    c = [[80, None], [70, 90]]
    assert backward_transfer(c) == pytest.approx(-10)
    assert forward_transfer(c, [75, 85]) == pytest.approx(5)
    for metric in (lambda m: backward_transfer(m), lambda m: forward_transfer(m, [1])):
        with pytest.raises(DimensionError, match="at least two tasks"):
            metric([[50]])
    with pytest.raises(DimensionError, match="FWT needs 2 single-task references, got 3"):
        forward_transfer(c, [1, 2, 3])
    assert average_score([[42]]) == 42  # one task is a 1 x 1 matrix
    with pytest.raises(DimensionError, match="K x K"):
        average_score([])
    with pytest.raises(DimensionError, match="on or below the diagonal must be a finite number"):
        average_score([[1, None], [None, 2]])
    from fan_ros.core.metrics import final_scores

    assert final_scores([[80, None, None], [70, 90, None], [60, 85, 95]], ["a", "b", "c"]) == {"a": 60, "b": 85, "c": 95}
    with pytest.raises(DimensionError, match="2 task names for a 3 x 3 score matrix"):
        final_scores([[80, None, None], [70, 90, None], [60, 85, 95]], ["a", "b"])
    with pytest.raises(DimensionError, match="at least one task"):
        task_order_sensitivity({}, {})


def test_replay_boundaries_fraction_and_explicit_demo_count():
    assert buffer_allocation(1, 1) == [1]  # one demonstration per task still replays it
    with pytest.raises(ProtocolError, match="per_task_demos must be >= 1, got 0"):
        buffer_allocation(0, 1)
    with pytest.raises(ProtocolError, match="previous_tasks must be >= 0, got -1"):
        buffer_allocation(5, -1)
    assert [len(v) for v in ReplayBuffer((50, 50, 50), 50, 7, fraction=0.5).contents(3).values()] == [13, 12]
    explicit = ReplayBuffer.for_stream([50, 50, 50], seed=0, per_task_demos=100)
    assert explicit.per_task_demos == 100 and len(explicit.contents(2)[0]) == 20
    assert ReplayBuffer.for_stream([1, 1], seed=0).contents(2) == {0: [0]}
    for counts in ([], [3, 0]):
        with pytest.raises(ProtocolError, match="every task needs at least one episode"):
            ReplayBuffer.for_stream(counts, seed=0)
    for stage in (0, 3):
        with pytest.raises(ProtocolError, match=r"stage must be in 1..2"):
            ReplayBuffer.for_stream([5, 5], seed=0).contents(stage)


def test_batch_source_probability_ends_are_allowed_and_no_buffer_is_a_boolean_mask():
    assert BatchSourceSampler(seed=0, probability=1.0).draw(1000).all()
    assert not BatchSourceSampler(seed=0, probability=0.0).draw(1000).any()
    with pytest.raises(ProtocolError, match=r"replay probability must be in \[0, 1\], got -0.1"):
        BatchSourceSampler(seed=0, probability=-0.1)
    none = BatchSourceSampler(seed=0, probability=1.0).draw(7, buffer_available=False)
    assert none.dtype == bool and none.shape == (7,) and not none.any()
