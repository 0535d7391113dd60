"""fan_ros.study.report on a small results dict whose numbers are worked out here: the signs people read (BWT
negative when a task is forgotten, FAN minus the baseline), the intervals, retention, and the Markdown tables
showing exactly those numbers."""

from __future__ import annotations

import math

import pytest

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
