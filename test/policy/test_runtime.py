"""PolicyRuntime (fan_ros.policy.runtime) without a process: statistics acceptance and refusal, holds and their
reasons, chunk scheduling, the safety pipeline, diagnostics; RobotObservations' staleness (TickPacer: test/core/test_pacing.py)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fan_ros.config import load_embodiment
from fan_ros.core.deploy import ActionPipeline
from fan_ros.core.errors import ConfigurationError, DimensionError
from fan_ros.core.stats_file import NormStats
from fan_ros.policy.errors import PolicyError
from fan_ros.policy.observations import RobotObservations
from fan_ros.policy.remote import LocalPolicy
from fan_ros.policy.runtime import ERROR, OK, WARN, PolicyRuntime

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


class ChunkBackend:
    """A backend that answers each request with the next of its chunks and remembers what it was asked: the
    backend interface (infer), implemented in the test."""

    def __init__(self, chunks, cameras=()):
        self.chunks = [np.asarray(c, dtype=np.float64) for c in chunks]
        self.cameras = list(cameras)
        self.observations = []

        class Meta:
            fingerprint = NormStats.load(SAMPLE).fingerprint

        self.metadata = Meta()

    def infer(self, observation):
        self.observations.append(observation)
        return self.chunks[min(len(self.observations) - 1, len(self.chunks) - 1)]


@pytest.fixture(scope="module")
def emb():
    return load_embodiment()


@pytest.fixture(scope="module")
def stats():
    return NormStats.load(SAMPLE)


def home(emb):
    return np.clip(np.zeros(emb.dim), emb.lower_limits, emb.upper_limits)


def runtime(emb, chunks, *, replan_every=1, expected=None, cameras=()):
    backend = ChunkBackend(chunks, cameras)
    return PolicyRuntime(LocalPolicy(backend), emb, expected=expected, single_arm=False, replan_every=replan_every), backend


def test_without_statistics_it_holds_at_the_measured_position_and_says_why(emb):
    rt, backend = runtime(emb, [np.zeros((4, emb.dim))])
    rt.waiting_for("stats server not available")
    measured = home(emb) + 0.01
    first, second = rt.tick(measured), rt.tick(measured)
    assert first.hold == "stats server not available" and first.new_hold and not second.new_hold
    np.testing.assert_array_equal(first.targets, emb.within_limits(measured))
    assert not first.acting and backend.observations == [] and rt.holds == {"stats server not available": 2}


def test_statistics_of_another_coordinate_system_are_refused(emb, stats):
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))], expected="sha256:" + "0" * 64)
    line = rt.accept(stats, "file X")
    assert not rt.has_stats and line.startswith("refusing to act: file X serves " + stats.fingerprint)
    assert rt.tick(home(emb)).hold == line
    rt.waiting_for("stats server not available")  # a refusal is not overwritten by "waiting"
    assert rt.stats_problem == line


def test_other_statistics_after_the_right_ones_are_refused_too(emb, stats):
    """A stats_server restarted with another file: the node that accepted its checkpoint's statistics must not
    adopt the new ones (the check holds for every accept, not only the first)."""
    import dataclasses

    rt, _ = runtime(emb, [np.zeros((4, emb.dim))], expected=stats.fingerprint)
    assert rt.accept(stats, "server").startswith(f"statistics {stats.fingerprint} from server match the checkpoint")
    assert rt.has_stats and rt.tick(home(emb)).acting
    wider = dataclasses.replace(stats.action, q99=stats.action.q99 + 0.1)
    other = NormStats(wider, stats.state, stats.protocol, dict(stats.provenance), stats.eps)
    assert other.fingerprint != stats.fingerprint
    line = rt.accept(other, "server")
    assert line == f"refusing to act: server serves {other.fingerprint} but the checkpoint was trained under {stats.fingerprint}"
    assert not rt.has_stats and rt.tick(home(emb)).hold == line
    assert rt.accept(stats, "server").endswith("match the checkpoint") and rt.has_stats  # the right ones again
    assert rt.accept(stats, "server") == ""  # (said when acting starts, not on every repeat)


def test_the_chunk_is_executed_step_by_step_and_replanned_every_n_ticks(emb, stats):
    chunks = [np.full((5, emb.dim), 0.1 * (i + 1)) * np.arange(1, 6)[:, None] for i in range(3)]
    rt, backend = runtime(emb, chunks, replan_every=3)
    assert rt.accept(stats, "test").startswith(f"statistics {stats.fingerprint} from test")
    assert rt.accept(stats, "test") == ""  # the same statistics again: nothing new to say
    pipeline = ActionPipeline(stats, emb)
    measured = home(emb)
    executed = [rt.tick(measured) for _ in range(7)]
    assert all(d.acting and d.hold == "" for d in executed)
    assert [d.started_acting for d in executed] == [True] + [False] * 6
    assert len(backend.observations) == 3  # ticks 1, 4 and 7 asked the policy
    expected = [chunks[0][0], chunks[0][1], chunks[0][2], chunks[1][0], chunks[1][1], chunks[1][2], chunks[2][0]]
    for decision, normalized in zip(executed, expected):
        np.testing.assert_array_equal(decision.normalized, normalized)
        np.testing.assert_array_equal(decision.targets, pipeline.command(normalized, measured).targets)
    # the state went to the policy normalized under the accepted statistics
    np.testing.assert_allclose(backend.observations[0]["state"], stats.normalizer("state", warn=False).normalize(measured))
    assert rt.counters.ticks == 7


def test_a_non_finite_output_holds_and_the_next_tick_asks_the_policy_again(emb, stats):
    bad = np.zeros((4, emb.dim))
    bad[0, 3] = np.nan
    rt, backend = runtime(emb, [bad, np.zeros((4, emb.dim))], replan_every=4)
    rt.accept(stats, "test")
    measured = home(emb)
    held = rt.tick(measured)
    assert held.hold.startswith("policy output not finite") and rt.nonfinite == 1
    np.testing.assert_array_equal(held.targets, emb.within_limits(measured))
    resumed = rt.tick(measured)
    assert resumed.acting and resumed.started_acting and len(backend.observations) == 2


class FailingBackend(ChunkBackend):
    """Raises `error` on its first `failures` requests (a bug, a frame the model cannot take), then answers."""

    def __init__(self, chunks, error, failures=1):
        super().__init__(chunks)
        self.error, self.failures = error, failures

    def infer(self, observation):
        if self.failures:
            self.failures -= 1
            raise self.error
        return super().infer(observation)


@pytest.mark.parametrize("error", [ValueError("cannot reshape array of size 1024 into shape (32,96)"),
                                   KeyError("cam_head"), IndexError("index 3 is out of bounds"),
                                   TypeError("unsupported operand"), RuntimeError("mat1 and mat2 shapes cannot be multiplied"),
                                   ZeroDivisionError("division by zero")])
def test_any_exception_in_a_tick_is_a_hold_with_its_reason_and_the_next_tick_acts(emb, stats, error):
    """issue 27: a ValueError out of a tick (a ragged server reply, a mono8 frame) ended the node."""
    rt = PolicyRuntime(LocalPolicy(FailingBackend([np.zeros((4, emb.dim))], error)), emb, expected=None, single_arm=False)
    rt.accept(stats, "test")
    measured = home(emb)
    held = rt.tick(measured)
    assert held.hold == f"tick failed ({type(error).__name__}: {error})" and held.new_hold and rt.failures == 1
    np.testing.assert_array_equal(held.targets, emb.within_limits(measured))  # holds where it is
    assert rt.report()[0] == ERROR and rt.report()[2]["hold:tick failed"] == 1
    assert rt.tick(measured).acting


def test_a_frame_that_cannot_be_decoded_holds_and_never_raises(emb, stats):
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))], cameras=["cam_head"])
    rt.accept(stats, "test")

    def frames():
        raise ValueError("cannot reshape array of size 1024 into shape (32,32,3)")

    held = rt.tick(home(emb), images=frames)
    assert held.hold.startswith("tick failed (ValueError: cannot reshape") and held.targets is not None


def test_a_hold_is_new_only_when_its_kind_changes_not_its_age(emb, stats):
    """A held node logged ~11 lines a second: the reason carries an age that changes every tick."""
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))])
    rt.accept(stats, "test")
    measured = home(emb)
    first = rt.tick(measured, "left joint states stale (0.21 s)")
    again = rt.tick(measured, "left joint states stale (0.25 s)")
    other = rt.tick(measured, "cam_head images stale (0.30 s)")
    assert first.new_hold and not again.new_hold and other.new_hold
    assert again.hold == "left joint states stale (0.25 s)"  # the reason itself stays exact
    assert rt.holds == {"left joint states stale": 2, "cam_head images stale": 1}


def test_stale_or_missing_observations_hold_and_nothing_is_commanded_without_a_measurement(emb, stats):
    rt, backend = runtime(emb, [np.zeros((4, emb.dim))])
    rt.accept(stats, "test")
    stale = rt.tick(home(emb), "right joint states stale (0.50 s)")
    assert stale.hold == "right joint states stale (0.50 s)" and stale.targets is not None
    never = rt.tick(None, "no joint states from left yet")
    assert never.targets is None and never.hold == "no joint states from left yet"
    assert backend.observations == [] and rt.holds == {"right joint states stale": 1, "no joint states from left yet": 1}


def test_images_and_context_are_asked_for_only_when_the_policy_is(emb, stats):
    rt, backend = runtime(emb, [np.zeros((3, emb.dim))], replan_every=3, cameras=["cam_head"])
    rt.accept(stats, "test")
    asked = []

    def images():
        asked.append("images")
        return {"cam_head": np.zeros((16, 16, 3), np.uint8)}

    def context():
        asked.append("context")
        return np.ones(4)

    for _ in range(4):
        rt.tick(home(emb), images=images, context=context)
    assert asked == ["images", "context", "images", "context"]
    assert set(backend.observations[0]) == {"state", "images", "context"}


def test_diagnostics_report_holding_acting_and_saturation(emb, stats):
    rt, _ = runtime(emb, [np.zeros((2, emb.dim)), np.full((2, emb.dim), 3.0)])
    rt.waiting_for("no statistics here")
    rt.tick(home(emb))
    level, message, values = rt.report()
    assert level == ERROR and message == "holding: no statistics here" and values["hold:no statistics here"] == 1
    rt.accept(stats, "test")
    rt.tick(home(emb))
    level, message, values = rt.report()
    assert level == OK and message == "acting" and values["acting"] is True and values["fingerprint"] == stats.fingerprint
    for _ in range(3):  # the second chunk is far outside [-1, 1]
        rt.tick(home(emb))
    level, message, _ = rt.report()
    assert level == WARN and "outside [-1, 1]" in message


def test_replan_every_must_be_positive(emb):
    with pytest.raises(PolicyError, match="replan_every"):
        runtime(emb, [np.zeros((2, emb.dim))], replan_every=0)


def test_the_runtime_with_a_real_checkpoint_acts_as_backend_and_pipeline_do_by_hand(emb, stats, checkpoint):
    import torch

    from fan_ros.policy.backends import TorchBackend

    backend = TorchBackend(str(checkpoint))
    rt = PolicyRuntime(LocalPolicy(backend), emb, expected=backend.metadata.fingerprint, single_arm=True)
    rt.accept(stats, "the sample q(C)")
    assert rt.has_stats
    measured = home(emb)
    torch.manual_seed(3)
    decision = rt.tick(measured)
    torch.manual_seed(3)
    chunk = backend.infer({"state": stats.normalizer("state", warn=False).normalize(measured)})
    by_hand = ActionPipeline(stats, emb, single_arm=True).command(chunk[0], measured)
    np.testing.assert_array_equal(decision.targets, by_hand.targets)
    assert np.all(decision.command.action[:7] == 0)  # single-arm: the left arm stays


def test_observations_say_which_arm_or_camera_is_stale(emb):
    seen = RobotObservations(["left", "right"], ["cam_head"], 0.2)
    assert seen.measured(10.0) == (None, "no joint states from left yet")
    seen.joint_state("left", np.zeros(7), 10.0)
    seen.joint_state("right", np.ones(7), 10.0)
    measured, problem = seen.measured(10.1)
    assert problem == "no images from cam_head yet" and measured.tolist() == [0.0] * 7 + [1.0] * 7
    frame = SimpleNamespace(width=2, height=1, step=8, encoding="bgr8", data=bytes([1, 2, 3, 4, 5, 6, 0, 0]))
    seen.image("cam_head", frame, 10.1)
    assert seen.measured(10.2)[1] == ""
    # decoded on request: the row padding dropped, bgr8 reordered to RGB
    assert seen.frames()["cam_head"].tolist() == [[[3, 2, 1], [6, 5, 4]]]
    for bad, why in ((SimpleNamespace(width=2, height=1, step=8, encoding="rgb8", data=bytes(7)), "7 bytes for 1 rows of 8"),
                     (SimpleNamespace(width=0, height=1, step=8, encoding="rgb8", data=bytes(8)), r"no pixels \(0x1\)"),
                     (SimpleNamespace(width=32, height=32, step=32, encoding="mono8", data=bytes(1024)),
                      "encoding 'mono8' is not one of rgb8, bgr8"),
                     (SimpleNamespace(width=4, height=2, step=8, encoding="rgb8", data=bytes(16)),
                      "row step 8 is shorter than 4 pixels x 3 bytes")):
        with pytest.raises(DimensionError, match=rf"^cam_head: malformed image \({why}\)$"):
            seen.image("cam_head", bad, 10.15)
    assert seen.camera_seen["cam_head"] == 10.1  # a refused frame is not a fresh one
    assert seen.measured(10.35)[1] == "left joint states stale (0.35 s)" and seen.silent_arm(10.35) == "left"
    seen.joint_state("left", np.zeros(7), 10.35)
    seen.joint_state("right", np.zeros(7), 10.35)
    # the hold of a stale input says why its last message was dropped
    assert seen.measured(10.4)[1] == ("cam_head images stale (0.30 s; its last message was refused: malformed image "
                                      "(row step 8 is shorter than 4 pixels x 3 bytes))")
    with pytest.raises(ConfigurationError):
        RobotObservations(["left"], [], 0.0)
    with pytest.raises(ConfigurationError):
        seen.stale_after = -1.0
    assert seen.stale_after == 0.2


def test_a_stale_arm_does_not_hide_an_arm_never_heard_from(emb):
    # (the policy node's watchdog died on a KeyError here in CI: left heard once and gone stale, right never heard)
    seen = RobotObservations(["left", "right"], [], 0.2)
    seen.joint_state("left", np.zeros(7), 10.0)
    assert seen.silent_arm(10.5) == "left"
    assert seen.measured(10.5) == (None, "no joint states from right yet")
    seen.refuse("right", "7 positions for 6 joints")
    assert seen.measured(10.5) == (None, "no joint states from right yet; its last message was refused: 7 positions for 6 joints")
    seen.joint_state("right", np.ones(7), 10.5)
    measured, problem = seen.measured(10.5)
    assert problem == "left joint states stale (0.50 s)" and measured.tolist() == [0.0] * 7 + [1.0] * 7


def test_a_changed_staleness_limit_applies_to_perception_too():
    from fan_ros.policy.context import PerceivedContext

    perceived = PerceivedContext(["button"], 10.0, 0.2)
    seen = RobotObservations(["left", "right"], [], 0.2, perceived)
    seen.stale_after = 0.5  # what the node's live stale_after_s parameter sets
    assert perceived.stale_after_s == 0.5


# -- what the policy node runs, from its parameters (setup_from_parameters, checkpoint_runner, LearnerBackend) --
def _checkpoint(tmp_path, name="ck", *, tasks=("press_button", "push_box"), context=False, single_arm=True):
    """A tiny untrained checkpoint saved in-process (no subprocess, no training): what the setup reads."""
    from fan_ros.policy.context import CONTEXT_DIM, CONTEXT_LAYOUT
    from fan_ros.policy.features import ObservationSpec
    from fan_ros.policy.train import Learner, TrainConfig, save_learner

    extra = dict(context_dim=CONTEXT_DIM, context_layout=CONTEXT_LAYOUT, objects=("button",), horizon_s=6.0) if context else {}
    learner = Learner(ObservationSpec(14, tasks=tuple(tasks), **extra), TrainConfig(head="mlp", chunk=2, hidden=8, layers=1))
    save_learner(learner, str(tmp_path / name), NormStats.load(SAMPLE), "FAN", tasks=tasks, single_arm=single_arm)
    return tmp_path / name


def _parameters(**values):
    from fan_ros.policy.parameters import POLICY_PARAMETERS

    return {**{p.name: p.default for p in POLICY_PARAMETERS}, **values}


def test_a_checkpoint_is_run_in_process_under_its_own_fingerprint(tmp_path, emb, stats):
    from fan_ros.policy.runtime import setup_from_parameters

    path = _checkpoint(tmp_path)
    setup = setup_from_parameters(_parameters(checkpoint=str(path)), emb, print)
    assert isinstance(setup.runner, LocalPolicy) and setup.runner.kind == "torch"
    assert setup.expected == stats.fingerprint == setup.runner.server_fingerprint
    assert setup.single_arm is True and setup.single_arm_from_server is False  # auto: the checkpoint's metadata
    assert setup.perceived is None and setup.runner.backend.task == "press_button"  # '' = its first task
    assert setup.description == f"checkpoint {path} trained under {stats.fingerprint}"
    two_arms = setup_from_parameters(_parameters(checkpoint=str(_checkpoint(tmp_path, "b", single_arm=False))), emb, print)
    assert two_arms.single_arm is False
    assert setup_from_parameters(_parameters(checkpoint=str(path), single_arm="false"), emb, print).single_arm is False
    assert setup_from_parameters(_parameters(checkpoint=str(path), single_arm=True), emb, print).single_arm is True
    chosen = setup_from_parameters(_parameters(checkpoint=str(path), task="push_box"), emb, print)
    assert chosen.runner.backend.task == "push_box"


def test_a_checkpoint_that_cannot_run_is_refused_saying_why(tmp_path, emb):
    from fan_ros.policy.runtime import setup_from_parameters

    with pytest.raises(PolicyError, match=f"^cannot load checkpoint: .*{tmp_path / 'missing'}"):
        setup_from_parameters(_parameters(checkpoint=str(tmp_path / "missing")), emb, print)
    path = _checkpoint(tmp_path)
    with pytest.raises(PolicyError, match=r"^cannot load checkpoint: parameter 'task' 'stack_bowls' is not in the "
                                          r"checkpoint's tasks \['press_button', 'push_box'\]$"):
        setup_from_parameters(_parameters(checkpoint=str(path), task="stack_bowls"), emb, print)


def test_a_checkpoint_with_context_gets_the_perception_its_spec_names_or_the_parameters(tmp_path, emb):
    from fan_ros.policy.runtime import checkpoint_runner, setup_from_parameters

    path = _checkpoint(tmp_path, context=True)
    setup = setup_from_parameters(_parameters(checkpoint=str(path), stale_after_s=0.3), emb, print)
    assert setup.perceived.objects == ("button",) and setup.perceived.horizon_s == 6.0
    assert setup.perceived.stale_after_s == 0.3
    _, perceived = checkpoint_runner(str(path), objects=["box", "goal"], horizon_s=9.0)
    assert perceived.objects == ("box", "goal") and perceived.horizon_s == 9.0 and perceived.stale_after_s == 0.2
    other = setup_from_parameters(_parameters(checkpoint=str(path), perception_objects=["", "cup"], horizon_s=2.0),
                                  emb, print)
    assert other.perceived.objects == ("cup",) and other.perceived.horizon_s == 2.0


def test_a_policy_server_is_set_up_to_follow_its_metadata(emb):
    from fan_ros.policy.remote import RemotePolicy
    from fan_ros.policy.runtime import setup_from_parameters

    setup = setup_from_parameters(_parameters(backend="openpi", server_url="ws://127.0.0.1:9", normalization="node",
                                              reconnect_min_s=5.0, reconnect_max_s=5.0), emb, print)
    try:
        assert isinstance(setup.runner, RemotePolicy) and setup.expected is None and setup.perceived is None
        assert setup.single_arm is False and setup.single_arm_from_server is True  # auto: the server's metadata
        assert setup.description == "policy server ws://127.0.0.1:9 (normalization node, layout fan)"
    finally:
        setup.runner.close()
    forced = setup_from_parameters(_parameters(backend="openpi", server_url="ws://127.0.0.1:9", normalization="server",
                                               single_arm="true", perception_objects=["button"], horizon_s=4.0,
                                               reconnect_min_s=5.0, reconnect_max_s=5.0), emb, print)
    try:
        assert forced.single_arm is True and forced.single_arm_from_server is False
        assert forced.perceived.objects == ("button",) and forced.perceived.horizon_s == 4.0
        assert forced.runner.perceived is forced.perceived
    finally:
        forced.runner.close()
    for values in ({"perception_objects": ["button"]}, {"horizon_s": 3.0}):
        with pytest.raises(PolicyError, match="^backend openpi: a policy server with context features needs both "
                                              "parameters perception_objects and horizon_s"):
            setup_from_parameters(_parameters(backend="openpi", server_url="ws://127.0.0.1:9", normalization="node",
                                              **values), emb, print)
    with pytest.raises(PolicyError, match="^backend openpi: normalization must be one of"):
        setup_from_parameters(_parameters(backend="openpi", server_url="ws://127.0.0.1:9"), emb, print)
    with pytest.raises(PolicyError, match="^backend openpi: .*no_such_layout"):
        setup_from_parameters(_parameters(backend="openpi", server_url="ws://127.0.0.1:9", normalization="node",
                                          layout="no_such_layout"), emb, print)


def test_a_learner_being_trained_answers_as_a_backend(tmp_path):
    import torch

    from fan_ros.policy.features import ObservationSpec, encode_observations
    from fan_ros.policy.runtime import LearnerBackend
    from fan_ros.policy.train import Learner, TrainConfig

    learner = Learner(ObservationSpec(14, context_dim=3, tasks=("a", "b")),
                      TrainConfig(head="flow", chunk=2, hidden=8, layers=1))
    backend = LearnerBackend(learner, torch.Generator().manual_seed(3), "b")
    assert backend.cameras == [] and backend.spec is learner.spec and backend.task == "b"
    state, context = np.linspace(-1, 1, 14), np.array([0.1, 0.2, 0.3])
    chunk = backend.infer({"state": state, "context": context, "images": {}})
    x = encode_observations(learner.spec, state[None, :], context[None, :], "b")
    expected = learner.act(x, torch.Generator().manual_seed(3), None)[0]
    assert chunk.shape == (2, 14) and np.array_equal(chunk, expected)  # the same weights and noise stream
    other_task = LearnerBackend(learner, torch.Generator().manual_seed(3), "a").infer(
        {"state": state, "context": context, "images": {}})
    assert not np.array_equal(other_task, chunk)
    plain = Learner(ObservationSpec(14), TrainConfig(head="mlp", chunk=3, hidden=8, layers=1))
    got = LearnerBackend(plain, torch.Generator(), "").infer({"state": state, "images": {}})  # no context key
    assert np.array_equal(got, plain.act(encode_observations(plain.spec, state[None, :], None, ""), torch.Generator(), None)[0])


class ServedArms(LocalPolicy):
    """A runner whose server states single_arm in its metadata (None: not said yet), as RemotePolicy does."""

    single_arm = None


def test_the_single_arm_clamp_follows_what_the_server_says_once_it_says_it(emb, stats):
    runner = ServedArms(ChunkBackend([np.full((4, emb.dim), 0.5)]))
    rt = PolicyRuntime(runner, emb, expected=None, single_arm=False, single_arm_from_server=True)
    rt.accept(stats, "test")
    assert rt.tick(home(emb)).acting and rt.single_arm is False and rt.pipeline.single_arm is False  # not said yet
    runner.single_arm = True
    decision = rt.tick(home(emb))
    assert rt.single_arm is True and rt.pipeline.single_arm is True
    left = emb.arm_slice("left")
    np.testing.assert_array_equal(decision.targets[left], home(emb)[left])  # the left arm stays where it is
    runner.single_arm = False
    rt.tick(home(emb))
    assert rt.single_arm is False and rt.pipeline.single_arm is False
    fixed = PolicyRuntime(ServedArms(ChunkBackend([np.zeros((4, emb.dim))])), emb, expected=None, single_arm=True)
    fixed.runner.single_arm = False  # without single_arm_from_server the parameter decides
    fixed.accept(stats, "test")
    fixed.tick(home(emb))
    assert fixed.single_arm is True and fixed.pipeline.single_arm is True


def test_before_any_statistics_it_says_none_yet_and_reports_not_acting(emb):
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))])
    assert rt.tick(home(emb)).hold == "no statistics yet"
    level, message, values = rt.report()
    assert level == ERROR and values["acting"] is False and values["ticks"] == 0
    rt.waiting_for("")
    assert rt.tick(home(emb)).hold == "no statistics"


def test_no_measurement_means_no_target_whatever_else_was_passed(emb, stats):
    """A reason starting "no joint" means nothing was measured: the driver holds (targets None), on a stale
    observation and on a tick that failed alike."""
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))])
    rt.accept(stats, "test")
    assert rt.tick(home(emb), "no joint states from right yet").targets is None

    def broken():
        raise RuntimeError("camera gone")

    rt_cam, _ = runtime(emb, [np.zeros((4, emb.dim))], cameras=["cam_head"])
    rt_cam.accept(stats, "test")
    failed = rt_cam.tick(home(emb), images=broken)
    assert failed.hold == "tick failed (RuntimeError: camera gone)" and failed.targets is not None
    assert rt_cam.failures == 1


def test_images_are_not_asked_for_a_policy_without_cameras(emb, stats):
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))])
    rt.accept(stats, "test")

    def images():
        raise AssertionError("a policy without cameras was sent images")

    assert rt.tick(home(emb), images=images).acting


def test_non_finite_outputs_are_counted_each(emb, stats):
    bad = np.full((1, emb.dim), np.inf)
    rt, _ = runtime(emb, [bad])
    rt.accept(stats, "test")
    for _ in range(3):
        assert rt.tick(home(emb)).hold.startswith("policy output not finite")
    assert rt.nonfinite == 3 and rt.report()[2]["nonfinite_outputs"] == 3


def test_statistics_a_runner_cannot_take_are_refused_with_its_reason(emb, stats):
    from fan_ros.core.errors import FanError

    class Refusing(LocalPolicy):
        def set_stats(self, stats):
            raise FanError("the server speaks 12 dimensions")

    rt = PolicyRuntime(Refusing(ChunkBackend([np.zeros((4, emb.dim))])), emb, expected=None, single_arm=False)
    assert rt.accept(stats, "test") == "refusing to act: the server speaks 12 dimensions" and not rt.has_stats


def test_tick_times_are_milliseconds_of_the_last_600_ticks(emb, stats, monkeypatch):
    import fan_ros.policy.runtime as runtime_module

    clock = iter(np.arange(0.0, 2000.0, 0.0025))  # each call 2.5 ms after the one before
    monkeypatch.setattr(runtime_module.time, "perf_counter", lambda: float(next(clock)))
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))])
    rt.tick(home(emb))
    assert rt.tick_ms == [pytest.approx(2.5, abs=1e-9)]
    for _ in range(600):
        rt.tick(home(emb))
    assert len(rt.tick_ms) == 600
    assert rt.report()[2]["tick_ms_median"] == "2.500"


def test_a_context_checkpoint_without_perception_or_with_another_layout_is_refused(tmp_path):
    import dataclasses

    from fan_ros.policy.checkpoint import load_metadata, save_checkpoint, load_tensors
    from fan_ros.policy.runtime import checkpoint_runner

    path = _checkpoint(tmp_path, context=True)
    assert checkpoint_runner(str(path))[1].horizon_s == 6.0  # the spec's horizon when none is given
    metadata = load_metadata(path)
    tensors = load_tensors(path)

    def edited(name, **observation):
        model = {**metadata.model, "observation": {**metadata.model["observation"], **observation}}
        save_checkpoint(tmp_path / name, tensors, dataclasses.replace(metadata, model=model))
        return str(tmp_path / name)

    with pytest.raises(PolicyError, match=r"^the checkpoint's context \('another layout'\) is not the layout this node "
                                          r"builds from perception \("):
        checkpoint_runner(edited("layout", context_layout="another layout"))
    bare = edited("bare", objects=[], horizon_s=0.0)
    with pytest.raises(PolicyError, match=r"^the checkpoint sees perceived objects but its observation spec names none "
                                          r"\(or no horizon\); set parameters 'perception_objects' and 'horizon_s'$"):
        checkpoint_runner(bare)
    assert checkpoint_runner(bare, objects=["button"], horizon_s=3.0)[1].horizon_s == 3.0


def test_a_report_before_the_first_tick_is_not_acting(emb):
    rt, _ = runtime(emb, [np.zeros((4, emb.dim))])
    level, message, values = rt.report()
    assert values["acting"] is False and values["tick_ms_median"] == "0.000" and level == OK and message == "acting"


def test_a_failed_tick_without_a_measurement_commands_nothing(emb, stats):
    class Broken(LocalPolicy):
        def refusal(self):
            raise RuntimeError("runner bug")

    rt = PolicyRuntime(Broken(ChunkBackend([np.zeros((4, emb.dim))])), emb, expected=None, single_arm=False)
    rt.accept(stats, "test")
    failed = rt.tick(home(emb), "no joint states from left yet")
    assert failed.targets is None and failed.hold == "tick failed (RuntimeError: runner bug)"
    assert rt.tick(home(emb), "").targets is not None  # measured: hold where the arm is


def test_a_learner_with_cameras_sees_the_frames(tmp_path):
    import torch

    from fan_ros.policy.features import ObservationSpec, encode_observations, prepare_images
    from fan_ros.policy.runtime import LearnerBackend
    from fan_ros.policy.train import Learner, TrainConfig

    spec = ObservationSpec(14, cameras=("cam_head",), image_size=16)
    learner = Learner(spec, TrainConfig(head="mlp", chunk=2, hidden=8, layers=1))
    backend = LearnerBackend(learner, torch.Generator(), "")
    assert backend.cameras == ["cam_head"]
    state = np.zeros(14)
    frames = {"cam_head": np.random.default_rng(0).integers(0, 255, (16, 16, 3), dtype=np.uint8)}
    got = backend.infer({"state": state, "images": frames})
    x = encode_observations(spec, state[None, :], None, "")
    np.testing.assert_array_equal(got, learner.act(x, torch.Generator(), prepare_images(spec, frames))[0])
    dark = backend.infer({"state": state, "images": {"cam_head": np.zeros((16, 16, 3), np.uint8)}})
    assert not np.array_equal(dark, got)  # the frame changes the chunk
