"""The `sim_bridge` node: the simulated PiPER-X pair behind the real driver's per-arm interface.

Publishes (relative names, so namespaces and remaps work):
  left/joint_states_single, right/joint_states_single  sensor_msgs/JointState joint1..6 + gripper (m), every
                                                       physics step at state_rate_hz = 200 (sim time)
  /clock                                               rosgraph_msgs/Clock, every physics step
  cam_{front,head,left_wrist,right_wrist}/color/image_raw, .../color/camera_info   rgb8 at camera_rate_hz (the
                                                       namespaces in `cameras`)
  perception/<object>/pose                             geometry_msgs/PoseStamped in frame "world", each object
                                                       of the scene (sim_bridge.scenes.observed_objects) at
                                                       perception_rate_hz: what a perception stack would publish
  left/tcp_pose, right/tcp_pose                        geometry_msgs/PoseStamped in frame "world", the arms'
                                                       tool centre points (a driver's end_pose, in the world
                                                       frame) just before every joint state, when
                                                       perception_rate_hz > 0
  diagnostics                                          diagnostic_msgs/DiagnosticArray, every second of sim time
  sim/score                                            std_msgs/Float64 (reliable, latched), with `task` set: the
                                                       task's running rubric score [0, 100], every second of sim
                                                       time and once more at shutdown
Subscribes left/joint_ctrl_single, right/joint_ctrl_single (sensor_msgs/JointState). Positions are mapped by
name (joint1..joint6, gripper; a command may name a subset, the rest keep their targets); a message with
unknown or duplicate names, names and positions of different lengths, or a non-finite position is rejected
with an error and the previous target kept. Targets are clamped to the joint limits and every clamp is
counted on diagnostics. velocity[] and effort[] (the real driver's speed percent and gripper force) are
ignored. Every stamp is sim time: 5 ms per physics step since the last reset.

Free running (lockstep false): the sim advances at real_time_factor x wall time (0 = as fast as possible);
commands take effect at the next physics step after they arrive.

Lockstep (deterministic runs): the sim stays at t = 0, publishing nothing, until every arm in active_arms
has a subscriber on its joint_states_single and a publisher on its joint_ctrl_single (then 0.25 s more for
discovery to settle; it logs what it waits for), however long that takes; commands that arrive before
that set targets but release nothing. Control boundaries
t_k (k = 0, 1, ...) fall on the physics steps ceil(k * 200 / control_rate_hz). At each t_k the bridge
publishes /clock, both arms' joint states and the images due at that instant, then holds. Commands that arrive while it holds are applied at once (the newest
per arm wins). It advances through the next control period (to t_{k+1}) as soon as every arm in active_arms
has sent a valid command stamped later than t_{k-1} (a command with a zero stamp counts when it arrives
during the hold), or when lockstep_timeout_s of wall time have passed since the hold began (counted as
`lockstep_timeouts` on diagnostics; 0 waits forever). With real_time_factor > 0 a period also lasts at least
its share of wall time. Runs are bitwise reproducible when every period is released by exactly one command per
active arm (answer the state stamped t_k with a command stamped t_k) and none by the timeout.

task (non-empty, one of sim_bridge.tasks.TASKS): the world is reset with that task from `seed` (the task picks its
scene), and its stepwise rubric is updated at every control boundary (control_rate_hz), in either mode.

record_dir (non-empty): records everything the node publishes and receives, log time = sim time, into
record_dir/sim_bridge.mcap (joint states, commands, /clock, diagnostics) and record_dir/sim_bridge_images.mcap
(images and camera_info), both flushed at least twice a second.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState
from std_msgs.msg import Float64

from fan_ros.core.errors import FanError
from fan_ros.core.interfaces import (CLOCK_TOPIC, PERCEPTION_FRAME, SCORE_TOPIC, joint_command_topic,
                                     joint_states_topic, object_pose_topic, tcp_pose_topic)
from fan_ros.ros.run import node_help, run_node
from fan_ros.ros import qos
from fan_ros.ros.conversions import diagnostic_status, stamp_ns, stamp_of, typename_of
from fan_ros.ros.endpoints import Diagnostics
from fan_ros.ros.params import declare_table
from fan_ros.ros.recorder import NodeRecorder

from .bridge_parameters import BRIDGE_PARAMETERS, check_bridge_parameters
from .commands import ArmCommandCounters, clamped_joints, targets_from_command
from .scenes import DEFAULT_SCENE, observed_objects
from .schedule import Schedule
from .tasks import get_task
from .world import ARMS, CAMERAS, JOINT_NAMES, PHYSICS_HZ, BimanualWorld, camera_namespace

__all__ = ["SimBridgeNode", "main", "Schedule"]

#: Lockstep waits this long (wall seconds) after its peers appear before it publishes t = 0, so that
#: discovery has settled on both sides.
LOCKSTEP_SETTLE_S = 0.25
#: Diagnostics are published every this many physics steps (1 s of sim time).
DIAGNOSTICS_STEPS = PHYSICS_HZ
_JOINT_STATE_TYPE = typename_of(JointState)
_IMAGE_TYPE = typename_of(Image)
_CAMERA_INFO_TYPE = typename_of(CameraInfo)
_CLOCK_TYPE = typename_of(Clock)
_SCORE_TYPE = typename_of(Float64)
_POSE_TYPE = typename_of(PoseStamped)
_LEVELS = {"ok": DiagnosticStatus.OK, "warn": DiagnosticStatus.WARN, "error": DiagnosticStatus.ERROR}


class SimBridgeNode(Node):
    """Steps the PyBullet world, publishes what the real PiPER driver and RealSense cameras would."""

    def __init__(self, **node_kwargs) -> None:
        # node_kwargs (context, parameter_overrides, ...) go to rclpy's Node, for in-process use and tests
        super().__init__("sim_bridge", **node_kwargs)
        d = check_bridge_parameters(declare_table(self, BRIDGE_PARAMETERS))
        self.task = get_task(d["task"]) if d["task"] else None
        if self.task is not None and d["scene"] != self.task.scene:
            if d["scene"] != DEFAULT_SCENE:
                self.get_logger().warning(f"task {self.task.name!r} uses scene {self.task.scene!r}; "
                                          f"ignoring scene={d['scene']!r}")
            d["scene"] = self.task.scene
        self.world = BimanualWorld(d["seed"], d["scene"], camera_width=d["camera_width"],
                                   camera_height=d["camera_height"], renderer=d["renderer"])
        try:
            if self.task is not None:
                self.task.reset(self.world, d["seed"])
            self._setup(d)
        except BaseException:
            self.world.close()
            raise

    # -- set-up ---------------------------------------------------------------------------------------------
    def _setup(self, d: dict) -> None:
        self.rtf = float(d["real_time_factor"])
        self.lockstep = bool(d["lockstep"])
        self.lockstep_timeout_s = float(d["lockstep_timeout_s"])
        self.active_arms = tuple(d["active_arms"])
        self.control_rate_hz = float(d["control_rate_hz"])
        self._state_schedule = Schedule(d["state_rate_hz"])
        self._control_schedule = Schedule(self.control_rate_hz)
        self._camera_schedule = Schedule(d["camera_rate_hz"]) if d["camera_rate_hz"] > 0 and d["cameras"] else None
        self._perception_schedule = Schedule(d["perception_rate_hz"]) if d["perception_rate_hz"] > 0 else None
        # objects at the perception rate; the tcp poses (the driver's forward kinematics) with every joint state
        self._object_pubs: dict[str, tuple[str, object]] = {}
        self._tcp_pubs: dict[str, tuple[str, object]] = {}
        if self._perception_schedule is not None:
            for key, topic, pubs in ([(n, object_pose_topic(n), self._object_pubs) for n in observed_objects(d["scene"])]
                                     + [(arm, tcp_pose_topic(arm), self._tcp_pubs) for arm in ARMS]):
                pubs[key] = (topic, self.create_publisher(PoseStamped, topic, qos.STATE))
        self._state_pubs = {arm: self.create_publisher(JointState, joint_states_topic(arm), qos.RECORDED_STATE)
                            for arm in ARMS}
        self._clock_pub = self.create_publisher(Clock, CLOCK_TOPIC, qos.CLOCK)
        self.rubric = self.task.rubric() if self.task is not None else None
        self._score_pub = (self.create_publisher(Float64, SCORE_TOPIC, qos.LATCHED)
                           if self.task is not None else None)
        self._cameras: dict[str, tuple] = {}
        if self._camera_schedule is not None:
            for cam in (c for c in CAMERAS if camera_namespace(c) in d["cameras"]):
                base = f"{camera_namespace(cam)}/color"
                info = self._camera_info(cam)
                self._cameras[cam] = (self.create_publisher(Image, f"{base}/image_raw", qos.IMAGE),
                                      self.create_publisher(CameraInfo, f"{base}/camera_info", qos.IMAGE),
                                      f"{base}/image_raw", f"{base}/camera_info", info)
        self._counters = {arm: ArmCommandCounters() for arm in ARMS}
        for arm in ARMS:
            self.create_subscription(JointState, joint_command_topic(arm),
                                     lambda msg, arm=arm: self._on_command(arm, msg), qos.COMMAND)
        self.recorder: NodeRecorder | None = None
        self.image_recorder: NodeRecorder | None = None
        if d["record_dir"]:
            folder = Path(d["record_dir"])
            meta = {
                "kind": "sim_bridge", "node": self.get_fully_qualified_name(), "scene": d["scene"], "task": d["task"],
                "seed": int(d["seed"]), "lockstep": self.lockstep, "control_rate_hz": self.control_rate_hz,
                "real_time_factor": self.rtf, "physics_hz": PHYSICS_HZ, "state_rate_hz": d["state_rate_hz"],
                "camera_rate_hz": d["camera_rate_hz"], "camera_size": [d["camera_width"], d["camera_height"]],
                "renderer": self.world.renderer, "log_time": "sim time",
                "started_unix_time": f"{time.time():.3f}",
            }
            self.recorder = NodeRecorder(self, folder / "sim_bridge.mcap",
                                         {**meta, "stream": "low_rate", "companion": "sim_bridge_images.mcap"})
            if self._cameras:
                self.image_recorder = NodeRecorder(self, folder / "sim_bridge_images.mcap",
                                                   {**meta, "stream": "images", "companion": "sim_bridge.mcap"})
        self._diagnostics = Diagnostics(self, self.recorder)
        # bookkeeping for pacing, lockstep and diagnostics
        self._lockstep_timeouts = 0
        self._overruns = 0
        self._camera_frames = 0
        self._window_wall = time.monotonic()
        self._window_steps = 0
        self._wall0 = time.monotonic()
        self._hold_since = time.monotonic()
        self._period_started = -math.inf
        self._released: set[str] = set()
        self._hold_timed_out = False
        self._previous_boundary_ns = -1  # t_{k-1}; -1 before the first boundary
        self._control_schedule.due(0)
        # Lockstep starts (publishes t = 0 and holds) once its peers are connected; free running starts now.
        self._started = False
        self._peers_since: float | None = None
        if not self.lockstep:
            self._start()
        if self.lockstep:
            period = 0.002
        elif self.rtf > 0:
            period = max(0.001, 1.0 / (PHYSICS_HZ * self.rtf))
        else:
            period = 0.0
        self._tick_timer = self.create_timer(period, self._tick)
        self.get_logger().info(
            f"sim_bridge up: scene={d['scene']} task={d['task'] or '(none)'} seed={d['seed']} renderer={self.world.renderer}"
            f"{' (' + self.world.renderer_note + ')' if self.world.renderer_note else ''} "
            f"cameras={list(self._cameras) or 'off'} {d['camera_width']}x{d['camera_height']}@{d['camera_rate_hz']}Hz "
            f"lockstep={self.lockstep} real_time_factor={self.rtf} "
            f"record_dir={d['record_dir'] or '(not recording)'}")

    def _camera_info(self, cam: str) -> CameraInfo:
        k = self.world.intrinsics(cam)
        info = CameraInfo()
        info.header.frame_id = f"{camera_namespace(cam)}_color_optical_frame"
        info.width, info.height = k.width, k.height
        info.distortion_model = "plumb_bob"
        info.d = [0.0] * 5
        info.k = k.k
        info.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
        info.p = k.p
        return info

    # -- publishing -----------------------------------------------------------------------------------------
    def _publish(self, publisher, topic: str, typename: str, msg, recorder: NodeRecorder | None, t_ns: int) -> None:
        data = serialize_message(msg)
        publisher.publish(data)
        if recorder is not None:
            recorder.record_raw(topic, typename, data, t_ns)

    def _emit(self, n: int, boundary: bool = False) -> None:
        """Publish what is due at physics step n (sim time n x 5 ms)."""
        t_ns = self.world.sim_time_ns
        stamp = stamp_of(t_ns)
        rec = self.recorder
        self._publish(self._clock_pub, CLOCK_TOPIC, _CLOCK_TYPE, Clock(clock=stamp), rec, t_ns)
        # perception before the joint states: a node that acts on a joint state then has the poses of that instant
        if self._perception_schedule is not None and self._perception_schedule.due(n):
            objects = self.world.object_poses()
            for name, (topic, publisher) in self._object_pubs.items():
                self._publish_pose(publisher, topic, objects[name], stamp, t_ns)
        if self._state_schedule.due(n) or boundary:
            for arm, (topic, publisher) in self._tcp_pubs.items():
                self._publish_pose(publisher, topic, self.world.link_pose(arm, "tcp"), stamp, t_ns)
            for arm in ARMS:
                pos, vel, eff = self.world.joint_state(arm)
                msg = JointState()
                msg.header.stamp = stamp
                msg.name = list(JOINT_NAMES)
                msg.position, msg.velocity, msg.effort = pos.tolist(), vel.tolist(), eff.tolist()
                self._publish(self._state_pubs[arm], joint_states_topic(arm), _JOINT_STATE_TYPE, msg, rec, t_ns)
        if self._camera_schedule is not None and self._camera_schedule.due(n):
            self._publish_cameras(stamp, t_ns)
        if n % DIAGNOSTICS_STEPS == 0:
            self._publish_score(t_ns)
            self._publish_diagnostics(stamp, t_ns)

    def _publish_pose(self, publisher, topic: str, pose, stamp: Time, t_ns: int) -> None:
        position, quaternion = pose
        msg = PoseStamped()
        msg.header.stamp, msg.header.frame_id = stamp, PERCEPTION_FRAME
        msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = (float(v) for v in position)
        o = msg.pose.orientation
        o.x, o.y, o.z, o.w = (float(v) for v in quaternion)
        self._publish(publisher, topic, _POSE_TYPE, msg, self.recorder, t_ns)

    def _publish_cameras(self, stamp: Time, t_ns: int) -> None:
        rec = self.image_recorder
        for cam, (image_pub, info_pub, image_topic, info_topic, info) in self._cameras.items():
            rgb = self.world.render(cam)
            msg = Image()
            msg.header.stamp = stamp
            msg.header.frame_id = info.header.frame_id
            msg.height, msg.width = rgb.shape[0], rgb.shape[1]
            msg.encoding = "rgb8"
            msg.is_bigendian = 0
            msg.step = rgb.shape[1] * 3
            msg.data = rgb.tobytes()
            self._publish(image_pub, image_topic, _IMAGE_TYPE, msg, rec, t_ns)
            info.header.stamp = stamp
            self._publish(info_pub, info_topic, _CAMERA_INFO_TYPE, info, rec, t_ns)
        self._camera_frames += 1

    def _publish_score(self, t_ns: int) -> None:
        if self._score_pub is not None:
            self._publish(self._score_pub, SCORE_TOPIC, _SCORE_TYPE, Float64(data=self.rubric.score), self.recorder, t_ns)

    def _publish_diagnostics(self, stamp: Time, t_ns: int) -> None:
        now = time.monotonic()
        wall = now - self._window_wall
        steps = self.world.steps - self._window_steps
        measured_rtf = (steps / PHYSICS_HZ) / wall if wall > 0 and steps > 0 else 0.0
        self._window_wall, self._window_steps = now, self.world.steps
        statuses = []
        for arm in ARMS:
            c = self._counters[arm]
            level, text = c.status()  # the window's verdict; starts the next window
            targets = self.world.joint_targets(arm)
            statuses.append(diagnostic_status(
                f"sim_bridge: {arm} arm", f"sim_piper_x_{arm}", _LEVELS[level], text, {
                    "commands_received": c.received, "commands_rejected": c.rejected,
                    "commands_clamped": c.clamped_commands, "targets_clamped": c.clamped_values,
                    "last_clamped_joints": ",".join(c.last_clamped),
                    "targets": ",".join(f"{v:.6g}" for v in targets),
                }))
        statuses.append(diagnostic_status(
            "sim_bridge: world", "sim_bridge", DiagnosticStatus.OK, "ok", {
                "sim_time_s": f"{self.world.sim_time:.3f}", "steps": self.world.steps, "scene": self.world.scene,
                "seed": self.world.seed, "renderer": self.world.renderer, "camera_frames": self._camera_frames,
                "lockstep": self.lockstep, "lockstep_timeouts": self._lockstep_timeouts,
                "real_time_factor_measured": f"{measured_rtf:.3f}", "overruns": self._overruns,
            }))
        if self.task is not None:
            statuses.append(diagnostic_status(
                "sim_bridge: task", "sim_bridge", DiagnosticStatus.OK, f"{self.task.name}: {self.rubric.score:g}", {
                    "task": self.task.name, "score": f"{self.rubric.score:g}", "stages": self.rubric.summary(),
                    "horizon_s": f"{self.task.horizon_s:g}",
                }))
        self._diagnostics.publish(*statuses, stamp=stamp, log_time_ns=t_ns)

    # -- commands -------------------------------------------------------------------------------------------
    def _on_command(self, arm: str, msg: JointState) -> None:
        t_ns = self.world.sim_time_ns
        topic = joint_command_topic(arm)
        if self.recorder is not None:
            self.recorder.record_raw(topic, _JOINT_STATE_TYPE, serialize_message(msg), t_ns)
        c = self._counters[arm]
        c.received += 1
        try:
            targets = targets_from_command(list(msg.name), list(msg.position), self.world.joint_targets(arm))
            _, n_clamped = self.world.set_joint_targets(arm, targets)
        except (ValueError, FanError) as exc:  # the world's own checks, too
            c.refused(exc)
            self.get_logger().error(f"{topic}: command rejected ({exc}); keeping the previous target",
                                    throttle_duration_sec=1.0)
            return
        if n_clamped:
            c.clamped(n_clamped, clamped_joints(targets, self.world.limits))
        if self.lockstep:
            stamp = stamp_ns(msg.header.stamp)
            if stamp > self._previous_boundary_ns or stamp == 0:
                self._released.add(arm)
            self._tick()

    # -- stepping -------------------------------------------------------------------------------------------
    def _step(self, boundary_check: bool = False) -> bool:
        """One physics step and its publications; returns whether the new step is a control boundary."""
        self.world.step()
        n = self.world.steps
        boundary = self._control_schedule.due(n)
        if boundary and self.rubric is not None:
            self.rubric.update(self.task.observe(self.world))
        self._emit(n, boundary=boundary and self.lockstep)
        return boundary

    def _tick(self) -> None:
        if self.lockstep:
            self._lockstep_tick()
        else:
            self._free_tick()

    def _free_tick(self) -> None:
        if self.rtf == 0:
            while not self._step():  # one control period per tick, so commands interleave
                pass
            return
        now = time.monotonic()
        due = int((now - self._wall0) * self.rtf * PHYSICS_HZ) - self.world.steps
        if due > PHYSICS_HZ // 5:  # more than 0.2 s behind: drop the lag instead of sprinting
            self._overruns += 1
            self._wall0 = now - self.world.steps / (PHYSICS_HZ * self.rtf)
            due = 1
        for _ in range(min(due, 20)):
            self._step()

    def _start(self) -> None:
        self._started = True
        self._released.clear()  # commands before the start set targets but release nothing
        self._emit(0, boundary=True)  # the state at t = 0
        self._hold_since = self._wall0 = time.monotonic()

    def _peers_connected(self) -> bool:
        return all(self._state_pubs[arm].get_subscription_count() > 0
                   and self.count_publishers(self.resolve_topic_name(joint_command_topic(arm))) > 0
                   for arm in self.active_arms)

    def _lockstep_tick(self) -> None:
        now = time.monotonic()
        if not self._started:
            if not self._peers_connected():
                self._peers_since = None
                self.get_logger().info(
                    f"lockstep: waiting at t = 0 for a subscriber on joint_states_single and a publisher on "
                    f"joint_ctrl_single for each of {list(self.active_arms)}", throttle_duration_sec=5.0)
            elif self._peers_since is None:
                self._peers_since = now
            elif now - self._peers_since >= LOCKSTEP_SETTLE_S:
                self._start()
            return
        if not all(arm in self._released for arm in self.active_arms):
            if self.lockstep_timeout_s == 0 or now - self._hold_since < self.lockstep_timeout_s:
                return
            if self._hold_timed_out:
                return self._advance_period(now)
            self._hold_timed_out = True
            self._lockstep_timeouts += 1
            missing = [a for a in self.active_arms if a not in self._released]
            self.get_logger().warning(
                f"lockstep: no command from {missing} within {self.lockstep_timeout_s} s at sim time "
                f"{self.world.sim_time:.3f} s; advancing anyway (run no longer deterministic)",
                throttle_duration_sec=5.0)
        self._advance_period(now)

    def _advance_period(self, now: float) -> None:
        if self.rtf > 0 and now < self._period_started + 1.0 / (self.control_rate_hz * self.rtf):
            return  # released, but the period's share of wall time has not passed yet
        self._period_started = now
        self._previous_boundary_ns = self.world.sim_time_ns
        while not self._step():
            pass
        self._released.clear()
        self._hold_timed_out = False
        self._hold_since = time.monotonic()

    # -- life cycle -----------------------------------------------------------------------------------------
    def close(self) -> None:
        """Stop stepping, close the recordings (footer written) and the world; safe to call twice."""
        timer = getattr(self, "_tick_timer", None)
        if timer is not None:
            timer.cancel()
        if getattr(self, "_score_pub", None) is not None and not getattr(self, "_closed", False):
            self._final_score()
        self._closed = True
        for name in ("recorder", "image_recorder"):
            rec = getattr(self, name, None)
            if rec is not None:
                rec.close()
                setattr(self, name, None)
        world = getattr(self, "world", None)
        if world is not None:
            world.close()

    def _final_score(self) -> None:
        """Score the state the world ended in; publish (if the context is still up), record and log it."""
        self.rubric.update(self.task.observe(self.world))
        t_ns = self.world.sim_time_ns
        msg = Float64(data=self.rubric.score)
        if self.recorder is not None:
            self.recorder.record_raw(SCORE_TOPIC, _SCORE_TYPE, serialize_message(msg), t_ns)
        if self.context.ok():
            self._score_pub.publish(msg)
        self.get_logger().info(f"task {self.task.name}: final score {self.rubric.score:g} at sim time "
                               f"{self.world.sim_time:.2f} s ({self.rubric.summary()})")

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    # the final sim/score goes out from close(), after a signal too
    return run_node(SimBridgeNode, args if args is not None else sys.argv,
                    help_text=lambda: node_help("sim_bridge", __doc__, BRIDGE_PARAMETERS))


if __name__ == "__main__":
    sys.exit(main())
