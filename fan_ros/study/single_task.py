"""One task learned alone: train a policy on its demonstrations under given statistics and score it along the
way (a learning curve), the study's single-task reference c_ST and `bench/single_task.py`'s unit of work.

The run is one training schedule of max(checkpoints) steps fitted in pieces (Learner.fit's `schedule`), so the
score at the last checkpoint is exactly that of a single fit of that length; the earlier points show where
the curve flattens (they are scored mid-schedule, at a higher learning rate than a run that ends there).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any, Callable, Sequence

from .errors import StudyError
from ..core.protocols import Episode
from ..core.stats_file import NormStats
from ..policy.features import ObservationSpec, episode_arrays
from ..policy.probes import HeldoutProbe
from ..policy.train import Learner, TrainConfig

__all__ = ["learning_curve"]


def learning_curve(task_name: str, episodes: Sequence[Episode], stats: NormStats, spec: ObservationSpec,
                   config: TrainConfig, checkpoints: Sequence[int], *, eval_seeds: Sequence[int], execute: int,
                   world, embodiment, noise_seed: int = 0, init=None,
                   log: Callable[[str], None] = lambda line: None,
                   after_fit: Callable[[int, Learner, Any], None] | None = None,
                   heldout: Sequence[Episode] = (), probe_every: int = 0) -> list[dict[str, Any]]:
    """Train on `episodes` under `stats` (from the weights `init`, e.g. a pretrained base, or from scratch) and
    evaluate at each step count of `checkpoints` (ascending) on the rollouts from `eval_seeds`; one dict per
    checkpoint: steps, score (mean), rollouts, saturation, loss and the training and evaluation seconds so far.
    `after_fit(steps, learner, fit_report)` is called after each piece of training, before it is scored.
    With `heldout` episodes and `probe_every` > 0, each point also holds `probes` ({step, task, heldout_loss},
    fan_ros.policy.probes, under `stats`, seeded by config.seed) taken during its piece of training and
    `probe_seconds`, their time (not in the training seconds)."""
    from sim_bridge.tasks import get_task

    from .evaluate import evaluate

    points = [int(c) for c in checkpoints]
    if not points or points != sorted(set(points)) or points[0] < 1:
        raise StudyError(f"learning curve checkpoints must be ascending positive step counts, got {list(checkpoints)}")
    total = points[-1]
    config = replace(config, steps=total)
    learner = Learner(spec, config, action_dim=len(stats.action.names), init=init)
    arrays = episode_arrays(episodes, stats, spec, config.chunk)
    task = get_task(task_name)
    probe = HeldoutProbe({task_name: heldout}, spec, config.chunk, config.seed) if heldout and probe_every > 0 else None
    out: list[dict[str, Any]] = []
    done, train_seconds, eval_seconds = 0, 0.0, 0.0
    for point in points:
        probes: list[dict[str, Any]] = []
        recorder = None if probe is None else probe.recorder(learner, {task_name: stats}, probes)
        fit = learner.fit(arrays, point - done, schedule=(done, total), probe=recorder, probe_every=probe_every)
        done = point
        train_seconds += fit.seconds
        if after_fit is not None:
            after_fit(point, learner, fit)
        started = time.monotonic()
        ev = evaluate(learner, stats, embodiment, task, world, eval_seeds, execute=execute, noise_seed=noise_seed)
        eval_seconds += time.monotonic() - started
        out.append({"steps": point, "score": ev.mean, "rollouts": ev.scores, "saturation": ev.saturation,
                    "nonfinite": ev.nonfinite, "loss": fit.final_loss, "samples_per_second": fit.samples_per_second,
                    "train_seconds": train_seconds, "eval_seconds": eval_seconds,
                    **({"probes": probes, "probe_seconds": fit.probe_seconds} if probe is not None else {})})
        log(f"    {task_name} {point:6d} steps: score {ev.mean:5.1f}  loss {fit.final_loss:.4f}  "
            f"({train_seconds:.0f} s training, {eval_seconds:.0f} s scoring)")
    return out
