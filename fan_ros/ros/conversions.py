"""Messages <-> numpy. JointStates are mapped by joint name, never by position."""

from __future__ import annotations

import json
from typing import Sequence

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from fan_ros_msgs.msg import DimStats, HybridAction, NormStats as NormStatsMsg
from sensor_msgs.msg import JointState

from ..core.embodiment import by_name
from ..core.errors import DimensionError, StatsFileError
from ..core.interfaces import NORM_STATS_TOPIC
from ..core.jsonio import parse_json
from ..core.normalizer import check_finite
from ..core.statistics import KeyStats
from ..core.stats_file import FORMAT, NormStats

__all__ = [
    "joint_positions",
    "joint_state",
    "hybrid_action_msg",
    "hybrid_action_values",
    "norm_stats_msg",
    "norm_stats_from_msg",
    "diagnostic_status",
    "typename_of",
    "stamp_ns",
]


def typename_of(msg_or_type) -> str:
    """'sensor_msgs/msg/JointState' for a message class or instance (as MCAP schemas and rosbags name it)."""
    cls = msg_or_type if isinstance(msg_or_type, type) else type(msg_or_type)
    package, kind = cls.__module__.split(".")[:2]
    return f"{package}/{kind}/{cls.__name__}"


def stamp_ns(stamp: Time) -> int:
    """A builtin_interfaces/Time as integer nanoseconds."""
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def stamp_of(ns: int) -> Time:
    """Integer nanoseconds as a builtin_interfaces/Time."""
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def joint_positions(msg: JointState, names: Sequence[str], what: str) -> np.ndarray:
    """Positions of `names`, by name; a missing name, a length mismatch or a non-finite value is an error."""
    values = by_name(msg.name, np.asarray(msg.position, dtype=np.float64), names, what)
    check_finite(values, names, what)
    return values


def joint_state(names: Sequence[str], positions: np.ndarray, stamp: Time, frame_id: str = "", *,
                speed_percent: float = 0.0, gripper_effort: float = 0.0) -> JointState:
    """A joint command (or state) by name. The PiPER driver reads a command's last velocity as the motion's speed
    percent and its last effort as the gripper force (N, 0.5-3): `speed_percent` / `gripper_effort` > 0 fill
    them (the other entries 0); 0 leaves the arrays empty (the driver's defaults: full speed)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.name = list(names)
    msg.position = [float(v) for v in positions]
    if speed_percent > 0:
        msg.velocity = [0.0] * (len(msg.name) - 1) + [float(speed_percent)]
    if gripper_effort > 0:
        msg.effort = [0.0] * (len(msg.name) - 1) + [float(gripper_effort)]
    return msg


def hybrid_action_msg(values: np.ndarray, names: Sequence[str], *, normalized: bool, fingerprint: str, stamp: Time) -> HybridAction:
    values = np.asarray(values, dtype=np.float64)
    if values.shape != (len(names),):
        raise DimensionError(f"HybridAction: {values.shape} values for {len(names)} names")
    msg = HybridAction()
    msg.header.stamp = stamp
    msg.names = list(names)
    msg.values = values.tolist()
    msg.normalized = normalized
    msg.stats_fingerprint = fingerprint
    return msg


def hybrid_action_values(msg: HybridAction, names: Sequence[str], what: str, *, physical: bool = False) -> np.ndarray:
    """The action's values in `names` order, by name; with `physical`, a normalized action is refused (statistics
    and calibration data are physical units)."""
    if physical and msg.normalized:
        raise DimensionError(f"{what}: the action is normalized (normalized=true); physical units are required")
    values = by_name(msg.names, np.asarray(msg.values, dtype=np.float64), names, what)
    check_finite(values, names, what)
    return values


def _dim_stats(stats: KeyStats) -> DimStats:
    msg = DimStats()
    msg.names = list(stats.names)
    for field in ("q01", "q99", "mean", "std", "min", "max"):
        setattr(msg, field, [float(v) for v in getattr(stats, field)])
    msg.count = stats.count
    return msg


def _key_stats(msg: DimStats) -> KeyStats:
    return KeyStats(tuple(msg.names), *(np.array(getattr(msg, f), dtype=np.float64) for f in ("q01", "q99", "mean", "std", "min", "max")), msg.count)


def norm_stats_msg(stats: NormStats, stamp: Time, source_path: str = "") -> NormStatsMsg:
    msg = NormStatsMsg()
    msg.header.stamp = stamp
    msg.format = FORMAT
    msg.fingerprint = stats.fingerprint
    msg.protocol = stats.protocol
    msg.eps = stats.eps
    msg.action = _dim_stats(stats.action)
    msg.state = _dim_stats(stats.state)
    msg.provenance_json = json.dumps(dict(stats.provenance))
    msg.source_path = source_path
    return msg


#: A statistics message's provenance is a few kB; a larger one is refused unparsed.
MAX_PROVENANCE_BYTES = 1 << 20


def norm_stats_from_msg(msg: NormStatsMsg, what: str = NORM_STATS_TOPIC) -> NormStats:
    """NormStats from the wire; the fingerprint is recomputed and must equal the one the message claims."""
    if msg.format != FORMAT:
        raise StatsFileError(f"{what}: unknown statistics format {msg.format!r}")
    try:
        provenance = parse_json(msg.provenance_json, f"{what}: provenance_json", StatsFileError,
                                max_bytes=MAX_PROVENANCE_BYTES) if msg.provenance_json else {}
        stats = NormStats(_key_stats(msg.action), _key_stats(msg.state), msg.protocol, provenance, msg.eps)
    except (ValueError, TypeError) as exc:
        raise StatsFileError(f"{what}: malformed statistics ({exc})") from exc
    if stats.fingerprint != msg.fingerprint:
        raise StatsFileError(f"{what}: numbers do not match the fingerprint {msg.fingerprint} (got {stats.fingerprint})")
    return stats


def diagnostic_status(name: str, hardware_id: str, level: bytes, message: str, values: dict) -> DiagnosticStatus:
    """`level` is one of DiagnosticStatus.OK / WARN / ERROR / STALE (bytes, as the message defines them)."""
    status = DiagnosticStatus()
    status.name = name
    status.hardware_id = hardware_id
    status.level = level
    status.message = message
    status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
    return status
