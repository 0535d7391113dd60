"""The deployable policy's image encoder against the same policy without it, in one run: record expert
demonstrations with camera frames, train both under the simulator's frozen q(C), score both on unseen seeds,
and print training throughput, inference time and the scores.

    python bench/vision_policy.py [--task press_button] [--demos 40] [--steps 5000] [--size 32]
        [--cameras cam_head,cam_right_wrist] [--rollouts 10] [--out build/bench/vision]

"blind" sees the normalized joint state and the task, "vision" the same plus the cameras through
fan_ros.policy.models.ImageEncoder; both are flow heads of the same width and train for the same steps.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

# the repo root first: this folder's sim_bridge.py would shadow the package
sys.path[0:1] = [str(Path(__file__).resolve().parents[1])]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="press_button")
    ap.add_argument("--demos", type=int, default=40)
    ap.add_argument("--steps", type=int, default=5000)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--size", type=int, default=32, help="encoder frame size in pixels (frames are recorded at it)")
    ap.add_argument("--cameras", default="cam_head,cam_right_wrist")
    ap.add_argument("--rollouts", type=int, default=10)
    ap.add_argument("--out", default="build/bench/vision")
    args = ap.parse_args()

    import numpy as np
    import torch

    from fan_ros.demos.record import record_demonstrations
    from fan_ros.config import load_embodiment
    from fan_ros.core.stats_file import NormStats
    from fan_ros.policy.features import ObservationSpec, episode_arrays, episode_images
    from fan_ros.policy.train import Learner, TrainConfig
    from fan_ros.demos.load import load_demos
    from fan_ros.study.demos import calibration_file
    from fan_ros.study.evaluate import evaluate
    from fan_ros.study.runner import evaluation_seeds
    from sim_bridge.tasks import get_task
    from sim_bridge.world import BimanualWorld

    torch.set_num_threads(1)
    emb = load_embodiment()
    cameras = tuple(c for c in args.cameras.split(",") if c)
    out = Path(args.out)
    bag = out / f"{args.task}-n{args.demos}-{args.size}px" / f"{args.task}.mcap"
    if not bag.exists():
        bag.parent.mkdir(parents=True, exist_ok=True)
        record_demonstrations(args.task, args.demos, 0, bag, emb, log=lambda line: None, cameras=cameras,
                              image_size=args.size)
    stats = NormStats.load(calibration_file(Path("build/study/cache"), emb, 0, log=lambda line: None))
    episodes = load_demos(bag, emb, cameras)
    task = get_task(args.task)
    config = TrainConfig(chunk=8, hidden=128, layers=3, steps=args.steps, batch_size=args.batch, seed=0)
    print(f"{args.task}: {len(episodes)} demos, {sum(len(e.actions) for e in episodes)} samples, "
          f"cameras {', '.join(cameras)} at {args.size} px, {args.steps} steps of {args.batch}, q(C) {stats.fingerprint[:19]}")
    seeds = evaluation_seeds(args.rollouts)
    for name, spec in (("blind", ObservationSpec(14, tasks=(args.task,))),
                       ("vision", ObservationSpec(14, tasks=(args.task,), cameras=cameras, image_size=args.size))):
        learner = Learner(spec, config)
        arrays = episode_arrays(episodes, stats, spec, config.chunk)
        if spec.cameras:
            arrays = (*arrays, episode_images(episodes, spec))
        report = learner.fit(arrays, config.steps)
        with BimanualWorld(0, task.scene, renderer="tiny", camera_width=args.size, camera_height=args.size) as world:
            started = time.perf_counter()
            result = evaluate(learner, stats, emb, task, world, seeds, execute=4)
            seconds = time.perf_counter() - started
        obs = arrays[0][:1]
        images = arrays[2][:1] if spec.cameras else None
        times = []
        for _ in range(50):
            t0 = time.perf_counter()
            learner.act(obs, None, images)
            times.append(time.perf_counter() - t0)
        print(f"  {name:6s}: score {result.mean:5.1f} (per rollout {[round(s) for s in result.scores]}), "
              f"train {report.samples_per_second:7.0f} samples/s ({report.seconds:.0f} s, final loss {report.final_loss:.4f}), "
              f"inference median {np.median(times) * 1e3:.2f} ms, evaluation {seconds:.0f} s")


if __name__ == "__main__":
    main()
