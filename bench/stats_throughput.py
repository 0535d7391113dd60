#!/usr/bin/env python3
"""Exact statistics vs. the read floor and vs. a peer-style 5000-bin histogram estimator.

One bag, made once and cached under build/bench/: N HybridAction messages on `teleop/action` and N 14-name
JointState messages on `joint_states` (images would live in other files, as the recorders keep them, so
they cost nothing here). Heavy-tailed dims (Student-t, df=1.5) sit beside Gaussian and two-valued gripper dims.

Prints, as medians over --repeats runs:
  floor      reading the messages `stats compute` needs with the mcap library (no decoding), ordered and not
  compute    `fan_ros stats compute` on the bag (the same code path as the CLI, without process start-up)
  exact      exact quantiles of the same in-memory samples: ours (one partition per dimension at the lower
             ranks, the next order statistic by a min) and np.quantile for reference, bit-identical
  histogram  a running 5000-bin histogram like openpi's/LeRobot's, fed in batches of 1000 samples (bins are
             re-spread when the range grows), with its quantile error as a share of q99 - q01
  streaming  exact quantiles with a 1 MB buffer (the bounded-memory path: two more passes of selection)

    python bench/stats_throughput.py [--messages 1000000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mcap.reader import make_reader  # noqa: E402

from fan_ros.bagio.dataset import compute_bag_stats  # noqa: E402
from fan_ros.bagio.typestore import fan_typestore  # noqa: E402
from fan_ros.bagio.writer import BagWriter  # noqa: E402
from fan_ros.config import load_embodiment  # noqa: E402
from fan_ros.core.statistics import StreamingStats, compute_key_stats, exact_quantiles  # noqa: E402

BINS = 5000


def samples(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 0.03, size=(n, 14))
    x[:, [1, 8]] = rng.standard_t(1.5, size=(n, 2)) * 0.01  # heavy tails
    x[:, [6, 13]] = rng.choice([0.0, 0.035, 0.07], size=(n, 2))  # grippers
    return x


def make_bag(path: Path, n: int) -> np.ndarray:
    embodiment = load_embodiment()
    actions, states = samples(n, 0), samples(n, 1) + 1.0
    if path.exists():
        return actions
    path.parent.mkdir(parents=True, exist_ok=True)
    types = fan_typestore().types
    names = list(embodiment.names)
    tmp = path.with_suffix(".partial")
    tmp.unlink(missing_ok=True)
    header = types["std_msgs/msg/Header"](stamp=types["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    print(f"making {path} ({n} actions + {n} states) once ...", flush=True)
    with BagWriter(tmp, metadata={"kind": "calibration", "generator": "bench/stats_throughput.py"}, fsync=False) as writer:
        for i in range(n):
            t = 1_700_000_000 * 10**9 + i * 5_000_000
            writer.write("joint_states", types["sensor_msgs/msg/JointState"](
                header=header, name=names, position=states[i], velocity=np.zeros(0), effort=np.zeros(0)), t)
            writer.write("teleop/action", types["fan_ros_msgs/msg/HybridAction"](
                header=header, names=names, values=actions[i], normalized=False, stats_fingerprint=""), t + 1)
    tmp.rename(path)
    return actions


class RunningHistogram:
    """A peer-style running quantile estimator: BINS bins per dim over a range that grows with the data."""

    def __init__(self, dim: int) -> None:
        self.counts = np.zeros((dim, BINS))
        self.lo = np.full(dim, np.inf)
        self.hi = np.full(dim, -np.inf)

    def update(self, batch: np.ndarray) -> None:
        lo, hi = np.minimum(self.lo, batch.min(0)), np.maximum(self.hi, batch.max(0))
        for d in range(batch.shape[1]):
            if lo[d] != self.lo[d] or hi[d] != self.hi[d]:
                if np.isfinite(self.lo[d]):  # re-spread the old counts over the new, wider bins
                    old_centers = np.linspace(self.lo[d], self.hi[d], BINS + 1)
                    old_centers = 0.5 * (old_centers[1:] + old_centers[:-1])
                    self.counts[d], _ = np.histogram(old_centers, bins=BINS, range=(lo[d], hi[d]), weights=self.counts[d])
            counts, _ = np.histogram(batch[:, d], bins=BINS, range=(lo[d], hi[d]))
            self.counts[d] += counts
        self.lo, self.hi = lo, hi

    def quantiles(self, q: float) -> np.ndarray:
        out = np.zeros(len(self.lo))
        for d in range(len(self.lo)):
            cumulative = np.cumsum(self.counts[d])
            edges = np.linspace(self.lo[d], self.hi[d], BINS + 1)
            out[d] = edges[min(int(np.searchsorted(cumulative, q * cumulative[-1])), BINS)]
        return out


def median_time(fn, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        result = fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times), result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--messages", type=int, default=1_000_000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--workdir", default=str(ROOT / "build" / "bench"), help="where the generated bag is cached")
    args = parser.parse_args()
    bag = Path(args.workdir) / f"stats_{args.messages}.mcap"
    actions = make_bag(bag, args.messages)
    embodiment = load_embodiment()
    topics = ["teleop/action", "joint_states"]

    def floor(ordered: bool) -> int:
        with open(bag, "rb") as f:
            return sum(1 for _ in make_reader(f).iter_messages(topics=topics, log_time_order=ordered))

    t_floor, count = median_time(lambda: floor(True), args.repeats)
    t_floor_unordered, _ = median_time(lambda: floor(False), args.repeats)
    t_compute, stats = median_time(lambda: compute_bag_stats([bag], embodiment), args.repeats)
    t_numpy, (q01, q99) = median_time(lambda: np.quantile(actions, [0.01, 0.99], axis=0), args.repeats)
    t_exact, (e01, e99) = median_time(lambda: exact_quantiles(np.ascontiguousarray(actions.T)), args.repeats)
    t_all, _ = median_time(lambda: compute_key_stats(actions, embodiment.names), args.repeats)
    assert np.array_equal(e01, q01) and np.array_equal(e99, q99), "exact selection disagrees with np.quantile"

    def histogram():
        h = RunningHistogram(14)
        for i in range(0, len(actions), 1000):
            h.update(actions[i : i + 1000])
        return h.quantiles(0.01), h.quantiles(0.99)

    t_hist, (h01, h99) = median_time(histogram, max(1, args.repeats // 2))
    width = q99 - q01
    err = np.maximum(np.abs(h01 - q01), np.abs(h99 - q99)) / width
    chunks = [actions[i : i + 65536] for i in range(0, len(actions), 65536)]
    tracemalloc.start()
    t_stream, streamed = median_time(lambda: StreamingStats(embodiment.names, max_buffer_values=125_000).compute(lambda: iter(chunks)), 1)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert np.array_equal(stats.action.q01, q01) and np.array_equal(streamed.q99, q99), "exact paths disagree"

    n = args.messages
    print(f"\nbag: {bag} ({bag.stat().st_size / 1e6:.0f} MB, {count} messages: {n} actions + {n} states)")
    print(f"{'floor: mcap iter_messages, log-time order':<52}{t_floor:8.2f} s  {t_floor / count * 1e6:6.2f} us/msg")
    print(f"{'floor: mcap iter_messages, file order':<52}{t_floor_unordered:8.2f} s  {t_floor_unordered / count * 1e6:6.2f} us/msg")
    print(f"{'fan_ros stats compute (read, decode, exact stats)':<52}{t_compute:8.2f} s  {t_compute / count * 1e6:6.2f} us/msg"
          f"   = {t_compute / t_floor:.2f}x the ordered floor, {t_compute / t_floor_unordered:.2f}x the file-order floor")
    print(f"{'exact q01/q99, in memory (ours: partition + min)':<52}{t_exact:8.3f} s")
    print(f"{'exact q01/q99, in memory (np.quantile, reference)':<52}{t_numpy:8.3f} s")
    print(f"{'exact q01/q99/mean/std/min/max (compute_key_stats)':<52}{t_all:8.3f} s")
    print(f"{'5000-bin running histogram, batches of 1000':<52}{t_hist:8.3f} s   exact quantiles are {t_hist / t_exact:.1f}x "
          f"faster ({t_hist / t_all:.1f}x with all statistics)")
    print(f"{'histogram max error / (q99 - q01), all dims':<52}{100 * err.max():8.3f} %  (dim {embodiment.names[int(err.argmax())]})")
    heavy = [1, 8]
    print(f"{'histogram max error / (q99 - q01), heavy-tailed dims':<52}{100 * err[heavy].max():8.3f} %")
    print(f"{'exact, bounded memory (1 MB buffer, 3 passes)':<52}{t_stream:8.3f} s   peak traced {peak / 1e6:.1f} MB "
          f"for {actions.nbytes / 1e6:.0f} MB of samples")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
