"""Every benchmark script runs to its end in a tiny mode (so `make bench` cannot rot) and prints its figures;
the groups `make bench` runs are what the README says."""

from __future__ import annotations

import sys

import pytest

from conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))
import run_bench as bench  # noqa: E402  (tools/run_bench.py: the table of tiny arguments and the groups)


def test_every_bench_script_has_a_tiny_mode_and_a_group():
    assert bench.scripts() == sorted(bench.TINY)
    grouped = set(bench.group(training=False)) | set(bench.group(training=True)) | set(bench.INPUTS)
    assert grouped == set(bench.TINY) and not set(bench.group(False)) & set(bench.group(True))
    assert "pretrain_ablation.py" not in bench.group(False) + bench.group(True)  # it needs other runs' results


@pytest.mark.parametrize("script", bench.group(training=False))
def test_each_benchmark_make_bench_runs_has_its_committed_result_with_that_command(script):
    text = bench.results_file(script).read_text()
    assert f"bench/{script}" in text, f"{bench.results_file(script)} does not name bench/{script}"
    arguments = bench.COMMITTED.get(script, [])
    assert " ".join(arguments) in text, f"{bench.results_file(script)} was not made with {arguments}"


@pytest.mark.parametrize("script", sorted(bench.TINY))
def test_bench_script_runs_in_a_tiny_mode(script, tmp_path):
    proc = bench.run_tiny(script, tmp_path)  # (raises, with the output, unless it ends with 0 and shows its figure)
    assert bench.TINY[script][1] in proc.stdout


def test_a_tiny_run_that_does_not_print_its_figure_fails(tmp_path, monkeypatch):
    monkeypatch.setitem(bench.TINY, "policy_loop.py", (["--ticks", "3"], "a figure no benchmark prints"))
    with pytest.raises(bench.BenchError, match=r"bench/policy_loop.py \(tiny\) did not print 'a figure no benchmark prints'"):
        bench.run_tiny("policy_loop.py", tmp_path)
    monkeypatch.setitem(bench.TINY, "policy_loop.py", (["--no-such-option"], "ms"))
    with pytest.raises(bench.BenchError, match=r"bench/policy_loop.py \(tiny\) ended with 2"):
        bench.run_tiny("policy_loop.py", tmp_path)
