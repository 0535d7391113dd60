"""`fan_ros study --quick` end to end (real simulator, real training, real bags): the results hold every run's
score matrix, the metrics recompute from those matrices, protocols that share training agree where they must,
and the report is re-derived from the JSON alone."""

import json

import pytest

from fan_ros.core import metrics
from fan_ros.core.protocols import Protocol

# (make test-fast skips it; make test and CI run it). The quick study runs in the first test's setup: beside a
# CPU-bound process it took over the default 300 s (its subprocess may take 900)
pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]

PROTOCOLS = [p.value for p in Protocol]


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    from conftest import run_fan_ros

    out = tmp_path_factory.mktemp("study")
    code, stdout, stderr = run_fan_ros("study", "--quick", "--out", out, "--cache", out / "cache", timeout=900)
    assert code == 0, stdout[-3000:] + stderr[-3000:]
    return out, json.loads((out / "results.json").read_text()), stdout


def test_quick_study_writes_every_runs_score_matrix_and_the_metrics_recompute(quick_study):
    out, results, stdout = quick_study
    assert results["format"] == "fan_ros/study@1" and results["command"].startswith("fan_ros study --quick")
    runs = results["runs"]
    # FAN-exp (the coverage ablation) runs on the ablation stream only
    expected = [(s, p) for s in ("Q-1", "Q-2") for p in PROTOCOLS if p != "FAN-exp" or s in results["config"]["ablation_streams"]]
    assert results["config"]["ablation_streams"] == ["Q-2"]
    assert sorted((r["stream"], r["protocol"]) for r in runs) == sorted(expected)
    single = {(e["task"], e["seed"]): e["score"] for e in results["single_task"]}
    for run in runs:
        c = run["scores"]
        assert len(c) == len(run["tasks"]) == 2 and c[0][1] is None  # nothing scored before it is trained
        assert all(0 <= v <= 100 for row in c for v in row if v is not None)
        assert run["single_task"] == [single[(t, run["seed"])] for t in run["tasks"]]
        assert run["AS"] == pytest.approx(metrics.average_score(c))
        assert run["BWT"] == pytest.approx(c[1][0] - c[0][0])
        assert run["FWT"] == pytest.approx(c[1][1] - run["single_task"][1])
        # the buffer replays the first task at stage 2 (0.2 x 8 demos -> 2 episodes), never at stage 1
        assert run["stages"][0]["replay_batches"] == 0 and run["stages"][1]["buffer_episodes"] == {run["tasks"][0]: 2}
        assert run["stages"][1]["replay_batches"] > 0  # and stage 2 draws batches from it
    by = {(r["stream"], r["protocol"]): r for r in runs}
    for stream in ("Q-1", "Q-2"):
        # stage 1 of ANS-I, II, IV is the single-task reference of task 1 (trained once and adopted: that this
        # equals training it is test_heads_and_continual's); FAN's and FAN-exp's stage 1 is their own
        for p in ("ANS-I", "ANS-II", "ANS-III", "ANS-IV"):
            assert by[(stream, p)]["stages"][0]["shared_with_reference"], p
            assert by[(stream, p)]["scores"][0][0] == by[(stream, p)]["single_task"][0], p
        assert not by[(stream, "FAN")]["stages"][0]["shared_with_reference"]
        # ANS-III is ANS-I's run evaluated under q(D_1): identical where q(D_1) is what ANS-I uses too
        i, iii = by[(stream, "ANS-I")], by[(stream, "ANS-III")]
        assert iii["trained_with"] == "ANS-I" and iii["scores"][1][0] == i["scores"][1][0]
        assert {r["stages"][1]["train_fingerprint"] for p, r in by.items() if p[0] == stream} >= {
            i["stages"][1]["train_fingerprint"], by[(stream, "FAN")]["stages"][1]["train_fingerprint"]}
        assert by[(stream, "FAN")]["stages"][0]["train_fingerprint"] == results["calibration_fingerprint"]
    # q(C) is the scripted calibration routine played on the simulated robot, frozen like `stats compute`
    from fan_ros.core.stats_file import NormStats

    calibration = NormStats.load(results["calibration_file"])
    assert calibration.protocol == "FAN" and calibration.fingerprint == results["calibration_fingerprint"]
    # kept in the study's folder (a resume reads it there), a copy of the recording in the cache named by the
    # routine's defining inputs (fan_ros.study.demos.routine_key), with the bag it was frozen from
    assert results["calibration_file"] == str(out / "runs" / "calibration" / "stats.json")
    from fan_ros.config import load_embodiment
    from fan_ros.study.demos import routine_key

    [cached] = (out / "cache").glob(f"demos-*/calibration-s0-{routine_key(load_embodiment(), 0)}.json")
    assert cached.read_bytes() == (out / "runs" / "calibration" / "stats.json").read_bytes()
    assert cached.with_suffix(".mcap").read_bytes() == (out / "runs" / "calibration" / "calibration.mcap").read_bytes()
    assert results["timing"]["training_samples_per_second_median"] > 0
    coverage = results["coverage"]
    assert set(coverage["streams"]) == {"Q-1", "Q-2"} and set(coverage["tasks"]) == {"press_button", "push_box"}
    for stream, v in coverage["streams"].items():
        # teleoperation-like demonstrations: no dimension a task moves is held still, so q(D_1) stretches by
        # tens, not hundreds
        assert v["narrowest_active_width"] >= 1e-3 and 1.0 < v["amplification_max"] < 100, (stream, v)
    # the base every run fine-tuned was pretrained (on generic motions) before the stream
    assert results["config"]["pretrain"]["steps"] > 0 and results["timing"]["pretrain_seconds"] > 0
    # --quick probes every 50 of its 300 steps per stage on 2 held-out episodes per task, from seed 0's own block
    assert results["config"]["demos_per_seed"] is True and results["config"]["probe_every"] == 50
    assert results["demonstrations"]["seeds"]["0"] == {"demonstrations": [0, 7], "heldout": [9000, 9001]}
    for run in runs:
        if run["trained_with"] != run["protocol"]:
            assert "probes" not in run  # a guest: its host holds the curve
            continue
        seen = [(p["stage"], p["step"], p["task"]) for p in run["probes"]]
        assert seen == [(1, s, run["tasks"][0]) for s in range(0, 301, 50)] + \
            [(2, s, t) for s in range(0, 301, 50) for t in run["tasks"]], run["protocol"]


def test_quick_study_report_tables_and_plots_are_derived_from_the_json(quick_study, tmp_path):
    from conftest import run_fan_ros

    out, results, _ = quick_study
    md = (out / "results.md").read_text()
    for heading in ("Average Score", "Backward Transfer", "Forward Transfer", "Task-order sensitivity", "Coverage ablation"):
        assert heading in md
    fan = next(r for r in results["runs"] if r["stream"] == "Q-1" and r["protocol"] == "FAN")
    assert f"| FAN | {fan['AS']:.1f} |" in md
    assert "## Held-out loss (probes)" in md and "Demonstrations: per seed" in md
    for png in ("metrics.png", "task_order_sensitivity.png", "score_matrices.png", "retention.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # tamper with one score: --report recomputes AS from the matrix, not from the stored number
    fan["scores"][1] = [0.0, 0.0]
    (tmp_path / "input").mkdir()
    (tmp_path / "input" / "results.json").write_text(json.dumps(results))
    code, stdout, stderr = run_fan_ros("study", "--report", tmp_path / "input" / "results.json", "--out", tmp_path / "report")
    assert code == 0, stderr
    assert "| FAN | 0.0 |" in (tmp_path / "report" / "results.md").read_text()
    assert (tmp_path / "report" / "metrics.png").exists() and sorted(p.name for p in (tmp_path / "input").iterdir()) == ["results.json"]
    reported = json.loads((tmp_path / "report" / "results.json").read_text())  # beside it, the metrics recomputed
    assert next(r for r in reported["runs"] if r["stream"] == "Q-1" and r["protocol"] == "FAN")["AS"] == 0.0
    # the input's folder only when asked
    code, stdout, stderr = run_fan_ros("study", "--report", tmp_path / "input" / "results.json", "--out", tmp_path / "input")
    assert code == 0, stderr
    assert "| FAN | 0.0 |" in (tmp_path / "input" / "results.md").read_text()
    assert json.loads((tmp_path / "input" / "results.json").read_text()) == results  # (the input itself untouched)


def test_results_of_two_runs_of_one_study_merge_into_one_report(quick_study, tmp_path):
    """Seeds run separately (seed 0 one day, seed 1 the next) report together; a file of another study or a
    run present twice is refused."""
    from conftest import run_fan_ros

    _, results, _ = quick_study
    second = json.loads(json.dumps(results))
    second["config"]["seeds"] = [1]
    for run in second["runs"]:
        run["seed"] = 1
        run["scores"] = [[100.0 if v is not None else None for v in row] for row in run["scores"]]
    for entry in second["single_task"]:
        entry["seed"] = 1
    (tmp_path / "a.json").write_text(json.dumps(results))
    (tmp_path / "b.json").write_text(json.dumps(second))
    code, stdout, stderr = run_fan_ros("study", "--report", tmp_path / "a.json", tmp_path / "b.json", "--out", tmp_path / "merged")
    assert code == 0, stderr
    merged = json.loads((tmp_path / "merged" / "results.json").read_text())
    assert merged["config"]["seeds"] == [0, 1] and len(merged["runs"]) == 2 * len(results["runs"])
    assert len(merged["single_task"]) == 2 * len(results["single_task"]) and merged["merged_from"][1].endswith("b.json")
    fan = [r for r in merged["runs"] if r["stream"] == "Q-1" and r["protocol"] == "FAN"]
    mean = (metrics.average_score(fan[0]["scores"]) + 100.0) / 2  # seed 1 scored 100 everywhere
    assert f"| FAN | {mean:.1f} ±" in (tmp_path / "merged" / "results.md").read_text()
    code, _, stderr = run_fan_ros("study", "--report", tmp_path / "a.json", tmp_path / "a.json", "--out", tmp_path / "twice")
    assert code == 2 and "in both" in stderr
    second["config"]["demos"] = 99
    (tmp_path / "c.json").write_text(json.dumps(second))
    code, _, stderr = run_fan_ros("study", "--report", tmp_path / "a.json", tmp_path / "c.json", "--out", tmp_path / "other")
    assert code == 2 and "'demos'" in stderr and "c.json" in stderr


def test_study_refuses_unknown_tasks_and_bad_options(tmp_path):
    from conftest import run_fan_ros

    code, _, stderr = run_fan_ros("study", "--streams", "X=press_button,make_coffee", "--out", tmp_path)
    assert code == 2 and "make_coffee" in stderr
    code, _, stderr = run_fan_ros("study", "--quick", "--protocols", "ANS-V", "--out", tmp_path)
    assert code == 2 and "ANS-V" in stderr
    code, _, stderr = run_fan_ros("study", "--report", tmp_path / "missing.json")
    assert code == 2 and "missing.json" in stderr
