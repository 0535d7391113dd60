"""TickPacer: the control rate follows the node's clock however the measurements' stamps move (issue 27: stamps
alternating between t and t + 1000 s drove a 30 Hz policy at 300 Hz, each command still clamped per step)."""

from __future__ import annotations

import numpy as np
import pytest

from fan_ros.core.errors import ConfigurationError
from fan_ros.core.pacing import RESTART_AFTER_S, TickPacer

RATE = 30.0


def ticks_per_second(stamps_of, seconds: float = 4.0, state_hz: float = 300.0) -> float:
    """Ticks a 30 Hz pacer gives for joint states at `state_hz` on a node clock running from 100 s, the state
    at clock time c stamped stamps_of(i, c)."""
    pacer = TickPacer(RATE)
    clocks = 100.0 + np.arange(int(seconds * state_hz)) / state_hz
    ticks = sum(pacer.due(float(stamps_of(i, c)), float(c)) for i, c in enumerate(clocks))
    return ticks / seconds


@pytest.mark.parametrize("name, stamps_of", [
    ("honest", lambda i, c: c),
    ("alternating t and t + 1000 s", lambda i, c: c + (1000.0 if i % 2 else 0.0)),
    ("alternating t and t - 1000 s", lambda i, c: c - (1000.0 if i % 2 else 0.0)),
    ("every stamp 5 s in the future", lambda i, c: c + 5.0),
    ("every stamp a random time", lambda i, c: np.random.default_rng(i).uniform(0, 2000)),
    ("duplicated in threes", lambda i, c: 100.0 + (i // 3) * 3 / 300.0),
    ("going backwards", lambda i, c: 200.0 - c),
    ("frozen", lambda i, c: 100.0),
])
def test_no_stamps_drive_the_rate_past_the_node_clock(name, stamps_of):
    rate = ticks_per_second(stamps_of)
    assert rate <= RATE + 0.5, f"{name}: {rate} ticks/s"
    if name in ("honest", "alternating t and t + 1000 s", "every stamp 5 s in the future"):
        assert rate >= RATE - 0.5, f"{name}: {rate} ticks/s"  # the clock still ticks them


def test_ticks_stay_on_the_rate_grid_of_the_stamps():
    pacer = TickPacer(10.0)
    stamps = np.round(np.arange(0.0, 1.0, 0.025), 6)  # 40 Hz measurements
    ticks = [t for t in stamps if pacer.due(float(t), float(t))]
    assert ticks == pytest.approx([0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9])
    # a lockstep simulator's /clock may be processed after the state of the same instant: one period behind
    lagging = TickPacer(10.0)
    assert [t for t in stamps if lagging.due(float(t), float(t) - 0.1)] == pytest.approx(ticks)


def test_the_schedule_restarts_when_the_node_clock_goes_back_a_new_simulation():
    pacer = TickPacer(10.0)
    assert pacer.due(50.0, 50.0) and not pacer.due(50.05, 50.05)
    assert not pacer.due(0.0, 50.06)  # stamps back, the clock not: refused
    assert pacer.due(0.0, 0.001)  # the clock went back too: a new simulation ticks at once
    assert not pacer.due(0.05, 0.05) and pacer.due(0.1, 0.1)


def test_the_schedule_restarts_after_a_second_of_stamps_behind_it_a_source_restarted_under_wall_time():
    pacer = TickPacer(10.0)
    assert pacer.due(500.0, 1e9)
    clock = 1e9 + 0.01
    ticked = []
    while clock < 1e9 + 3.0:  # sim time from 0 again, the node on wall time
        ticked.append(pacer.due(clock - 1e9, clock))
        clock += 0.01
    first = ticked.index(True)
    assert RESTART_AFTER_S - 0.02 <= first * 0.01 <= RESTART_AFTER_S + 0.02
    assert sum(ticked[first:]) == pytest.approx(10 * (3.0 - first * 0.01), abs=1.5)
    assert pacer.refused > 0


def test_before_the_clock_runs_the_stamps_are_all_there_is():
    pacer = TickPacer(10.0)
    assert pacer.due(0.2) and not pacer.due(0.25) and pacer.due(0.3)
    assert pacer.due(0.0)  # jumped back more than two periods, no clock: a new schedule
    with pytest.raises(ConfigurationError):
        TickPacer(0.0)
