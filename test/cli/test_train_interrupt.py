"""Ctrl-C (and SIGTERM) stop `fan_ros train` within seconds: exit 130, one line, no traceback, and no
half-written checkpoint left behind."""

from __future__ import annotations

import signal

import pytest

from conftest import ROOT, interrupt_fan_ros, run_fan_ros


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_train_stops_within_seconds_and_leaves_no_checkpoint(tmp_path, sig):
    code, _, err = run_fan_ros("sim", "demos", "--task", "press_button", "-n", "1", "-o", tmp_path, timeout=120)
    assert code == 0, err
    out = tmp_path / "policy"
    args = ["train", tmp_path / "press_button.mcap", "--stats", ROOT / "config" / "stats" / "sample_calibration.json",
            "-o", out, "--steps", "1000000"]
    # signalled once it reports its first optimizer step (its progress line)
    code, stderr, seconds = interrupt_fan_ros(args, sig, said="training press_button: 1/")
    assert seconds < 5
    assert code == 130 and "interrupted" in stderr and "Traceback" not in stderr, stderr
    assert not (out / "metadata.json").exists() and not (out / "model.safetensors").exists()
