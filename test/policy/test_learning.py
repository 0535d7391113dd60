"""Some policy learns: the study's learner, trained briefly on press_button's teleoperated demonstrations under
their own statistics, reaches the button on unseen seeds where the same model untrained does nothing. Every
score of the study could be 0 and its tests would still pass; this one could not."""

from __future__ import annotations

import numpy as np


def test_the_study_learner_learns_press_button_well_above_chance(tmp_path, embodiment):
    from fan_ros.core.protocols import Protocol, ProtocolPlanner
    from fan_ros.policy.train import TrainConfig
    from fan_ros.demos.load import load_demos
    from fan_ros.study.demos import demo_bag
    from fan_ros.study.runner import evaluation_seeds, study_observation_spec
    from fan_ros.study.single_task import learning_curve
    from sim_bridge.world import BimanualWorld

    episodes = load_demos(demo_bag(tmp_path, "press_button", 10, 0, embodiment, log=lambda line: None), embodiment)
    stats = ProtocolPlanner(Protocol.ANS_I, [episodes], embodiment.names, embodiment.names).plan(1).train
    config = TrainConfig(head="flow", chunk=16, hidden=64, layers=2, steps=2000, seed=0, ema_decay=0.999)
    seeds = evaluation_seeds(6)
    with BimanualWorld(0, "empty", renderer="tiny") as world:
        untrained = learning_curve("press_button", episodes, stats, study_observation_spec(),
                                   TrainConfig(head="flow", chunk=16, hidden=64, layers=2, steps=1, seed=0), [1],
                                   eval_seeds=seeds, execute=8, world=world, embodiment=embodiment)[-1]
        curve = learning_curve("press_button", episodes, stats, study_observation_spec(), config, [2000],
                               eval_seeds=seeds, execute=8, world=world, embodiment=embodiment)
    trained = curve[-1]
    # measured: 29.2 (rollouts 100, 0, 75, 0, 0, 0: two of six press the button); untrained 0
    assert untrained["score"] < 5, untrained
    assert trained["score"] >= 20 and np.count_nonzero(np.asarray(trained["rollouts"]) >= 75) >= 1, trained
