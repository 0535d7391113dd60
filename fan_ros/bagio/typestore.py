"""The rosbags typestore used offline: ROS 2 Jazzy's standard types plus fan_ros_msgs from msg_specs/.

msg_specs/ is the single source of truth for our wire types; the same .msg files give the MCAP schemas
(`schema_text`) and the offline (de)serializers, so a bag written here and one written by `ros2 bag record`
agree byte for byte on the definitions.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path

from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .errors import MessageTypeError

__all__ = ["msg_specs_dir", "fan_typestore", "schema_text", "register_schema", "deserialize_cdr", "exact_cdr",
           "DECODE_ERRORS", "INTERFACE_PACKAGE"]

INTERFACE_PACKAGE = "fan_ros_msgs"


def msg_specs_dir() -> Path:
    """The interface package's folder: the source tree's msg_specs/, the installed share/fan_ros_msgs/ (a ROS
    install), or the copy a pip-installed fan_ros carries in share/fan_ros/msg_specs/ (setup.py's data_files)."""
    candidates = [
        Path(__file__).resolve().parents[2] / "msg_specs",
        Path(sys.prefix) / "share" / INTERFACE_PACKAGE,
        Path(sys.prefix) / "share" / "fan_ros" / "msg_specs",
    ]
    for candidate in candidates:
        if (candidate / "msg" / "HybridAction.msg").is_file():
            return candidate
    raise FileNotFoundError(f"{INTERFACE_PACKAGE} definitions not found; looked in {[str(c) for c in candidates]}")


@functools.lru_cache(maxsize=1)
def fan_typestore() -> Typestore:
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    root = msg_specs_dir()
    # Services are not recorded in bags; only the message types are needed offline.
    for path in sorted((root / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(), f"{INTERFACE_PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store


@functools.lru_cache(maxsize=None)
def schema_text(typename: str) -> str:
    """The ros2msg schema (definition plus its dependencies) that MCAP files carry for `typename`."""
    store = fan_typestore()
    if typename not in store.fielddefs:
        raise MessageTypeError(f"unknown message type {typename!r}")
    text, _ = store.generate_msgdef(typename, ros_version=2)
    return text


def register_schema(store: Typestore, typename: str, text: str, source: str) -> None:
    """Teach `store` a type it lacks from the schema embedded in a foreign bag."""
    if typename in store.fielddefs:
        return
    try:
        store.register(get_types_from_msg(text, typename))
    except Exception as exc:  # rosbags raises several parser errors; all mean the same to the user
        raise MessageTypeError(f"{source}: cannot parse the embedded schema of {typename}: {exc}") from exc


#: Bytes a message may carry after its last field. rosbags accepts 3 (CDR alignment); rclpy on Jazzy
#: (rmw_fastrtps, Fast CDR 2) leaves up to 8 after a message that ends in an empty float64 sequence, e.g. a
#: JointState without velocity and effort, so every bag a live node records has them.
MAX_TRAILING_BYTES = 8

#: What decoding a message that is not what its channel says can raise: rosbags' SerdeError (a payload cut
#: short or too long; not a ValueError) and the errors of numpy views over the wrong bytes.
DECODE_ERRORS = (SerdeError, ValueError, IndexError, TypeError)


def deserialize_cdr(store: Typestore, data: bytes | memoryview, typename: str) -> object:
    """`store.deserialize_cdr`, but accepting up to MAX_TRAILING_BYTES after the message (see above)."""
    try:
        return store.deserialize_cdr(data, typename)
    except SerdeError as exc:
        if "size mismatch" not in str(exc):
            raise
        msgdef = store.get_msgdef(typename)
        func = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
        message, pos = func(memoryview(data)[4:], 0, msgdef.cls, store)
        if len(data) - (pos + 4) > MAX_TRAILING_BYTES:
            raise
        return message


def exact_cdr(data: bytes, typename: str, store: Typestore | None = None) -> bytes:
    """`data` without the bytes rclpy leaves after the message (see MAX_TRAILING_BYTES), so that what a node
    records deserializes with any reader as it is (rosbags' AnyReader, mcap_ros2). Unknown types and messages
    that already end where they should come back unchanged; a message that does not parse raises SerdeError."""
    store = store or fan_typestore()
    if typename not in store.fielddefs or len(data) < 4:
        return data
    msgdef = store.get_msgdef(typename)
    func = msgdef.deserialize_cdr_le if data[1] else msgdef.deserialize_cdr_be
    _, pos = func(memoryview(data)[4:], 0, msgdef.cls, store)
    end = pos + 4
    return data if end >= len(data) else bytes(data[:end])
