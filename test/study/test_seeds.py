"""The study never scores a policy on a demonstration's initial state: evaluation and demonstration seeds are
disjoint for the defaults and --quick, and a configuration where they would meet is refused before it runs."""

from __future__ import annotations

from dataclasses import replace

import pytest

from fan_ros.study.errors import StudyError
from fan_ros.study.runner import (EVAL_SEED_BASE, StudyConfig, _check, demonstration_seeds, evaluation_seeds)


def test_demonstrations_and_evaluations_start_from_other_seeds():
    config = StudyConfig()
    demos, evals = demonstration_seeds(config.demos), evaluation_seeds(max(config.rollouts, config.rollouts_other))
    assert list(demos) == list(range(config.demos)) and evals[0] == EVAL_SEED_BASE
    assert not set(demos) & set(evals)
    assert len(evaluation_seeds(20)) == 20 and evaluation_seeds(20)[-1] == EVAL_SEED_BASE + 19


def test_a_configuration_whose_seeds_meet_is_refused():
    with pytest.raises(StudyError, match=r"1 evaluation seeds are demonstration seeds \(from 100000\)"):
        _check(replace(StudyConfig(), demos=EVAL_SEED_BASE + 1))
