"""calibrate: records FAN calibration trajectories to MCAP, reports checklist and range coverage live, and freezes
q(C) into a stats file.

Subscribes `teleop/action` (fan_ros_msgs/HybridAction, physical units) and `left|right/joint_states_single`
(sensor_msgs/JointState). Publishes `calibrate/checklist` (std_msgs/String, one JSON event per start, mark and
stop) and `diagnostics` once a second (checklist items covered / required, per-joint share of the range covered,
per-dim intervals so far, and the open trajectory's recording quality: actions lagged behind the commands, the
robot/command time progress, each arm's joint-state rate and longest gap; WARN while it lags). Services:

- `calibrate/start_trajectory` (std_srvs/Trigger): open `<bag_root>/<session>/trajectory_NN.mcap` and record
  the action, the joint states and the checklist events into it (flushed every 0.5 s, so a kill -9 loses at
  most about a second; `fan_ros bag recover` restores the rest);
- `calibrate/stop_trajectory` (std_srvs/Trigger): close it (its metadata then lists the items marked during it);
- `calibrate/mark_item` (fan_ros_msgs/MarkChecklistItem): the open trajectory covers this checklist item;
- `calibrate/freeze` (fan_ros_msgs/FreezeStats): close any open trajectory, refuse while required items are
  missing or while more than 0.5% of the session's actions were recorded with the robot lagging behind the
  commands (fan_ros.calibration.quality; both unless `force`, which the provenance records), compute q(C) over the session folder exactly as `fan_ros stats compute` does, and
  write `<stats_dir>/<name>.json` with the checklist coverage in its provenance. An existing file is never
  touched: that name is refused.

Restarted with the session of an earlier run (e.g. after a crash), it continues the numbering and restores the
checklist and coverage from the session's complete bags.
"""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import sys
import time
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticStatus
from fan_ros_msgs.msg import HybridAction
from fan_ros_msgs.srv import FreezeStats, MarkChecklistItem
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from ..calibration.checklist import Checklist
from ..calibration.parameters import calibrate_parameters
from ..calibration.session import CalibrationSession, now_iso, plain_name, stats_name_problem
from ..config import load_embodiment, read_yaml
from ..core.errors import FanError
from ..core.interfaces import (BAG_METADATA_NAME, CALIBRATE_FREEZE_SERVICE, CALIBRATE_MARK_SERVICE, CALIBRATE_START_SERVICE,
                               CALIBRATE_STOP_SERVICE, CHECKLIST_TOPIC, TELEOP_ACTION_TOPIC, joint_states_topic)
from ..ros import qos
from ..ros.conversions import diagnostic_status, hybrid_action_values, stamp_ns
from ..ros.endpoints import Diagnostics, subscribe_joint_states
from ..ros.errors import StartupError
from ..ros.params import declare_table
from ..ros.recorder import NodeRecorder
from ..ros.run import node_help, run_node


class Calibrate(Node):
    def __init__(self) -> None:
        super().__init__("calibrate")
        a = declare_table(self, calibrate_parameters(_dt.datetime.now().strftime("%Y%m%d-%H%M%S")))
        if not plain_name(a["session"]):
            raise StartupError(f"calibrate: session {a['session']!r} must be a plain name (letters, digits, _ . -)")
        self.stats_dir = Path(a["stats_dir"])
        try:
            self.embodiment = load_embodiment(a["embodiment"])
            checklist = Checklist.from_mapping(read_yaml(a["checklist"]), str(a["checklist"]))
            self.session = CalibrationSession(a["session"], a["bag_root"], checklist, a["checklist"], self.embodiment,
                                              warn=self.get_logger().warning)
        except (FileNotFoundError, FanError) as exc:
            raise StartupError(f"calibrate: {exc}") from exc
        self.recorder: NodeRecorder | None = None  # the open trajectory's
        self.last_state = time.monotonic()
        self.events = self.create_publisher(String, CHECKLIST_TOPIC, qos.EVENTS)
        self.diagnostics = Diagnostics(self)  # (its bag is a trajectory's: the calibration data only)
        self.create_subscription(HybridAction, TELEOP_ACTION_TOPIC, self._on_action, qos.ACTION)
        driver = subscribe_joint_states(self, self.embodiment, self._on_state, 5.0, qos.RECORDED_STATE, driver=a["driver"])
        self.session.driver_joint_names = driver.names_for(self.embodiment.arm_joint_names)
        self.create_service(Trigger, CALIBRATE_START_SERVICE, self._start)
        self.create_service(Trigger, CALIBRATE_STOP_SERVICE, self._stop)
        self.create_service(MarkChecklistItem, CALIBRATE_MARK_SERVICE, self._mark)
        self.create_service(FreezeStats, CALIBRATE_FREEZE_SERVICE, self._freeze)
        self.create_timer(1.0, self._diagnose)
        self.get_logger().info(self.session.summary())

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # -- inputs ---------------------------------------------------------------------------------------------
    def _on_action(self, msg: HybridAction) -> None:
        if self.recorder is None:
            return
        try:
            values = hybrid_action_values(msg, self.embodiment.names, TELEOP_ACTION_TOPIC, physical=True)
        except FanError as exc:
            self.get_logger().error(f"{TELEOP_ACTION_TOPIC}: {exc}; not recorded", throttle_duration_sec=5.0)
            return
        if self._record(TELEOP_ACTION_TOPIC, msg):
            self.session.add_action(values, stamp_ns(msg.header.stamp) / 1e9)

    def _on_state(self, arm: str, position, msg: JointState) -> None:
        if self.recorder is not None and self._record(joint_states_topic(arm), msg):
            self.last_state = time.monotonic()
            self.session.add_state(arm, position, stamp_ns(msg.header.stamp) / 1e9)

    def _record(self, topic: str, msg) -> bool:
        """Record `msg` in the open trajectory. A bag that cannot be written (a full disk) aborts the trajectory
        and the node goes on; the operator sees why on the log, `calibrate: recording` and the events."""
        self.recorder.record(topic, msg)
        if not self.recorder.problem:
            return True
        traj, problem = self.session.open, self.recorder.problem
        self.recorder.close()
        self.recorder = None
        self._event("abort", trajectory=traj.index, why=problem)
        self.get_logger().error(self.session.abort(problem))
        return False

    def _event(self, event: str, **fields) -> None:
        msg = String(data=json.dumps({"event": event, "session": self.session.name, **fields, "wall_time": now_iso()}))
        with contextlib.suppress(Exception):  # at shutdown the context is gone; the bag still gets the event
            self.events.publish(msg)
        if self.recorder is not None:
            self.recorder.record(CHECKLIST_TOPIC, msg)

    # -- services -------------------------------------------------------------------------------------------
    def _start(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            traj = self.session.next_trajectory(self._now_ns())
            self.recorder = NodeRecorder(self, traj.path, traj.metadata, flush_interval_s=0.5)
        except FanError as exc:
            response.success, response.message = False, str(exc)
            return response
        self.session.opened(traj)
        self.last_state = time.monotonic()
        self._event("start", trajectory=traj.index, path=str(traj.path))
        self.get_logger().info(f"recording trajectory {traj.index} to {traj.path}")
        response.success, response.message = True, f"recording trajectory {traj.index} to {traj.path}"
        return response

    def _close_open(self, why: str) -> str:
        traj, now = self.session.open, self._now_ns()
        self._event("stop", trajectory=traj.index, items=list(traj.items), duration_s=self.session.elapsed_s(now), why=why)
        final, summary = self.session.close(now)
        # a second `fan_ros` record: readers take the last one; a crashed bag keeps the first (kind, session, index)
        self.recorder.add_metadata(BAG_METADATA_NAME, final)
        self.recorder.close()
        summary += self.session.unwritten(traj, self.recorder.problem)  # (the footer may not fit a full disk)
        self.recorder = None
        self.get_logger().info(f"closed {summary} ({why})")
        return summary

    def _stop(self, _request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.session.open is None:
            response.success, response.message = False, "no trajectory is open"
            return response
        response.success, response.message = True, self._close_open("stop_trajectory")
        return response

    def _mark(self, request: MarkChecklistItem.Request, response: MarkChecklistItem.Response) -> MarkChecklistItem.Response:
        outcome = self.session.mark(request.item, self._now_ns())
        if outcome.success:
            last = self.session.progress.marks(request.item.strip())[-1]
            self._event("mark", trajectory=last.trajectory, item=request.item.strip(), time_s=last.time_s)
        response.success, response.message = outcome.success, outcome.message
        return response

    def _freeze(self, request: FreezeStats.Request, response: FreezeStats.Response) -> FreezeStats.Response:
        problem = stats_name_problem(request.name)
        if problem:
            response.success, response.stats_file, response.fingerprint, response.message = False, "", "", problem
            return response
        if self.session.open is not None:
            self._close_open("freeze")
        outcome = self.session.freeze(request.name, self.stats_dir, force=request.force)
        response.success, response.message = outcome.success, outcome.message
        response.stats_file, response.fingerprint = outcome.stats_file, outcome.fingerprint
        if outcome.success:
            self.get_logger().info(outcome.message)
        else:  # (rclpy ties a severity to each logging call site)
            self.get_logger().error(outcome.message)
        return response

    # -- diagnostics ----------------------------------------------------------------------------------------
    def _diagnose(self) -> None:
        reports = self.session.reports(self._now_ns(), time.monotonic() - self.last_state)
        self.diagnostics.publish(*(diagnostic_status(name, self.session.name, DiagnosticStatus.OK if ok else DiagnosticStatus.WARN,
                                                     message, values) for name, ok, message, values in reports))

    def close(self) -> None:
        if self.session.open is not None:
            self._close_open("shutdown")


def main(args=None) -> int:
    return run_node(Calibrate, args if args is not None else sys.argv,
                    help_text=lambda: node_help("calibrate", __doc__, calibrate_parameters("<date>-<time>")))


if __name__ == "__main__":
    sys.exit(main())
