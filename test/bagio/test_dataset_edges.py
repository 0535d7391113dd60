"""fan_ros/bagio/dataset.py in-process, on tiny bags written here with BagWriter: the provenance of
`compute_bag_stats` key by key, its refusals word for word, topic choice, bounded memory re-reading the bags,
per-bag sample counts over several sample chunks, rosbag2 folder hashes, `task_name`, `load_episodes`, the
buffer rules of `ExactAccumulator` (what fits, how it grows, when it streams) and `_empty`'s populated mapping.

The CLI tests (test/cli, test/tools) reach these only through `fan_ros` subprocesses, which mutation testing
cannot map; the expected numbers here are worked out by hand from the values written.
"""

from __future__ import annotations

import datetime as dt
import functools
import hashlib
import mmap
from pathlib import Path

import numpy as np
import pytest

from test_reader import DT, T0, _header, _rosbag2, _state

from fan_ros.bagio import dataset as dataset_module
from fan_ros.bagio import samples as samples_module
from fan_ros.bagio.dataset import ExactAccumulator, _empty, compute_bag_stats, load_episodes, task_name
from fan_ros.bagio.errors import BagError, MessageTypeError, TopicError
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter
from fan_ros.core.errors import DimensionError, NonFiniteError, ProtocolError
from fan_ros.core.interfaces import EPISODE_TOPIC

T = fan_typestore().types
NAMES = [f"d{i}" for i in range(5)]
MMAP = mmap.mmap  # the type, kept: a test below replaces mmap.mmap


def at(x: float) -> int:
    """The log time x steps (DT) after T0."""
    return T0 + round(x * DT)


def _action(names, t: int, value: float):
    return T["fan_ros_msgs/msg/HybridAction"](header=_header(t), names=list(names), values=np.full(len(names), float(value)),
                                              normalized=False, stats_fingerprint="")


def write_bag(path: Path, embodiment, *, actions=(), states=(), markers=(), kind=None, task=None,
              action_topic="teleop/action", state_topic="joint_states", extra=()) -> Path:
    """A bag of (x, value) actions and states (every dimension = value) at times at(x), `fan/episode` markers at
    the times `markers`, and `extra` (topic, message, x) messages; metadata kind and task when given."""
    metadata = {k: v for k, v in (("kind", kind), ("task", task)) if v is not None}
    events = [(at(x), 1, action_topic, _action(embodiment.names, at(x), v)) for x, v in actions]
    events += [(at(x), 0, state_topic, _state(embodiment.names, at(x), np.full(14, float(v)))) for x, v in states]
    events += [(at(x), 2, EPISODE_TOPIC, T["std_msgs/msg/UInt32"](data=k)) for k, x in enumerate(markers)]
    events += [(at(x), 3, topic, msg) for topic, msg, x in extra]
    with BagWriter(path, metadata=metadata or None, flush_interval_s=3600.0, fsync=False) as w:
        for t, _, topic, msg in sorted(events, key=lambda e: (e[0], e[1])):
            w.write(topic, msg, t)
    return path


def const(value: float, n: int = 14) -> np.ndarray:
    return np.full(n, float(value))


def assert_key(stats, *, q01, q99, mean, std, lo, hi, count):
    """Every dimension of a key holds the same hand-derived numbers (the bags write one value to all 14)."""
    np.testing.assert_allclose(stats.q01, const(q01), rtol=1e-12)
    np.testing.assert_allclose(stats.q99, const(q99), rtol=1e-12)
    np.testing.assert_allclose(stats.mean, const(mean), rtol=1e-12)
    np.testing.assert_allclose(stats.std, const(std), rtol=1e-12)
    assert np.array_equal(stats.min, const(lo)) and np.array_equal(stats.max, const(hi))
    assert stats.count == count


def assert_created_now(provenance):
    created = dt.datetime.fromisoformat(provenance["created"])
    assert created.utcoffset() == dt.timedelta(0), provenance["created"]  # UTC, with its offset written
    assert abs((dt.datetime.now(dt.UTC) - created).total_seconds()) < 120
    assert created.microsecond == 0  # whole seconds


@pytest.fixture
def two_kinds(tmp_path, embodiment):
    """A calibration bag (3 actions 10..12, 6 states 0..5) and a demonstrations bag (2 actions 20, 21, 4 states
    30..33); each action half a step after a state of even index."""
    cal = write_bag(tmp_path / "cal.mcap", embodiment, kind="calibration",
                    actions=[(2 * j + 0.5, 10 + j) for j in range(3)], states=[(k, k) for k in range(6)])
    demo = write_bag(tmp_path / "demo.mcap", embodiment, kind="demonstrations",
                     actions=[(2 * j + 0.5, 20 + j) for j in range(2)], states=[(k, 30 + k) for k in range(4)])
    return cal, demo


def _sha(path: Path) -> str:
    return "sha256:" + hashlib.sha256(path.read_bytes()).hexdigest()


# -- compute_bag_stats ----------------------------------------------------------------------------------------


def test_provenance_and_numbers_over_two_bags_read_in_several_chunks(two_kinds, embodiment, monkeypatch):
    cal, demo = two_kinds
    # sample chunks of 2 messages: several per bag, so the per-bag counts must add up over chunks
    monkeypatch.setattr(dataset_module, "iter_sample_chunks",
                        functools.partial(samples_module.iter_sample_chunks, chunk_messages=2))
    stats = compute_bag_stats([cal, demo], embodiment)
    assert stats.protocol == "dataset"
    # actions {10, 11, 12, 20, 21}: q01 at rank 0.04, q99 at rank 3.96; std of the five by hand
    # (deviations -4.8, -3.8, -2.8, 5.2, 6.2: variance 110.8 / 5)
    assert_key(stats.action, q01=10.04, q99=20.96, mean=14.8, std=np.sqrt(22.16), lo=10, hi=21, count=5)
    # every state message: {0..5, 30..33} (mean of squares 4029 / 10, less 14.1 squared)
    assert_key(stats.state, q01=0.09, q99=32.91, mean=14.1, std=np.sqrt(204.09), lo=0, hi=33, count=10)
    provenance = dict(stats.provenance)
    assert_created_now(provenance)
    del provenance["created"]
    assert provenance == {
        "source": "non-calibration bags: calibration, demonstrations",
        "bags": [
            {"path": str(cal), "sha256": _sha(cal), "kind": "calibration", "action_topics": ["teleop/action"],
             "state_topics": ["joint_states"], "actions_derived_from_commands": False,
             "action_samples": 3, "state_samples": 6},
            {"path": str(demo), "sha256": _sha(demo), "kind": "demonstrations", "action_topics": ["teleop/action"],
             "state_topics": ["joint_states"], "actions_derived_from_commands": False,
             "action_samples": 2, "state_samples": 4},
        ],
        "action_samples": 5,
        "state_samples": 10,
        "state_sampling": "every state message",
        "embodiment": "piper_x_bimanual",
        "tool": "fan_ros stats compute",
    }


def test_states_at_actions_are_the_latest_state_before_each_action(two_kinds, embodiment):
    cal, demo = two_kinds
    stats = compute_bag_stats([cal, demo], embodiment, at_actions=True)
    # the action at 2j + 0.5 takes the state written at 2j: {0, 2, 4} and {30, 32}
    # (mean of squares 1944 / 5, less 13.6 squared)
    assert_key(stats.state, q01=0.08, q99=31.92, mean=13.6, std=np.sqrt(203.84), lo=0, hi=32, count=5)
    p = stats.provenance
    assert p["state_sampling"] == "latest state at each action" and p["state_samples"] == 5
    assert [(b["action_samples"], b["state_samples"]) for b in p["bags"]] == [(3, 3), (2, 2)]


def test_protocol_follows_the_bags_kinds_and_fan_is_refused_for_other_bags(two_kinds, embodiment):
    cal, demo = two_kinds
    only_cal = compute_bag_stats([cal], embodiment)
    assert only_cal.protocol == "FAN" and only_cal.provenance["source"] == "calibration bags"
    only_demo = compute_bag_stats([demo], embodiment)
    assert only_demo.protocol == "dataset"
    assert only_demo.provenance["source"] == "non-calibration bags: demonstrations"
    for protocol in ("FAN", "FAN-exp"):
        with pytest.raises(ProtocolError) as info:
            compute_bag_stats([cal, demo], embodiment, protocol=protocol)
        # only the bag that is not marked as calibration is named, with its kind
        assert str(info.value) == (f"FAN statistics come only from calibration data, but these bags are not marked as "
                                   f"calibration: ['{demo} (demonstrations)']; pass --force to label them FAN anyway")
    forced = compute_bag_stats([cal, demo], embodiment, protocol="FAN-exp", allow_non_calibration=True)
    assert forced.protocol == "FAN-exp"
    # a label that only looks like a protocol's would slip past the rule; any other is no label at all
    for label, hint in (("FAN ", "; did you mean 'FAN'?"), ("fan", "; did you mean 'FAN'?"), ("custom", "")):
        with pytest.raises(ProtocolError) as info:
            compute_bag_stats([cal, demo], embodiment, protocol=label)
        assert str(info.value) == (f"protocol label {label!r} is not one of ['ANS-I', 'ANS-II', 'ANS-III', 'ANS-IV', "
                                   f"'FAN', 'FAN-exp', 'dataset']{hint}")


def test_the_topics_asked_for_are_the_ones_read(tmp_path, embodiment):
    # two action topics and two JointState topics: ambiguous unless both are named
    policy = [("policy/action", _action(embodiment.names, at(x), 50 + x), x) for x in (0.5, 1.5)]
    sim = [("sim/joint_states", _state(embodiment.names, at(x), const(70 + x)), x) for x in (0, 1, 2)]
    bag = write_bag(tmp_path / "two.mcap", embodiment, actions=[(0.5, 1), (1.5, 2)], states=[(0, 3), (1, 4)],
                    extra=policy + sim)
    with pytest.raises(TopicError, match="several action topics"):
        compute_bag_stats([bag], embodiment)
    with pytest.raises(TopicError, match="several JointState topics"):
        compute_bag_stats([bag], embodiment, action_topic="policy/action")
    stats = compute_bag_stats([bag], embodiment, action_topic="policy/action", state_topic="sim/joint_states")
    assert np.array_equal(stats.action.min, const(50.5)) and np.array_equal(stats.action.max, const(51.5))
    assert np.array_equal(stats.state.min, const(70)) and stats.state.count == 3
    entry = stats.provenance["bags"][0]
    assert entry["action_topics"] == ["policy/action"] and entry["state_topics"] == ["sim/joint_states"]
    # a state topic given where an action topic is asked for is refused by type
    with pytest.raises(MessageTypeError, match="action topic 'sim/joint_states' is sensor_msgs/msg/JointState"):
        compute_bag_stats([bag], embodiment, action_topic="sim/joint_states", state_topic="joint_states")


def test_past_the_buffer_the_bags_are_read_again_and_the_quantiles_stay_exact(tmp_path, embodiment):
    # 20 actions 0..19 and 40 states 0..39: at 300 values per key, 20 x 14 actions fit and 40 x 14 states do not
    few_actions = write_bag(tmp_path / "a.mcap", embodiment, actions=[(2 * j + 0.5, j) for j in range(20)],
                            states=[(k, k) for k in range(40)])
    calls: list[Path] = []
    stats = compute_bag_stats([few_actions], embodiment, progress=calls.append)
    assert calls == [few_actions]  # in memory: one reading
    calls.clear()
    bounded = compute_bag_stats([few_actions], embodiment, max_buffer_values=300, progress=calls.append)
    assert len(calls) >= 2 and set(calls) == {few_actions}  # the states' exact selection reads the bag again
    for s in (stats, bounded):
        assert_key(s.action, q01=0.19, q99=18.81, mean=9.5, std=np.sqrt((400 - 1) / 12), lo=0, hi=19, count=20)
        assert_key(s.state, q01=0.39, q99=38.61, mean=19.5, std=np.sqrt((1600 - 1) / 12), lo=0, hi=39, count=40)
    # the other way round: 40 actions do not fit, 20 states do
    few_states = write_bag(tmp_path / "s.mcap", embodiment, actions=[(k + 0.5, k) for k in range(40)],
                           states=[(2 * j, j) for j in range(20)])
    calls.clear()
    bounded = compute_bag_stats([few_states], embodiment, max_buffer_values=300, progress=calls.append)
    assert len(calls) >= 2 and set(calls) == {few_states}
    assert_key(bounded.action, q01=0.39, q99=38.61, mean=19.5, std=np.sqrt((1600 - 1) / 12), lo=0, hi=39, count=40)
    assert_key(bounded.state, q01=0.19, q99=18.81, mean=9.5, std=np.sqrt((400 - 1) / 12), lo=0, hi=19, count=20)


def test_no_samples_is_refused_naming_the_key(tmp_path, embodiment):
    # every action before the first state: at the actions, nothing is left
    early = write_bag(tmp_path / "early.mcap", embodiment, actions=[(0.5, 1), (1.5, 2)], states=[(5, 0), (6, 0)])
    with pytest.raises(DimensionError) as info:
        compute_bag_stats([early], embodiment, at_actions=True)
    assert str(info.value) == "actions: no samples to compute statistics from"
    # per-arm states where the left arm reports only after the right arm's last message: no combined state
    arm = embodiment.arm_joint_names
    right = [("right/joint_states_single", _state(arm, at(x), np.zeros(7)), x) for x in (0, 1, 2)]
    left = [("left/joint_states_single", _state(arm, at(10), np.zeros(7)), 10)]
    late = write_bag(tmp_path / "late.mcap", embodiment, actions=[(0.5, 1), (1.5, 2), (2.5, 3)], extra=right + left)
    with pytest.raises(DimensionError) as info:
        compute_bag_stats([late], embodiment)
    assert str(info.value) == "states: no samples to compute statistics from"


def test_a_rosbag2_folder_is_hashed_file_by_file(tmp_path, embodiment):
    folder = _rosbag2(tmp_path / "rec", embodiment, n=6)
    stats = compute_bag_stats([folder], embodiment)
    # sha256 over (name, sha256 of the file) of each file of the folder, in name order
    digest = hashlib.sha256()
    files = sorted(p for p in folder.iterdir() if p.is_file())
    assert [p.name for p in files] == ["metadata.yaml", "rec.mcap"]
    for f in files:
        digest.update(f.name.encode())
        digest.update(_sha(f).encode())
    entry = stats.provenance["bags"][0]
    assert entry["sha256"] == "sha256:" + digest.hexdigest()
    assert entry["path"] == str(folder) and entry["kind"] == "unknown"
    assert (entry["action_samples"], entry["state_samples"]) == (6, 6)
    assert stats.provenance["source"] == "non-calibration bags: unknown"


# -- task_name and load_episodes --------------------------------------------------------------------------


def test_task_name_from_the_metadata_else_the_file_or_folder_name(tmp_path, embodiment):
    named = write_bag(tmp_path / "rec.mcap", embodiment, kind="demonstrations", task="press the button",
                      actions=[(0.5, 0)], states=[(0, 0)])
    assert task_name(named) == "press the button"
    bare = write_bag(tmp_path / "stack_bowls.mcap", embodiment, actions=[(0.5, 0)], states=[(0, 0)])  # no metadata
    assert task_name(bare) == "stack_bowls"
    untasked = write_bag(tmp_path / "calib.mcap", embodiment, kind="calibration", actions=[(0.5, 0)], states=[(0, 0)])
    assert task_name(untasked) == "calib"
    folder = tmp_path / "push_box"
    write_bag(folder / "a.mcap", embodiment, task="push A", actions=[(0.5, 0)], states=[(0, 0)])
    write_bag(folder / "b.mcap", embodiment, task="push B", actions=[(0.5, 0)], states=[(0, 0)])
    assert task_name(folder) == "push A"  # the first bag's
    plain = tmp_path / "sort_blocks"
    write_bag(plain / "a.mcap", embodiment, actions=[(0.5, 0)], states=[(0, 0)])
    assert task_name(plain) == "sort_blocks"
    dotted = tmp_path / "press_button.v2"  # a folder's name is not a file name with an extension
    write_bag(dotted / "a.mcap", embodiment, actions=[(0.5, 0)], states=[(0, 0)])
    assert task_name(dotted) == "press_button.v2"


def _episodic(path, embodiment, **kw):
    """Episode 1: actions 100..102 at 0.5, 1.5, 2.5; episode 2 (marker at 4.2): actions 200, 201 at 4.5, 5.5;
    states 0..7 at 0..7."""
    return write_bag(path, embodiment, actions=[(0.5, 100), (1.5, 101), (2.5, 102), (4.5, 200), (5.5, 201)],
                     states=[(k, k) for k in range(8)], markers=[0.4, 4.2], **kw)


def test_load_episodes_splits_at_the_markers(tmp_path, embodiment):
    bag = _episodic(tmp_path / "rec.mcap", embodiment, kind="demonstrations", task="press the button")
    episodes = load_episodes(bag, embodiment)
    assert [e.task for e in episodes] == ["press the button"] * 2 and [e.source for e in episodes] == [str(bag)] * 2
    assert [e.actions[:, 0].tolist() for e in episodes] == [[100, 101, 102], [200, 201]]
    # every state message: up to the next episode's first action, the earlier ones to the first episode
    assert [e.states[:, 0].tolist() for e in episodes] == [[0, 1, 2, 3, 4], [5, 6, 7]]
    assert episodes[0].actions.shape == (3, 14) and np.array_equal(episodes[1].states[0], const(5))
    # at the actions: the latest state at or before each action
    at_actions = load_episodes(bag, embodiment, task="other", at_actions=True)
    assert [e.task for e in at_actions] == ["other", "other"]
    assert [e.states[:, 0].tolist() for e in at_actions] == [[0, 1, 2], [4, 5]]


def test_load_episodes_of_a_folder_and_of_named_topics(tmp_path, embodiment):
    folder = tmp_path / "push_box"
    a = write_bag(folder / "a.mcap", embodiment, actions=[(0.5, 1)], states=[(0, 2)])
    policy = [("policy/action", _action(embodiment.names, at(1.5), 9), 1.5)]
    sim = [("sim/joint_states", _state(embodiment.names, at(1), const(8)), 1)]
    b = write_bag(folder / "b.mcap", embodiment, actions=[(0.5, 3)], states=[(0, 4)], extra=policy + sim)
    with pytest.raises(TopicError, match="several action topics"):
        load_episodes(folder, embodiment)
    episodes = load_episodes(folder, embodiment, action_topic="teleop/action", state_topic="joint_states")
    assert [(e.task, e.source, e.actions[0, 0], e.states[0, 0]) for e in episodes] == [
        ("push_box", str(a), 1, 2), ("push_box", str(b), 3, 4)]
    named = load_episodes(b, embodiment, action_topic="policy/action", state_topic="sim/joint_states")
    assert [(e.task, e.actions[:, 0].tolist(), e.states[:, 0].tolist()) for e in named] == [("b", [9], [8])]


def test_load_episodes_skips_an_episode_without_states_and_refuses_none(tmp_path, embodiment):
    # the second episode (actions at 3.5, 4.5) comes after the last state (at 2): it has no states
    bag = write_bag(tmp_path / "rec.mcap", embodiment, actions=[(0.5, 1), (1.5, 2), (3.5, 3), (4.5, 4)],
                    states=[(0, 0), (1, 0), (2, 0)], markers=[3.0])
    episodes = load_episodes(bag, embodiment)
    assert len(episodes) == 1 and episodes[0].actions[:, 0].tolist() == [1, 2]
    early = write_bag(tmp_path / "early.mcap", embodiment, actions=[(0.5, 1), (1.5, 2)], states=[(5, 0), (6, 0)])
    assert len(load_episodes(early, embodiment)) == 1  # every state message: one episode
    with pytest.raises(BagError) as info:
        load_episodes(early, embodiment, at_actions=True)  # no action has a state before it
    assert str(info.value) == f"{early}: no episodes with both actions and states"


# -- ExactAccumulator's buffer ------------------------------------------------------------------------------


def test_what_fits_the_buffer_counts_a_float64_row_beside_a_float32_store():
    # float32, 5 dims: c samples take c * 5 * 4 / 8 float64 values, plus one float64 row of c for the selection
    def held(capacity, budget, dtype):
        return ExactAccumulator(NAMES, capacity, max_buffer_values=budget, dtype=dtype).store is not None

    assert held(10, 35, np.float32)  # 25 + 10 = 35
    assert not held(11, 35, np.float32)  # 27 + 11 = 38
    assert held(11, 38, np.float32)  # 220 // 8 + 11 = 38: whole values, not 38.5
    assert held(10, 50, np.float64)  # 50, no extra row
    assert not held(10, 49, np.float64)
    acc = ExactAccumulator(NAMES, 10, dtype=np.float32)
    assert acc.dtype == np.float32 and acc.store.dtype == np.float32 and acc.store.shape == (5, 10)


def test_the_store_grows_doubling_within_the_buffer_then_streams():
    rng = np.random.default_rng(3)
    parts = [rng.normal(size=(n, 5)) for n in (10, 1)]
    acc = ExactAccumulator(NAMES, 10, what="actions")
    store = acc.store
    acc.add(parts[0])
    assert acc.store is store  # exactly the bound: no new buffer
    acc.add(parts[1])
    assert acc.store.shape == (5, 20)  # twice the old width
    # within a buffer of 75 values (15 samples of 5): 20, then 16 do not fit, 14 does
    small = ExactAccumulator(NAMES, 10, max_buffer_values=75, what="actions")
    more = [rng.normal(size=(n, 5)) for n in (10, 2, 4)]
    small.add(more[0])
    small.add(more[1])
    assert small.store.shape == (5, 14) and small.count == 12 and small.stream is None
    small.add(more[2])  # 16 samples: past the buffer
    assert small.store is None and small.stream is not None and small.count == 16
    with pytest.raises(NonFiniteError) as info:  # the stream keeps the key's name
        small.add(np.array([[0.0, 1.0, np.nan, 0.0, 0.0]]))
    assert str(info.value) == "actions: 1 non-finite value(s), first at sample 0 dimension 'd2'"
    whole = np.concatenate(more)
    got = small.finish(lambda: iter(more))
    q01, q99 = np.quantile(whole, [0.01, 0.99], axis=0)
    assert np.array_equal(got.q01, q01) and np.array_equal(got.q99, q99) and got.count == 16
    # no capacity at all: a store of one sample
    empty = ExactAccumulator(NAMES, 0)
    assert empty.store.shape == (5, 1)


def test_a_stream_from_the_start_and_the_labels_of_refusals():
    streaming = ExactAccumulator(NAMES, 1000, max_buffer_values=100, what="states")
    assert streaming.store is None and streaming.stream is not None
    with pytest.raises(DimensionError) as info:
        streaming.add(np.zeros((3, 4)))
    assert str(info.value) == "states: expected samples of shape (n, 5), got (3, 4)"
    with pytest.raises(DimensionError) as info:
        ExactAccumulator(NAMES, 10).add(np.zeros((3, 4)))
    assert str(info.value) == "samples: expected samples of shape (n, 5), got (3, 4)"
    # held in memory, a non-finite sample is refused when the statistics are made, naming the key and the dimension
    held = ExactAccumulator(NAMES, 10, what="actions")
    x = np.zeros((4, 5))
    x[1, 3] = np.inf
    held.add(x)
    with pytest.raises(NonFiniteError) as info:
        held.finish()
    assert str(info.value) == "actions 'd3': 1 non-finite value(s), first at sample 1 dimension 'd3'"


# -- _empty -------------------------------------------------------------------------------------------------


def _mapping_of(array: np.ndarray):
    base = array
    while getattr(base, "base", None) is not None:
        base = base.base
    if isinstance(base, memoryview):  # np.frombuffer holds the buffer through a memoryview
        base = base.obj
    return base if isinstance(base, MMAP) else None


def _resident_kb(address: int) -> int | None:
    with open("/proc/self/smaps") as f:
        inside = False
        for line in f:
            parts = line.split()
            head = parts[0] if parts else ""
            if "-" in head and all(c in "0123456789abcdef-" for c in head):
                lo, hi = (int(x, 16) for x in head.split("-"))
                inside = lo <= address < hi
            elif inside and head == "Rss:":
                return int(parts[1])
    return None


@pytest.mark.skipif(not hasattr(mmap, "MAP_POPULATE") or not Path("/proc/self/smaps").is_file(),
                    reason="MAP_POPULATE and /proc/self/smaps are Linux's")
def test_empty_maps_16_mib_and_more_with_its_pages_resident(monkeypatch):
    big = _empty((4, 1 << 20), np.dtype(np.float32))  # 16 MiB exactly
    assert big.shape == (4, 1 << 20) and big.dtype == np.float32
    assert _mapping_of(big) is not None
    assert _resident_kb(big.ctypes.data) >= 16 << 10  # populated before the first write
    big[:] = 1.5
    assert float(big[3, -1]) == 1.5 and big.flags.writeable
    wide = _empty((2, 1 << 21), np.dtype(np.float64))  # 32 MiB of float64
    assert wide.shape == (2, 1 << 21) and wide.dtype == np.float64 and _mapping_of(wide) is not None
    small = _empty((4, (1 << 20) - 1), np.dtype(np.float32))  # one value under 16 MiB: plain np.empty
    assert small.shape == (4, (1 << 20) - 1) and small.dtype == np.float32 and _mapping_of(small) is None
    tiny = _empty((3, 2), np.dtype(np.float32))
    assert tiny.shape == (3, 2) and tiny.dtype == np.float32 and _mapping_of(tiny) is None

    def refused(*args, **kwargs):
        raise OSError(12, "Cannot allocate memory")

    monkeypatch.setattr(dataset_module.mmap, "mmap", refused)  # no mapping to be had: np.empty instead
    fallback = _empty((4, 1 << 20), np.dtype(np.float32))
    assert fallback.shape == (4, 1 << 20) and fallback.dtype == np.float32 and _mapping_of(fallback) is None
