"""Single-task policies: how well the study's learner does each task alone, under the task's own statistics
q(D_j) and under the frozen calibration statistics q(C), with a learning curve (score after each step count).

    python bench/single_task.py [--tasks a,b] [--demos 100] [--steps 5000,10000] [--rollouts 20]
                                [--stats own,calibration] [--out bench/results/single_task] [--jobs 1]
                                [--from-scratch] [--pretrain-steps 16000] [--pretrain-episodes 60]

As in the study, each policy is the pretrained base (fan_ros.study.pretrain: generic motions, none of the
benchmark tasks) fine-tuned on the task alone at the fine-tuning rate; --from-scratch trains a fresh model.

Every (task, statistics) curve is saved to OUT/results.json as soon as it finishes; re-running the same
command skips the curves already there (a changed learner or simulator starts a new file: the config key is
part of each entry). Demonstrations and q(C) come from the study's cache (fan_ros.study.demos: the experts
teleoperated through the simulated hand, q(C) the calibration routine played through the same hand).
Scores are means over `--rollouts` rollouts on unseen seeds (the study's evaluation seeds).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

# the repo root first: this folder's sim_bridge.py would shadow the package
ROOT = Path(__file__).resolve().parents[1]
sys.path[0:1] = [str(ROOT)]


@dataclass(frozen=True)
class Job:
    task: str
    stats: str  # "own" (q(D_j)) or "calibration" (q(C))
    demos: int
    steps: tuple[int, ...]
    rollouts: int
    chunk: int
    execute: int
    hidden: int
    layers: int
    ema: float
    lr: float
    seed: int
    pretrain: dict | None  # PretrainConfig as a dict, None from scratch
    cache: str
    device: str = "cpu"

    def key(self) -> str:
        from fan_ros.study.demos import simulator_key

        d = asdict(self)
        d.pop("cache")
        d.pop("device")
        d["simulator"] = simulator_key()
        return json.dumps(d, sort_keys=True)


def train_config(job: Job):
    from fan_ros.policy.train import TrainConfig

    lr = job.pretrain["finetune_lr"] if job.pretrain else job.lr
    return TrainConfig(head="flow", chunk=job.chunk, hidden=job.hidden, layers=job.layers, steps=max(job.steps),
                       batch_size=256, lr=lr, seed=job.seed, ema_decay=job.ema, device=job.device)


def base_job(job: Job) -> str | None:
    """The pretrained base this job fine-tunes (made on first use, so before the jobs that share it)."""
    if job.pretrain is None:
        return None
    import torch

    from fan_ros.config import load_embodiment
    from fan_ros.study.pretrain import PretrainConfig, pretrained_base
    from fan_ros.study.runner import study_observation_spec

    torch.set_num_threads(1)
    return str(pretrained_base(Path(job.cache), PretrainConfig(**job.pretrain), train_config(job), job.seed,
                               study_observation_spec(), load_embodiment(), log=lambda line: print(line, flush=True)))


def run_job(job: Job) -> dict:
    import torch

    from fan_ros.config import load_embodiment
    from fan_ros.core.protocols import Protocol, ProtocolPlanner
    from fan_ros.core.stats_file import NormStats
    from fan_ros.demos.load import load_demos
    from fan_ros.study.demos import calibration_file, demo_bag
    from fan_ros.study.runner import evaluation_seeds, study_observation_spec
    from fan_ros.study.single_task import learning_curve
    from sim_bridge.world import BimanualWorld

    torch.set_num_threads(1)
    started = time.monotonic()
    emb = load_embodiment()
    bag = demo_bag(Path(job.cache), job.task, job.demos, 0, emb, log=lambda line: None)
    episodes = load_demos(bag, emb)
    if job.stats == "own":
        stats = ProtocolPlanner(Protocol.ANS_I, [episodes], emb.names, emb.names).plan(1).train
    else:
        stats = NormStats.load(calibration_file(Path(job.cache), emb, log=lambda line: None))
    config = train_config(job)
    base = base_job(job)
    init = None
    if base is not None:
        from fan_ros.study.pretrain import load_base_weights

        init = load_base_weights(Path(base))
    with BimanualWorld(0, "empty", renderer="tiny") as world:
        curve = learning_curve(job.task, episodes, stats, study_observation_spec(), config, job.steps,
                               eval_seeds=evaluation_seeds(job.rollouts), execute=job.execute,
                               world=world, embodiment=emb, noise_seed=job.seed, init=init,
                               log=lambda line: print(line, flush=True))
    return {"key": job.key(), "task": job.task, "stats": job.stats, "fingerprint": stats.fingerprint,
            "curve": curve, "score": curve[-1]["score"], "seconds": time.monotonic() - started}


def report(entries: list[dict], tasks: list[str], stats_kinds: list[str]) -> str:
    by = {(e["task"], e["stats"]): e for e in entries}
    label = {"own": "q(D_j)", "calibration": "q(C)"}
    lines = ["| task | " + " | ".join(f"{label[s]} final" for s in stats_kinds) + " | curves (steps: score) |",
             "|---|" + "---:|" * len(stats_kinds) + "---|"]
    for task in tasks:
        cells, curves = [], []
        for s in stats_kinds:
            e = by.get((task, s))
            cells.append("-" if e is None else f"{e['score']:.1f}")
            if e is not None:
                curves.append(f"{label[s]} " + ", ".join(f"{p['steps']}: {p['score']:.0f}" for p in e["curve"]))
        lines.append(f"| {task} | " + " | ".join(cells) + " | " + "; ".join(curves) + " |")
    for s in stats_kinds:
        done = [by[(t, s)]["score"] for t in tasks if (t, s) in by]
        if done:
            lines.append(f"\n{label[s]}: {sum(v >= 85 for v in done)} of {len(done)} tasks >= 85, "
                         f"mean {sum(done) / len(done):.1f}")
    return "\n".join(lines)


def main() -> None:
    from fan_ros.core.jsonio import write_json_atomic, write_text_atomic
    from sim_bridge.tasks import TASKS

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--stats", default="own,calibration", help="own (q(D_j)) and/or calibration (q(C))")
    ap.add_argument("--demos", type=int, default=100)
    ap.add_argument("--steps", default="5000,10000", help="the learning curve's checkpoints")
    ap.add_argument("--rollouts", type=int, default=20)
    ap.add_argument("--chunk", type=int, default=16)
    ap.add_argument("--execute", type=int, default=8)
    ap.add_argument("--hidden", type=int, default=128)
    ap.add_argument("--layers", type=int, default=3)
    ap.add_argument("--ema", type=float, default=0.999)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--from-scratch", action="store_true", help="a fresh model instead of the pretrained base")
    ap.add_argument("--pretrain-steps", type=int, default=None, help="the base's pretraining steps (study default)")
    ap.add_argument("--pretrain-episodes", type=int, default=None, help="episodes per pretraining motion (study default)")
    ap.add_argument("--finetune-lr", type=float, default=None, help="peak fine-tuning rate (study default)")
    ap.add_argument("--device", default="cpu", help="cpu or cuda (not part of the results' key)")
    ap.add_argument("--cache", default=str(ROOT / "build" / "study" / "cache"))
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "single_task"))
    args = ap.parse_args()
    tasks = [t for t in args.tasks.split(",") if t]
    kinds = [s for s in args.stats.split(",") if s]
    unknown = [t for t in tasks if t not in TASKS] + [s for s in kinds if s not in ("own", "calibration")]
    if unknown:
        sys.exit(f"single_task: unknown task or statistics {unknown} (tasks {sorted(TASKS)}; stats own, calibration)")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results_path = out / "results.json"
    entries = json.loads(results_path.read_text())["entries"] if results_path.exists() else []
    from dataclasses import replace as _replace

    from fan_ros.study.pretrain import PretrainConfig

    pretrain = None
    if not args.from_scratch:
        p = PretrainConfig()
        if args.pretrain_steps is not None:
            p = _replace(p, steps=args.pretrain_steps)
        if args.pretrain_episodes is not None:
            p = _replace(p, episodes=args.pretrain_episodes)
        if args.finetune_lr is not None:
            p = _replace(p, finetune_lr=args.finetune_lr)
        pretrain = asdict(p)
    jobs = [Job(t, s, args.demos, tuple(int(v) for v in args.steps.split(",")), args.rollouts, args.chunk,
                args.execute, args.hidden, args.layers, args.ema, args.lr, args.seed, pretrain, args.cache, args.device)
            for s in kinds for t in tasks]  # all tasks under one statistics first: parallel jobs record different demos
    have = {e["key"] for e in entries}
    todo = [j for j in jobs if j.key() not in have]
    print(f"single_task: {len(jobs)} curves, {len(jobs) - len(todo)} already in {results_path}, {len(todo)} to run "
          f"with {args.jobs} job(s)", flush=True)
    command = "python bench/single_task.py " + " ".join(sys.argv[1:])
    started = time.monotonic()
    with mp.get_context("spawn").Pool(max(1, args.jobs)) as pool:
        if todo and pretrain is not None:
            print(f"  pretrained base: {pool.apply(base_job, (todo[0],))}", flush=True)
        for i, entry in enumerate(pool.imap_unordered(run_job, todo), 1):
            entries = [e for e in entries if e["key"] != entry["key"]] + [entry]
            write_json_atomic(results_path, {"format": "fan_ros/single_task@1", "command": command, "entries": entries})
            elapsed = time.monotonic() - started
            curve = ", ".join(f"{p['steps']}: {p['score']:.0f}" for p in entry["curve"])
            print(f"  [{i}/{len(todo)}] {entry['task']} under {entry['stats']}: {entry['score']:.1f} ({curve}; "
                  f"{entry['seconds']:.0f} s; about {elapsed / i * (len(todo) - i) / 60:.0f} min left)", flush=True)
    wanted = {j.key() for j in jobs}
    table = report([e for e in entries if e["key"] in wanted], tasks, kinds)
    write_text_atomic(out / "results.md", f"# Single-task policies\n\n`{command}`\n\n{table}\n")
    print(table)


if __name__ == "__main__":
    main()
