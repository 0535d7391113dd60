"""fan_ros.calibration.report in this process (`fan_ros stats protocols` runs it in a subprocess): every protocol's
statistics per stage of a two-task stream, the coverage and amplification numbers against q(C), the files it
writes and what the Markdown says; plus the calibrate node's parameter table (fan_ros.calibration.parameters)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.bagio.dataset import compute_bag_stats, load_episodes
from fan_ros.calibration.coverage import amplification
from fan_ros.calibration.report import protocols_report
from fan_ros.core.errors import ProtocolError
from fan_ros.core.protocols import Protocol, ProtocolPlanner
from fan_ros.core.stats_file import NormStats

CALIBRATION = ROOT / "bags" / "calibration" / "sample"
STREAM = [ROOT / "bags" / "tasks" / "push_box.mcap", ROOT / "bags" / "tasks" / "press_button.mcap"]


@pytest.fixture(scope="module")
def report(tmp_path_factory, embodiment):
    out = tmp_path_factory.mktemp("protocols")
    return out, protocols_report(CALIBRATION, STREAM, out, embodiment, seed=3)


def test_the_report_names_its_inputs_and_every_protocol(report, embodiment):
    out, r = report
    cal = compute_bag_stats([CALIBRATION], embodiment, protocol="FAN")
    assert r["calibration"]["fingerprint"] == cal.fingerprint and r["calibration"]["source"] == str(CALIBRATION)
    assert NormStats.load(out / r["calibration"]["file"]).fingerprint == cal.fingerprint
    tasks = [load_episodes(p, embodiment, task=n) for p, n in zip(STREAM, ("push_box", "press_button"))]
    assert r["tasks"] == [{"name": n, "source": str(p), "episodes": len(t), "action_samples": sum(len(e.actions) for e in t)}
                          for n, p, t in zip(("push_box", "press_button"), STREAM, tasks)]
    assert r["seed"] == 3 and list(r["protocols"]) == [p.value for p in Protocol]
    assert json.loads((out / "report.json").read_text()) == {k: v for k, v in r.items() if k != "markdown_path"}
    assert r["markdown_path"] == str(out / "report.md")
    assert (out / "intervals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_each_stage_names_the_statistics_its_protocol_plans(report, embodiment):
    out, r = report
    cal = compute_bag_stats([CALIBRATION], embodiment, protocol="FAN")
    tasks = [load_episodes(p, embodiment, task=n) for p, n in zip(STREAM, ("push_box", "press_button"))]
    actions = [np.concatenate([e.actions for e in t]) for t in tasks]
    names = ["push_box", "press_button"]

    def fingerprint(ref):
        assert ref.startswith("stats/") and ref.endswith(".json")
        return NormStats.load(out / ref).fingerprint

    for protocol in Protocol:
        planner = ProtocolPlanner(protocol, tasks, embodiment.names, embodiment.names, calibration=cal, seed=3)
        entry = r["protocols"][protocol.value]
        final = planner.plan(2)
        for k, stage in enumerate(entry["stages"], start=1):
            plan = planner.plan(k)
            assert stage["stage"] == k and stage["task"] == names[k - 1]
            assert fingerprint(stage["train"]) == plan.train.fingerprint
            assert {t: fingerprint(s) for t, s in stage["replay"].items()} == {names[j]: s.fingerprint for j, s in plan.replay.items()}
            assert stage["replay_episodes"] == {names[j]: list(idx) for j, idx in plan.buffer.items()}
            assert {t: fingerprint(s) for t, s in stage["evaluation"].items()} == {
                names[j]: s.fingerprint for j, s in plan.evaluation.items()}
            normalized = plan.train.normalizer("action", warn=False).normalize(actions[k - 1])
            coverage = entry["coverage"][names[k - 1]]
            assert coverage["samples_outside_at_training"] == float(np.mean(np.any(np.abs(normalized) > 1, axis=1)))
            assert coverage["values_outside_at_training"] == float(np.mean(np.abs(normalized) > 1))
            assert coverage["per_dim_outside_at_training"] == [float(v) for v in np.mean(np.abs(normalized) > 1, axis=0)]
            at_end = final.evaluation[k - 1].normalizer("action", warn=False).normalize(actions[k - 1])
            assert coverage["values_outside_at_final_evaluation"] == float(np.mean(np.abs(at_end) > 1))
            a = amplification(plan.train, cal)
            amp = entry["amplification_vs_fan"][k - 1]
            assert amp["stage"] == k and amp["max"] == a.max and amp["argmax"] == a.argmax
            assert amp["degenerate"] == list(a.degenerate)
            assert amp["per_dim"] == [None if not np.isfinite(v) else float(v) for v in a.ratio]
    fan = r["protocols"]["FAN"]
    assert all(a["max"] == 1.0 for a in fan["amplification_vs_fan"])  # q(C) against itself
    assert fan["stages"][1]["replay_episodes"] and fan["stages"][0]["replay"] == {}  # stage 2 replays task 1


def test_the_markdown_shows_the_numbers_of_the_json(report):
    out, r = report
    md = (out / "report.md").read_text()
    assert md.startswith("# Normalization protocols on this stream\n\nCalibration q(C): "
                         f"`{r['calibration']['fingerprint']}` from `{CALIBRATION}`.\nStream: push_box -> press_button.\n")
    protocols = list(r["protocols"])
    header = "| task | " + " | ".join(protocols) + " |\n|---|" + "---:|" * len(protocols)
    for field, title in (("samples_outside_at_training", "## Share of action samples with a dimension outside [-1, 1] "
                                                         "when training each task"),
                         ("values_outside_at_final_evaluation", "## Share of action values outside [-1, 1] under the "
                                                                "final stage's evaluation statistics")):
        section = md.split(title + "\n\n")[1]
        assert section.startswith(header)
        for task in ("push_box", "press_button"):
            row = [f"{100 * r['protocols'][p]['coverage'][task][field]:.1f}%" for p in protocols]
            assert f"| {task} | " + " | ".join(row) + " |" in section.split("\n\n")[0]
    amplification_part = md.split("## Amplification of normalized variation relative to FAN (width of q(C) / width of "
                                  "the training statistics)\n\n")[1]
    assert "| protocol | stage 1 | stage 2 |\n|---|---:|---:|\n" in amplification_part
    for p in protocols:
        cells = []
        for a in r["protocols"][p]["amplification_vs_fan"]:
            cell = "n/a" if a["max"] is None or not np.isfinite(a["max"]) else f"{a['max']:.1f}x ({a['argmax']})"
            cells.append(cell + (f", {len(a['degenerate'])} degenerate" if a["degenerate"] else ""))
        assert f"| {p} | " + " | ".join(cells) + " |\n" in amplification_part
    assert md.endswith(" |\n") and md.count("\n\n## ") == 3 and md.count(" |\n\n## ") == 2  # a blank line ends each table


def test_a_frozen_stats_file_serves_as_the_calibration_and_a_task_twice_is_refused(tmp_path, embodiment, report):
    frozen = compute_bag_stats([CALIBRATION], embodiment, protocol="FAN")
    path = frozen.save(tmp_path / "qc.json")
    r = protocols_report(path, STREAM[:1], tmp_path / "out", embodiment)
    assert r["calibration"] == {"source": str(path), "fingerprint": frozen.fingerprint,
                                "file": f"stats/FAN__{frozen.fingerprint.split(':')[1][:12]}.json"}
    with pytest.raises(ProtocolError, match=r"^task names repeat in the stream: \['push_box', 'push_box'\]"):
        protocols_report(path, STREAM[:1] * 2, tmp_path / "twice", embodiment)


def test_the_calibrate_node_parameters():
    from fan_ros.calibration.parameters import calibrate_parameters
    from fan_ros.config import DEFAULT_EMBODIMENT

    table = {p.name: p for p in calibrate_parameters("2024-01-02T03-04-05")}
    assert list(table) == ["session", "bag_root", "stats_dir", "checklist", "embodiment", "driver"]
    assert table["session"].default == "2024-01-02T03-04-05"
    assert table["bag_root"].default == "bags/calibration" and table["stats_dir"].default == "config/stats"
    assert table["checklist"].default == str(ROOT / "config" / "calibration" / "checklist.yaml")
    assert table["embodiment"].default == DEFAULT_EMBODIMENT
    assert all(len(p.description) > 20 for p in table.values()) and "<bag_root>/<session>/" in table["session"].description
