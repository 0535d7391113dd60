"""choose_topics on its own (what `--action-topic` / `--state-topic` and the automatic choice give, and every
refusal with the facts it names), a non-finite value named by time and dimension, and how episodes split
the samples (episode_slices, split_episodes) at their edges."""

from __future__ import annotations

import re

import numpy as np
import pytest

from fan_ros.bagio.errors import MessageTypeError, TopicError
from fan_ros.bagio.samples import BagSamples, TopicChoice, choose_topics, episode_slices, extract_samples, split_episodes
from fan_ros.bagio.typestore import fan_typestore
from fan_ros.bagio.writer import BagWriter
from fan_ros.core.errors import NonFiniteError

T0 = 1_700_000_000 * 10**9
MS = 10**6


def message(kind: str, names=(), values=(), *, normalized: bool = False):
    """A rosbags message: a JointState of `names` (kind state), a HybridAction (hybrid), a Float64 or Float32
    MultiArray (array, array32) of `values`, or a String (text)."""
    T = fan_typestore().types
    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id="")
    if kind == "state":
        return T["sensor_msgs/msg/JointState"](header=header, name=list(names), position=np.array(values, float),
                                               velocity=np.zeros(0), effort=np.zeros(0))
    if kind == "hybrid":
        return T["fan_ros_msgs/msg/HybridAction"](header=header, names=list(names), values=np.array(values, float),
                                                  normalized=normalized, stats_fingerprint="sha256:x" if normalized else "")
    if kind in ("array", "array32"):
        typename = "std_msgs/msg/Float64MultiArray" if kind == "array" else "std_msgs/msg/Float32MultiArray"
        return T[typename](layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0),
                           data=np.array(values, np.float64 if kind == "array" else np.float32))
    return T["std_msgs/msg/String"](data="x")


def bag_with(path, embodiment, topics: dict[str, str], n: int = 4, values=None):
    """n messages on each topic (kind: state, hybrid, array, text), 14 values in the embodiment's order."""
    names = list(embodiment.names)
    with BagWriter(path, flush_interval_s=3600.0, fsync=False) as w:
        for i in range(n):
            for k, (topic, kind) in enumerate(topics.items()):
                row = np.full(14, float(i)) if values is None else values(i, topic)
                w.write(topic, message(kind, names, row), T0 + (10 * i + k) * MS)
    return path


def test_topics_asked_for_are_found_with_or_without_the_leading_slash(tmp_path, embodiment):
    bag = bag_with(tmp_path / "b.mcap", embodiment, {"/teleop/action": "hybrid", "/joint_states": "state",
                                                    "policy/action": "array", "other_states": "state"})
    choice = choose_topics(bag, embodiment, action_topic="teleop/action", state_topic="/other_states")
    assert choice == TopicChoice(("/teleop/action",), ("other_states",), False)
    assert choose_topics(bag, embodiment, action_topic="/policy/action", state_topic="joint_states") == \
        TopicChoice(("policy/action",), ("/joint_states",), False)
    samples = extract_samples(bag, embodiment, action_topic="policy/action", state_topic="joint_states")
    assert samples.actions.shape == (4, 14) and samples.states.shape == (4, 14)


def test_each_refusal_names_the_bag_the_topic_and_the_choices(tmp_path, embodiment):
    bag = bag_with(tmp_path / "b.mcap", embodiment, {"teleop/action": "hybrid", "policy/action": "array",
                                                    "joint_states": "state", "other_states": "state", "note": "text"})
    with pytest.raises(TopicError, match=re.escape(f"{bag}: topic 'missing' is not in the bag; it has "
                                                   "['joint_states', 'note', 'other_states', 'policy/action', "
                                                   "'teleop/action']")):
        choose_topics(bag, embodiment, action_topic="missing", state_topic="joint_states")
    with pytest.raises(MessageTypeError, match=re.escape(
            f"{bag}: action topic 'note' is std_msgs/msg/String; expected one of ['fan_ros_msgs/msg/HybridAction', "
            "'std_msgs/msg/Float32MultiArray', 'std_msgs/msg/Float64MultiArray']")):
        choose_topics(bag, embodiment, action_topic="note", state_topic="joint_states")
    with pytest.raises(MessageTypeError, match=re.escape(
            f"{bag}: state topic 'policy/action' is std_msgs/msg/Float64MultiArray; expected sensor_msgs/msg/JointState")):
        choose_topics(bag, embodiment, action_topic="teleop/action", state_topic="policy/action")
    with pytest.raises(TopicError, match=re.escape(f"{bag}: several action topics ['policy/action', 'teleop/action']; "
                                                   "choose one with --action-topic")):
        choose_topics(bag, embodiment, state_topic="joint_states")
    with pytest.raises(TopicError, match=re.escape(f"{bag}: several JointState topics ['joint_states', 'other_states']; "
                                                   "choose one with --state-topic")):
        choose_topics(bag, embodiment, action_topic="teleop/action")

    no_actions = bag_with(tmp_path / "no_actions.mcap", embodiment, {"joint_states": "state", "note": "text"})
    with pytest.raises(TopicError, match=re.escape(
            f"{no_actions}: no action topic (types ['fan_ros_msgs/msg/HybridAction', 'std_msgs/msg/Float32MultiArray', "
            "'std_msgs/msg/Float64MultiArray']) and no per-arm 'joint_ctrl_single' commands; topics are "
            "['joint_states', 'note']")):
        choose_topics(no_actions, embodiment)
    no_states = bag_with(tmp_path / "no_states.mcap", embodiment, {"teleop/action": "hybrid", "note": "text"})
    with pytest.raises(TopicError, match=re.escape(
            f"{no_states}: no state topic (sensor_msgs/msg/JointState) found; topics are ['note', 'teleop/action']")):
        choose_topics(no_states, embodiment)


def test_the_only_candidates_are_chosen_and_derived_actions_need_per_arm_states(tmp_path, embodiment):
    bag = bag_with(tmp_path / "b.mcap", embodiment, {"teleop/action": "array", "joint_states": "state", "note": "text"})
    assert choose_topics(bag, embodiment) == TopicChoice(("teleop/action",), ("joint_states",), False)
    # driver commands (JointState on left|right/joint_ctrl_single) with one 14-name state topic: not enough
    commands_only = bag_with(tmp_path / "commands.mcap", embodiment, {"right/joint_ctrl_single": "state",
                                                                     "joint_states": "state"})
    with pytest.raises(TopicError, match=re.escape(f"{commands_only}: actions derived from per-arm commands need the "
                                                   "per-arm 'joint_states_single' topics")):
        choose_topics(commands_only, embodiment)
    # the per-arm topics under a namespace count too
    driver = bag_with(tmp_path / "driver.mcap", embodiment, {"/robot/right/joint_ctrl_single": "state",
                                                            "/robot/left/joint_states_single": "state",
                                                            "/robot/right/joint_states_single": "state"})
    assert choose_topics(driver, embodiment) == TopicChoice(
        ("/robot/right/joint_ctrl_single",), ("/robot/left/joint_states_single", "/robot/right/joint_states_single"),
        True)


@pytest.mark.parametrize("chunked", [True, False])
def test_a_non_finite_value_is_named_by_its_time_and_dimension(tmp_path, embodiment, chunked):
    def values(i, topic):
        row = np.full(14, float(i))
        if topic == "joint_states" and i == 2:
            row[9] = np.nan  # right_joint3 of the third state
        return row

    bag = bag_with(tmp_path / "nan.mcap", embodiment, {"teleop/action": "hybrid", "joint_states": "state"}, values=values)
    with pytest.raises(NonFiniteError, match=re.escape(f"{bag}: joint_states at t={T0 + 21 * MS} ns: non-finite value "
                                                       "in 'right_joint3'")):
        extract_samples(bag, embodiment, chunked=chunked)


def samples_at(action_ms, state_ms, starts):
    return BagSamples("x", np.arange(len(action_ms), dtype=float)[:, None] * np.ones(14), np.array(action_ms) * MS,
                      np.arange(len(state_ms), dtype=float)[:, None] * np.ones(14), np.array(state_ms) * MS,
                      TopicChoice(("a",), ("s",), False), {}, np.array(starts, dtype=np.int64))


def test_episode_edges():
    # markers at the first action and past the last are no cut; a repeated one is one cut
    s = samples_at([10, 20, 30, 40, 50], [5, 10, 15, 30, 35, 50, 55], [0, 2, 2, 5])
    assert episode_slices(s) == [(0, 2), (2, 5)]
    episodes = list(split_episodes(s))
    assert [len(a) for a, _ in episodes] == [2, 3]
    # states before the first action go to the first episode; a state at an episode's first action is its own
    assert episodes[0][1][:, 0].tolist() == [0, 1, 2]  # 5, 10, 15 ms (30 ms is the second episode's first action)
    assert episodes[1][1][:, 0].tolist() == [3, 4, 5, 6]  # 30 .. 55 ms, the last episode runs to the end
    assert episode_slices(samples_at([10, 20], [10], [1])) == [(0, 1), (1, 2)]
    assert episode_slices(samples_at([], [], [0])) == []
    assert [a.shape for a, _ in split_episodes(samples_at([10, 20, 30], [], []))] == [(3, 14)]
