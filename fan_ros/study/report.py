"""What the study's results say: metrics recomputed from the score matrices, the paper's tables, task-order
sensitivity, the coverage ablation, and plots. Everything here is derived from results.json alone, so anyone
can recompute it (`fan_ros study report results.json`)."""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from ..core import metrics
from .errors import StudyError

__all__ = ["recompute", "merge_results", "summarize", "markdown", "plot", "PAPER_TABLE", "paired_differences",
           "seed_noise_floor", "retention", "t_interval", "demonstrations_note", "retention_curves", "plot_retention",
           "retention_note", "heldout_growth"]

#: The paper's averages (Table: overall performance, and Fig. task-order sensitivity) for comparison.
PAPER_TABLE = {
    "FAN": {"AS": 95.3}, "ANS-I": {"AS": 62.0}, "ANS-II": {"AS": 77.0}, "ANS-III": {"AS": 25.9, "FWT": -75.6},
    "ANS-IV": {"AS": 59.0, "BWT": -22.7},
}
PAPER_ORDER_SENSITIVITY = {"FAN": 4.2, "baselines": (17.5, 48.5)}
METRICS = ("AS", "BWT", "FWT")


def recompute(run: Mapping[str, Any]) -> dict[str, float | None]:
    """AS/BWT/FWT of one run from its score matrix and single-task references."""
    k = len(run["tasks"])
    return {"AS": metrics.average_score(run["scores"]),
            "BWT": metrics.backward_transfer(run["scores"]) if k > 1 else None,
            "FWT": metrics.forward_transfer(run["scores"], run["single_task"]) if k > 1 else None}


#: Config entries that may differ between results files that are merged (what a split run varies).
_MERGEABLE_CONFIG = ("seeds", "protocols", "jobs")


def merge_results(parts: Sequence[Mapping[str, Any]], sources: Sequence[str]) -> dict[str, Any]:
    """One results dict from several `fan_ros study` runs of the same study (e.g. seed 0 on one day, seed 1 on
    another): the runs and single-task references are concatenated; everything that decides what a score
    means (simulator, q(C), streams, demonstrations, rollouts, training) must be identical, and no (stream,
    protocol, seed) or (task, seed) may appear twice. `sources` name the parts in error messages."""
    if len(parts) < 2:
        raise StudyError("merge: give at least two results files")
    first, name = parts[0], sources[0]
    fixed = {k: v for k, v in first["config"].items() if k not in _MERGEABLE_CONFIG}
    for part, source in zip(parts[1:], sources[1:]):
        for key in ("format", "simulator", "calibration_fingerprint"):
            if part.get(key) != first.get(key):
                raise StudyError(f"merge: {source} has {key} {part.get(key)!r}, {name} has {first.get(key)!r}")
        other = {k: v for k, v in part["config"].items() if k not in _MERGEABLE_CONFIG}
        for key in sorted(set(fixed) | set(other)):
            if fixed.get(key) != other.get(key):
                raise StudyError(f"merge: config '{key}' differs: {source} has {other.get(key)!r}, {name} has {fixed.get(key)!r}")
    runs, single, seen_runs, seen_single = [], [], {}, {}
    for part, source in zip(parts, sources):
        for run in part["runs"]:
            key = (run["stream"], run["protocol"], run["seed"])
            if key in seen_runs:
                raise StudyError(f"merge: run {key} is in both {seen_runs[key]} and {source}")
            seen_runs[key] = source
            runs.append(run)
        for entry in part.get("single_task", []):
            key = (entry["task"], entry["seed"])
            if key in seen_single:
                raise StudyError(f"merge: single-task reference {key} is in both {seen_single[key]} and {source}")
            seen_single[key] = source
            single.append(entry)
    # as the runner counts them: a stage adopted from a single-task reference trained nothing itself
    rates = [st["samples_per_second"] for r in runs for st in r.get("stages", []) if not st.get("shared_with_reference")]
    merged = dict(first)
    merged["config"] = {**first["config"],
                        "seeds": sorted({s for p in parts for s in p["config"]["seeds"]}),
                        "protocols": list(dict.fromkeys(x for p in parts for x in p["config"]["protocols"]))}
    merged["runs"], merged["single_task"] = runs, single
    if "demonstrations" in first:  # every part's seeds' initial states (the rest of the layout is config, checked)
        merged["demonstrations"] = {**first["demonstrations"],
                                    "seeds": {k: v for p in parts for k, v in p.get("demonstrations", {}).get("seeds", {}).items()}}
    merged["timing"] = {"wall_seconds": float(sum(p.get("timing", {}).get("wall_seconds", 0.0) for p in parts)),
                        "demo_seconds": float(sum(p.get("timing", {}).get("demo_seconds", 0.0) for p in parts)),
                        "training_samples_per_second_median": float(np.median(rates)) if rates else None,
                        "jobs": first.get("timing", {}).get("jobs"), "cpus": first.get("timing", {}).get("cpus"),
                        "parts": [dict(p.get("timing", {}), source=src) for p, src in zip(parts, sources)]}
    merged["command"] = " + ".join(p.get("command", "") or src for p, src in zip(parts, sources))
    merged["merged_from"] = list(sources)
    return merged


#: Two-sided 95% quantiles of Student's t for 1..10 degrees of freedom (beyond: 1.96 is within 12%).
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)


def t_interval(values: Sequence[float]) -> dict[str, float]:
    """Mean and 95% t-interval of `values` (nan bounds for fewer than two)."""
    x = np.asarray([v for v in values if v is not None], dtype=np.float64)
    n = len(x)
    if n == 0:
        return {"mean": float("nan"), "low": float("nan"), "high": float("nan"), "n": 0}
    mean = float(x.mean())
    if n < 2:
        return {"mean": mean, "low": float("nan"), "high": float("nan"), "n": 1}
    half = (_T975[n - 2] if n - 1 <= len(_T975) else 1.96) * float(x.std(ddof=1)) / np.sqrt(n)
    return {"mean": mean, "low": mean - half, "high": mean + half, "n": n}


def paired_differences(results: Mapping[str, Any], reference: str = "FAN") -> dict[str, dict[str, dict[str, Any]]]:
    """Per stream and baseline protocol, `reference` minus the baseline on AS, BWT and FWT, paired by seed (the
    same demonstrations, base and evaluation seeds), with 95% t-intervals over the seeds."""
    runs = results["runs"]
    metric_of = {(r["stream"], r["protocol"], r["seed"]): recompute(r) for r in runs}
    out: dict[str, dict[str, dict[str, Any]]] = {}
    for stream in results["config"]["streams"]:
        for protocol in dict.fromkeys(r["protocol"] for r in runs):
            if protocol == reference:
                continue
            seeds = sorted(s for (st, p, s) in metric_of if st == stream and p == protocol
                           and (stream, reference, s) in metric_of)
            if not seeds:
                continue
            out.setdefault(stream, {})[protocol] = {
                m: t_interval([metric_of[(stream, reference, s)][m] - metric_of[(stream, protocol, s)][m]
                               for s in seeds if metric_of[(stream, reference, s)][m] is not None
                               and metric_of[(stream, protocol, s)][m] is not None]) for m in METRICS}
    return out


def seed_noise_floor(results: Mapping[str, Any]) -> dict[str, float]:
    """Per protocol: what task-order sensitivity is to be read against, at its own scale. The sensitivity compares
    seed-averaged final scores (means over n seeds per stream); the floor is the mean absolute difference of
    final per-task scores between two seeds of the same stream (same order), averaged over seed pairs and
    streams, divided by sqrt(n): the spread of a difference of two n-seed means when only the seeds differ
    (independent seed noise). A single-seed difference would overstate it sqrt(n) times."""
    finals: dict[tuple[str, str], list[dict[str, float]]] = defaultdict(list)
    for r in results["runs"]:
        finals[(r["protocol"], r["stream"])].append(metrics.final_scores(r["scores"], r["tasks"]))
    out: dict[str, list[float]] = defaultdict(list)
    for (protocol, _), rows in finals.items():
        for i in range(len(rows)):
            for j in range(i + 1, len(rows)):
                single = float(np.mean([abs(rows[i][t] - rows[j][t]) for t in rows[i]]))
                out[protocol].append(single / np.sqrt(len(rows)))
    return {p: float(np.mean(v)) for p, v in out.items() if v}


#: An absolute path up to the repository's own folders, as a machine wrote it into a command line.
_MACHINE_PREFIX = re.compile(r"(?<![\w.])/[^\s`'\"]*?/(?=(?:bench|build|config|bags)/)")


def portable(text: str) -> str:
    """`text` with the machine's absolute prefixes of repository paths removed (/work/main/bench/... -> bench/...)."""
    return _MACHINE_PREFIX.sub("", text)


def compute_seconds(results: Mapping[str, Any]) -> float:
    """The study's compute: the sum of every run's and single-task reference's own time (each ran on one core),
    whatever the number of invocations and resumes it took."""
    return float(sum(r.get("seconds", 0.0) for r in results["runs"]) +
                 sum(e.get("seconds", 0.0) for e in results.get("single_task", [])))


def retention(run: Mapping[str, Any]) -> float | None:
    """Final scores over the scores right after training, summed over every task but the last: the share of
    what was learned that the end of the stream keeps (None when nothing was learned)."""
    c = run["scores"]
    k = len(c)
    learned = sum(c[j][j] for j in range(k - 1))
    return None if k < 2 or learned <= 0 else float(sum(c[k - 1][j] for j in range(k - 1)) / learned)


def demonstrations_note(results: Mapping[str, Any]) -> str:
    """Which demonstrations the seeds trained on: their own (config demos_per_seed) or, in results made before
    per-seed demonstrations, all seed 0's."""
    cfg = results["config"]
    if cfg.get("demos_per_seed"):
        layout = results.get("demonstrations", {}).get("seeds", {})
        firsts = ", ".join(f"seed {s} from {v['demonstrations'][0]}" for s, v in layout.items() if v.get("demonstrations"))
        return (f"Demonstrations: per seed: every seed trained on its own {cfg['demos']} per task ({firsts or 'own initial states'}), "
                "so the spread over seeds covers the data as well as initialisation and sampling.")
    return (f"Demonstrations: shared: every seed trained on seed 0's {cfg['demos']} per task (results made before "
            "per-seed demonstrations), so the spread over seeds covers initialisation and sampling noise only, not "
            "the data's.")


def _probed_runs(results: Mapping[str, Any]) -> list[Mapping[str, Any]]:
    """Runs with held-out probes, one per training (a guest protocol, e.g. ANS-III on ANS-I's run, repeats its
    host's curve and is left out)."""
    return [r for r in results["runs"] if r.get("probes") and r.get("trained_with", r["protocol"]) == r["protocol"]]


def retention_note(results: Mapping[str, Any]) -> str | None:
    """Why retention.png is not drawn, or None when it is."""
    if _probed_runs(results):
        return None
    return ("retention.png not drawn: these results hold no held-out probes (made before probes existed, or with "
            "probe_every 0)")


def retention_curves(results: Mapping[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    """Per (stream, training protocol): `tasks` in stream order, `curves` task -> (cumulative steps, held-out
    loss averaged over the seeds that probed it at that point, in probe order), `boundaries` the cumulative
    steps where a stage ends and the next begins, and `seeds`."""
    grouped: dict[tuple[str, str], list[Mapping[str, Any]]] = defaultdict(list)
    for run in _probed_runs(results):
        grouped[(run["stream"], run["protocol"])].append(run)
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for key, runs in grouped.items():
        points: dict[str, dict[tuple[int, int], list[float]]] = defaultdict(lambda: defaultdict(list))
        ends: dict[int, int] = {}
        for run in runs:
            for p in run["probes"]:
                points[p["task"]][(int(p["total_step"]), int(p["stage"]))].append(float(p["heldout_loss"]))
                ends[int(p["stage"])] = max(ends.get(int(p["stage"]), 0), int(p["total_step"]))
        tasks = [t for t in runs[0]["tasks"] if t in points]
        curves = {}
        for task in tasks:
            order = sorted(points[task], key=lambda k: (k[1], k[0]))  # by stage, then step: a boundary has two
            curves[task] = ([k[0] for k in order], [float(np.mean(points[task][k])) for k in order])
        out[key] = {"tasks": tasks, "curves": curves, "boundaries": [ends[s] for s in sorted(ends)[:-1]],
                    "seeds": sorted(r["seed"] for r in runs)}
    return out


def heldout_growth(results: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """Per training protocol: for every task but a stream's last, its held-out loss at the end of the stream over
    that at the end of its own stage (1: its fit kept; above 1: degraded), mean over tasks, streams and seeds,
    with the mean losses at both points."""
    per: dict[str, list[tuple[float, float]]] = defaultdict(list)
    for run in _probed_runs(results):
        k = len(run["tasks"])
        last: dict[tuple[int, str], tuple[int, float]] = {}
        for p in run["probes"]:
            key = (int(p["stage"]), p["task"])
            if key not in last or int(p["step"]) >= last[key][0]:
                last[key] = (int(p["step"]), float(p["heldout_loss"]))
        for j, task in enumerate(run["tasks"][:-1]):
            if (j + 1, task) in last and (k, task) in last:
                per[run["protocol"]].append((last[(j + 1, task)][1], last[(k, task)][1]))
    return {p: {"ratio": float(np.mean([b / a for a, b in v if a > 0])), "after_own_stage": float(np.mean([a for a, _ in v])),
                "at_end": float(np.mean([b for _, b in v])), "tasks": len(v)} for p, v in per.items() if v}


def _mean_std(values: Sequence[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if x is not None], dtype=float)
    return (float(v.mean()), float(v.std(ddof=1)) if len(v) > 1 else 0.0) if len(v) else (float("nan"), 0.0)


def _pairs(streams: Mapping[str, Sequence[str]]) -> list[tuple[str, str]]:
    """Streams over the same set of tasks in different orders, in the order they are listed."""
    names = list(streams)
    out = []
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            if set(streams[a]) == set(streams[b]) and list(streams[a]) != list(streams[b]):
                out.append((a, b))
    return out


def summarize(results: Mapping[str, Any]) -> dict[str, Any]:
    runs = results["runs"]
    if not runs:
        raise StudyError("results hold no runs")
    streams = {k: list(v) for k, v in results["config"]["streams"].items()}
    protocols = list(dict.fromkeys(r["protocol"] for r in runs))
    table: dict[str, dict[str, dict[str, Any]]] = {m: defaultdict(dict) for m in METRICS}
    for protocol in protocols:
        for metric in METRICS:
            per_stream = []
            for stream in streams:
                values = [recompute(r)[metric] for r in runs if r["protocol"] == protocol and r["stream"] == stream]
                mean, std = _mean_std(values)
                table[metric][protocol][stream] = {"mean": mean, "std": std, "seeds": len(values)}
                per_stream.append(mean)
            table[metric][protocol]["Avg"] = {"mean": float(np.nanmean(per_stream)) if per_stream else float("nan")}
    # task-order sensitivity: seed-averaged final scores, matched by task identity across each stream pair
    order: dict[str, Any] = {}
    for protocol in protocols:
        finals: dict[str, dict[str, float]] = {}
        for stream in streams:
            rows = [metrics.final_scores(r["scores"], r["tasks"]) for r in runs
                    if r["protocol"] == protocol and r["stream"] == stream]
            if rows:
                finals[stream] = {t: float(np.mean([row[t] for row in rows])) for t in rows[0]}
        signed: dict[str, float] = {}
        for a, b in _pairs(streams):
            if a in finals and b in finals:
                signed.update(metrics.task_order_sensitivity(finals[a], finals[b])[1])
        if signed:
            order[protocol] = {"mean_abs": float(np.mean(np.abs(list(signed.values())))), "signed": signed}
    # coverage ablation: the fixed-statistics protocols on the ablation streams
    ablation: dict[str, Any] = {}
    fixed = {"ANS-II": "q(D_1)", "FAN": "q(C)", "FAN-exp": "q(C_exp)"}
    for stream in results["config"].get("ablation_streams", []):
        if stream not in streams:
            continue
        ablation[stream] = {label: {m: table[m][p][stream] for m in ("AS", "FWT")}
                            for p, label in fixed.items() if p in protocols}
    return {"protocols": protocols, "streams": list(streams), "table": {m: dict(v) for m, v in table.items()},
            "task_order_sensitivity": order, "coverage_ablation": ablation,
            "stream_pairs": _pairs(streams)}


def _interval_cell(v: Mapping[str, Any]) -> str:
    if not v or not np.isfinite(v.get("mean", float("nan"))):
        return "-"
    if not np.isfinite(v.get("low", float("nan"))):
        return f"{v['mean']:+.1f} (1 seed)"
    return f"{v['mean']:+.1f} [{v['low']:+.1f}, {v['high']:+.1f}]"


def _cell(entry: Mapping[str, Any]) -> str:
    if entry is None or not np.isfinite(entry.get("mean", float("nan"))):
        return "-"
    if "std" in entry and entry.get("seeds", 0) > 1:
        return f"{entry['mean']:.1f} ± {entry['std']:.1f}"
    return f"{entry['mean']:.1f}"


def markdown(results: Mapping[str, Any], command: str = "") -> str:
    s = summarize(results)
    cfg = results["config"]
    seeds = cfg["seeds"]
    lines = ["# fan_ros study results", ""]
    if cfg.get("pilot"):
        lines += ["**PILOT**: scored on the pilot seeds (200000 + r), not the study's evaluation seeds; for choosing "
                  "settings, not a result to report beside the paper's.", ""]
    if command:
        lines += [f"Command: `{portable(command)}`", ""]
    timing = results.get("timing", {})
    lines += [f"Simulator {results.get('simulator')}, q(C) {results.get('calibration_fingerprint')}; "
              f"{len(seeds)} seed(s) {list(seeds)}; {cfg['demos']} demonstrations per task; {cfg['rollouts']} rollouts "
              f"per score; head {cfg['train']['head']} ({cfg['train'].get('prediction', '')}), chunk {cfg['train']['chunk']}, "
              f"{cfg['train']['steps']} steps per stage, batch {cfg['train']['batch_size']}. Compute "
              f"{compute_seconds(results) / 3600:.1f} CPU-hours (the runs' own times, one core each); the last "
              f"invocation's wall time {timing.get('wall_seconds', float('nan')) / 60:.1f} min on {timing.get('jobs')} jobs; training "
              f"{timing.get('training_samples_per_second_median') or float('nan'):,.0f} samples/s (median per stage).",
              "", demonstrations_note(results), "",
              "Cells: mean ± sample std over seeds. Metrics are recomputed from the score matrices in results.json.", ""]
    for metric, title in (("AS", "Average Score (AS, higher is better)"), ("BWT", "Backward Transfer (BWT)"),
                          ("FWT", "Forward Transfer (FWT)")):
        lines += [f"## {title}", "", "| Method | " + " | ".join(s["streams"]) + " | Avg. |",
                  "|---|" + "---:|" * (len(s["streams"]) + 1)]
        for p in s["protocols"]:
            row = s["table"][metric][p]
            ran = sum(1 for st in s["streams"] if row[st]["seeds"])
            over = "" if ran == len(s["streams"]) else f" (over its {ran} stream{'s' if ran != 1 else ''})"
            lines.append(f"| {p} | " + " | ".join(_cell(row[st]) for st in s["streams"]) + f" | {_cell(row['Avg'])}{over} |")
        lines.append("")
    if s["task_order_sensitivity"]:
        pairs = ", ".join(f"{a} vs {b}" for a, b in s["stream_pairs"])
        lines += ["## Task-order sensitivity", "", f"Mean absolute difference of seed-averaged final scores, tasks "
                  f"matched by identity ({pairs}; signed = second stream minus first).", "",
                  "| Method | mean abs diff | signed per task |", "|---|---:|---|"]
        floor = seed_noise_floor(results)
        lines[-2:] = ["| Method | mean abs diff | same order, seed to seed | signed per task |", "|---|---:|---:|---|"]
        for p, v in s["task_order_sensitivity"].items():
            signed = ", ".join(f"{t} {d:+.0f}" for t, d in v["signed"].items())
            noise = f"{floor[p]:.1f}" if p in floor else "-"
            lines.append(f"| {p} | {v['mean_abs']:.1f} | {noise} | {signed} |")
        n = len(seeds)
        lines += ["", f"Same order, seed to seed: the mean absolute difference of final scores between two seeds of one "
                  f"stream, divided by sqrt({n}) to the scale of the {n}-seed means the sensitivity compares: the noise "
                  "floor a task-order difference must exceed to mean something.", ""]
    if s["coverage_ablation"]:
        lines += ["## Coverage ablation (fixed statistics)", "", "| Stream | Statistics | AS | FWT |", "|---|---|---:|---:|"]
        for stream, entries in s["coverage_ablation"].items():
            for label, v in entries.items():
                lines.append(f"| {stream} | {label} | {_cell(v['AS'])} | {_cell(v['FWT'])} |")
        lines.append("")
    diffs = paired_differences(results)
    if diffs:
        lines += ["## FAN minus each baseline, paired by seed", "",
                  "Mean difference over seeds with its 95% t-interval (same demonstrations, base and evaluation "
                  "seeds within a pair); an interval that excludes 0 is a difference the seeds agree on.", "",
                  "| Stream | Baseline | ΔAS | ΔBWT | ΔFWT |", "|---|---|---:|---:|---:|"]
        for stream, per in diffs.items():
            for protocol, v in per.items():
                lines.append(f"| {stream} | {protocol} | " + " | ".join(_interval_cell(v[m]) for m in METRICS) + " |")
        lines.append("")
    kept: dict[str, list[float]] = defaultdict(list)
    for r in results["runs"]:
        if (value := retention(r)) is not None:
            kept[r["protocol"]].append(value)
    if kept:
        lines += ["## Retention", "", "Final scores over the scores right after training (every task but the last), "
                  "mean over streams and seeds: 1 keeps everything learned.", "", "| Method | retention | runs |",
                  "|---|---:|---:|"]
        lines += [f"| {p} | {np.mean(v):.2f} | {len(v)} |" for p, v in kept.items()]
        lines.append("")
    growth = heldout_growth(results)
    if growth:
        probed = _probed_runs(results)
        every = cfg.get("probe_every")
        lines += ["## Held-out loss (probes)", "",
                  f"Every {every} optimizer steps of every stage, the training objective of the acting weights on "
                  f"{cfg.get('heldout')} held-out demonstrations per task (their own initial states; never trained on "
                  "or replayed), each task under the statistics the run trains it under at that stage; the flow "
                  "head's noise is the same at every probe of a task. Per training protocol, for every task but a "
                  "stream's last: the loss at the stream's end over that at the end of its own stage (1: its fit "
                  "kept; above 1: degraded), mean over tasks, streams and seeds; retention.png draws the curves. "
                  "Levels compare within a protocol only (each protocol's normalized coordinates differ).", "",
                  "| Method | loss after own stage | at stream end | ratio | tasks |", "|---|---:|---:|---:|---:|"]
        lines += [f"| {p} | {v['after_own_stage']:.4f} | {v['at_end']:.4f} | {v['ratio']:.2f} | {v['tasks']} |"
                  for p, v in growth.items()]
        hosts = {(r["stream"], r["seed"], r["protocol"]) for r in probed}
        guests = sorted({r["protocol"] for r in results["runs"] if r.get("trained_with", r["protocol"]) != r["protocol"]
                         and (r["stream"], r["seed"], r["trained_with"]) in hosts})
        if guests:
            lines += ["", f"{', '.join(guests)}: trained in another protocol's run (its trained_with), probed there."]
        lines.append("")
    elif (note := retention_note(results)) is not None:
        lines += ["## Held-out loss (probes)", "", note + ".", ""]
    coverage = results.get("coverage") or {}
    if coverage.get("streams"):
        lines += ["## Amplification and narrowest widths", "",
                  "Per stream: how much q(D_1) stretches a dimension against q(C) (max over dims of q(C) width / "
                  "q(D_1) width; the paper measured up to 12.0x on SA-2 and 34.7x on BI-2 on teleoperated data), and "
                  "the narrowest q01-q99 action width of any dimension any of the stream's tasks moves.", "",
                  "| Stream | first task | amplification | on | narrowest active width (rad) | where |",
                  "|---|---|---:|---|---:|---|"]
        for stream, v in coverage["streams"].items():
            lines.append(f"| {stream} | {v['first_task']} | {v['amplification_max']:.1f}x | {v['amplification_dim']} | "
                         f"{v.get('narrowest_active_width', float('nan')):.2e} | {v.get('narrowest_active', '')} |")
        lines.append("")
    if coverage.get("tasks"):
        lines += ["## How each task's actions sit in q(C)", "",
                  "Share of action values q(C) maps outside [-1, 1], and the task's own q01-q99 width as a share of "
                  "q(C)'s (median and range over the dims the task moves; below 1 the task is compressed).", "",
                  "| Task | outside [-1, 1] | width share median | min | max |", "|---|---:|---:|---:|---:|"]
        for task, v in coverage["tasks"].items():
            used = np.asarray(v["width_share_of_q(C)"])
            moving = used[used > 1e-6]
            if moving.size:
                lines.append(f"| {task} | {100 * v['outside_q(C)']:.2f}% | {np.median(moving):.2f} | {moving.min():.2f} | "
                             f"{moving.max():.2f} |")
        lines.append("")
    origin = "fine-tuned from the pretrained base" if cfg.get("pretrain") else "from scratch"
    lines += [f"## Single-task references (own q(D_j), {origin})", "", "| Task | score per seed |", "|---|---|"]
    by_task: dict[str, list[float]] = defaultdict(list)
    for entry in results.get("single_task", []):
        by_task[entry["task"]].append(entry["score"])
    for task, values in sorted(by_task.items()):
        lines.append(f"| {task} | {', '.join(f'{v:.0f}' for v in values)} |")
    lines += ["", f"Paper (real robot, pi0.5): AS average FAN {PAPER_TABLE['FAN']['AS']}, ANS-II {PAPER_TABLE['ANS-II']['AS']}, "
              f"ANS-I {PAPER_TABLE['ANS-I']['AS']}, ANS-IV {PAPER_TABLE['ANS-IV']['AS']} (BWT {PAPER_TABLE['ANS-IV']['BWT']}), "
              f"ANS-III {PAPER_TABLE['ANS-III']['AS']} (FWT {PAPER_TABLE['ANS-III']['FWT']}); task-order sensitivity "
              f"FAN {PAPER_ORDER_SENSITIVITY['FAN']} vs {PAPER_ORDER_SENSITIVITY['baselines'][0]}-"
              f"{PAPER_ORDER_SENSITIVITY['baselines'][1]} for the baselines.", ""]
    return "\n".join(lines)


def plot(results: Mapping[str, Any], out: Path) -> list[Path]:
    """PNG plots: the metrics per protocol and stream, task-order sensitivity, final score matrices."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = summarize(results)
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.4))
    width = 0.8 / max(len(s["streams"]), 1)
    x = np.arange(len(s["protocols"]))
    titles = {"AS": "Average Score (higher is better)", "BWT": "Backward Transfer (0 = nothing forgotten)",
              "FWT": "Forward Transfer (vs the single-task policy)"}
    for ax, metric in zip(axes, METRICS):
        for i, stream in enumerate(s["streams"]):
            means = [s["table"][metric][p][stream]["mean"] for p in s["protocols"]]
            stds = [s["table"][metric][p][stream]["std"] for p in s["protocols"]]
            ax.bar(x + i * width, means, width, yerr=stds, label=stream, capsize=2)
        ax.set_xticks(x + width * (len(s["streams"]) - 1) / 2, s["protocols"], rotation=30)
        ax.set_title(titles[metric], fontsize=10)
        ax.set_ylabel(f"{metric} (score points, 0-100 scale)")
        ax.axhline(0, color="black", linewidth=0.5)
        ax.legend(fontsize=7, title="stream", title_fontsize=7)
    fig.text(0.5, 0.005, f"bars: mean over {len(results['config']['seeds'])} seed(s); error bars: sample std over seeds "
             "(not a confidence interval; results.md has the paired 95% intervals)", ha="center", fontsize=8)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    paths.append(out / "metrics.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    if s["task_order_sensitivity"]:
        fig, ax = plt.subplots(figsize=(6, 3.5))
        names = list(s["task_order_sensitivity"])
        ax.bar(names, [s["task_order_sensitivity"][p]["mean_abs"] for p in names], color="tab:gray")
        ax.set_ylabel("mean |final score difference|")
        ax.set_title("task-order sensitivity")
        fig.tight_layout()
        paths.append(out / "task_order_sensitivity.png")
        fig.savefig(paths[-1], dpi=110)
        plt.close(fig)
    runs = [r for r in results["runs"] if r["seed"] == results["runs"][0]["seed"]]
    streams = s["streams"]
    fig, axes = plt.subplots(len(streams), len(s["protocols"]), figsize=(2.2 * len(s["protocols"]), 2.2 * len(streams)),
                             squeeze=False)
    image = None
    for i, stream in enumerate(streams):
        for j, protocol in enumerate(s["protocols"]):
            ax = axes[i][j]
            run = next((r for r in runs if r["stream"] == stream and r["protocol"] == protocol), None)
            ax.set_xticks([])
            ax.set_yticks([])
            if run is not None:
                c = metrics.score_matrix(run["scores"])
                image = ax.imshow(c, vmin=0, vmax=100, cmap="viridis")
                for (a, b), v in np.ndenumerate(c):
                    if np.isfinite(v):  # each score written in its cell, dark on light
                        ax.text(b, a, f"{v:.0f}", ha="center", va="center", fontsize=6,
                                color="black" if v > 60 else "white")
                short = [t[:8] for t in run["tasks"]]
                ax.set_xticks(range(len(short)), short, rotation=90, fontsize=6)
                ax.set_yticks(range(len(short)), [f"after {k + 1}" for k in range(len(short))], fontsize=6)
            else:
                ax.text(0.5, 0.5, "not run on\nthis stream", ha="center", va="center", fontsize=7, transform=ax.transAxes)
                for side in ax.spines.values():
                    side.set_visible(False)
            if i == 0:
                ax.set_title(protocol, fontsize=9)
            if j == 0:
                ax.set_ylabel(stream, fontsize=9)
    fig.suptitle(f"score matrices c[i][j], seed {results['runs'][0]['seed']}: row i = scores after training through "
                 "task i, column j = task j (blank: not yet trained)", fontsize=9)
    fig.tight_layout(rect=(0, 0, 0.92, 0.95))
    if image is not None:
        bar = fig.add_axes((0.935, 0.15, 0.015, 0.7))
        fig.colorbar(image, cax=bar, label="score (0-100)")
    paths.append(out / "score_matrices.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    if (drawn := plot_retention(results, out)) is not None:
        paths.append(drawn)
    return paths


def plot_retention(results: Mapping[str, Any], out: Path) -> Path | None:
    """retention.png: per stream (rows) and training protocol (columns), each task's held-out loss over the
    cumulative optimizer steps of the stream (mean over seeds), stage boundaries dashed; None (nothing drawn)
    when the results hold no probes (retention_note says so)."""
    curves = retention_curves(results)
    if not curves:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    streams = [s for s in results["config"]["streams"] if any(k[0] == s for k in curves)]
    protocols = list(dict.fromkeys(k[1] for k in curves))
    # (at least 6.4 in wide: the two-line title must fit over a single panel)
    fig, axes = plt.subplots(len(streams), len(protocols), figsize=(max(6.4, 3.8 * len(protocols)), 3.0 * len(streams)),
                             squeeze=False)
    for i, stream in enumerate(streams):
        for j, protocol in enumerate(protocols):
            ax = axes[i][j]
            entry = curves.get((stream, protocol))
            if entry is None:
                ax.text(0.5, 0.5, "not run on\nthis stream", ha="center", va="center", fontsize=7, transform=ax.transAxes)
                ax.set_xticks([])
                ax.set_yticks([])
                continue
            for n, task in enumerate(entry["tasks"]):
                x, y = entry["curves"][task]
                ax.plot(x, y, marker=".", markersize=2, linewidth=1, label=f"{n + 1} {task}")
            for boundary in entry["boundaries"]:
                ax.axvline(boundary, color="gray", linestyle="--", linewidth=0.7)
            starts = [0, *entry["boundaries"]]
            for n, start in enumerate(starts):  # the stage's number at the top, inside its span
                ax.text(start, 1.0, f" stage {n + 1}", transform=ax.get_xaxis_transform(), fontsize=5,
                        va="top", ha="left", color="gray")
            ax.set_yscale("log")
            ax.set_title(f"{stream} {protocol} ({len(entry['seeds'])} seed{'s' if len(entry['seeds']) != 1 else ''})",
                         fontsize=8)
            ax.tick_params(axis="both", which="both", labelsize=6)
            ax.set_xlabel("cumulative optimizer steps", fontsize=7)
            ax.set_ylabel("held-out loss", fontsize=7)
            ax.legend(fontsize=5, title="task (stream order)", title_fontsize=5)
    fig.suptitle("held-out loss per task through each stream (mean over seeds; dashed: stage boundaries)\neach task "
                 "under the statistics the run trains it under: compare shapes across protocols, not levels",
                 fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 1 - 0.35 / (3.0 * len(streams))))
    path = out / "retention.png"
    out.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
