"""The one interface of teleop's command sources: each control tick, the measured joint position in, the commands
to publish out. A source is plain Python: the node owns ROS (topics, clock, services) and hands a source what
it needs through small ports (see scripted.CalibratePort, keyboard.TerminalPort)."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from ..calibration.routine import min_jerk
from ..core.embodiment import Embodiment

__all__ = ["Command", "Finished", "Source", "approach_path"]


@dataclass(frozen=True, eq=False)
class Command:
    """What teleop publishes for a source: the joint commands of `arms` (in that order), cut from `positions`,
    then `action` (a physical hybrid action) unless it is None.

    `positions` is the full joint-position command, inside the joint limits; once published it is what teleop
    commands, and what it keeps re-sending when the source has finished and teleop stays up."""

    positions: np.ndarray
    arms: tuple[str, ...]
    action: np.ndarray | None = None


@dataclass(frozen=True)
class Finished:
    """A source's job is over: `code` is teleop's exit status (0: done as asked), `message` says how it ended.
    `quit`: the operator asked teleop to exit now, whatever `exit_when_done` says."""

    code: int
    message: str
    quit: bool = False


class Source(ABC):
    """A command source. Teleop ticks it at its command rate while both arms report fresh joint states (not
    before, and not while it holds on stale ones), publishes what each tick returns, and stops ticking it once
    `finished` is set. `status` is the line teleop's diagnostics show. `waiting` says that the last tick's
    commands only hold the arms while the source waits for something off the robot (a service's answer): teleop
    ticking on the joint states does not send those, so a lockstep simulator's time stands still meanwhile and
    how long the answer took leaves no trace in what is recorded."""

    def __init__(self, embodiment: Embodiment) -> None:
        self.emb = embodiment
        self.status = "waiting for joint states"
        self.finished: Finished | None = None
        self.waiting = False

    @abstractmethod
    def tick(self, measured: np.ndarray, now: float, commanded: np.ndarray | None) -> list[Command]:
        """The commands of this tick, to publish in order. `measured`: the measured joint positions (every arm);
        `now`: a monotonic clock (s); `commanded`: the positions teleop last published (the measured ones while
        it held), None before the first."""

    def close(self) -> None:
        """Give back what the source holds (the keyboard's terminal)."""

    def _finish(self, code: int, message: str) -> None:
        self.finished = Finished(code, message)
        self.status = message

    def _command(self, positions: np.ndarray, measured: np.ndarray, *, single_arm: bool = False,
                 action: bool = True) -> Command:
        """`positions` for every arm, clamped to the joint limits, with the hybrid action they make from the
        `measured` position (the inactive arm's dims zeroed when `single_arm`), or with no action."""
        positions = self.emb.within_limits(positions)
        values = None
        if action:
            values = self.emb.hybrid_action(positions, measured)
            if single_arm:
                values = self.emb.clamp_single_arm(values)
        return Command(positions, tuple(self.emb.arms), values)


def approach_path(embodiment: Embodiment, start: np.ndarray, goal: np.ndarray, scale: float, rate_hz: float) -> list[np.ndarray]:
    """A smooth path from the measured position to a source's first command (never a jump), one entry per tick
    at `rate_hz`: a minimum-jerk move of at least 0.3 s whose peak joint speed stays near 0.6 rad/s, times `scale`."""
    distance = float(np.max(np.abs(goal - start)[embodiment.delta_joint_mask]))
    seconds = max(0.3, 1.875 * distance / 0.6) * scale
    return list(min_jerk(start, goal, max(1, int(round(seconds * rate_hz)))))
