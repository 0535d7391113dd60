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
"""

from __future__ import annotations

import sys
import time
from collections import deque
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from fan_ros_msgs.msg import HybridAction, NormStats as NormStatsMsg
from fan_ros_msgs.srv import GetNormStats
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState
from std_srvs.srv import Trigger

from ..config import load_embodiment, load_layout
from ..core.deploy import ActionPipeline, SafetyCounters
from ..core.errors import FanError, NonFiniteError, StatsFileError
from ..core.images import rgb_frame
from ..core.stats_file import NormStats
from ..policy.backends import make_backend
from ..policy.context import CONTEXT_LAYOUT, PerceivedContext
from ..policy.remote import LocalPolicy, RemotePolicy
from ..ros import qos
from ..ros.conversions import diagnostic_status, hybrid_action_msg, joint_positions, joint_state, norm_stats_from_msg
from ..ros.params import declare
from ..ros.recorder import NodeRecorder
from ._run import StartupError, run_node

OK, WARN, ERROR = DiagnosticStatus.OK, DiagnosticStatus.WARN, DiagnosticStatus.ERROR


class PolicyNode(Node):
    def __init__(self) -> None:
        super().__init__("policy")
        p = lambda *a, **k: declare(self, *a, **k)  # noqa: E731
        checkpoint = p("checkpoint", "", "Policy checkpoint folder (model.safetensors + metadata.json); backend torch", read_only=True)
        backend = p("backend", "torch", "Policy backend: torch (a checkpoint in this process) | openpi (a policy server "
                    "speaking openpi's websocket protocol: openpi's serve_policy or fan_ros serve)", read_only=True)
        server_url = p("server_url", "", "openpi: the policy server, ws://HOST:PORT", read_only=True)
        api_key = p("server_api_key", "", "openpi: the key `fan_ros serve --api-key` asks of clients on other machines "
                    "(never recorded)", read_only=True)
        normalization = p("normalization", "", "openpi, required: node (this node normalizes, the server is identity) | "
                          "server (physical values on the wire, the server normalizes with the frozen statistics)", read_only=True)
        layout = p("layout", "fan", "openpi: wire conventions, config/openpi/<name>_layout.yaml or a path: fan (FAN's own) | "
                   "aloha (openpi's ALOHA joint signs, gripper 0=open..1=closed, camera keys)", read_only=True)
        self.prompt = p("prompt", "", "openpi: the prompt sent with every observation (fan_ros serve: the task name)")
        reconnect_min = p("reconnect_min_s", 0.25, "openpi: first reconnect delay [s]; doubles per failed attempt", read_only=True)
        reconnect_max = p("reconnect_max_s", 5.0, "openpi: largest reconnect delay [s]", read_only=True)
        request_timeout = p("request_timeout_s", 2.0, "openpi: a reply later than this drops the connection (hold, reconnect) [s]",
                            read_only=True)
        self.stats_source = p("stats_source", "server", "Where the statistics come from: server | file", read_only=True)
        stats_file = p("stats_file", "", "Statistics file when stats_source is 'file'", read_only=True)
        rate = p("control_rate_hz", 30.0, "Control rate [Hz]: ticks follow the robot's joint states, one per period of "
                                           "the node clock (sim time under use_sim_time)")
        self.stale_after = p("stale_after_s", 0.2, "Joint states that stopped arriving this long ago [s, wall clock] make the node hold")
        self.replan_every = p("replan_every", 1, "Run the policy every N ticks, executing its action chunk in between")
        embodiment = p("embodiment", "piper_x_bimanual", "Embodiment name or YAML path", read_only=True)
        single_arm = p("single_arm", "auto", "auto (from the checkpoint, or the policy server's metadata 'single_arm') | "
                       "true | false: keep the left arm still")
        record_dir = p("record_dir", "", "Folder for this node's MCAP recording ('' = do not record)")
        cameras = p("cameras", [""], "Camera namespaces whose color/image_raw must be fresh to act (e.g. "
                    "['cam_head', 'cam_left_wrist']); [''] = none. A stale camera holds like a stale joint topic")
        task = p("task", "", "The task to perform, from the checkpoint's task vocabulary ('' = its first task)", read_only=True)
        objects = p("perception_objects", [""], "A checkpoint with context: the perceived objects in its slot order "
                    "([''] = the ones its observation spec names)", read_only=True)
        horizon_s = p("horizon_s", 0.0, "A checkpoint with context: the task's horizon [s], the phase's denominator "
                      "(0 = its observation spec's)", read_only=True)
        if backend not in ("torch", "openpi"):
            raise StartupError(f"policy: parameter 'backend' must be 'torch' or 'openpi', not {backend!r}")
        if backend == "torch" and not checkpoint:
            raise StartupError("policy: parameter 'checkpoint' is required with backend 'torch'")
        if backend == "openpi" and not server_url:
            raise StartupError("policy: parameter 'server_url' (ws://HOST:PORT) is required with backend 'openpi'")
        if backend == "openpi" and normalization not in ("node", "server"):
            raise StartupError("policy: parameter 'normalization' must be chosen explicitly with backend 'openpi': "
                               f"'node' or 'server', not {normalization!r}")
        if self.stats_source not in ("server", "file"):
            raise StartupError(f"policy: parameter 'stats_source' must be 'server' or 'file', not {self.stats_source!r}")
        if rate <= 0 or self.stale_after <= 0 or self.replan_every < 1:
            raise StartupError("policy: control_rate_hz and stale_after_s must be > 0 and replan_every >= 1")
        self.embodiment = load_embodiment(embodiment)
        if backend == "torch":
            try:
                self.runner = LocalPolicy(make_backend(backend, checkpoint=checkpoint))
            except (FanError, ValueError) as exc:
                raise StartupError(f"policy: cannot load checkpoint: {exc}") from exc
            # the checkpoint names its coordinate system: other statistics are refused when they arrive
            self.expected: str | None = self.runner.backend.metadata.fingerprint
            auto_single_arm = self.runner.backend.metadata.single_arm
            self.perceived = self._perceived_context(self.runner.backend, task, [o for o in objects if o], horizon_s)
        else:
            try:
                peer_layout = load_layout(layout, self.embodiment)
                self.runner = RemotePolicy(server_url, peer_layout, normalization, prompt=self.prompt,
                                           log=lambda m: self.get_logger().info(m), backoff_min_s=reconnect_min,
                                           backoff_max_s=reconnect_max, request_timeout_s=request_timeout,
                                           api_key=api_key or None)
            except (FanError, ValueError, FileNotFoundError) as exc:
                raise StartupError(f"policy: backend openpi: {exc}") from exc
            self.expected = None  # the server's metadata names it; checked against the statistics at every tick
            auto_single_arm = False
            self.perceived = None
        if single_arm not in ("auto", "true", "false", True, False):
            raise StartupError(f"policy: parameter 'single_arm' must be auto, true or false, not {single_arm!r}")
        self.single_arm = auto_single_arm if single_arm == "auto" else single_arm in ("true", True)
        self.single_arm_from_server = backend == "openpi" and single_arm == "auto"  # the metadata's 'single_arm'
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.pipeline: ActionPipeline | None = None
        self.stats_problem = "stats server not available (waiting for fan/norm_stats or fan/get_norm_stats)"

        self.arm_states: dict[str, tuple[np.ndarray, float]] = {}
        self.cameras = list(dict.fromkeys([c for c in cameras if c] + self.runner.cameras))
        self.camera_seen: dict[str, float] = {}
        self.images: dict[str, Image] = {}
        for camera in self.cameras:
            self.create_subscription(Image, f"{camera}/color/image_raw", lambda m, c=camera: self._on_image(c, m), qos.IMAGE)
        for topic in (self.perceived.topics if self.perceived is not None else ()):
            self.create_subscription(PoseStamped, topic, lambda m, t=topic: self._on_pose(t, m), qos.STATE)
        if self.perceived is not None:
            self.create_service(Trigger, "~/reset_episode", self._reset_episode)
        self.commands = {arm: self.create_publisher(JointState, f"{arm}/joint_ctrl_single", qos.COMMAND) for arm in self.embodiment.arms}
        for arm in self.embodiment.arms:
            self.create_subscription(JointState, f"{arm}/joint_states_single", lambda m, a=arm: self._on_state(a, m), qos.STATE)
        self.action_pub = self.create_publisher(HybridAction, "fan/action", qos.ACTION)
        self.normalized_pub = self.create_publisher(HybridAction, "fan/action_normalized", qos.ACTION)
        self.diagnostics = self.create_publisher(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
        self.recorder = None
        if record_dir:
            self.recorder = NodeRecorder(self, Path(record_dir) / "policy.mcap",
                                         {"kind": "deployment", "backend": backend, "checkpoint": str(checkpoint),
                                          "checkpoint_fingerprint": self.expected or "", "server_url": server_url})

        if self.stats_source == "file":
            try:
                self._accept(NormStats.load(stats_file), f"file {stats_file}")
            except StatsFileError as exc:
                raise StartupError(f"policy: {exc}") from exc
        else:
            self.create_subscription(NormStatsMsg, "fan/norm_stats", self._on_stats_msg, qos.LATCHED)
            self.client = self.create_client(GetNormStats, "fan/get_norm_stats")
            self._pending = None
            self.create_timer(1.0, self._ask_server, clock=self.steady)

        self.counters = SafetyCounters(self.embodiment.dim)
        self.holds: dict[str, int] = {}
        self.hold_reason = ""
        self.tick_ms: deque[float] = deque(maxlen=600)
        self.chunk: np.ndarray | None = None
        self.chunk_step = 0
        self.ticks_total = 0
        self.nonfinite = 0
        # Ticks are paced by the robot: at the first joint state of the pacing arm stamped at least one control
        # period after the previous tick (unstamped states: by the node clock, sim time under use_sim_time). A steady-clock watchdog
        # ticks (and holds) when the states stop for stale_after_s, so silence is noticed and held on. (rclpy
        # timers on a ROS clock that is not running yet at startup may never fire; nothing here depends on them.)
        self.period = 1.0 / rate
        self.pacing_arm = self.embodiment.single_arm_active
        self.next_tick: float | None = None
        self.state_time = 0.0  # time of the pacing arm's latest joint state (its stamp)
        self.last_tick_wall = time.monotonic()
        self.create_timer(self.period, self._watchdog, clock=self.steady)
        self.create_timer(1.0, self._diagnose, clock=self.steady)
        where = f"checkpoint {checkpoint} trained under {self.expected}" if backend == "torch" else \
            f"policy server {server_url} (normalization {normalization}, layout {layout})"
        self.get_logger().info(f"policy up: {where}; stats from {self.stats_source}")

    def _perceived_context(self, backend, task: str, objects: list[str], horizon_s: float) -> PerceivedContext | None:
        """The perception a checkpoint with context features needs (None for one without)."""
        spec = backend.spec
        if task:
            if spec.tasks and task not in spec.tasks:
                raise StartupError(f"policy: parameter 'task' {task!r} is not in the checkpoint's tasks {list(spec.tasks)}")
            backend.task = task
        if not spec.context_dim:
            return None
        if spec.context_layout != CONTEXT_LAYOUT:
            raise StartupError(f"policy: the checkpoint's context ({spec.context_layout!r}) is not the layout this "
                               f"node builds from perception ({CONTEXT_LAYOUT!r})")
        objects = objects or list(spec.objects)
        horizon_s = horizon_s or spec.horizon_s
        if not objects or horizon_s <= 0:
            raise StartupError("policy: the checkpoint sees perceived objects but its observation spec names none "
                               "(or no horizon); set parameters 'perception_objects' and 'horizon_s'")
        try:
            return PerceivedContext(objects, horizon_s, self.stale_after)
        except FanError as exc:
            raise StartupError(f"policy: {exc}") from exc

    # -- statistics -----------------------------------------------------------------------------------------
    def _accept(self, stats: NormStats, where: str) -> None:
        if self.expected is not None and stats.fingerprint != self.expected:
            self.pipeline = None
            self.stats_problem = (f"refusing to act: {where} serves {stats.fingerprint} but the checkpoint was "
                                  f"trained under {self.expected}")
            self.get_logger().error(self.stats_problem)
            return
        if self.pipeline is None:
            self.get_logger().info(f"statistics {stats.fingerprint} from {where} "
                                   + ("match the checkpoint" if self.expected else "accepted (the server's metadata must match)"))
        pipeline = ActionPipeline(stats, self.embodiment, single_arm=self.single_arm)
        self.runner.set_stats(stats)  # raises for statistics the policy cannot use (the node then holds)
        self.pipeline = pipeline
        self.stats_problem = ""

    def _on_stats_msg(self, msg: NormStatsMsg) -> None:
        if self.recorder:
            self.recorder.record("fan/norm_stats", msg)
        try:
            self._accept(norm_stats_from_msg(msg), "fan/norm_stats")
        except FanError as exc:  # malformed, tampered, or not for this embodiment/server: refuse and hold, never die
            self.pipeline = None
            self.stats_problem = f"refusing to act: {exc}"
            self.get_logger().error(self.stats_problem)

    def _ask_server(self) -> None:
        if self.pipeline is not None or self._pending is not None:
            return
        if not self.client.service_is_ready():
            if not self.stats_problem.startswith("refusing"):
                self.stats_problem = "stats server not available (waiting for fan/norm_stats or fan/get_norm_stats)"
            return
        self._pending = self.client.call_async(GetNormStats.Request(expected_fingerprint=self.expected or ""))
        self._pending.add_done_callback(self._on_response)

    def _on_response(self, future) -> None:
        self._pending = None
        response = future.result()
        if response is None:
            return
        try:
            self._accept(norm_stats_from_msg(response.stats, "fan/get_norm_stats"), "the stats server")
        except FanError as exc:
            self.stats_problem = f"refusing to act: {exc}"

    # -- control loop ---------------------------------------------------------------------------------------
    def _on_state(self, arm: str, msg: JointState) -> None:
        try:
            position = joint_positions(msg, self.embodiment.arm_joint_names, f"{arm}/joint_states_single")
        except FanError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=1.0)
            return
        # staleness is judged by arrival on the steady clock: it is about messages that stopped coming
        self.arm_states[arm] = (position, time.monotonic())
        if self.recorder:
            self.recorder.record(f"{arm}/joint_states_single", msg)
        if arm == self.pacing_arm:
            # paced by the measurement's own time: a burst of states (a lockstep simulator, a backlog) ticks at the
            # state of each period boundary, not at whichever state is processed after the clock moved on
            stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
            now = stamp if stamp > 0 else self.get_clock().now().nanoseconds / 1e9
            self.state_time = now  # the episode phase counts on the same time
            due = self.next_tick
            if due is None or now >= due - 1e-9 or now < due - 2 * self.period:  # (a clock reset restarts the schedule)
                # the next boundary stays on the grid, so ticks average the control rate exactly
                self.next_tick = (due + self.period) if due is not None and 0 <= now - due < self.period else now + self.period
                self._tick()

    def _on_image(self, camera: str, msg: Image) -> None:
        if msg.width == 0 or msg.height == 0 or len(msg.data) != msg.step * msg.height:
            self.get_logger().error(f"{camera}: malformed image ({msg.width}x{msg.height}, {len(msg.data)} bytes)",
                                    throttle_duration_sec=1.0)
            return
        self.camera_seen[camera] = time.monotonic()
        self.images[camera] = msg

    def _on_pose(self, topic: str, msg: PoseStamped) -> None:
        if self.recorder:
            self.recorder.record(topic, msg)
        position, o = msg.pose.position, msg.pose.orientation
        try:
            self.perceived.update(topic, msg.header.frame_id, (position.x, position.y, position.z),
                                  (o.x, o.y, o.z, o.w), time.monotonic())
        except FanError as exc:
            self.get_logger().error(f"refused: {exc}", throttle_duration_sec=1.0)

    def _reset_episode(self, request, response):
        self.perceived.episode_start = None
        self.chunk = None
        response.success, response.message = True, "the next acting tick starts a new episode (phase 0)"
        return response

    def _watchdog(self) -> None:
        """Hold when the joint states stopped (or never came). Only then: a tick between two joint states would
        execute the next step of the action chunk with no new observation and no time passed on the robot (a
        lockstep simulator waiting, a driver's hiccup), so the chunk would run ahead of the world."""
        now = time.monotonic()
        if now - self.last_tick_wall > 2 * self.period and self._silent_arm(now) is not None:
            self._tick()

    def _silent_arm(self, now: float) -> str | None:
        """The first arm whose joint states never came or stopped more than stale_after_s ago (steady clock)."""
        for arm in self.embodiment.arms:
            if arm not in self.arm_states or now - self.arm_states[arm][1] > self.stale_after:
                return arm
        return None

    def _measured(self) -> tuple[np.ndarray | None, str]:
        now = time.monotonic()
        silent = self._silent_arm(now)
        if silent is not None and silent not in self.arm_states:
            return None, f"no joint states from {silent} yet"
        measured = np.concatenate([self.arm_states[a][0] for a in self.embodiment.arms])
        if silent is not None:
            return measured, f"{silent} joint states stale ({now - self.arm_states[silent][1]:.2f} s)"
        for camera in self.cameras:
            if camera not in self.camera_seen:
                return measured, f"no images from {camera} yet"
            if now - self.camera_seen[camera] > self.stale_after:
                return measured, f"{camera} images stale ({now - self.camera_seen[camera]:.2f} s)"
        if self.perceived is not None and (problem := self.perceived.problem(now)):
            return measured, problem
        return measured, ""

    def _hold(self, measured: np.ndarray | None, reason: str) -> None:
        self.holds[reason.split(" (")[0]] = self.holds.get(reason.split(" (")[0], 0) + 1
        if reason != self.hold_reason:
            self.get_logger().warn(f"holding: {reason}")
        self.hold_reason = reason
        self.chunk = None
        if measured is not None:  # without any measurement there is nothing safe to command; the driver holds
            self._publish_targets(self.embodiment.within_limits(measured))

    def _publish_targets(self, targets: np.ndarray) -> None:
        stamp = self.get_clock().now().to_msg()
        for arm in self.embodiment.arms:
            msg = joint_state(self.embodiment.arm_joint_names, targets[self.embodiment.arm_slice(arm)], stamp)
            self.commands[arm].publish(msg)
            if self.recorder:
                self.recorder.record(f"{arm}/joint_ctrl_single", msg)

    def _camera_frames(self) -> dict[str, np.ndarray]:
        """The latest frame of each camera as (H, W, 3) uint8 (rgb8; bgr8 is reordered)."""
        return {camera: rgb_frame(msg.data, msg.height, msg.width, msg.step, msg.encoding)
                for camera, msg in self.images.items()}

    def _next_action(self, measured: np.ndarray) -> np.ndarray | None:
        """The normalized action for this tick from the current chunk, asking the policy for the next chunk when
        due. A chunk is aligned to the tick of its observation (steps that passed while it was computed are
        skipped); while a remote request is in flight the current chunk goes on, and None means hold."""
        arrived = self.runner.take()
        if arrived is not None:
            chunk, tick = arrived
            if self.ticks_total - tick < len(chunk):
                self.chunk, self.chunk_step = chunk, self.ticks_total - tick
        if (self.chunk is None or self.chunk_step >= min(self.replan_every, len(self.chunk))) and not self.runner.pending:
            context = None
            if self.perceived is not None:
                context = self.perceived.row(self.state_time)
            self.runner.request(measured, self._camera_frames() if self.runner.cameras else {}, self.ticks_total,
                                context=context)
            arrived = self.runner.take()  # an in-process backend answers at once
            if arrived is not None:
                self.chunk, self.chunk_step = arrived[0], self.ticks_total - arrived[1]
        if self.chunk is None or self.chunk_step >= len(self.chunk):
            self.chunk = None
            return None
        normalized = self.chunk[self.chunk_step]
        self.chunk_step += 1
        return normalized

    def _tick(self) -> None:
        started = time.perf_counter()
        self.last_tick_wall = time.monotonic()
        self.ticks_total += 1
        measured, stale = self._measured()
        refusal = self.runner.refusal() if self.pipeline is not None else ""
        if self.single_arm_from_server and self.pipeline is not None and not refusal:
            served = self.runner.single_arm
            if served is not None and served != self.pipeline.single_arm:
                self.single_arm = served
                self.pipeline = ActionPipeline(self.pipeline.stats, self.embodiment, single_arm=served)
        if self.pipeline is None:
            self._hold(measured, self.stats_problem or "no statistics")
        elif stale:
            self._hold(measured if measured is not None and not stale.startswith("no joint") else None, stale)
        elif refusal:
            self._hold(measured, refusal)
        else:
            try:
                normalized = self._next_action(measured)
                command = self.pipeline.command(normalized, measured) if normalized is not None else None
            except NonFiniteError as exc:
                self.nonfinite += 1
                self._hold(measured, f"policy output not finite ({exc})")
            except FanError as exc:
                self._hold(measured, f"policy output malformed ({exc})")
            else:
                if command is None:
                    self._hold(measured, "waiting for the policy's next chunk")
                    self.tick_ms.append((time.perf_counter() - started) * 1e3)
                    return
                self.hold_reason = ""
                self.counters.add(command)
                self._publish_targets(command.targets)
                stamp = self.get_clock().now().to_msg()
                names = self.embodiment.names
                action = hybrid_action_msg(command.action, names, normalized=False, fingerprint=self.pipeline.fingerprint, stamp=stamp)
                raw = hybrid_action_msg(np.asarray(normalized, float), names, normalized=True, fingerprint=self.pipeline.fingerprint, stamp=stamp)
                self.action_pub.publish(action)
                self.normalized_pub.publish(raw)
                if self.recorder:
                    self.recorder.record("fan/action", action)
                    self.recorder.record("fan/action_normalized", raw)
        self.tick_ms.append((time.perf_counter() - started) * 1e3)

    def _diagnose(self) -> None:
        names = self.embodiment.names
        ticks = np.array(self.tick_ms) if self.tick_ms else np.zeros(1)
        saturation = self.counters.saturation_share()
        fingerprint = self.expected or (self.pipeline.fingerprint if self.pipeline is not None else "")
        values = {
            "fingerprint": fingerprint, "acting": self.pipeline is not None and not self.hold_reason,
            "ticks": self.counters.ticks, "nonfinite_outputs": self.nonfinite,
            "tick_ms_median": f"{np.median(ticks):.3f}", "tick_ms_p99": f"{np.percentile(ticks, 99):.3f}",
            **self.runner.status(),
            **{f"hold:{k}": v for k, v in self.holds.items()},
            **{f"saturation:{n}": f"{s:.4f}" for n, s in zip(names, saturation)},
            **{f"clamped:{n}": int(c) for n, c in zip(names, self.counters.clamped)},
        }
        if self.hold_reason:
            level, message = (ERROR, f"holding: {self.hold_reason}")
        elif saturation.max(initial=0) > 0.05:
            level, message = (WARN, f"acting; {100 * saturation.max():.1f}% of {names[int(saturation.argmax())]} outside [-1, 1]")
        else:
            level, message = (OK, "acting")
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diagnostic_status("policy", fingerprint, level, message, values)]
        self.diagnostics.publish(array)
        if self.recorder:
            self.recorder.record("diagnostics", array)

    def close(self) -> None:
        self.runner.close()
        if self.recorder:
            self.recorder.close()


def main(args=None) -> int:
    return run_node(PolicyNode, args if args is not None else sys.argv)


if __name__ == "__main__":
    sys.exit(main())
