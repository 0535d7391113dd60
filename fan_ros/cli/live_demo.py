"""`fan_ros demo` (what `make demo` runs): the live FAN pipeline end to end on the simulated robot, headless; it needs
no arguments (the options below change what it does).

1. calibrate: the sim bridge (two PiPER-X arms, four cameras), `calibrate` recording, and `teleop` walking the
   scripted calibration routine through calibrate's services; calibrate freezes q(C) into a stats file;
2. a policy: expert demonstrations of a task recorded in the simulator (teleoperated through a person's
   unsteady hand), behaviour cloning under the frozen q(C) (the checkpoint carries its fingerprint) of the
   study's learner: a flow head on the joint state and what perception reports (the objects' and the tool
   centre points' poses, the episode phase); `--policy camera` trains the camera policy instead (joint state +
   two cameras through an image encoder; it scores far lower);
3. deploy: the bridge with the task (publishing perception/<object>/pose and <arm>/tcp_pose as a perception
   stack would, and the front camera for the video), `stats_server` serving the frozen file, `policy` acting at
   30 Hz; the task's rubric scores each rollout, and each gets a GIF of the front camera (time, score, holds)
   and a PNG of commanded vs measured joints and normalized actions (`fan_ros bag video` / `fan_ros bag plot`).
Every node records its MCAP; everything lands in a fresh build/demo/<time>/.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import random
import signal
import time
from dataclasses import replace
from pathlib import Path

from .errors import UsageError
from .progress import Progress
from ..core.interfaces import CLOCK_TOPIC, POLICY_ACTION_TOPIC, SCORE_TOPIC
from ..ros.processes import NodeProcess, SideNode, ros_env, ros_params

ROOT = Path(__file__).resolve().parents[2]
TASK = "press_button"
#: What the camera policy (--policy camera) sees besides the joint state, and at what frame size.
POLICY_CAMERAS = ("cam_head", "cam_right_wrist")
POLICY_IMAGE_SIZE = 32
#: The camera each rollout's video shows, and its size (one camera at this size fits the bridge's budget).
VIDEO_CAMERA = "cam_front"
VIDEO_SIZE = (320, 240)
VIDEO_RATE_HZ = 10.0
#: A lockstep bridge waits this long (wall s) for a command before it advances anyway (a lost message, a hung peer).
LOCKSTEP_TIMEOUT_S = 5.0


class Processes:
    """The demo's nodes, each a NodeProcess (own process group, log file), stopped in reverse at the end."""

    def __init__(self, logs: Path, env: dict[str, str]) -> None:
        self.logs, self.env, self.running = logs, env, []

    def start(self, name: str, module: str, **params) -> NodeProcess:
        process = NodeProcess(module, ros_params(**params), self.env, self.logs / f"{name}.log", name)
        self.running.append(process)
        return process

    def stop(self, process: NodeProcess, timeout: float = 15.0) -> int | None:
        if process in self.running:
            self.running.remove(process)
        return process.stop(timeout=timeout)

    def stop_together(self, *processes: NodeProcess) -> None:
        """Signal them all, then wait for each: their shutdowns (recordings closed) overlap."""
        for process in processes:
            process.send_signal(signal.SIGINT)
        for process in processes:
            self.stop(process)

    def stop_all(self) -> None:
        for process in reversed(list(self.running)):
            self.stop(process)

    def check_alive(self, *processes: NodeProcess) -> None:
        for process in processes:
            if process.returncode is not None:
                raise SystemExit(f"demo: {process.name} exited:\n{process.output()}")


class Watcher(SideNode):
    """An rclpy node in the demo process that reads /clock and sim/score."""

    def __init__(self, domain: int) -> None:
        from fan_ros_msgs.msg import HybridAction
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64

        from ..ros import qos

        super().__init__(domain, "demo_watcher")
        self.sim_time = 0.0
        self.score: float | None = None
        self.first_action: float | None = None  # sim time of the policy's first action in this rollout
        self.node.create_subscription(Clock, CLOCK_TOPIC, self._clock, qos.CLOCK)
        self.node.create_subscription(Float64, SCORE_TOPIC, self._score, qos.LATCHED)
        self.node.create_subscription(HybridAction, POLICY_ACTION_TOPIC, self._action, qos.ACTION)

    def _action(self, msg) -> None:
        if self.first_action is None:
            self.first_action = self.sim_time

    def _clock(self, msg) -> None:
        self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _score(self, msg) -> None:
        self.score = msg.data


def step(title: str) -> None:
    print(f"\n=== {title}", flush=True)


def calibration(procs: Processes, watcher: Watcher, out: Path, duration_scale: float) -> Path:
    """Phase 1: the scripted routine through teleop and calibrate on the simulated arms; returns the stats file."""
    from ..config import load_embodiment
    from ..calibration.routine import calibration_routine
    from ..core.stats_file import NormStats

    routine = calibration_routine(load_embodiment(), 0, duration_scale=duration_scale)
    expected_s = sum(t.duration_s for t in routine)
    # lockstep on sim time: the world waits for teleop's command every control period, and teleop answers the
    # state at each period's start, so a busy machine only stretches the wall time (and an idle one runs it faster
    # than real time: real_time_factor 0). Free running, the simulation
    # fell behind teleop's wall-clock commands under load and the actions (command minus measured) came out 3-10x
    # too wide: a q(C) that squeezed the task's motion into a sliver of [-1, 1].
    # (no cameras and no perception: calibration records joint states and actions only, and every message the
    # bridge publishes costs each lockstep period time)
    bridge = procs.start("sim_bridge_calibration", "sim_bridge.node", scene="tabletop", seed=0, lockstep=True,
                         real_time_factor=0.0, lockstep_timeout_s=LOCKSTEP_TIMEOUT_S,
                         record_dir=out / "bags" / "sim_calibration",
                         cameras=[], perception_rate_hz=0.0)
    calibrate = procs.start("calibrate", "fan_ros.nodes.calibrate", session="demo", bag_root=out / "bags" / "calibration",
                            stats_dir=out / "stats", use_sim_time=True)
    teleop = procs.start("teleop", "fan_ros.nodes.teleop", source="scripted", drive_calibration=True,
                         freeze_name="demo_calibration", exit_when_done=True, duration_scale=duration_scale,
                         use_sim_time=True)
    deadline = time.monotonic() + 480
    with Progress("calibration routine", round(expected_s), "s of sim time") as progress:
        while teleop.returncode is None:
            procs.check_alive(bridge, calibrate)
            if time.monotonic() > deadline:
                raise SystemExit("demo: the scripted calibration did not finish within 8 minutes")
            watcher.spin_for(1.0)
            progress.set(min(round(watcher.sim_time), round(expected_s)))
    if teleop.returncode != 0:
        procs.check_alive(teleop)
    for process in (teleop, calibrate, bridge):
        procs.stop(process)
    stats_file = out / "stats" / "demo_calibration.json"
    stats = NormStats.load(stats_file)
    print(f"froze {stats_file}: {stats.fingerprint} from {stats.provenance.get('action_samples')} action samples "
          f"of {len(stats.provenance.get('bags', []))} trajectories")
    return stats_file


def train_policy(out: Path, stats_file: Path, kind: str, demos: int, steps: int) -> Path:
    """Phase 2: demonstrations from the simulator and behaviour cloning under the frozen statistics."""
    from .main import main as fan_ros
    from ..config import load_embodiment
    from ..core.stats_file import NormStats
    from ..policy.train import train_bc
    from ..demos.load import load_demos

    from ..policy.threads import torch_threads

    stats = NormStats.load(stats_file)
    threads = torch_threads("training")  # 1: with torch's default (a thread per core) another busy process made
    # the demo's training wait on its own threads, 0.5 steps/s instead of 90
    cameras = POLICY_CAMERAS if kind == "camera" else ()
    argv = ["sim", "demos", "--task", TASK, "-n", str(demos), "-o", str(out / "demos")]
    if cameras:
        argv += ["--cameras", ",".join(cameras), "--image-size", str(POLICY_IMAGE_SIZE)]
    if fan_ros(argv) != 0:
        raise SystemExit("demo: recording expert demonstrations failed")
    episodes = load_demos(out / "demos" / f"{TASK}.mcap", load_embodiment(), cameras)
    checkpoint = out / "policy" / TASK
    spec, config = policy_spec(kind, stats)
    config = replace(config, steps=steps)
    with Progress(f"training the {kind} policy", steps, "steps") as progress:
        _, loss = train_bc(episodes, stats, config, stats.protocol, str(checkpoint), tasks=(TASK,), single_arm=True,
                           spec=spec, on_step=lambda done, loss: progress.update(1, loss=loss))
    print(f"trained {checkpoint} (loss {loss:.4f}, {steps} steps, {threads} torch thread(s)) under {stats.fingerprint}")
    return checkpoint


def policy_spec(kind: str, stats):
    """(observation spec, learner config) of the demo's policy."""
    from sim_bridge.scenes import observed_objects
    from sim_bridge.tasks import get_task

    from ..policy.context import CONTEXT_DIM, CONTEXT_LAYOUT
    from ..policy.features import ObservationSpec
    from ..policy.train import TrainConfig

    if kind == "camera":
        # the button's place varies with the seed and only the cameras show it
        spec = ObservationSpec(len(stats.state.names), tasks=(TASK,), cameras=POLICY_CAMERAS, image_size=POLICY_IMAGE_SIZE)
        return spec, TrainConfig(head="flow", chunk=8, hidden=128, layers=3, batch_size=128)
    task = get_task(TASK)
    spec = ObservationSpec(len(stats.state.names), CONTEXT_DIM, CONTEXT_LAYOUT, (TASK,),
                           objects=tuple(observed_objects(task.scene)), horizon_s=task.horizon_s)
    from ..study.runner import StudyConfig

    return spec, StudyConfig().train  # the study's learner, trained from scratch (the demo sets the steps)


def replan_every(kind: str) -> int:
    """Actions executed per chunk before the policy plans again, live and offline: the study's for the perception
    policy, every step for the camera policy."""
    from ..study.runner import StudyConfig

    return StudyConfig().execute if kind == "perception" else 1


def rollout(procs: Processes, watcher: Watcher, out: Path, stats_file: Path, checkpoint: Path, kind: str,
            index: int) -> tuple[float, Path, int]:
    """Phase 3, one rollout: the nodes up, the task played to its horizon; (score, bags folder, actions)."""
    from sim_bridge.tasks import get_task

    from ..bagio.reader import bag_info

    horizon = get_task(TASK).horizon_s
    seed = 1000 + index
    watcher.score = None
    record = out / "bags" / f"deployment_{index}"
    watcher.sim_time = 0.0  # (the last bridge's /clock was drained when it stopped)
    watcher.first_action = None
    # all three at once: the lockstep bridge holds the world at t = 0 until the policy has connected, and the
    # task's horizon counts from the policy's first action (it holds until the latched statistics reach it)
    server = procs.start(f"stats_server_rollout{index}", "fan_ros.nodes.stats_server", stats_file=stats_file,
                         record_dir=record)
    policy = procs.start(f"policy_rollout{index}", "fan_ros.nodes.policy", checkpoint=checkpoint, use_sim_time=True,
                         record_dir=record, replan_every=replan_every(kind))
    if kind == "camera":  # the policy's cameras at their size, often enough that they never go stale
        cameras = dict(cameras=[*POLICY_CAMERAS, VIDEO_CAMERA], camera_width=96, camera_height=96, camera_rate_hz=15.0)
    else:
        cameras = dict(cameras=[VIDEO_CAMERA], camera_width=VIDEO_SIZE[0], camera_height=VIDEO_SIZE[1],
                       camera_rate_hz=VIDEO_RATE_HZ)
    # lockstep: the simulated world waits at t = 0 for the policy to connect and then for its command every
    # control period, so neither discovery nor a busy machine takes time from the task (free running, the
    # first joint state reached the policy up to 2 s late, and late ticks cost it steps)
    bridge = procs.start(f"sim_bridge_rollout{index}", "sim_bridge.node", task=TASK, seed=seed, record_dir=record,
                         lockstep=True, real_time_factor=0.0, **cameras)  # as fast as the policy answers
    deadline = time.monotonic() + 120
    with Progress(f"rollout {index} (seed {seed})", round(horizon, 1), "s of sim time") as progress:
        # the policy's episode is the task's horizon from its first action
        while watcher.sim_time < (watcher.first_action or 0.0) + horizon + 0.1:
            procs.check_alive(bridge, server, policy)
            if time.monotonic() > deadline:
                raise SystemExit("demo: the rollout did not reach the task horizon within 2 minutes")
            watcher.spin_for(0.2)
            progress.set(round(min(watcher.sim_time - (watcher.first_action or 0.0), horizon), 1),
                         **({"score": watcher.score} if watcher.score is not None else {}))
    procs.stop_together(policy, server)
    watcher.score = None
    procs.stop(bridge)  # publishes the final score as it shuts down
    until = time.monotonic() + 2.0
    while watcher.score is None and time.monotonic() < until:
        watcher.spin_for(0.05)
    if watcher.score is None:
        raise SystemExit(f"demo: no final score from the bridge (see {procs.logs})")
    acted = bag_info(record / "policy.mcap").topics.get("/" + POLICY_ACTION_TOPIC)
    if acted is None or acted.count == 0:
        raise SystemExit(f"demo: the policy never acted in rollout {index} (see {procs.logs})")
    return watcher.score, record, acted.count


def offline_scores(checkpoint: Path, stats, kind: str, rollouts: int) -> list[float]:
    """The live rollouts' seeds scored offline in this process through the same deployed runtime (`fan_ros sim
    eval`): a live score far below these points at the live loop, not at the policy."""
    from sim_bridge.tasks import get_task

    from ..config import load_embodiment
    from ..study.evaluate import evaluate_checkpoint

    seeds = [1000 + index for index in range(rollouts)]
    with Progress("offline evaluation (same seeds)", rollouts, "rollouts") as progress:
        evaluation = evaluate_checkpoint(str(checkpoint), stats, load_embodiment(), get_task(TASK), seeds,
                                         execute=replan_every(kind),
                                         on_rollout=lambda seed, score: progress.update(1, score=score))
    return evaluation.scores


def pictures(record: Path, index: int) -> tuple[Path, Path]:
    """The rollout's GIF (front camera, time, score, holds) and PNG (joints, normalized actions)."""
    from ..viz import plot_rollout, write_video

    bags = [record / "sim_bridge_images.mcap", record / "sim_bridge.mcap", record / "policy.mcap"]
    video = write_video(bags, VIDEO_CAMERA, record.parent.parent / "pictures" / f"rollout_{index}.gif")
    plot = plot_rollout([record / "policy.mcap"], record.parent.parent / "pictures" / f"rollout_{index}.png",
                        f"{TASK} rollout {index}: commanded vs measured joints; normalized actions against [-1, 1]")
    return video.path, plot.path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The live demo's knobs (on `fan_ros demo`'s parser)."""
    parser.add_argument("--policy", choices=("perception", "camera"), default="perception",
                        help="perception (default): joint state + perceived poses; camera: joint state + two cameras")
    parser.add_argument("--duration-scale", type=float, default=1.0, help="speed of the calibration routine (default 1.0; <1 faster; "
                        "faster motions widen q(C): at 0.6 the action intervals were twice as wide and the policy "
                        "trained under them scored 0)")
    parser.add_argument("--rollouts", type=int, default=10, help="policy rollouts to score live (default 10), seeds "
                        "1000..; the same seeds are also scored offline (`fan_ros sim eval`)")
    parser.add_argument("--demos", type=int, default=80, help="expert demonstrations to train on (default 80)")
    parser.add_argument("--steps", type=int, help="optimizer steps of the policy's training (default 6000; "
                        "camera 3000)")


def run(args: argparse.Namespace) -> int:
    """The live demo with `fan_ros demo`'s parsed arguments (output, policy, duration_scale, rollouts, demos,
    steps)."""
    steps = args.steps or (6000 if args.policy == "perception" else 3000)
    if args.rollouts < 1 or args.demos < 1 or steps < 1:
        raise UsageError("--rollouts, --demos and --steps must be at least 1")
    started = time.monotonic()
    out = Path(args.output) if args.output else ROOT / "build" / "demo" / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    domain = int(os.environ.get("ROS_DOMAIN_ID") or random.randint(1, 100))
    procs = Processes(out / "logs", ros_env(domain))
    watcher = Watcher(domain)
    try:
        step(f"1. calibration in the simulator (ROS_DOMAIN_ID={domain}; logs in {out / 'logs'})")
        stats_file = calibration(procs, watcher, out, args.duration_scale)
        print(f"({time.monotonic() - started:.0f} s so far)")
        what = ("joint state + perceived object and tcp poses + phase" if args.policy == "perception"
                else f"joint state + {', '.join(POLICY_CAMERAS)}")
        step(f"2. a {args.policy} policy for {TASK} ({what}): {args.demos} expert demonstrations, behaviour cloning "
             "under q(C)")
        checkpoint = train_policy(out, stats_file, args.policy, args.demos, steps)
        print(f"({time.monotonic() - started:.0f} s so far)")
        step(f"3. deployment: stats_server + policy on {TASK} in the simulator, {args.rollouts} rollouts")
        scores = []
        for index in range(args.rollouts):
            score, record, actions = rollout(procs, watcher, out, stats_file, checkpoint, args.policy, index)
            scores.append(score)
            gif, png = pictures(record, index)
            print(f"rollout {index} (seed {1000 + index}): score {score:.1f} / 100 after {actions} policy actions; "
                  f"{gif.name}, {png.name}")
        from ..core.stats_file import NormStats

        stats = NormStats.load(stats_file)
        fingerprint = stats.fingerprint
        offline = offline_scores(checkpoint, stats, args.policy, len(scores))
        print(f"""
=== done in {time.monotonic() - started:.0f} s
calibration bags : {out / 'bags' / 'calibration' / 'demo'}
frozen stats     : {stats_file}
fingerprint      : {fingerprint}
policy           : {checkpoint} ({args.policy}; trained under that fingerprint)
deployment bags  : {out / 'bags'}/deployment_*
pictures         : {out / 'pictures'}/rollout_*.gif, rollout_*.png
{TASK} score    : {sum(scores) / len(scores):.1f} / 100 mean over {len(scores)} live rollouts ({', '.join(f'{s:.0f}' for s in scores)})
offline, same seeds: {sum(offline) / len(offline):.1f} / 100 (`fan_ros sim eval`: {', '.join(f'{s:.0f}' for s in offline)})""")
        return 0
    finally:
        procs.stop_all()
        watcher.close()
