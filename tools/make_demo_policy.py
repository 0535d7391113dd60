#!/usr/bin/env python3
"""Train the tiny behaviour-cloning policy the demo and the tests deploy, under frozen FAN statistics.

    python tools/make_demo_policy.py -o build/policies/press_button [--task-bag bags/tasks/press_button.mcap]
        [--stats config/stats/sample_calibration.json] [--steps 1500]

It learns normalized actions from normalized states of the task's demonstrations; its checkpoint carries the
statistics' fingerprint, so `policy` refuses to run it under any other coordinate system.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fan_ros.bagio.dataset import load_episodes, task_name  # noqa: E402
from fan_ros.config import load_embodiment  # noqa: E402
from fan_ros.core.stats_file import NormStats  # noqa: E402
from fan_ros.policy.train import TrainConfig, train_bc  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", required=True, help="new checkpoint folder")
    parser.add_argument("--task-bag", default=str(ROOT / "bags" / "tasks" / "press_button.mcap"))
    parser.add_argument("--stats", default=str(ROOT / "config" / "stats" / "sample_calibration.json"))
    parser.add_argument("--steps", type=int, default=1500)
    parser.add_argument("--chunk", type=int, default=4)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--head", choices=("mlp", "flow"), default="mlp",
                        help="action head (default mlp: a deterministic regressor keeps the node tests' outputs predictable)")
    parser.add_argument("--single-arm", action="store_true", help="mark the policy single-arm (left arm held still)")
    args = parser.parse_args(argv)
    stats = NormStats.load(args.stats)
    episodes = load_episodes(args.task_bag, load_embodiment(), at_actions=True)
    task = task_name(args.task_bag)
    import torch

    torch.set_num_threads(1)  # a tiny model: a second thread only waits (10x slower when the other core is busy)
    _, loss = train_bc(episodes, stats, TrainConfig(head=args.head, chunk=args.chunk, steps=args.steps, seed=args.seed), stats.protocol,
                       args.output, tasks=(task,), single_arm=args.single_arm)
    print(f"wrote {args.output}: {task}, {len(episodes)} episodes, final loss {loss:.4f}, trained under {stats.fingerprint}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
