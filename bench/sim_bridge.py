"""sim_bridge figures: physics steps/s (two arms, no cameras), four-camera frame rates at 96x96, 160x120 and
320x240 for each renderer that loads here (EGL, TINY), and the node's own loop rate (publishing joint states
and /clock every step, no cameras, real_time_factor 0). Medians of a few runs.

    .venv/bin/python bench/sim_bridge.py [--runs N] [--no-node]
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from sim_bridge.world import ARMS, CAMERAS, READY_POSE, BimanualWorld, egl_available  # noqa: E402

SIZES = ((96, 96), (160, 120), (320, 240))


def median_rate(world: BimanualWorld, runs: int, one_run) -> float:
    """The median over `runs` of one_run()'s units per second (one_run returns how many it did); the world is
    closed afterwards, whatever happens."""
    rates = []
    try:
        for _ in range(runs):
            start = time.perf_counter()
            done = one_run()
            rates.append(done / (time.perf_counter() - start))
    finally:
        world.close()
    return statistics.median(rates)


def bench_steps(runs: int, steps: int = 2000) -> float:
    world = BimanualWorld(seed=0, scene="tabletop", renderer="tiny")
    rng = np.random.default_rng(0)

    def one_run() -> int:
        world.reset(0)
        for k in range(steps):
            if k % 7 == 0:  # a new command per arm every control period, as in the node
                for arm in ARMS:
                    world.set_joint_targets(arm, READY_POSE + rng.normal(0, 0.1, 7) * [1, 1, 1, 1, 1, 1, 0.1])
            world.step()
            for arm in ARMS:
                world.joint_state(arm)
        return steps

    return median_rate(world, runs, one_run)


def bench_cameras(renderer: str, width: int, height: int, runs: int, frames: int = 10) -> float:
    """Four-camera frame sets per second (each set is one image from each of the four cameras)."""
    world = BimanualWorld(seed=0, scene="tabletop", renderer=renderer, camera_width=width, camera_height=height)
    for cam in CAMERAS:  # warm-up (EGL's first frame sets up its context)
        world.render(cam)

    def one_run() -> int:
        for _ in range(frames):
            world.step(7)
            for cam in CAMERAS:
                world.render(cam)
        return frames

    return median_rate(world, runs, one_run)


def bench_node(runs: int, seconds: float = 2.0) -> float:
    """Physics steps/s of the sim_bridge node itself (publishing /clock and both joint states every step)."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.parameter import Parameter

    from sim_bridge.node import SimBridgeNode

    rates = []
    for _ in range(runs):
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "97")))
        node = SimBridgeNode(context=context, parameter_overrides=[
            Parameter("camera_rate_hz", value=0.0), Parameter("real_time_factor", value=0.0),
            Parameter("renderer", value="tiny")])
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        try:
            start_steps, start = node.world.steps, time.perf_counter()
            while time.perf_counter() - start < seconds:
                executor.spin_once(timeout_sec=0.01)
            rates.append((node.world.steps - start_steps) / (time.perf_counter() - start))
        finally:
            executor.shutdown()
            node.destroy_node()
            rclpy.try_shutdown(context=context)
    return statistics.median(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--no-node", action="store_true", help="skip the rclpy node loop figure")
    parser.add_argument("--quick", action="store_true", help="a smoke run: few steps and frames, the smallest size")
    args = parser.parse_args()
    sizes = SIZES[:1] if args.quick else SIZES
    steps, frames = (200, 2) if args.quick else (2000, 10)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    print(f"sim_bridge bench, {os.cpu_count()} CPUs, median of {args.runs} runs")
    print(f"physics, two arms, tabletop scene, no cameras: {bench_steps(args.runs, steps):,.0f} steps/s "
          f"({steps} steps per run; 200 steps = 1 s of sim time)")
    renderers = (["egl"] if egl_available() else []) + ["tiny"]
    print(f"renderers here: {', '.join(renderers)}")
    print("four cameras, frame sets/s (each set = front + head + two wrists):")
    print(f"  {'size':>9} " + " ".join(f"{r:>8}" for r in renderers))
    for width, height in sizes:
        rates = [bench_cameras(r, width, height, args.runs, frames) for r in renderers]
        print(f"  {f'{width}x{height}':>9} " + " ".join(f"{v:8.1f}" for v in rates))
    if not args.no_node:
        print(f"sim_bridge node loop, real_time_factor 0, no cameras: {bench_node(args.runs):,.0f} steps/s "
              "(/clock + 2 JointStates published per step)")


if __name__ == "__main__":
    main()
