"""stats_server: serves one frozen statistics file, verified, on `fan/norm_stats` (latched) and
`fan/get_norm_stats`. A missing, malformed or tampered file is fatal: the node never comes up pretending."""

from __future__ import annotations

import sys
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus
from fan_ros_msgs.msg import NormStats as NormStatsMsg
from fan_ros_msgs.srv import GetNormStats
from rclpy.node import Node

from ..core.parameters import Parameter
from ..core.errors import StatsFileError
from ..core.interfaces import NORM_STATS_SERVICE, NORM_STATS_TOPIC
from ..core.plausibility import stats_problems
from ..core.stats_file import NormStats
from ..ros import qos
from ..ros.conversions import diagnostic_status, norm_stats_msg
from ..ros.endpoints import Diagnostics
from ..ros.params import declare_table
from ..ros.recorder import node_recorder
from ..ros.errors import StartupError
from ..ros.run import node_help, run_node


STATS_SERVER_PARAMETERS = (
    Parameter("stats_file", "", "Frozen statistics file (fan_ros/norm_stats@1) to serve; required"),
    Parameter("record_dir", "", "Folder for this node's MCAP recording ('' = do not record)"),
)


class StatsServer(Node):
    def __init__(self) -> None:
        super().__init__("stats_server")
        a = declare_table(self, STATS_SERVER_PARAMETERS)
        path, record_dir = a["stats_file"], a["record_dir"]
        if not path:
            raise StartupError("stats_server: parameter 'stats_file' is required (e.g. -p stats_file:=config/stats/x.json)")
        try:
            self.stats = NormStats.load(path)
        except StatsFileError as exc:
            raise StartupError(f"stats_server: refusing to serve: {exc}") from exc
        implausible = stats_problems(self.stats)  # (the policy node checks them against its embodiment too)
        if implausible.refused:
            raise StartupError(f"stats_server: refusing to serve {path}: intact but implausible: {implausible.summary()}")
        self.path = str(Path(path).resolve())
        self.msg = norm_stats_msg(self.stats, self.get_clock().now().to_msg(), self.path)
        self.publisher = self.create_publisher(NormStatsMsg, NORM_STATS_TOPIC, qos.LATCHED)
        self.service = self.create_service(GetNormStats, NORM_STATS_SERVICE, self._serve)
        self.recorder = node_recorder(self, record_dir, "stats_server.mcap",
                                      {"kind": "stats_server", "fingerprint": self.stats.fingerprint, "stats_file": self.path})
        self.diagnostics = Diagnostics(self, self.recorder)
        self.recorder.publish(self.publisher, NORM_STATS_TOPIC, self.msg)
        self.create_timer(1.0, self._diagnose)
        self.get_logger().info(f"serving {self.stats.fingerprint} ({self.stats.protocol}) from {self.path}")

    def _serve(self, request: GetNormStats.Request, response: GetNormStats.Response) -> GetNormStats.Response:
        response.stats = self.msg
        if request.expected_fingerprint and request.expected_fingerprint != self.stats.fingerprint:
            response.success = False
            response.message = f"serving {self.stats.fingerprint}, not the expected {request.expected_fingerprint}"
        else:
            response.success = True
            response.message = ""
        return response

    def _diagnose(self) -> None:
        self.diagnostics.publish(diagnostic_status(
            "stats_server", self.stats.fingerprint, DiagnosticStatus.OK,
            f"serving {self.stats.protocol}", {"fingerprint": self.stats.fingerprint, "stats_file": self.path}))

    def close(self) -> None:
        self.recorder.close()


def main(args=None) -> int:
    return run_node(StatsServer, args if args is not None else sys.argv,
                    help_text=lambda: node_help("stats_server", __doc__, STATS_SERVER_PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
