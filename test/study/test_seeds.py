"""The study never scores a policy on a demonstration's initial state and never lets two seeds share data:
every study seed records its own demonstrations and held-out episodes, disjoint from each other's and from the
evaluation seeds, for the defaults and --quick, and a configuration where any of them would meet is refused
before it runs."""

from __future__ import annotations

from dataclasses import replace

import pytest

from fan_ros.study.errors import StudyError
from fan_ros.study.runner import (DEMO_SEED_STRIDE, EVAL_SEED_BASE, HELDOUT_SEED_OFFSET, StudyConfig, _check,
                                  demonstration_seeds, evaluation_seeds, heldout_seeds, rollouts_for)


def _layout(config: StudyConfig) -> dict[str, set[int]]:
    out = {f"demos {s}": set(demonstration_seeds(config.demos, s)) for s in config.seeds}
    out.update({f"heldout {s}": set(heldout_seeds(config.heldout, s)) for s in config.seeds})
    out["evaluation"] = set(evaluation_seeds(max(config.rollouts, config.rollouts_other)))
    return out


@pytest.mark.parametrize("config", [StudyConfig(), StudyConfig(seeds=tuple(range(10)), demos=HELDOUT_SEED_OFFSET,
                                                               heldout=DEMO_SEED_STRIDE - HELDOUT_SEED_OFFSET),
                                    replace(StudyConfig(), seeds=(0,), demos=8, heldout=2, rollouts=3)],
                         ids=["defaults", "the largest layout", "quick"])
def test_every_seed_has_its_own_demonstrations_and_held_out_episodes(config):
    _check(config)
    layout = _layout(config)
    assert all(len(states) for states in layout.values())
    names = sorted(layout)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            assert not layout[a] & layout[b], (a, b)
    assert max(max(v) for k, v in layout.items() if k != "evaluation") < EVAL_SEED_BASE


def test_the_seed_layout():
    # seed 0's demonstrations are the ones every seed shared before per-seed demonstrations
    assert list(demonstration_seeds(100)) == list(range(100)) == list(demonstration_seeds(100, 0))
    assert list(demonstration_seeds(3, 2)) == [20_000, 20_001, 20_002]
    assert list(heldout_seeds(3, 2)) == [29_000, 29_001, 29_002]
    assert evaluation_seeds(20)[0] == EVAL_SEED_BASE and evaluation_seeds(20)[-1] == EVAL_SEED_BASE + 19
    assert len(evaluation_seeds(20)) == 20


@pytest.mark.parametrize("change, message", [
    ({"demos": EVAL_SEED_BASE + 1, "seeds": (0,), "probe_every": 0},
     r"1 evaluation seeds are study seed 0's demonstration seeds \(from 100000\)"),
    ({"seeds": (0, 10)}, r"evaluation seeds are study seed 10's demonstration seeds"),
    ({"demos": HELDOUT_SEED_OFFSET + 1}, r"study seed 0's held-out episode would start from the same initial states "
                                         r"as study seed 0's demonstration \(1 seeds from 9000\)"),
    ({"demos": DEMO_SEED_STRIDE + 1, "probe_every": 0},
     r"study seed 1's demonstration would start from the same initial states as study seed 0's"),
    ({"heldout": DEMO_SEED_STRIDE - HELDOUT_SEED_OFFSET + 1},
     r"study seed 1's demonstration would start from the same initial states as study seed 0's held-out episode"),
    ({"seeds": (0, 0)}, "distinct"),
    ({"seeds": (-1,)}, ">= 0"),
    ({"heldout": 0}, "needs held-out episodes"),
    ({"probe_every": -1}, ">= 0"),
    ({"demos_per_seed": False}, "before issue 25"),
])
def test_a_configuration_whose_seeds_meet_is_refused(change, message):
    with pytest.raises(StudyError, match=message):
        _check(replace(StudyConfig(), **change))


def test_without_probes_no_held_out_episodes_are_needed_or_claimed():
    # no probes: nothing held out, so the demonstrations may use the whole block of their seed
    _check(replace(StudyConfig(), heldout=0, probe_every=0))
    _check(replace(StudyConfig(), demos=HELDOUT_SEED_OFFSET + 1, probe_every=0))


def test_a_pilot_is_scored_on_seeds_of_its_own_never_the_studys():
    from fan_ros.study.report import markdown
    from fan_ros.study.runner import PILOT_SEED_BASE, demonstration_layout

    pilot = replace(StudyConfig(), pilot=True)
    _check(pilot)
    study, piloted = set(evaluation_seeds(20)), set(evaluation_seeds(20, pilot=True))
    assert min(piloted) == PILOT_SEED_BASE and len(piloted) == 20 and not study & piloted
    layout = demonstration_layout(pilot)
    assert layout["pilot"] is True and layout["evaluation"] == [PILOT_SEED_BASE, PILOT_SEED_BASE + 19]
    assert "pilot" not in demonstration_layout(StudyConfig())
    assert StudyConfig.from_json(pilot.to_json()).pilot is True
    # a pilot's demonstrations still stay clear of both evaluation ranges
    with pytest.raises(StudyError, match="evaluation seeds are study seed 0's demonstration seeds"):
        _check(replace(pilot, demos=EVAL_SEED_BASE + 1, seeds=(0,), probe_every=0))
    # and its report says what it is at the top
    import json

    from conftest import ROOT

    results = json.loads((ROOT / "bench" / "results" / "study" / "results.json").read_text())
    assert "PILOT" not in markdown(results)
    results["config"]["pilot"] = True
    assert "**PILOT**" in markdown(results).split("\n## ")[0]


def test_the_diagonal_and_the_final_row_get_the_full_rollouts_and_the_rest_fewer():
    """The scores AS, BWT and FWT read (the task just trained, every task after the last stage) are measured on
    `rollouts` seeds; an earlier task at an intermediate stage on `rollouts_other`."""
    config = replace(StudyConfig(), rollouts=20, rollouts_other=10)
    k = 4
    counts = [[rollouts_for(config, stage, j, k) for j in range(stage)] for stage in range(1, k + 1)]
    assert counts == [[20], [10, 20], [10, 10, 20], [20, 20, 20, 20]]
