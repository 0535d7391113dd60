"""`fan_ros study`: task streams x normalization protocols x seeds, as the paper's Experiments section.

For every (stream, protocol, seed) one policy is fine-tuned through the stream's tasks with experience replay
(fan_ros.policy.continual); after stage i every task j <= i is scored with `rollouts` simulated rollouts under
the protocol's evaluation statistics, giving the score matrix c[i][j]. Single-task references c_ST[j] (task j
alone, from scratch, under its own q(D_j)) give FWT. Runs are independent jobs spread over `jobs` processes.
Everything is seeded: the demonstrations (expert seeds 0..N-1), the evaluation initial states (seeds
EVAL_SEED_BASE + r, the same for every method), the model initialisation, replay selection, batch sampling and
the flow head's noise (from the study seed).
"""

from __future__ import annotations

import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from ..core import metrics
from ..core.errors import FanError
from ..core.protocols import Protocol, ProtocolPlanner
from ..policy.train import TrainConfig

__all__ = ["PAPER_STREAMS", "QUICK_STREAMS", "TASK_VOCABULARY", "StudyConfig", "run_study", "EVAL_SEED_BASE"]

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
#: Evaluation initial states: seeds EVAL_SEED_BASE + r (demonstrations use seeds 0..N-1).
EVAL_SEED_BASE = 100_000
#: Protocols whose training is identical to another's (guest -> host): evaluated on the host's run.
TRAINING_GROUPS = {Protocol.ANS_III.value: Protocol.ANS_I.value}
#: The paper's coverage ablation streams (q(D_1) = ANS-II, q(C) = FAN, q(C_exp) = FAN-exp, all fixed).
ABLATION_STREAMS = ("SA-2", "BI-2")


@dataclass(frozen=True)
class StudyConfig:
    streams: Mapping[str, Sequence[str]] = field(default_factory=lambda: dict(PAPER_STREAMS))
    protocols: Sequence[str] = tuple(p.value for p in Protocol)
    seeds: Sequence[int] = (0, 1)
    demos: int = 40  # expert demonstrations per task
    rollouts: int = 10  # per (checkpoint, task) score
    # 5000 steps per stage: one seed of the full study in ~70 min on 2 cores (bench/results/study); 12000 steps
    # train better policies (single-task push_box 82 vs 18, hang_cup 64 vs 0) at 2.4x the time
    train: TrainConfig = TrainConfig(head="flow", chunk=8, hidden=128, layers=3, steps=5000, batch_size=256)
    execute: int = 4  # control steps of each predicted chunk executed before replanning
    calibration: str = "sim"  # "sim": the scripted calibration routine played in the simulator; or a stats file
    ablation_streams: Sequence[str] = ABLATION_STREAMS
    jobs: int = 2
    cache: str = "build/study/cache"

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        out["streams"] = {k: list(v) for k, v in self.streams.items()}
        out["train"] = self.train.to_json()
        return out


# -- jobs (run in worker processes) -------------------------------------------------------------------------
@lru_cache(maxsize=None)
def _episodes(path: str):
    from ..config import load_embodiment
    from .demos import load_demos

    return tuple(load_demos(Path(path), load_embodiment()))


@lru_cache(maxsize=1)
def _world():
    from sim_bridge.world import BimanualWorld

    return BimanualWorld(0, "empty", renderer="tiny")


def _spec():
    from ..policy.features import ObservationSpec
    from .context import CONTEXT_DIM, CONTEXT_LAYOUT

    return ObservationSpec(14, CONTEXT_DIM, CONTEXT_LAYOUT, TASK_VOCABULARY)


def _evaluate(learner, stats, task_name: str, config: StudyConfig, seed: int):
    from sim_bridge.tasks import get_task

    from ..config import load_embodiment
    from .evaluate import evaluate

    seeds = range(EVAL_SEED_BASE, EVAL_SEED_BASE + config.rollouts)
    return evaluate(learner, stats, load_embodiment(), get_task(task_name), _world(), seeds,
                    execute=config.execute, noise_seed=seed)


def _calibration_job(cache: str) -> str:
    from ..config import load_embodiment
    from .demos import calibration_file

    return str(calibration_file(Path(cache), load_embodiment(), log=lambda line: None))


def _demo_job(args: tuple[str, str, int]) -> str:
    from ..config import load_embodiment
    from .demos import demo_bag

    cache, task, demos = args
    return str(demo_bag(Path(cache), task, demos, 0, load_embodiment(), log=lambda line: None))


def _single_task_job(config: StudyConfig, task: str, bag: str, seed: int) -> dict[str, Any]:
    import torch

    from ..config import load_embodiment
    from ..policy.features import episode_arrays
    from ..policy.train import Learner

    torch.set_num_threads(1)
    started = time.monotonic()
    embodiment = load_embodiment()
    episodes = list(_episodes(bag))
    stats = ProtocolPlanner(Protocol.ANS_I, [episodes], embodiment.names, embodiment.names, seed=seed).plan(1).train
    learner = Learner(_spec(), replace(config.train, seed=seed))
    fit = learner.fit(episode_arrays(episodes, stats, learner.spec, config.train.chunk), config.train.steps)
    ev = _evaluate(learner, stats, task, config, seed)
    return {"task": task, "seed": seed, "score": ev.mean, "rollouts": ev.scores, "saturation": ev.saturation,
            "train_seconds": fit.seconds, "samples_per_second": fit.samples_per_second,
            "seconds": time.monotonic() - started}


def _stream_job(config: StudyConfig, stream: str, protocols: Sequence[str], seed: int,
                bags: Sequence[str]) -> list[dict[str, Any]]:
    """One policy fine-tuned through the stream under protocols[0]; every protocol of the group (protocols that
    train on exactly the same statistics, see TRAINING_GROUPS) is evaluated under its own evaluation statistics."""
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
    trainer = ContinualTrainer(planners[protocols[0]], _spec(), replace(config.train, seed=seed), seed)
    k = len(tasks)
    scores = {p: [[None] * k for _ in range(k)] for p in protocols}
    saturation = {p: [[None] * k for _ in range(k)] for p in protocols}
    stages = []
    for stage in range(1, k + 1):
        report = trainer.train_stage(stage)
        evaluated: dict[tuple[int, str], Any] = {}  # the same checkpoint under the same statistics: one evaluation
        for protocol, planner in planners.items():
            plan = planner.plan(stage)
            trained = {plan.train.fingerprint, *(s.fingerprint for s in plan.replay.values())}
            if trained != {report.plan.train.fingerprint, *(s.fingerprint for s in report.plan.replay.values())}:
                raise FanError(f"{protocol} does not train on {protocols[0]}'s statistics; it cannot share its run")
            for j in range(stage):
                key = (j, plan.evaluation[j].fingerprint)
                if key not in evaluated:
                    evaluated[key] = _evaluate(trainer.learner, plan.evaluation[j], tasks[j], config, seed)
                scores[protocol][stage - 1][j] = evaluated[key].mean
                saturation[protocol][stage - 1][j] = evaluated[key].saturation
        stages.append({"stage": stage, "task": report.task, "train_fingerprint": report.plan.train.fingerprint,
                       "train_seconds": report.fit.seconds, "samples_per_second": report.fit.samples_per_second,
                       "final_loss": report.fit.final_loss, "replay_batches": report.fit.replay_batches,
                       "current_samples": report.current_samples, "buffer_samples": report.buffer_samples,
                       "buffer_episodes": report.buffer_episodes})
    seconds = time.monotonic() - started
    return [{"stream": stream, "protocol": p, "seed": seed, "tasks": tasks, "scores": scores[p],
             "saturation": saturation[p], "stages": stages, "trained_with": protocols[0], "seconds": seconds}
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
def _check(config: StudyConfig) -> None:
    from sim_bridge.tasks import TASKS

    missing = sorted({t for s in config.streams.values() for t in s} - set(TASKS))
    if missing:
        raise FanError(f"the streams name tasks the simulator does not have: {missing} (tasks: {sorted(TASKS)}); "
                       "choose streams with --streams or --quick")
    unknown = [t for s in config.streams.values() for t in s if t not in TASK_VOCABULARY]
    if unknown:
        raise FanError(f"tasks {unknown} are not in the policy's task vocabulary {list(TASK_VOCABULARY)}")
    for p in config.protocols:
        Protocol.parse(p)
    if config.calibration != "sim" and not Path(config.calibration).is_file():
        raise FanError(f"{config.calibration}: calibration statistics q(C) not found (FAN and FAN-exp need them)")
    if config.demos < 1 or config.rollouts < 1 or not config.seeds:
        raise FanError("the study needs demos >= 1, rollouts >= 1 and at least one seed")


def run_study(config: StudyConfig, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run every job and return the results (see fan_ros.study.report for what is derived from them)."""
    _check(config)
    started = time.monotonic()
    from .demos import simulator_key

    tasks = sorted({t for s in config.streams.values() for t in s})
    log(f"study: {len(config.streams)} streams x {len(config.protocols)} protocols x {len(config.seeds)} seeds, "
        f"{len(tasks)} tasks, {config.demos} demos each, {config.rollouts} rollouts per score, {config.jobs} jobs")
    single_jobs = [(t, s) for t in tasks for s in config.seeds]
    groups = training_groups(config.protocols)
    stream_jobs = [(name, tuple(g), s) for name in config.streams for g in groups for s in config.seeds]
    results_single: dict[tuple[str, int], dict] = {}
    runs: list[dict] = []
    workers = max(1, int(config.jobs))
    with ProcessPoolExecutor(max_workers=workers, mp_context=_context()) as pool:
        # demonstrations first (recorded in parallel, once: they are cached bags), then the training jobs
        calibration = pool.submit(_calibration_job, config.cache) if config.calibration == "sim" else None
        bags = dict(zip(tasks, pool.map(_demo_job, [(config.cache, t, config.demos) for t in tasks])))
        for task in tasks:
            log(f"  demos {task}: {bags[task]}")
        if calibration is not None:
            config = replace(config, calibration=calibration.result())
            log(f"  calibration set C (the scripted routine in the simulator): {config.calibration}")
        demo_seconds = time.monotonic() - started
        futures = {pool.submit(_single_task_job, config, t, bags[t], s): ("single", (t, s)) for t, s in single_jobs}
        futures.update({pool.submit(_stream_job, config, n, p, s, [bags[t] for t in config.streams[n]]): ("stream", (n, p, s))
                        for n, p, s in stream_jobs})
        done = 0
        from concurrent.futures import as_completed

        for future in as_completed(futures):
            kind, key = futures[future]
            result = future.result()
            done += 1
            if kind == "single":
                results_single[key] = result
                log(f"  [{done}/{len(futures)}] single-task {key[0]} seed {key[1]}: {result['score']:.1f} "
                    f"({result['seconds']:.0f} s)")
            else:
                runs.extend(result)
                finals = "; ".join(f"{r['protocol']} {' '.join(f'{v:.0f}' for v in r['scores'][-1])}" for r in result)
                log(f"  [{done}/{len(futures)}] {key[0]} seed {key[2]}: final {finals} ({result[0]['seconds']:.0f} s)")
    for run in runs:
        run["single_task"] = [results_single[(t, run["seed"])]["score"] for t in run["tasks"]]
        run["AS"] = metrics.average_score(run["scores"])
        run["BWT"] = metrics.backward_transfer(run["scores"]) if len(run["tasks"]) > 1 else None
        run["FWT"] = metrics.forward_transfer(run["scores"], run["single_task"]) if len(run["tasks"]) > 1 else None
    order = {(n, Protocol.parse(p).value, s): i for i, (n, p, s) in
             enumerate((n, p, s) for n in config.streams for p in config.protocols for s in config.seeds)}
    runs.sort(key=lambda r: order[(r["stream"], r["protocol"], r["seed"])])
    train_rates = [st["samples_per_second"] for r in runs for st in r["stages"]]
    coverage = _coverage(config, bags)
    return {
        "format": "fan_ros/study@1",
        "config": config.to_json(),
        "simulator": simulator_key(),
        "calibration_fingerprint": _fingerprint(config.calibration),
        "calibration_file": config.calibration,
        "runs": runs,
        "single_task": [results_single[k] for k in single_jobs],
        "coverage": coverage,
        "timing": {"wall_seconds": time.monotonic() - started, "demo_seconds": demo_seconds,
                   "training_samples_per_second_median": float(np.median(train_rates)) if train_rates else None,
                   "jobs": workers, "cpus": os.cpu_count()},
    }


def _coverage(config: StudyConfig, bags: Mapping[str, str]) -> dict[str, Any]:
    """The coverage ablation's intervals (q(D_1) of each ablation stream's first task, q(C), q(C_exp)) with the
    amplification of q(D_1) against q(C), and for every task the share of its actions q(C) leaves outside
    [-1, 1] and how much of q(C)'s width its actions use (under 1: over-coverage compresses the task)."""
    from ..bagio.dataset import load_episodes
    from ..config import load_embodiment
    from ..core.coverage import amplification, outside_share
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
        out["tasks"][task] = {"outside_q(C)": share, "outside_q(C)_per_dim": [float(v) for v in per_dim],
                              "width_share_of_q(C)": [float(v) for v in used], "q(D)": intervals(own)}
    for stream in config.ablation_streams:
        if stream not in config.streams:
            continue
        first = config.streams[stream][0]
        planner = ProtocolPlanner(Protocol.FAN_EXP, [episodes_of[first]], names, names, calibration=calibration)
        d1 = planner.task_stats(0)
        amp = amplification(d1, calibration)
        out["streams"][stream] = {"first_task": first, "q(D_1)": intervals(d1), "q(C_exp)": intervals(planner.plan(1).train),
                                  "amplification_max": amp.max, "amplification_dim": amp.argmax,
                                  "degenerate_in_q(D_1)": list(amp.degenerate)}
    return out


def _fingerprint(path: str) -> str:
    from ..core.stats_file import NormStats

    return NormStats.load(path).fingerprint


def _context():
    import multiprocessing

    # a fresh interpreter per worker: no torch thread pools or pybullet clients inherited from the parent
    return multiprocessing.get_context("spawn")


def write_results(results: Mapping[str, Any], out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "results.json"
    path.write_text(json.dumps(results, indent=1) + "\n")
    return path
