"""`make demo`: the live FAN pipeline end to end on the simulated robot, headless, no arguments.

1. calibrate: the sim bridge (two PiPER-X arms, four cameras), `calibrate` recording, and `teleop` walking the
   scripted calibration routine through calibrate's services; calibrate freezes q(C) into a stats file;
2. a policy: expert demonstrations of a task from the simulator with camera frames, behaviour cloning of a
   policy that sees the joint state and two cameras (image encoder, flow head) under the frozen q(C) (the
   checkpoint carries its fingerprint);
3. deploy: the bridge with the task, `stats_server` serving the frozen file, `policy` acting at 30 Hz; the
   task's rubric scores each rollout.
Every node records its MCAP; everything lands in a fresh build/demo/<time>/. The offline path on the sample
bags is `python -m fan_ros.demo --offline`.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import random
import sys
import time
from pathlib import Path

from .ros.processes import NodeProcess, SideNode, ros_env, ros_params

ROOT = Path(__file__).resolve().parents[1]
TASK = "press_button"
#: What the demo's policy sees besides the joint state, and at what frame size.
POLICY_CAMERAS = ("cam_head", "cam_right_wrist")
POLICY_IMAGE_SIZE = 32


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
        from rosgraph_msgs.msg import Clock
        from std_msgs.msg import Float64

        from .ros import qos

        super().__init__(domain, "demo_watcher")
        self.sim_time = 0.0
        self.score: float | None = None
        self.node.create_subscription(Clock, "/clock", self._clock, qos.CLOCK)
        self.node.create_subscription(Float64, "sim/score", self._score, qos.LATCHED)

    def _clock(self, msg) -> None:
        self.sim_time = msg.clock.sec + msg.clock.nanosec * 1e-9

    def _score(self, msg) -> None:
        self.score = msg.data


def step(title: str) -> None:
    print(f"\n=== {title}", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("-o", "--output", help="output folder (default: build/demo/<time>)")
    parser.add_argument("--duration-scale", type=float, default=0.6, help="speed of the calibration routine (<1 faster)")
    parser.add_argument("--rollouts", type=int, default=2, help="policy rollouts to score")
    parser.add_argument("--demos", type=int, default=30, help="expert demonstrations to train on")
    parser.add_argument("--steps", type=int, default=3000, help="optimizer steps of the policy's training")
    args = parser.parse_args(argv)
    started = time.monotonic()
    out = Path(args.output) if args.output else ROOT / "build" / "demo" / _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out.mkdir(parents=True, exist_ok=True)
    domain = int(os.environ.get("ROS_DOMAIN_ID") or random.randint(1, 100))
    procs = Processes(out / "logs", ros_env(domain))
    watcher = Watcher(domain)
    cameras = dict(camera_width=96, camera_height=96, camera_rate_hz=10.0)
    try:
        step(f"1. calibration in the simulator (ROS_DOMAIN_ID={domain}; logs in {out / 'logs'})")
        bridge = procs.start("sim_bridge_calibration", "sim_bridge.node", scene="tabletop", seed=0,
                             record_dir=out / "bags" / "sim_calibration", **cameras)
        calibrate = procs.start("calibrate", "fan_ros.nodes.calibrate", session="demo", bag_root=out / "bags" / "calibration",
                                stats_dir=out / "stats")
        teleop = procs.start("teleop", "fan_ros.nodes.teleop", source="scripted", drive_calibration=True,
                             freeze_name="demo_calibration", exit_when_done=True, duration_scale=args.duration_scale)
        deadline = time.monotonic() + 480
        while teleop.returncode is None:
            procs.check_alive(bridge, calibrate)
            if time.monotonic() > deadline:
                raise SystemExit("demo: the scripted calibration did not finish within 8 minutes")
            watcher.spin_for(1.0)
        if teleop.returncode != 0:
            procs.check_alive(teleop)
        procs.stop(teleop)
        procs.stop(calibrate)
        procs.stop(bridge)
        stats_file = out / "stats" / "demo_calibration.json"
        from .core.stats_file import NormStats

        stats = NormStats.load(stats_file)
        print(f"froze {stats_file}: {stats.fingerprint} from {stats.provenance.get('action_samples')} action samples "
              f"of {len(stats.provenance.get('bags', []))} trajectories ({time.monotonic() - started:.0f} s so far)")

        step(f"2. a policy for {TASK}: {args.demos} expert demonstrations with {', '.join(POLICY_CAMERAS)} frames, "
             f"behaviour cloning under q(C)")
        from .cli.main import main as fan_ros

        if fan_ros(["sim", "demos", "--task", TASK, "-n", str(args.demos), "-o", str(out / "demos"),
                    "--cameras", ",".join(POLICY_CAMERAS), "--image-size", str(POLICY_IMAGE_SIZE)]) != 0:
            raise SystemExit("demo: recording expert demonstrations failed")
        from .config import load_embodiment
        from .policy.features import ObservationSpec
        from .policy.train import TrainConfig, train_bc
        from .study.demos import load_demos

        episodes = load_demos(out / "demos" / f"{TASK}.mcap", load_embodiment(), POLICY_CAMERAS)
        checkpoint = out / "policy" / TASK
        # the deployable policy: joint state + the cameras through the image encoder (the button's place varies
        # with the seed and only the cameras show it), flow head
        spec = ObservationSpec(len(stats.state.names), tasks=(TASK,), cameras=POLICY_CAMERAS, image_size=POLICY_IMAGE_SIZE)
        _, loss = train_bc(episodes, stats, TrainConfig(head="flow", chunk=8, hidden=128, layers=3, batch_size=128,
                                                        steps=args.steps), stats.protocol, str(checkpoint),
                           tasks=(TASK,), single_arm=True, spec=spec)
        print(f"trained {checkpoint} (loss {loss:.4f}, {args.steps} steps) under {stats.fingerprint}")

        step(f"3. deployment: stats_server + policy on {TASK} in the simulator, {args.rollouts} rollouts")
        from sim_bridge.tasks import get_task

        horizon = get_task(TASK).horizon_s
        scores = []
        for rollout in range(args.rollouts):
            seed = 1000 + rollout
            watcher.score = None
            record = out / "bags" / f"deployment_{rollout}"
            # the policy and its statistics first: the simulated task starts the moment the bridge is up
            server = procs.start(f"stats_server_rollout{rollout}", "fan_ros.nodes.stats_server", stats_file=stats_file, record_dir=record)
            policy = procs.start(f"policy_rollout{rollout}", "fan_ros.nodes.policy", checkpoint=checkpoint, use_sim_time=True,
                                 record_dir=record)
            deadline = time.monotonic() + 60
            # up = its checkpoint is loaded and it listens for joint states (its timers wait for /clock, so it
            # cannot say so on diagnostics yet); the latched statistics reach it within moments
            while watcher.node.count_subscribers("right/joint_states_single") < 1:
                procs.check_alive(server, policy)
                if time.monotonic() > deadline:
                    raise SystemExit("demo: the policy did not come up within 60 s")
                watcher.spin_for(0.2)
            watcher.spin_for(1.5)
            watcher.sim_time = 0.0  # after the spins above drained any /clock left over from an earlier bridge
            # frames often enough that the policy's cameras never go stale (it holds when they do)
            bridge = procs.start(f"sim_bridge_rollout{rollout}", "sim_bridge.node", task=TASK, seed=seed, record_dir=record,
                                 **{**cameras, "camera_rate_hz": 15.0})
            deadline = time.monotonic() + 120
            while watcher.sim_time < horizon + 0.5:
                procs.check_alive(bridge, server, policy)
                if time.monotonic() > deadline:
                    raise SystemExit("demo: the rollout did not reach the task horizon within 2 minutes")
                watcher.spin_for(0.2)
            procs.stop(policy)
            procs.stop(server)
            watcher.score = None
            procs.stop(bridge)  # publishes the final score as it shuts down
            watcher.spin_for(1.0)
            if watcher.score is None:
                raise SystemExit(f"demo: no final score from the bridge (see {procs.logs})")
            score = watcher.score
            scores.append(score)
            from .bagio.reader import bag_info

            acted = bag_info(record / "policy.mcap").topics.get("/fan/action")
            if acted is None or acted.count == 0:
                raise SystemExit(f"demo: the policy never acted in rollout {rollout} (see {procs.logs})")
            print(f"rollout {rollout} (seed {seed}): score {score:.1f} / 100 after {acted.count} policy actions, bags in {record}")
        print(f"""
=== done in {time.monotonic() - started:.0f} s
calibration bags : {out / 'bags' / 'calibration' / 'demo'}
frozen stats     : {stats_file}
fingerprint      : {stats.fingerprint}
policy           : {checkpoint} (trained under that fingerprint)
deployment bags  : {out / 'bags'}/deployment_*
{TASK} score    : {sum(scores) / len(scores):.1f} / 100 mean over {len(scores)} rollouts ({', '.join(f'{s:.0f}' for s in scores)})""")
        return 0
    finally:
        procs.stop_all()
        watcher.close()


if __name__ == "__main__":
    sys.exit(main())
