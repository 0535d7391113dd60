"""Expert robustness to execution noise: each task's scripted expert under NoisyExpert (fan_ros.demos.record) at
a few noise scales over a range of seeds; prints the mean score and how often each rubric stage was missed.

    python bench/expert_noise.py [--tasks a,b] [--scales 0,0.005,0.01] [--seeds 40] [--jobs 2]
"""

from __future__ import annotations

import argparse
import collections
import multiprocessing as mp
import sys
import time
from pathlib import Path

# the repo root first: this folder's sim_bridge.py would shadow the package
sys.path[0:1] = [str(Path(__file__).resolve().parents[1])]


def _run(args: tuple[str, float, int, int]) -> tuple[str, float, list[tuple[int, float, list[str]]]]:
    name, scale, first, count = args
    from fan_ros.demos.record import NoisyExpert
    from fan_ros.config import load_embodiment
    from sim_bridge.tasks import get_task, rollout
    from sim_bridge.world import BimanualWorld

    emb = load_embodiment()
    task = get_task(name)
    out = []
    with BimanualWorld(0, task.scene, renderer="tiny") as world:
        for seed in range(first, first + count):
            score, traj = rollout(world, task, seed, NoisyExpert(task, world, scale, seed, emb))
            out.append((seed, score, [s for s, _ in traj.stages]))
    return name, scale, out


def main() -> None:
    from sim_bridge.tasks import TASKS, get_task

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--tasks", default=",".join(TASKS))
    ap.add_argument("--scales", default="0,0.005,0.01")
    ap.add_argument("--seeds", type=int, default=40)
    ap.add_argument("--first", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("-v", "--verbose", action="store_true", help="list the seeds that lost points")
    args = ap.parse_args()
    names = args.tasks.split(",")
    scales = [float(s) for s in args.scales.split(",")]
    half = (args.seeds + 1) // 2 if args.jobs > 1 else args.seeds
    jobs = [(n, s, f, min(half, args.first + args.seeds - f)) for n in names for s in scales
            for f in range(args.first, args.first + args.seeds, half)]
    started = time.monotonic()
    results: dict[tuple[str, float], list] = collections.defaultdict(list)
    print(f"{len(jobs)} pieces ({len(names)} tasks x {len(scales)} scales x {args.seeds} seeds) on {args.jobs} "
          "processes; a line as each finishes", flush=True)
    with mp.Pool(args.jobs) as pool:
        for done, (name, scale, out) in enumerate(pool.imap_unordered(_run, jobs), 1):
            results[(name, scale)].extend(out)
            print(f"  [{done}/{len(jobs)}] {name} at {scale:g}: {len(out)} seeds, mean "
                  f"{sum(r[1] for r in out) / len(out):.1f} ({time.monotonic() - started:.0f} s)", flush=True)
    for name in names:
        stages = [s.name for s in get_task(name).stages()]
        cells = []
        for scale in scales:
            rows = sorted(results[(name, scale)])
            mean = sum(r[1] for r in rows) / len(rows)
            missed = collections.Counter(stages[len(r[2])] for r in rows if len(r[2]) < len(stages))
            cells.append(f"{scale:g}: {mean:5.1f} " + (
                "(" + ", ".join(f"{k} x{v}" for k, v in missed.items()) + ")" if missed else ""))
            if args.verbose:
                bad = [(r[0], r[1]) for r in rows if r[1] < 100]
                if bad:
                    print(f"  {name} {scale:g} lost: {bad}")
        print(f"{name:<13} " + " | ".join(cells), flush=True)
    print(f"({time.monotonic() - started:.0f} s)")


if __name__ == "__main__":
    main()
