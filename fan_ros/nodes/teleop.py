"""teleop: command sources for a calibrating operator; publishes what a leader arm would.

Publishes per-arm joint-position commands `left|right/joint_ctrl_single` (sensor_msgs/JointState: joint1..joint6,
gripper [m]) and `teleop/action` (fan_ros_msgs/HybridAction, physical units: delta joint = command - latest
measured joint position from `left|right/joint_states_single`, gripper = the commanded opening; stamped with
that measurement's stamp, the older arm's). It commands
nothing before both arms have reported a joint state, and while a joint state is older than `stale_s` it holds:
it re-sends the measured position (no action) and pauses its source.

Sources (parameter `source`):
  scripted  the 8 calibration trajectories of fan_ros.calibration.routine, played at `rate_hz` after a smooth
            approach from the measured position. Single-arm trajectories keep the left arm still at home and
            clamp the left seven action dims to zero. With `drive_calibration:=true` it calls calibrate's
            `calibrate/start_trajectory`, `calibrate/mark_item` (each checklist item when the trajectory has
            done it) and `calibrate/stop_trajectory` around each trajectory, then `calibrate/freeze` (name
            `freeze_name`, `force_freeze`), and exits (0 when the freeze succeeded) if `exit_when_done`.
  replay    the commands of a recorded bag (`bag`): its `left|right/joint_ctrl_single` when present, otherwise
            its `teleop/action` (applied to the measured position), at their recorded times / `replay_speed`.
  keyboard  terminal teleop (needs stdin to be a TTY; otherwise the node says so and exits 1). Keys:
              1-6   select joint1..joint6 of the selected arm      a   switch arm (left <-> right)
              + =   selected joint up by `key_step` rad           - _ selected joint down
              o     open the selected arm's gripper               c   close it
              h     both arms to the rest pose (smoothly)         space  hold: target = measured position
              ?     this help                                     q   quit
            The command moves towards the target by at most the embodiment's max_joint_delta_per_step per tick.

Clock: on a robot (use_sim_time false) it ticks on a wall-clock timer at the command rate. With
`use_sim_time:=true` it ticks on the joint states instead: once every arm has reported the state stamped at a
command period's boundary, it answers with commands stamped like that state, and judges staleness on the stamps.
Against a lockstep simulator (sim_bridge `lockstep:=true`) a busy machine then only changes the wall time: every
command is computed from the state at its period's start, the same in every run. While the scripted source waits
for calibrate's answer it sends nothing, so simulated time stands still (a wall-clock poll picks up the answer).

    teleop --ros-args -p source:=scripted -p drive_calibration:=true -p freeze_name:=my_cal
    teleop --ros-args -p source:=replay -p bag:=bags/calibration/sample/trajectory_00.mcap
    teleop --ros-args -p source:=keyboard
"""

from __future__ import annotations

import datetime as _dt
import sys
import time
from dataclasses import asdict

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock, ClockType
from fan_ros_msgs.srv import FreezeStats, MarkChecklistItem
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ..config import load_embodiment
from ..core.errors import FanError
from ..core.interfaces import TELEOP_ACTION_TOPIC, joint_states_topic
from ..core.pacing import TickPacer
from ..ros.conversions import diagnostic_status, stamp_ns, stamp_of
from ..ros.endpoints import ActionPublisher, ArmCommands, Diagnostics, subscribe_joint_states
from ..ros.errors import StartupError
from ..ros.params import declare_table
from ..ros.recorder import node_recorder
from ..ros.run import node_help, run_node
from ..teleop import Finished, Freeze, MarkItem, StartTrajectory, StopTrajectory
from ..teleop.loop import TeleopLoop
from ..teleop.parameters import command_rate_hz, parameter_problems, source_from_parameters, teleop_parameters

#: The service type behind each request of the scripted source; the requests' fields are the services' fields.
SERVICE_TYPES = {StartTrajectory: Trigger, StopTrajectory: Trigger, MarkItem: MarkChecklistItem, Freeze: FreezeStats}


class CalibrateClients:
    """calibrate's services over rclpy clients: the scripted source's CalibratePort."""

    def __init__(self, node: Node) -> None:
        self.clients = {request.service: node.create_client(srv, request.service) for request, srv in SERVICE_TYPES.items()}

    def ready(self, service: str) -> bool:
        return self.clients[service].service_is_ready()

    def call(self, request):
        return self.clients[request.service].call_async(SERVICE_TYPES[type(request)].Request(**asdict(request)))


class Teleop(Node):
    def __init__(self) -> None:
        super().__init__("teleop")
        a = declare_table(self, teleop_parameters("calibration_" + _dt.datetime.now().strftime("%Y%m%d_%H%M%S")))
        for name, problem in parameter_problems(a).items():
            raise StartupError(f"teleop: parameter '{name}' {problem}")
        try:
            self.emb = load_embodiment(a["embodiment"])
            source = source_from_parameters(a, self.emb, log=self.get_logger(), calibrate=CalibrateClients(self))
        except (FileNotFoundError, FanError) as exc:
            raise StartupError(f"teleop: {exc}") from exc
        if a["source"] == "replay":
            self.get_logger().info(f"replaying {source.description}")
        self.kind, self.exit_when_done = a["source"], a["exit_when_done"]
        self.loop = TeleopLoop(self.emb, source, a["stale_s"])
        self.exit_code = 0
        driver = subscribe_joint_states(self, self.emb, self._on_state, log_every_s=5.0, driver=a["driver"])
        self.recorder = node_recorder(self, a["record_dir"], "teleop.mcap", {"kind": "teleop", "source": self.kind,
                                      "driver_joint_names": list(driver.names_for(self.emb.arm_joint_names))})
        self.commands = ArmCommands(self, self.emb, self.recorder, speed_percent=a["speed_percent"],
                                    gripper_effort=a["gripper_effort"], driver=driver)
        self.actions = ActionPublisher(self, TELEOP_ACTION_TOPIC, self.emb.names, self.recorder)
        self.diagnostics = Diagnostics(self, self.recorder)
        rate = command_rate_hz(a, self.emb)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        # ticking on the joint states (sim time): their stamps, per arm, and the one the current tick answers
        self.pacer = TickPacer(rate) if self.get_parameter("use_sim_time").value else None
        self.stamps: dict[str, int] = {}
        self.tick_ns = 0
        if self.pacer is None:  # replay republishes at its recorded times: tick fast enough for a 200 Hz driver's
            self.create_timer(1.0 / (max(rate, 100.0) if self.kind == "replay" else rate), self._tick)
        else:  # while the source waits for an answer, nothing is sent and sim time stands still: poll for it
            self.create_timer(1.0 / rate, lambda: self.loop.source.waiting and self._tick(), clock=steady)
        self.create_timer(1.0, self._diagnose, clock=steady)
        self.get_logger().info(f"source {self.kind}; waiting for joint states on "
                               + ", ".join(joint_states_topic(a) for a in self.emb.arms))

    def _on_state(self, arm: str, position, msg: JointState) -> None:
        self.recorder.record(joint_states_topic(arm), msg)
        self.stamps[arm] = stamp_ns(msg.header.stamp)
        if self.pacer is None:
            self.loop.joint_state(arm, position, time.monotonic())
            return
        self.loop.joint_state(arm, position, self.stamps[arm] / 1e9)
        # a tick once every arm has reported the boundary's state (their order of arrival is not fixed)
        clock = self.get_clock().now().nanoseconds / 1e9
        if len(self.stamps) == len(self.emb.arms) and self.pacer.due(min(self.stamps.values()) / 1e9, clock):
            self.tick_ns = min(self.stamps.values())
            self._tick()

    def _tick(self) -> None:
        paced = self.pacer is not None
        step = self.loop.tick(time.monotonic(), self.tick_ns / 1e9 if paced else None)
        if step.waiting:
            self.get_logger().info(f"waiting for joint states of {', '.join(step.waiting)} (commanding nothing yet)",
                                   throttle_duration_sec=5.0)
        if step.started_holding:
            self.get_logger().warning(f"joint states of {', '.join(step.started_holding)} older than "
                                      f"{self.loop.stale_s} s: holding the measured position")
        if step.resumed:
            self.get_logger().info("joint states are back: resuming")
        # on the joint states, a tick's commands carry the stamp of the state they answer; the action always does
        # (HybridAction: deltas against the position measured at its stamp; the oldest arm's), which is how
        # calibrate tells a robot that lags behind the commands (fan_ros.calibration.quality)
        stamp = stamp_of(self.tick_ns) if paced else self.get_clock().now().to_msg()
        measured = stamp_of(self.tick_ns if paced else min(self.stamps.values(), default=0))
        for command in () if paced and self.loop.source.waiting else step.commands:
            self.commands.publish(command.positions, command.arms, stamp)
            if command.action is not None:
                self.actions.publish(command.action, stamp=measured)
        if step.finished:
            self._finish(step.finished)

    def _finish(self, finished: Finished) -> None:
        """Exit with the source's code if it failed or `exit_when_done`, right away if the operator quit; else hold."""
        if finished.quit:
            rclpy.try_shutdown(context=self.context)
            return
        if finished.code == 0:
            self.get_logger().info(finished.message)
        else:  # (rclpy ties a severity to each logging call site)
            self.get_logger().error(finished.message)
        if self.exit_when_done or finished.code != 0:
            self.exit_code = finished.code
            # reliable publishers hand messages to DDS asynchronously: wait (briefly) until every subscriber has
            # acknowledged the last commands and actions, so exiting right after the final one loses nothing
            self.commands.wait_for_all_acked(1.0)
            self.actions.wait_for_all_acked(1.0)
            rclpy.try_shutdown(context=self.context)

    def _diagnose(self) -> None:
        ok, message, values = self.loop.report(time.monotonic() if self.pacer is None else max(self.stamps.values(), default=0) / 1e9)
        level = DiagnosticStatus.OK if ok else DiagnosticStatus.WARN
        self.diagnostics.publish(diagnostic_status("teleop", self.kind, level, message, {"source": self.kind, **values}))

    def close(self) -> None:
        self.loop.source.close()
        self.recorder.close()


def main(args=None) -> int:
    return run_node(Teleop, args if args is not None else sys.argv,
                    help_text=lambda: node_help("teleop", __doc__, teleop_parameters("calibration_<date>_<time>")))


if __name__ == "__main__":
    sys.exit(main())
