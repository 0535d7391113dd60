"""stats_server: serves one frozen statistics file, verified, on `fan/norm_stats` (latched) and
`fan/get_norm_stats`. A missing, malformed or tampered file is fatal: the node never comes up pretending.

A lifecycle node (fan_ros.ros.lifecycle): configure loads and verifies the file (a bad one is refused, the node
stays unconfigured, the error names the file), activate advertises the topic and the service and publishes,
deactivate withdraws both. With lifecycle false (the default) it configures and activates at startup."""

from __future__ import annotations

import sys
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus
from fan_ros_msgs.msg import NormStats as NormStatsMsg
from fan_ros_msgs.srv import GetNormStats

from ..core.parameters import LIFECYCLE, Parameter
from ..core.errors import StatsFileError
from ..core.interfaces import NORM_STATS_SERVICE, NORM_STATS_TOPIC
from ..core.plausibility import stats_problems
from ..core.stats_file import NormStats
from ..ros import qos
from ..ros.conversions import diagnostic_status, norm_stats_msg
from ..ros.endpoints import Diagnostics
from ..ros.lifecycle import ManagedNode
from ..ros.errors import StartupError
from ..ros.run import node_help, run_node


STATS_SERVER_PARAMETERS = (
    Parameter("stats_file", "", "Frozen statistics file (fan_ros/norm_stats@1) to serve; required"),
    Parameter("record_dir", "", "Folder for this node's MCAP recording ('' = do not record)"),
    LIFECYCLE,
)


class StatsServer(ManagedNode):
    def __init__(self) -> None:
        super().__init__("stats_server", STATS_SERVER_PARAMETERS, problems=lambda a: {
            "stats_file": "is required (e.g. -p stats_file:=config/stats/x.json)"} if not a["stats_file"] else {})

    def configure(self) -> None:
        path, record_dir = self.params["stats_file"], self.params["record_dir"]
        try:
            self.stats = NormStats.load(path)
        except StatsFileError as exc:
            raise StartupError(f"stats_server: refusing to serve: {exc}") from exc
        implausible = stats_problems(self.stats)  # (the policy node checks them against its embodiment too)
        if implausible.refused:
            raise StartupError(f"stats_server: refusing to serve {path}: intact but implausible: {implausible.summary()}")
        self.path = str(Path(path).resolve())
        self.msg = norm_stats_msg(self.stats, self.get_clock().now().to_msg(), self.path)
        self.recorder = self.open_recorder(record_dir, "stats_server", {
            "kind": "stats_server", "fingerprint": self.stats.fingerprint, "stats_file": self.path})
        self.diagnostics = Diagnostics(self, self.recorder)
        self.create_timer(1.0, self._diagnose)
        self.get_logger().info(f"verified {self.stats.fingerprint} ({self.stats.protocol}) in {self.path}")

    def activate(self) -> None:
        """Advertise and publish (latched); deactivate destroys both (ManagedNode), so nothing is served then."""
        publisher = self.create_publisher(NormStatsMsg, NORM_STATS_TOPIC, qos.LATCHED)
        self.create_service(GetNormStats, NORM_STATS_SERVICE, self._serve)
        self.recorder.publish(publisher, NORM_STATS_TOPIC, self.msg)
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
        message = f"serving {self.stats.protocol}" if self.active else f"inactive: verified {self.stats.protocol}, not serving"
        self.diagnostics.publish(diagnostic_status(
            "stats_server", self.stats.fingerprint, DiagnosticStatus.OK, message,
            {"fingerprint": self.stats.fingerprint, "stats_file": self.path, "lifecycle_state": self.state_label}))


def main(args=None) -> int:
    return run_node(StatsServer, args if args is not None else sys.argv,
                    help_text=lambda: node_help("stats_server", __doc__, STATS_SERVER_PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
