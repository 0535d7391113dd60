"""teleop: command sources for a calibrating operator; publishes what a leader arm would.

Publishes per-arm joint-position commands `left|right/joint_ctrl_single` (sensor_msgs/JointState: joint1..joint6,
gripper [m]) and `teleop/action` (fan_ros_msgs/HybridAction, physical units: delta joint = command - latest
measured joint position from `left|right/joint_states_single`, gripper = the commanded opening). It commands
nothing before both arms have reported a joint state, and while a joint state is older than `stale_s` it holds:
it re-sends the measured position (no action) and pauses its source.

Sources (parameter `source`):
  scripted  the 8 calibration trajectories of fan_ros.core.calibration, played at `rate_hz` after a smooth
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

    teleop --ros-args -p source:=scripted -p drive_calibration:=true -p freeze_name:=my_cal
    teleop --ros-args -p source:=replay -p bag:=bags/calibration/sample/trajectory_00.mcap
    teleop --ros-args -p source:=keyboard
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import select
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fan_ros_msgs.msg import HybridAction
from fan_ros_msgs.srv import FreezeStats, MarkChecklistItem
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from ..config import DEFAULT_EMBODIMENT, load_embodiment
from ..core.calibration import HOME, CalibrationTrajectory, calibration_routine, min_jerk
from ..core.embodiment import Embodiment
from ..core.errors import FanError
from ..ros import qos
from ..ros.conversions import diagnostic_status, hybrid_action_msg, hybrid_action_values, joint_positions, joint_state
from ..ros.params import declare
from ..ros.recorder import NodeRecorder
from ._run import StartupError, run_node

SOURCES = ("scripted", "replay", "keyboard")
ACTION_TOPIC = "teleop/action"
COMMAND_LEAF = "joint_ctrl_single"
STATE_LEAF = "joint_states_single"


# -- keyboard: the key handling, apart from the terminal and ROS ---------------------------------------------
class KeyboardTeleop:
    """Targets from key presses (see the module docstring); `handle` returns a line to show, or None."""

    def __init__(self, embodiment: Embodiment, step: float) -> None:
        self.emb = embodiment
        self.step = float(step)
        self.arm = embodiment.single_arm_active
        self.joint = 0
        self.target: np.ndarray | None = None
        self.quit = False
        self._grip_index = embodiment.arm_joint_names.index(embodiment.gripper_joint)
        self._joints = [i for i, n in enumerate(embodiment.arm_joint_names) if n != embodiment.gripper_joint]

    def reset(self, measured: np.ndarray) -> None:
        self.target = np.array(measured, dtype=np.float64)

    def _dim(self, index_in_arm: int) -> int:
        return self.emb.arm_slice(self.arm).start + index_in_arm

    def handle(self, key: str, measured: np.ndarray) -> str | None:
        if self.target is None:
            return None
        lo, hi = self.emb.lower_limits, self.emb.upper_limits
        name = self.emb.arm_joint_names
        if key in "123456" and int(key) - 1 < len(self._joints):
            self.joint = int(key) - 1
            return f"selected {self.arm} {name[self._joints[self.joint]]}"
        if key in "+=-_":
            d = self._dim(self._joints[self.joint])
            self.target[d] = float(np.clip(self.target[d] + (self.step if key in "+=" else -self.step), lo[d], hi[d]))
            return f"{self.emb.names[d]} -> {self.target[d]:+.3f} rad"
        if key == "a":
            self.arm = self.emb.arms[(self.emb.arms.index(self.arm) + 1) % len(self.emb.arms)]
            return f"arm {self.arm} (joint {name[self._joints[self.joint]]})"
        if key in "oc":
            d = self._dim(self._grip_index)
            self.target[d] = hi[d] if key == "o" else lo[d]
            return f"{self.arm} gripper {'open' if key == 'o' else 'closed'} ({self.target[d]:.3f} m)"
        if key == "h":
            for arm in self.emb.arms:
                sl = self.emb.arm_slice(arm)
                self.target[sl] = np.insert(HOME, self._grip_index, lo[sl][self._grip_index])
            return "both arms to the rest pose"
        if key == " ":
            self.target = np.array(measured, dtype=np.float64)
            return "hold at the measured position"
        if key == "?":
            return KEY_HELP
        if key == "q":
            self.quit = True
            return "quit"
        return None


KEY_HELP = ("keys: 1-6 joint | +/- move | a arm | o/c gripper open/close | h home | space hold | ? help | q quit")


class _Terminal:
    """stdin in cbreak mode while the node runs; restored on close."""

    def __init__(self) -> None:
        import termios
        import tty

        self.fd = sys.stdin.fileno()
        self._termios = termios
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)

    def keys(self) -> str:
        out = ""
        while select.select([self.fd], [], [], 0)[0]:
            chunk = os.read(self.fd, 64)
            if not chunk:
                break
            out += chunk.decode(errors="ignore")
        return out

    def close(self) -> None:
        self._termios.tcsetattr(self.fd, self._termios.TCSADRAIN, self._saved)


def _indices(value) -> list[int] | None:
    """Trajectory indices from a parameter: 3, [0, 3] or '0,3'; None for '' (all)."""
    try:
        if isinstance(value, bool):
            raise TypeError
        if isinstance(value, int):
            return [value]
        if isinstance(value, str):
            parts = [x for x in value.replace(" ", "").split(",") if x]
            return [int(x) for x in parts] if parts else None
        return [int(x) for x in value] or None
    except (TypeError, ValueError):
        raise StartupError(f"teleop: parameter 'trajectories' must be indices like 3, [0, 3] or '0,3', got {value!r}") from None


# -- the node ------------------------------------------------------------------------------------------------
class Teleop(Node):
    def __init__(self) -> None:
        super().__init__("teleop")
        self.source = declare(self, "source", "scripted", f"Command source: one of {', '.join(SOURCES)}", read_only=True)
        embodiment = declare(self, "embodiment", DEFAULT_EMBODIMENT, "Embodiment name or YAML path", read_only=True)
        try:
            self.emb = load_embodiment(embodiment)
        except (FileNotFoundError, FanError) as exc:
            raise StartupError(f"teleop: {exc}") from exc
        rate = self._number("rate_hz", float(self.emb.action_rate_hz), "Command and action rate (Hz)")
        self.stale_s = self._number("stale_s", 0.25, "Joint states older than this (s) make teleop hold the measured position")
        self.seed = declare(self, "seed", 0, "scripted: seed of the calibration routine")
        self.duration_scale = self._number("duration_scale", 1.0, "scripted: stretch (>1) or shorten (<1) the trajectories")
        selection = declare(self, "trajectories", "", "scripted: which trajectories to play: an index, a list [0, 3] or "
                            "'0,3' ('' = all 8)", dynamic_typing=True)
        self.drive = declare(self, "drive_calibration", False, "scripted: call calibrate's start/mark/stop services and freeze at the end")
        self.freeze_name = declare(self, "freeze_name", "calibration_" + _dt.datetime.now().strftime("%Y%m%d_%H%M%S"),
                                   "scripted: name of the stats file calibrate/freeze writes (<stats_dir>/<name>.json)")
        self.force_freeze = declare(self, "force_freeze", False, "scripted: freeze even if calibrate reports missing checklist items")
        self.exit_when_done = declare(self, "exit_when_done", True, "scripted/replay: exit when done (else hold the last command)")
        self.service_timeout_s = self._number("service_timeout_s", 15.0, "scripted: how long to wait for calibrate's services (s)")
        self.freeze_timeout_s = self._number("freeze_timeout_s", 300.0,
                                             "scripted: how long calibrate/freeze may take (s); it reads the whole session")
        bag = declare(self, "bag", "", "replay: the bag whose commands (or teleop/action) to replay", read_only=True)
        self.replay_speed = self._number("replay_speed", 1.0, "replay: playback speed (2.0 = twice as fast)")
        self.single_arm = declare(self, "single_arm", False, "replay/keyboard: clamp the left arm's seven action dims to zero")
        key_step = self._number("key_step", 0.05, "keyboard: joint step per key press (rad)")
        record_dir = declare(self, "record_dir", "", "Folder for this node's MCAP recording ('' = do not record)")
        if self.source not in SOURCES:
            raise StartupError(f"teleop: parameter 'source' is {self.source!r}; use one of {', '.join(SOURCES)}")
        self.rate = float(rate)
        self.arm_names = tuple(self.emb.arm_joint_names)
        self.measured: dict[str, np.ndarray] = {}
        self.received: dict[str, float] = {}
        self.exit_code = 0
        self.holding = False
        self.done = False
        self.status = "waiting for joint states"
        self.last_command: np.ndarray | None = None
        self._terminal: _Terminal | None = None
        self.recorder = None

        if self.source == "scripted":
            self._init_scripted(selection)
        elif self.source == "replay":
            self._init_replay(bag)
        else:
            self._init_keyboard(key_step)

        self.commands = {arm: self.create_publisher(JointState, f"{arm}/{COMMAND_LEAF}", qos.COMMAND) for arm in self.emb.arms}
        self.action_pub = self.create_publisher(HybridAction, ACTION_TOPIC, qos.ACTION)
        self.diagnostics = self.create_publisher(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
        for arm in self.emb.arms:
            self.create_subscription(JointState, f"{arm}/{STATE_LEAF}", lambda msg, arm=arm: self._on_state(arm, msg), qos.STATE)
        if record_dir:
            self.recorder = NodeRecorder(self, Path(record_dir) / "teleop.mcap", {"kind": "teleop", "source": self.source})
        # replay republishes at its recorded times: tick fast enough not to bunch a 200 Hz driver's commands
        period = 1.0 / (max(self.rate, 100.0) if self.source == "replay" else self.rate)
        self.create_timer(period, self._tick)
        self.create_timer(1.0, self._diagnose)
        self.get_logger().info(f"source {self.source}; waiting for joint states on "
                               + ", ".join(f"{a}/{STATE_LEAF}" for a in self.emb.arms))

    def _number(self, name: str, default: float, description: str) -> float:
        """A positive number parameter; `-p name:=1` works as well as `:=1.0`."""
        value = declare(self, name, default, description, dynamic_typing=True)
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not (math.isfinite(value) and value > 0):
            raise StartupError(f"teleop: parameter '{name}' must be a positive number, got {value!r}")
        return float(value)

    # -- joint states ---------------------------------------------------------------------------------------
    def _on_state(self, arm: str, msg: JointState) -> None:
        try:
            self.measured[arm] = joint_positions(msg, self.arm_names, f"{arm}/{STATE_LEAF}")
        except FanError as exc:
            self.get_logger().error(str(exc), throttle_duration_sec=5.0)
            return
        self.received[arm] = time.monotonic()
        if self.recorder:
            self.recorder.record(f"{arm}/{STATE_LEAF}", msg)

    def _measured14(self) -> np.ndarray:
        return np.concatenate([self.measured[a] for a in self.emb.arms])

    # -- output ---------------------------------------------------------------------------------------------
    def _send(self, command: np.ndarray, *, action: bool = True, single_arm: bool = False) -> None:
        """Publish the per-arm commands (clamped to the joint limits) and, unless holding, teleop/action."""
        command = self.emb.within_limits(command)
        stamp = self.get_clock().now().to_msg()
        for arm in self.emb.arms:
            msg = joint_state(self.arm_names, command[self.emb.arm_slice(arm)], stamp)
            self.commands[arm].publish(msg)
            if self.recorder:
                self.recorder.record(f"{arm}/{COMMAND_LEAF}", msg)
        self.last_command = command
        if action:
            values = self.emb.hybrid_action(command, self._measured14())
            self._send_action(values, single_arm, stamp)

    def _send_action(self, values: np.ndarray, single_arm: bool, stamp) -> None:
        if single_arm:
            values = self.emb.clamp_single_arm(values)
        msg = hybrid_action_msg(values, self.emb.names, normalized=False, fingerprint="", stamp=stamp)
        self.action_pub.publish(msg)
        if self.recorder:
            self.recorder.record(ACTION_TOPIC, msg)

    # -- the tick: wait, hold, or let the source command ------------------------------------------------------
    def _tick(self) -> None:
        if len(self.measured) < len(self.emb.arms):
            missing = [a for a in self.emb.arms if a not in self.measured]
            self.get_logger().info(f"waiting for joint states of {', '.join(missing)} (commanding nothing yet)",
                                   throttle_duration_sec=5.0)
            return
        now = time.monotonic()
        stale = [a for a in self.emb.arms if now - self.received[a] > self.stale_s]
        if stale:
            if not self.holding:
                self.get_logger().warning(f"joint states of {', '.join(stale)} older than {self.stale_s} s: holding the measured position")
            self.holding = True
            self._send(self._measured14(), action=False)
            return
        if self.holding:
            self.get_logger().info("joint states are back: resuming")
            self.holding = False
        if self.source == "scripted":
            self._tick_scripted()
        elif self.source == "replay":
            self._tick_replay()
        else:
            self._tick_keyboard()

    def _finish(self, code: int, message: str) -> None:
        """The source is done: exit with `code` (if exit_when_done) or hold the last command."""
        (self.get_logger().info if code == 0 else self.get_logger().error)(message)
        self.done = True
        self.status = message
        if self.exit_when_done or code != 0:
            self.exit_code = code
            # reliable publishers hand messages to DDS asynchronously: wait (briefly) until every subscriber has
            # acknowledged the last commands and actions, so exiting right after the final one loses nothing
            for publisher in (*self.commands.values(), self.action_pub):
                publisher.wait_for_all_acked(Duration(seconds=1.0))
            rclpy.try_shutdown(context=self.context)

    def _approach(self, start: np.ndarray, goal: np.ndarray, scale: float) -> list[np.ndarray]:
        """A smooth path from the measured position to the first command (never a jump)."""
        joints = self.emb.delta_joint_mask
        distance = float(np.max(np.abs(goal - start)[joints]))
        seconds = max(0.3, 1.875 * distance / 0.6) * scale
        return list(min_jerk(start, goal, max(1, int(round(seconds * self.rate)))))

    # -- scripted --------------------------------------------------------------------------------------------
    def _init_scripted(self, selection) -> None:
        routine = calibration_routine(self.emb, int(self.seed), duration_scale=float(self.duration_scale), rate_hz=self.rate)
        wanted = _indices(selection)
        if wanted is not None:
            bad = [i for i in wanted if not 0 <= i < len(routine)]
            if bad:
                raise StartupError(f"teleop: trajectories {bad} do not exist (0..{len(routine) - 1})")
            routine = tuple(routine[i] for i in wanted)
        self.routine: tuple[CalibrationTrajectory, ...] = routine
        self.k = 0  # trajectory being played
        self.phase = "approach"
        self.path: list[np.ndarray] = []
        self.step = 0
        self.future = None
        self.mark_futures: list = []
        self.marked: set[int] = set()
        self.hold_target: np.ndarray | None = None
        self.wait_since = time.monotonic()
        if self.drive:
            self.calibrate_clients = {
                "start": self.create_client(Trigger, "calibrate/start_trajectory"),
                "stop": self.create_client(Trigger, "calibrate/stop_trajectory"),
                "mark": self.create_client(MarkChecklistItem, "calibrate/mark_item"),
                "freeze": self.create_client(FreezeStats, "calibrate/freeze"),
            }

    def _call_when_ready(self, which: str, request) -> bool:
        """Send the request once calibrate's service is there; False while waiting for it."""
        if self.future is not None:
            return True
        if not self.calibrate_clients[which].service_is_ready():
            if time.monotonic() - self.wait_since > self.service_timeout_s:
                self._finish(1, f"calibrate/{which} is not available (waited {self.service_timeout_s} s): is calibrate running?")
            return False
        self.future = self.calibrate_clients[which].call_async(request)
        self.wait_since = time.monotonic()
        return True

    def _response(self, what: str, timeout_s: float | None = None):
        """The response of the pending call, None while waiting; no answer in time ends the run with an error."""
        if self.future is None:
            return None
        if self.future.done():
            result = self.future.result()
            self.future = None
            return result
        timeout_s = self.service_timeout_s if timeout_s is None else timeout_s
        if time.monotonic() - self.wait_since > timeout_s:
            self._finish(1, f"no answer from calibrate/{what} within {timeout_s} s")
        return None

    def _enter(self, phase: str) -> None:
        self.phase = phase
        self.wait_since = time.monotonic()

    def _tick_scripted(self) -> None:
        if self.done:
            if self.last_command is not None:
                self._send(self.last_command, action=False)
            return
        getattr(self, f"_scripted_{self.phase}")(self.routine[min(self.k, len(self.routine) - 1)])

    def _scripted_approach(self, traj: CalibrationTrajectory) -> None:
        if not self.path:
            self.path = self._approach(self._measured14(), traj.positions[0], float(self.duration_scale))
            self.status = f"approaching trajectory {traj.index} ({traj.name})"
        self._send(self.path.pop(0), single_arm=traj.single_arm)
        if not self.path:
            self.hold_target = traj.positions[0]
            self.step = 0
            self.marked = set()
            self._enter("start" if self.drive else "play")

    def _scripted_start(self, traj: CalibrationTrajectory) -> None:
        self._send(self.hold_target, single_arm=traj.single_arm)
        if not self._call_when_ready("start", Trigger.Request()):
            return
        result = self._response("start_trajectory")
        if result is None:
            return
        if not result.success:
            return self._finish(1, f"calibrate refused to start trajectory {traj.index}: {result.message}")
        self.get_logger().info(f"trajectory {traj.index} ({traj.name}): {result.message}")
        self._enter("play")

    def _scripted_play(self, traj: CalibrationTrajectory) -> None:
        self.status = f"playing trajectory {traj.index} ({traj.name})"
        self._send(traj.positions[self.step], single_arm=traj.single_arm)
        if self.drive:  # each checklist item once the trajectory has done it
            t = self.step / traj.rate_hz
            for n, tag in enumerate(traj.tags):
                if n not in self.marked and tag.end_s <= t + 1e-9:
                    self.marked.add(n)
                    request = MarkChecklistItem.Request(item=tag.item)
                    self.mark_futures.append((tag.item, self.calibrate_clients["mark"].call_async(request)))
            self._check_marks()
        self.step += 1
        if self.step >= len(traj.positions):
            self.hold_target = traj.positions[-1]
            if self.drive:
                self._enter("stop")
            else:
                self._next()

    def _scripted_stop(self, traj: CalibrationTrajectory) -> None:
        self._send(self.hold_target, single_arm=traj.single_arm)
        self._check_marks()
        if self.mark_futures:  # the marks belong to this trajectory: answered before it is stopped
            if time.monotonic() - self.wait_since > self.service_timeout_s:
                self._finish(1, "no answer from calibrate/mark_item")
            return
        if not self._call_when_ready("stop", Trigger.Request()):
            return
        result = self._response("stop_trajectory")
        if result is None:
            return
        if not result.success:
            return self._finish(1, f"calibrate could not stop trajectory {traj.index}: {result.message}")
        self.get_logger().info(result.message)
        self._next()

    def _next(self) -> None:
        self.k += 1
        self.path = []
        if self.k < len(self.routine):
            self._enter("approach")
        elif self.drive:
            self.status = f"freezing {self.freeze_name}"
            self._enter("freeze")
        else:
            self._finish(0, f"played {len(self.routine)} calibration trajectories")

    def _scripted_freeze(self, _traj: CalibrationTrajectory) -> None:
        self._send(self.hold_target, action=False)
        if not self._call_when_ready("freeze", FreezeStats.Request(name=self.freeze_name, force=bool(self.force_freeze))):
            return
        result = self._response("freeze", self.freeze_timeout_s)
        if result is None:
            return
        if result.success:
            self._finish(0, f"calibration done: {result.stats_file} ({result.fingerprint})")
        else:
            self._finish(1, f"calibrate refused to freeze: {result.message}")

    def _check_marks(self) -> None:
        pending = []
        for item, future in self.mark_futures:
            if not future.done():
                pending.append((item, future))
            elif not future.result().success:
                self.get_logger().error(f"calibrate refused checklist item {item}: {future.result().message}")
        self.mark_futures = pending

    # -- replay ----------------------------------------------------------------------------------------------
    def _init_replay(self, bag: str) -> None:
        from ..bagio.reader import bag_info, decode, read_messages

        if not bag:
            raise StartupError("teleop: source 'replay' needs parameter 'bag' (a recorded .mcap or rosbag2 folder)")
        try:
            info = bag_info(bag)
            topics = {t.lstrip("/"): t for t in info.topics}
            command_topics = {arm: topics.get(f"{arm}/{COMMAND_LEAF}") for arm in self.emb.arms}
            events: list[tuple[int, str | None, np.ndarray]] = []
            if any(command_topics.values()):
                self.replay_mode = "commands"
                wanted = {t: arm for arm, t in command_topics.items() if t}
                for raw in read_messages(bag, list(wanted)):
                    events.append((raw.log_time_ns, wanted[raw.topic], joint_positions(decode(raw), self.arm_names, f"{bag}: {raw.topic}")))
            elif ACTION_TOPIC in topics:
                self.replay_mode = "actions"
                for raw in read_messages(bag, [topics[ACTION_TOPIC]]):
                    msg = decode(raw)
                    if msg.normalized:
                        raise StartupError(f"teleop: {bag}: {ACTION_TOPIC} holds normalized actions; replay needs physical ones")
                    events.append((raw.log_time_ns, None, hybrid_action_values(msg, self.emb.names, f"{bag}: {raw.topic}")))
            else:
                raise StartupError(f"teleop: {bag} has neither {' nor '.join(f'{a}/{COMMAND_LEAF}' for a in self.emb.arms)} "
                                   f"nor {ACTION_TOPIC}; its topics are {sorted(info.topics)}")
        except FanError as exc:
            raise StartupError(f"teleop: cannot replay {bag}: {exc}") from exc
        if not events:
            raise StartupError(f"teleop: {bag} has no commands to replay")
        events.sort(key=lambda e: e[0])
        t0 = events[0][0]
        self.events = [((t - t0) / 1e9 / float(self.replay_speed), arm, values) for t, arm, values in events]
        self.replay_index = 0
        self.replay_clock: float | None = None  # seconds of playback so far
        self.replay_last: float | None = None
        self.latest_command: dict[str, np.ndarray] = {}
        self.path = []
        self.get_logger().info(f"replaying {len(self.events)} {self.replay_mode} from {bag} "
                               f"({self.events[-1][0]:.1f} s at speed {self.replay_speed})")

    def _tick_replay(self) -> None:
        if self.done:
            if self.last_command is not None:
                self._send(self.last_command, action=False)
            return
        measured = self._measured14()
        now = time.monotonic()
        if self.replay_clock is None:
            if self.replay_mode == "commands" and not self.path:
                goal = measured.copy()  # the first command of each arm; an arm without commands stays
                for _, arm, values in self.events:
                    sl = self.emb.arm_slice(arm)
                    if arm not in self.latest_command:
                        self.latest_command[arm] = values
                        goal[sl] = values
                self.latest_command.clear()
                self.path = self._approach(measured, goal, 1.0)
                self.status = "approaching the first recorded command"
            if self.path:
                self._send(self.path.pop(0), single_arm=bool(self.single_arm))
                if self.path:
                    return
            self.replay_clock, self.replay_last = 0.0, now
            self.status = "replaying"
        # a pause (hold) does not count as playback time
        self.replay_clock += min(now - self.replay_last, 2.0 / self.rate)
        self.replay_last = now
        due = []
        while self.replay_index < len(self.events) and self.events[self.replay_index][0] <= self.replay_clock:
            due.append(self.events[self.replay_index])
            self.replay_index += 1
        stamp = self.get_clock().now().to_msg()
        for _, arm, values in due:
            if self.replay_mode == "commands":
                self.latest_command[arm] = values
                msg = joint_state(self.arm_names, np.clip(values, self.emb.lower_limits[self.emb.arm_slice(arm)],
                                                          self.emb.upper_limits[self.emb.arm_slice(arm)]), stamp)
                self.commands[arm].publish(msg)
                if self.recorder:
                    self.recorder.record(f"{arm}/{COMMAND_LEAF}", msg)
            else:
                self._send(self.emb.joint_targets(values, measured), action=False)
                self._send_action(values, bool(self.single_arm), stamp)
        if due and self.replay_mode == "commands":
            command = measured.copy()
            for arm, values in self.latest_command.items():
                command[self.emb.arm_slice(arm)] = values
            self.last_command = self.emb.within_limits(command)
            self._send_action(self.emb.hybrid_action(self.last_command, measured), bool(self.single_arm), stamp)
        if self.replay_index >= len(self.events):
            self._finish(0, f"replayed {len(self.events)} {self.replay_mode}")

    # -- keyboard --------------------------------------------------------------------------------------------
    def _init_keyboard(self, key_step: float) -> None:
        if not sys.stdin.isatty():
            raise StartupError(
                "teleop: source 'keyboard' needs an interactive terminal, but stdin is not a TTY; run it in a terminal "
                "(teleop --ros-args -p source:=keyboard), or use source:=scripted or source:=replay"
            )
        self.keyboard = KeyboardTeleop(self.emb, key_step)
        self._terminal = _Terminal()
        print(KEY_HELP, file=sys.stderr, flush=True)

    def _tick_keyboard(self) -> None:
        measured = self._measured14()
        kb = self.keyboard
        if kb.target is None:
            kb.reset(measured)
            self.last_command = measured.copy()
            self.status = "keyboard"
            print(f"joint states received; commanding {kb.arm} {self.emb.arm_joint_names[kb._joints[kb.joint]]}", file=sys.stderr, flush=True)
        for key in self._terminal.keys():
            line = kb.handle(key, measured)
            if line:
                print(line, file=sys.stderr, flush=True)
        if kb.quit:
            self.done = True
            self.exit_code = 0
            rclpy.try_shutdown(context=self.context)
            return
        # move towards the target, by at most max_joint_delta_per_step per tick on the joints
        step = self.emb.max_joint_delta_per_step
        delta = kb.target - self.last_command
        delta = np.where(self.emb.delta_joint_mask, np.clip(delta, -step, step), delta)
        self._send(self.last_command + delta, single_arm=bool(self.single_arm))

    # -- diagnostics -----------------------------------------------------------------------------------------
    def _diagnose(self) -> None:
        now = time.monotonic()
        ages = {a: (f"{now - self.received[a]:.3f}" if a in self.received else "never") for a in self.emb.arms}
        if len(self.measured) < len(self.emb.arms):
            level, message = DiagnosticStatus.WARN, "waiting for joint states (commanding nothing)"
        elif self.holding:
            level, message = DiagnosticStatus.WARN, "joint states stale: holding the measured position"
        else:
            level, message = DiagnosticStatus.OK, self.status
        array = DiagnosticArray()
        array.header.stamp = self.get_clock().now().to_msg()
        array.status = [diagnostic_status("teleop", self.source, level, message,
                                          {"source": self.source, **{f"{a} joint state age_s": v for a, v in ages.items()}})]
        self.diagnostics.publish(array)

    def close(self) -> None:
        if self._terminal is not None:
            self._terminal.close()
            self._terminal = None
        if self.recorder:
            self.recorder.close()


def main(args=None) -> int:
    argv = list(args if args is not None else sys.argv)
    before_ros = argv[1: argv.index("--ros-args")] if "--ros-args" in argv else argv[1:]
    if any(a in ("-h", "--help") for a in before_ros):
        print(__doc__)
        return 0
    return run_node(Teleop, argv)


if __name__ == "__main__":
    sys.exit(main())
