"""Every node records what it sees and does: an MCAP file per node, closed chunk by chunk at least every
`flush_interval_s`, so a kill -9 loses at most about a second (`fan_ros bag recover` restores the rest).

A recording that cannot be written (a full disk, a quota, a removed folder) stops, with the file and the cause
logged once and kept in `problem` (the node's diagnostics show it); the node goes on acting or holding: losing
the record of a run must not end the run."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from rclpy.node import Node
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message

from ..bagio.errors import BagError
from ..bagio.typestore import exact_cdr
from ..bagio.writer import BagWriter
from .conversions import typename_of

__all__ = ["NodeRecorder", "NotRecording", "node_recorder", "recording_name"]


class NodeRecorder:
    """Records messages a node publishes or receives, timestamped with the node's clock (sim time if used)."""

    def __init__(self, node: Node, path: str | Path, metadata: Mapping[str, Any], flush_interval_s: float = 0.5) -> None:
        self.node = node
        self.problem = ""  # why the recording stopped ("" while it records)
        try:
            self.writer = BagWriter(path, metadata=metadata, flush_interval_s=flush_interval_s)
        except BagError:
            raise
        except OSError as exc:  # the first metadata flush: a full disk
            raise BagError(f"cannot record to {path}: {exc.strerror or exc}") from None
        self.path = self.writer.path
        # A timer flushes even when nothing is written for a while, so the last chunk never stays open long.
        self._timer = node.create_timer(flush_interval_s, self._flush)

    def _now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _stopped_by(self, exc: OSError) -> None:
        """Stop recording after a write failed: what is on disk up to the last flushed chunk stays readable
        (`fan_ros bag recover`); nothing more is written."""
        self.problem = f"recording to {self.path} stopped: {exc.strerror or exc}"
        self.node.get_logger().error(f"{self.problem}; the node goes on without recording "
                                     f"(recover what was written with `fan_ros bag recover {self.path}`)")
        self._timer.cancel()
        try:
            self.writer.abandon()
        except OSError:
            pass

    def record(self, topic: str, msg: object, log_time_ns: int | None = None) -> None:
        if not self.problem:
            self.record_raw(topic, typename_of(msg), serialize_message(msg), log_time_ns)

    def record_raw(self, topic: str, typename: str, data: bytes, log_time_ns: int | None = None) -> None:
        if self.problem:
            return
        # Bags carry the resolved name (namespace and remaps applied), as `ros2 bag record` would.
        name = self.node.resolve_topic_name(topic)
        # without rclpy's trailing bytes, so any reader (rosbags' AnyReader, mcap_ros2) opens the bag as it is
        try:
            self.writer.write_cdr(name, typename, exact_cdr(data, typename),
                                  self._now_ns() if log_time_ns is None else log_time_ns)
        except OSError as exc:
            self._stopped_by(exc)

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        if self.problem:
            return
        try:
            self.writer.add_metadata(name, data)
        except OSError as exc:
            self._stopped_by(exc)

    def publish(self, publisher: Any, topic: str, msg: object, log_time_ns: int | None = None) -> None:
        """Publish `msg` on `publisher` (whose topic is `topic`) and record it: what a node does is in its bag."""
        publisher.publish(msg)
        self.record(topic, msg, log_time_ns)

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile) -> None:
        """Record every message on `topic` as it arrives (raw, no deserialization)."""
        typename = typename_of(msg_type)
        self.node.create_subscription(msg_type, topic, lambda data: self.record_raw(topic, typename, data), qos, raw=True)

    def _flush(self) -> None:
        if self.problem or self.writer.closed:
            return
        try:
            self.writer.flush()
        except OSError as exc:
            self._stopped_by(exc)

    def close(self) -> None:
        self._timer.cancel()
        if self.problem:
            return
        try:
            self.writer.close()
        except OSError as exc:
            self._stopped_by(exc)


class NotRecording:
    """A node's recorder when it records nothing (`record_dir` ''): the same calls, writing nowhere, so a node
    reads the same either way."""

    path = None
    problem = ""

    def record(self, topic: str, msg: object, log_time_ns: int | None = None) -> None:
        pass

    def record_raw(self, topic: str, typename: str, data: bytes, log_time_ns: int | None = None) -> None:
        pass

    def publish(self, publisher: Any, topic: str, msg: object, log_time_ns: int | None = None) -> None:
        publisher.publish(msg)

    def subscribe(self, msg_type: type, topic: str, qos: QoSProfile) -> None:
        pass

    def add_metadata(self, name: str, data: Mapping[str, Any]) -> None:
        pass

    def close(self) -> None:
        pass


def node_recorder(node: Node, record_dir: str | Path, filename: str, metadata: Mapping[str, Any]) -> NodeRecorder | NotRecording:
    """`<record_dir>/<filename>` recording `node`, or NotRecording when `record_dir` is ''."""
    return NodeRecorder(node, Path(record_dir) / filename, metadata) if record_dir else NotRecording()



def recording_name(stem: str, attempt: int = 1) -> str:
    """A lifecycle node's recording for its `attempt`-th configure: `<stem>.mcap` first, `<stem>_<attempt>.mcap`
    after a cleanup (a recording is never overwritten, so configuring again must not reuse the name)."""
    return f"{stem}.mcap" if attempt <= 1 else f"{stem}_{attempt}.mcap"
