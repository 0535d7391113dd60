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

from ..core.embodiment import Embodiment, by_name
from ..core.errors import DimensionError, NonFiniteError
from ..core.interfaces import BAG_METADATA_NAME, EPISODE_TOPIC, joint_command_topic, joint_states_topic
from .errors import BagError, MessageTypeError, TopicError
from .chunks import ChunkMessages, ChunkPlan, chunk_plan, iter_chunks
from .fastdecode import BatchDecoder, DecodedGroup
from .reader import RawMessage, bag_info, read_messages
from .typestore import DECODE_ERRORS, fan_typestore, register_schema

__all__ = [
    "ACTION_TYPES",
    "STATE_TYPE",
    "BagSamples",
    "TopicChoice",
    "choose_topics",
    "extract_samples",
    "iter_sample_chunks",
    "split_episodes",
    "episode_slices",
]

HYBRID_ACTION = "fan_ros_msgs/msg/HybridAction"
MULTI_ARRAYS = ("std_msgs/msg/Float32MultiArray", "std_msgs/msg/Float64MultiArray")
ACTION_TYPES = (HYBRID_ACTION, *MULTI_ARRAYS)
STATE_TYPE = "sensor_msgs/msg/JointState"
#: Topics a bag of the real driver carries, per arm (their leaf names, core.interfaces).
DRIVER_COMMAND = joint_command_topic.leaf
DRIVER_STATE = joint_states_topic.leaf


@dataclass(frozen=True)
class TopicChoice:
    """Which topics of a bag give actions and states, and how."""

    action_topics: tuple[str, ...]  # one topic, or the per-arm command topics when derived
    state_topics: tuple[str, ...]  # one 14-name JointState topic, or the per-arm state topics
    derived: bool  # actions derived from per-arm driver commands
    #: the per-arm JointStates' names of the embodiment's arm joints, in its order: as the robot's driver names
    #: them (bag metadata `driver_joint_names`, written by the nodes from their driver profile), else its own
    arm_joint_names: tuple[str, ...] | None = None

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
    return TopicChoice(actions, states, derived, _driver_joint_names(path, info.metadata, embodiment))


def _driver_joint_names(path, metadata, embodiment: Embodiment) -> tuple[str, ...] | None:
    """The driver's names of the arm joints a bag's metadata states (`driver_joint_names`), checked, or None."""
    names = metadata.get(BAG_METADATA_NAME, {}).get("driver_joint_names") if isinstance(metadata, dict) else None
    if names is None:
        return None
    width = len(embodiment.arm_joint_names)
    if (not isinstance(names, list) or len(names) != width or not all(isinstance(n, str) and n for n in names)
            or len(set(names)) != width):
        raise BagError(f"{path}: metadata driver_joint_names {names!r} must be {width} distinct names, one per arm joint "
                       f"({', '.join(embodiment.arm_joint_names)})")
    return tuple(names)


def _check_finite(rows: np.ndarray, times: np.ndarray, names: Sequence[str], what: str) -> None:
    bad = ~np.isfinite(rows)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise NonFiniteError(f"{what} at t={int(times[r])} ns: non-finite value in '{names[c]}'")


@dataclass
class _Series:
    """Rows of one topic in a batch, in log-time order, with the last row of earlier batches carried."""

    times: np.ndarray
    rows: np.ndarray
    carry_time: int | None = None
    carry_row: np.ndarray | None = None

    def latest_at(self, when: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each time: the latest row at or before it (same timestamp counts), and whether there was one."""
        times, rows = self.times, self.rows
        if self.carry_row is not None:
            times = np.concatenate([[self.carry_time], times])
            rows = np.vstack([self.carry_row[None, :], rows])
        index = np.searchsorted(times, when, side="right") - 1
        found = index >= 0
        out = np.zeros((len(when), rows.shape[1]))
        out[found] = rows[index[found]]
        return out, found


def extract_samples(
    path: str | Path,
    embodiment: Embodiment,
    *,
    action_topic: str | None = None,
    state_topic: str | None = None,
    at_actions: bool = False,
    choice: TopicChoice | None = None,
    chunked: bool = True,
) -> BagSamples:
    """Actions and states of one bag, in the embodiment's layout (see the module docstring for the rules)."""
    choice = choice or choose_topics(path, embodiment, action_topic, state_topic)
    chunks = list(iter_sample_chunks(path, embodiment, choice, at_actions=at_actions, chunked=chunked))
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
    chunk_messages: int = 200_000,
    need_order: bool = True,
    chunked: bool = True,
) -> Iterator[BagSamples]:
    """The samples of one bag in chunks of about `chunk_messages` messages, so memory stays bounded.

    Messages come in log-time order; each chunk is decoded per topic in one batch (`fastdecode`), and the
    pairing rules run vectorised with the last row of each series carried into the next chunk. In a chunk,
    `episode_starts` holds the log times [ns] of the episode markers read with it. The last chunk is always
    yielded, even when empty, so every bag produces at least one.

    With `need_order=False` (statistics only care about the set of samples), a bag whose samples do not
    depend on order (one action topic, one 14-joint state topic, every state message a sample) is read in file
    order, which the mcap library does faster; the samples are the same, their order may differ.

    A bare .mcap file is read a whole MCAP chunk at a time (`chunks.py`, with `chunked`): the same messages in
    the same order as the mcap library yields them, cut into the same batches, so the samples are identical
    to the per-message path's, bit for bit; any other bag takes the per-message path.
    """
    extractor = _Extractor(str(path), embodiment, choice, at_actions)
    order_free = not at_actions and not choice.derived and len(choice.state_topics) == 1
    ordered = need_order or not order_free
    topics = choice.all_topics() + [EPISODE_TOPIC, "/" + EPISODE_TOPIC]
    plan = chunk_plan(path, topics, ordered=ordered) if chunked else None
    if plan is not None:
        for series, episode_times in extractor.chunk_batches(plan, chunk_messages):
            yield extractor.pair(series, episode_times)
        return
    batch: list[RawMessage] = []
    for raw in read_messages(path, topics=topics, ordered=ordered):
        batch.append(raw)
        if len(batch) >= chunk_messages:
            yield extractor.process(batch)
            batch = []
    yield extractor.process(batch)


@dataclass
class _Table:
    """Messages read at chunk speed, not yet cut into batches: per message its log time, chunk offset, record
    position and topic (an index into the sorted topic list); `rows[topic]` holds the decoded rows of that
    topic's messages, in the order the messages have in the table."""

    time: np.ndarray
    chunk: np.ndarray
    position: np.ndarray
    topic: np.ndarray
    rows: dict[int, np.ndarray]

    def __len__(self) -> int:
        return len(self.time)

    @staticmethod
    def join(tables: list["_Table"]) -> "_Table":
        if len(tables) == 1:
            return tables[0]
        cat = np.concatenate
        return _Table(cat([t.time for t in tables]), cat([t.chunk for t in tables]), cat([t.position for t in tables]),
                      cat([t.topic for t in tables]), {k: cat([t.rows[k] for t in tables]) for k in tables[0].rows})

    def take(self, index: np.ndarray) -> "_Table":
        """The messages `index`, in that order."""
        topic = self.topic[index]
        rows = {}
        for t, block in self.rows.items():
            rank = np.cumsum(self.topic == t) - 1  # the row of each message of topic t
            rows[t] = block[rank[index[topic == t]]]
        return _Table(self.time[index], self.chunk[index], self.position[index], topic, rows)

    def split(self, at: int) -> tuple["_Table", "_Table"]:
        """The first `at` messages and the rest, as views."""
        head, tail = {}, {}
        for t, block in self.rows.items():
            n = int(np.count_nonzero(self.topic[:at] == t))
            head[t], tail[t] = block[:n], block[n:]
        return (_Table(self.time[:at], self.chunk[:at], self.position[:at], self.topic[:at], head),
                _Table(self.time[at:], self.chunk[at:], self.position[at:], self.topic[at:], tail))


class _Extractor:
    """Turns time-ordered batches of raw messages into samples, carrying state between batches."""

    def __init__(self, source: str, embodiment: Embodiment, choice: TopicChoice, at_actions: bool) -> None:
        self.source = source
        self.embodiment = embodiment
        self.choice = choice
        self.at_actions = at_actions
        self.store = fan_typestore()
        self.decoders: dict[tuple[str, str], BatchDecoder] = {}
        self._schema_text: dict[int, tuple[str, str]] = {}
        self.arm_of: dict[str, str] = {}
        for topic in (*choice.state_topics, *(choice.action_topics if choice.derived else ())):
            for arm in embodiment.arms:
                if _strip(topic).startswith(f"{arm}/") or f"/{arm}/" in _strip(topic):
                    self.arm_of[topic] = arm
        self.per_arm_state = len(choice.state_topics) > 1
        self.width = len(embodiment.arm_joint_names)
        self.arm_gripper = embodiment.gripper_mask[: self.width]
        command_arms = [self.arm_of[t] for t in choice.action_topics] if choice.derived else []
        active = embodiment.single_arm_active
        self.pacing_command_arm = active if active in command_arms else (command_arms[0] if command_arms else None)
        # carried between batches: latest per-arm state, latest combined state, latest per-arm derived action
        self.arm_states: dict[str, _Series] = {}
        self.combined = _Series(np.zeros(0, np.int64), np.zeros((0, embodiment.dim)))
        self.arm_actions: dict[str, _Series] = {}

    # -- decoding -----------------------------------------------------------------------------------------
    def roles(self) -> dict[str, tuple[Sequence[str], str]]:
        """Each topic whose messages become rows: the dimension names of its rows and whether they are states
        or actions, states first (the order in which a batch's topics are decoded)."""
        e, choice = self.embodiment, self.choice
        arm_names = choice.arm_joint_names or e.arm_joint_names  # rows come out in the embodiment's order either way
        roles: dict[str, tuple[Sequence[str], str]] = {}
        for topic in choice.state_topics:
            roles[topic] = (arm_names if self.per_arm_state else e.names, "state")
        for topic in choice.action_topics:
            roles.setdefault(topic, (arm_names if choice.derived else e.names, "action"))
        return roles

    def _decoder(self, topic: str, typename: str, schema: str, kind: str) -> tuple[BatchDecoder, str]:
        if typename not in self.store.fielddefs:
            register_schema(self.store, typename, schema, self.source)
        field = "position" if typename == STATE_TYPE else ("values" if typename == HYBRID_ACTION else "data")
        if kind == "state" and typename != STATE_TYPE or kind == "action" and typename not in (STATE_TYPE, *ACTION_TYPES):
            raise MessageTypeError(f"{self.source}: {topic}: {typename} messages cannot be used as {kind}s")
        key = (topic, typename)
        if key not in self.decoders:
            self.decoders[key] = BatchDecoder(self.store, typename, (field,))
        return self.decoders[key], field

    def _fill(self, rows: np.ndarray | None, members: np.ndarray, groups: list[DecodedGroup], typename: str,
              field: str, times: np.ndarray, order: Sequence[str], what: str) -> np.ndarray:
        """Write the decoded groups of messages `members` (indices into `rows`) as rows in `order`, by name, and
        return `rows`. With `rows` None (members are all the rows), one group covering them all in order is
        returned as it is, without a copy; otherwise a zero array of len(members) rows is filled."""
        if rows is None:
            if len(groups) == 1 and len(groups[0].indices) == len(members) and \
                    np.array_equal(groups[0].indices, members):
                return self._mapped(groups[0], typename, field, times[0], order, what)
            rows = np.zeros((len(members), len(order)))
        for group in groups:
            idx = members[group.indices]
            rows[idx] = self._mapped(group, typename, field, times[idx[0]], order, what)
        return rows

    def _mapped(self, group: DecodedGroup, typename: str, field: str, first_time: int, order: Sequence[str],
                what: str) -> np.ndarray:
        """A group's values as rows in `order`, mapped by name."""
        values = group.arrays[field]
        at = f"{what} message at t={int(first_time)} ns"
        if typename in (STATE_TYPE, HYBRID_ACTION):
            if typename == HYBRID_ACTION and group.msg.normalized:
                raise MessageTypeError(f"{at}: action is normalized; statistics must be computed from physical actions")
            names = group.msg.name if typename == STATE_TYPE else group.msg.names
            # names already in order (what fan_ros writes): by_name's reordering would be the identity
            if len(names) == len(order) == values.shape[1] and list(names) == list(order):
                return values
            return by_name(names, values, order, at)
        if values.shape[1] != len(order):
            raise DimensionError(f"{at}: {typename} with {values.shape[1]} values; expected {len(order)} ({', '.join(order)})")
        return values

    def _topic_rows(self, topic: str, messages: list[RawMessage], order: Sequence[str], kind: str) -> _Series:
        """Decode one topic's messages of the batch into rows in `order` (by name), in log-time order."""
        times = np.fromiter((m.log_time_ns for m in messages), dtype=np.int64, count=len(messages))
        rows = np.zeros((len(messages), len(order)))
        what = f"{self.source}: {topic}"
        typenames = {m.typename for m in messages}
        by_type: dict[str, list[int]] = {}
        if len(typenames) == 1:
            by_type[typenames.pop()] = list(range(len(messages)))
        else:
            for i, m in enumerate(messages):
                by_type.setdefault(m.typename, []).append(i)
        for typename, members in by_type.items():
            decoder, field = self._decoder(topic, typename, messages[members[0]].schema, kind)
            try:
                datas = [m.data for m in messages] if len(members) == len(messages) else [messages[i].data for i in members]
                groups = decoder.decode(datas)
            except DECODE_ERRORS as exc:
                raise MessageTypeError(f"{what}: cannot decode {typename} messages ({exc})") from exc
            self._fill(rows, np.asarray(members), groups, typename, field, times, order, what)
        _check_finite(rows, times, order, what)
        return _Series(times, rows)

    # -- chunk speed --------------------------------------------------------------------------------------
    def _chunk_table(self, plan: ChunkPlan, chunk: ChunkMessages, lut: np.ndarray, topic_list: list[str],
                     roles: dict[str, tuple[Sequence[str], str]]) -> _Table:
        """Decode one chunk's messages: every role topic's rows in record order."""
        topic = lut[chunk.channel]
        rows: dict[int, np.ndarray] = {}
        for t, name in enumerate(topic_list):
            if name not in roles:
                continue
            order, kind = roles[name]
            mine = np.flatnonzero(topic == t) if len(topic_list) > 1 else np.arange(len(topic))
            if not len(mine):
                rows[t] = np.zeros((0, len(order)))
                continue
            what = f"{self.source}: {name}"
            times = chunk.log_time[mine]
            channels = chunk.channel[mine]
            ids = channels[:1] if np.all(channels == channels[0]) else np.unique(channels)
            block = None if len(ids) == 1 else np.zeros((len(mine), len(order)))
            for cid in ids:
                members = np.arange(len(mine)) if len(ids) == 1 else np.flatnonzero(channels == cid)
                typename, text = self._channel_types(plan, int(cid))
                decoder, field = self._decoder(name, typename, text, kind)
                sel = mine[members]
                try:
                    groups = decoder.decode_buffer(chunk.buffer, chunk.data_start[sel], chunk.data_length[sel])
                except DECODE_ERRORS as exc:
                    raise MessageTypeError(f"{what}: cannot decode {typename} messages ({exc})") from exc
                block = self._fill(block, members, groups, typename, field, times, order, what)
            rows[t] = block
        return _Table(chunk.log_time, np.full(len(topic), chunk.chunk_offset, dtype=np.int64), chunk.position, topic, rows)

    def _channel_types(self, plan: ChunkPlan, cid: int) -> tuple[str, str]:
        """(type name, schema text) of a channel, decoded once."""
        if cid not in self._schema_text:
            schema = plan.schemas[plan.channels[cid].schema_id]
            self._schema_text[cid] = (schema.name, schema.data.decode())
        return self._schema_text[cid]

    def chunk_batches(self, plan: ChunkPlan, chunk_messages: int) -> Iterator[tuple[dict[str, _Series], np.ndarray]]:
        """(rows per role topic, episode marker times) per batch of `chunk_messages` messages: the messages and
        batches of the per-message path (mcap's order, file or log time), read a chunk at a time."""
        roles = self.roles()
        topic_list = sorted({ch.topic for ch in plan.channels.values()})
        index_of = {name: i for i, name in enumerate(topic_list)}
        lut = np.zeros(max(plan.channels, default=0) + 1, dtype=np.int64)
        for cid, ch in plan.channels.items():
            lut[cid] = index_of[ch.topic]
        episode_ids = [index_of[t] for t in (EPISODE_TOPIC, "/" + EPISODE_TOPIC) if t in index_of]
        pool: list[_Table] = []  # log-time reading: messages read but not yet due
        ready: list[_Table] = []
        count = 0

        def batch(table: _Table) -> tuple[dict[str, _Series], np.ndarray]:
            series = {}
            for name, (order, _) in roles.items():
                t = index_of.get(name)
                if t is None:
                    series[name] = _Series(np.zeros(0, np.int64), np.zeros((0, len(order))))
                    continue
                times, rows = table.time[table.topic == t], table.rows[t]
                _check_finite(rows, times, order, f"{self.source}: {name}")
                series[name] = _Series(times, rows)
            marker = np.zeros(len(table), dtype=bool)
            for t in episode_ids:
                marker |= table.topic == t
            episodes = table.time[marker]
            return series, episodes

        for chunk in iter_chunks(plan):
            table = self._chunk_table(plan, chunk, lut, topic_list, roles)
            if plan.ordered:
                pool.append(table)
                table = _Table.join(pool)
                if chunk.release_key is None:
                    due = np.ones(len(table), dtype=bool)
                else:
                    start, offset = chunk.release_key
                    due = (table.time < start) | ((table.time == start) & (table.chunk < offset))
                index = np.flatnonzero(due)
                index = index[np.lexsort((table.position[index], table.chunk[index], table.time[index]))]
                pool = [table.take(np.flatnonzero(~due))] if not due.all() else []
                table = table.take(index)
            if len(table):
                ready.append(table)
                count += len(table)
            while count >= chunk_messages:
                head, rest = _Table.join(ready).split(chunk_messages)
                yield batch(head)
                ready, count = ([rest] if len(rest) else []), len(rest)
        yield batch(_Table.join(ready) if ready else _Table.join([self._empty_table(topic_list, roles)]))

    @staticmethod
    def _empty_table(topic_list: list[str], roles: dict[str, tuple[Sequence[str], str]]) -> _Table:
        empty = np.zeros(0, dtype=np.int64)
        rows = {t: np.zeros((0, len(roles[name][0]))) for t, name in enumerate(topic_list) if name in roles}
        return _Table(empty, empty, empty, empty, rows)

    # -- pairing ------------------------------------------------------------------------------------------
    def process(self, batch: list[RawMessage]) -> BagSamples:
        by_topic: dict[str, list[RawMessage]] = {}
        for m in batch:
            by_topic.setdefault(m.topic, []).append(m)
        episode_times = np.array(
            [m.log_time_ns for t in (EPISODE_TOPIC, "/" + EPISODE_TOPIC) for m in by_topic.get(t, [])], dtype=np.int64
        )
        series = {topic: self._topic_rows(topic, by_topic.get(topic, []), order, kind)
                  for topic, (order, kind) in self.roles().items()}
        return self.pair(series, episode_times)

    def pair(self, series_of: dict[str, _Series], episode_times: np.ndarray) -> BagSamples:
        """A batch's samples from its topics' rows (`roles`) by the pairing rules of the module docstring."""
        e, choice = self.embodiment, self.choice
        skipped: dict[str, int] = {}

        # states: one 14-name topic, or per-arm topics combined at each message of the pacing arm
        if self.per_arm_state:
            for topic in choice.state_topics:
                series = series_of[topic]
                arm = self.arm_of[topic]
                prior = self.arm_states.get(arm)
                if prior is not None:
                    series.carry_time, series.carry_row = self._last(prior)
                self.arm_states[arm] = series
            pacing = self.arm_states[e.single_arm_active]
            parts, found_all = [], np.ones(len(pacing.times), dtype=bool)
            for arm in e.arms:
                rows, found = self.arm_states[arm].latest_at(pacing.times)
                parts.append(rows)
                found_all &= found
            if (~found_all).any():
                skipped["states before every arm reported"] = int((~found_all).sum())
            states = _Series(pacing.times[found_all], np.hstack(parts)[found_all])
        else:
            topic = choice.state_topics[0]
            states = series_of[topic]

        # actions: a direct topic, or derived from per-arm commands (see the module docstring)
        if choice.derived:
            for topic in choice.action_topics:
                arm = self.arm_of[topic]
                commands = series_of[topic]
                measured, found = self.arm_states[arm].latest_at(commands.times)
                if (~found).any():
                    skipped[f"{arm} commands before its first state"] = int((~found).sum())
                delta = np.where(self.arm_gripper, commands.rows, commands.rows - measured)
                series = _Series(commands.times[found], delta[found])
                prior = self.arm_actions.get(arm)
                if prior is not None:
                    series.carry_time, series.carry_row = self._last(prior)
                self.arm_actions[arm] = series
            action_times = self.arm_actions[self.pacing_command_arm].times
            parts = []
            for arm in e.arms:
                if arm in self.arm_actions:
                    rows, found = self.arm_actions[arm].latest_at(action_times)
                    parts.append(np.where(found[:, None], rows, 0.0))
                else:
                    parts.append(np.zeros((len(action_times), self.width)))
            actions = _Series(action_times, np.hstack(parts) if parts else np.zeros((0, e.dim)))
        else:
            topic = choice.action_topics[0]
            actions = series_of[topic]

        # states sampled at the actions, if asked: the latest combined state at or before each action
        states.carry_time, states.carry_row = self._last(self.combined)
        self.combined = states
        if self.at_actions:
            rows, found = states.latest_at(actions.times)
            if (~found).any():
                skipped["actions before the first state"] = int((~found).sum())
            actions = _Series(actions.times[found], actions.rows[found])
            states = _Series(actions.times, rows[found])
        return BagSamples(self.source, actions.rows, actions.times, states.rows, states.times, choice, skipped, episode_times)

    @staticmethod
    def _last(series: _Series) -> tuple[int | None, np.ndarray | None]:
        if len(series.times):
            return int(series.times[-1]), series.rows[-1].copy()
        return series.carry_time, series.carry_row


def episode_slices(samples: BagSamples) -> list[tuple[int, int]]:
    """(first, end) action indices of each episode: split at `fan/episode` markers, or the whole bag."""
    bounds = [int(s) for s in samples.episode_starts if 0 < s < len(samples.actions)]
    edges = [0, *bounds, len(samples.actions)]
    return [(lo, hi) for lo, hi in zip(edges[:-1], edges[1:]) if hi > lo]


def split_episodes(samples: BagSamples) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """(actions, states) per episode: split at `fan/episode` markers, or the whole bag as one episode.

    Each episode's states are those logged from its first action up to the next episode's first action.
    """
    for lo, hi in episode_slices(samples):
        t0 = samples.action_times[lo]
        t1 = samples.action_times[hi] if hi < len(samples.actions) else np.iinfo(np.int64).max
        in_episode = (samples.state_times >= t0) & (samples.state_times < t1)
        if lo == 0:
            in_episode |= samples.state_times < t0
        yield samples.actions[lo:hi], samples.states[in_episode]
