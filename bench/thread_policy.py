"""torch's threads per role, measured: the demo's learner's training throughput and a policy tick's latency, each
alone and beside one CPU-bound process, with 1 thread and with torch's default (one per core).

    python bench/thread_policy.py [--steps 150] [--ticks 400] [--repeats 3] [--threads 1,2] [--out FILE.md]

Training: the demo's learner (the study's flow head: chunk 16, hidden 128, 3 blocks, batch 256, EMA) on 20
press_button demonstrations recorded for the run under the sample q(C), `--steps` optimizer steps per measurement
after a warm-up; steps/s, median over `--repeats`. Tick: the policy node's runtime (PolicyRuntime: normalize,
infer a chunk every 8 ticks, denormalize, clamps) on the checkpoint just trained, `--ticks` ticks; p50 and p99 in
ms. "beside a hog" runs one `while True: pass` process for the measurement. The issue's bars: training keeps
>= 40% of its alone throughput beside the hog, the tick's p99 stays <= 10 ms.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from contextlib import contextmanager
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0:1] = [str(ROOT)]  # the repo root first: this folder's sim_bridge.py would shadow the package


@contextmanager
def hog(on: bool):
    """One CPU-bound process (its own process group) for the duration, or nothing."""
    if not on:
        yield
        return
    proc = subprocess.Popen([sys.executable, "-c", "while True: pass"], start_new_session=True)
    try:
        time.sleep(0.3)
        yield
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--ticks", type=int, default=400)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--threads", default="1,2", help="thread counts to compare (default 1,2)")
    ap.add_argument("--out", help="also write the table as markdown here")
    args = ap.parse_args(argv)

    import numpy as np
    import torch

    from fan_ros.cli.live_demo import TASK, policy_spec
    from fan_ros.config import load_embodiment
    from fan_ros.core.stats_file import NormStats
    from fan_ros.demos.load import load_demos
    from fan_ros.demos.record import record_demonstrations
    from fan_ros.policy.context import CONTEXT_DIM
    from fan_ros.policy.runtime import PolicyRuntime, checkpoint_runner
    from fan_ros.policy.train import Learner, episode_arrays, save_learner

    embodiment = load_embodiment()
    stats = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json")
    demos = Path(tempfile.mkdtemp(prefix="thread_policy_demos_")) / f"{TASK}.mcap"
    record_demonstrations(TASK, 20, 0, demos, embodiment, log=lambda line: None)
    episodes = load_demos(demos, embodiment)
    spec, config = policy_spec("perception", stats)
    arrays = episode_arrays(episodes, stats, spec, config.chunk)
    counts = [int(x) for x in args.threads.split(",")]
    cpu = _cpu()
    print(f"machine: {os.cpu_count()} cores, {cpu}; torch {torch.__version__}", flush=True)

    rows = []
    checkpoint = Path(tempfile.mkdtemp(prefix="thread_policy_")) / "policy"
    learner = None
    for threads in counts:
        torch.set_num_threads(threads)
        for beside in (False, True):
            rates = []
            for _ in range(args.repeats):
                learner = Learner(spec, config, action_dim=embodiment.dim)
                learner.fit(arrays, 5)  # warm-up
                with hog(beside):
                    started = time.perf_counter()
                    learner.fit(arrays, args.steps)
                    rates.append(args.steps / (time.perf_counter() - started))
            rows.append(("training", threads, beside, statistics.median(rates), None))
            print(f"training  threads {threads} {'beside a hog' if beside else 'alone':>13}: "
                  f"{statistics.median(rates):7.1f} steps/s (median of {args.repeats}: "
                  f"{', '.join(f'{r:.1f}' for r in rates)})", flush=True)
    save_learner(learner, str(checkpoint), stats, stats.protocol, (TASK,), True, {})

    runner, _ = checkpoint_runner(str(checkpoint))
    state = np.asarray(stats.state.q01) * 0.5 + np.asarray(stats.state.q99) * 0.5
    context = np.zeros(CONTEXT_DIM)
    for threads in counts:
        for beside in (False, True):
            runtime = PolicyRuntime(runner, embodiment, expected=runner.server_fingerprint, replan_every=8,
                                    single_arm=True)
            runtime.accept(stats, "bench")
            torch.set_num_threads(threads)  # (the backend set its role's count on load)
            for _ in range(16):
                runtime.tick(state, context=lambda: context)
            times = []
            with hog(beside):
                for _ in range(args.ticks):
                    started = time.perf_counter()
                    runtime.tick(state, context=lambda: context)
                    times.append((time.perf_counter() - started) * 1e3)
            p50, p99 = float(np.percentile(times, 50)), float(np.percentile(times, 99))
            rows.append(("tick", threads, beside, p50, p99))
            print(f"tick      threads {threads} {'beside a hog' if beside else 'alone':>13}: p50 {p50:6.2f} ms, "
                  f"p99 {p99:6.2f} ms over {args.ticks} ticks", flush=True)

    lines = [f"machine: {os.cpu_count()} cores, {cpu}; torch {torch.__version__}", "",
             "| role | threads | load | figure | share of alone |", "|---|---:|---|---|---:|"]
    alone = {(r[0], r[1]): r[3] for r in rows if not r[2]}
    for role, threads, beside, a, p99 in rows:
        if role == "training":
            figure = f"{a:.1f} steps/s"
            share = f"{a / alone[(role, threads)]:.0%}" if beside else ""
        else:
            figure = f"p50 {a:.2f} ms, p99 {p99:.2f} ms"
            share = ""
        lines.append(f"| {role} | {threads} | {'beside one CPU-bound process' if beside else 'alone'} | {figure} | {share} |")
    text = "\n".join(lines)
    print("\n" + text)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(text + "\n")
    return 0


def _cpu() -> str:
    try:
        model = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        model = "unknown CPU"
    import numpy as np

    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_features__ as features
    simd = "AVX-512" if features.get("AVX512F") else "AVX2" if features.get("AVX2") else "below AVX2"
    return f"{model}, SIMD up to {simd}, numpy {np.__version__}"


if __name__ == "__main__":
    sys.exit(main())
