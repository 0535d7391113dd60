"""Acceptance: bags written by OTHER libraries (rosbags, mcap-ros2-support) give exact statistics.

The JointState names arrive in a different shuffled order in every message; the statistics must come out in
the embodiment's order and match numpy on the original arrays.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from fan_ros.core.stats_file import NormStats

N = 2500
T0 = 1_700_000_000 * 10**9
DT = 10_000_000  # 100 Hz

JOINT_STATE_DEF = """\
std_msgs/Header header
string[] name
float64[] position
float64[] velocity
float64[] effort
================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
"""

FLOAT32_ARRAY_DEF = """\
std_msgs/MultiArrayLayout layout
float32[] data
================================================================================
MSG: std_msgs/MultiArrayLayout
std_msgs/MultiArrayDimension[] dim
uint32 data_offset
================================================================================
MSG: std_msgs/MultiArrayDimension
string label
uint32 size
uint32 stride
"""


def make_data(seed: int = 7, n: int = N, dim: int = 14):
    """Heavy-tailed (Student-t, 2 dof) states and actions; actions already float32-representable."""
    rng = np.random.default_rng(seed)
    offsets = rng.uniform(-1, 1, dim)
    scales = rng.uniform(0.01, 0.5, dim)
    states = offsets + scales * rng.standard_t(2.0, size=(n, dim))
    actions = (scales * rng.standard_t(1.5, size=(n, dim))).astype(np.float32)
    perms = [rng.permutation(dim) for _ in range(n)]
    return states, actions, perms


def expected(values: np.ndarray) -> dict[str, np.ndarray]:
    v = np.asarray(values, dtype=np.float64)
    q01, q99 = np.quantile(v, [0.01, 0.99], axis=0)
    return {"q01": q01, "q99": q99, "mean": v.mean(axis=0), "std": v.std(axis=0), "min": v.min(axis=0), "max": v.max(axis=0)}


def assert_stats_match(stats: NormStats, names, states: np.ndarray, actions: np.ndarray) -> None:
    for key, values in (("state", states), ("action", actions.astype(np.float64))):
        k = stats.key(key)
        assert tuple(k.names) == tuple(names)
        assert k.count == len(values)
        for field, want in expected(values).items():
            np.testing.assert_allclose(getattr(k, field), want, rtol=1e-9, atol=1e-9, err_msg=f"{key}.{field}")
    # exact percentiles, not a histogram: q01/q99 are bit-for-bit numpy's here
    np.testing.assert_array_equal(stats.action.q99, expected(actions)["q99"])


def _times(i: int) -> tuple[int, int]:
    return T0 + i * DT, T0 + i * DT + DT // 2  # state, then action half a period later


def write_rosbags(path: Path, names, states, actions, perms, storage: str, *, drop_joint: str | None = None,
                  action_width: int = 14) -> Path:
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    T = store.types
    plugin = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}[storage]
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        js = writer.add_connection("/joint_states", "sensor_msgs/msg/JointState", typestore=store)
        act = writer.add_connection("/action", "std_msgs/msg/Float32MultiArray", typestore=store)
        for i in range(len(states)):
            t_state, t_action = _times(i)
            order = [j for j in perms[i] if names[j] != drop_joint]
            msg = T["sensor_msgs/msg/JointState"](
                header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=t_state // 10**9, nanosec=t_state % 10**9), frame_id=""),
                name=[names[j] for j in order], position=states[i, order].astype(np.float64),
                velocity=np.zeros(0), effort=np.zeros(0),
            )
            writer.write(js, t_state, store.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
            arr = T["std_msgs/msg/Float32MultiArray"](
                layout=T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0), data=actions[i, :action_width].copy(),
            )
            writer.write(act, t_action, store.serialize_cdr(arr, "std_msgs/msg/Float32MultiArray"))
    return path


def write_mcap_ros2(path: Path, names, states, actions, perms, *, drop_joint: str | None = None, action_width: int = 14) -> Path:
    from mcap_ros2.writer import Writer

    with open(path, "wb") as f:
        writer = Writer(f)
        js = writer.register_msgdef("sensor_msgs/msg/JointState", JOINT_STATE_DEF)
        act = writer.register_msgdef("std_msgs/msg/Float32MultiArray", FLOAT32_ARRAY_DEF)
        for i in range(len(states)):
            t_state, t_action = _times(i)
            order = [j for j in perms[i] if names[j] != drop_joint]
            writer.write_message("/joint_states", js, {
                "header": {"stamp": {"sec": t_state // 10**9, "nanosec": t_state % 10**9}, "frame_id": ""},
                "name": [names[j] for j in order], "position": [float(states[i, j]) for j in order],
                "velocity": [], "effort": [],
            }, log_time=t_state, publish_time=t_state)
            writer.write_message("/action", act, {
                "layout": {"dim": [], "data_offset": 0}, "data": [float(v) for v in actions[i, :action_width]],
            }, log_time=t_action, publish_time=t_action)
        writer.finish()
    return path


def compute(cli, bag: Path, out: Path):
    return cli("stats", "compute", bag, "--action-topic", "/action", "--state-topic", "/joint_states",
               "--protocol", "dataset", "-o", out)


@pytest.fixture(scope="module")
def data():
    return make_data()


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_rosbags_rosbag2_directory(tmp_path, embodiment, fan_ros_cli, data, storage):
    states, actions, perms = data
    names = embodiment.names
    bag = write_rosbags(tmp_path / f"foreign_{storage}", names, states, actions, perms, storage)
    assert (bag / "metadata.yaml").is_file()
    assert any(p.suffix == (".mcap" if storage == "mcap" else ".db3") for p in bag.iterdir())
    rc, out, err = compute(fan_ros_cli, bag, tmp_path / "out.json")
    assert rc == 0, err
    stats = NormStats.load(tmp_path / "out.json")
    assert stats.protocol == "dataset"
    assert_stats_match(stats, names, states, actions)
    assert stats.provenance["bags"][0]["action_topics"] == ["/action"]
    assert stats.provenance["bags"][0]["state_topics"] == ["/joint_states"]


def test_mcap_ros2_bare_mcap(tmp_path, embodiment, fan_ros_cli, data):
    states, actions, perms = data
    names = embodiment.names
    bag = write_mcap_ros2(tmp_path / "foreign.mcap", names, states, actions, perms)
    rc, out, err = compute(fan_ros_cli, bag, tmp_path / "out.json")
    assert rc == 0, err
    stats = NormStats.load(tmp_path / "out.json")
    assert_stats_match(stats, names, states, actions)
    # the table printed lists the dims in the embodiment's order, whatever order the messages used
    positions = [out.index(f"  {n} ") for n in names]
    assert positions[:14] == sorted(positions[:14])


def test_shuffled_names_are_really_shuffled(data, embodiment):
    """Guard on the test itself: most messages use a non-identity order, and orders differ between messages."""
    _, _, perms = data
    identity = np.arange(embodiment.dim)
    assert sum(np.array_equal(p, identity) for p in perms) < 3
    assert len({tuple(p) for p in perms[:50]}) == 50


@pytest.mark.parametrize("writer", ["rosbags", "mcap_ros2"])
def test_missing_joint_is_refused(tmp_path, embodiment, fan_ros_cli, writer):
    states, actions, perms = make_data(n=40)
    names = embodiment.names
    if writer == "rosbags":
        bag = write_rosbags(tmp_path / "missing", names, states, actions, perms, "mcap", drop_joint="right_joint4")
    else:
        bag = write_mcap_ros2(tmp_path / "missing.mcap", names, states, actions, perms, drop_joint="right_joint4")
    rc, out, err = compute(fan_ros_cli, bag, tmp_path / "out.json")
    assert rc == 2
    assert "right_joint4" in err and "missing" in err
    assert str(bag) in err
    assert "Traceback" not in err
    assert not (tmp_path / "out.json").exists()


def test_thirteen_values_is_refused(tmp_path, embodiment, fan_ros_cli):
    states, actions, perms = make_data(n=40)
    bag = write_mcap_ros2(tmp_path / "short.mcap", embodiment.names, states, actions, perms, action_width=13)
    rc, out, err = compute(fan_ros_cli, bag, tmp_path / "out.json")
    assert rc == 2
    assert "/action" in err and "13 values" in err and "14" in err
    assert str(bag) in err
    assert not (tmp_path / "out.json").exists()
