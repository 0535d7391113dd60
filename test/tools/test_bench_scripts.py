"""Every benchmark script runs to its end in a tiny mode (so `make bench` cannot rot) and prints its figures."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT

#: script -> (tiny arguments, a figure its output must show); {tmp} is a fresh folder, {root} the repository.
TINY = {
    "fastdecode_vs_rosbags.py": (["--messages", "2000", "--shuffled", "200", "--repeats", "1", "--workdir", "{tmp}"],
                                 "faster than rosbags"),
    "demo_policy.py": (["--stats", "{root}/config/stats/sample_calibration.json", "--train-seeds", "0", "--eval-seeds",
                        "2000", "--demos", "2", "--steps", "5", "--out", "{tmp}/out", "--work", "{tmp}/work"],
                       "Mean over training seeds"),
    "expert_noise.py": (["--tasks", "press_button", "--scales", "0.01", "--seeds", "2", "--jobs", "1"], "press_button"),
    "pretrain_ablation.py": (["--base", "{root}/bench/results/study/results.json", "--scratch",
                              "{root}/bench/results/study-from-scratch/results.json", "-o", "{tmp}/ablation.md"],
                             "| SA-1 | FAN | 0 | AS | 87.2 | 80.5 | -6.6 |"),
    "policy_loop.py": (["--ticks", "30"], "loop without it"),
    "serve_latency.py": (["-n", "5"], "ms"),
    "serve_load.py": (["--seconds", "1", "--clients", "1", "--oversized", "1", "--just-over", "1", "--malformed", "1",
                       "--steps", "20"], "p99 round trip"),
    "sim_bridge.py": (["--runs", "1", "--no-node", "--quick"], "steps/s"),
    "single_task.py": (["--tasks", "press_button", "--stats", "own", "--demos", "2", "--steps", "5", "--rollouts", "1",
                        "--pretrain-steps", "5", "--pretrain-episodes", "1", "--cache", "{tmp}/cache", "--out",
                        "{tmp}/out"], "q(D_j)"),
    "stats_throughput.py": (["--messages", "2000", "--frames", "5000", "--repeats", "1", "--workdir", "{tmp}"], "stats compute"),
    "thread_policy.py": (["--steps", "3", "--ticks", "20", "--repeats", "1", "--threads", "1"], "| training | 1 | alone |"),
    "vision_policy.py": (["--demos", "2", "--steps", "5", "--rollouts", "1", "--out", "{tmp}/vision"], "vision"),
}


def test_every_bench_script_has_a_tiny_mode():
    assert sorted(p.name for p in (ROOT / "bench").glob("*.py")) == sorted(TINY)


@pytest.mark.parametrize("script", sorted(TINY))
def test_bench_script_runs_in_a_tiny_mode(script, tmp_path):
    args, expected = TINY[script]
    proc = subprocess.run([sys.executable, str(ROOT / "bench" / script), *(a.format(tmp=tmp_path, root=ROOT) for a in args)],
                          cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-3000:]
    assert expected in proc.stdout, proc.stdout[-2000:]
