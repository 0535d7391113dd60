"""Bags as datasets: exact statistics over a set of bags, and a task's episodes.

Used by `fan_ros stats compute|protocols`, by calibrate's freeze and by the trainers, so every consumer
turns bags into numbers the same way.
"""

from __future__ import annotations

import datetime as _dt
import mmap
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Iterable, Iterator, Sequence

import numpy as np

from ..core.embodiment import Embodiment
from ..core.errors import DimensionError
from ..core.protocols import Episode, statistics_label
from ..core.statistics import KeyStats, StreamingStats, compute_key_stats
from ..core.stats_file import NormStats, sha256_file
from .errors import BagError
from .reader import bag_files, bag_info
from .samples import choose_topics, extract_samples, iter_sample_chunks, split_episodes

__all__ = ["StatsSources", "ExactAccumulator", "compute_bag_stats", "load_episodes", "task_name"]

#: Default buffer for exact in-memory quantiles, in float64 values per key (400 MB).
DEFAULT_BUFFER_VALUES = 50_000_000


@dataclass(frozen=True)
class StatsSources:
    """What a stats computation read, for the provenance."""

    bags: list[dict]
    kinds: set[str]


def _empty(shape: tuple[int, int], dtype: np.dtype) -> np.ndarray:
    """np.empty, but with its pages mapped at once (MAP_POPULATE) where the OS offers that: a buffer is written
    through anyway, and the kernel populating it in one call is far cheaper than a page fault per 4 kB page
    (measured 0.094 s instead of 0.64 s for 212 MB on the 2-core VMs). The memory goes with the array."""
    nbytes = int(np.prod(shape)) * dtype.itemsize
    populate = getattr(mmap, "MAP_POPULATE", None)
    if nbytes < (16 << 20) or populate is None:
        return np.empty(shape, dtype=dtype)
    try:
        region = mmap.mmap(-1, nbytes, flags=mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS | populate)
    except (OSError, ValueError):
        return np.empty(shape, dtype=dtype)
    return np.frombuffer(region, dtype=dtype).reshape(shape)


class ExactAccumulator:
    """Exact statistics of one key over a stream of (n, D) chunks, the core's way, with memory bounded.

    While the samples fit `max_buffer_values` (per key, in float64 values), they are held once, dimension by
    dimension ((D, n), filled a row at a time, `dtype` float64 or float32 for float32 sources) and
    `compute_key_stats` runs on one dimension at a time, in float64, without another copy of the samples: the
    same numbers as on the whole (n, D) array, since its reductions and selections run along each dimension.
    Beyond the buffer,
    `StreamingStats` takes over (what is held so far becomes its first chunk), and `finish` then needs the
    source again for its exact selection passes. `capacity` is how many samples to expect (a bound: more grow
    the buffer, fewer are compacted away).
    """

    def __init__(self, names: Sequence[str], capacity: int, *, max_buffer_values: int = DEFAULT_BUFFER_VALUES,
                 what: str = "samples", dtype: np.dtype | type = np.float64) -> None:
        self.names, self.what, self.max_buffer_values = tuple(names), what, int(max_buffer_values)
        self.dtype = np.dtype(dtype)
        self.filled = 0
        self.stream: StreamingStats | None = None
        self.store: np.ndarray | None = None
        if self._fits(capacity):
            self.store = _empty((len(self.names), max(int(capacity), 1)), self.dtype)
        else:
            self.stream = StreamingStats(self.names, max_buffer_values=self.max_buffer_values, what=what)

    def _fits(self, count: int) -> bool:
        """The store for `count` samples, plus one float64 dimension when held narrower, within the buffer."""
        extra = count if self.dtype.itemsize < 8 else 0
        return (count * len(self.names) * self.dtype.itemsize) // 8 + extra <= self.max_buffer_values

    @property
    def count(self) -> int:
        return self.stream.count if self.stream is not None else self.filled

    @property
    def passes(self) -> int:
        return self.stream.passes if self.stream is not None else 1

    def add(self, chunk: np.ndarray) -> None:
        if self.stream is not None:
            self.stream.add(chunk)
            return
        n = len(chunk)
        if chunk.ndim != 2 or chunk.shape[1] != len(self.names):
            raise DimensionError(f"{self.what}: expected samples of shape (n, {len(self.names)}), got {chunk.shape}")
        need = self.filled + n
        if need > self.store.shape[1]:
            if not self._fits(need):  # past the buffer: bounded memory from here on
                self.stream = StreamingStats(self.names, max_buffer_values=self.max_buffer_values, what=self.what)
                self.stream.add(self.store[:, : self.filled].T)
                self.store = None
                self.stream.add(chunk)
                return
            grown = max(need, 2 * self.store.shape[1])
            while not self._fits(grown):
                grown = (grown + need) // 2
            store = _empty((len(self.names), grown), self.dtype)
            store[:, : self.filled] = self.store[:, : self.filled]
            self.store = store
        for d in range(len(self.names)):  # a row at a time: ~7x faster than assigning the transpose
            self.store[d, self.filled : need] = chunk[:, d]
        self.filled = need

    def finish(self, source: Callable[[], Iterable[np.ndarray]] | None = None) -> KeyStats:
        if self.stream is not None:
            return self.stream.finish(source)
        if self.filled == 0:
            raise DimensionError(f"{self.what}: no samples to compute statistics from")
        dim, n = len(self.names), self.filled
        if n < self.store.shape[1]:  # compact the rows to (D, n), in place
            flat = self.store.reshape(-1)
            for d in range(1, dim):
                flat[d * n : (d + 1) * n] = flat[d * self.store.shape[1] : d * self.store.shape[1] + n].copy()
            self.store = flat[: dim * n].reshape(dim, n)
        store, self.store = self.store, None
        # one dimension at a time: the numbers of compute_key_stats on the whole (n, D) array (its reductions
        # and selections run along each dimension), measured 1.3-2.7x faster, its temporaries one row's size;
        # a float64 row is used (and partitioned) in place, a float32 row converted into one float64 row
        wide = _empty((1, n), np.dtype(np.float64))[0] if self.dtype != np.float64 else None  # one, reused
        parts = []
        for row, name in zip(store, self.names):
            if wide is not None:
                wide[:] = row
                row = wide
            parts.append(compute_key_stats(row[:, None], [name], f"{self.what} '{name}'"))
        return KeyStats(self.names, *(np.concatenate([getattr(p, f) for p in parts])
                                      for f in ("q01", "q99", "mean", "std", "min", "max")), n)


def _sha256_bag(path: Path) -> str:
    if path.is_dir():
        import hashlib

        digest = hashlib.sha256()
        for f in sorted(path.iterdir()):
            if f.is_file():
                digest.update(f.name.encode())
                digest.update(sha256_file(f).encode())
        return "sha256:" + digest.hexdigest()
    return sha256_file(path)


def compute_bag_stats(
    paths: Sequence[str | os.PathLike[str]],
    embodiment: Embodiment,
    *,
    protocol: str | None = None,
    action_topic: str | None = None,
    state_topic: str | None = None,
    at_actions: bool = False,
    allow_non_calibration: bool = False,
    max_buffer_values: int = DEFAULT_BUFFER_VALUES,
    progress: Callable[[Path], None] | None = None,
    chunked: bool = True,
) -> NormStats:
    """Exact statistics over every action and state sample of the bags.

    Protocol: FAN when every bag says it is a calibration recording (its `fan_ros` metadata); asking for FAN
    over other bags is refused unless `allow_non_calibration` (Causality: FAN statistics come only from
    calibration data). Otherwise the statistics are labelled `dataset`, i.e. q(D) of the given bags.
    `chunked=False` reads every bag through the per-message path (the reference the chunk path must equal).
    """
    files = bag_files(paths)
    infos = [bag_info(p) for p in files]
    kinds = {i.kind for i in infos}
    all_calibration = kinds == {"calibration"}
    others = [f"{i.path} ({i.kind})" for i in infos if i.kind != "calibration"]
    protocol = statistics_label(protocol, from_calibration=all_calibration, force=allow_non_calibration,
                                source=f"these bags are not marked as calibration: {others}")
    choices = [choose_topics(p, embodiment, action_topic, state_topic) for p in files]
    # the provenance's content hashes, computed by a thread while the bags are decoded (hashing releases the GIL)
    hasher = ThreadPoolExecutor(max_workers=1, thread_name_prefix="fan_ros-sha256")
    digests = [hasher.submit(_sha256_bag, p) for p in files]
    hasher.shutdown(wait=False)
    # how many samples to expect: the messages of the topics they come from (a bound; see ExactAccumulator)
    action_bound = sum(i.topics[t].count for i, c in zip(infos, choices) for t in c.action_topics)
    state_bound = action_bound if at_actions else sum(i.topics[t].count for i, c in zip(infos, choices) for t in c.state_topics)
    action_acc = ExactAccumulator(embodiment.names, action_bound, max_buffer_values=max_buffer_values, what="actions")
    state_acc = ExactAccumulator(embodiment.names, state_bound, max_buffer_values=max_buffer_values, what="states")

    def chunks() -> Iterator:
        for path, choice in zip(files, choices):
            if progress:
                progress(path)
            yield from iter_sample_chunks(path, embodiment, choice, at_actions=at_actions, need_order=False,
                                          chunked=chunked)

    try:
        per_bag: dict[str, list[int]] = {}
        for chunk in chunks():
            action_acc.add(chunk.actions)
            state_acc.add(chunk.states)
            counts = per_bag.setdefault(chunk.source, [0, 0])
            counts[0] += len(chunk.actions)
            counts[1] += len(chunk.states)
        action = action_acc.finish(lambda: (c.actions for c in chunks()))
        state = state_acc.finish(lambda: (c.states for c in chunks()))
    except BaseException:
        for digest in digests:  # a failed computation does not wait for the hashes of bags it will not use
            digest.cancel()
        raise
    bags = [
        {
            "path": str(p), "sha256": digest.result(), "kind": i.kind,
            "action_topics": list(c.action_topics), "state_topics": list(c.state_topics),
            "actions_derived_from_commands": c.derived,
            "action_samples": per_bag.get(str(p), [0, 0])[0], "state_samples": per_bag.get(str(p), [0, 0])[1],
        }
        for p, i, c, digest in zip(files, infos, choices, digests)
    ]
    provenance = {
        "source": "calibration bags" if all_calibration else "non-calibration bags: " + ", ".join(sorted(kinds)),
        "bags": bags,
        "action_samples": action.count,
        "state_samples": state.count,
        "state_sampling": "latest state at each action" if at_actions else "every state message",
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "embodiment": embodiment.name,
        "tool": "fan_ros stats compute",
    }
    return NormStats(action, state, protocol, provenance)


def task_name(path: str | os.PathLike[str]) -> str:
    """A task's name: the `task` of its bag metadata, else the file's name without its extension, or the
    folder's name as it is (a rosbag2 folder `press_button.v2/` is the task "press_button.v2")."""
    path = Path(path)
    files = bag_files([path])
    info = bag_info(files[0])
    return str(info.metadata.get("fan_ros", {}).get("task") or (path.name if path.is_dir() else path.stem))


def load_episodes(path: str | os.PathLike[str], embodiment: Embodiment, task: str | None = None,
                  action_topic: str | None = None, state_topic: str | None = None,
                  at_actions: bool = False) -> list[Episode]:
    """A task's episodes: one per bag in a folder, or split at `fan/episode` markers inside a bag.

    States are every state message by default (what statistics use); with `at_actions`, the latest state at
    each action, one per action (what a policy is trained on: the observation the action was taken from).
    """
    path = Path(path)
    task = task or task_name(path)
    episodes: list[Episode] = []
    for bag in bag_files([path]):
        samples = extract_samples(bag, embodiment, action_topic=action_topic, state_topic=state_topic, at_actions=at_actions)
        for actions, states in split_episodes(samples):
            if len(actions) and len(states):
                episodes.append(Episode(task, actions, states, str(bag)))
    if not episodes:
        raise BagError(f"{path}: no episodes with both actions and states")
    return episodes
