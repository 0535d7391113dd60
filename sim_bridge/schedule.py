"""When events at a given rate fall on the 200 Hz physics steps (the bridge's joint states, cameras,
perception and control boundaries), in exact rational arithmetic so that schedules never drift."""

from __future__ import annotations

import math
from fractions import Fraction

from .errors import ScheduleError
from .world import PHYSICS_HZ

__all__ = ["Schedule"]


class Schedule:
    """Which physics steps an event at `rate_hz` falls on: step n is due when floor(n * rate / 200) grows
    (n = 0 is always due), i.e. the steps ceil(k * 200 / rate), k = 0, 1, ... Exact rational arithmetic."""

    def __init__(self, rate_hz: float) -> None:
        self.rate = Fraction(rate_hz).limit_denominator(1_000_000)
        if not 0 < self.rate <= PHYSICS_HZ:
            raise ScheduleError(f"rate {rate_hz} Hz must be in (0, {PHYSICS_HZ}]")
        self._k = 0

    def step_of(self, k: int) -> int:
        return math.ceil(k * PHYSICS_HZ / self.rate)

    def due(self, n: int) -> bool:
        """Whether step n is due; call with non-decreasing n."""
        hit = False
        while self.step_of(self._k) <= n:
            hit = hit or self.step_of(self._k) == n
            self._k += 1
        return hit

    def reset(self) -> None:
        self._k = 0
