"""Shared fixtures: the embodiment, the sample bags (made once per session) and the `fan_ros` CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def embodiment():
    from fan_ros.config import load_embodiment

    return load_embodiment()


@pytest.fixture(scope="session")
def sample_bags(tmp_path_factory) -> Path:
    """A fresh copy of the sample bags (tools/make_sample_bags.py), never the repo's bags/."""
    out = tmp_path_factory.mktemp("sample_bags")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "make_sample_bags.py"), "-o", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return out


def run_fan_ros(*args: object, timeout: float = 120, cwd: Path | None = None) -> tuple[int, str, str]:
    """Run `fan_ros ARGS...` as a subprocess; (returncode, stdout, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "fan_ros.cli.main", *map(str, args)],
        cwd=cwd or ROOT, capture_output=True, text=True, timeout=timeout,
    )
    return proc.returncode, proc.stdout, proc.stderr


@pytest.fixture(scope="session")
def fan_ros_cli():
    """`fan_ros_cli("stats", "show", path)` -> (returncode, stdout, stderr)."""
    return run_fan_ros
