"""`fan_ros stats` end to end on the sample bags, through real subprocesses of the CLI."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from fan_ros.core.stats_file import NormStats

TASKS = ("press_button", "stack_bowls", "push_box")
PROTOCOLS = ("ANS-I", "ANS-II", "ANS-III", "ANS-IV", "FAN", "FAN-exp")


@pytest.fixture(scope="module")
def cal_json(sample_bags, tmp_path_factory, fan_ros_cli) -> Path:
    out = tmp_path_factory.mktemp("cal") / "cal.json"
    rc, stdout, err = fan_ros_cli("stats", "compute", sample_bags / "calibration" / "sample", "-o", out)
    assert rc == 0, err
    assert f"wrote {out}" in stdout
    return out


def test_compute_on_calibration_bags_is_fan_with_provenance(cal_json, sample_bags, embodiment):
    stats = NormStats.load(cal_json)
    assert stats.protocol == "FAN"
    prov = stats.provenance
    assert prov["source"] == "calibration bags"
    files = sorted((sample_bags / "calibration" / "sample").glob("*.mcap"))
    assert len(files) == 8
    by_path = {Path(b["path"]).name: b for b in prov["bags"]}
    assert set(by_path) == {f.name for f in files}
    for f in files:
        assert by_path[f.name]["sha256"] == "sha256:" + hashlib.sha256(f.read_bytes()).hexdigest()
        assert by_path[f.name]["kind"] == "calibration"
    assert stats.action.names == embodiment.names and stats.state.names == embodiment.names
    assert stats.action.count == prov["action_samples"] > 0
    assert sum(b["action_samples"] for b in prov["bags"]) == stats.action.count


def test_fan_on_task_bag_is_refused_unless_forced(sample_bags, tmp_path, fan_ros_cli):
    bag = sample_bags / "tasks" / "push_box.mcap"
    out = tmp_path / "task_fan.json"
    rc, _, err = fan_ros_cli("stats", "compute", bag, "--protocol", "FAN", "-o", out)
    assert rc == 2
    assert "calibration" in err and "--force" in err and str(bag) in err
    assert not out.exists()
    rc, _, err = fan_ros_cli("stats", "compute", bag, "--protocol", "FAN", "--force", "-o", out)
    assert rc == 0, err
    stats = NormStats.load(out)
    assert stats.protocol == "FAN"
    assert stats.provenance["source"] == "non-calibration bags: demonstrations"
    # without a label a task bag is q(D), not FAN
    rc, _, err = fan_ros_cli("stats", "compute", bag, "-o", tmp_path / "d.json")
    assert rc == 0, err
    assert NormStats.load(tmp_path / "d.json").protocol == "dataset"


def test_compute_never_overwrites(sample_bags, tmp_path, fan_ros_cli):
    out = tmp_path / "existing.json"
    out.write_text('{"precious": true}\n')
    rc, _, err = fan_ros_cli("stats", "compute", sample_bags / "tasks" / "push_box.mcap", "-o", out)
    assert rc == 2
    assert str(out) in err and "exists" in err
    assert out.read_text() == '{"precious": true}\n'


def test_show_prints_every_dimension(cal_json, fan_ros_cli, embodiment):
    rc, out, err = fan_ros_cli("stats", "show", cal_json)
    assert rc == 0, err
    assert NormStats.load(cal_json).fingerprint in out
    for name in embodiment.names:
        assert out.count(f"  {name} ") == 2, name  # once in the action table, once in the state table


def test_verify_accepts_intact_and_refuses_edited(cal_json, tmp_path, fan_ros_cli):
    fingerprint = NormStats.load(cal_json).fingerprint
    rc, out, err = fan_ros_cli("stats", "verify", cal_json)
    assert rc == 0, err
    assert "OK" in out and fingerprint in out
    rc, _, err = fan_ros_cli("stats", "verify", cal_json, "--fingerprint", "sha256:" + "0" * 64)
    assert rc == 2 and fingerprint in err

    data = json.loads(cal_json.read_text())
    data["action"]["q99"][9] = data["action"]["q99"][9] + 1e-3
    edited = tmp_path / "edited.json"
    edited.write_text(json.dumps(data, indent=2))
    json.loads(edited.read_text())  # still valid JSON
    rc, _, err = fan_ros_cli("stats", "verify", edited)
    assert rc == 2
    assert str(edited) in err and "fingerprint" in err and "edited" in err


def test_export_openpi_shape_and_round_trip(cal_json, tmp_path, fan_ros_cli):
    original = NormStats.load(cal_json)
    out = tmp_path / "openpi"
    rc, _, err = fan_ros_cli("stats", "export", cal_json, "--format", "openpi", "-o", out)
    assert rc == 0, err
    data = json.loads((out / "norm_stats.json").read_text())
    assert set(data) == {"norm_stats"}
    assert set(data["norm_stats"]) == {"state", "actions"}
    for peer, key in (("state", original.state), ("actions", original.action)):
        entry = data["norm_stats"][peer]
        assert set(entry) == {"mean", "std", "q01", "q99"}
        for field in ("mean", "std", "q01", "q99"):
            assert len(entry[field]) == 14 and all(isinstance(v, float) for v in entry[field])
            assert entry[field] == [float(v) for v in getattr(key, field)]
    assert NormStats.load(out / "fan_ros_norm_stats.json").fingerprint == original.fingerprint

    back = tmp_path / "from_openpi.json"
    rc, _, err = fan_ros_cli("stats", "import", out / "norm_stats.json", "-o", back)
    assert rc == 0, err
    imported = NormStats.load(back)
    assert imported.fingerprint == original.fingerprint
    for key in ("action", "state"):
        for field in ("q01", "q99", "mean", "std"):
            np.testing.assert_array_equal(getattr(imported.key(key), field), getattr(original.key(key), field))
    assert imported.provenance["imported_from"] == "openpi"


def test_export_checks_first_and_never_replaces_another_export(cal_json, tmp_path, fan_ros_cli):
    """Exporting other statistics into an existing export folder used to replace norm_stats.json and only then
    say the folder held other statistics: now nothing is written and the error names the file."""
    out = tmp_path / "openpi"
    rc, _, err = fan_ros_cli("stats", "export", cal_json, "--format", "openpi", "-o", out)
    assert rc == 0, err
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    original = NormStats.load(cal_json)
    other = NormStats(original.action.expanded(2.0), original.state, "FAN-exp", {"derived_from": original.fingerprint})
    other_file = other.save(tmp_path / "other.json")
    rc, _, err = fan_ros_cli("stats", "export", other_file, "--format", "openpi", "-o", out)
    assert rc == 2 and "holds other statistics" in err and "Traceback" not in err
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # untouched
    rc, _, err = fan_ros_cli("stats", "export", cal_json, "--format", "openpi", "-o", out)
    assert rc == 0, err  # the same export again: the same bytes, nothing refused
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    (tmp_path / "a_file").write_text("x")
    rc, _, err = fan_ros_cli("stats", "export", cal_json, "--format", "openpi", "-o", tmp_path / "a_file")
    assert rc == 2 and "is not a folder" in err and "Traceback" not in err


def test_export_lerobot_shape_and_round_trip(cal_json, tmp_path, fan_ros_cli):
    original = NormStats.load(cal_json)
    out = tmp_path / "lerobot"
    rc, _, err = fan_ros_cli("stats", "export", cal_json, "--format", "lerobot", "-o", out)
    assert rc == 0, err
    data = json.loads((out / "stats.json").read_text())
    assert set(data) == {"observation.state", "action"}
    for peer, key in (("observation.state", original.state), ("action", original.action)):
        entry = data[peer]
        assert set(entry) == {"min", "max", "mean", "std", "count", "q01", "q99", "fan_ros_q99"}
        for field in ("min", "max", "mean", "std", "q01"):
            assert len(entry[field]) == 14
            assert entry[field] == [float(v) for v in getattr(key, field)]
        assert entry["fan_ros_q99"] == [float(v) for v in key.q99]
        # the q99 LeRobot reads: its q99 - q01 is FAN's width + eps (test/core/test_interop_lerobot.py)
        np.testing.assert_allclose(np.subtract(entry["q99"], entry["q01"]), key.width + original.eps, rtol=0, atol=1e-15)
        assert entry["count"] == [key.count]

    back = tmp_path / "from_lerobot.json"
    rc, _, err = fan_ros_cli("stats", "import", out, "--format", "lerobot", "-o", back)
    assert rc == 0, err
    imported = NormStats.load(back)
    assert imported.fingerprint == original.fingerprint
    for key in ("action", "state"):
        for field in ("q01", "q99", "mean", "std", "min", "max"):
            np.testing.assert_array_equal(getattr(imported.key(key), field), getattr(original.key(key), field))
        assert imported.key(key).count == original.key(key).count


@pytest.fixture(scope="module")
def protocols_out(sample_bags, tmp_path_factory, fan_ros_cli) -> Path:
    out = tmp_path_factory.mktemp("protocols") / "report"
    rc, stdout, err = fan_ros_cli(
        "stats", "protocols", "--calibration", sample_bags / "calibration" / "sample",
        "--stream", *(sample_bags / "tasks" / f"{t}.mcap" for t in TASKS), "-o", out,
    )
    assert rc == 0, err
    assert "Normalization protocols" in stdout
    return out


def _fp(out: Path, ref: str) -> str:
    return NormStats.load(out / ref).fingerprint


def test_protocols_writes_report_files(protocols_out):
    assert (protocols_out / "intervals.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    md = (protocols_out / "report.md").read_text()
    for p in PROTOCOLS:
        assert f"| {p} |" in md
    report = json.loads((protocols_out / "report.json").read_text())
    assert set(report["protocols"]) == set(PROTOCOLS)
    assert [t["name"] for t in report["tasks"]] == list(TASKS)
    for p in PROTOCOLS:
        stages = report["protocols"][p]["stages"]
        assert [s["stage"] for s in stages] == [1, 2, 3]
        assert [s["task"] for s in stages] == list(TASKS)
        for k, s in enumerate(stages, start=1):
            assert list(s["evaluation"]) == list(TASKS[:k])
            assert list(s["replay"]) == list(TASKS[: k - 1])


def test_protocols_fan_uses_calibration_everywhere(protocols_out, cal_json):
    report = json.loads((protocols_out / "report.json").read_text())
    cal = report["calibration"]["fingerprint"]
    assert cal == NormStats.load(cal_json).fingerprint  # same bags, same coordinate system as `stats compute`
    for s in report["protocols"]["FAN"]["stages"]:
        assert _fp(protocols_out, s["train"]) == cal
        assert {_fp(protocols_out, r) for r in s["replay"].values()} <= {cal}
        assert {_fp(protocols_out, r) for r in s["evaluation"].values()} == {cal}
    amp = report["protocols"]["FAN"]["amplification_vs_fan"]
    assert [a["max"] for a in amp] == [1.0, 1.0, 1.0]


def test_protocols_ans_ii_and_ans_iii(protocols_out):
    report = json.loads((protocols_out / "report.json").read_text())
    cal = report["calibration"]["fingerprint"]

    ans2 = report["protocols"]["ANS-II"]["stages"]
    first = _fp(protocols_out, ans2[0]["train"])
    assert first != cal
    for s in ans2:
        assert _fp(protocols_out, s["train"]) == first
        assert {_fp(protocols_out, r) for r in (*s["replay"].values(), *s["evaluation"].values())} == {first}
    assert max(a["max"] for a in report["protocols"]["ANS-II"]["amplification_vs_fan"]) > 2

    ans3 = report["protocols"]["ANS-III"]["stages"]
    trains = [_fp(protocols_out, s["train"]) for s in ans3]
    assert trains[0] == first  # stage 1 trains on q(D_1), the same as ANS-II's
    assert len(set(trains)) == 3  # per-task training statistics
    for k, s in enumerate(ans3):
        assert {_fp(protocols_out, r) for r in s["evaluation"].values()} == {first}
        assert [_fp(protocols_out, s["replay"][t]) for t in TASKS[:k]] == trains[:k]  # replay with q(D_j)
