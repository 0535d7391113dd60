"""What a policy sees: the normalized joint state, optional context features, a task one-hot, optional images.

`ObservationSpec` travels in the checkpoint's metadata, so whoever runs the policy builds the very input it
was trained on: the vector `[normalize(state) (14), context (context_dim), one-hot of the task (len(tasks))]`
and, for a policy with an image encoder, the frames of `cameras` resized to `image_size` x `image_size`
(`prepare_images`). The context is what the simulator knows and a camera would show (object poses, the
episode phase: see fan_ros.policy.context); the deployable policy sees the cameras instead. The one-hot
stands in for the language prompt of a VLA.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from ..core.errors import DimensionError
from ..core.protocols import Episode
from ..core.stats_file import NormStats

__all__ = ["ObservationSpec", "encode_observations", "prepare_images", "chunk_targets", "episode_arrays", "episode_images"]


@dataclass(frozen=True)
class ObservationSpec:
    state_dim: int = 14
    context_dim: int = 0
    context_layout: str = ""  # what the context columns mean, for humans and for checks
    tasks: tuple[str, ...] = ()  # the one-hot vocabulary (empty: no task input)
    cameras: tuple[str, ...] = ()  # camera namespaces the image encoder sees, in this order (empty: no images)
    image_size: int = 0  # frames are resized to image_size x image_size before the encoder
    # For a context built from perception on a robot (fan_ros.policy.context): the objects in slot order and the
    # task's horizon in seconds (the phase's denominator). Empty / 0 for multi-task policies that leave them to
    # the deployment's parameters.
    objects: tuple[str, ...] = ()
    horizon_s: float = 0.0

    def __post_init__(self) -> None:
        if bool(self.cameras) != (self.image_size > 0):
            raise DimensionError(f"an observation spec with cameras needs an image_size > 0 and one without none; "
                                 f"got cameras {list(self.cameras)}, image_size {self.image_size}")
        if (self.objects or self.horizon_s) and not self.context_dim:
            raise DimensionError(f"an observation spec names perceived objects {list(self.objects)} / a horizon "
                                 f"{self.horizon_s} s but has no context features")
        if self.horizon_s < 0:
            raise DimensionError(f"an observation spec's horizon must be >= 0 s, got {self.horizon_s}")

    @property
    def dim(self) -> int:
        """Width of the observation vector (images travel beside it)."""
        return self.state_dim + self.context_dim + len(self.tasks)

    def to_json(self) -> dict[str, Any]:
        return {"state_dim": self.state_dim, "context_dim": self.context_dim, "context_layout": self.context_layout,
                "tasks": list(self.tasks), "cameras": list(self.cameras), "image_size": self.image_size,
                "objects": list(self.objects), "horizon_s": self.horizon_s}

    @classmethod
    def from_json(cls, data: Mapping[str, Any] | None, state_dim: int) -> "ObservationSpec":
        if not data:  # checkpoints before the spec existed: the normalized state alone
            return cls(state_dim=state_dim)
        return cls(int(data["state_dim"]), int(data.get("context_dim", 0)), str(data.get("context_layout", "")),
                   tuple(data.get("tasks", ())), tuple(data.get("cameras", ())), int(data.get("image_size", 0)),
                   tuple(data.get("objects", ())), float(data.get("horizon_s", 0.0)))

    def task_onehot(self, task: str, rows: int) -> np.ndarray:
        out = np.zeros((rows, len(self.tasks)))
        if self.tasks:
            if task not in self.tasks:
                raise DimensionError(f"task {task!r} is not in the policy's task vocabulary {list(self.tasks)}")
            out[:, self.tasks.index(task)] = 1.0
        return out


def encode_observations(spec: ObservationSpec, normalized_state: np.ndarray, context: np.ndarray | None,
                        task: str) -> np.ndarray:
    """(T, state_dim) normalized states + (T, context_dim) context + task -> (T, spec.dim) float32."""
    normalized_state = np.atleast_2d(np.asarray(normalized_state, dtype=np.float64))
    rows = len(normalized_state)
    if normalized_state.shape[1] != spec.state_dim:
        raise DimensionError(f"state has {normalized_state.shape[1]} dims; the policy expects {spec.state_dim}")
    if spec.context_dim:
        if context is None:
            raise DimensionError(f"the policy needs {spec.context_dim} context features ({spec.context_layout}) "
                                 "but none were given")
        context = np.atleast_2d(np.asarray(context, dtype=np.float64))
        if context.shape != (rows, spec.context_dim):
            raise DimensionError(f"context has shape {context.shape}; the policy expects ({rows}, {spec.context_dim})")
        parts = [normalized_state, context]
    else:
        parts = [normalized_state]
    parts.append(spec.task_onehot(task, rows))
    out = np.concatenate(parts, axis=1).astype(np.float32)
    if not np.all(np.isfinite(out)):
        raise DimensionError(f"observation of task {task!r} is not finite")
    return out


def _resize(frames: np.ndarray, size: int) -> np.ndarray:
    """(..., H, W, 3) -> (..., size, size, 3) by sampling the pixel nearest each output pixel's centre
    (training frames and live frames go through this same function, so they match exactly)."""
    h, w = frames.shape[-3], frames.shape[-2]
    if (h, w) == (size, size):
        return frames
    rows = np.minimum(((np.arange(size) + 0.5) * h / size).astype(np.int64), h - 1)
    cols = np.minimum(((np.arange(size) + 0.5) * w / size).astype(np.int64), w - 1)
    return frames[..., rows[:, None], cols[None, :], :]


def prepare_images(spec: ObservationSpec, images: Mapping[str, np.ndarray]) -> np.ndarray:
    """{camera: (H, W, 3) or (T, H, W, 3) uint8} -> (T, len(spec.cameras), size, size, 3) uint8, in the spec's
    camera order; a missing camera or a frame that is not uint8 RGB is an error naming the camera."""
    out = []
    for camera in spec.cameras:
        if camera not in images:
            raise DimensionError(f"the policy sees camera {camera!r} but no frame of it was given "
                                 f"(cameras given: {sorted(images)})")
        frames = np.asarray(images[camera])
        if frames.ndim == 3:
            frames = frames[None]
        if frames.dtype != np.uint8 or frames.ndim != 4 or frames.shape[-1] != 3:
            raise DimensionError(f"camera {camera!r}: frames must be uint8 (H, W, 3) RGB, got {frames.dtype} {frames.shape}")
        out.append(_resize(frames, spec.image_size))
    if len({len(f) for f in out}) > 1:
        raise DimensionError(f"cameras {list(spec.cameras)} gave different numbers of frames: {[len(f) for f in out]}")
    return np.ascontiguousarray(np.stack(out, axis=1))


def episode_images(episodes: Sequence[Episode], spec: ObservationSpec) -> np.ndarray:
    """The episodes' frames for the spec's cameras, (N, cameras, size, size, 3) uint8, rows as episode_arrays'."""
    out = []
    for episode in episodes:
        if episode.images is None:
            raise DimensionError(f"episode of {episode.task} ({episode.source}) has no images; the policy sees "
                                 f"cameras {list(spec.cameras)} (record demonstrations with --cameras)")
        if episode.images.shape[1] != len(spec.cameras):
            raise DimensionError(f"episode of {episode.task} ({episode.source}) has {episode.images.shape[1]} cameras; "
                                 f"the policy sees {len(spec.cameras)}: {list(spec.cameras)}")
        out.append(_resize(episode.images, spec.image_size))
    return np.concatenate(out)


def chunk_targets(actions: np.ndarray, chunk: int) -> np.ndarray:
    """(T, D) -> (T, chunk, D): the next `chunk` actions from each step, the last one repeated at the end."""
    index = np.minimum(np.arange(len(actions))[:, None] + np.arange(chunk)[None, :], len(actions) - 1)
    return actions[index]


def _aligned(episode: Episode) -> tuple[np.ndarray, np.ndarray]:
    """(states, actions), one state per action: the state each action was taken from."""
    if len(episode.states) != len(episode.actions):
        raise DimensionError(f"episode of {episode.task} ({episode.source}): {len(episode.states)} states for "
                             f"{len(episode.actions)} actions; load it with at_actions=True")
    return episode.states, episode.actions


def episode_arrays(episodes: Sequence[Episode], stats: NormStats, spec: ObservationSpec,
                   chunk: int) -> tuple[np.ndarray, np.ndarray]:
    """Training arrays under `stats`: observations (N, spec.dim) and normalized action chunks (N, chunk, 14)."""
    if not episodes:
        raise DimensionError("no episodes to train on")
    state_norm = stats.normalizer("state", warn=False)
    action_norm = stats.normalizer("action", warn=False)
    obs, targets = [], []
    for episode in episodes:
        states, actions = _aligned(episode)
        obs.append(encode_observations(spec, state_norm.normalize(states), episode.context, episode.task))
        targets.append(chunk_targets(action_norm.normalize(actions), chunk).astype(np.float32))
    return np.concatenate(obs), np.concatenate(targets)
