"""The pretrained-base ablation: the same study runs fine-tuned from the pretrained base and trained from scratch
(`fan_ros study --from-scratch`), paired by (stream, protocol, seed).

    python bench/pretrain_ablation.py --base bench/results/study/results.json \
        --scratch bench/results/study-from-scratch/results.json [more from-scratch results files of one study] \
        [-o bench/results/study-from-scratch/ablation.md]

Both sides must come from the same simulator and q(C), so that the demonstrations, evaluation seeds and
statistics are the same and only the initialisation differs. Prints, per (stream, protocol), AS, BWT, FWT and
retention (final over just-trained scores, a ratio) on each side with the paired difference (from scratch minus base; a 95% t-interval over seeds where
there are two or more), and the single-task references of both. FWT is measured against each side's own
references (the base's references are fine-tuned from the base, the others are trained from scratch), so the
references table is what tells a better start from a better transfer.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[0:1] = [str(ROOT)]  # the repo root first: this folder's sim_bridge.py would shadow the package

from fan_ros.core.jsonio import read_json  # noqa: E402
from fan_ros.study.errors import StudyError  # noqa: E402
from fan_ros.study.report import merge_results, recompute, retention, t_interval  # noqa: E402

METRICS = ("AS", "BWT", "FWT", "retention")


def _load(paths: list[str]) -> dict:
    parts = [read_json(Path(p), missing="no such study results file") for p in paths]
    return parts[0] if len(parts) == 1 else merge_results(parts, paths)


def _metrics(run: dict) -> dict[str, float | None]:
    values = recompute(run)
    kept = retention(run)
    return {**values, "retention": kept}


def compare(base: dict, scratch: dict) -> str:
    for key in ("simulator", "calibration_fingerprint"):
        if base.get(key) != scratch.get(key):
            raise StudyError(f"the two studies differ in {key}: base {base.get(key)!r}, from scratch "
                             f"{scratch.get(key)!r}; the comparison needs the same demonstrations and q(C)")
    if scratch["config"].get("pretrain") is not None:
        raise StudyError("--scratch: that study fine-tuned a pretrained base (run it with --from-scratch)")
    if base["config"].get("pretrain") is None:
        raise StudyError("--base: that study trained from scratch")
    of = {(r["stream"], r["protocol"], r["seed"]): _metrics(r) for r in base["runs"]}
    lines = ["| stream | protocol | seeds | metric | pretrained base | from scratch | scratch - base |",
             "|---|---|---:|---|---:|---:|---:|"]
    pairs = sorted({(r["stream"], r["protocol"]) for r in scratch["runs"]})
    if not pairs:
        raise StudyError("--scratch: no stream runs in that results file")
    for stream, protocol in pairs:
        seeds = sorted(r["seed"] for r in scratch["runs"] if (r["stream"], r["protocol"]) == (stream, protocol)
                       and (stream, protocol, r["seed"]) in of)
        if not seeds:
            raise StudyError(f"the base study has no run of {stream} {protocol} with the seeds of the other")
        mine = {r["seed"]: _metrics(r) for r in scratch["runs"] if (r["stream"], r["protocol"]) == (stream, protocol)}
        for metric in METRICS:
            a = [of[(stream, protocol, s)][metric] for s in seeds]
            b = [mine[s][metric] for s in seeds]
            if any(v is None for v in a + b):
                continue
            diff = t_interval([y - x for x, y in zip(a, b)])
            digits = 2 if metric == "retention" else 1  # a ratio; the others are scores out of 100
            interval = "" if diff["n"] < 2 else f" [{diff['low']:+.{digits}f}, {diff['high']:+.{digits}f}]"
            lines.append(f"| {stream} | {protocol} | {','.join(map(str, seeds))} | {metric} | "
                         f"{sum(a) / len(a):.{digits}f} | {sum(b) / len(b):.{digits}f} | "
                         f"{diff['mean']:+.{digits}f}{interval} |")
    refs = ["", "Single-task references (each task alone under its own q(D_j), 20 rollouts):", "",
            "| task | seeds | fine-tuned from the base | from scratch |", "|---|---:|---:|---:|"]
    base_refs = {(e["task"], e["seed"]): e["score"] for e in base["single_task"]}
    for task in sorted({e["task"] for e in scratch["single_task"]}):
        seeds = sorted(e["seed"] for e in scratch["single_task"] if e["task"] == task and (task, e["seed"]) in base_refs)
        if not seeds:
            continue
        mine = {e["seed"]: e["score"] for e in scratch["single_task"] if e["task"] == task}
        refs.append(f"| {task} | {','.join(map(str, seeds))} | {sum(base_refs[(task, s)] for s in seeds) / len(seeds):.1f} "
                    f"| {sum(mine[s] for s in seeds) / len(seeds):.1f} |")
    return "\n".join(lines + refs) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    results = Path(__file__).resolve().parents[1] / "bench" / "results"
    parser.add_argument("--base", default=str(results / "study" / "results.json"),
                        help="results.json of the study fine-tuned from the base (default: the committed study's)")
    parser.add_argument("--scratch", nargs="+", default=[str(results / "study-from-scratch" / "results.json"),
                                                         str(results / "study-from-scratch" / "seeds-1-2" / "results.json")],
                        help="results.json file(s) of the from-scratch study (default: the committed ablation's)")
    parser.add_argument("-o", "--output", help="also write the table to this Markdown file")
    args = parser.parse_args(argv)
    try:
        table = compare(_load([args.base]), _load(args.scratch))
    except StudyError as exc:
        print(f"pretrain_ablation: error: {exc}", file=sys.stderr)
        return 2
    command = "python bench/pretrain_ablation.py " + " ".join(sys.argv[1:])
    text = f"# Pretrained base vs from scratch\n\n`{command}`\n\n{table}"
    print(text)
    if args.output:
        Path(args.output).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
