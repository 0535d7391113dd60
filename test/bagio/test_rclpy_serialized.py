"""Messages as rclpy serializes them on Jazzy (what every live node records) decode like any other: rmw_fastrtps
leaves up to 8 bytes after a JointState that ends in empty velocity/effort arrays, which rosbags alone refuses."""

import numpy as np
import pytest

from fan_ros.bagio.fastdecode import BatchDecoder
from fan_ros.bagio.typestore import MAX_TRAILING_BYTES, deserialize_cdr, fan_typestore

STATE = "sensor_msgs/msg/JointState"


def rclpy_joint_states(n):
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    out = []
    for i in range(n):
        msg = JointState(name=[f"joint{j}" for j in range(1, 7)] + ["gripper"], position=[0.1 * i + j for j in range(7)])
        msg.header.stamp.sec = i
        out.append(bytes(serialize_message(msg)))
    return out


def test_trailing_bytes_of_rclpy_messages_are_accepted():
    store = fan_typestore()
    datas = rclpy_joint_states(20)
    msg = deserialize_cdr(store, datas[3], STATE)
    np.testing.assert_array_equal(msg.position, [0.1 * 3 + j for j in range(7)])
    assert msg.header.stamp.sec == 3 and len(msg.velocity) == 0
    groups = BatchDecoder(store, STATE, ("position",)).decode(datas)
    got = {int(i): g.arrays["position"][row] for g in groups for row, i in enumerate(g.indices)}
    for i in range(20):
        np.testing.assert_array_equal(got[i], [0.1 * i + j for j in range(7)])


def test_more_than_the_allowed_trailing_bytes_is_still_an_error():
    from rosbags.serde import SerdeError

    data = rclpy_joint_states(1)[0] + b"\0" * (MAX_TRAILING_BYTES + 4)
    with pytest.raises(SerdeError, match="size mismatch"):
        deserialize_cdr(fan_typestore(), data, STATE)


def test_exact_cdr_trims_what_rclpy_leaves_so_strict_readers_accept_it():
    from rclpy.serialization import serialize_message
    from rosbags.serde import SerdeError
    from sensor_msgs.msg import Image

    from fan_ros.bagio.typestore import exact_cdr

    store = fan_typestore()
    data = rclpy_joint_states(1)[0]
    with pytest.raises(SerdeError, match="size mismatch"):
        store.deserialize_cdr(data, STATE)  # rosbags as it is refuses what rclpy wrote
    trimmed = exact_cdr(data, STATE)
    assert len(trimmed) < len(data) and data.startswith(trimmed)
    np.testing.assert_array_equal(store.deserialize_cdr(trimmed, STATE).position, [j for j in range(7)])
    assert exact_cdr(trimmed, STATE) == trimmed  # already exact: unchanged
    image = Image(width=2, height=1, encoding="rgb8", step=6)
    image.data = bytes(range(6))
    raw = bytes(serialize_message(image))
    assert store.deserialize_cdr(exact_cdr(raw, "sensor_msgs/msg/Image"), "sensor_msgs/msg/Image").data.tolist() == list(range(6))
    assert exact_cdr(b"\x00\x01\x00\x00", "vendor_msgs/msg/Unknown") == b"\x00\x01\x00\x00"  # unknown: as it is
