"""`fan_ros study`: the continual-learning study in simulation, and `fan_ros train`: one task's policy."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
from dataclasses import replace
from pathlib import Path

from ..core.jsonio import read_json
from .commands import add_command
from .errors import UsageError


def register(sub: argparse._SubParsersAction) -> None:
    p = add_command(sub, "study", cmd_study)
    p.add_argument("--quick", action="store_true", help="a small configuration (a small pretrained base, two 2-task "
                   "streams, 1 seed, short training, 3 rollouts) that runs in a few minutes; other options override it")
    p.add_argument("--streams", nargs="+", metavar="NAME=T1,T2,..", help="streams to run (default: the paper's "
                   "SA-1 SA-2 BI-1 BI-2); a bare paper name selects that stream")
    p.add_argument("--protocols", nargs="+", help="protocols (default: ANS-I ANS-II ANS-III ANS-IV FAN FAN-exp)")
    p.add_argument("--seeds", help="comma-separated study seeds (default 0,1,2)")
    p.add_argument("--demos", type=int, help="expert demonstrations per task (default 100)")
    p.add_argument("--rollouts", type=int, help="rollouts per score on the diagonal, in the final row and of the "
                   "single-task references (default 20)")
    p.add_argument("--rollouts-other", type=int, help="rollouts per score elsewhere (default 10)")
    p.add_argument("--pilot", action="store_true", help="score on pilot seeds (200000 + r), never the study's "
                   "evaluation seeds: for trying settings; the report says PILOT and it merges with no study")
    p.add_argument("--heldout", type=int, help="held-out episodes per task and seed, recorded from their own initial "
                   "states and never trained on, that the stages are probed on (default 3)")
    p.add_argument("--probe-every", type=int, help="optimizer steps between held-out probes of every task seen so "
                   "far (default 250; 0: no probes; also at each stage's start and end); results.json keeps each "
                   "run's curve, the report draws retention.png")
    p.add_argument("--steps", type=int, help="optimizer steps per stage and per single-task reference (default 10000)")
    p.add_argument("--from-scratch", action="store_true", help="train every run from a random initialisation instead "
                   "of fine-tuning the pretrained base (the ablation)")
    p.add_argument("--pretrain-steps", type=int, help="optimizer steps of the base's pretraining (default 16000)")
    p.add_argument("--pretrain-episodes", type=int, help="episodes per generic pretraining motion (default 60)")
    p.add_argument("--finetune-lr", type=float, help="peak fine-tuning learning rate (default 1e-3)")
    p.add_argument("--device", default="cpu", help="where the policies train: cpu (default) or cuda (a GPU torch "
                   "sees); the study's settings and results files do not depend on it")
    p.add_argument("--head", choices=("flow", "mlp"), help="action head: flow matching (default) or MSE regression")
    p.add_argument("--hidden", type=int, help="hidden width of the policy network (default 128)")
    p.add_argument("--layers", type=int, help="residual blocks / hidden layers (default 3)")
    p.add_argument("--calibration", help="q(C) statistics file, or sim (default): the scripted calibration routine "
                   "played on the simulated robot and frozen, so its actions are command minus measured like the demos")
    p.add_argument("--jobs", type=int, help="worker processes (default 2)")
    p.add_argument("--cache", help="folder for the demonstration bags (default build/study/cache)")
    p.add_argument("--out", help="results folder (default build/study/latest; with --report, build/study/report); "
                   "every finished run is saved in OUT/runs/ at once, and the same command again skips what is there")
    p.add_argument("--resume", metavar="DIR", help="continue the study saved in DIR (its settings from "
                   "DIR/runs/study.json; --jobs and --cache may differ); the same as re-running its command")
    p.add_argument("--report", metavar="RESULTS_JSON", nargs="+",
                   help="only re-derive results.md and plots from this file, into --out (default build/study/report; "
                   "--out the file's own folder to refresh a committed report); several files of one study (e.g. one "
                   "seed each) are merged into --out/results.json first")

    p = add_command(sub, "train", cmd_train)
    p.add_argument("bag", help="demonstrations bag (.mcap or rosbag2 folder)")
    p.add_argument("--stats", required=True, help="statistics file to normalize with (e.g. the frozen q(C))")
    p.add_argument("-o", "--output", required=True, help="new checkpoint folder (never overwritten)")
    p.add_argument("--head", choices=("flow", "mlp"), default="flow",
                   help="action head: flow (flow matching over the action chunk, sampled at run time) or mlp (one "
                   "regression of the chunk); default flow")
    p.add_argument("--steps", type=int, default=3000, help="optimizer steps (default 3000)")
    p.add_argument("--chunk", type=int, default=8, help="actions predicted per observation, the chunk the policy node "
                   "executes between replans (default 8)")
    p.add_argument("--hidden", type=int, default=256, help="width of every hidden layer (default 256)")
    p.add_argument("--layers", type=int, default=3, help="hidden layers of the trunk (default 3)")
    p.add_argument("--seed", type=int, default=0, help="seed of the initial weights, the batches and the flow noise "
                   "(default 0)")
    p.add_argument("--device", default="cpu", help="cpu (default) or cuda (a GPU torch sees)")
    p.add_argument("--threads", type=int, default=None, metavar="N",
                   help="CPU threads torch may use (default: $FAN_ROS_TORCH_THREADS, else 1: these policies are small, "
                   "and with another process busy a second thread made training far slower on a 2-core machine; "
                   "bench/results/thread_policy.md)")
    p.add_argument("--state-only", action="store_true", help="ignore the simulator's context even if the bag has it")
    p.add_argument("--cameras", default="", metavar="CAM[,CAM..]",
                   help="the deployable policy: joint state + these cameras through an image encoder (no simulator "
                   "context); the bag must hold their frames (`fan_ros sim demos --cameras`)")
    p.add_argument("--image-size", type=int, default=64, metavar="PX",
                   help="with --cameras: frames are resized to PX x PX for the encoder (default 64)")


def _config(args: argparse.Namespace):
    from ..study.runner import PAPER_STREAMS, QUICK_STREAMS, StudyConfig

    config = StudyConfig()
    if args.quick:
        from ..study.pretrain import PretrainConfig

        config = replace(config, streams=dict(QUICK_STREAMS), seeds=(0,), demos=8, rollouts=3, rollouts_other=2,
                         train=replace(config.train, steps=300, hidden=128, layers=2), ablation_streams=("Q-2",),
                         heldout=2, probe_every=50,
                         pretrain=PretrainConfig(episodes=3, steps=300))
    if args.streams:
        streams = {}
        for item in args.streams:
            if "=" in item:
                name, tasks = item.split("=", 1)
                streams[name.strip()] = tuple(t.strip() for t in tasks.split(",") if t.strip())
            elif item in PAPER_STREAMS:
                streams[item] = PAPER_STREAMS[item]
            else:
                raise UsageError(f"--streams: {item!r} is neither NAME=T1,T2,.. nor one of {sorted(PAPER_STREAMS)}")
        config = replace(config, streams=streams)
    changes = {}
    if args.protocols:
        changes["protocols"] = tuple(args.protocols)
    if args.seeds:
        try:
            changes["seeds"] = tuple(int(s) for s in args.seeds.split(","))
        except ValueError as exc:
            raise UsageError(f"--seeds must be comma-separated integers, got {args.seeds!r}") from exc
    for key in ("demos", "rollouts", "rollouts_other", "heldout", "probe_every", "calibration", "jobs", "cache"):
        if getattr(args, key) is not None:
            changes[key] = getattr(args, key)
    if args.pilot:
        changes["pilot"] = True
    if args.from_scratch:
        changes["pretrain"] = None
    elif config.pretrain is not None:
        pretrain = config.pretrain
        for key in ("pretrain_steps", "pretrain_episodes", "finetune_lr"):
            if getattr(args, key) is not None:
                pretrain = replace(pretrain, **{key.replace("pretrain_", ""): getattr(args, key)})
        changes["pretrain"] = pretrain
    train = replace(config.train, device=args.device)
    if args.steps is not None:
        train = replace(train, steps=args.steps)
    for key in ("head", "hidden", "layers"):
        if getattr(args, key) is not None:
            train = replace(train, **{key: getattr(args, key)})
    return replace(config, train=train, **changes)


def _write_report(results: dict, out: Path, command: str) -> None:
    from ..study.report import markdown, plot, retention_note

    (out / "results.md").write_text(markdown(results, command))
    for path in plot(results, out):
        print(f"wrote {path}")
    if (note := retention_note(results)) is not None:
        print(note)
    print(f"wrote {out / 'results.md'}")


def cmd_study(args: argparse.Namespace) -> int:
    """continual-learning study in simulation: streams x protocols x seeds -> AS/BWT/FWT

    The study runs task streams x normalization protocols x seeds (fan_ros.study.runner) and writes, into --out,
    results.json (every run's score matrix c, single-task references, AS/BWT/FWT), results.md (the paper's
    tables, task-order sensitivity, the coverage ablation) and PNG plots. `--report results.json` re-derives the
    tables and plots from a results file alone.

    examples:
      fan_ros study --quick --out build/study/quick               # two 2-task streams, 6 protocols, a few minutes
      fan_ros study --out bench/results/study --seeds 0,1 --jobs 2  # the paper's four streams
      fan_ros study --streams "A=press_button,push_box" "B=push_box,press_button" --protocols FAN ANS-I
      fan_ros study --resume build/study/full                      # continue an interrupted study
      fan_ros study --report bench/results/study/results.json      # tables and plots into build/study/report
      fan_ros study --report bench/results/study/results.json --out bench/results/study  # refresh the committed ones
    """
    from ..study.report import recompute
    from ..study.runner import write_results

    if args.report:
        parts = []
        for name in args.report:
            results = read_json(Path(name), missing="no such study results file")
            if not isinstance(results, dict) or results.get("format") != "fan_ros/study@1":
                raise UsageError(f"{name}: not a fan_ros study results file (format fan_ros/study@1 expected)")
            parts.append(results)
        # into --out, never beside the input unless asked: the input is often a committed study
        out = Path(args.out or "build/study/report")
        if len(parts) == 1:
            results = parts[0]
        else:
            from ..study.report import merge_results

            results = merge_results(parts, args.report)
        for run in results["runs"]:
            run.update(recompute(run))
        if len(parts) > 1:
            print(f"merged {len(parts)} results files into {write_results(results, out)}")
        elif out.resolve() != Path(args.report[0]).resolve().parent:  # the report beside the results it reads
            print(f"wrote {write_results(results, out)} (the results, with the metrics recomputed from the scores)")
        _write_report(results, out, results.get("command", ""))
        return 0
    from ..study.runner import run_study, saved_study_config

    command = "fan_ros study " + " ".join(shlex.quote(a) for a in sys.argv[2:]) if sys.argv[1:2] == ["study"] else ""
    if args.resume:
        out = Path(args.resume)
        config = replace(saved_study_config(out), **{k: getattr(args, k) for k in ("jobs", "cache")
                                                     if getattr(args, k) is not None})
        config = replace(config, train=replace(config.train, device=args.device))
        print(f"resuming the study in {out}", flush=True)
    else:
        config, out = _config(args), Path(args.out or "build/study/latest")
    started = time.monotonic()
    _interrupt_on_sigterm()
    try:
        results = run_study(config, log=lambda line: print(line, flush=True), out=out)
    except KeyboardInterrupt:
        print(f"fan_ros study: interrupted; the finished runs are saved in {out / 'runs'}: run the same command "
              f"(or fan_ros study --resume {out}) to continue", file=sys.stderr, flush=True)
        return 130
    results["command"] = command
    print(f"wrote {write_results(results, out)} ({(time.monotonic() - started) / 60:.1f} min this time)")
    _write_report(results, out, command)
    print((out / "results.md").read_text())
    return 0


def _interrupt_on_sigterm() -> None:
    """SIGTERM stops a long command as Ctrl-C does (KeyboardInterrupt), so it cleans up the same way."""
    import signal

    def interrupt(signum, frame):
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, interrupt)


def cmd_train(args: argparse.Namespace) -> int:
    """train one task's policy from a demonstrations bag under a stats file

    Behaviour cloning under frozen statistics; the checkpoint (safetensors + JSON metadata) carries the statistics'
    fingerprint, the protocol and the observation spec. Bags from `fan_ros sim demos` give the policy the
    simulator's context (tcp and object poses, phase); other bags train on the joint state alone.

    examples:
      fan_ros sim demos --task press_button -n 20 -o build/demos
      fan_ros train build/demos/press_button.mcap --stats config/stats/sample_calibration.json -o build/policies/pb
      fan_ros train build/demos/press_button.mcap --stats <frozen q(C).json> -o build/policies/pb_long --steps 10000 \\
          --chunk 16 --device cuda                  # on a GPU machine
    Ctrl-C stops it at once (exit 130) and writes no checkpoint.
    """
    if args.threads is not None and args.threads < 1:
        raise UsageError(f"--threads must be at least 1, got {args.threads}")
    out = Path(args.output)
    if out.exists() and (not out.is_dir() or any(out.iterdir())):  # said before training, not after it
        raise UsageError(f"-o {out}: exists and is not an empty folder; a checkpoint is never overwritten: choose a "
                         "new folder")
    from ..bagio.dataset import load_episodes, task_name
    from ..bagio.reader import bag_files, bag_info
    from ..config import load_embodiment
    from ..core.stats_file import NormStats
    from ..policy.features import ObservationSpec
    from ..policy.train import TrainConfig, train_bc

    embodiment = load_embodiment()
    stats = NormStats.load(args.stats)
    bag = Path(args.bag)
    meta = bag_info(bag_files([bag])[0]).metadata.get("fan_ros", {})
    task = task_name(bag)
    cameras = tuple(c for c in args.cameras.split(",") if c)
    if cameras:
        from ..demos.load import load_demos

        if meta.get("objects") is None:
            raise UsageError(f"{bag}: holds no frames of {', '.join(cameras)}: --cameras needs a bag recorded by "
                           "`fan_ros sim demos --cameras ...`")
        episodes = load_demos(bag, embodiment, cameras, context=False)
        spec = ObservationSpec(len(embodiment.names), tasks=(task,), cameras=cameras, image_size=args.image_size)
    elif meta.get("objects") is not None and not args.state_only:
        from ..demos.load import load_demos
        from ..policy.context import CONTEXT_DIM, CONTEXT_LAYOUT
        from ..study.runner import TASK_VOCABULARY

        episodes = load_demos(bag, embodiment)
        vocabulary = TASK_VOCABULARY if task in TASK_VOCABULARY else (task,)
        # the objects and the horizon let the policy node build the same context from perception
        spec = ObservationSpec(len(embodiment.names), CONTEXT_DIM, CONTEXT_LAYOUT, vocabulary,
                               objects=tuple(meta["objects"]),  # (load_demos checked both numbers)
                               horizon_s=float(meta["horizon"]) / float(meta.get("control_hz", 30)))
    else:
        episodes = load_episodes(bag, embodiment, at_actions=True)
        spec = ObservationSpec(len(embodiment.names))
    config = TrainConfig(head=args.head, chunk=args.chunk, hidden=args.hidden, layers=args.layers, steps=args.steps,
                         seed=args.seed, device=args.device)
    from ..policy.threads import torch_threads

    torch_threads("training", args.threads)
    _interrupt_on_sigterm()  # Ctrl-C or SIGTERM: stop at once, exit 130, write no checkpoint
    from .progress import Progress

    with Progress(f"training {task}", config.steps, "steps") as progress:
        _, loss = train_bc(episodes, stats, config, stats.protocol, args.output, tasks=(task,),
                           single_arm=bool(meta.get("single_arm", False)), spec=spec,
                           on_step=lambda done, loss: progress.update(1, loss=loss))
    seen = f"observation {spec.dim} dims" + (f" + cameras {', '.join(cameras)} at {args.image_size} px" if cameras else "")
    last = max(1, config.steps // 10)  # (the progress line shows single steps' losses, which scatter)
    print(f"wrote {args.output}: {task}, {len(episodes)} episodes, {args.head} head, loss {loss:.5f} (mean of the "
          f"last {last} steps), {seen}, trained under {stats.fingerprint}")
    return 0
