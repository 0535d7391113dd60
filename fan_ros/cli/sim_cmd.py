"""`fan_ros sim`: the simulated task suite (sim_bridge): list the tasks, record expert demonstrations as bags.

sim_bridge (and so pybullet) is imported only inside the commands, so the rest of the CLI runs without it.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


from ..config import DEFAULT_EMBODIMENT, load_embodiment
from .commands import add_command
from .errors import UsageError

#: `fan_ros sim --help`'s examples: the group has no run function whose docstring could hold them.
EPILOG = """\
examples:
  fan_ros sim tasks
  fan_ros sim demos --task press_button -n 20 -o build/demos         # -> build/demos/press_button.mcap
  fan_ros sim demos --task press_button -n 20 -o build/demos_ideal --hand 0    # the ideal scripted expert
  fan_ros stats compute build/demos/press_button.mcap --protocol dataset -o build/q_press.json
  fan_ros sim eval build/policies/press_small --stats build/tour/my_calibration.json --seeds 1000-1019
"""


def register(sub: argparse._SubParsersAction) -> None:
    sim = sub.add_parser("sim", help="the simulated task suite: list tasks, record expert demonstrations, evaluate a checkpoint",
                         description=__doc__, epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    ssub = sim.add_subparsers(dest="sim_command", metavar="ACTION", required=True)
    add_command(ssub, "tasks", cmd_tasks).add_argument("--json", action="store_true", help="print the list as JSON")
    p = add_command(ssub, "demos", cmd_demos)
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
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT, help="embodiment name or YAML path (default piper_x_bimanual)")
    p.add_argument("-v", "--verbose", action="store_true", help="a line per episode (score, stages reached)")
    p = add_command(ssub, "eval", cmd_eval)
    p.add_argument("checkpoint", help="a fan_ros policy checkpoint folder (metadata.json + model.safetensors)")
    p.add_argument("--stats", required=True, metavar="FILE",
                   help="the frozen statistics it was trained under (refused when the fingerprint differs)")
    p.add_argument("--task", default="", help="the task to score (default: the checkpoint's first task)")
    p.add_argument("--seeds", default="1000-1019", metavar="A-B",
                   help="evaluation seeds, a range A-B or a list A,B,C (default 1000-1019; keep them apart from the "
                   "demonstrations' seeds, which start at 0)")
    p.add_argument("--execute", type=int, default=0, metavar="N",
                   help="actions executed per chunk before replanning (default: the study's, 8, capped at the chunk)")
    p.add_argument("--noise-seed", type=int, default=0, help="seed of the flow head's sampling noise (default 0)")
    p.add_argument("--gifs", metavar="DIR", help="also write each rollout's front camera as DIR/seed_<seed>.gif")
    p.add_argument("--json", action="store_true", help="print the scores as JSON")
    p.add_argument("--embodiment", default=DEFAULT_EMBODIMENT, help="embodiment name or YAML path (default piper_x_bimanual)")


def cmd_tasks(args: argparse.Namespace) -> int:
    """list the tasks: single-arm or bimanual, horizon, scene, rubric

    examples:
      fan_ros sim tasks
      fan_ros sim tasks --json > tasks.json
    """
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


def cmd_demos(args: argparse.Namespace) -> int:
    """run N scripted-expert episodes of a task and write them as one MCAP bag, DIR/TASK.mcap

    Records what a teleoperated dataset holds: `teleop/action` HybridAction at 30 Hz (the hybrid action of the
    expert's joint targets against the measured position at each control step; single-arm tasks with the left seven
    dims clamped to zero), `left|right/joint_states_single` JointState at every 200 Hz physics step,
    `sim/object_poses` PoseArray at each control step (the scene's objects in the order the bag metadata's `objects`
    lists; what the study's low-dimensional policy sees instead of images), and a `fan/episode` UInt32 at each
    episode start. Episode i uses seed SEED + i.

    examples:
      fan_ros sim demos --task press_button -n 40 -o build/demos      # ~11 s
      fan_ros sim demos --task press_button -n 20 -o build/demos_cam --cameras cam_head --image-size 32
      fan_ros sim demos --task place_cola -n 10 -o build/demos --hand 0 -v   # the ideal expert, a line per episode
    """
    from sim_bridge.tasks import get_task

    from ..demos.record import record_demonstrations
    from .progress import Progress

    path = Path(args.output) / f"{get_task(args.task).name}.mcap"
    if args.episodes < 1:
        raise UsageError(f"-n/--episodes must be at least 1, got {args.episodes}")
    if path.exists() and not args.force:
        raise UsageError(f"{path}: exists already; pass --force to overwrite it")

    def log(line: str) -> None:
        if args.verbose or not line.startswith("episode "):
            print(line, flush=True)

    with Progress(f"recording {args.task} demonstrations", args.episodes, "episodes") as progress:
        record_demonstrations(args.task, args.episodes, args.seed, path, load_embodiment(args.embodiment),
                              overwrite=args.force, log=log, noise=args.noise,
                              cameras=[c for c in args.cameras.split(",") if c], image_size=args.image_size,
                              hand=args.hand, on_episode=lambda i, score: progress.update(1, score=score))
    return 0


def parse_seeds(text: str) -> list[int]:
    """'1000-1019' or '3,5,9' (or a mix, '1-3,7'): the seeds (whole numbers >= 0), in order; refuses anything else."""
    seeds: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        bounds = part.split("-")
        if not part or len(bounds) > 2 or not all(b.strip().isdigit() for b in bounds):
            raise UsageError(f"--seeds {text!r}: use a range A-B or a list A,B,C of whole numbers >= 0")
        first, last = int(bounds[0]), int(bounds[-1])
        if last < first:
            raise UsageError(f"--seeds {text!r}: the range {part} runs backwards")
        seeds.extend(range(first, last + 1))
    return seeds


def cmd_eval(args: argparse.Namespace) -> int:
    """score a checkpoint on a simulated task offline, through the deployed runtime

    What the policy node does on the robot, in one process and without ROS: per seed a fresh simulated world (as the
    sim bridge makes it), the statistics checked against the checkpoint's fingerprint, the state normalized, a chunk
    inferred every --execute steps, each action denormalized and clamped, the task's rubric scoring it. Prints one
    line per seed and the mean; a rollout ends at the task's horizon or when its score reaches 100 (with --gifs it
    plays to the horizon, so the video shows what follows). The lerobot-eval of fan_ros.

    examples:
      fan_ros sim eval build/policies/press_small --stats build/tour/my_calibration.json
      fan_ros sim eval build/demo/<time>/policy/press_button --stats build/demo/<time>/stats/demo_calibration.json \
          --seeds 1000-1009 --gifs build/eval_gifs
    """
    from sim_bridge.tasks import get_task

    from ..core.stats_file import NormStats
    from ..policy.checkpoint import load_metadata
    from ..policy.threads import torch_threads
    from ..study.evaluate import evaluate_checkpoint
    from ..study.runner import StudyConfig

    seeds = parse_seeds(args.seeds)
    metadata = load_metadata(args.checkpoint)
    task_name = args.task or (metadata.tasks[0] if metadata.tasks else "")
    if not task_name:
        raise UsageError(f"{args.checkpoint}: the checkpoint names no task; pass --task (see `fan_ros sim tasks`)")
    task = get_task(task_name)
    stats = NormStats.load(args.stats)
    if stats.fingerprint != metadata.fingerprint:
        raise UsageError(f"{args.stats}: statistics {stats.fingerprint} are not the ones {args.checkpoint} was trained "
                         f"under ({metadata.fingerprint}); the policy node would refuse to act under them")
    torch_threads("inference")
    execute = args.execute or StudyConfig().execute
    evaluation = evaluate_checkpoint(args.checkpoint, stats, load_embodiment(args.embodiment), task, seeds,
                                     execute=execute, noise_seed=args.noise_seed, gif_dir=args.gifs,
                                     on_rollout=None if args.json else
                                     lambda seed, score: print(f"seed {seed}: {score:.1f} / 100", flush=True))
    if args.json:
        print(json.dumps({"checkpoint": str(args.checkpoint), "task": task.name, "seeds": seeds,
                          "scores": evaluation.scores, "mean": evaluation.mean,
                          "saturation": evaluation.saturation, "nonfinite": evaluation.nonfinite}, indent=2))
    else:
        print(f"{task.name}: {evaluation.mean:.1f} / 100 mean over {len(seeds)} seeds "
              f"({', '.join(f'{s:.0f}' for s in evaluation.scores)}); normalized actions outside [-1, 1]: "
              f"{evaluation.saturation:.1%}" + (f"; GIFs in {args.gifs}" if args.gifs else ""))
    return 0
