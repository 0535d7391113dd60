"""Where a node gets the frozen statistics from the stats server: the latched `fan/norm_stats` topic, and the
`fan/get_norm_stats` service asked once a second until statistics are accepted (whichever answers first)."""

from __future__ import annotations

from typing import Callable

from fan_ros_msgs.msg import NormStats as NormStatsMsg
from fan_ros_msgs.srv import GetNormStats
from rclpy.clock import Clock, ClockType
from rclpy.node import Node

from ..core.interfaces import NORM_STATS_SERVICE, NORM_STATS_TOPIC
from ..core.stats_file import NormStats
from . import qos
from .conversions import norm_stats_from_msg

__all__ = ["StatsClient"]


class StatsClient:
    """Calls `accept(stats, where)` with every statistics message or service reply, `refuse(reason)` for one
    that cannot be read (malformed, tampered, not this embodiment's), and `waiting()` while no server answers.
    `accepted()` says whether to stop asking; `expected` is the fingerprint the service is asked for."""

    def __init__(self, node: Node, *, accept: Callable[[NormStats, str], None], refuse: Callable[[str], None],
                 waiting: Callable[[], None], accepted: Callable[[], bool], expected: str = "",
                 record: Callable[[str, object], None] | None = None) -> None:
        self.accept, self.refuse, self.waiting, self.accepted = accept, refuse, waiting, accepted
        self.expected, self.record = expected, record
        node.create_subscription(NormStatsMsg, NORM_STATS_TOPIC, self._on_msg, qos.LATCHED)
        self.client = node.create_client(GetNormStats, NORM_STATS_SERVICE)
        self._pending = None
        node.create_timer(1.0, self._ask, clock=Clock(clock_type=ClockType.STEADY_TIME))

    def _on_msg(self, msg: NormStatsMsg) -> None:
        if self.record is not None:
            self.record(NORM_STATS_TOPIC, msg)
        try:
            self.accept(norm_stats_from_msg(msg), NORM_STATS_TOPIC)
        except Exception as exc:  # noqa: BLE001 - malformed, tampered, not for this robot: refuse and hold, never die
            self.refuse(str(exc))

    def _ask(self) -> None:
        if self.accepted() or self._pending is not None:
            return
        if not self.client.service_is_ready():
            self.waiting()
            return
        self._pending = self.client.call_async(GetNormStats.Request(expected_fingerprint=self.expected))
        self._pending.add_done_callback(self._on_response)

    def _on_response(self, future) -> None:
        self._pending = None
        response = future.result()
        if response is None:
            return
        if not response.success:  # the server says it serves other statistics than asked for (or none)
            self.refuse(f"the stats server: {response.message or 'no success, no reason given'}")
            return
        try:
            self.accept(norm_stats_from_msg(response.stats, NORM_STATS_SERVICE), "the stats server")
        except Exception as exc:  # noqa: BLE001 - as for the topic
            self.refuse(str(exc))
