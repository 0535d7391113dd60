"""fan_ros.study.report on a small results dict whose numbers are worked out here: the signs people read (BWT
negative when a task is forgotten, FAN minus the baseline), the intervals, retention, and the Markdown tables
showing exactly those numbers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

import pytest

from fan_ros.study.errors import StudyError
from fan_ros.study.report import markdown, paired_differences, recompute, retention, summarize, t_interval

# two tasks; FAN forgets 10 points of task A, the baseline forgets 50 (seed 0) and 40 (seed 1)
FAN = {0: [[90, 0], [80, 70]], 1: [[90, 0], [80, 90]]}
BASE = {0: [[90, 0], [40, 60]], 1: [[80, 0], [40, 70]]}
SINGLE = [90.0, 80.0]  # the single-task references, in stream order


def results():
    runs = [{"stream": "S", "protocol": p, "seed": s, "tasks": ["A", "B"], "scores": m[s],
             "single_task": SINGLE} for p, m in (("FAN", FAN), ("ANS-I", BASE)) for s in (0, 1)]
    return {"simulator": "test", "calibration_fingerprint": "sha256:x", "runs": runs, "single_task": [],
            "config": {"streams": {"S": ["A", "B"]}, "seeds": [0, 1], "demos": 10, "rollouts": 5,
                       "train": {"head": "flow", "prediction": "", "chunk": 8, "steps": 10, "batch_size": 4}},
            "timing": {"wall_seconds": 60.0, "jobs": 1}}


def test_the_metrics_and_their_signs():
    fan0, base0 = recompute(results()["runs"][0]), recompute(results()["runs"][2])
    assert fan0["AS"] == 75.0 and fan0["BWT"] == -10.0  # (80 + 70) / 2; 80 - 90
    assert base0["AS"] == 50.0 and base0["BWT"] == -50.0
    assert fan0["FWT"] == pytest.approx(70 - 80)  # the last task's just-trained score minus its single-task one
    assert retention(results()["runs"][0]) == pytest.approx(80 / 90)


def test_fan_minus_each_baseline_paired_by_seed():
    d = paired_differences(results())["S"]["ANS-I"]
    # AS: seed 0 75 - 50 = 25, seed 1 85 - 55 = 30; BWT: -10 - -50 = 40, -10 - -40 = 30
    assert d["AS"]["mean"] == pytest.approx(27.5) and d["BWT"]["mean"] == pytest.approx(35.0)
    half = 12.706 * math.sqrt(12.5) / math.sqrt(2)  # t(0.975, 1 dof) * sample std / sqrt(n)
    assert d["AS"]["low"] == pytest.approx(27.5 - half) and d["AS"]["high"] == pytest.approx(27.5 + half)
    assert t_interval([1.0])["n"] == 1 and math.isnan(t_interval([1.0])["low"])


def test_the_tables_show_those_numbers():
    text = markdown(results())
    s = summarize(results())
    assert s["table"]["BWT"]["FAN"]["S"]["mean"] == -10.0 and s["table"]["BWT"]["ANS-I"]["S"]["mean"] == -45.0
    bwt = text.split("## Backward Transfer (BWT)")[1].split("##")[0]
    assert "| FAN | -10.0 ± 0.0 | -10.0 |" in bwt and "| ANS-I | -45.0 ± 7.1 | -45.0 |" in bwt
    assert "| S | ANS-I | +27.5 [" in text  # FAN minus the baseline, positive where FAN is better


def test_the_noise_floor_is_at_the_scale_of_seed_means_and_no_machine_path_is_shown():
    from fan_ros.study.report import compute_seconds, portable, seed_noise_floor

    floor = seed_noise_floor(results())
    # FAN's final rows: seed 0 [80, 70], seed 1 [80, 90]: a single-seed difference of 10 on average, over sqrt(2)
    assert floor["FAN"] == pytest.approx(10 / math.sqrt(2)) and floor["ANS-I"] == pytest.approx(5 / math.sqrt(2))
    r = results()
    for k, run in enumerate(r["runs"]):
        run["seconds"] = 100.0 * (k + 1)
    assert compute_seconds({**r, "single_task": [{"task": "A", "seed": 0, "seconds": 50.0}]}) == 1050.0
    assert portable("fan_ros study --resume /work/main/bench/results/study --cache /home/u/x/build/study/cache") == \
        "fan_ros study --resume bench/results/study --cache build/study/cache"
    r["command"] = "fan_ros study --out /work/main/bench/results/study"
    text = markdown(r, r["command"])
    assert "/work/main" not in text and "Command: `fan_ros study --out bench/results/study`" in text
    assert "Compute 0.3 CPU-hours" in text  # 1000 s of runs


def _probes(first_task_losses, second_task_losses, steps=(0, 5, 10)):
    """A two-stage run's probes: stage 1 probes A, stage 2 probes A and B, 10 steps per stage."""
    out = [{"stage": 1, "step": s, "total_step": s, "task": "A", "heldout_loss": v}
           for s, v in zip(steps, first_task_losses[:3])]
    for s, a, b in zip(steps, first_task_losses[3:], second_task_losses):
        out += [{"stage": 2, "step": s, "total_step": 10 + s, "task": "A", "heldout_loss": a},
                {"stage": 2, "step": s, "total_step": 10 + s, "task": "B", "heldout_loss": b}]
    return out


def probed_results():
    r = results()
    r["config"].update({"demos_per_seed": True, "heldout": 2, "probe_every": 5})
    r["demonstrations"] = {"layout": "per-seed", "seeds": {"0": {"demonstrations": [0, 9]},
                                                           "1": {"demonstrations": [10000, 10009]}}}
    # FAN keeps task A's fit (0.2 -> 0.25), ANS-I loses it (0.2 -> 0.8); seed 1 doubles every loss
    curves = {"FAN": ([0.8, 0.4, 0.2, 0.2, 0.22, 0.25], [0.9, 0.5, 0.3]),
              "ANS-I": ([0.8, 0.4, 0.2, 0.2, 0.5, 0.8], [0.9, 0.5, 0.3])}
    for run in r["runs"]:
        a, b = curves[run["protocol"]]
        scale = 1 + run["seed"]
        run["trained_with"] = run["protocol"]
        run["probes"] = _probes([scale * v for v in a], [scale * v for v in b])
    return r


def test_retention_curves_average_the_seeds_and_keep_both_probes_of_a_boundary():
    from fan_ros.study.report import heldout_growth, retention_curves

    curves = retention_curves(probed_results())
    fan = curves[("S", "FAN")]
    assert fan["tasks"] == ["A", "B"] and fan["boundaries"] == [10] and fan["seeds"] == [0, 1]
    x, y = fan["curves"]["A"]
    assert x == [0, 5, 10, 10, 15, 20]  # the end of stage 1, then the start of stage 2, at the same step
    assert y == pytest.approx([1.5 * v for v in (0.8, 0.4, 0.2, 0.2, 0.22, 0.25)])  # mean of 1x and 2x
    assert fan["curves"]["B"][0] == [10, 15, 20]
    growth = heldout_growth(probed_results())
    assert growth["FAN"]["ratio"] == pytest.approx(1.25) and growth["ANS-I"]["ratio"] == pytest.approx(4.0)
    assert growth["FAN"]["after_own_stage"] == pytest.approx(0.3) and growth["FAN"]["tasks"] == 2  # A, 2 seeds


def test_the_report_draws_retention_png_from_probes(tmp_path):
    from fan_ros.study.report import plot

    r = probed_results()
    r["runs"].append({**r["runs"][2], "protocol": "ANS-III", "trained_with": "ANS-I"})
    del r["runs"][-1]["probes"]  # a guest: its curve is its host's
    paths = plot(r, tmp_path)
    assert tmp_path / "retention.png" in paths
    assert (tmp_path / "retention.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = markdown(r)
    held = text.split("## Held-out loss (probes)")[1].split("##")[0]
    assert "| FAN | 0.3000 | 0.3750 | 1.25 | 2 |" in held and "| ANS-I | 0.3000 | 1.2000 | 4.00 | 2 |" in held
    assert "ANS-III: trained in another protocol's run" in held
    assert "Demonstrations: per seed: every seed trained on its own 10 per task (seed 0 from 0, seed 1 from 10000)" in text


def test_results_without_probes_or_per_seed_demonstrations_still_report(tmp_path):
    """Results made before either (bench/results/study's): the report says the seeds shared seed 0's
    demonstrations, draws everything but retention.png and says why not."""
    from fan_ros.study.report import plot, retention_note

    old = results()
    paths = plot(old, tmp_path)
    assert paths and tmp_path / "retention.png" not in paths and not (tmp_path / "retention.png").exists()
    text = markdown(old)
    assert "Demonstrations: shared: every seed trained on seed 0's 10 per task" in text
    assert retention_note(old) in text and "no held-out probes" in retention_note(old)
    assert retention_note(probed_results()) is None


def test_fan_ros_study_report_of_the_committed_old_results(tmp_path):
    from conftest import ROOT, run_fan_ros

    code, stdout, stderr = run_fan_ros("study", "--report", ROOT / "bench" / "results" / "study" / "results.json",
                                       "--out", tmp_path, timeout=300)
    assert code == 0, stderr
    assert "retention.png not drawn" in stdout and not (tmp_path / "retention.png").exists()
    assert "Demonstrations: shared: every seed trained on seed 0's 100 per task" in (tmp_path / "results.md").read_text()
    assert (tmp_path / "metrics.png").exists()


def test_merged_parts_keep_every_seeds_layout_and_probes():
    from fan_ros.study.report import merge_results, retention_curves

    whole = probed_results()
    parts = []
    for seed in (0, 1):
        part = json.loads(json.dumps(whole))
        part["config"].update(seeds=[seed], protocols=["FAN", "ANS-I"])
        part["runs"] = [r for r in part["runs"] if r["seed"] == seed]
        part["demonstrations"]["seeds"] = {str(seed): whole["demonstrations"]["seeds"][str(seed)]}
        parts.append(part)
    merged = merge_results(parts, ["a.json", "b.json"])
    assert merged["demonstrations"]["seeds"] == whole["demonstrations"]["seeds"]
    assert retention_curves(merged) == retention_curves(whole)
    # a part of the shared layout (made before per-seed demonstrations) is another study
    del parts[1]["config"]["demos_per_seed"]
    with pytest.raises(StudyError, match="demos_per_seed"):
        merge_results(parts, ["a.json", "b.json"])


def _part(seeds, protocols=("FAN", "ANS-I"), **extra):
    """A results file of `fan_ros study` over `seeds` (the runs of results(), renumbered), with its timing."""
    base = results()
    template = {r["protocol"]: r for r in base["runs"] if r["seed"] == 0}
    runs = [dict(template.get(p, template["ANS-I"]), protocol=p, seed=s,
                 stages=[{"samples_per_second": 100.0 * (s + 1), "shared_with_reference": False},
                         {"samples_per_second": 1.0, "shared_with_reference": True}])
            for s in seeds for p in protocols]
    part = dict(base, runs=runs, single_task=[{"task": "A", "seed": s} for s in seeds],
                config=dict(base["config"], seeds=list(seeds), protocols=list(protocols)),
                timing={"wall_seconds": 10.0 * (seeds[0] + 1), "demo_seconds": 1.0 + seeds[0], "jobs": 2, "cpus": 4},
                command=f"fan_ros study --seeds {','.join(map(str, seeds))}", format=1)
    part.update(extra)
    return part


def test_merged_results_concatenate_the_runs_and_say_where_they_came_from():
    from fan_ros.study.report import merge_results

    merged = merge_results([_part([0]), _part([2, 1], protocols=("FAN", "ANS-II"))], ["a.json", "b.json"])
    assert [(r["protocol"], r["seed"]) for r in merged["runs"]] == [("FAN", 0), ("ANS-I", 0), ("FAN", 2),
                                                                    ("ANS-II", 2), ("FAN", 1), ("ANS-II", 1)]
    assert merged["single_task"] == [{"task": "A", "seed": 0}, {"task": "A", "seed": 2}, {"task": "A", "seed": 1}]
    assert merged["config"]["seeds"] == [0, 1, 2] and merged["config"]["protocols"] == ["FAN", "ANS-I", "ANS-II"]
    assert merged["config"]["demos"] == 10 and merged["simulator"] == "test" and merged["format"] == 1
    timing = merged["timing"]
    assert timing["wall_seconds"] == 40.0 and timing["demo_seconds"] == 4.0  # 10 + 30, 1 + 3
    # the median over the stages each run trained itself (300 for seed 2, 200 for seed 1), not the adopted ones
    assert timing["training_samples_per_second_median"] == 200.0
    assert timing["jobs"] == 2 and timing["cpus"] == 4
    assert timing["parts"] == [dict(_part([0])["timing"], source="a.json"), dict(_part([2])["timing"], source="b.json")]
    assert merged["command"] == "fan_ros study --seeds 0 + fan_ros study --seeds 2,1"
    assert merged["merged_from"] == ["a.json", "b.json"]
    nameless = merge_results([_part([0], command=""), _part([1])], ["a.json", "b.json"])
    assert nameless["command"] == "a.json + fan_ros study --seeds 1"  # a part without a command is named by its file


def test_results_that_do_not_belong_together_are_refused_naming_the_files():
    from fan_ros.study.errors import StudyError
    from fan_ros.study.report import merge_results

    with pytest.raises(StudyError, match="^merge: give at least two results files$"):
        merge_results([_part([0])], ["a.json"])
    for key in ("format", "simulator", "calibration_fingerprint"):
        with pytest.raises(StudyError, match=f"^merge: b.json has {key} 'other', a.json has {_part([0])[key]!r}$"):
            merge_results([_part([0]), _part([1], **{key: "other"})], ["a.json", "b.json"])
    other = _part([1])
    other["config"] = dict(other["config"], demos=20)
    with pytest.raises(StudyError, match="^merge: config 'demos' differs: b.json has 20, a.json has 10$"):
        merge_results([_part([0]), other], ["a.json", "b.json"])
    extra = _part([1])
    extra["config"] = dict(extra["config"], note="x")
    with pytest.raises(StudyError, match="^merge: config 'note' differs: b.json has 'x', a.json has None$"):
        merge_results([_part([0]), extra], ["a.json", "b.json"])
    jobs = _part([1])
    jobs["config"] = dict(jobs["config"], jobs=8)  # seeds, protocols and jobs may differ
    assert len(merge_results([_part([0]), jobs], ["a.json", "b.json"])["runs"]) == 4
    with pytest.raises(StudyError, match=r"^merge: run \('S', 'FAN', 1\) is in both b.json and c.json$"):
        merge_results([_part([0]), _part([1]), _part([1])], ["a.json", "b.json", "c.json"])
    twice = _part([1])
    twice["runs"] = []
    twice["single_task"] = [{"task": "A", "seed": 0}]
    with pytest.raises(StudyError, match=r"^merge: single-task reference \('A', 0\) is in both a.json and b.json$"):
        merge_results([_part([0]), twice], ["a.json", "b.json"])
    untimed = _part([1])
    del untimed["timing"], untimed["single_task"], untimed["command"]
    for run in untimed["runs"]:
        del run["stages"]
    merged = merge_results([_part([0]), untimed], ["a.json", "b.json"])
    assert merged["timing"]["wall_seconds"] == 10.0 and merged["timing"]["demo_seconds"] == 1.0
    assert merged["timing"]["parts"][1] == {"source": "b.json"} and merged["single_task"] == [{"task": "A", "seed": 0}]
    assert merged["command"] == "fan_ros study --seeds 0 + b.json"
    first_untimed = merge_results([untimed, _part([0])], ["b.json", "a.json"])
    assert first_untimed["timing"]["jobs"] is None and first_untimed["timing"]["cpus"] is None
    no_stages = _part([0])
    for run in no_stages["runs"]:
        del run["stages"]
    assert merge_results([no_stages, untimed], ["a.json", "b.json"])["timing"]["training_samples_per_second_median"] is None


def test_the_pictures_show_the_table_the_orders_and_the_score_matrices(tmp_path, monkeypatch):
    """plot(): what each figure holds, read from the figures themselves as they are saved."""
    import matplotlib.figure

    from fan_ros.study.report import plot

    r = results()
    r["config"]["streams"] = {"S": ["A_long_name", "B"], "T": ["B", "A_long_name"]}
    for run in r["runs"]:
        run["tasks"] = ["A_long_name", "B"]
    r["runs"].append({"stream": "T", "protocol": "FAN", "seed": 0, "tasks": ["B", "A_long_name"],
                      "scores": [[70, 0], [61, 80]], "single_task": SINGLE[::-1]})
    saved = {}
    original = matplotlib.figure.Figure.savefig

    def keep(fig, path, *args, **kwargs):
        saved[path.name] = fig
        assert kwargs.pop("dpi") == 110
        return original(fig, path, *args, dpi=20, **kwargs)  # a small rendering: the figure is what is checked

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", keep)
    paths = plot(r, tmp_path / "pictures")
    assert paths == [tmp_path / "pictures" / n for n in ("metrics.png", "task_order_sensitivity.png", "score_matrices.png")]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)

    s = summarize(r)
    axes = saved["metrics.png"].axes
    assert [a.get_title() for a in axes] == ["Average Score (higher is better)", "Backward Transfer (0 = nothing forgotten)",
                                             "Forward Transfer (vs the single-task policy)"]
    assert [a.get_ylabel() for a in axes] == [f"{m} (score points, 0-100 scale)" for m in ("AS", "BWT", "FWT")]
    for ax, metric in zip(axes, ("AS", "BWT", "FWT")):
        assert [t.get_text() for t in ax.get_xticklabels()] == ["FAN", "ANS-I"]
        heights = [p.get_height() for p in ax.patches]  # stream S's bars, then T's (ANS-I not run on T: NaN)
        expected = [s["table"][metric][p][st]["mean"] for st in ("S", "T") for p in ("FAN", "ANS-I")]
        np.testing.assert_allclose(heights, expected)
        legend = ax.get_legend()
        assert [t.get_text() for t in legend.get_texts()] == ["S", "T"] and legend.get_title().get_text() == "stream"
    assert saved["metrics.png"].texts[0].get_text() == ("bars: mean over 2 seed(s); error bars: sample std over seeds "
                                                       "(not a confidence interval; results.md has the paired 95% intervals)")
    for ax in axes:  # a thin black zero line
        assert [(list(ln.get_ydata()), ln.get_color(), ln.get_linewidth()) for ln in ax.lines
                if list(ln.get_ydata()) == [0, 0]] == [([0, 0], "black", 0.5)]

    order = saved["task_order_sensitivity.png"].axes[0]
    assert [p.get_height() for p in order.patches] == [s["task_order_sensitivity"]["FAN"]["mean_abs"]]
    assert order.get_title() == "task-order sensitivity" and order.get_ylabel() == "mean |final score difference|"

    fig = saved["score_matrices.png"]
    grid = fig.axes[:4]  # 2 streams x 2 protocols, then the colorbar
    assert [a.get_title() for a in grid] == ["FAN", "ANS-I", "", ""]
    assert [a.get_ylabel() for a in grid] == ["S", "", "T", ""]
    assert [t.get_text() for t in grid[0].texts] == ["90", "0", "80", "70"]  # FAN on S, seed 0, row by row
    assert [t.get_color() for t in grid[0].texts] == ["black", "white", "black", "black"]  # dark on light
    assert [t.get_text() for t in grid[2].texts] == ["70", "0", "61", "80"] and grid[2].texts[2].get_color() == "black"
    assert grid[0].images[0].get_clim() == (0, 100) and grid[0].images[0].get_cmap().name == "viridis"
    assert [t.get_text() for t in grid[3].texts] == ["not run on\nthis stream"]
    assert [t.get_text() for t in grid[2].get_xticklabels()] == ["B", "A_long_n"]  # names cut at 8 characters
    assert [t.get_text() for t in grid[2].get_yticklabels()] == ["after 1", "after 2"]
    assert fig._suptitle.get_text() == ("score matrices c[i][j], seed 0: row i = scores after training through task i, "
                                        "column j = task j (blank: not yet trained)")
    assert len(fig.axes) == 5 and fig.axes[4].get_ylabel() == "score (0-100)"


#: What markdown() writes for rich_results(), read and checked by hand once (the numbers are worked out in the
#: comments of rich_results); regenerate with `python test/study/test_report.py` after a deliberate change.
EXPECTED = Path(__file__).with_name("expected_report.md")


def rich_results():
    """Three seeds over two streams of the same tasks in both orders (task-order sensitivity), ANS-II run on one
    stream only, the coverage ablation on S, the coverage section, single-task references of a pretrained base."""
    r = results()
    r["config"].update(streams={"S": ["A", "B"], "T": ["B", "A"]}, seeds=[0, 1, 2], ablation_streams=["X", "S"],
                       pretrain={"steps": 5})
    r["config"]["train"] = dict(r["config"]["train"], prediction="velocity")
    r["runs"] = []
    for seed in (0, 1, 2):
        for stream, tasks in (("S", ["A", "B"]), ("T", ["B", "A"])):
            for protocol, drop in (("FAN", 10), ("ANS-I", 40), ("ANS-II", 25)):
                if protocol == "ANS-II" and stream == "T":
                    continue
                first, second = 90 - 5 * seed, 70 + 10 * seed
                r["runs"].append({"stream": stream, "protocol": protocol, "seed": seed, "tasks": tasks,
                                  "scores": [[first, 0], [first - drop - (stream == "T") * 5, second]],
                                  "single_task": SINGLE, "seconds": 500.0})
    # 15 runs of 500 s and references of 601 s in all: 8101 s, 2.25 CPU-hours and a second
    r["single_task"] = [{"task": t, "seed": s, "score": 90.0 - s, "seconds": 100.0 + (s == 2 and t == "A")}
                        for t in ("B", "A") for s in (0, 1, 2)]
    r["coverage"] = {"streams": {"S": {"first_task": "A", "amplification_max": 3.25, "amplification_dim": "right_joint2",
                                       "narrowest_active_width": 0.00123, "narrowest_active": "B: right_joint6"}},
                     "tasks": {"A": {"outside_q(C)": 0.0125, "width_share_of_q(C)": [0.0, 0.5, 0.25, 1.5]},
                               "B": {"outside_q(C)": 0.0, "width_share_of_q(C)": [0.0, 0.0]}}}
    r["timing"] = {"wall_seconds": 3.0, "jobs": 2, "training_samples_per_second_median": 1234.5}
    return r


EXPECTED_SPARSE = Path(__file__).with_name("expected_report_sparse.md")


def sparse_results():
    """What a study from scratch can leave out or hold once: no timing, single-task references, prediction or
    seconds; a one-task stream (no BWT or FWT), a stream nobody ran, a second reversed stream; ANS-I on one seed
    of two streams (no std shown, no noise floor), FAN-exp in the ablation; runs that learned nothing (retention
    undefined) or half a point; coverage without the narrowest width, a width share at the 1e-6 cut."""
    r = results()
    r["config"] = {"streams": {"S": ["A", "B"], "T": ["B", "A"], "U": ["A"], "V": ["B", "A"]}, "seeds": [0, 1],
                   "demos": 3, "rollouts": 2, "ablation_streams": ["S"],
                   "train": {"head": "mlp", "chunk": 1, "steps": 7, "batch_size": 2}}
    runs = [("S", "FAN", 0, [[90, 0], [80, 70]]), ("S", "FAN", 1, [[70, 0], [60, 90]]),
            ("T", "FAN", 0, [[0, 0], [50, 60]]), ("T", "FAN", 1, [[0.5, 0], [40, 60]]),
            ("U", "FAN", 0, [[55]]), ("U", "FAN", 1, [[65]]),
            ("S", "FAN-exp", 0, [[85, 0], [75, 65]]),
            ("S", "ANS-I", 0, [[90, 0], [40, 60]]), ("T", "ANS-I", 0, [[80, 0], [30, 50]])]
    r["runs"] = [{"stream": st, "protocol": p, "seed": seed, "tasks": r["config"]["streams"][st], "scores": c,
                  "single_task": SINGLE[:len(c)]} for st, p, seed, c in runs]
    r["runs"][0]["seconds"] = 3.0
    r["coverage"] = {"streams": {"S": {"first_task": "A", "amplification_max": 1.0, "amplification_dim": "left_joint1"}},
                     "tasks": {"A": {"outside_q(C)": 0.5, "width_share_of_q(C)": [1e-6, 0.5, 2e-6]}}}
    del r["single_task"], r["timing"]
    return r


def test_the_whole_report_of_a_rich_study():
    for results_of, path in ((rich_results, EXPECTED), (sparse_results, EXPECTED_SPARSE)):
        text = markdown(results_of(), command="fan_ros study --out /home/someone/fan/build/study --seeds 0,1,2")
        expected = path.read_text()
        assert text == expected, "".join(__import__("difflib").unified_diff(
            expected.splitlines(True), text.splitlines(True), path.name, "markdown()"))


def test_what_a_sparse_study_leaves_undefined():
    from fan_ros.study.errors import StudyError
    from fan_ros.study.report import compute_seconds

    r = sparse_results()
    assert "Command:" not in markdown(r)  # no command given, none shown
    with pytest.raises(StudyError, match="^results hold no runs$"):
        summarize(dict(r, runs=[]))
    assert compute_seconds(dict(r, single_task=[{"task": "A", "seed": 0}, {"task": "A", "seed": 1, "seconds": 2.0}])) == 5.0
    one = t_interval([4.0])
    assert set(one) == {"mean", "low", "high", "n"} and one["mean"] == 4.0 and one["n"] == 1
    assert math.isnan(one["low"]) and math.isnan(one["high"])
    assert compute_seconds(r) == 3.0  # only the first run says its seconds; no single-task references
    del r["runs"][0]["seconds"]
    assert compute_seconds(r) == 0.0
    table = summarize(r)["table"]
    assert table["AS"]["ANS-I"]["S"] == {"mean": 50.0, "std": 0.0, "seeds": 1}  # one seed: no spread
    assert table["AS"]["ANS-I"]["U"]["seeds"] == 0 and table["AS"]["ANS-I"]["U"]["std"] == 0.0
    assert math.isnan(table["AS"]["ANS-I"]["U"]["mean"])
    assert recompute(r["runs"][4]) == {"AS": 55.0, "BWT": None, "FWT": None}  # one task: nothing to transfer
    assert retention(r["runs"][2]) is None and retention(r["runs"][3]) == pytest.approx(40 / 0.5)


def test_t_intervals_skip_missing_values_and_use_the_normal_quantile_past_ten_degrees_of_freedom():
    assert t_interval([]) == {"mean": pytest.approx(float("nan"), nan_ok=True), "low": pytest.approx(float("nan"), nan_ok=True),
                              "high": pytest.approx(float("nan"), nan_ok=True), "n": 0}
    three = t_interval([1.0, None, 2.0, 6.0])
    half = 4.303 * math.sqrt(7.0) / math.sqrt(3)  # t(0.975, 2 dof) * sample std (sqrt 7) / sqrt(3)
    assert three["n"] == 3 and three["mean"] == 3.0 and three["low"] == pytest.approx(3.0 - half)
    assert three["high"] == pytest.approx(3.0 + half)
    eleven = t_interval([0.0, 2.0] * 5 + [1.0])  # 10 dof: the table's last entry
    std = float(np.std([0.0, 2.0] * 5 + [1.0], ddof=1))
    assert eleven["high"] - eleven["mean"] == pytest.approx(2.228 * std / math.sqrt(11))
    twelve = t_interval([0.0, 2.0] * 6)  # 11 dof: 1.96
    assert twelve["high"] - twelve["mean"] == pytest.approx(1.96 * float(np.std([0.0, 2.0] * 6, ddof=1)) / math.sqrt(12))


if __name__ == "__main__":
    for results_of, path in ((rich_results, EXPECTED), (sparse_results, EXPECTED_SPARSE)):
        path.write_text(markdown(results_of(), command="fan_ros study --out /home/someone/fan/build/study --seeds 0,1,2"))
        print(f"wrote {path}")
