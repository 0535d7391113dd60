"""The study's datasets as bags: expert demonstrations per task (what teleoperation would record) and the
calibration set C (the scripted calibration routine), cached under a key of the simulator's source, so a
change to a task's expert or scene makes new bags instead of reusing stale ones."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path
from typing import Callable

import numpy as np

from ..core.embodiment import Embodiment
from ..core.errors import DimensionError
from ..demos.record import hand_metadata, record_demonstrations, write_demonstrations

__all__ = ["simulator_key", "routine_key", "demo_bag", "demo_bag_path", "calibration_file"]


#: Bumped when what a demonstrations bag records changes (2: object poses include moving parts; 3: the expert is
#: teleoperated through a person's hand, sim_bridge.teleoperator, and joint states are encoder readings).
DEMO_FORMAT = 3


def simulator_key() -> str:
    """A short hash of the simulator's code and assets (tasks, scenes, world, the URDFs) and DEMO_FORMAT."""
    import sim_bridge

    root = Path(sim_bridge.__file__).parent
    digest = hashlib.sha256(f"demos@{DEMO_FORMAT}".encode())
    for path in sorted([*root.rglob("*.py"), *(root / "assets").glob("*")]):
        # the ROS node and its parameter table do not change what a rollout does
        if path.is_file() and path.name not in ("node.py", "bridge_parameters.py"):
            digest.update(path.relative_to(root).as_posix().encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def _partial(path: Path) -> Path:
    """Where a file is written before it is renamed into place: named by this process, so two studies (or a study
    and a bench) filling one cache at once never write into each other's file; the same inputs give the same
    bytes, so whichever rename comes last leaves the same file."""
    path = Path(path)
    partial = path.with_name(f"{path.stem}.{os.getpid()}.partial{path.suffix}")
    partial.unlink(missing_ok=True)
    return partial


def demo_bag_path(cache: Path, task: str, episodes: int, seed: int, noise: float = 0.0, hand: float = 1.0) -> Path:
    """Where `demo_bag` keeps `episodes` demonstrations of `task` from initial states seed, seed + 1, ...: the
    first seed names the bag, so the study's seeds (each its own first seed, fan_ros.study.runner) and their
    held-out episodes never share one."""
    suffix = (f"-noise{noise:g}" if noise > 0 else "") + (f"-hand{hand:g}" if hand != 1.0 else "")
    return Path(cache) / f"demos-{simulator_key()}" / f"{task}-n{int(episodes)}-s{int(seed)}{suffix}.mcap"


def demo_bag(cache: Path, task: str, episodes: int, seed: int, embodiment: Embodiment,
             log: Callable[[str], None] = print, noise: float = 0.0, hand: float = 1.0) -> Path:
    """DIR/demos-<key>/<task>-n<episodes>-s<seed>[-noise<rad>][-hand<scale>].mcap (`demo_bag_path`), recorded
    on first use (the teleoperator's hand at `hand` x its default variation; the suffix only when it is not 1)."""
    path = demo_bag_path(cache, task, episodes, seed, noise, hand)
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = _partial(path)
        _, scores = record_demonstrations(task, episodes, seed, partial, embodiment, log=lambda line: None, noise=noise,
                                          hand=hand)
        os.replace(partial, path)  # a crash mid-recording leaves no bag that looks complete
        log(f"  demos {task}: {episodes} expert episodes (mean score {scores.mean():.1f}) -> {path}")
    return path


# -- the calibration set C, recorded on the simulated robot -------------------------------------------------
def _calibration_task(trajectory, approach_s: float = 1.5):
    """The scripted calibration routine's trajectory as a sim_bridge task: the robot follows the routine's
    joint commands (after a minimum-jerk approach from READY_POSE to its first pose, as teleop approaches
    before playing), so the recorded actions are command minus measured position, exactly as in the
    demonstrations. No objects, no rubric (it scores 0)."""
    from sim_bridge.tasks import CONTROL_HZ, Task
    from sim_bridge.world import READY_POSE

    from ..calibration.routine import min_jerk

    if abs(trajectory.rate_hz - CONTROL_HZ) > 1e-9:
        raise DimensionError(f"calibration trajectory at {trajectory.rate_hz} Hz; the simulator controls at {CONTROL_HZ} Hz")
    start = np.concatenate([READY_POSE, READY_POSE])
    approach = min_jerk(start, trajectory.positions[0], max(2, int(round(approach_s * CONTROL_HZ))))
    positions = np.concatenate([approach, trajectory.positions])

    class CalibrationReplay(Task):
        name, scene, single_arm = f"calibration_{trajectory.index}", "empty", False
        horizon = len(positions)
        description = f"calibration trajectory {trajectory.index} ({trajectory.name})"

        def reset(self, world, seed: int) -> None:
            world.reset(int(seed), self.scene)
            self.step = 0

        def expert(self, world) -> np.ndarray:
            target = positions[min(self.step, len(positions) - 1)]
            self.step += 1
            return target.copy()

        def stages(self):
            return ()

    return CalibrationReplay()


#: Bumped when what the study records of the calibration routine changes (1: positions hashed as computed,
#: which named the recording differently on CPUs with other float paths; 2: routine_key, the routine's inputs).
ROUTINE_KEY_FORMAT = 2


def routine_key(embodiment: Embodiment, seed: int = 0) -> str:
    """A short hash of what defines the scripted calibration routine of `seed`, the same on every machine: the
    routine's code (fan_ros/calibration/routine.py), its robot numbers (config/calibration/<name>_routine.yaml as
    read), the embodiment numbers it reads (joint names, limits, action rate, the single-arm side), the seed, and
    each trajectory's length. Not the positions themselves: they come out of numpy's elementwise math (the
    min-jerk powers), whose last bits differ between CPUs (AVX-512 or not), and their hash named one routine
    differently on two machines; rounding them could still flip at a boundary. The lengths are integers from
    exact IEEE arithmetic (the random jitter, the speeds), the same everywhere, and they change if numpy's random
    streams ever did."""
    from ..calibration import routine as routine_module
    from ..calibration.routine import RoutinePoses, calibration_routine

    poses = RoutinePoses.of(embodiment)
    inputs = {
        "format": ROUTINE_KEY_FORMAT,
        "code": hashlib.sha256(Path(routine_module.__file__).read_bytes()).hexdigest(),
        # repr(float) round-trips exactly: these are the numbers as parsed, not as printed in the YAML
        "poses": {"home": [repr(float(v)) for v in poses.home], "mirror": [repr(float(v)) for v in poses.mirror],
                  "reach": {k: [repr(float(v)) for v in poses.reach[k]] for k in sorted(poses.reach)},
                  "yaw": {k: repr(float(poses.yaw[k])) for k in sorted(poses.yaw)},
                  "speeds": [repr(poses.joint_speed), repr(poses.wrist_speed), repr(poses.gripper_speed)]},
        "embodiment": {"names": list(embodiment.names), "arms": list(embodiment.arms),
                       "gripper_joint": embodiment.gripper_joint, "single_arm_active": embodiment.single_arm_active,
                       "lower": [repr(float(v)) for v in embodiment.lower_limits],
                       "upper": [repr(float(v)) for v in embodiment.upper_limits],
                       "action_rate_hz": repr(float(embodiment.action_rate_hz))},
        "seed": int(seed),
        "lengths": [len(t.positions) for t in calibration_routine(embodiment, seed)],
    }
    return hashlib.sha256(json.dumps(inputs, sort_keys=True).encode()).hexdigest()[:12]


def calibration_file(cache: Path, embodiment: Embodiment, seed: int = 0, log: Callable[[str], None] = print,
                     hand: float = 1.0) -> Path:
    """q(C): the scripted calibration routine (fan_ros.calibration.routine, 8 trajectories) played on the simulated
    robot by the same teleoperator as the demonstrations (its hand at `hand` x the default variation), recorded
    as a calibration bag (DIR/demos-<key>/calibration-s<seed>-<routine_key>[-hand<scale>].mcap) and frozen with
    the same code as `fan_ros stats compute` into the .json beside it (both made on first use);
    returns the stats file's path. The bag sits beside it with the same name, .mcap. A study keeps copies of
    both in its own folder (fan_ros.study.runner): the q(C) of a study is the one it started with, on any
    machine, not whatever this cache or this CPU's floats give."""
    from sim_bridge.tasks import rollout
    from sim_bridge.teleoperator import TeleoperatedExpert
    from sim_bridge.world import BimanualWorld

    from ..bagio.dataset import compute_bag_stats
    from ..calibration.routine import calibration_routine

    routine = calibration_routine(embodiment, seed)
    # the routine lives in fan_ros.calibration, outside the simulator key: its defining inputs name the recording
    folder = Path(cache) / f"demos-{simulator_key()}"
    stem = f"calibration-s{seed}-{routine_key(embodiment, seed)}" + (f"-hand{hand:g}" if hand != 1.0 else "")
    bag, frozen = folder / f"{stem}.mcap", folder / f"{stem}.json"
    if frozen.exists():
        return frozen
    folder.mkdir(parents=True, exist_ok=True)
    trajectories = []
    with BimanualWorld(seed, "empty", renderer="tiny") as world:
        for trajectory in routine:
            task = _calibration_task(trajectory)
            operator = TeleoperatedExpert(lambda obs, task=task: task.expert(world), single_arm=False,
                                          seed=(seed, trajectory.index), scale=hand)
            trajectories.append(rollout(world, task, seed, operator, record_states=True)[1])
    partial = _partial(bag)
    write_demonstrations(partial, _calibration_task(routine[0]), trajectories, embodiment, seed=seed, kind="calibration",
                         extra={"task": "calibration", "horizon": max(t.steps for t in trajectories),
                                "hand_variation": hand_metadata(hand),
                                "routine": [t.metadata() for t in routine], "rubric": "",
                                "generator": "fan_ros study: the scripted calibration routine played in the simulator"})
    os.replace(partial, bag)
    stats = compute_bag_stats([bag], embodiment, protocol="FAN")
    frozen_partial = _partial(frozen)
    stats.save(frozen_partial)
    os.replace(frozen_partial, frozen)
    log(f"  calibration set C: {len(routine)} scripted trajectories played in the simulator -> {bag}; q(C) {stats.fingerprint}")
    return frozen
