"""The deployed policy's decisions, one control tick at a time, with no ROS in them: which statistics it acts
under, when it holds and why, when it asks the policy for the next action chunk and which step of the chunk it
executes, and the normalize -> policy -> denormalize -> clamp pipeline (core.deploy.ActionPipeline).

The `policy` node (measurements in, joint commands out, over ROS) and the study's evaluation in the simulator
(fan_ros.study.evaluate) both drive one PolicyRuntime, so what the study measures is what the node does.

A runner is where the chunks come from: `LocalPolicy` (a backend in this process: a checkpoint, or the study's
learner through `LearnerBackend`) or `RemotePolicy` (an openpi policy server, asynchronous); see
fan_ros.policy.remote for the interface (set_stats, refusal, request, take, pending, status, close).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..core.deploy import ActionPipeline, Command, SafetyCounters
from ..core.embodiment import Embodiment
from ..core.errors import FanError, NonFiniteError
from ..core.stats_file import NormStats
from .errors import PolicyError

__all__ = ["Decision", "PolicyRuntime", "LearnerBackend", "checkpoint_runner"]

#: Diagnostics levels, as diagnostic_msgs/DiagnosticStatus numbers them (the node maps them onto the message).
OK, WARN, ERROR = 0, 1, 2
#: The share of a dimension's executed normalized actions outside [-1, 1] above which diagnostics warn.
SATURATION_WARNING = 0.05


def hold_kind(reason: str) -> str:
    """A hold reason without its details in parentheses (ages, counts, the exception): what diagnostics count."""
    return reason.split(" (")[0]


@dataclass(frozen=True)
class Decision:
    """What one tick decided: joint `targets` to command (None: nothing safe to command, the driver holds),
    and either the executed `command` with its `normalized` policy output (acting) or the `hold` reason."""

    targets: np.ndarray | None
    hold: str = ""
    command: Command | None = None
    normalized: np.ndarray | None = None
    #: the kind of hold differs from the previous tick's (worth a log line)
    new_hold: bool = False
    #: the first acting tick, or the first after a hold (worth a log line too)
    started_acting: bool = False

    @property
    def acting(self) -> bool:
        return self.command is not None


class PolicyRuntime:
    """Stats acceptance, holds, chunk scheduling and the action pipeline of a deployed policy.

    `expected` is the fingerprint of the coordinate system the policy was trained in (a checkpoint's); other
    statistics are refused. None accepts any (an openpi server states its own, checked by the runner; the study
    evaluates a policy under chosen statistics on purpose). With `single_arm_from_server` the runner's
    `single_arm` (the server's metadata) decides the single-arm clamp once it is known.
    """

    def __init__(self, runner: Any, embodiment: Embodiment, *, expected: str | None, single_arm: bool,
                 replan_every: int = 1, single_arm_from_server: bool = False) -> None:
        if int(replan_every) < 1:
            raise PolicyError(f"replan_every must be >= 1, got {replan_every}")
        self.runner = runner
        self.embodiment = embodiment
        self.expected = expected
        self.single_arm = bool(single_arm)
        self.single_arm_from_server = single_arm_from_server
        self.replan_every = int(replan_every)
        self.pipeline: ActionPipeline | None = None
        self.stats_problem = "no statistics yet"
        self.counters = SafetyCounters(embodiment.dim)
        self.holds: dict[str, int] = {}
        self.hold_reason = ""
        self.nonfinite = 0
        self.failures = 0  # ticks that raised (a malformed frame, a runner's bug): each one held
        self.ticks_total = 0
        self.chunk: np.ndarray | None = None
        self.chunk_step = 0
        self.tick_ms: list[float] = []

    # -- statistics -------------------------------------------------------------------------------------------
    def accept(self, stats: NormStats, where: str) -> str:
        """Act under `stats` (from `where`, for the messages) from now on, if they are the policy's coordinate
        system; returns what to log. Statistics the policy cannot use (another fingerprint, dimensions the
        runner refuses: FanError) leave the runtime refusing, with the reason in `stats_problem`."""
        if self.expected is not None and stats.fingerprint != self.expected:
            return self.refuse(f"{where} serves {stats.fingerprint} but the checkpoint was trained under "
                               f"{self.expected}")
        first = self.pipeline is None
        try:
            pipeline = ActionPipeline(stats, self.embodiment, single_arm=self.single_arm)
            self.runner.set_stats(stats)
        except FanError as exc:
            return self.refuse(str(exc))
        self.pipeline = pipeline
        self.stats_problem = ""
        if not first:
            return ""
        return f"statistics {stats.fingerprint} from {where} " + (
            "match the checkpoint" if self.expected else "accepted (the server's metadata must match)")

    def refuse(self, problem: str) -> str:
        """Stop acting until statistics are accepted again; returns the line to log."""
        self.pipeline = None
        self.stats_problem = f"refusing to act: {problem}"
        return self.stats_problem

    def waiting_for(self, what: str) -> None:
        """Why there are no statistics yet (a stats server not up), unless they were refused."""
        if not self.stats_problem.startswith("refusing"):
            self.stats_problem = what

    @property
    def has_stats(self) -> bool:
        return self.pipeline is not None

    @property
    def fingerprint(self) -> str:
        return self.expected or (self.pipeline.fingerprint if self.pipeline is not None else "")

    # -- one tick ---------------------------------------------------------------------------------------------
    def new_episode(self) -> None:
        """Forget the current chunk: the next tick asks the policy afresh."""
        self.chunk = None

    def tick(self, measured: np.ndarray | None, stale: str = "", *,
             images: Callable[[], Mapping[str, np.ndarray]] = dict,
             context: Callable[[], np.ndarray | None] = lambda: None) -> Decision:
        """Decide one control tick. `measured` is the joint state (None: never measured), `stale` why the
        observation cannot be trusted ("" when it can; a reason starting "no joint" means nothing was measured);
        `images()` and `context()` are asked for only when the policy is asked for a chunk."""
        started = time.perf_counter()
        try:
            return self._decide(measured, stale, images, context)
        except Exception as exc:  # noqa: BLE001 - no input may end the control loop: any failure is a hold
            self.failures += 1
            return self._hold(measured if not stale.startswith("no joint") else None,
                              f"tick failed ({type(exc).__name__}: {exc})")
        finally:
            self.tick_ms.append((time.perf_counter() - started) * 1e3)
            if len(self.tick_ms) > 600:
                del self.tick_ms[:-600]

    def _decide(self, measured, stale, images, context) -> Decision:
        self.ticks_total += 1
        refusal = self.runner.refusal() if self.pipeline is not None else ""
        if self.single_arm_from_server and self.pipeline is not None and not refusal:
            served = self.runner.single_arm
            if served is not None and served != self.pipeline.single_arm:
                self.single_arm = served
                self.pipeline = ActionPipeline(self.pipeline.stats, self.embodiment, single_arm=served)
        if self.pipeline is None:
            return self._hold(measured, self.stats_problem or "no statistics")
        if stale:
            return self._hold(measured if measured is not None and not stale.startswith("no joint") else None, stale)
        if refusal:
            return self._hold(measured, refusal)
        try:
            normalized = self._next_action(measured, images, context)
            command = self.pipeline.command(normalized, measured) if normalized is not None else None
        except NonFiniteError as exc:
            self.nonfinite += 1
            return self._hold(measured, f"policy output not finite ({exc})")
        except FanError as exc:
            return self._hold(measured, f"policy output malformed ({exc})")
        if command is None:
            return self._hold(measured, "waiting for the policy's next chunk")
        started = self.hold_reason != "" or self.counters.ticks == 0
        self.hold_reason = ""
        self.counters.add(command)
        return Decision(command.targets, command=command, normalized=np.asarray(normalized, dtype=np.float64),
                        started_acting=started)

    def _hold(self, measured: np.ndarray | None, reason: str) -> Decision:
        kind = hold_kind(reason)
        self.holds[kind] = self.holds.get(kind, 0) + 1
        # worth a log line only when the kind of hold changes: a reason carries ages and counts that change
        # every tick (a held node logged ~11 lines a second); the repeats are counted in `holds`
        new = kind != hold_kind(self.hold_reason)
        self.hold_reason = reason
        self.chunk = None
        # without any measurement there is nothing safe to command; the driver holds
        targets = self.embodiment.within_limits(measured) if measured is not None else None
        return Decision(targets, hold=reason, new_hold=new)

    def _next_action(self, measured: np.ndarray, images, context) -> np.ndarray | None:
        """The normalized action for this tick from the current chunk, asking the policy for the next chunk when
        due. A chunk is aligned to the tick of its observation (steps that passed while it was computed are
        skipped); while a remote request is in flight the current chunk goes on, and None means hold."""
        arrived = self.runner.take()
        if arrived is not None:
            chunk, tick = arrived
            if self.ticks_total - tick < len(chunk):
                self.chunk, self.chunk_step = chunk, self.ticks_total - tick
        if (self.chunk is None or self.chunk_step >= min(self.replan_every, len(self.chunk))) and not self.runner.pending:
            self.runner.request(measured, images() if self.runner.cameras else {}, self.ticks_total, context=context())
            arrived = self.runner.take()  # an in-process backend answers at once
            if arrived is not None:
                self.chunk, self.chunk_step = arrived[0], self.ticks_total - arrived[1]
        if self.chunk is None or self.chunk_step >= len(self.chunk):
            self.chunk = None
            return None
        normalized = self.chunk[self.chunk_step]
        self.chunk_step += 1
        if self.runner.absolute_targets:  # a step of absolute targets: the delta from where the arm is now
            normalized = self.pipeline.normalize_targets(normalized, measured)
        return normalized

    # -- reporting --------------------------------------------------------------------------------------------
    def report(self, inactive: str | None = None) -> tuple[int, str, dict[str, Any]]:
        """(level OK/WARN/ERROR, message, values) for diagnostics: acting or why it holds, per-dimension
        saturation and clamp counts, hold counts by reason, loop timing and the runner's status. `inactive`: the
        node does not tick (a lifecycle node not active), with "" or why its observation cannot be trusted; the
        report then says whether it would act (`ready`), at level OK."""
        names = self.embodiment.names
        ticks = np.array(self.tick_ms) if self.tick_ms else np.zeros(1)
        saturation = self.counters.saturation_share()
        values = {
            "fingerprint": self.fingerprint, "acting": self.pipeline is not None and not self.hold_reason,
            "ticks": self.counters.ticks, "nonfinite_outputs": self.nonfinite,
            "tick_ms_median": f"{np.median(ticks):.3f}", "tick_ms_p99": f"{np.percentile(ticks, 99):.3f}",
            **self.runner.status(),
            **{f"hold:{k}": v for k, v in self.holds.items()},
            **{f"saturation:{n}": f"{s:.4f}" for n, s in zip(names, saturation)},
            **{f"clamped:{n}": int(c) for n, c in zip(names, self.counters.clamped)},
        }
        if inactive is not None:
            values["acting"] = False
            values["ready"] = ready = self.pipeline is not None and not inactive
            return OK, f"inactive: not commanding ({'ready to act' if ready else self.stats_problem or inactive})", values
        if self.hold_reason:
            return ERROR, f"holding: {self.hold_reason}", values
        if saturation.max(initial=0) > SATURATION_WARNING:
            worst = int(saturation.argmax())
            return WARN, f"acting; {100 * saturation.max():.1f}% of {names[worst]} outside [-1, 1]", values
        return OK, "acting", values


class LearnerBackend:
    """A policy being trained (policy.train.Learner) as a backend, its sampling noise from `generator`, so an
    evaluation runs the deployed runtime on the very weights the study trains."""

    def __init__(self, learner: Any, generator: Any, task: str) -> None:
        from .features import encode_observations, prepare_images

        self.learner, self.generator, self.task = learner, generator, task
        self.spec = learner.spec
        self._encode, self._prepare = encode_observations, prepare_images

    @property
    def cameras(self) -> list[str]:
        return list(self.spec.cameras)

    def infer(self, observation: Mapping[str, Any]) -> np.ndarray:
        context = observation.get("context")
        x = self._encode(self.spec, np.asarray(observation["state"])[None, :],
                         None if context is None else np.asarray(context)[None, :], self.task)
        images = self._prepare(self.spec, observation["images"]) if self.spec.cameras else None
        return self.learner.act(x, self.generator, images)[0]


def checkpoint_runner(checkpoint: str, *, task: str = "", objects: Sequence[str] = (), horizon_s: float = 0.0,
                      stale_after_s: float = 0.2) -> tuple[Any, Any]:
    """A checkpoint run in this process: (LocalPolicy, the PerceivedContext its context features need, or None).
    `task` picks one of its tasks ('' = its first); `objects` and `horizon_s` override what its observation spec
    names for the context. Raises PolicyError/CheckpointError naming what is wrong."""
    from .backends import make_backend
    from .context import CONTEXT_LAYOUT, PerceivedContext
    from .remote import LocalPolicy

    backend = make_backend("torch", checkpoint=checkpoint)
    spec = backend.spec
    if task:
        if spec.tasks and task not in spec.tasks:
            raise PolicyError(f"parameter 'task' {task!r} is not in the checkpoint's tasks {list(spec.tasks)}")
        backend.task = task
    runner = LocalPolicy(backend)
    if not spec.context_dim:
        return runner, None
    if spec.context_layout != CONTEXT_LAYOUT:
        raise PolicyError(f"the checkpoint's context ({spec.context_layout!r}) is not the layout this node builds from "
                          f"perception ({CONTEXT_LAYOUT!r})")
    objects = list(objects) or list(spec.objects)
    horizon_s = horizon_s or spec.horizon_s
    if not objects or horizon_s <= 0:
        raise PolicyError("the checkpoint sees perceived objects but its observation spec names none (or no horizon); "
                          "set parameters 'perception_objects' and 'horizon_s'")
    return runner, PerceivedContext(objects, horizon_s, stale_after_s)


@dataclass(frozen=True)
class PolicySetup:
    """What the policy node runs, from its parameters: `runner` (a LocalPolicy or RemotePolicy), `expected` (the
    fingerprint a checkpoint was trained under; None for a policy server, whose metadata names it on each tick),
    `single_arm` (the runtime's single-arm setting), `single_arm_from_server` (follow the server's metadata),
    `perceived` (the PerceivedContext a checkpoint's context features need, or None) and `description` (a line
    for the log)."""

    runner: Any
    expected: str | None
    single_arm: bool
    single_arm_from_server: bool
    perceived: Any
    description: str


def setup_from_parameters(a: Mapping[str, Any], embodiment: Embodiment, log: Callable[[str], None]) -> PolicySetup:
    """The backend the (checked) policy parameters `a` ask for (fan_ros.policy.parameters). Raises PolicyError
    saying which backend could not come up and why."""
    auto = a["single_arm"] == "auto"
    forced = a["single_arm"] in ("true", True)
    if a["backend"] == "torch":
        try:
            runner, perceived = checkpoint_runner(
                a["checkpoint"], task=a["task"], objects=[o for o in a["perception_objects"] if o],
                horizon_s=a["horizon_s"], stale_after_s=a["stale_after_s"])
        except FanError as exc:
            raise PolicyError(f"cannot load checkpoint: {exc}") from exc
        # the checkpoint names its coordinate system: other statistics are refused when they arrive
        expected = runner.server_fingerprint
        return PolicySetup(runner, expected, runner.backend.metadata.single_arm if auto else forced, False, perceived,
                           f"checkpoint {a['checkpoint']} trained under {expected}")
    from ..config import load_layout
    from .context import PerceivedContext
    from .remote import RemotePolicy

    # a policy server whose policy sees context features (its metadata's fan_context) gets the row this node builds
    # from perception: the objects in the server's slot order and its horizon, given as parameters
    objects = [o for o in a["perception_objects"] if o]
    perceived = None
    if objects or a["horizon_s"]:
        if not objects or a["horizon_s"] <= 0:
            raise PolicyError("backend openpi: a policy server with context features needs both parameters "
                              "perception_objects and horizon_s (its metadata's fan_context names them)")
        perceived = PerceivedContext(objects, a["horizon_s"], a["stale_after_s"])
    try:
        runner = RemotePolicy(a["server_url"], load_layout(a["layout"], embodiment), a["normalization"],
                              prompt=a["prompt"], log=log, api_key=a["server_api_key"] or None,
                              backoff_min_s=a["reconnect_min_s"], backoff_max_s=a["reconnect_max_s"],
                              request_timeout_s=a["request_timeout_s"], perceived=perceived)
    except (FanError, FileNotFoundError) as exc:
        raise PolicyError(f"backend openpi: {exc}") from exc
    return PolicySetup(runner, None, forced, auto, perceived,
                       f"policy server {a['server_url']} (normalization {a['normalization']}, layout {a['layout']})")

