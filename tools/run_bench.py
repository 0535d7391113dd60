#!/usr/bin/env python3
"""Run the benchmark scripts of bench/ (`make bench`, `make bench-tiny`, `make bench-training`).

Three groups, by what a script needs:
- the ones that finish in minutes and need no input: `make bench` runs them at their defaults (their figures
  are what bench/results/<name>.md commits);
- the policy-training ones (hours at their defaults): `make bench-training`;
- the ones that read the results of other runs (BENCH_INPUTS): listed, never run; their docstrings say how.

`--tiny` runs a group with each script's tiny arguments (TINY below: seconds each, in a fresh folder under
build/bench-tiny) and checks that the script printed the figure it exists to print: a smoke check that the scripts
still run, not a measurement (the numbers are meaningless). test/tools/test_bench_scripts.py runs every script,
those with inputs too, through the same table.

Usage: tools/run_bench.py [--training] [--tiny] [--list]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"

#: Hours at their defaults: `make bench-training` only.
TRAINING = ("single_task.py", "vision_policy.py", "demo_policy.py")
#: They read other runs' results (the study's results.json files): never run by `make bench`.
INPUTS = ("pretrain_ablation.py",)

#: script -> the arguments of the run its committed result (bench/results/<name>.md or <name>/README.md) names:
#: `make bench` runs exactly that command, so what it prints is comparable with what the file says (none: defaults).
COMMITTED = {
    "expert_noise.py": ["--seeds", "10"],
    "stats_throughput.py": ["--repeats", "5"],
}

#: script -> (tiny arguments, a figure its output must show); {tmp} is the script's own fresh folder and {root}
#: the repository.
TINY = {
    "fastdecode_vs_rosbags.py": (["--messages", "2000", "--shuffled", "200", "--repeats", "1", "--workdir", "{tmp}"],
                                 "faster than rosbags"),
    "demo_policy.py": (["--stats", "{root}/config/stats/sample_calibration.json", "--train-seeds", "0", "--eval-seeds",
                        "2000", "--demos", "2", "--steps", "5", "--out", "{tmp}/out", "--work", "{tmp}/work"],
                       "Mean over training seeds"),
    "expert_noise.py": (["--tasks", "press_button", "--scales", "0.01", "--seeds", "2", "--jobs", "1"], "press_button"),
    "pretrain_ablation.py": (["--base", "{root}/bench/results/study/results.json", "--scratch",
                              "{root}/bench/results/study-from-scratch/results.json", "-o", "{tmp}/ablation.md"],
                             "| SA-1 | FAN | 0 | AS | 87.2 | 80.5 | -6.6 |"),
    "policy_loop.py": (["--ticks", "30"], "loop without it"),
    "serve_latency.py": (["-n", "5"], "ms"),
    "serve_load.py": (["--seconds", "1", "--clients", "1", "--oversized", "1", "--just-over", "1", "--malformed", "1",
                       "--steps", "20"], "p99 round trip"),
    "sim_bridge.py": (["--runs", "1", "--no-node", "--quick"], "steps/s"),
    "single_task.py": (["--tasks", "press_button", "--stats", "own", "--demos", "2", "--steps", "5", "--rollouts", "1",
                        "--pretrain-steps", "5", "--pretrain-episodes", "1", "--cache", "{tmp}/cache", "--out",
                        "{tmp}/out"], "q(D_j)"),
    "stats_throughput.py": (["--messages", "2000", "--frames", "5000", "--repeats", "1", "--workdir", "{tmp}"],
                            "stats compute"),
    "thread_policy.py": (["--steps", "3", "--ticks", "20", "--repeats", "1", "--threads", "1"], "| training | 1 | alone |"),
    "vision_policy.py": (["--demos", "2", "--steps", "5", "--rollouts", "1", "--out", "{tmp}/vision"], "vision"),
}


class BenchError(RuntimeError):
    """A benchmark script failed, or a tiny run did not print its figure."""


def scripts() -> list[str]:
    """Every bench/*.py, by name."""
    return sorted(p.name for p in BENCH.glob("*.py"))


def group(training: bool) -> list[str]:
    """The scripts `make bench` (or, with `training`, `make bench-training`) runs."""
    return [s for s in scripts() if (s in TRAINING) == training and s not in INPUTS]


def results_file(script: str) -> Path:
    """Where `script`'s committed result is: bench/results/<name>.md, or <name>/README.md for one with a folder."""
    name = script.removesuffix(".py")
    folder = BENCH / "results" / name
    return folder / "README.md" if folder.is_dir() else BENCH / "results" / f"{name}.md"


def tiny_command(script: str, folder: Path) -> tuple[list[str], str]:
    """(the command line of `script`'s tiny run with its outputs in `folder`, the figure its output must show)."""
    if script not in TINY:
        raise BenchError(f"bench/{script} has no tiny arguments in tools/run_bench.py TINY")
    arguments, expected = TINY[script]
    return [sys.executable, str(BENCH / script), *(a.format(tmp=folder, root=ROOT) for a in arguments)], expected


def run_tiny(script: str, folder: Path, timeout: float = 300.0) -> subprocess.CompletedProcess:
    """`script`'s tiny run in the fresh `folder` (its working directory too); raises BenchError unless it ends
    with 0 and prints its figure."""
    command, expected = tiny_command(script, folder)
    folder.mkdir(parents=True, exist_ok=True)
    proc = subprocess.run(command, cwd=folder, capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        raise BenchError(f"bench/{script} (tiny) ended with {proc.returncode}:\n{proc.stdout[-2000:]}{proc.stderr[-3000:]}")
    if expected not in proc.stdout:
        raise BenchError(f"bench/{script} (tiny) did not print {expected!r}:\n{proc.stdout[-2000:]}")
    return proc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--training", action="store_true", help="the policy-training benchmarks (hours at their defaults)")
    parser.add_argument("--tiny", action="store_true",
                        help="each script with its tiny arguments: checks they run and print their figures, in about "
                             "a minute for `make bench`'s group (the numbers mean nothing)")
    parser.add_argument("--list", action="store_true", help="print the group's scripts and stop")
    args = parser.parse_args(argv)
    chosen = group(args.training)
    if args.list:
        print("\n".join(f"bench/{s}" for s in chosen))
        return 0
    work = ROOT / "build" / "bench-tiny"
    if args.tiny:
        shutil.rmtree(work, ignore_errors=True)
    started = time.monotonic()
    for index, script in enumerate(chosen, 1):
        print(f"== bench/{script} ({index} of {len(chosen)}{', tiny' if args.tiny else ''})", flush=True)
        begun = time.monotonic()
        try:
            if args.tiny:
                print(run_tiny(script, work / script.removesuffix(".py")).stdout, end="", flush=True)
            elif (code := subprocess.call([sys.executable, str(BENCH / script), *COMMITTED.get(script, [])],
                                          cwd=ROOT)) != 0:
                raise BenchError(f"bench/{script} ended with {code}")
        except BenchError as exc:
            print(f"make bench: {exc}", file=sys.stderr)
            return 1
        print(f"== bench/{script}: {time.monotonic() - begun:.0f} s", flush=True)
    print(f"== {len(chosen)} benchmarks in {time.monotonic() - started:.0f} s"
          + (" (tiny: a check that they run, not their figures)" if args.tiny else ""))
    if not args.training:
        print(f"== not run (they train for hours: make bench-training): {', '.join(f'bench/{s}' for s in TRAINING)}")
    print(f"== not run (they read other runs' results; see each docstring): {', '.join(f'bench/{s}' for s in INPUTS)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
