"""fan_ros.study.report on a small results dict whose numbers are worked out here: the signs people read (BWT
negative when a task is forgotten, FAN minus the baseline), the intervals, retention, and the Markdown tables
showing exactly those numbers."""

from __future__ import annotations

import json
import math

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
