"""Ctrl-C (and SIGTERM) stop `fan_ros train` within seconds: exit 130, one line, no traceback, and no
half-written checkpoint left behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from conftest import ROOT, run_fan_ros


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_train_stops_within_seconds_and_leaves_no_checkpoint(tmp_path, sig):
    code, _, err = run_fan_ros("sim", "demos", "--task", "press_button", "-n", "1", "-o", tmp_path, timeout=120)
    assert code == 0, err
    out = tmp_path / "policy"
    proc = subprocess.Popen([sys.executable, "-m", "fan_ros.cli.main", "train", str(tmp_path / "press_button.mcap"),
                             "--stats", str(ROOT / "config" / "stats" / "sample_calibration.json"), "-o", str(out),
                             "--steps", "1000000"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        time.sleep(8)  # loading and into the optimizer steps
        assert proc.poll() is None, proc.communicate()
        os.killpg(proc.pid, sig)
        sent = time.monotonic()
        _, stderr = proc.communicate(timeout=30)
        assert time.monotonic() - sent < 5
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert proc.returncode == 130 and "interrupted" in stderr and "Traceback" not in stderr, stderr
    assert not (out / "metadata.json").exists() and not (out / "model.safetensors").exists()
