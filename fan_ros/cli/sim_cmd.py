"""`fan_ros sim`: the simulated task suite (sim_bridge): list the tasks, record expert demonstrations as bags.

sim_bridge (and so pybullet) is imported only inside the commands, so the rest of the CLI runs without it.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..config import load_embodiment

#: Log time of the first episode (ns): a fixed epoch, so the same command writes the same bytes.
T0_NS = 1_700_000_000 * 10**9
#: Gap between consecutive episodes in a bag (ns).
EPISODE_GAP_NS = 10**9
#: The scene's object poses at each control step (geometry_msgs/PoseArray, order = metadata `objects`).
OBJECT_POSES_TOPIC = "sim/object_poses"


def camera_topic(camera: str) -> str:
    """Where a demonstrations bag (and the sim bridge) puts a camera's colour frames."""
    return f"{camera}/color/image_raw"


def scene_object_names(scene: str) -> list[str]:
    """What a scene's object poses report, in their fixed order: each object of sim_bridge.scenes.SCENES
    followed by its moving parts (a hinged flap, a lever)."""
    from sim_bridge.scenes import observed_objects

    return observed_objects(scene)

EPILOG = """\
examples:
  fan_ros sim tasks
  fan_ros sim demos --task press_button -n 20 -o build/demos         # -> build/demos/press_button.mcap
  fan_ros sim demos --task press_button -n 20 -o build/demos_ideal --hand 0    # the ideal scripted expert
  fan_ros stats compute build/demos/press_button.mcap --protocol dataset -o build/q_press.json
"""


def register(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="the simulated task suite: list tasks, record expert demonstrations",
                         description=__doc__, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    ssub = sim.add_subparsers(dest="sim_command", metavar="ACTION", required=True)
    p = ssub.add_parser("tasks", help="list the tasks: single-arm or bimanual, horizon, scene, rubric",
                        epilog="examples:\n  fan_ros sim tasks\n  fan_ros sim tasks --json > tasks.json",
                        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--json", action="store_true", help="print the list as JSON")
    p.set_defaults(func=cmd_tasks)
    p = ssub.add_parser(
        "demos", help="run N scripted-expert episodes of a task and write them as one MCAP bag, DIR/TASK.mcap",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Records what a teleoperated dataset holds: `teleop/action` HybridAction at 30 Hz (the hybrid "
        "action of the expert's joint targets against the measured position at each control step; single-arm tasks "
        "with the left seven dims clamped to zero), `left|right/joint_states_single` JointState at every 200 Hz "
        "physics step, `sim/object_poses` PoseArray at each control step (the scene's objects in the order the bag "
        "metadata's `objects` lists; what the study's low-dimensional policy sees instead of images), and a "
        "`fan/episode` UInt32 at each episode start. Episode i uses seed SEED + i.",
        epilog="examples:\n  fan_ros sim demos --task press_button -n 40 -o build/demos      # ~11 s\n"
        "  fan_ros sim demos --task press_button -n 20 -o build/demos_cam --cameras cam_head --image-size 32\n"
        "  fan_ros sim demos --task place_cola -n 10 -o build/demos --hand 0 -v   # the ideal expert, a line per episode",
    )
    p.add_argument("--task", required=True, help="task name (see `fan_ros sim tasks`)")
    p.add_argument("-n", "--episodes", type=int, default=10, help="number of episodes (default 10)")
    p.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for TASK.mcap")
    p.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    p.add_argument("--force", action="store_true", help="overwrite an existing DIR/TASK.mcap")
    p.add_argument("--noise", type=float, default=0.0, metavar="RAD",
                   help="std of correlated noise added to the executed joint commands (the bag records the expert's "
                   "intended command); 0 = none (default)")
    p.add_argument("--hand", type=float, default=1.0, metavar="SCALE",
                   help="scale of the teleoperator's hand variation (smooth drift on every joint of the active arms, "
                   "as a person on a master arm commands; sim_bridge/teleoperator.py): 1 = a person (default), "
                   "0 = the ideal scripted expert")
    p.add_argument("--cameras", default="", metavar="CAM[,CAM..]",
                   help="also record these cameras' frames at each control step as CAM/color/image_raw (rgb8), for "
                   "policies with an image encoder (the sim bridge's namespaces: cam_head, cam_front, cam_left_wrist, "
                   "cam_right_wrist), e.g. cam_head,cam_right_wrist; default none")
    p.add_argument("--image-size", type=int, default=64, metavar="PX",
                   help="side of the square camera frames recorded with --cameras (default 64)")
    p.add_argument("--embodiment", default="piper_x_bimanual", help="embodiment name or YAML path")
    p.add_argument("-v", "--verbose", action="store_true", help="a line per episode (score, stages reached)")
    p.set_defaults(func=cmd_demos)


def cmd_tasks(args: argparse.Namespace) -> int:
    from sim_bridge.tasks import CONTROL_HZ, TASKS

    rows = []
    for name, cls in TASKS.items():
        task = cls()
        rows.append({"name": name, "single_arm": task.single_arm, "horizon": task.horizon,
                     "horizon_s": task.horizon_s, "control_hz": CONTROL_HZ, "scene": task.scene,
                     "description": task.description, "rubric": task.rubric_text(),
                     "perturbation": task.perturbation})
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    print(f"{'task':<14}{'single_arm':>11}{'horizon':>9}  {'scene':<14}description")
    for r in rows:
        print(f"{r['name']:<14}{str(r['single_arm']):>11}{r['horizon']:>9}  {r['scene']:<14}{r['description']}")
        print(f"{'':<14}{'':>11}{r['horizon_s']:>8.1f}s  rubric: {r['rubric']}")
    return 0


def write_demonstrations(path: Path, task, trajectories: Sequence, embodiment, *, seed: int,
                         overwrite: bool = False, commands: Sequence[np.ndarray] | None = None,
                         noise: float = 0.0, kind: str = "demonstrations", extra: dict | None = None) -> int:
    """One bag of `trajectories` (sim_bridge.tasks.Trajectory, recorded with record_states) in the
    demonstrations layout; returns the number of messages written. `commands[i]` (steps, 14), when given, are
    the joint targets the demonstrator meant at each step of episode i (the recorded action), where the robot
    executed a perturbed version (see record_demonstrations); by default the recorded action is what was sent."""
    from sim_bridge.tasks import control_step
    from sim_bridge.world import ARMS, JOINT_NAMES, STEP_NS, camera_namespace

    from ..bagio.samples import EPISODE_TOPIC
    from ..bagio.typestore import fan_typestore
    from ..bagio.writer import BagWriter

    types = fan_typestore().types
    JointState, Header, Stamp = (types["sensor_msgs/msg/JointState"], types["std_msgs/msg/Header"],
                                 types["builtin_interfaces/msg/Time"])
    HybridAction, UInt32 = types["fan_ros_msgs/msg/HybridAction"], types["std_msgs/msg/UInt32"]
    PoseArray, Pose = types["geometry_msgs/msg/PoseArray"], types["geometry_msgs/msg/Pose"]
    Point, Quaternion = types["geometry_msgs/msg/Point"], types["geometry_msgs/msg/Quaternion"]
    Image = types["sensor_msgs/msg/Image"]
    objects = scene_object_names(task.scene)
    rendered = sorted(trajectories[0].images[0]) if trajectories and trajectories[0].images else []
    cameras = [camera_namespace(c) for c in rendered]  # the namespaces the sim bridge publishes them under
    names = list(embodiment.names)
    width = len(JOINT_NAMES)
    meta = {
        "kind": kind, "task": task.name, "episodes": len(trajectories), "seed": seed,
        "episode_seeds": [t.seed for t in trajectories], "scores": [t.score for t in trajectories],
        "single_arm": task.single_arm, "horizon": task.horizon, "control_hz": 30, "state_rate_hz": 200,
        "scene": task.scene, "objects": objects, "object_poses_topic": OBJECT_POSES_TOPIC,
        "perturbation": task.perturbation, "rubric": task.rubric_text(),
        "embodiment": embodiment.name, "generator": "fan_ros sim demos", "log_time": "fixed epoch + sim time",
        "execution_noise_rad": noise, "cameras": cameras, **(extra or {}),
    }

    def header(t_ns: int):
        return Header(stamp=Stamp(sec=t_ns // 10**9, nanosec=t_ns % 10**9), frame_id="")

    t0 = T0_NS
    with BagWriter(path, metadata=meta, overwrite=overwrite, fsync=False) as writer:
        for episode, traj in enumerate(trajectories):
            intended = traj.targets if commands is None else embodiment.within_limits(np.asarray(commands[episode]))
            writer.write(EPISODE_TOPIC, UInt32(data=episode), t0)
            action_at = {control_step(k): k for k in range(traj.steps)}  # physics step -> control step
            for n, state in zip(traj.state_steps, traj.states):
                t_ns = t0 + int(n) * STEP_NS
                for i, arm in enumerate(ARMS):
                    sl = slice(width * i, width * (i + 1))
                    writer.write(f"{arm}/joint_states_single", JointState(
                        header=header(t_ns), name=list(JOINT_NAMES), position=state[0, sl].copy(),
                        velocity=state[1, sl].copy(), effort=state[2, sl].copy()), t_ns)
                k = action_at.get(int(n))
                if k is not None:
                    action = embodiment.hybrid_action(intended[k], traj.q[k])
                    if task.single_arm:
                        action = embodiment.clamp_single_arm(action)
                    writer.write("teleop/action", HybridAction(
                        header=header(t_ns), names=names, values=np.asarray(action, dtype=np.float64),
                        normalized=False, stats_fingerprint=""), t_ns)
                    poses = traj.frames[k].objects
                    writer.write(OBJECT_POSES_TOPIC, PoseArray(header=Header(stamp=header(t_ns).stamp, frame_id="world"), poses=[
                        Pose(position=Point(x=float(poses[o][0][0]), y=float(poses[o][0][1]), z=float(poses[o][0][2])),
                             orientation=Quaternion(x=float(poses[o][1][0]), y=float(poses[o][1][1]),
                                                    z=float(poses[o][1][2]), w=float(poses[o][1][3])))
                        for o in objects]), t_ns)
                    for camera, name in zip(cameras, rendered):
                        frame = traj.images[k][name]
                        writer.write(camera_topic(camera), Image(
                            header=Header(stamp=header(t_ns).stamp, frame_id=f"{camera}_color_optical_frame"),
                            height=frame.shape[0], width=frame.shape[1], encoding="rgb8", is_bigendian=0,
                            step=frame.shape[1] * 3, data=np.ascontiguousarray(frame).reshape(-1)), t_ns)
            t0 += int(traj.state_steps[-1]) * STEP_NS + EPISODE_GAP_NS
        return writer.message_count


class NoisyExpert:
    """The scripted expert as a teleoperator (sim_bridge.teleoperator.TeleoperatedExpert: the expert's targets
    through a person's unsteady hand, scaled by `hand`), optionally with execution noise: the robot executes
    the teleoperator's command plus temporally correlated noise (an AR(1) process at the control rate,
    correlation CORRELATION per step, stationary std `scale` rad) on the active arms' six joints, while
    `intended` keeps what the teleoperator commanded (the recorded action). Recording the intended command
    against the perturbed state teaches a cloned policy to correct deviations from the demonstrated path (noise
    injection, as in DART); without it every demonstration visits one state per instant and a policy never sees
    how to come back."""

    CORRELATION = 0.9

    def __init__(self, task, world, scale: float, seed: int, embodiment, hand: float = 1.0) -> None:
        from sim_bridge.teleoperator import TeleoperatedExpert

        self.task, self.world, self.scale = task, world, float(scale)
        self.teleoperator = TeleoperatedExpert(lambda obs: task.expert(world), single_arm=task.single_arm,
                                               seed=seed, scale=hand)
        self.rng = np.random.default_rng([int(seed), 7919])
        self.mask = ~embodiment.gripper_mask & (embodiment.single_arm_mask if task.single_arm else True)
        self.offset = np.zeros(embodiment.dim)
        self.intended: list[np.ndarray] = []

    def __call__(self, obs: dict) -> np.ndarray:
        target = self.teleoperator(obs)
        self.intended.append(target.copy())
        if self.scale <= 0:
            return target
        c = self.CORRELATION
        self.offset = c * self.offset + np.sqrt(1 - c * c) * self.rng.normal(0.0, self.scale, self.offset.shape)
        return target + np.where(self.mask, self.offset, 0.0)


def record_demonstrations(task_name: str, episodes: int, seed: int, path: Path, embodiment, *,
                          overwrite: bool = False, log=print, noise: float = 0.0, cameras: Sequence[str] = (),
                          image_size: int = 64, hand: float = 1.0,
                          on_episode: Callable[[int, float], None] | None = None) -> tuple[Path, np.ndarray]:
    """Run `episodes` scripted-expert rollouts of a task (seeds seed, seed + 1, ...) and write them as one bag.
    The expert is teleoperated through a person's unsteady hand (sim_bridge.teleoperator; `hand` scales its
    variation, 0 = the ideal expert); with `noise` > 0 (rad) the executed commands are perturbed as well
    (NoisyExpert) and the bag records the teleoperator's commands; `cameras` are rendered at image_size x
    image_size at every control step and recorded too. `on_episode(index, score)` follows the recording.
    Returns (path, expert scores)."""
    from sim_bridge.tasks import get_task, rollout
    from sim_bridge.world import BimanualWorld, camera_of_namespace

    from ..core.errors import FanError

    if episodes < 1:
        raise FanError(f"-n/--episodes must be at least 1, got {episodes}")
    task = get_task(task_name)
    if path.exists() and not overwrite:
        raise FanError(f"{path}: exists already; pass --force to overwrite it")
    started = time.monotonic()
    if not noise >= 0:
        raise FanError(f"--noise must be >= 0 rad, got {noise}")
    if not hand >= 0:
        raise FanError(f"--hand must be >= 0 (a scale of the hand's variation), got {hand}")
    try:
        rendered = tuple(camera_of_namespace(c) for c in cameras)
    except FanError as exc:
        raise FanError(f"--cameras: {exc}") from exc
    if cameras and not 16 <= image_size <= 512:
        raise FanError(f"--image-size must be 16..512 pixels, got {image_size}")
    trajectories, commands = [], []
    with BimanualWorld(seed, task.scene, renderer="tiny", camera_width=image_size, camera_height=image_size) as world:
        for i in range(episodes):
            demonstrator = NoisyExpert(task, world, noise, seed + i, embodiment, hand=hand)
            score, traj = rollout(world, task, seed + i, demonstrator, record_states=True, cameras=rendered)
            trajectories.append(traj)
            commands.append(np.array(demonstrator.intended))
            log(f"episode {i:3d}  seed {seed + i:5d}  score {score:5.1f}  ({traj.steps} steps; "
                f"{', '.join(name for name, _ in traj.stages) or 'no stage reached'})")
            if on_episode is not None:
                on_episode(i, score)
    count = write_demonstrations(path, task, trajectories, embodiment, seed=seed, overwrite=overwrite,
                                 commands=commands if noise > 0 else None, noise=noise,
                                 extra={"hand_variation": hand_metadata(hand)})
    scores = np.array([t.score for t in trajectories])
    log(f"{task.name}: expert score mean {scores.mean():.1f} (min {scores.min():.1f}, max {scores.max():.1f}) "
        f"over {len(scores)} episodes")
    log(f"wrote {path} ({count} messages, {len(trajectories)} episodes, {time.monotonic() - started:.1f} s)")
    return path, scores


def hand_metadata(scale: float) -> dict:
    """What a bag's metadata says of the teleoperator's hand (sim_bridge.teleoperator)."""
    from sim_bridge.teleoperator import HAND_FADE_IN_S, HAND_STD, HAND_TIME_CONSTANT_S

    return {"scale": float(scale), "std_per_arm": [float(v) for v in HAND_STD * scale],
            "time_constant_s": HAND_TIME_CONSTANT_S, "fade_in_s": HAND_FADE_IN_S}


def cmd_demos(args: argparse.Namespace) -> int:
    from sim_bridge.tasks import get_task

    from .progress import Progress

    path = Path(args.output) / f"{get_task(args.task).name}.mcap"

    def log(line: str) -> None:
        if args.verbose or not line.startswith("episode "):
            print(line, flush=True)

    with Progress(f"recording {args.task} demonstrations", args.episodes, "episodes") as progress:
        record_demonstrations(args.task, args.episodes, args.seed, path, load_embodiment(args.embodiment),
                              overwrite=args.force, log=log, noise=args.noise,
                              cameras=[c for c in args.cameras.split(",") if c], image_size=args.image_size,
                              hand=args.hand, on_episode=lambda i, score: progress.update(1, score=score))
    return 0
