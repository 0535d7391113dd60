"""teleop's control loop without ROS: what each tick publishes, given the joint states received so far.

It commands nothing before every arm has reported a joint state; while one is older than `stale_s` it holds
(re-commands the measured position, no action) and does not tick its source; once the source has finished it
keeps re-commanding the last command. Ages are judged on the clock the joint states are timed with: their
arrival on a steady clock (ticks from a wall-clock timer), or their stamps when teleop ticks on the joint states
themselves (a lockstep simulator's sim time, which stands still while teleop waits). The node (fan_ros.nodes.teleop) feeds it joint states, publishes each
step's commands and logs its events, so these rules are tested without processes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.embodiment import Embodiment
from .source import Command, Finished, Source

__all__ = ["TeleopLoop", "Step"]


@dataclass(frozen=True)
class Step:
    """One tick's outcome. `commands`: to publish, in order. `waiting`: arms that never reported (nothing is
    commanded). `started_holding`: the stale arms, on the tick the hold begins. `resumed`: the tick after a hold.
    `finished`: the source's outcome, on the tick it finished."""

    commands: tuple[Command, ...] = ()
    waiting: tuple[str, ...] = ()
    started_holding: tuple[str, ...] = ()
    resumed: bool = False
    finished: Finished | None = None


class TeleopLoop:
    def __init__(self, embodiment: Embodiment, source: Source, stale_s: float) -> None:
        self.emb, self.source, self.stale_s = embodiment, source, float(stale_s)
        self.measured: dict[str, np.ndarray] = {}
        self.received: dict[str, float] = {}
        self.last_command: np.ndarray | None = None  # the positions last commanded (what a finished source keeps)
        self.holding = False

    def joint_state(self, arm: str, position: np.ndarray, now: float) -> None:
        """`arm`'s measured joint positions (joint1..6, gripper), timed `now` (s): its arrival on a monotonic
        clock, or its stamp (see the module docstring)."""
        self.measured[arm] = np.asarray(position, dtype=np.float64)
        self.received[arm] = now

    def tick(self, now: float, state_now: float | None = None) -> Step:
        """One tick at monotonic time `now` (what the source sees: its timeouts, a replay's pace). Joint states
        are stale when older than `stale_s` on `state_now`, the clock they were timed with (default `now`)."""
        missing = tuple(a for a in self.emb.arms if a not in self.measured)
        if missing:
            return Step(waiting=missing)
        measured = np.concatenate([self.measured[a] for a in self.emb.arms])
        state_now = now if state_now is None else state_now
        stale = tuple(a for a in self.emb.arms if state_now - self.received[a] > self.stale_s)
        if stale:
            started = not self.holding
            self.holding = True
            return self._step(Command(self.emb.within_limits(measured), tuple(self.emb.arms)),
                              started_holding=stale if started else ())
        resumed, self.holding = self.holding, False
        if self.source.finished:
            keep = () if self.last_command is None else (Command(self.last_command, tuple(self.emb.arms)),)
            return self._step(*keep, resumed=resumed)
        return self._step(*self.source.tick(measured, now, self.last_command), resumed=resumed,
                          finished=self.source.finished)

    def _step(self, *commands: Command, **outcome) -> Step:
        """A step publishing `commands`: the last one's positions become what teleop commands (a source's next
        `commanded`; the measured position after a hold)."""
        if commands:
            self.last_command = commands[-1].positions
        return Step(commands=commands, **outcome)

    def report(self, state_now: float) -> tuple[bool, str, dict[str, str]]:
        """(ok, message, values) for the node's diagnostics (ages on `state_now`): waiting and holding are not ok."""
        ages = {f"{a} joint state age_s": (f"{state_now - self.received[a]:.3f}" if a in self.received else "never")
                for a in self.emb.arms}
        if len(self.measured) < len(self.emb.arms):
            return False, "waiting for joint states (commanding nothing)", ages
        if self.holding:
            return False, "joint states stale: holding the measured position", ages
        return True, self.source.status, ages
