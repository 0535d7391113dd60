"""policy: at a fixed rate, state -> normalize -> policy -> denormalize -> safe per-arm joint commands.

It acts only under the coordinate system its policy was trained in: the statistics come from the stats
server (`fan/get_norm_stats`, or the latched `fan/norm_stats`) or a file, and when their fingerprint differs
from the checkpoint's (backend torch) or from the one the policy server's metadata states (backend openpi),
or there are none, the node refuses and holds. A checkpoint whose observation has context features (object and
tool-centre-point poses, the episode phase: fan_ros.policy.context) gets them from perception: it subscribes to
perception/<object>/pose and <arm>/tcp_pose (geometry_msgs/PoseStamped in frame "world") for the objects its
observation spec names, and the phase counts from the first tick it acts (`~/reset_episode` starts a new
episode). It also holds (re-commands the measured position) when joint states, cameras or perception go stale, the policy output is not finite, or the policy server is away (it reconnects with
backoff; the network call never blocks the control loop, fan_ros.policy.remote); every hold has a reason on
`diagnostics`, with per-dim saturation, clamp counts, loop timing and the server connection.

With `lifecycle:=true` it starts unconfigured for a lifecycle manager: configure loads and verifies (a bad
checkpoint or stats file is refused, naming it), inactive it observes but commands nothing, activate acts,
deactivate stops commanding (the driver keeps its last target). By default it configures and activates at once.
"""

from __future__ import annotations

import sys
import time

from geometry_msgs.msg import PoseStamped
from rclpy.clock import Clock, ClockType
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger

from ..config import load_embodiment
from ..core.errors import FanError, StatsFileError
from ..core.interfaces import (NORM_STATS_SERVICE, NORM_STATS_TOPIC, NORMALIZED_ACTION_TOPIC, POLICY_ACTION_TOPIC,
                               RESET_EPISODE_SERVICE, camera_image_topic, joint_states_topic)
from ..core.stats_file import NormStats
from ..policy.observations import RobotObservations, TickPacer
from ..policy.parameters import POLICY_PARAMETERS, parameter_problems
from ..policy.runtime import PolicyRuntime, setup_from_parameters
from ..ros import qos
from ..ros.conversions import diagnostic_status, stamp_of
from ..ros.endpoints import ActionPublisher, ArmCommands, Diagnostics, subscribe_joint_states
from ..ros.errors import StartupError
from ..ros.lifecycle import ManagedNode
from ..ros.run import node_help, run_node
from ..ros.stats_client import StatsClient

WAITING = f"stats server not available (waiting for {NORM_STATS_TOPIC} or {NORM_STATS_SERVICE})"


class PolicyNode(ManagedNode):
    """A lifecycle node (fan_ros.ros.lifecycle): configure loads the embodiment, the policy (checkpoint or server)
    and a stats file, and subscribes; only an active node ticks, so an inactive one commands nothing."""

    def __init__(self) -> None:
        super().__init__("policy", POLICY_PARAMETERS, problems=parameter_problems)
        self.apply_live_changes({"control_rate_hz": self._set_control_rate, "stale_after_s": self._set_stale_after,
                                 "replan_every": self._set_replan_every})

    def configure(self) -> None:
        a = self.parameter_values()
        self.embodiment = load_embodiment(a["embodiment"])
        try:
            setup = setup_from_parameters(a, self.embodiment, self.get_logger().info)
        except FanError as exc:
            raise StartupError(f"policy: {exc}") from exc
        self.runner, expected, perceived = setup.runner, setup.expected, setup.perceived
        self.resources.callback(self.runner.close)
        self.runtime = PolicyRuntime(self.runner, self.embodiment, expected=expected, replan_every=a["replan_every"],
                                     single_arm=setup.single_arm, single_arm_from_server=setup.single_arm_from_server)
        self.runtime.waiting_for(WAITING)
        cameras = list(dict.fromkeys([c for c in a["cameras"] if c] + self.runner.cameras))
        self.observed = RobotObservations(self.embodiment.arms, cameras, a["stale_after_s"], perceived)
        self.pacer = TickPacer(a["control_rate_hz"])
        self.pacing_arm = self.embodiment.single_arm_active
        self.state_time = 0.0  # the stamp of the pacing arm's latest joint state; the episode phase counts on it
        self.last_tick_wall = time.monotonic()

        self.recorder = self.open_recorder(a["record_dir"], "policy", {
            "kind": "deployment", "backend": a["backend"], "checkpoint": str(a["checkpoint"]),
            "checkpoint_fingerprint": expected or "", "server_url": a["server_url"]})
        for camera in cameras:
            self.create_subscription(Image, camera_image_topic(camera), lambda m, c=camera: self._on_image(c, m), qos.IMAGE)
        if perceived is not None:
            for topic in perceived.topics:
                self.create_subscription(PoseStamped, topic, lambda m, t=topic: self._on_pose(t, m), qos.STATE)
            self.create_service(Trigger, RESET_EPISODE_SERVICE, self._reset_episode)
        driver = subscribe_joint_states(self, self.embodiment, self._on_state, on_invalid=self.observed.refuse, driver=a["driver"])
        # lifecycle publishers: even a tick that ran while inactive could not move the robot
        self.commands = ArmCommands(self, self.embodiment, self.recorder, speed_percent=a["speed_percent"],
                                    gripper_effort=a["gripper_effort"], driver=driver, managed=True)
        self.actions, self.normalized_actions = (ActionPublisher(self, topic, self.embodiment.names, self.recorder, managed=True)
                                                 for topic in (POLICY_ACTION_TOPIC, NORMALIZED_ACTION_TOPIC))
        self.diagnostics = Diagnostics(self, self.recorder)
        if a["stats_source"] == "file":
            try:
                self._accept(NormStats.load(a["stats_file"]), f"file {a['stats_file']}")
            except StatsFileError as exc:
                raise StartupError(f"policy: {exc}") from exc
        else:
            self.stats = StatsClient(self, accept=self._accept, refuse=lambda why: self.get_logger().error(self.runtime.refuse(why)),
                                     waiting=lambda: self.runtime.waiting_for(WAITING), accepted=lambda: self.runtime.has_stats,
                                     expected=expected or "", record=self.recorder.record)
        # A steady-clock watchdog ticks (and holds) when the joint states stop, so silence is noticed and held on
        # (rclpy timers on a ROS clock that is not running yet at startup may never fire; nothing depends on them).
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.watchdog = self.create_timer(self.pacer.period, self._watchdog, clock=self.steady)
        self.create_timer(1.0, self._diagnose, clock=self.steady)
        self.get_logger().info(f"policy up: {setup.description}; stats from {a['stats_source']}")

    def activate(self) -> None:  # (deactivate: ticks stop, so do the commands; the driver keeps the last one)
        self.runtime.new_episode()  # a chunk from before a deactivate is not carried on

    def _set_control_rate(self, hz: float) -> None:
        self.pacer = TickPacer(float(hz))
        self.destroy_timer(self.watchdog)  # (a timer keeps the period it was made with)
        self.watchdog = self.create_timer(self.pacer.period, self._watchdog, clock=self.steady)

    def _set_stale_after(self, seconds: float) -> None:
        self.observed.stale_after = float(seconds)  # (checked as at startup)

    def _set_replan_every(self, steps: int) -> None:
        self.runtime.replan_every = int(steps)

    def _accept(self, stats: NormStats, where: str) -> None:
        try:
            line = self.runtime.accept(stats, where)
        except Exception as exc:  # noqa: BLE001 - statistics that break the pipeline are refused, never fatal
            line = self.runtime.refuse(f"{where}: {type(exc).__name__}: {exc}")
        if line and self.runtime.has_stats:
            self.get_logger().info(line)
        elif line:  # (rclpy ties a severity to each logging call site)
            self.get_logger().error(line)

    # -- observations and the control loop ------------------------------------------------------------------
    def _on_state(self, arm: str, position, msg: JointState) -> None:
        """(Checked by name and value before it gets here: ros.endpoints.subscribe_joint_states.)"""
        self.observed.joint_state(arm, position, time.monotonic())
        self.recorder.record(joint_states_topic(arm), msg)
        if arm == self.pacing_arm:
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            clock = self.get_clock().now().nanoseconds / 1e9
            self.state_time = stamp if stamp > 0 else clock
            if self.pacer.due(self.state_time, clock):  # (stamps cannot drive the rate past the node's clock)
                self._tick()

    def _on_image(self, camera: str, msg: Image) -> None:
        if problem := self.observed.take_image(camera, msg, time.monotonic()):
            self.get_logger().error(f"{camera_image_topic(camera)}: {problem}; dropped", throttle_duration_sec=1.0)

    def _on_pose(self, topic: str, msg: PoseStamped) -> None:
        self.recorder.record(topic, msg)
        p, o = msg.pose.position, msg.pose.orientation
        if problem := self.observed.take_pose(topic, msg.header.frame_id, (p.x, p.y, p.z), (o.x, o.y, o.z, o.w), time.monotonic()):
            self.get_logger().error(problem, throttle_duration_sec=1.0)

    def _reset_episode(self, request, response):
        self.observed.perceived.episode_start = None
        self.runtime.new_episode()
        response.success, response.message = True, "the next acting tick starts a new episode (phase 0)"
        return response

    def _watchdog(self) -> None:
        """Hold when the joint states stopped (or never came). Only then: a tick between two joint states would
        execute the next step of the action chunk with no new observation and no time passed on the robot (a
        lockstep simulator waiting, a driver's hiccup), so the chunk would run ahead of the world."""
        now = time.monotonic()
        if now - self.last_tick_wall > 2 * self.pacer.period and self.observed.silent_arm(now) is not None:
            self._tick()

    def _tick(self) -> None:
        if not self.active:  # configured, not active: observe, never command
            return
        self.last_tick_wall = time.monotonic()
        measured, stale = self.observed.measured(self.last_tick_wall)
        perceived = self.observed.perceived
        decision = self.runtime.tick(measured, stale, images=self.observed.frames,
                                     context=lambda: perceived.row(self.state_time) if perceived is not None else None)
        if decision.new_hold:
            self.get_logger().warn(f"holding: {decision.hold}")
        if decision.started_acting:
            self.get_logger().info(f"acting under {self.runtime.fingerprint}")
        # one stamp joins a tick's messages; under sim time before the first /clock, the joint state's own
        now = self.get_clock().now()
        stamp = now.to_msg() if now.nanoseconds > 0 else stamp_of(int(self.state_time * 1e9))
        if decision.targets is not None:
            self.commands.publish(decision.targets, stamp=stamp)
        if decision.acting:
            fingerprint = self.runtime.fingerprint
            self.actions.publish(decision.command.action, fingerprint=fingerprint, stamp=stamp)
            self.normalized_actions.publish(decision.normalized, normalized=True, fingerprint=fingerprint, stamp=stamp)

    def _diagnose(self) -> None:
        inactive = None if self.active else self.observed.measured(time.monotonic())[1]
        level, message, values = self.runtime.report(inactive=inactive)
        values["inputs_refused"] = self.observed.refused_count  # (dropped joint states, frames, poses)
        values["lifecycle_state"] = self.state_label
        self.diagnostics.publish(diagnostic_status("policy", self.runtime.fingerprint, bytes([level]), message, values))


def main(args=None) -> int:
    return run_node(PolicyNode, args if args is not None else sys.argv,
                    help_text=lambda: node_help("policy", __doc__, POLICY_PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
