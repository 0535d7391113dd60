"""A tiny study end to end (real simulator, real bags, real training; `fan_ros study`): every seed trains on its
own demonstrations, the stages are probed on held-out episodes that are in no training set, at the steps asked
for, for every task seen so far, with finite losses; the results do not depend on --jobs; and the report draws
retention.png from the probes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import run_fan_ros

pytestmark = [pytest.mark.slow, pytest.mark.timeout(900)]  # two tiny studies, about three minutes on a busy core

STEPS, EVERY = 40, 10
TINY = ["--streams", "A=press_button,push_box", "--protocols", "FAN", "ANS-I", "--seeds", "0,1", "--demos", "4",
        "--heldout", "2", "--probe-every", str(EVERY), "--rollouts", "1", "--rollouts-other", "1", "--steps",
        str(STEPS), "--hidden", "32", "--layers", "1", "--pretrain-episodes", "2", "--pretrain-steps", "40"]


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("probed_study")
    out = {}
    for jobs in ("1", "2"):
        code, stdout, stderr = run_fan_ros("study", *TINY, "--jobs", jobs, "--out", root / f"jobs{jobs}", "--cache",
                                           root / "cache", timeout=900)
        assert code == 0, stdout[-3000:] + stderr[-3000:]
        out[jobs] = json.loads((root / f"jobs{jobs}" / "results.json").read_text())
    return root, out


def test_every_seed_trains_on_its_own_demonstrations(tiny):
    _, results = tiny
    r = results["1"]
    assert r["config"]["demos_per_seed"] is True
    assert r["demonstrations"]["seeds"] == {"0": {"demonstrations": [0, 3], "heldout": [9000, 9001]},
                                            "1": {"demonstrations": [10000, 10003], "heldout": [19000, 19001]}}
    single = {(e["task"], e["seed"]): e for e in r["single_task"]}
    for task in ("press_button", "push_box"):
        assert single[(task, 0)]["demo_seeds"] == [0, 3] and single[(task, 1)]["demo_seeds"] == [10000, 10003]
        # the reference of seed 1 normalizes with q(D_j) of seed 1's own demonstrations
        assert single[(task, 0)]["fingerprint"] != single[(task, 1)]["fingerprint"]
    for run in r["runs"]:
        first = 10_000 * run["seed"]
        assert run["demo_seeds"] == [first, first + 3] and run["heldout_seeds"] == [first + 9000, first + 9001]
        # (ANS-I's stage 1 is seed's own reference: its q(D_1))
        if run["protocol"] == "ANS-I":
            assert run["stages"][0]["train_fingerprint"] == single[(run["tasks"][0], run["seed"])]["fingerprint"]


def test_the_stages_are_probed_for_every_task_seen_at_the_asked_steps(tiny):
    _, results = tiny
    r = results["1"]
    single = {(e["task"], e["seed"]): e for e in r["single_task"]}
    steps = list(range(0, STEPS + 1, EVERY))
    for run in r["runs"]:
        tasks = run["tasks"]
        expected = [(1, s, s, tasks[0]) for s in steps] + \
                   [(2, s, STEPS + s, t) for s in steps for t in tasks]
        assert [(p["stage"], p["step"], p["total_step"], p["task"]) for p in run["probes"]] == expected
        losses = [p["heldout_loss"] for p in run["probes"]]
        assert all(math.isfinite(v) and v > 0 for v in losses)
        by = {(p["stage"], p["step"], p["task"]): p["heldout_loss"] for p in run["probes"]}
        # the first task trained: its held-out loss falls during its stage
        assert by[(1, STEPS, tasks[0])] < by[(1, 0, tasks[0])]
        # stage 2 starts from stage 1's weights under the same statistics of task 1 (both protocols here), and
        # every probe of a task draws the same noise: the boundary's two probes agree exactly
        assert by[(2, 0, tasks[0])] == by[(1, STEPS, tasks[0])]
        if run["protocol"] == "ANS-I":  # stage 1 adopted from the reference: its probes are the reference's
            reference = single[(tasks[0], run["seed"])]["probes"]
            assert [(p["step"], p["heldout_loss"]) for p in reference] == [(s, by[(1, s, tasks[0])]) for s in steps]
        else:
            assert not run["stages"][0]["shared_with_reference"] and run["stages"][0]["probe_seconds"] > 0
    # two seeds, two sets of data: their curves differ
    fan = {r_["seed"]: r_["probes"] for r_ in r["runs"] if r_["protocol"] == "FAN"}
    assert [p["heldout_loss"] for p in fan[0]] != [p["heldout_loss"] for p in fan[1]]


def test_the_held_out_episodes_are_in_no_training_set(tiny):
    from fan_ros.bagio.reader import bag_files, bag_info
    from fan_ros.config import load_embodiment
    from fan_ros.demos.load import load_demos
    from fan_ros.study.demos import demo_bag_path

    root, _ = tiny
    embodiment = load_embodiment()
    for seed in (0, 1):
        for task in ("press_button", "push_box"):
            train = demo_bag_path(root / "cache", task, 4, 10_000 * seed)
            held = demo_bag_path(root / "cache", task, 2, 10_000 * seed + 9000)
            seeds = {bag: bag_info(bag_files([bag])[0]).metadata["fan_ros"]["episode_seeds"] for bag in (train, held)}
            assert seeds[held] == [10_000 * seed + 9000, 10_000 * seed + 9001]
            assert seeds[train] == list(range(10_000 * seed, 10_000 * seed + 4))
            trained = np.concatenate([e.states for e in load_demos(train, embodiment)])
            for episode in load_demos(held, embodiment):
                # no held-out state is a training state (another initial state: another trajectory)
                assert not (np.abs(episode.states[:, None, :] - trained[None, :, :]).max(axis=2) < 1e-9).any()


def test_the_results_do_not_depend_on_jobs(tiny):
    _, results = tiny

    def outcome(r):
        return ({(x["stream"], x["protocol"], x["seed"]): (x["scores"], x.get("probes"),
                                                           [s["final_loss"] for s in x["stages"]]) for x in r["runs"]},
                {(e["task"], e["seed"]): (e["score"], e.get("probes")) for e in r["single_task"]})

    assert outcome(results["1"]) == outcome(results["2"])


def test_the_report_draws_retention_from_the_probes(tiny, tmp_path):
    root, results = tiny
    md = (root / "jobs1" / "results.md").read_text()
    assert "Demonstrations: per seed" in md and "## Held-out loss (probes)" in md
    assert "| FAN |" in md.split("## Held-out loss (probes)")[1] and "| ANS-I |" in md.split("## Held-out loss (probes)")[1]
    assert (root / "jobs1" / "retention.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    code, stdout, stderr = run_fan_ros("study", "--report", root / "jobs1" / "results.json", "--out", tmp_path)
    assert code == 0, stderr
    assert "retention.png" in stdout and (tmp_path / "retention.png").stat().st_size > 10_000
