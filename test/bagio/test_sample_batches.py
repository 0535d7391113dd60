"""Samples of whole bags against a reference written out as plain loops over the messages (the pairing rules of
fan_ros/bagio/samples.py's docstring), for both reading paths and for batch sizes that cut the bag anywhere:
what a batch carries into the next (each arm's latest state, its latest derived action, the latest combined
state), the skip counts by reason, episode markers under either spelling of their topic, and topics whose
messages come on several channels of different types."""

from __future__ import annotations

import re

import numpy as np
import pytest

from mcap.reader import make_reader

from fan_ros.bagio.errors import MessageTypeError
from fan_ros.bagio.samples import TopicChoice, choose_topics, extract_samples, iter_sample_chunks
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter
from test_derived_actions import MS, T0, _js
from test_topic_choice import message

STATE = "{}/joint_states_single"
COMMAND = "{}/joint_ctrl_single"
BATCH_SIZES = (1, 3, 17, 10**6)


def driver_events(seed: int, n: int = 240):
    """(ms, topic, 7 values) with distinct times, in time order. The right arm's first command comes before its
    first state and the left arm's before its own, and right states come before the first left state, so every
    skip rule fires; episode markers come under both spellings of the topic."""
    rng = np.random.default_rng(seed)
    events = [(0, COMMAND.format("right"), rng.normal(size=7)), (1, STATE.format("right"), rng.normal(size=7)),
              (2, COMMAND.format("left"), rng.normal(size=7)), (3, STATE.format("right"), rng.normal(size=7)),
              (4, "/fan/episode", None), (5, COMMAND.format("right"), rng.normal(size=7))]
    topics = [STATE.format("left"), STATE.format("right"), COMMAND.format("left"), COMMAND.format("right"),
              "fan/episode", "/fan/episode"]
    for ms in range(6, 6 + n):
        k = rng.choice(len(topics), p=[0.25, 0.3, 0.15, 0.25, 0.025, 0.025])
        events.append((ms, topics[k], None if "episode" in topics[k] else rng.normal(size=7)))
    return events


def write_driver_bag(path, events, chunk_size=512):
    T = fan_typestore().types
    with BagWriter(path, flush_interval_s=3600.0, fsync=False, chunk_size=chunk_size) as w:
        for k, (ms, topic, values) in enumerate(events):
            if values is None:
                w.write(topic, T["std_msgs/msg/UInt32"](data=k), T0 + ms * MS)
            else:
                w.write(topic, _js(values, [6, 3, 0, 5, 1, 4, 2] if k % 3 else None), T0 + ms * MS)
    return path


def latest(history, t):
    """The last (time, row) of `history` (time-ordered) at or before t, or None."""
    found = None
    for when, row in history:
        if when > t:
            break
        found = row
    return found


def reference(events, embodiment, at_actions):
    """The pairing rules, message by message (times are distinct, so "at or before" needs no tie rule)."""
    grip = embodiment.gripper_mask[:7]
    states = {arm: [(T0 + ms * MS, np.asarray(v)) for ms, topic, v in events if topic == STATE.format(arm)]
              for arm in embodiment.arms}
    skipped = {}

    def skip(reason):
        skipped[reason] = skipped.get(reason, 0) + 1

    state_rows, state_times = [], []
    for t, _row in states["right"]:  # the single-arm active arm paces the combined state
        parts = {arm: latest(states[arm], t) for arm in embodiment.arms}
        if any(p is None for p in parts.values()):
            skip("states before every arm reported")
            continue
        state_rows.append(np.concatenate([parts[arm] for arm in embodiment.arms]))
        state_times.append(t)

    derived = {}
    for arm in embodiment.arms:
        derived[arm] = []
        for ms, topic, command in events:
            if topic != COMMAND.format(arm):
                continue
            t = T0 + ms * MS
            measured = latest(states[arm], t)
            if measured is None:
                skip(f"{arm} commands before its first state")
                continue
            derived[arm].append((t, np.where(grip, command, command - measured)))
    action_rows, action_times = [], []
    for t, _ in derived["right"]:
        action_rows.append(np.concatenate([
            row if (row := latest(derived[arm], t)) is not None else np.zeros(7) for arm in embodiment.arms]))
        action_times.append(t)
    if at_actions:
        paired = [(t, a, latest(list(zip(state_times, state_rows)), t)) for t, a in zip(action_times, action_rows)]
        for _ in (p for p in paired if p[2] is None):
            skip("actions before the first state")
        paired = [p for p in paired if p[2] is not None]
        action_times, action_rows = [p[0] for p in paired], [p[1] for p in paired]
        state_times, state_rows = list(action_times), [p[2] for p in paired]
    markers = sorted(T0 + ms * MS for ms, topic, _ in events if "episode" in topic)
    return (np.array(action_rows).reshape(-1, 14), np.array(action_times, dtype=np.int64),
            np.array(state_rows).reshape(-1, 14), np.array(state_times, dtype=np.int64), skipped, markers)


@pytest.mark.parametrize("at_actions", [False, True])
def test_driver_bags_match_the_reference_whatever_the_batch_size(tmp_path, embodiment, at_actions):
    events = driver_events(seed=5)
    bag = write_driver_bag(tmp_path / "driver.mcap", events)
    choice = choose_topics(bag, embodiment)
    assert choice.derived and len(choice.state_topics) == 2
    actions, action_times, states, state_times, skipped, markers = reference(events, embodiment, at_actions)
    assert set(skipped) >= {"states before every arm reported", "right commands before its first state",
                            "left commands before its first state"}
    assert len(actions) > 30 and np.any(actions[:, :6] != 0)  # both arms commanded, so both carry actions
    for chunked in (True, False):
        for size in BATCH_SIZES:
            batches = list(iter_sample_chunks(bag, embodiment, choice, at_actions=at_actions, chunk_messages=size,
                                              chunked=chunked))
            where = f"chunked={chunked}, chunk_messages={size}"
            assert all(b.source == str(bag) and b.choice == choice for b in batches), where
            if size < 10**6:
                assert len(batches) == len(events) // size + 1, where  # full batches, then the rest (maybe empty)
            got = {f: np.concatenate([getattr(b, f) for b in batches])
                   for f in ("actions", "action_times", "states", "state_times", "episode_starts")}
            np.testing.assert_allclose(got["actions"], actions, rtol=0, atol=1e-12, err_msg=where)
            assert np.array_equal(got["action_times"], action_times), where
            np.testing.assert_allclose(got["states"], states, rtol=0, atol=0, err_msg=where)
            assert np.array_equal(got["state_times"], state_times), where
            assert sorted(got["episode_starts"].tolist()) == markers, where
            total = {}
            for b in batches:
                for reason, count in b.skipped.items():
                    total[reason] = total.get(reason, 0) + count
            assert total == skipped, where
    whole = extract_samples(bag, embodiment, at_actions=at_actions)
    assert whole.skipped == skipped and whole.source == str(bag) and whole.choice == choice
    assert whole.episode_starts.tolist() == sorted(set(np.searchsorted(action_times, markers).tolist()))


def test_a_topic_on_channels_of_two_action_types_is_read_by_type(tmp_path, embodiment):
    """Float32 and Float64 arrays and HybridActions (names reversed) on one action topic: each message is
    decoded by its own channel's type, in log-time order, on both paths."""
    rng = np.random.default_rng(2)
    names = list(embodiment.names)
    want, kinds = [], ["array32", "array", "hybrid"]
    with BagWriter(tmp_path / "mixed.mcap", flush_interval_s=3600.0, fsync=False, chunk_size=700) as w:
        for i in range(90):
            t = T0 + i * MS
            w.write("joint_states", message("state", names, rng.normal(size=14)), t)
            values = rng.normal(size=14)
            kind = kinds[int(rng.integers(0, 3))] if i > 2 else kinds[i]
            if kind == "hybrid":
                msg = message(kind, names[::-1], values[::-1])
            else:
                values = values.astype(np.float32 if kind == "array32" else np.float64).astype(np.float64)
                msg = message(kind, values=values)
            w.write("teleop/action", msg, t + 1)
            want.append(values)
    bag = tmp_path / "mixed.mcap"
    for chunked in (True, False):
        for size in (5, 10**6):
            batches = list(iter_sample_chunks(bag, embodiment, choose_topics(bag, embodiment, action_topic="teleop/action"),
                                              chunk_messages=size, chunked=chunked))
            got = np.concatenate([b.actions for b in batches])
            assert np.array_equal(got, np.array(want)), f"chunked={chunked}, chunk_messages={size}"


def test_a_second_channel_of_another_type_on_the_state_topic_is_refused(tmp_path, embodiment):
    names = list(embodiment.names)
    with BagWriter(tmp_path / "two_types.mcap", flush_interval_s=3600.0, fsync=False) as w:
        for i in range(6):
            w.write("teleop/action", message("array", values=np.zeros(14)), T0 + i * MS)
            w.write("joint_states", message("state", names, np.zeros(14)), T0 + i * MS + 1)
        # the same topic name, a second channel: arrays published on it by mistake
        w.write("joint_states", message("array", values=np.zeros(14)), T0 + 9 * MS)
    bag = tmp_path / "two_types.mcap"
    choice = TopicChoice(("teleop/action",), ("joint_states",), False)
    for chunked in (True, False):
        with pytest.raises(MessageTypeError, match=r"joint_states: std_msgs/msg/Float64MultiArray messages cannot "
                                                   r"be used as states"):
            extract_samples(bag, embodiment, choice=choice, chunked=chunked)


def jittered_bag(path, embodiment, n=150):
    """HybridActions and 14-name JointStates written out of log-time order (up to 40 ms late over 5 ms steps)."""
    rng = np.random.default_rng(8)
    names = list(embodiment.names)
    with BagWriter(path, flush_interval_s=3600.0, fsync=False, chunk_size=900) as w:
        for i in range(n):
            t = T0 + i * 5 * MS + int(rng.integers(0, 40)) * MS
            w.write("joint_states", message("state", names, rng.normal(size=14)), t)
            w.write("teleop/action", message("hybrid", names, rng.normal(size=14)), t + 1)
    return path


def test_samples_come_in_log_time_order_unless_order_is_waived(tmp_path, embodiment):
    bag = jittered_bag(tmp_path / "jitter.mcap", embodiment)
    choice = choose_topics(bag, embodiment)
    for chunked in (True, False):
        ordered = extract_samples(bag, embodiment, chunked=chunked)
        assert np.all(np.diff(ordered.action_times) >= 0) and np.all(np.diff(ordered.state_times) >= 0)
        assert len(ordered.states) == len(ordered.actions) == 150  # every state message is a sample by default
        # statistics need only the set of samples: file order, the same rows
        free = list(iter_sample_chunks(bag, embodiment, choice, need_order=False, chunked=chunked))
        times = np.concatenate([b.action_times for b in free])
        assert np.any(np.diff(times) < 0)  # file order, which is not log-time order here
        rows = np.concatenate([b.actions for b in free])
        assert np.array_equal(rows[np.argsort(times, kind="stable")], ordered.actions)
        default = list(iter_sample_chunks(bag, embodiment, choice, chunked=chunked))  # need_order, all states
        assert np.array_equal(np.concatenate([b.state_times for b in default]), ordered.state_times)


def test_messages_on_the_action_topic_that_are_no_actions_or_do_not_decode_are_refused(tmp_path, embodiment):
    names = list(embodiment.names)

    def write(path, extra):
        with BagWriter(path, flush_interval_s=3600.0, fsync=False) as w:
            for i in range(4):
                w.write("joint_states", message("state", names, np.zeros(14)), T0 + i * MS)
                w.write("teleop/action", message("array", values=np.zeros(14)), T0 + i * MS + 1)
            extra(w)
        return path

    text = write(tmp_path / "text.mcap", lambda w: w.write("teleop/action", message("text"), T0 + 9 * MS))
    cut = write(tmp_path / "cut.mcap", lambda w: w.write_cdr("joint_states", "sensor_msgs/msg/JointState",
                                                             b"\x00\x01\x00\x00\x07", T0 + 9 * MS))
    choice = TopicChoice(("teleop/action",), ("joint_states",), False)
    for chunked in (True, False):
        with pytest.raises(MessageTypeError, match=re.escape(
                f"{text}: teleop/action: std_msgs/msg/String messages cannot be used as actions")):
            extract_samples(text, embodiment, choice=choice, chunked=chunked)
        with pytest.raises(MessageTypeError, match=re.escape(
                f"{cut}: joint_states: cannot decode sensor_msgs/msg/JointState messages (")):
            extract_samples(cut, embodiment, choice=choice, chunked=chunked)


def test_a_topic_of_the_choice_that_the_bag_lacks_gives_no_rows(tmp_path, embodiment):
    """A TopicChoice made for other bags (the left arm's commands) over a bag without that topic: that arm was
    never commanded, so it contributes zeros, on both paths."""
    events = [(ms, topic, v) for ms, topic, v in driver_events(seed=6) if topic != COMMAND.format("left")]
    bag = write_driver_bag(tmp_path / "right_only.mcap", events)
    choice = TopicChoice((COMMAND.format("left"), COMMAND.format("right")),
                         (STATE.format("left"), STATE.format("right")), True)
    actions, action_times, states, *_ = reference(events, embodiment, at_actions=False)
    for chunked in (True, False):
        for size in (5, 10**6):
            got = list(iter_sample_chunks(bag, embodiment, choice, chunk_messages=size, chunked=chunked))
            np.testing.assert_allclose(np.concatenate([b.actions for b in got]), actions, rtol=0, atol=1e-12)
            assert np.array_equal(np.concatenate([b.states for b in got]), states)
    assert np.all(actions[:, :7] == 0) and len(actions) > 20


def test_chosen_topics_without_messages_give_empty_samples(tmp_path, embodiment):
    """Channels that were advertised but never published on (a recording stopped before teleop started)."""
    from mcap.writer import Writer

    from fan_ros.bagio.typestore import schema_text

    bag = tmp_path / "silent.mcap"
    with open(bag, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        for topic, typename in (("teleop/action", "fan_ros_msgs/msg/HybridAction"),
                                ("joint_states", "sensor_msgs/msg/JointState")):
            w.register_channel(topic, "cdr", w.register_schema(typename, "ros2msg", schema_text(typename).encode()))
        score = w.register_channel("sim/score", "cdr", w.register_schema(
            "std_msgs/msg/Float64", "ros2msg", schema_text("std_msgs/msg/Float64").encode()))
        for i in range(5):
            w.add_message(score, log_time=T0 + i * MS, publish_time=T0 + i * MS,
                          data=bytes(fan_typestore().serialize_cdr(fan_typestore().types["std_msgs/msg/Float64"](
                              data=float(i)), "std_msgs/msg/Float64")))
        w.finish()
    choice = choose_topics(bag, embodiment)
    assert choice == TopicChoice(("teleop/action",), ("joint_states",), False)
    for chunked in (True, False):
        batches = list(iter_sample_chunks(bag, embodiment, choice, chunked=chunked))
        assert len(batches) == 1
        b = batches[0]
        assert b.actions.shape == b.states.shape == (0, 14) and b.action_times.shape == b.state_times.shape == (0,)
        assert b.skipped == {}


def test_equal_log_times_across_overlapping_chunks_keep_the_per_message_order(tmp_path, embodiment):
    """Coarse log times (many equal) logged up to 20 ms late in small chunks: chunks overlap and a later
    chunk in the file can start earlier, so equal times meet across chunks; both paths agree batch by batch."""
    rng = np.random.default_rng(11)
    names = list(embodiment.names)
    with BagWriter(tmp_path / "ties.mcap", flush_interval_s=3600.0, fsync=False, chunk_size=2000) as w:
        for i in range(300):
            t = T0 + (i // 3 + int(rng.integers(0, 5))) * 5 * MS
            w.write("joint_states", message("state", names, rng.normal(size=14)), t)
            w.write("teleop/action", message("hybrid", names, rng.normal(size=14)), t)
    bag = tmp_path / "ties.mcap"
    chunks = sorted(make_reader(open(bag, "rb")).get_summary().chunk_indexes, key=lambda c: c.chunk_start_offset)
    assert any(b.message_start_time < a.message_start_time for a, b in zip(chunks, chunks[1:]))
    choice = choose_topics(bag, embodiment)
    for at_actions in (False, True):
        for size in (7, 64, 10**6):
            fast = list(iter_sample_chunks(bag, embodiment, choice, at_actions=at_actions, chunk_messages=size))
            slow = list(iter_sample_chunks(bag, embodiment, choice, at_actions=at_actions, chunk_messages=size,
                                           chunked=False))
            assert len(fast) == len(slow)
            for a, b in zip(fast, slow):
                for f in ("actions", "action_times", "states", "state_times"):
                    assert np.array_equal(getattr(a, f), getattr(b, f)), (at_actions, size, f)


@pytest.mark.parametrize("chunked", [True, False])
def test_a_normalized_action_or_a_short_array_is_named_with_its_bag_topic_and_time(tmp_path, embodiment, chunked):
    names = list(embodiment.names)
    state = message("state", names, np.zeros(14))
    with BagWriter(tmp_path / "normalized.mcap", flush_interval_s=3600.0, fsync=False) as w:
        w.write("joint_states", state, T0)
        w.write("teleop/action", message("hybrid", names, np.zeros(14), normalized=True), T0 + 5)
    with BagWriter(tmp_path / "short.mcap", flush_interval_s=3600.0, fsync=False) as w:
        w.write("joint_states", state, T0)
        w.write("teleop/action", message("array", values=np.zeros(13)), T0 + 7)
    bag = tmp_path / "normalized.mcap"
    with pytest.raises(MessageTypeError, match=re.escape(f"{bag}: teleop/action message at t={T0 + 5} ns: action is "
                                                         "normalized; statistics must be computed from physical actions")):
        extract_samples(bag, embodiment, chunked=chunked)
    bag = tmp_path / "short.mcap"
    from fan_ros.core.errors import DimensionError

    with pytest.raises(DimensionError, match=re.escape(f"{bag}: teleop/action message at t={T0 + 7} ns: "
                                                       "std_msgs/msg/Float64MultiArray with 13 values; expected 14 "
                                                       f"({', '.join(names)})")):
        extract_samples(bag, embodiment, chunked=chunked)
