#!/usr/bin/env python3
"""Make the small sample bags under bags/: a calibration set of 8 trajectories and a few task bags.

Until the simulator replaces them, the motions are synthetic and tracked perfectly, recorded the way the live
pipeline records them (30 Hz `teleop/action` HybridAction, 100 Hz per-arm `left|right/joint_states_single`,
`fan/episode` markers). The calibration set is the scripted routine of `fan_ros.calibration.routine` (the 8
trajectories `teleop source:=scripted` plays, walking config/calibration/checklist.yaml); each task moves
through random waypoints in its own, narrower per-joint ranges (some tasks wide in a few joints, narrow in
others), the way real tasks differ. Deterministic: same seed, same bytes.

    python tools/make_sample_bags.py [-o bags] [--seed 0]
"""

from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fan_ros.core.interfaces import EPISODE_TOPIC  # noqa: E402
from fan_ros.bagio.typestore import fan_typestore  # noqa: E402
from fan_ros.bagio.writer import BagWriter  # noqa: E402
from fan_ros.config import load_embodiment  # noqa: E402
from fan_ros.calibration.routine import calibration_routine, min_jerk, rest_pose  # noqa: E402

ACTION_HZ = 30.0
STATE_HZ = 100.0
T0_NS = 1_700_000_000 * 10**9

# Per-task motion ranges: joint -> (center, half-width) in rad, gripper (lo, hi) in m, speed scale.
TASKS = {
    "stack_bowls": dict(bimanual=False, half=[0.35, 0.25, 0.25, 0.15, 0.3, 0.2], center=[0.1, 1.3, -1.3, 0, 0.4, 0], speed=1.0),
    "press_button": dict(bimanual=False, half=[0.05, 0.12, 0.1, 0.03, 0.08, 0.02], center=[0.0, 1.0, -1.0, 0, 0.6, 0], speed=0.5),
    "push_box": dict(bimanual=False, half=[0.6, 0.15, 0.15, 0.05, 0.1, 0.05], center=[0.0, 1.4, -1.1, 0, 0.2, 0], speed=1.4),
    "place_cola": dict(bimanual=True, half=[0.3, 0.3, 0.2, 0.4, 0.2, 0.9], center=[0.2, 1.2, -1.2, 0.1, 0.3, 0.3], speed=1.0),
}


#: chunks closed by size alone: a live recorder closes them by wall time too (crash safety), which here made the
#: bytes of two runs on one machine differ when it was busy (place_cola.mcap, beside a CPU-bound process)
BY_SIZE_ONLY = float("inf")


def arm_path(rng, lo: np.ndarray, hi: np.ndarray, waypoints: int, speed: float, start: np.ndarray) -> np.ndarray:
    """Joint positions (T, 6) at ACTION_HZ through random waypoints in [lo, hi]."""
    q = [start[None, :]]
    current = start
    for _ in range(waypoints):
        target = rng.uniform(lo, hi)
        seconds = max(0.6, float(np.max(np.abs(target - current))) / (0.9 * speed)) * rng.uniform(0.8, 1.3)
        q.append(min_jerk(current, target, int(seconds * ACTION_HZ)))
        current = target
    return np.concatenate(q)


def gripper_path(rng, steps: int, lo: float, hi: float, toggles: int) -> np.ndarray:
    marks = np.sort(rng.choice(np.arange(1, steps), size=min(toggles, steps - 1), replace=False))
    levels = np.where(np.arange(len(marks) + 1) % 2 == 0, hi, lo)
    g = np.repeat(levels, np.diff([0, *marks, steps]))
    return np.convolve(g, np.ones(9) / 9, mode="same")  # the jaw moves, it does not jump


def trajectory(rng, embodiment, lo, hi, speed, waypoints, bimanual, grip=(0.0, 0.07), toggles=4):
    """(joint positions (T, 14), gripper targets already inside) for one episode."""
    HOME = rest_pose(embodiment)
    right = arm_path(rng, lo, hi, waypoints, speed, HOME)
    steps = len(right)
    if bimanual:
        left = arm_path(rng, lo, hi, waypoints, speed, HOME)
        left = left[:steps] if len(left) >= steps else np.vstack([left, np.repeat(left[-1:], steps - len(left), 0)])
    else:
        left = np.repeat(HOME[None, :], steps, 0)
    lg = gripper_path(rng, steps, *grip, toggles) if bimanual else np.zeros(steps)
    rg = gripper_path(rng, steps, *grip, toggles)
    q = np.column_stack([left, lg, right, rg])
    return np.clip(q, embodiment.lower_limits, embodiment.upper_limits)


def write_episode(writer: BagWriter, embodiment, q: np.ndarray, t_ns: int, episode: int, bimanual: bool, store) -> int:
    """Record one episode starting at t_ns: actions a_t = q_{t+1} - q_t (grippers absolute), per-arm states."""
    types = store.types
    names = list(embodiment.names)
    writer.write(EPISODE_TOPIC, types["std_msgs/msg/UInt32"](data=episode), t_ns)
    dt_action = int(1e9 / ACTION_HZ)
    dt_state = int(1e9 / STATE_HZ)
    end = t_ns + dt_action * (len(q) - 1)
    action_idx = 0
    state_t = t_ns
    width = len(embodiment.arm_joint_names)
    for step in range(len(q) - 1):
        t = t_ns + step * dt_action
        # states up to and including this action's time, interpolated along the path
        while state_t <= t:
            pos = q[min(len(q) - 1, int(round((state_t - t_ns) / dt_action)))]
            for arm in embodiment.arms:
                sl = embodiment.arm_slice(arm)
                stamp = types["builtin_interfaces/msg/Time"](sec=state_t // 10**9, nanosec=state_t % 10**9)
                msg = types["sensor_msgs/msg/JointState"](
                    header=types["std_msgs/msg/Header"](stamp=stamp, frame_id=""),
                    name=list(embodiment.arm_joint_names), position=pos[sl].copy(),
                    velocity=np.zeros(width), effort=np.zeros(width),
                )
                writer.write(f"{arm}/joint_states_single", msg, state_t)
            state_t += dt_state
        action = embodiment.hybrid_action(q[step + 1], q[step])
        if not bimanual:
            action = embodiment.clamp_single_arm(action)
        stamp = types["builtin_interfaces/msg/Time"](sec=t // 10**9, nanosec=t % 10**9)
        writer.write(
            "teleop/action",
            types["fan_ros_msgs/msg/HybridAction"](
                header=types["std_msgs/msg/Header"](stamp=stamp, frame_id=""), names=names,
                values=action, normalized=False, stats_fingerprint="",
            ),
            t,
        )
        action_idx += 1
    return end + dt_action


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", default=str(ROOT / "bags"), help="output folder (default: bags/)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--episodes", type=int, default=10, help="episodes per task bag")
    args = parser.parse_args(argv)
    embodiment = load_embodiment()
    store = fan_typestore()
    out = Path(args.output)
    for sub in ("calibration/sample", "tasks"):
        if (out / sub).exists():
            shutil.rmtree(out / sub)

    # Calibration: the 8 scripted trajectories of the core's routine (each combines several primitives; together
    # they cover every checklist item; single-arm ones keep the left arm still).
    for traj in calibration_routine(embodiment, seed=args.seed):
        i = traj.index
        path = out / "calibration" / "sample" / f"trajectory_{i:02d}.mcap"
        meta = {"kind": "calibration", "session": "sample", **traj.metadata(), "generator": "tools/make_sample_bags.py"}
        with BagWriter(path, metadata=meta, flush_interval_s=BY_SIZE_ONLY) as writer:
            write_episode(writer, embodiment, traj.positions, T0_NS + i * 10**11, 0, not traj.single_arm, store)
        print(f"wrote {path} ({len(traj.positions)} steps, {traj.name}: {', '.join(traj.items)})")

    for t_index, (task, spec) in enumerate(TASKS.items()):
        center, half = np.array(spec["center"]), np.array(spec["half"])
        path = out / "tasks" / f"{task}.mcap"
        meta = {"kind": "demonstrations", "task": task, "episodes": args.episodes, "generator": "tools/make_sample_bags.py"}
        with BagWriter(path, metadata=meta, flush_interval_s=BY_SIZE_ONLY) as writer:
            t_ns = T0_NS + 10**13 * (t_index + 1)
            for ep in range(args.episodes):
                rng = np.random.default_rng([args.seed, t_index, ep])
                q = trajectory(rng, embodiment, center - half, center + half, spec["speed"], 4, spec["bimanual"])
                t_ns = write_episode(writer, embodiment, q, t_ns, ep, spec["bimanual"], store) + 10**9
        print(f"wrote {path} ({args.episodes} episodes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
