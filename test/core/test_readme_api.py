"""The README's "The statistics from Python" block, run on the sample file: every line does what the README says."""

from __future__ import annotations

import re

import numpy as np
import pytest

from conftest import ROOT
from fan_ros.core.errors import FingerprintMismatchError


def readme_block() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## The statistics from Python", 1)[1]
    return re.search(r"```text\n(.*?)```", section, re.S).group(1)


def test_the_readme_api_block_runs_and_round_trips():
    block = readme_block()
    from fan_ros.core import NormStats

    expected = NormStats.load(ROOT / "config" / "stats" / "sample_calibration.json").fingerprint
    rng = np.random.default_rng(0)
    scope = {"expected": expected, "physical_actions": rng.normal(0, 0.02, (5, 14))}
    exec(compile(block, "README.md", "exec"), scope)  # noqa: S102 - the README's own lines
    np.testing.assert_allclose(scope["x"], scope["physical_actions"], atol=1e-12)
    assert scope["y"].shape == (5, 14) and scope["stats"].action.names[0] == "left_joint1"
    with pytest.raises(FingerprintMismatchError, match="refusing to mix coordinate systems"):
        exec(compile(block, "README.md", "exec"), {**scope, "expected": "sha256:" + "0" * 64})  # noqa: S102
