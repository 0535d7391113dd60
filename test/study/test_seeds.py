"""The study never scores a policy on a demonstration's initial state: evaluation and demonstration seeds are
disjoint for the defaults and --quick, and a configuration where they would meet is refused before it runs."""

from __future__ import annotations

from dataclasses import replace

import pytest

from fan_ros.study.errors import StudyError
from fan_ros.study.runner import (EVAL_SEED_BASE, StudyConfig, _check, demonstration_seeds, evaluation_seeds,
                                  rollouts_for)


def test_demonstrations_and_evaluations_start_from_other_seeds():
    config = StudyConfig()
    demos, evals = demonstration_seeds(config.demos), evaluation_seeds(max(config.rollouts, config.rollouts_other))
    assert list(demos) == list(range(config.demos)) and evals[0] == EVAL_SEED_BASE
    assert not set(demos) & set(evals)
    assert len(evaluation_seeds(20)) == 20 and evaluation_seeds(20)[-1] == EVAL_SEED_BASE + 19


def test_a_configuration_whose_seeds_meet_is_refused():
    with pytest.raises(StudyError, match=r"1 evaluation seeds are demonstration seeds \(from 100000\)"):
        _check(replace(StudyConfig(), demos=EVAL_SEED_BASE + 1))


def test_the_diagonal_and_the_final_row_get_the_full_rollouts_and_the_rest_fewer():
    """The scores AS, BWT and FWT read (the task just trained, every task after the last stage) are measured on
    `rollouts` seeds; an earlier task at an intermediate stage on `rollouts_other`."""
    config = replace(StudyConfig(), rollouts=20, rollouts_other=10)
    k = 4
    counts = [[rollouts_for(config, stage, j, k) for j in range(stage)] for stage in range(1, k + 1)]
    assert counts == [[20], [10, 20], [10, 10, 20], [20, 20, 20, 20]]
