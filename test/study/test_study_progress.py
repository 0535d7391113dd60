"""A saved study made before per-seed demonstrations (every seed on seed 0's; OUT/runs/study.json of format
@1) is refused by a resume with a message saying why, never silently extended with runs on other data; a
study of this code records its layout and its probe settings in its key."""

from __future__ import annotations

import json

import pytest

from fan_ros.core.jsonio import write_json_atomic
from fan_ros.study.errors import StudyError
from fan_ros.study.runner import PROGRESS_MARKER, StudyConfig, StudyProgress, saved_study_config, study_key


def _old_marker(out, config: StudyConfig):
    """study.json as the code before per-seed demonstrations wrote it."""
    key = study_key(config)
    for field in ("demos_per_seed", "heldout", "probe_every"):
        key["config"].pop(field)
    key["format"] = "fan_ros/study-progress@1"
    (out / "runs").mkdir(parents=True)
    write_json_atomic(out / "runs" / PROGRESS_MARKER, key)


def test_a_saved_study_of_shared_demonstrations_is_refused(tmp_path):
    config = StudyConfig(seeds=(0, 1))
    _old_marker(tmp_path, config)
    with pytest.raises(StudyError, match="before per-seed demonstrations.*seed 0's demonstrations.*--report"):
        saved_study_config(tmp_path)  # fan_ros study --resume
    with pytest.raises(StudyError, match="before per-seed demonstrations"):
        StudyProgress(tmp_path, config)  # the same command again
    assert sorted(p.name for p in (tmp_path / "runs").iterdir()) == [PROGRESS_MARKER]  # nothing added


def test_this_codes_study_key_holds_the_layout_and_the_probes_and_resumes(tmp_path):
    config = StudyConfig(seeds=(0, 1), heldout=2, probe_every=100)
    key = study_key(config)
    assert key["format"] == "fan_ros/study-progress@2"
    assert key["config"]["demos_per_seed"] is True and key["config"]["probe_every"] == 100
    StudyProgress(tmp_path, config)
    assert saved_study_config(tmp_path) == config  # the round trip --resume makes
    assert StudyProgress(tmp_path, config).key == json.loads((tmp_path / "runs" / PROGRESS_MARKER).read_text())
    with pytest.raises(StudyError, match="another study.*probe_every"):
        StudyProgress(tmp_path, StudyConfig(seeds=(0, 1), heldout=2, probe_every=50))
