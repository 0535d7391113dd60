"""A study survives interruptions: every finished run is saved at once, a killed study resumed with the same
command (or --resume) gives exactly the results of an uninterrupted one, and a folder of another study is
refused."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from conftest import ROOT, interrupt_fan_ros, run_fan_ros

pytestmark = pytest.mark.slow  # (make test-fast skips it; make test and CI run it)

TINY = ["--streams", "A=press_button,push_box", "--protocols", "FAN", "ANS-I", "--seeds", "0", "--demos", "4",
        "--rollouts", "2", "--rollouts-other", "1", "--steps", "40", "--hidden", "32", "--layers", "1", "--jobs", "1",
        "--pretrain-episodes", "2", "--pretrain-steps", "40"]


def _study(out: Path, cache: Path, *extra: str) -> list[str]:
    return ["study", *TINY, "--out", str(out), "--cache", str(cache), *extra]


def _outcome(results: dict) -> dict:
    """What a study computed, without its timings."""
    runs = {(r["stream"], r["protocol"], r["seed"]): (r["scores"], r["single_task"], r["AS"], r["BWT"], r["FWT"],
                                                    [(s["train_fingerprint"], s["final_loss"]) for s in r["stages"]])
            for r in results["runs"]}
    single = {(e["task"], e["seed"]): (e["score"], e["rollouts"]) for e in results["single_task"]}
    return {"runs": runs, "single": single, "calibration": results["calibration_fingerprint"]}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    root = tmp_path_factory.mktemp("study_resume")
    cache = root / "cache"
    code, stdout, stderr = run_fan_ros(*_study(root / "whole", cache), timeout=600)
    assert code == 0, stdout[-2000:] + stderr[-2000:]
    return root, cache, json.loads((root / "whole" / "results.json").read_text())


def test_a_killed_study_resumes_to_the_results_of_an_uninterrupted_one(uninterrupted):
    root, cache, whole = uninterrupted
    out = root / "killed"
    runs = out / "runs"
    proc = subprocess.Popen([sys.executable, "-m", "fan_ros.cli.main", *_study(out, cache)], cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    try:
        deadline = time.monotonic() + 300
        while time.monotonic() < deadline and proc.poll() is None:
            if [p for p in runs.glob("*.json") if p.name != "study.json"]:
                break
            time.sleep(0.1)
        assert proc.poll() is None, "the study ended before it could be killed mid-way"
        os.killpg(proc.pid, signal.SIGKILL)  # no chance to clean up, as a power cut
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    saved = sorted(p.name for p in runs.glob("*.json") if p.name != "study.json")
    assert saved and len(saved) < 4, saved  # some runs finished, not all
    assert not (out / "results.json").exists()
    code, stdout, stderr = run_fan_ros("study", "--resume", out, "--cache", cache, timeout=600)
    assert code == 0, stdout[-2000:] + stderr[-2000:]
    assert f"{len(saved)} single-task and" in stdout or "stream runs already done" in stdout
    resumed = json.loads((out / "results.json").read_text())
    assert _outcome(resumed) == _outcome(whole)
    # the same command once more runs nothing and gives the same results again
    code, stdout, _ = run_fan_ros(*_study(out, cache), timeout=600)
    assert code == 0 and "[1/" not in stdout
    assert _outcome(json.loads((out / "results.json").read_text())) == _outcome(whole)


def test_a_folder_holding_another_study_is_refused(uninterrupted):
    root, cache, _ = uninterrupted
    args = _study(root / "whole", cache)
    args[args.index("--steps") + 1] = "41"
    code, _, stderr = run_fan_ros(*args, timeout=120)
    assert code == 2 and "holds runs of another study" in stderr and "train" in stderr, stderr


def test_ctrl_c_stops_a_study_within_seconds_keeping_what_finished(uninterrupted):
    root, cache, _ = uninterrupted
    out = root / "interrupted"
    # into the training jobs: signalled once the base is ready and the jobs start (the log says so)
    code, stderr, seconds = interrupt_fan_ros(_study(out, cache, "--steps", "4000"), signal.SIGINT,
                                              ready=(out / "runs" / "study.json").exists, said="pretrained base, seed")
    assert seconds < 5
    assert code == 130, stderr
    assert "--resume" in stderr and "Traceback" not in stderr, stderr


def test_a_resume_elsewhere_uses_the_q_c_the_study_kept_and_never_recomputes_it(uninterrupted, tmp_path):
    """The study keeps its q(C) in OUT/runs/calibration/; resumed from another cache (another machine, where the scripted
    calibration recomputed gives other last bits: here, other statistics planted where the cache keeps q(C)), it
    reads the kept one and gives the same results. A folder without the kept q(C) (made before studies kept it)
    whose finished FAN runs used another q(C) is refused, never silently resumed under the new one."""
    import shutil

    from fan_ros.core.stats_file import NormStats

    root, cache, whole = uninterrupted
    kept = root / "whole" / "runs" / "calibration" / "stats.json"
    assert NormStats.load(kept).fingerprint == whole["calibration_fingerprint"]
    assert (root / "whole" / "runs" / "calibration" / "calibration.mcap").is_file()
    elsewhere = tmp_path / "cache"
    shutil.copytree(cache, elsewhere)
    [recorded] = elsewhere.glob("demos-*/calibration-s0-*.json")
    recorded.unlink()
    shutil.copyfile(ROOT / "config" / "stats" / "sample_calibration.json", recorded)  # "this machine's" q(C)
    assert NormStats.load(recorded).fingerprint != whole["calibration_fingerprint"]
    out = tmp_path / "moved"
    shutil.copytree(root / "whole", out)
    code, stdout, stderr = run_fan_ros("study", "--resume", out, "--cache", elsewhere, timeout=600)
    assert code == 0, stdout[-2000:] + stderr[-2000:]
    assert "[1/" not in stdout and "not recomputed" in stdout
    assert _outcome(json.loads((out / "results.json").read_text())) == _outcome(whole)
    # the same folder as a study made before q(C) was kept: the finished FAN run names its q(C)
    (out / "runs" / "calibration" / "stats.json").unlink()
    code, _, stderr = run_fan_ros("study", "--resume", out, "--cache", elsewhere, timeout=600)
    assert code == 2 and "trained under q(C) " + whole["calibration_fingerprint"] in stderr, stderr
    assert not (out / "runs" / "calibration" / "stats.json").exists()
