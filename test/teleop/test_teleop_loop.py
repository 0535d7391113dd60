"""teleop's control loop without ROS (fan_ros.teleop.loop), over the real scripted source: nothing before every
arm reported, a hold on stale joint states that does not advance the source, and the last command kept once the
source has finished."""

import numpy as np
import pytest

from fan_ros.calibration.routine import calibration_routine
from fan_ros.teleop import ScriptedSource, select_trajectories
from fan_ros.teleop.loop import TeleopLoop

RATE = 30.0
STALE_S = 0.25


class Lines:
    def info(self, message):
        pass

    def error(self, message):
        pass


@pytest.fixture()
def loop(embodiment):
    routine = calibration_routine(embodiment, duration_scale=0.1, rate_hz=RATE)
    source = ScriptedSource(embodiment, select_trajectories(routine, "2"), rate_hz=RATE, duration_scale=1.0, log=Lines())
    return TeleopLoop(embodiment, source, STALE_S)


def report_both(loop, measured, now):
    for arm in loop.emb.arms:
        loop.joint_state(arm, measured[loop.emb.arm_slice(arm)], now)


def test_nothing_is_commanded_until_every_arm_reported(loop, embodiment):
    measured = embodiment.within_limits(np.zeros(14))
    step = loop.tick(0.0)
    assert step.commands == () and step.waiting == tuple(embodiment.arms)
    loop.joint_state("right", measured[embodiment.arm_slice("right")], 0.0)
    step = loop.tick(0.01)
    assert step.commands == () and step.waiting == ("left",)
    ok, message, values = loop.report(0.01)
    assert not ok and "waiting" in message and values["left joint state age_s"] == "never"
    loop.joint_state("left", measured[embodiment.arm_slice("left")], 0.02)
    step = loop.tick(0.03)
    assert step.waiting == () and len(step.commands) == 1 and step.commands[0].action is not None


def test_stale_joint_states_hold_the_measured_position_without_advancing_the_source(loop, embodiment):
    measured = embodiment.within_limits(np.full(14, 0.1))
    report_both(loop, measured, 0.0)
    first = loop.tick(0.0).commands[0].positions
    second = loop.tick(1 / RATE).commands[0].positions
    assert not np.array_equal(first, second)  # the approach moves
    # the left arm goes silent: from STALE_S on, teleop re-commands the measured position with no action
    loop.joint_state("right", measured[embodiment.arm_slice("right")], 0.3)
    hold = loop.tick(0.3)
    assert hold.started_holding == ("left",) and len(hold.commands) == 1
    assert hold.commands[0].action is None and np.array_equal(hold.commands[0].positions, measured)
    again = loop.tick(0.35)
    assert again.started_holding == () and again.commands[0].action is None  # the hold is announced once
    assert not loop.report(0.35)[0]
    # back: the source resumes from the measured position it was held at, where it had left off
    report_both(loop, measured, 0.4)
    resumed = loop.tick(0.4)
    assert resumed.resumed and resumed.commands[0].action is not None
    assert loop.report(0.4)[0]
    assert not loop.tick(0.45).resumed


def test_a_finished_source_keeps_its_last_command(loop, embodiment):
    measured = embodiment.within_limits(np.full(14, 0.1))
    now, step = 0.0, None
    for k in range(5000):
        now = k / RATE
        report_both(loop, measured, now)
        step = loop.tick(now)
        if step.finished:
            break
    assert step.finished is not None and step.finished.code == 0
    last = step.commands[-1].positions
    after = loop.tick(now + 1 / RATE)
    assert after.finished is None and len(after.commands) == 1
    assert after.commands[0].action is None and np.array_equal(after.commands[0].positions, last)
