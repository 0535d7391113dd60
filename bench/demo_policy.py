"""Does the demo's policy reach its task whatever the run? The demo's recipe, trained with several training seeds,
each scored offline on evaluation seeds disjoint from the demonstrations'.

    python bench/demo_policy.py [--stats FILE] [--train-seeds 0-4] [--eval-seeds 2000-2019] [--demos 80]
                                [--steps 6000] [--out bench/results/demo_policy]

q(C): with --stats, that frozen file; without, the demo's own live calibration (fan_ros.cli.live_demo
`calibration`: sim_bridge in lockstep, calibrate and teleop on sim time, the scripted routine), run once and
kept in OUT/. The demonstrations are the demo's (`fan_ros sim demos --task press_button -n DEMOS`, seeds
0..DEMOS-1); each training seed trains the demo's learner (fan_ros.cli.live_demo `policy_spec`: the study's flow
head from scratch, `--steps` steps) and `fan_ros sim eval`'s code scores it on every evaluation seed (a fresh
world per seed, the deployed runtime). Every finished seed is saved in OUT/results.json at once; running again
resumes. The issue's bar: every training seed >= 85, the mean >= 90. Nothing here was tuned on these evaluation
seeds (the demo's live rollouts use 1000+, the demonstrations 0..DEMOS-1).
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import time
from dataclasses import replace
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0:1] = [str(ROOT)]  # the repo root first: this folder's sim_bridge.py would shadow the package


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--stats", help="a frozen q(C) (default: run the demo's live calibration once)")
    ap.add_argument("--train-seeds", default="0-4")
    ap.add_argument("--eval-seeds", default="2000-2019")
    ap.add_argument("--demos", type=int, default=80)
    ap.add_argument("--steps", type=int, default=6000)
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "demo_policy"))
    ap.add_argument("--work", default=str(ROOT / "build" / "bench_demo_policy"),
                    help="demonstrations, checkpoints and calibration bags (not results)")
    args = ap.parse_args(argv)

    from fan_ros.cli.live_demo import TASK, policy_spec
    from fan_ros.cli.sim_cmd import parse_seeds
    from fan_ros.config import load_embodiment
    from fan_ros.core.stats_file import NormStats
    from fan_ros.demos.load import load_demos
    from fan_ros.demos.record import record_demonstrations
    from fan_ros.policy.threads import torch_threads
    from fan_ros.policy.train import train_bc
    from fan_ros.study.evaluate import evaluate_checkpoint
    from fan_ros.study.runner import StudyConfig
    from sim_bridge.tasks import get_task

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    embodiment = load_embodiment()
    train_seeds, eval_seeds = parse_seeds(args.train_seeds), parse_seeds(args.eval_seeds)
    demo_seeds = range(0, args.demos)
    if set(eval_seeds) & set(demo_seeds):
        raise SystemExit(f"evaluation seeds {args.eval_seeds} overlap the demonstrations' seeds 0..{args.demos - 1}")
    stats_file = out / "calibration.json"
    if not stats_file.exists():
        if args.stats:
            shutil.copyfile(args.stats, stats_file)
        else:
            stats_file = _live_calibration(out, Path(args.work))
    stats = NormStats.load(stats_file)
    results_path = out / "results.json"
    results = json.loads(results_path.read_text()) if results_path.exists() else {}
    key = {"task": TASK, "demos": args.demos, "steps": args.steps, "eval_seeds": eval_seeds,
           "stats": stats.fingerprint}
    if results.get("key") not in (None, key):
        raise SystemExit(f"{results_path} holds another configuration ({results['key']}); use another --out")
    results["key"] = key
    runs = results.setdefault("runs", {})
    bag = Path(args.work) / "demos" / f"{TASK}.mcap"
    if not bag.exists():
        record_demonstrations(TASK, args.demos, 0, bag, embodiment, log=lambda line: None)
    episodes = load_demos(bag, embodiment)
    spec, config = policy_spec("perception", stats)
    task = get_task(TASK)
    torch_threads("training")
    for seed in train_seeds:
        if str(seed) in runs:
            print(f"training seed {seed}: done before, {runs[str(seed)]['mean']:.1f}", flush=True)
            continue
        started = time.monotonic()
        checkpoint = Path(args.work) / f"policy-seed{seed}"
        _, loss = train_bc(episodes, stats, replace(config, steps=args.steps, seed=seed), stats.protocol,
                           str(checkpoint), tasks=(TASK,), single_arm=True, spec=spec)
        trained = time.monotonic() - started
        evaluation = evaluate_checkpoint(str(checkpoint), stats, embodiment, task, eval_seeds,
                                         execute=StudyConfig().execute, noise_seed=seed)
        runs[str(seed)] = {"scores": evaluation.scores, "mean": evaluation.mean, "final_loss": loss,
                           "train_s": round(trained, 1), "eval_s": round(time.monotonic() - started - trained, 1),
                           "saturation": evaluation.saturation}
        results_path.write_text(json.dumps(results, indent=1) + "\n")
        print(f"training seed {seed}: mean {evaluation.mean:.1f} over {len(eval_seeds)} seeds "
              f"(min {min(evaluation.scores):.0f}); train {trained:.0f} s", flush=True)
    means = [runs[str(s)]["mean"] for s in train_seeds if str(s) in runs]
    lines = [
        f"# The demo's policy over training seeds ({TASK})", "",
        f"Command: `python bench/demo_policy.py{' --stats ' + args.stats if args.stats else ''} --train-seeds "
        f"{args.train_seeds} --eval-seeds {args.eval_seeds} --demos {args.demos} --steps {args.steps}`", "",
        f"Machine: {os.cpu_count()} cores, {_cpu()}. q(C): `calibration.json` here ({stats.fingerprint[:19]}...), "
        f"{'the demo live calibration (lockstep)' if not args.stats else 'from ' + args.stats}. "
        f"{args.demos} demonstrations (seeds 0-{args.demos - 1}), {args.steps} steps from scratch, scored offline "
        f"on seeds {args.eval_seeds} through the deployed runtime (`fan_ros sim eval`).", "",
        "| training seed | mean | min | scores |", "|---:|---:|---:|---|"]
    for s in train_seeds:
        if str(s) in runs:
            r = runs[str(s)]
            lines.append(f"| {s} | {r['mean']:.1f} | {min(r['scores']):.0f} | {', '.join(f'{x:.0f}' for x in r['scores'])} |")
    if means:
        lines += ["", f"Mean over training seeds: {statistics.mean(means):.1f}; lowest seed: {min(means):.1f} "
                  f"(bar: every seed >= 85, mean >= 90)."]
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


def _live_calibration(out: Path, work: Path) -> Path:
    """The demo's calibration phase (live nodes, lockstep), its stats file copied to OUT/calibration.json."""
    import random

    from fan_ros.cli import live_demo
    from fan_ros.ros.processes import ros_env

    domain = int(os.environ.get("ROS_DOMAIN_ID") or random.randint(1, 100))
    work = work / "calibration"
    procs = live_demo.Processes(work / "logs", ros_env(domain))
    watcher = live_demo.Watcher(domain)
    try:
        frozen = live_demo.calibration(procs, watcher, work, 1.0)
    finally:
        procs.stop_all()
        watcher.close()
    target = out / "calibration.json"
    shutil.copyfile(frozen, target)
    return target


def _cpu() -> str:
    try:
        return next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        return "unknown CPU"


if __name__ == "__main__":
    sys.exit(main())
