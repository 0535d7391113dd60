"""Control ticks paced on the time of the measurements, for every node that commands the arms at a fixed rate
(the policy, teleop ticking on the joint states): a burst of states from a lockstep simulator or a backlog ticks
at the state of each period boundary, not at whichever state is processed after the clock moved on."""

from __future__ import annotations

from .errors import ConfigurationError

__all__ = ["TickPacer"]


class TickPacer:
    """Control ticks at `rate_hz` on the time of the measurements: `due(t)` says whether the measurement stamped
    `t` (seconds) starts a new tick. Boundaries stay on a grid, so ticks average the rate exactly; a time that
    jumps back by more than two periods (a clock reset, a new simulation) restarts the schedule."""

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise ConfigurationError(f"control rate must be > 0 Hz, got {rate_hz}")
        self.period = 1.0 / float(rate_hz)
        self.next_tick: float | None = None

    def due(self, now: float) -> bool:
        due = self.next_tick
        if due is None or now >= due - 1e-9 or now < due - 2 * self.period:
            on_grid = due is not None and 0 <= now - due < self.period
            self.next_tick = due + self.period if on_grid else now + self.period
            return True
        return False
