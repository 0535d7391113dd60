#!/usr/bin/env python3
"""Policy loop overhead apart from the model, and recorder throughput.

1. The real `policy` node in this process (rclpy, a stats file, a real checkpoint): each control tick is run
   directly; the time spent in the model (backend.infer) is measured separately and subtracted, so what is
   left is our loop: staleness checks, normalization, denormalization, clamping, message conversion,
   publishing two commands and two HybridActions, and recording all of it to MCAP. Median and p99 per tick.
2. The recorder (BagWriter with 1 s chunk flushes and fsync): JointState-sized messages per second, and
   camera frames (160x120 and 640x480 rgb8) in MB/s.

    python bench/policy_loop.py [--ticks 3000]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def policy_ticks(ticks: int, workdir: Path) -> tuple[np.ndarray, np.ndarray]:
    import rclpy

    checkpoint = workdir / "policy"
    subprocess.run([sys.executable, str(ROOT / "tools" / "make_demo_policy.py"), "-o", str(checkpoint), "--steps", "50"],
                   check=True, capture_output=True)
    from fan_ros.nodes.policy import PolicyNode

    rclpy.init(args=["policy", "--ros-args", "-p", f"checkpoint:={checkpoint}", "-p", "stats_source:=file",
                     "-p", f"stats_file:={ROOT / 'config' / 'stats' / 'sample_calibration.json'}",
                     "-p", f"record_dir:={workdir / 'rec'}"])
    node = PolicyNode()
    node.start()  # configure + activate (a lifecycle node; run_node does this for the executable)
    home = np.array([0.0, 1.2, -1.2, 0.0, 0.3, 0.0, 0.02])
    backend = node.runner.backend  # the in-process torch backend behind LocalPolicy
    infer = backend.infer
    model_s: list[float] = []

    def timed_infer(observation):
        t = time.perf_counter()
        out = infer(observation)
        model_s.append(time.perf_counter() - t)
        return out

    backend.infer = timed_infer
    total, model = [], []
    for _ in range(ticks):
        now = time.monotonic()  # the node stamps joint states on the monotonic wall clock
        for arm in node.embodiment.arms:
            node.observed.joint_state(arm, home, now)
        before = len(model_s)
        t = time.perf_counter()
        node._tick()
        total.append(time.perf_counter() - t)
        model.append(model_s[-1] if len(model_s) > before else 0.0)
    assert node.runtime.counters.ticks == ticks, node.runtime.hold_reason
    node.close()
    node.destroy_node()
    rclpy.try_shutdown()
    return np.array(total) * 1e3, np.array(model) * 1e3


def recorder_throughput(workdir: Path) -> list[str]:
    from fan_ros.bagio.writer import BagWriter

    lines = []
    for label, size, count in (("JointState-sized (120 B)", 120, 200_000), ("image 160x120 rgb8", 160 * 120 * 3, 2_000),
                               ("image 640x480 rgb8", 640 * 480 * 3, 300)):
        payload = np.random.default_rng(0).integers(0, 255, size, dtype=np.uint8).tobytes()
        path = workdir / f"rec_{size}.mcap"
        t = time.perf_counter()
        with BagWriter(path, flush_interval_s=1.0, compression="zstd" if size < 1000 else "none") as writer:
            for i in range(count):
                writer.write_cdr("x", "sensor_msgs/msg/JointState" if size < 1000 else "sensor_msgs/msg/Image", payload, i * 1000)
        seconds = time.perf_counter() - t
        lines.append(f"  {label:<28}{count / seconds:>12,.0f} msg/s  {count * size / seconds / 1e6:>8.1f} MB/s")
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=3000)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        total, model = policy_ticks(args.ticks, Path(tmp))
        overhead = total - model
        print(f"policy tick ({args.ticks} ticks, recording on):")
        print(f"  whole tick        median {np.median(total):.3f} ms   p99 {np.percentile(total, 99):.3f} ms")
        print(f"  model (MLP)       median {np.median(model):.3f} ms   p99 {np.percentile(model, 99):.3f} ms")
        print(f"  loop without it   median {np.median(overhead):.3f} ms   p99 {np.percentile(overhead, 99):.3f} ms"
              f"   ({100 * np.median(overhead) / (1000 / 30):.1f}% of a 30 Hz period)")
        print("recorder (BagWriter, chunks closed every second, fsync):")
        for line in recorder_throughput(Path(tmp)):
            print(line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
