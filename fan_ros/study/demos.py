"""The study's datasets as bags: expert demonstrations per task (what teleoperation would record) and the
calibration set C (the scripted calibration routine), cached under a key of the simulator's source, so a
change to a task's expert or scene makes new bags instead of reusing stale ones."""

from __future__ import annotations

import hashlib
from pathlib import Path
from typing import Callable

import numpy as np

from ..bagio.dataset import load_episodes
from ..bagio.reader import bag_info, decode, read_messages
from ..bagio.samples import EPISODE_TOPIC
from ..cli.sim_cmd import OBJECT_POSES_TOPIC, record_demonstrations
from ..core.embodiment import Embodiment
from ..core.errors import DimensionError
from ..core.protocols import Episode
from .context import context_rows

__all__ = ["simulator_key", "demo_bag", "load_demos"]


#: Bumped when what a demonstrations bag records changes (2: object poses include moving parts).
DEMO_FORMAT = 2


def simulator_key() -> str:
    """A short hash of the simulator's code and assets (tasks, scenes, world, the URDFs) and DEMO_FORMAT."""
    import sim_bridge

    root = Path(sim_bridge.__file__).parent
    digest = hashlib.sha256(f"demos@{DEMO_FORMAT}".encode())
    for path in sorted([*root.glob("*.py"), *(root / "assets").glob("*")]):
        if path.is_file() and path.name != "node.py":  # the ROS node does not change what a rollout does
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def demo_bag(cache: Path, task: str, episodes: int, seed: int, embodiment: Embodiment,
             log: Callable[[str], None] = print, noise: float = 0.0) -> Path:
    """DIR/demos-<key>/<task>-n<episodes>-s<seed>[-noise<rad>].mcap, recorded on first use."""
    suffix = f"-noise{noise:g}" if noise > 0 else ""
    path = Path(cache) / f"demos-{simulator_key()}" / f"{task}-n{episodes}-s{seed}{suffix}.mcap"
    if not path.exists():
        path.parent.mkdir(parents=True, exist_ok=True)
        partial = path.with_suffix(".partial.mcap")
        partial.unlink(missing_ok=True)
        _, scores = record_demonstrations(task, episodes, seed, partial, embodiment, log=lambda line: None, noise=noise)
        partial.rename(path)  # a crash mid-recording leaves no bag that looks complete
        log(f"  demos {task}: {episodes} expert episodes (mean score {scores.mean():.1f}) -> {path}")
    return path


def load_demos(path: Path, embodiment: Embodiment) -> list[Episode]:
    """A demonstrations bag as episodes with one state per action and the context features per action
    (tcp positions by forward kinematics of the recorded joint states, object poses, phase)."""
    from sim_bridge.world import BimanualWorld

    with BimanualWorld(0, "empty", renderer="tiny") as kinematics:
        return _load_demos(path, embodiment, kinematics)


def _load_demos(path: Path, embodiment: Embodiment, kinematics) -> list[Episode]:
    path = Path(path)
    meta = bag_info(path).metadata.get("fan_ros", {})
    horizon = int(meta.get("horizon", 0))
    objects = meta.get("objects")
    if not horizon or objects is None:
        raise DimensionError(f"{path}: not a `fan_ros sim demos` bag (metadata lacks horizon/objects)")
    markers, pose_times, poses = [], [], []
    for raw in read_messages(path, [EPISODE_TOPIC, OBJECT_POSES_TOPIC]):
        if raw.topic == EPISODE_TOPIC:
            markers.append(raw.log_time_ns)
            continue
        msg = decode(raw)
        pose_times.append(raw.log_time_ns)
        poses.append([[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                       p.orientation.z, p.orientation.w] for p in msg.poses])
    episodes = load_episodes(path, embodiment, at_actions=True)
    if len(markers) != len(episodes):
        raise DimensionError(f"{path}: {len(markers)} episode markers but {len(episodes)} episodes")
    which = np.searchsorted(np.asarray(markers), np.asarray(pose_times), side="right") - 1
    pose_array = np.asarray(poses, dtype=np.float64).reshape(len(poses), len(objects), 7)
    out = []
    for index, episode in enumerate(episodes):
        rows = pose_array[which == index]
        if len(rows) != len(episode.actions):
            raise DimensionError(f"{path}: episode {index} has {len(rows)} object-pose messages for "
                                 f"{len(episode.actions)} actions")
        tcp = np.stack([kinematics.forward_kinematics(arm, episode.states[:, embodiment.arm_slice(arm)])
                        for arm in ("left", "right")], axis=1)
        out.append(Episode(episode.task, episode.actions, episode.states, episode.source,
                           context_rows(tcp, rows, horizon)))
    return out
