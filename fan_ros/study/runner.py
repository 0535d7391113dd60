"""`fan_ros study`: task streams x normalization protocols x seeds, as the paper's Experiments section.

For every (stream, protocol, seed) one policy is fine-tuned through the stream's tasks with experience replay
(fan_ros.policy.continual); after stage i every task j <= i is scored with `rollouts` simulated rollouts under
the protocol's evaluation statistics, giving the score matrix c[i][j]. Single-task references c_ST[j] (task j
alone, from scratch, under its own q(D_j)) give FWT. Runs are independent jobs spread over `jobs` processes.
Everything is seeded: the demonstrations (study seed s records its own, from initial states s x
DEMO_SEED_STRIDE + 0..N-1, so the seeds' intervals cover data noise too), the held-out episodes the stages are
probed on (s x DEMO_SEED_STRIDE + HELDOUT_SEED_OFFSET + 0..H-1, never trained on), the evaluation initial
states (seeds EVAL_SEED_BASE + r, the same for every method and seed), the model initialisation, replay
selection, batch sampling and the flow head's noise (from the study seed). Studies made before issue 25 trained
every seed on seed 0's demonstrations; their results files say so by lacking config `demos_per_seed`.
"""

from __future__ import annotations

import json
import os
import time
import tempfile
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..core import metrics
from .errors import StudyError
from ..core.jsonio import read_json, write_json_atomic
from ..core.protocols import Protocol, ProtocolPlanner
from ..policy.train import TrainConfig
from .pretrain import PretrainConfig

__all__ = ["PAPER_STREAMS", "QUICK_STREAMS", "TASK_VOCABULARY", "StudyConfig", "run_study", "EVAL_SEED_BASE",
           "PILOT_SEED_BASE",
           "demonstration_seeds", "evaluation_seeds", "heldout_seeds", "DEMO_SEED_STRIDE", "HELDOUT_SEED_OFFSET",
           "rollouts_for", "study_observation_spec", "study_calibration", "demonstration_layout"]

#: The paper's four streams (Benchmark Design).
PAPER_STREAMS: dict[str, tuple[str, ...]] = {
    "SA-1": ("stack_bowls", "hang_cup", "press_button", "fold_towel", "push_box"),
    "SA-2": ("press_button", "fold_towel", "stack_bowls", "push_box", "hang_cup"),
    "BI-1": ("cook_bread", "place_cola", "place_fruits", "fold_tshirt", "pack_bag"),
    "BI-2": ("place_cola", "place_fruits", "pack_bag", "fold_tshirt", "cook_bread"),
}
#: `--quick`: two short streams over the same two tasks in both orders (so task-order sensitivity exists).
QUICK_STREAMS: dict[str, tuple[str, ...]] = {"Q-1": ("press_button", "push_box"), "Q-2": ("push_box", "press_button")}
#: The one-hot task input covers all ten tasks, whichever stream runs (the analogue of a VLA's prompt).
TASK_VOCABULARY: tuple[str, ...] = tuple(sorted({t for s in PAPER_STREAMS.values() for t in s}))
#: Evaluation initial states: seeds EVAL_SEED_BASE + r (demonstrations use seeds below it).
EVAL_SEED_BASE = 100_000
#: A pilot's evaluation initial states (StudyConfig.pilot): seeds PILOT_SEED_BASE + r, never the study's.
PILOT_SEED_BASE = 200_000
#: The first demonstration's seed within a study seed's block (a task's N demonstrations for study seed s are
#: seeds s x DEMO_SEED_STRIDE + DEMO_FIRST_SEED .. +N-1).
DEMO_FIRST_SEED = 0
#: Each study seed's block of demonstration initial states: study seeds 0..9 fit below EVAL_SEED_BASE.
DEMO_SEED_STRIDE = 10_000
#: Where a block's held-out episodes (probed, never trained on) start: at most this many demonstrations per task.
HELDOUT_SEED_OFFSET = 9_000
#: Protocols whose training is identical to another's (guest -> host): evaluated on the host's run.
TRAINING_GROUPS = {Protocol.ANS_III.value: Protocol.ANS_I.value}
#: Protocols whose stage 1 is exactly the single-task reference of the stream's first task (q(D_1) for the
#: current data, nothing to replay): the reference's training is adopted instead of repeated.
SHARES_FIRST_STAGE = {Protocol.ANS_I.value, Protocol.ANS_II.value, Protocol.ANS_IV.value}
#: The paper's coverage ablation streams (q(D_1) = ANS-II, q(C) = FAN, q(C_exp) = FAN-exp, all fixed).
ABLATION_STREAMS = ("SA-2", "BI-2")


def demonstration_seeds(demos: int, seed: int = 0) -> range:
    """The initial states a task's demonstrations for study seed `seed` are recorded from (seed 0's are those
    every seed shared before issue 25)."""
    first = int(seed) * DEMO_SEED_STRIDE + DEMO_FIRST_SEED
    return range(first, first + int(demos))


def heldout_seeds(heldout: int, seed: int = 0) -> range:
    """The initial states of study seed `seed`'s held-out episodes per task: recorded like demonstrations, probed
    during training (StudyConfig.probe_every), never trained on, never replayed, in no statistics."""
    first = int(seed) * DEMO_SEED_STRIDE + HELDOUT_SEED_OFFSET
    return range(first, first + int(heldout))


def evaluation_seeds(rollouts: int, pilot: bool = False) -> range:
    """The initial states every score is measured on: never a demonstration's (a train/test leak otherwise;
    `_check` refuses a configuration where they would meet). A pilot (StudyConfig.pilot) is scored on seeds of its
    own, PILOT_SEED_BASE + r, so choosing settings never looks at the states the study is judged on."""
    base = PILOT_SEED_BASE if pilot else EVAL_SEED_BASE
    return range(base, base + int(rollouts))


def rollouts_for(config: "StudyConfig", stage: int, task: int, tasks: int) -> int:
    """How many rollouts score task `task` (0-based) after stage `stage` (1-based) of a stream of `tasks` tasks:
    the scores AS, BWT and FWT read (the diagonal, just trained, and the final row) get `config.rollouts`, the
    earlier tasks at intermediate stages `config.rollouts_other`."""
    return config.rollouts if (task == stage - 1 or stage == tasks) else config.rollouts_other


@dataclass(frozen=True)
class StudyConfig:
    streams: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(PAPER_STREAMS))
    protocols: Sequence[str] = tuple(p.value for p in Protocol)
    seeds: Sequence[int] = (0, 1, 2)
    # teleoperated demonstrations per task (the replay buffer holds 0.2 x this many): 100, not 40, measured on
    # the single-task pilots (place_cola 95 vs 73 from scratch at 16k steps; bench/results/single_task)
    demos: int = 100
    rollouts: int = 20  # per score on the diagonal (just trained), in the final row and of the references
    rollouts_other: int = 10  # per score elsewhere (earlier tasks at intermediate stages)
    # every study seed records its own demonstrations (demonstration_seeds(demos, seed)); results files without
    # this key are of studies whose seeds all trained on seed 0's. Only True runs (False is refused by _check)
    demos_per_seed: bool = True
    # held-out episodes per task and seed (heldout_seeds) and how often each stage probes them: every task seen
    # so far and the current one, every probe_every optimizer steps and at each stage's start and end (0: never)
    heldout: int = 3
    probe_every: int = 250
    # chunk 16 executing 8 as the peers do, EMA weights; 10,000 steps per stage from the single-task learning
    # curves (fine-tuned from the base they peaked at 8,000 on the bimanual tasks with 40 demonstrations and kept
    # rising to 16,000 with 100; bench/results/single_task)
    train: TrainConfig = TrainConfig(head="flow", chunk=16, hidden=128, layers=3, steps=10000, batch_size=256,
                                     ema_decay=0.999)
    execute: int = 8  # control steps of each predicted chunk executed before replanning
    # the pretrained base every run fine-tunes (None: from scratch, the ablation)
    pretrain: PretrainConfig | None = PretrainConfig()
    calibration: str = "sim"  # "sim": the scripted calibration routine played in the simulator; or a stats file
    ablation_streams: Sequence[str] = ABLATION_STREAMS
    jobs: int = 2
    cache: str = "build/study/cache"
    # a pilot (choosing settings: a learner change, a schedule) is scored on PILOT_SEED_BASE + r, never on the
    # evaluation seeds the study reports; its results say PILOT and cannot be merged with a study's
    pilot: bool = False

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["streams"] = {k: list(v) for k, v in self.streams.items()}
        out["train"] = self.train.to_json()
        return out

    @classmethod
    def from_json(cls, data: Mapping[str, Any], source: str = "<study config>") -> "StudyConfig":
        """The inverse of to_json (keys it lacks take their defaults; unknown keys are refused)."""
        known = {f for f in cls.__dataclass_fields__}
        unknown = sorted(set(data) - known)
        if unknown:
            raise StudyError(f"{source}: unknown study settings {unknown}")
        values = dict(data)
        try:
            if "streams" in values:
                values["streams"] = {str(k): tuple(v) for k, v in values["streams"].items()}
            for key in ("protocols", "seeds", "ablation_streams"):
                if key in values:
                    values[key] = tuple(values[key])
            if "train" in values:
                values["train"] = TrainConfig(**values["train"])
            if values.get("pretrain") is not None:
                values["pretrain"] = PretrainConfig(**values["pretrain"])
            return cls(**values)
        except (TypeError, AttributeError) as exc:
            raise StudyError(f"{source}: not a study configuration ({exc})") from exc


# -- jobs (run in worker processes) -------------------------------------------------------------------------
@lru_cache(maxsize=None)
def _episodes(path: str):
    from ..config import load_embodiment
    from ..demos.load import load_demos

    return tuple(load_demos(Path(path), load_embodiment()))


@lru_cache(maxsize=1)
def _world():
    from sim_bridge.world import BimanualWorld

    return BimanualWorld(0, "empty", renderer="tiny")


def study_observation_spec():
    """The study policy's observation: normalized joint state, the simulator's context and the task one-hot over
    the benchmark tasks and the pretraining motions (sim_bridge.pretraining), so the pretrained base and every
    copy fine-tuned from it read one observation layout."""
    from sim_bridge.pretraining import PRETRAINING_TASKS

    from ..policy.features import ObservationSpec
    from ..policy.context import CONTEXT_DIM, CONTEXT_LAYOUT

    return ObservationSpec(14, CONTEXT_DIM, CONTEXT_LAYOUT, TASK_VOCABULARY + tuple(sorted(PRETRAINING_TASKS)))


def _fine_tuning(config: StudyConfig, seed: int) -> TrainConfig:
    """The training config of every stage and reference: the study's, at the fine-tuning rate when a base is
    fine-tuned."""
    lr = config.pretrain.finetune_lr if config.pretrain is not None else config.train.lr
    return replace(config.train, seed=seed, lr=lr)


def _base_weights(base: str | None):
    if base is None:
        return None
    from .pretrain import load_base_weights

    return load_base_weights(Path(base))


def _evaluate(learner, stats, task_name: str, config: StudyConfig, seed: int, rollouts: int | None = None):
    from sim_bridge.tasks import get_task

    from ..config import load_embodiment
    from .evaluate import evaluate

    seeds = evaluation_seeds(config.rollouts if rollouts is None else rollouts, config.pilot)
    return evaluate(learner, stats, load_embodiment(), get_task(task_name), _world(), seeds,
                    execute=config.execute, noise_seed=seed)


def _calibration_job(cache: str) -> str:
    from ..config import load_embodiment
    from .demos import calibration_file

    return str(calibration_file(Path(cache), load_embodiment(), log=lambda line: None))


def _pretrain_job(config: StudyConfig, seed: int) -> str:
    from ..config import load_embodiment
    from .pretrain import pretrained_base

    return str(pretrained_base(Path(config.cache), config.pretrain, config.train, seed, study_observation_spec(),
                               load_embodiment(), log=lambda line: None))


def _demo_job(args: tuple[str, str, int, int]) -> str:
    """One bag of `episodes` expert demonstrations of `task` from initial states first, first + 1, ..."""
    from ..config import load_embodiment
    from .demos import demo_bag

    cache, task, episodes, first = args
    return str(demo_bag(Path(cache), task, episodes, first, load_embodiment(), log=lambda line: None))


def _seed_range(seeds: range) -> list[int]:
    """[first, last] of a range of initial states, as results record them."""
    return [seeds[0], seeds[-1]] if len(seeds) else []


def _probes_on(config: StudyConfig) -> bool:
    return config.probe_every > 0 and config.heldout > 0


def _single_task_job(config: StudyConfig, task: str, bag: str, seed: int, base: str | None,
                     state_file: str | None = None, heldout_bag: str | None = None) -> dict[str, Any]:
    """c_ST[task]: the base (or a fresh model) fine-tuned on the task alone under its own q(D_j), on study seed
    `seed`'s demonstrations (`bag`). With `state_file`, the trained learner's full training state is saved there
    (torch.save), for the streams whose first stage is exactly this training (SHARES_FIRST_STAGE); with
    `heldout_bag`, the training is probed on its episodes (the probes a stream adopting it takes as stage 1's)."""
    import torch

    from ..config import load_embodiment
    from .single_task import learning_curve

    torch.set_num_threads(1)
    started = time.monotonic()
    embodiment = load_embodiment()
    episodes = list(_episodes(bag))
    stats = ProtocolPlanner(Protocol.ANS_I, [episodes], embodiment.names, embodiment.names, seed=seed).plan(1).train
    train = _fine_tuning(config, seed)

    def keep(steps, learner, fit) -> None:
        partial = Path(state_file + ".partial")
        torch.save(learner.training_state(), partial)
        os.replace(partial, state_file)

    heldout = list(_episodes(heldout_bag)) if heldout_bag is not None and _probes_on(config) else []
    point = learning_curve(task, episodes, stats, study_observation_spec(), train, [train.steps],
                           eval_seeds=evaluation_seeds(config.rollouts, config.pilot), execute=config.execute,
                           world=_world(), embodiment=embodiment, noise_seed=seed, init=_base_weights(base),
                           after_fit=keep if state_file is not None else None, heldout=heldout,
                           probe_every=config.probe_every)[-1]
    return {"task": task, "seed": seed, "score": point["score"], "rollouts": point["rollouts"],
            "saturation": point["saturation"], "train_seconds": point["train_seconds"],
            "samples_per_second": point["samples_per_second"], "final_loss": point["loss"],
            "fingerprint": stats.fingerprint, "demo_seeds": _seed_range(demonstration_seeds(config.demos, seed)),
            "episodes": len(episodes), **({"probes": point["probes"], "probe_seconds": point["probe_seconds"]}
                                          if "probes" in point else {}),
            "seconds": time.monotonic() - started}


def _stream_job(config: StudyConfig, stream: str, protocols: Sequence[str], seed: int,
                bags: Sequence[str], base: str | None, shared: Mapping[str, Any] | None = None,
                heldout_bags: Sequence[str] | None = None) -> list[dict[str, Any]]:
    """One policy fine-tuned through the stream under protocols[0] on study seed `seed`'s demonstrations (`bags`,
    in stream order); every protocol of the group (protocols that train on exactly the same statistics, see
    TRAINING_GROUPS) is evaluated under its own evaluation statistics. `shared` ({"state": file, "reference": the
    single-task result}): stage 1 is the first task's single-task reference, trained once (its saved training
    state, its scores and its probes are adopted). `heldout_bags` (stream order): every stage is probed on them
    (fan_ros.policy.continual), the run's `probes` [{stage, step, total_step, task, heldout_loss}]."""
    import torch

    from ..config import load_embodiment
    from ..core.stats_file import NormStats
    from ..policy.continual import ContinualTrainer

    torch.set_num_threads(1)
    started = time.monotonic()
    embodiment = load_embodiment()
    tasks = list(config.streams[stream])
    episodes = [list(_episodes(b)) for b in bags]
    calibration = NormStats.load(config.calibration)
    planners = {p: ProtocolPlanner(p, episodes, embodiment.names, embodiment.names, calibration=calibration, seed=seed)
                for p in protocols}
    probing = heldout_bags is not None and _probes_on(config)
    trainer = ContinualTrainer(planners[protocols[0]], study_observation_spec(), _fine_tuning(config, seed), seed,
                               init=_base_weights(base),
                               heldout=[list(_episodes(b)) for b in heldout_bags] if probing else None,
                               probe_every=config.probe_every)
    probes: list[dict[str, Any]] = []
    k = len(tasks)
    scores = {p: [[None] * k for _ in range(k)] for p in protocols}
    saturation = {p: [[None] * k for _ in range(k)] for p in protocols}
    stages = []
    for stage in range(1, k + 1):
        evaluated: dict[tuple[int, str], Any] = {}  # the same checkpoint under the same statistics: one evaluation
        if stage == 1 and shared is not None:
            from ..policy.train import FitReport
            from .evaluate import Evaluation

            reference = shared["reference"]
            if planners[protocols[0]].plan(1).train.fingerprint != reference["fingerprint"]:
                raise StudyError(f"{protocols[0]} does not train stage 1 under the reference's statistics; it cannot "
                               "adopt the single-task reference as its first stage")
            steps = _fine_tuning(config, seed).steps
            fit = FitReport(steps, steps * config.train.batch_size, 0.0, reference["final_loss"], 0)
            if probing and "probes" not in reference:
                raise StudyError(f"the single-task reference of {tasks[0]} (seed {seed}) was not probed; stage 1 "
                                 "of a probed stream cannot adopt it")
            report = trainer.adopt_stage(1, torch.load(shared["state"], weights_only=True), fit,
                                         reference.get("probes", []) if probing else [])
            evaluated[(0, reference["fingerprint"])] = Evaluation(tasks[0], list(reference["rollouts"]),
                                                                  reference["saturation"], 0)
        else:
            report = trainer.train_stage(stage)
        for protocol, planner in planners.items():
            plan = planner.plan(stage)
            trained = {plan.train.fingerprint, *(s.fingerprint for s in plan.replay.values())}
            if trained != {report.plan.train.fingerprint, *(s.fingerprint for s in report.plan.replay.values())}:
                raise StudyError(f"{protocol} does not train on {protocols[0]}'s statistics; it cannot share its run")
            for j in range(stage):
                key = (j, plan.evaluation[j].fingerprint)
                if key not in evaluated:
                    count = rollouts_for(config, stage, j, k)
                    evaluated[key] = _evaluate(trainer.learner, plan.evaluation[j], tasks[j], config, seed, count)
                scores[protocol][stage - 1][j] = evaluated[key].mean
                saturation[protocol][stage - 1][j] = evaluated[key].saturation
        steps_before = (stage - 1) * config.train.steps  # every stage trains config.train.steps steps
        probes.extend({**p, "total_step": steps_before + p["step"]} for p in report.probes)
        stages.append({"stage": stage, "task": report.task, "train_fingerprint": report.plan.train.fingerprint,
                       "shared_with_reference": stage == 1 and shared is not None,
                       "train_seconds": report.fit.seconds, "samples_per_second": report.fit.samples_per_second,
                       "probe_seconds": report.fit.probe_seconds,
                       "final_loss": report.fit.final_loss, "replay_batches": report.fit.replay_batches,
                       "current_samples": report.current_samples, "buffer_samples": report.buffer_samples,
                       "buffer_episodes": report.buffer_episodes})
    seconds = time.monotonic() - started
    return [{"stream": stream, "protocol": p, "seed": seed, "tasks": tasks, "scores": scores[p],
             "saturation": saturation[p], "stages": stages, "trained_with": protocols[0],
             "demo_seeds": _seed_range(demonstration_seeds(config.demos, seed)),
             # the curve once, in the run that trained (a guest's trained_with names it)
             **({"heldout_seeds": _seed_range(heldout_seeds(config.heldout, seed))} if probing else {}),
             **({"probes": probes} if probing and p == protocols[0] else {}),
             "seconds": seconds}
            for p in protocols]


def training_groups(protocols: Sequence[str]) -> list[list[str]]:
    """Protocols grouped by identical training: ANS-III trains exactly as ANS-I (q(D_k) for the current task,
    q(D_j) for replay) and differs only in evaluating with q(D_1), so one run serves both."""
    names = [Protocol.parse(p).value for p in protocols]
    groups: dict[str, list[str]] = {}
    for name in names:
        host = TRAINING_GROUPS.get(name)
        groups.setdefault(host if host in names else name, []).append(name)
    return [sorted(members, key=lambda n: n != host) for host, members in groups.items()]  # the host trains


# -- the study ----------------------------------------------------------------------------------------------
def _check(config: StudyConfig, kept_calibration: bool = False) -> None:
    """Refuse a configuration that cannot run (`kept_calibration`: the study's folder holds its q(C) already, so
    the file the configuration names need not exist here)."""
    from sim_bridge.tasks import TASKS

    missing = sorted({t for s in config.streams.values() for t in s} - set(TASKS))
    if missing:
        raise StudyError(f"the streams name tasks the simulator does not have: {missing} (tasks: {sorted(TASKS)}); "
                       "choose streams with --streams or --quick")
    unknown = [t for s in config.streams.values() for t in s if t not in TASK_VOCABULARY]
    if unknown:
        raise StudyError(f"tasks {unknown} are not in the policy's task vocabulary {list(TASK_VOCABULARY)}")
    for p in config.protocols:
        Protocol.parse(p)
    if config.calibration != "sim" and not Path(config.calibration).is_file() and not kept_calibration:
        raise StudyError(f"{config.calibration}: calibration statistics q(C) not found (FAN and FAN-exp need them)")
    from ..policy.train import check_device

    check_device(config.train.device)
    if config.demos < 1 or config.rollouts < 1 or config.rollouts_other < 1 or not config.seeds:
        raise StudyError("the study needs demos >= 1, rollouts >= 1 and at least one seed")
    _check_seed_layout(config)


def _check_seed_layout(config: StudyConfig) -> None:
    """Refuse a configuration whose initial states would meet: a seed's demonstrations, another seed's, any
    held-out episodes and the evaluation rollouts must all start from different seeds."""
    if not config.demos_per_seed:
        raise StudyError("demos_per_seed false (every study seed on seed 0's demonstrations) is the layout of studies "
                         "made before issue 25; this code records every seed's own demonstrations only")
    if config.heldout < 0 or config.probe_every < 0:
        raise StudyError(f"heldout and probe_every must be >= 0, got {config.heldout} and {config.probe_every}")
    if config.probe_every > 0 and config.heldout < 1:
        raise StudyError(f"probe_every {config.probe_every} needs held-out episodes to probe on (heldout >= 1; "
                         "probe_every 0 turns the probes off)")
    seeds = [int(s) for s in config.seeds]
    if len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise StudyError(f"study seeds must be distinct and >= 0, got {list(config.seeds)}")
    # (a pilot's seeds are above the study's: refusing overlap with the study's evaluation covers both)
    evaluation = set(evaluation_seeds(max(config.rollouts, config.rollouts_other))) | set(
        evaluation_seeds(max(config.rollouts, config.rollouts_other), config.pilot))
    owner: dict[int, str] = {}  # initial state -> what is recorded from it

    def claim(states: range, what: str) -> None:
        mine = set(states)
        if mine & evaluation:
            raise StudyError(f"{len(mine & evaluation)} evaluation seeds are {what} seeds (from {min(mine & evaluation)}): "
                             f"the scores would be measured on the training set; every demonstration seed must stay "
                             f"below {EVAL_SEED_BASE} (study seeds 0..{EVAL_SEED_BASE // DEMO_SEED_STRIDE - 1}, at most "
                             f"{HELDOUT_SEED_OFFSET} demos)")
        met = sorted(mine & set(owner))
        if met:
            raise StudyError(f"{what} would start from the same initial states as {owner[met[0]]} ({len(met)} seeds "
                             f"from {met[0]}): at most {HELDOUT_SEED_OFFSET} demos and "
                             f"{DEMO_SEED_STRIDE - HELDOUT_SEED_OFFSET} held-out episodes per task")
        owner.update(dict.fromkeys(mine, what))

    for seed in seeds:
        claim(demonstration_seeds(config.demos, seed), f"study seed {seed}'s demonstration")
        if _probes_on(config):
            claim(heldout_seeds(config.heldout, seed), f"study seed {seed}'s held-out episode")


def _job_name(kind: str, key: tuple) -> str:
    """The file a finished job is saved in, under OUT/runs/."""
    if kind == "single":
        task, seed = key
        return f"single-{task}-s{seed}.json"
    stream, group, seed = key
    return f"stream-{stream}-{'+'.join(group)}-s{seed}.json"


def study_key(config: StudyConfig) -> dict[str, Any]:
    """What makes two runs of a study the same study: the configuration (less the worker count and the cache
    folder, which do not change results) and the simulator's code. A results folder holds one study."""
    from .demos import simulator_key

    settings = config.to_json()
    for volatile in ("jobs", "cache"):
        settings.pop(volatile)
    # through JSON, so tuples and lists compare equal with what a saved key reads back as
    return json.loads(json.dumps({"format": PROGRESS_FORMAT, "config": settings, "simulator": simulator_key()}))


#: study.json's format (2: every seed records its own demonstrations; @1 studies shared seed 0's).
PROGRESS_FORMAT = "fan_ros/study-progress@2"


def _refuse_shared_demonstrations(held: Any, folder: Path) -> None:
    """A saved study made before issue 25 (every seed trained on seed 0's demonstrations) is never resumed by this
    code: its finished runs and the ones it would add would train on different data layouts."""
    if isinstance(held, dict) and held.get("format") != PROGRESS_FORMAT and "demos_per_seed" not in held.get("config", {}):
        raise StudyError(f"{folder}: holds a study made before per-seed demonstrations (issue 25: every seed of it "
                         "trained on seed 0's demonstrations; this code records each seed's own), so it cannot be "
                         "resumed without mixing the two: report its results with `fan_ros study --report`, resume it "
                         "with a checkout from before per-seed demonstrations, or start over in another --out")


#: The file in OUT/runs/ that says which study the runs belong to.
PROGRESS_MARKER = "study.json"
#: The q(C) statistics file the study uses, copied into OUT/runs/calibration/ on first use (and the calibration
#: bag it was frozen from, when the study recorded one): a resume, on this machine or any other, reads q(C) there.
CALIBRATION_COPY = "calibration/stats.json"
CALIBRATION_BAG_COPY = "calibration/calibration.mcap"


class StudyProgress:
    """OUT/runs/: every finished job of a study as its own JSON file, written atomically (temporary file,
    fsync, rename), so an interrupted study loses at most the jobs that were running; OUT/runs/study.json says
    which study they belong to, and a folder holding another study's runs is refused. OUT/runs/calibration/ keeps
    the q(C) the study uses (stats.json, and calibration.mcap, the bag it was frozen from) from its first use on:
    the calibration set recomputed on another CPU differs in its last bits, and so would its fingerprint."""

    def __init__(self, out: Path, config: StudyConfig) -> None:
        self.folder = Path(out) / "runs"
        self.key = study_key(config)
        marker = self.folder / PROGRESS_MARKER
        if marker.exists():
            held = _read_json(marker)
            _refuse_shared_demonstrations(held, self.folder)
            if held != self.key:
                changed = sorted(k for k in set(held.get("config", {})) | set(self.key["config"])
                                 if held.get("config", {}).get(k) != self.key["config"].get(k))
                if held.get("simulator") != self.key["simulator"]:
                    changed.append("simulator code")
                raise StudyError(f"{self.folder}: holds runs of another study (differs in: {', '.join(changed)}); "
                               "choose another --out, or delete that folder to start over")
        else:
            self.folder.mkdir(parents=True, exist_ok=True)
            write_json_atomic(marker, self.key)

    def load(self, kind: str, key: tuple) -> Any | None:
        path = self.folder / _job_name(kind, key)
        return _read_json(path) if path.exists() else None

    def save(self, kind: str, key: tuple, result: Any) -> None:
        write_json_atomic(self.folder / _job_name(kind, key), result)

    @property
    def calibration(self) -> Path | None:
        """The study's own q(C) (OUT/runs/calibration/stats.json), once it has one."""
        path = self.folder / CALIBRATION_COPY
        return path if path.exists() else None

    def keep_calibration(self, stats: str | os.PathLike[str]) -> Path:
        """Copy the q(C) file `stats` (and the calibration bag beside it of the same name, if any) into the folder
        and return the copy. In a folder made before studies kept their q(C), the finished runs that trained
        under q(C) must have used these very statistics: the study refuses to go on under others."""
        import shutil

        from ..core.stats_file import NormStats

        stats = Path(stats)
        fingerprint = NormStats.load(stats).fingerprint
        used = self._calibration_of_finished_runs()
        if used is not None and used != fingerprint:
            raise StudyError(
                f"{self.folder}: its finished runs trained under q(C) {used}, but this study would now use "
                f"{fingerprint} ({stats}; the calibration set recomputed on another machine or with other code gives "
                f"other numbers): put the statistics the study began with at {self.folder / CALIBRATION_COPY}, or "
                "start over in another --out")
        for source, name in ((stats.with_suffix(".mcap"), CALIBRATION_BAG_COPY), (stats, CALIBRATION_COPY)):
            if source.is_file():  # the statistics last: their copy is what marks the folder's q(C) as kept
                target = self.folder / name
                target.parent.mkdir(parents=True, exist_ok=True)
                partial = target.with_name(f".{target.name}.{os.getpid()}.partial")
                shutil.copyfile(source, partial)
                os.replace(partial, target)
        return self.folder / CALIBRATION_COPY

    def _calibration_of_finished_runs(self) -> str | None:
        """The q(C) fingerprint the finished FAN runs in the folder trained under; None when no finished run
        depends on q(C). Refuses a folder whose q(C)-dependent runs cannot tell it (FAN-exp runs only: they train
        under q(C) expanded, not q(C) itself)."""
        used, unverifiable = set(), []
        for path in sorted(self.folder.glob("stream-*.json")):
            for run in _read_json(path):
                if run.get("protocol") == Protocol.FAN.value:
                    used.update(stage["train_fingerprint"] for stage in run.get("stages", []))
                elif Protocol.parse(run.get("protocol", "")).needs_calibration:
                    unverifiable.append(path.name)
        if len(used) > 1:
            raise StudyError(f"{self.folder}: its FAN runs trained under several q(C): {sorted(used)}")
        if unverifiable and not used:
            raise StudyError(f"{self.folder}: runs {unverifiable} trained under a q(C) this folder does not hold; put "
                             f"the statistics the study began with at {self.folder / CALIBRATION_COPY}, or start "
                             "over in another --out")
        return next(iter(used), None)


def _read_json(path: Path) -> Any:
    return read_json(path, missing="missing study progress file")


def saved_study_config(out: Path) -> StudyConfig:
    """The configuration of the study saved in `out` (its OUT/runs/study.json), for --resume."""
    marker = Path(out) / "runs" / PROGRESS_MARKER
    saved = read_json(marker, missing="no saved study to resume (run one with --out DIR first)")
    _refuse_shared_demonstrations(saved, marker.parent)
    return StudyConfig.from_json(saved.get("config", {}) if isinstance(saved, dict) else {}, str(marker))


def run_study(config: StudyConfig, log: Callable[[str], None] = print, out: Path | None = None) -> dict[str, Any]:
    """Run every job and return the results (see fan_ros.study.report for what is derived from them). With
    `out`, each finished job is saved under out/runs/ as it finishes and jobs already saved there are not run
    again: the same call after an interruption resumes the study."""
    started = time.monotonic()
    from .demos import simulator_key

    # checked before the folder is marked as this study's: a configuration that cannot run leaves no trace
    _check(config, kept_calibration=out is not None and (Path(out) / "runs" / CALIBRATION_COPY).is_file())
    progress = StudyProgress(out, config) if out is not None else None
    kept = progress.calibration if progress is not None else None
    tasks = sorted({t for s in config.streams.values() for t in s})
    log(f"study: {len(config.streams)} streams x {len(config.protocols)} protocols x {len(config.seeds)} seeds, "
        f"{len(tasks)} tasks, {config.demos} demos each per seed, {config.rollouts} rollouts per score, "
        f"{config.jobs} jobs" + (f"; probed every {config.probe_every} steps on {config.heldout} held-out episodes "
                                 "per task" if _probes_on(config) else "; no held-out probes"))
    single_jobs = [(t, s) for t in tasks for s in config.seeds]
    groups = training_groups(config.protocols)
    # FAN-exp is the coverage ablation's protocol: it runs on the ablation streams only (the paper's SA-2, BI-2)
    stream_jobs = [(name, tuple(g), s) for name in config.streams for g in groups for s in config.seeds
                   if g != [Protocol.FAN_EXP.value] or name in config.ablation_streams]
    results_single: dict[tuple[str, int], dict] = {}
    runs: list[dict] = []
    finished_stream: dict[tuple, list[dict]] = {}
    if progress is not None:
        for key in single_jobs:
            if (saved := progress.load("single", key)) is not None:
                results_single[key] = saved
        for key in stream_jobs:
            if (saved := progress.load("stream", key)) is not None:
                finished_stream[key] = saved
        if results_single or finished_stream:
            log(f"  resuming from {progress.folder}: {len(results_single)} single-task and {len(finished_stream)} "
                f"stream runs already done")
    for saved in finished_stream.values():
        runs.extend(saved)
    workers = max(1, int(config.jobs))
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=_context())
    try:
        # demonstrations first (recorded in parallel, once: they are cached bags), then the training jobs
        # q(C): the study's own copy once it has one (a resume on any machine never recomputes it), else the
        # scripted routine in the simulator (or the given file), copied into the study's folder on first use
        # (settled before waiting for the demonstrations: a folder whose runs used another q(C) is refused at once)
        calibration = (pool.submit(_calibration_job, config.cache) if config.calibration == "sim" and kept is None
                       else None)
        # every seed's own demonstrations, and its held-out episodes (their own initial states), per task
        recordings = [("demos", t, s, config.demos, demonstration_seeds(config.demos, s)[0])
                      for s in config.seeds for t in tasks]
        if _probes_on(config):
            recordings += [("heldout", t, s, config.heldout, heldout_seeds(config.heldout, s)[0])
                           for s in config.seeds for t in tasks]
        recorded = pool.map(_demo_job, [(config.cache, t, n, first) for _, t, _, n, first in recordings])
        if calibration is not None:
            config = replace(config, calibration=calibration.result())
            log(f"  calibration set C (the scripted routine in the simulator): {config.calibration}")
        config = replace(config, calibration=str(study_calibration(progress, config.calibration, kept, log)))
        bags: dict[tuple[str, int], str] = {}  # (task, study seed) -> its demonstrations
        heldout: dict[tuple[str, int], str] = {}  # (task, study seed) -> its held-out episodes
        for (kind, t, s, _, _), path in zip(recordings, recorded):
            (bags if kind == "demos" else heldout)[(t, s)] = path
            log(f"  {kind} {t} seed {s}: {path}")
        demo_seconds = time.monotonic() - started
        bases: dict[int, str | None] = {s: None for s in config.seeds}
        if config.pretrain is not None:  # one base per seed, before anything fine-tunes it
            bases = dict(zip(config.seeds, pool.map(_pretrain_job, [config] * len(config.seeds), config.seeds)))
            for s, path in bases.items():
                log(f"  pretrained base, seed {s}: {path}")
        pretrain_seconds = time.monotonic() - started - demo_seconds
        # a stream whose stage 1 is the first task's single-task reference (SHARES_FIRST_STAGE) waits for that
        # reference and adopts its training; the others start at once
        state_dir = progress.folder if progress is not None else Path(tempfile.mkdtemp(prefix="fan_ros_study_"))
        firsts = {(config.streams[n][0], s) for n, g, s in stream_jobs if g[0] in SHARES_FIRST_STAGE}

        def state_file(task: str, seed: int) -> Path:
            return state_dir / f"state-single-{task}-s{seed}.pt"

        def submit_stream(n: str, g: tuple, s: int):
            shared = None
            first = (config.streams[n][0], s)
            if g[0] in SHARES_FIRST_STAGE and first in results_single and state_file(*first).exists():
                shared = {"state": str(state_file(*first)), "reference": results_single[first]}
            return pool.submit(_stream_job, config, n, g, s, [bags[(t, s)] for t in config.streams[n]], bases[s], shared,
                               [heldout[(t, s)] for t in config.streams[n]] if heldout else None)

        futures: dict[Any, tuple[str, tuple]] = {}
        for t, s in single_jobs:
            if (t, s) in results_single:
                continue
            state = str(state_file(t, s)) if (t, s) in firsts else None
            futures[pool.submit(_single_task_job, config, t, bags[(t, s)], s, bases[s], state,
                                heldout.get((t, s)))] = ("single", (t, s))
        waiting = []  # stream jobs waiting for their first task's reference
        for n, g, s in stream_jobs:
            if (n, g, s) in finished_stream:
                continue
            if g[0] in SHARES_FIRST_STAGE and (config.streams[n][0], s) not in results_single:
                waiting.append((n, g, s))
            else:
                futures[submit_stream(n, g, s)] = ("stream", (n, g, s))
        total = len(futures) + len(waiting)
        done = 0
        work_started = time.monotonic()
        pending = set(futures)
        while pending:
            finished, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in finished:
                kind, key = futures[future]
                result = future.result()
                done += 1
                if progress is not None:
                    progress.save(kind, key, result)
                left = total - done
                eta = (time.monotonic() - work_started) / done * left
                eta_text = f"~{eta / 60:.0f} min left" if left else "done"
                if kind == "single":
                    results_single[key] = result
                    log(f"  [{done}/{total}] single-task {key[0]} seed {key[1]}: {result['score']:.1f} "
                        f"({result['seconds']:.0f} s; {eta_text})")
                    for job in [j for j in waiting if (config.streams[j[0]][0], j[2]) == key]:
                        waiting.remove(job)
                        new = submit_stream(*job)
                        futures[new] = ("stream", job)
                        pending.add(new)
                else:
                    runs.extend(result)
                    finals = "; ".join(f"{r['protocol']} {' '.join(f'{v:.0f}' for v in r['scores'][-1])}" for r in result)
                    log(f"  [{done}/{total}] {key[0]} seed {key[2]}: final {finals} ({result[0]['seconds']:.0f} s; "
                        f"{eta_text})")
    except BaseException:
        # Ctrl-C or a failed job: stop the workers now instead of waiting for the running jobs; what finished
        # is saved already
        for process in list(getattr(pool, "_processes", {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    for run in runs:
        run["single_task"] = [results_single[(t, run["seed"])]["score"] for t in run["tasks"]]
        run["AS"] = metrics.average_score(run["scores"])
        run["BWT"] = metrics.backward_transfer(run["scores"]) if len(run["tasks"]) > 1 else None
        run["FWT"] = metrics.forward_transfer(run["scores"], run["single_task"]) if len(run["tasks"]) > 1 else None
    order = {(n, Protocol.parse(p).value, s): i for i, (n, p, s) in
             enumerate((n, p, s) for n in config.streams for p in config.protocols for s in config.seeds)}
    runs.sort(key=lambda r: order[(r["stream"], r["protocol"], r["seed"])])
    train_rates = [st["samples_per_second"] for r in runs for st in r["stages"] if not st.get("shared_with_reference")]
    coverage = _coverage(config, {t: bags[(t, config.seeds[0])] for t in tasks})
    coverage["seed"] = config.seeds[0]
    return {
        "format": "fan_ros/study@1",
        "config": config.to_json(),
        "demonstrations": demonstration_layout(config),
        "simulator": simulator_key(),
        "calibration_fingerprint": _fingerprint(config.calibration),
        "calibration_file": config.calibration,
        "runs": runs,
        "single_task": [results_single[k] for k in single_jobs],
        "coverage": coverage,
        "timing": {"wall_seconds": time.monotonic() - started, "demo_seconds": demo_seconds,
                   "pretrain_seconds": pretrain_seconds,
                   "training_samples_per_second_median": float(np.median(train_rates)) if train_rates else None,
                   "jobs": workers, "cpus": os.cpu_count()},
    }


def demonstration_layout(config: StudyConfig) -> dict[str, Any]:
    """What results record of where each seed's data comes from: per study seed, [first, last] initial state of
    its demonstrations and of its held-out episodes, per task."""
    return {"layout": "per-seed", "per_task": config.demos,
            "heldout_per_task": config.heldout if _probes_on(config) else 0,
            "seeds": {str(s): {"demonstrations": _seed_range(demonstration_seeds(config.demos, s)),
                               **({"heldout": _seed_range(heldout_seeds(config.heldout, s))} if _probes_on(config)
                                  else {})} for s in config.seeds},
            "evaluation": _seed_range(evaluation_seeds(max(config.rollouts, config.rollouts_other), config.pilot)),
            **({"pilot": True} if config.pilot else {})}


def _coverage(config: StudyConfig, bags: Mapping[str, str]) -> dict[str, Any]:
    """On one seed's demonstrations (`bags`: task -> bag): the coverage ablation's intervals (q(D_1) of each
    ablation stream's first task, q(C), q(C_exp)) with the
    amplification of q(D_1) against q(C), and for every task the share of its actions q(C) leaves outside
    [-1, 1] and how much of q(C)'s width its actions use (under 1: over-coverage compresses the task)."""
    from sim_bridge.tasks import get_task

    from ..bagio.dataset import load_episodes
    from ..config import load_embodiment
    from ..calibration.coverage import amplification, outside_share
    from ..core.stats_file import NormStats

    embodiment = load_embodiment()
    names = embodiment.names
    # actions and states only: the policy's context (forward kinematics, object poses) is not needed here
    episodes_of = {task: load_episodes(bag, embodiment, at_actions=True) for task, bag in bags.items()}
    calibration = NormStats.load(config.calibration)

    def intervals(stats: NormStats) -> dict[str, list[float]]:
        return {"q01": [float(v) for v in stats.action.q01], "q99": [float(v) for v in stats.action.q99]}

    out: dict[str, Any] = {"names": list(names), "q(C)": intervals(calibration), "streams": {}, "tasks": {}}
    for task, episodes in episodes_of.items():
        own = ProtocolPlanner(Protocol.ANS_I, [episodes], names, names).task_stats(0)
        share, per_dim = outside_share(calibration, np.concatenate([e.actions for e in episodes]))
        used = own.action.width / np.maximum(calibration.action.width, 1e-12)
        active = np.flatnonzero(embodiment.single_arm_mask if get_task(task).single_arm else np.ones(len(names), bool))
        narrowest = int(active[np.argmin(own.action.width[active])])
        out["tasks"][task] = {"outside_q(C)": share, "outside_q(C)_per_dim": [float(v) for v in per_dim],
                              "width_share_of_q(C)": [float(v) for v in used], "q(D)": intervals(own),
                              "narrowest_active_width": float(own.action.width[narrowest]),
                              "narrowest_active_dim": names[narrowest]}
    for stream in config.streams:
        first = config.streams[stream][0]
        planner = ProtocolPlanner(Protocol.FAN_EXP, [episodes_of[first]], names, names, calibration=calibration)
        d1 = planner.task_stats(0)
        amp = amplification(d1, calibration)
        narrow = min(config.streams[stream], key=lambda t: out["tasks"][t]["narrowest_active_width"])
        out["streams"][stream] = {"first_task": first, "q(D_1)": intervals(d1), "q(C_exp)": intervals(planner.plan(1).train),
                                  "amplification_max": amp.max, "amplification_dim": amp.argmax,
                                  "degenerate_in_q(D_1)": list(amp.degenerate),
                                  "narrowest_active_width": out["tasks"][narrow]["narrowest_active_width"],
                                  "narrowest_active": f"{narrow} {out['tasks'][narrow]['narrowest_active_dim']}"}
    return out


def study_calibration(progress: "StudyProgress | None", calibration: str, kept: Path | None,
                       log: Callable[[str], None]) -> Path:
    """The q(C) file the study's jobs read: the folder's copy when it has one (checked against the file the
    configuration names, if that exists here), else `calibration` copied into the folder (without a folder:
    `calibration` itself)."""
    from ..core.stats_file import NormStats

    if progress is None:
        return Path(calibration)
    if kept is None:
        kept = progress.keep_calibration(calibration)
        log(f"  q(C) {NormStats.load(kept).fingerprint}: kept in {kept} (a resume reads it from there)")
        return kept
    fingerprint = NormStats.load(kept).fingerprint
    if calibration != "sim" and Path(calibration).is_file() and NormStats.load(calibration).fingerprint != fingerprint:
        raise StudyError(f"{calibration}: holds q(C) {NormStats.load(calibration).fingerprint}, but the study in "
                         f"{progress.folder} began with {fingerprint} (kept in {kept}): refusing to mix them")
    log(f"  q(C) {fingerprint}: the study's own, from {kept} (not recomputed)")
    return kept


def _fingerprint(path: str) -> str:
    from ..core.stats_file import NormStats

    return NormStats.load(path).fingerprint


def _context():
    import multiprocessing

    # a fresh interpreter per worker: no torch thread pools or pybullet clients inherited from the parent
    return multiprocessing.get_context("spawn")


def write_results(results: Mapping[str, Any], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    return write_json_atomic(out / "results.json", results)
