"""The study's q(C) on any machine: its calibration recording is named by the routine's defining inputs (not by
the last bits of floats that differ between CPUs), the study keeps the q(C) it used in its own folder, a resume
reads it from there and never recomputes it, and a folder whose finished runs used another q(C) is refused.
Fast: no simulator, no training (the study end to end is test/cli/test_study_resume.py's)."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.calibration import routine as routine_module
from fan_ros.calibration.routine import RoutinePoses, calibration_routine
from fan_ros.core.stats_file import NormStats
from fan_ros.study.errors import StudyError
from fan_ros.study.demos import routine_key
from fan_ros.study.runner import CALIBRATION_BAG_COPY, CALIBRATION_COPY, StudyConfig, StudyProgress, study_calibration

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def _positions_hash(embodiment) -> str:
    return hashlib.sha256(b"".join(t.positions.tobytes() for t in calibration_routine(embodiment, 0))).hexdigest()


def test_the_routine_key_ignores_the_last_bits_and_follows_the_routines_inputs(embodiment, monkeypatch):
    key = routine_key(embodiment, 0)
    assert key == routine_key(embodiment, 0) and len(key) == 12
    assert routine_key(embodiment, 1) != key
    # another CPU's float paths: every interpolated sample off by one ulp (as AVX-512's powers are, measured on
    # the committed bags); the positions' hash, which named the recording before, changes; the key does not
    before = _positions_hash(embodiment)
    exact = routine_module.min_jerk
    monkeypatch.setattr(routine_module, "min_jerk", lambda q0, q1, steps: np.nextafter(exact(q0, q1, steps), np.inf))
    assert _positions_hash(embodiment) != before
    assert routine_key(embodiment, 0) == key
    monkeypatch.setattr(routine_module, "min_jerk", exact)
    # a number of the routine's YAML changes the recording's name
    poses = RoutinePoses.of(embodiment)
    moved = dataclasses.replace(poses, reach={**poses.reach, "low": (1.72, -0.94)})
    monkeypatch.setattr(RoutinePoses, "of", classmethod(lambda cls, emb: moved))
    assert routine_key(embodiment, 0) != key


def _other_q_c(tmp_path):
    """Statistics as another machine's recomputed q(C) would be: the same file with numbers a little off."""
    data = json.loads(SAMPLE.read_text())
    stats = NormStats.from_json(data, str(SAMPLE))
    nudged = dataclasses.replace(stats.action, q99=stats.action.q99 + 1e-6)
    return NormStats(nudged, stats.state, stats.protocol, stats.provenance, stats.eps).save(tmp_path / "other.json")


@pytest.fixture
def cached(tmp_path):
    """A q(C) as the study's cache holds it: the statistics and, beside them, the calibration bag."""
    cache = tmp_path / "cache"
    cache.mkdir()
    shutil.copyfile(SAMPLE, cache / "calibration-s0-abc.json")
    shutil.copyfile(ROOT / "bags" / "calibration" / "sample" / "trajectory_00.mcap", cache / "calibration-s0-abc.mcap")
    return cache / "calibration-s0-abc.json"


def test_a_study_keeps_its_q_c_and_a_resume_reads_it_from_its_folder(tmp_path, cached):
    config = StudyConfig(seeds=(0,))
    out = tmp_path / "study"
    progress = StudyProgress(out, config)
    assert progress.calibration is None
    lines = []
    kept = study_calibration(progress, str(cached), None, lines.append)
    assert kept == out / "runs" / CALIBRATION_COPY and kept.read_bytes() == cached.read_bytes()
    assert (out / "runs" / CALIBRATION_BAG_COPY).read_bytes() == cached.with_suffix(".mcap").read_bytes()
    assert "kept in" in lines[-1]
    # the resume, elsewhere: whatever the cache (or this CPU) would give now, the folder's q(C) is the study's
    cached.unlink()
    resumed = StudyProgress(out, config)
    assert resumed.calibration == kept
    assert study_calibration(resumed, "sim", resumed.calibration, lines.append) == kept
    assert "not recomputed" in lines[-1]
    # a configuration naming a q(C) file: the study's copy wins, and a file that changed since is refused
    named = StudyConfig(seeds=(0,), calibration=str(_other_q_c(tmp_path)))
    progress = StudyProgress(tmp_path / "named", named)
    first = study_calibration(progress, named.calibration, None, lines.append)
    assert NormStats.load(first).fingerprint == NormStats.load(named.calibration).fingerprint
    (tmp_path / "other.json").unlink()
    shutil.copyfile(SAMPLE, tmp_path / "other.json")  # edited in place since the study began
    with pytest.raises(StudyError, match="began with"):
        study_calibration(StudyProgress(tmp_path / "named", named), named.calibration, first, lines.append)


def test_a_folder_whose_finished_runs_used_another_q_c_is_refused(tmp_path, cached):
    """A folder of a study made before studies kept their q(C) (bench/results/study's): its finished FAN runs
    name the q(C) they trained under; a recomputed q(C) that differs is refused, one that agrees is kept."""
    config = StudyConfig(seeds=(0,))
    out = tmp_path / "study"
    progress = StudyProgress(out, config)
    used = NormStats.load(cached).fingerprint
    run = {"stream": "SA-1", "protocol": "FAN", "seed": 0, "stages": [{"stage": 1, "train_fingerprint": used}]}
    progress.save("stream", ("SA-1", ("FAN",), 0), [run])
    with pytest.raises(StudyError, match=f"trained under q\\(C\\) {used}"):
        study_calibration(progress, str(_other_q_c(tmp_path)), None, lambda line: None)
    assert progress.calibration is None
    assert study_calibration(progress, str(cached), None, lambda line: None).read_bytes() == cached.read_bytes()
    # FAN-exp runs alone cannot tell which q(C) they expanded: refused rather than guessed
    other = StudyProgress(tmp_path / "exp", config)
    other.save("stream", ("SA-2", ("FAN-exp",), 0), [{**run, "protocol": "FAN-exp"}])
    with pytest.raises(StudyError, match="does not hold"):
        study_calibration(other, str(cached), None, lambda line: None)
