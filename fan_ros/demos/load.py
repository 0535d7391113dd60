"""Loading a demonstrations bag (fan_ros.demos) as training episodes: one state per action, optionally the
context features (tcp positions, object poses, phase) and camera frames per action."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Sequence

import numpy as np

from ..bagio.dataset import load_episodes
from ..bagio.reader import bag_info, decode, read_messages
from ..core.embodiment import Embodiment
from ..core.images import rgb_frame
from ..core.interfaces import BAG_METADATA_NAME, EPISODE_TOPIC, OBJECT_POSES_TOPIC, camera_image_topic
from ..core.protocols import Episode
from ..policy.context import context_rows, episode_phases
from .errors import DemoBagError

__all__ = ["load_demos"]


def load_demos(path: str | os.PathLike[str], embodiment: Embodiment, cameras: Sequence[str] = (), *,
               context: bool = True) -> list[Episode]:
    """A demonstrations bag as episodes with one state per action; with `context` the context features per
    action (tcp positions by forward kinematics of the recorded joint states, object poses, phase), and with
    `cameras` the frames recorded at each action (the bag must hold them: `fan_ros sim demos --cameras`).

    The forward kinematics is the simulated PiPER-X's (sim_bridge, so pybullet), the same numbers the bridge
    publishes as tcp poses; without `context` the simulator is never imported."""
    if not context:
        return _load_demos(Path(path), embodiment, None, tuple(cameras))
    from sim_bridge.world import BimanualWorld

    with BimanualWorld(0, "empty", renderer="tiny") as kinematics:
        return _load_demos(Path(path), embodiment, kinematics, tuple(cameras))


def _load_demos(path: Path, embodiment: Embodiment, kinematics, cameras: tuple[str, ...] = ()) -> list[Episode]:
    path = Path(path)
    meta = bag_info(path).metadata.get(BAG_METADATA_NAME, {})
    try:  # (a bag is input: its metadata's numbers are checked like any other)
        horizon = int(meta.get("horizon", 0))
        control_hz = float(meta.get("control_hz", 30))
    except (TypeError, ValueError):
        raise DemoBagError(f"{path}: metadata horizon {meta.get('horizon')!r} / control_hz {meta.get('control_hz')!r} "
                           "are not numbers") from None
    if horizon < 0 or not (0 < control_hz <= 1000):
        raise DemoBagError(f"{path}: metadata horizon {horizon} / control_hz {control_hz:g} out of range "
                           "(horizon >= 0, 0 < control_hz <= 1000)")
    objects = meta.get("objects")
    if not horizon or objects is None:
        raise DemoBagError(f"{path}: not a `fan_ros sim demos` bag (metadata lacks horizon/objects)")
    missing = [c for c in cameras if c not in meta.get("cameras", [])]
    if missing:
        raise DemoBagError(f"{path}: holds no frames of camera(s) {missing} (recorded: {meta.get('cameras', [])}); "
                             "record it with `fan_ros sim demos --cameras ...`")
    topics = {camera_image_topic(c): i for i, c in enumerate(cameras)}
    markers, pose_times, poses = [], [], []
    frames: list[list[np.ndarray]] = [[] for _ in cameras]
    frame_times: list[list[int]] = [[] for _ in cameras]
    for raw in read_messages(path, [EPISODE_TOPIC, OBJECT_POSES_TOPIC, *topics]):
        if raw.topic == EPISODE_TOPIC:
            markers.append(raw.log_time_ns)
            continue
        msg = decode(raw)
        if raw.topic in topics:
            i = topics[raw.topic]
            if msg.encoding != "rgb8" or len(msg.data) != msg.height * msg.width * 3:
                raise DemoBagError(f"{path}: {raw.topic}: expected rgb8 frames, got {msg.encoding} "
                                     f"{msg.width}x{msg.height} with {len(msg.data)} bytes")
            frames[i].append(rgb_frame(msg.data, msg.height, msg.width, msg.width * 3, msg.encoding))
            frame_times[i].append(raw.log_time_ns)
            continue
        pose_times.append(raw.log_time_ns)
        poses.append([[p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y,
                       p.orientation.z, p.orientation.w] for p in msg.poses])
    episodes = load_episodes(path, embodiment, at_actions=True)
    if len(markers) != len(episodes):
        raise DemoBagError(f"{path}: {len(markers)} episode markers but {len(episodes)} episodes")
    def episode_of(times: list[int]) -> np.ndarray:
        """The episode each message belongs to: the last episode marker at or before it."""
        return np.searchsorted(np.asarray(markers), np.asarray(times), side="right") - 1

    which = episode_of(pose_times)
    pose_array = np.asarray(poses, dtype=np.float64).reshape(len(poses), len(objects), 7)
    # per camera: all its frames as one array and the episode of each
    camera_frames = [(camera, np.stack(stack) if stack else np.zeros((0, 1, 1, 3), np.uint8), episode_of(times))
                     for camera, stack, times in zip(cameras, frames, frame_times)]
    out = []
    for index, episode in enumerate(episodes):
        rows = pose_array[which == index]
        if len(rows) != len(episode.actions):
            raise DemoBagError(f"{path}: episode {index} has {len(rows)} object-pose messages for "
                                 f"{len(episode.actions)} actions")
        images = None
        if cameras:
            per_camera = []
            for camera, stack, belongs in camera_frames:
                mine = stack[belongs == index]
                if len(mine) != len(episode.actions):
                    raise DemoBagError(f"{path}: episode {index} has {len(mine)} frames of {camera} for "
                                         f"{len(episode.actions)} actions")
                per_camera.append(mine)
            images = np.stack(per_camera, axis=1)
        context_features = None
        if kinematics is not None:
            tcp = np.stack([kinematics.forward_kinematics(arm, episode.states[:, embodiment.arm_slice(arm)])
                            for arm in ("left", "right")], axis=1)
            context_features = context_rows(tcp, rows, episode_phases(np.arange(len(rows)), horizon))
        out.append(Episode(episode.task, episode.actions, episode.states, episode.source, context_features, images))
    return out
