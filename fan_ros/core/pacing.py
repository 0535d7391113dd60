"""Control ticks paced on the time of the measurements, for every node that commands the arms at a fixed rate
(the policy, teleop ticking on the joint states): a burst of states from a lockstep simulator or a backlog ticks
at the state of each period boundary, not at whichever state is processed after the clock moved on.

The stamps are the robot's word, not the node's: a clock glitch, a second publisher or a hostile one can send
stamps that jump back and forth. So the schedule only moves forward, a stamp ahead of the node's own clock
counts as that clock (it cannot pull ticks forward), and stamps behind the schedule never tick: the rate is
bounded by the node's clock whatever the stamps say. The schedule restarts only when the node's clock itself
went back (a new simulation under sim time) or every stamp has stayed behind it for RESTART_AFTER_S of the
node's clock (a simulator restarted under a node on wall time). Before the node's clock runs (sim time before
the first /clock) the stamps are all there is, and a jump back restarts at once."""

from __future__ import annotations

from .errors import ConfigurationError

__all__ = ["TickPacer", "RESTART_AFTER_S"]

#: How long (seconds of the node's clock) the stamps must all stay behind the schedule before it restarts on them.
RESTART_AFTER_S = 1.0


class TickPacer:
    """Control ticks at `rate_hz` on the time of the measurements: `due(stamp, clock)` says whether the
    measurement stamped `stamp` (seconds) starts a new tick, `clock` being the node's clock then (seconds; 0 or
    None while it is not running: sim time before the first /clock). Boundaries stay on a grid, so ticks average
    the rate exactly."""

    def __init__(self, rate_hz: float) -> None:
        if not rate_hz > 0:
            raise ConfigurationError(f"control rate must be > 0 Hz, got {rate_hz}")
        self.period = 1.0 / float(rate_hz)
        #: how far ahead of the node's clock a stamp may be and still count as itself: the simulator publishes
        #: /clock and the joint states of one instant together, and either may be processed first
        self.lead = 2 * self.period
        self.next_tick: float | None = None
        self.last_clock: float | None = None  # the node's clock at the latest tick
        self.behind_since: float | None = None  # the node's clock when stamps started lagging the schedule
        self.refused = 0  # stamps that were behind the schedule (jumped back, duplicated, replayed)

    def due(self, stamp: float, clock: float | None = None) -> bool:
        running = clock is not None and clock > 0
        now = min(stamp, clock + self.lead) if running else stamp
        due = self.next_tick
        if due is not None and running and self.last_clock is not None and clock < self.last_clock - self.lead:
            due = None  # the node's clock went back: a new simulation
        if due is not None and now < due - 1e-9:
            if now >= due - self.lead:
                self.behind_since = None  # within the current period: not a jump
                return False
            self.refused += 1
            if running and self.behind_since is None:
                self.behind_since = clock
            if running and clock - self.behind_since < RESTART_AFTER_S:
                return False
            # every stamp has been behind for a while: the source restarted (or, with no clock to go on yet,
            # the stamps are all there is)
            due = None
        self.behind_since = None
        on_grid = due is not None and 0 <= now - due < self.period
        self.next_tick = due + self.period if on_grid else now + self.period
        self.last_clock = clock if running else None
        return True
