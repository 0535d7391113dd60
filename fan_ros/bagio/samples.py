"""From bag messages to the numpy samples the statistics are computed over.

Actions
- `fan_ros_msgs/msg/HybridAction`: mapped by `names` (never by position); a normalized action is refused,
  statistics are over physical units.
- `std_msgs/msg/Float32MultiArray` / `Float64MultiArray`: exactly 14 values in the embodiment's order.
- Derived from the real driver's per-arm topics (`left|right/joint_ctrl_single` commands with
  `left|right/joint_states_single` states), by this pairing rule: an action sample is made at every command
  of the pacing arm (the single-arm active arm, `right`, when it has commands; otherwise the other arm).
  For each arm, delta joint = (its latest command at or before that time) - (its latest measured state at or
  before that command's own log time); gripper = the commanded opening. An arm that never received a command
  contributes zeros (the single-arm clamp). Commands that arrive before the first state of their arm are
  skipped and counted.

States
- `sensor_msgs/msg/JointState` with the 14 embodiment names in any order (mapped by name), or the per-arm
  driver topics (`joint1`..`joint6`, `gripper` under `left/` and `right/`), combined into one 14-D state at
  every message of the single-arm active arm (`right`), with the other arm's latest state (skipped until
  both arms have reported). By default every state message is a sample; `at_actions`
  instead takes the latest state at or before each action.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator, Sequence

import numpy as np

from ..core.embodiment import Embodiment
from ..core.errors import DimensionError, NonFiniteError
from .errors import MessageTypeError, TopicError
from .reader import RawMessage, bag_info, decode, read_messages

__all__ = [
    "ACTION_TYPES",
    "STATE_TYPE",
    "EPISODE_TOPIC",
    "BagSamples",
    "TopicChoice",
    "choose_topics",
    "extract_samples",
    "iter_sample_chunks",
    "split_episodes",
]

HYBRID_ACTION = "fan_ros_msgs/msg/HybridAction"
MULTI_ARRAYS = ("std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray")
ACTION_TYPES = (HYBRID_ACTION, *MULTI_ARRAYS)
STATE_TYPE = "sensor_msgs/msg/JointState"
#: Marks the start of an episode inside a multi-episode bag (std_msgs/msg/UInt32, the episode index).
EPISODE_TOPIC = "fan/episode"
#: Topics a bag of the real driver carries, per arm.
DRIVER_COMMAND = "joint_ctrl_single"
DRIVER_STATE = "joint_states_single"


@dataclass(frozen=True)
class TopicChoice:
    """Which topics of a bag give actions and states, and how."""

    action_topics: tuple[str, ...]  # one topic, or the per-arm command topics when derived
    state_topics: tuple[str, ...]  # one 14-name JointState topic, or the per-arm state topics
    derived: bool  # actions derived from per-arm driver commands

    def all_topics(self) -> list[str]:
        return sorted({*self.action_topics, *self.state_topics})


@dataclass
class BagSamples:
    """Samples of one bag: (n, 14) actions and (m, 14) states in the embodiment's order, with log times."""

    source: str
    actions: np.ndarray
    action_times: np.ndarray
    states: np.ndarray
    state_times: np.ndarray
    choice: TopicChoice
    skipped: dict[str, int] = field(default_factory=dict)
    episode_starts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))


def _strip(topic: str) -> str:
    return topic.lstrip("/")


def _arm_topic(topics: dict[str, str], arm: str, leaf: str) -> str | None:
    for topic in topics:
        if _strip(topic) == f"{arm}/{leaf}" or _strip(topic).endswith(f"/{arm}/{leaf}"):
            return topic
    return None


def choose_topics(
    path: str | Path,
    embodiment: Embodiment,
    action_topic: str | None = None,
    state_topic: str | None = None,
) -> TopicChoice:
    """Pick the action and state topics of a bag: the ones asked for, or the only candidates."""
    info = bag_info(path)
    types = {t.topic: t.typename for t in info.topics.values()}

    def find(topic: str) -> str:
        for candidate in types:
            if _strip(candidate) == _strip(topic):
                return candidate
        raise TopicError(f"{path}: topic '{topic}' is not in the bag; it has {sorted(types)}")

    per_arm_states = [_arm_topic(types, arm, DRIVER_STATE) for arm in embodiment.arms]
    per_arm_commands = [_arm_topic(types, arm, DRIVER_COMMAND) for arm in embodiment.arms]

    if action_topic is not None:
        topic = find(action_topic)
        if types[topic] not in ACTION_TYPES:
            raise MessageTypeError(f"{path}: action topic '{topic}' is {types[topic]}; expected one of {list(ACTION_TYPES)}")
        actions, derived = (topic,), False
    else:
        candidates = sorted(t for t, ty in types.items() if ty in ACTION_TYPES)
        if len(candidates) == 1:
            actions, derived = (candidates[0],), False
        elif len(candidates) > 1:
            raise TopicError(f"{path}: several action topics {candidates}; choose one with --action-topic")
        elif any(per_arm_commands):
            actions, derived = tuple(t for t in per_arm_commands if t), True
        else:
            raise TopicError(
                f"{path}: no action topic (types {list(ACTION_TYPES)}) and no per-arm '{DRIVER_COMMAND}' commands; "
                f"topics are {sorted(types)}"
            )

    if state_topic is not None:
        topic = find(state_topic)
        if types[topic] != STATE_TYPE:
            raise MessageTypeError(f"{path}: state topic '{topic}' is {types[topic]}; expected {STATE_TYPE}")
        states: tuple[str, ...] = (topic,)
    else:
        joint_topics = sorted(t for t, ty in types.items() if ty == STATE_TYPE and t not in per_arm_states and t not in per_arm_commands)
        if len(joint_topics) == 1:
            states = (joint_topics[0],)
        elif len(joint_topics) > 1:
            raise TopicError(f"{path}: several JointState topics {joint_topics}; choose one with --state-topic")
        elif all(per_arm_states):
            states = tuple(t for t in per_arm_states if t)
        else:
            raise TopicError(f"{path}: no state topic ({STATE_TYPE}) found; topics are {sorted(types)}")
    if derived and len(states) == 1:
        raise TopicError(f"{path}: actions derived from per-arm commands need the per-arm '{DRIVER_STATE}' topics")
    return TopicChoice(actions, states, derived)


def _joint_vector(msg, order: Sequence[str], what: str) -> np.ndarray:
    names = list(msg.name)
    position = np.asarray(msg.position, dtype=np.float64)
    if len(names) != len(position):
        raise DimensionError(f"{what}: {len(names)} names but {len(position)} positions")
    index = {n: i for i, n in enumerate(names)}
    missing = [n for n in order if n not in index]
    if missing:
        raise DimensionError(f"{what}: joint(s) {missing} missing (message has {names})")
    return position[[index[n] for n in order]]


def _action_vector(msg, typename: str, embodiment: Embodiment, what: str) -> np.ndarray:
    if typename == HYBRID_ACTION:
        if msg.normalized:
            raise MessageTypeError(f"{what}: action is normalized; statistics must be computed from physical actions")
        names = list(msg.names)
        values = np.asarray(msg.values, dtype=np.float64)
        if len(names) != len(values):
            raise DimensionError(f"{what}: {len(names)} names but {len(values)} values")
        index = {n: i for i, n in enumerate(names)}
        missing = [n for n in embodiment.names if n not in index]
        if missing:
            raise DimensionError(f"{what}: action dimension(s) {missing} missing (message has {names})")
        return values[[index[n] for n in embodiment.names]]
    values = np.asarray(msg.data, dtype=np.float64)
    if values.shape != (embodiment.dim,):
        raise DimensionError(f"{what}: {typename} with {values.size} values; expected {embodiment.dim} ({', '.join(embodiment.names)})")
    return values


def _check_row(row: np.ndarray, names: Sequence[str], what: str) -> None:
    if not np.all(np.isfinite(row)):
        bad = [names[i] for i in np.flatnonzero(~np.isfinite(row))]
        raise NonFiniteError(f"{what}: non-finite value in {bad}")


def extract_samples(
    path: str | Path,
    embodiment: Embodiment,
    *,
    action_topic: str | None = None,
    state_topic: str | None = None,
    at_actions: bool = False,
    choice: TopicChoice | None = None,
) -> BagSamples:
    """Actions and states of one bag, in the embodiment's layout (see the module docstring for the rules)."""
    choice = choice or choose_topics(path, embodiment, action_topic, state_topic)
    chunks = list(iter_sample_chunks(path, embodiment, choice, at_actions=at_actions))
    episode_times = np.concatenate([c.episode_starts for c in chunks])
    action_times = np.concatenate([c.action_times for c in chunks])
    skipped: dict[str, int] = {}
    for c in chunks:
        for key, n in c.skipped.items():
            skipped[key] = skipped.get(key, 0) + n
    return BagSamples(
        str(path), np.concatenate([c.actions for c in chunks]), action_times,
        np.concatenate([c.states for c in chunks]), np.concatenate([c.state_times for c in chunks]), choice, skipped,
        np.unique(np.searchsorted(action_times, np.sort(episode_times), side="left")),
    )


def iter_sample_chunks(
    path: str | Path,
    embodiment: Embodiment,
    choice: TopicChoice,
    *,
    at_actions: bool = False,
    chunk_actions: int = 65536,
) -> Iterator[BagSamples]:
    """The samples of one bag in chunks of about `chunk_actions` actions, so memory stays bounded.

    In a chunk, `episode_starts` holds the log times [ns] of the episode markers read with it. The last chunk
    is always yielded, even when empty, so every bag produces at least one.
    """
    arms = embodiment.arms
    arm_of = {}
    for topic in (*choice.state_topics, *(choice.action_topics if choice.derived else ())):
        for arm in arms:
            if _strip(topic).startswith(f"{arm}/") or f"/{arm}/" in _strip(topic):
                arm_of[topic] = arm
    per_arm_state = len(choice.state_topics) > 1
    actions: list[np.ndarray] = []
    action_times: list[int] = []
    states: list[np.ndarray] = []
    state_times: list[int] = []
    episode_times: list[int] = []
    skipped: dict[str, int] = {}
    latest_arm_state: dict[str, np.ndarray] = {}
    latest_command: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # arm -> (command, state at that command)
    latest_state_row: np.ndarray | None = None
    width = len(embodiment.arm_joint_names)
    command_arms = [arm_of[t] for t in choice.action_topics] if choice.derived else []
    pacing = embodiment.single_arm_active if embodiment.single_arm_active in command_arms else (command_arms[0] if command_arms else None)
    gripper = embodiment.gripper_mask[:width]

    topics = choice.all_topics() + [EPISODE_TOPIC]
    for index, raw in enumerate(read_messages(path, topics=topics)):
        what = f"{path}: {raw.topic} message at t={raw.log_time_ns} ns"
        if raw.topic in (EPISODE_TOPIC, "/" + EPISODE_TOPIC):
            episode_times.append(raw.log_time_ns)
            continue
        msg = decode(raw)
        if raw.topic in choice.state_topics:
            if per_arm_state:
                arm = arm_of[raw.topic]
                latest_arm_state[arm] = _joint_vector(msg, embodiment.arm_joint_names, what)
                _check_row(latest_arm_state[arm], embodiment.arm_joint_names, what)
                if arm != embodiment.single_arm_active:
                    continue  # one combined sample per message of the pacing arm, not one per arm
                if len(latest_arm_state) < len(arms):
                    skipped["states before every arm reported"] = skipped.get("states before every arm reported", 0) + 1
                    continue
                row = np.concatenate([latest_arm_state[a] for a in arms])
            else:
                row = _joint_vector(msg, embodiment.names, what)
                _check_row(row, embodiment.names, what)
            latest_state_row = row
            if not at_actions:
                states.append(row)
                state_times.append(raw.log_time_ns)
        if raw.topic in choice.action_topics:
            if choice.derived:
                arm = arm_of[raw.topic]
                command = _joint_vector(msg, embodiment.arm_joint_names, what)
                _check_row(command, embodiment.arm_joint_names, what)
                if arm not in latest_arm_state:
                    skipped[f"{arm} commands before its first state"] = skipped.get(f"{arm} commands before its first state", 0) + 1
                    continue
                latest_command[arm] = (command, latest_arm_state[arm])
                if arm != pacing:
                    continue
                parts = []
                for a in arms:
                    if a in latest_command:
                        cmd, measured = latest_command[a]
                        parts.append(np.where(gripper, cmd, cmd - measured))
                    else:
                        parts.append(np.zeros(width))
                row = np.concatenate(parts)
            else:
                row = _action_vector(msg, raw.typename, embodiment, what)
                _check_row(row, embodiment.names, what)
            if at_actions:
                if latest_state_row is None:
                    skipped["actions before the first state"] = skipped.get("actions before the first state", 0) + 1
                    continue
                states.append(latest_state_row)
                state_times.append(raw.log_time_ns)
            actions.append(row)
            action_times.append(raw.log_time_ns)
            if len(actions) >= chunk_actions:
                yield _chunk(path, embodiment, choice, actions, action_times, states, state_times, episode_times, skipped)
                actions, action_times, states, state_times, episode_times, skipped = [], [], [], [], [], {}
    yield _chunk(path, embodiment, choice, actions, action_times, states, state_times, episode_times, skipped)


def _chunk(path, embodiment, choice, actions, action_times, states, state_times, episode_times, skipped) -> BagSamples:
    dim = embodiment.dim
    return BagSamples(
        str(path), np.array(actions, dtype=np.float64).reshape(-1, dim), np.array(action_times, dtype=np.int64),
        np.array(states, dtype=np.float64).reshape(-1, dim), np.array(state_times, dtype=np.int64),
        choice, dict(skipped), np.array(episode_times, dtype=np.int64),
    )


def split_episodes(samples: BagSamples) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(actions, states) per episode: split at `fan/episode` markers, or the whole bag as one episode.

    Each episode's states are those logged from its first action up to the next episode's first action.
    """
    bounds = [int(s) for s in samples.episode_starts if 0 < s < len(samples.actions)]
    edges = [0, *bounds, len(samples.actions)]
    for lo, hi in zip(edges[:-1], edges[1:]):
        if hi <= lo:
            continue
        t0 = samples.action_times[lo]
        t1 = samples.action_times[hi] if hi < len(samples.actions) else np.iinfo(np.int64).max
        in_episode = (samples.state_times >= t0) & (samples.state_times < t1)
        if lo == 0:
            in_episode |= samples.state_times < t0
        yield samples.actions[lo:hi], samples.states[in_episode]
