"""The scripted source: the calibration routine (fan_ros.calibration.routine) played like a leader arm, and,
when it drives calibration, calibrate's services called around each trajectory.

Per trajectory: a smooth approach from the measured position to its first pose, then its poses one per tick.
Driving calibrate, the approach is followed by `calibrate/start_trajectory`, each checklist item the trajectory
has done is marked (`calibrate/mark_item`) as it is played, and once every mark is answered
`calibrate/stop_trajectory` closes it; after the last one `calibrate/freeze` freezes the session. A refusal, a
service that does not come up or an answer that does not come in time ends the run with exit code 1.

The services are reached through a CalibratePort (the node's rclpy clients; a test's own class), so this
module needs no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, Sequence

import numpy as np

from ..calibration.routine import CalibrationTrajectory
from ..core.embodiment import Embodiment
from ..core.interfaces import (CALIBRATE_FREEZE_SERVICE, CALIBRATE_MARK_SERVICE, CALIBRATE_START_SERVICE,
                               CALIBRATE_STOP_SERVICE)
from .errors import TeleopError
from .source import Command, Source, approach_path

__all__ = [
    "CalibrateRequest", "StartTrajectory", "MarkItem", "StopTrajectory", "Freeze", "Pending", "CalibratePort", "Log", "Drive",
    "ScriptedSource", "select_trajectories",
]


# -- what the source asks calibrate: one request type per service, its fields those of the service's request --
@dataclass(frozen=True)
class CalibrateRequest:
    """A request to one of calibrate's services; a subclass names it in its header (`service=`)."""

    service: ClassVar[str]

    def __init_subclass__(cls, service: str = "", **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        cls.service = service


class StartTrajectory(CalibrateRequest, service=CALIBRATE_START_SERVICE):
    """Open the session's next trajectory bag (std_srvs/Trigger)."""


@dataclass(frozen=True)
class MarkItem(CalibrateRequest, service=CALIBRATE_MARK_SERVICE):
    """The open trajectory has done checklist item `item`."""

    item: str


class StopTrajectory(CalibrateRequest, service=CALIBRATE_STOP_SERVICE):
    """Close the open trajectory bag (std_srvs/Trigger)."""


@dataclass(frozen=True)
class Freeze(CalibrateRequest, service=CALIBRATE_FREEZE_SERVICE):
    """Freeze the session's q(C) into stats file `name` (`force`: despite missing required items)."""

    name: str
    force: bool = False


Request = StartTrajectory | MarkItem | StopTrajectory | Freeze


class Pending(Protocol):
    """An answer on its way (rclpy's Future is one). `result()` has `success` and `message`; a freeze's also
    `stats_file` and `fingerprint`."""

    def done(self) -> bool: ...

    def result(self) -> Any: ...


class CalibratePort(Protocol):
    """calibrate's services as the scripted source reaches them."""

    def ready(self, service: str) -> bool:
        """Whether `service` (e.g. calibrate/freeze) is up."""

    def call(self, request: Request) -> Pending:
        """Send `request` to its service."""


class Log(Protocol):
    """Where the source reports progress and refusals (the node's logger)."""

    def info(self, message: str) -> Any: ...

    def error(self, message: str) -> Any: ...


@dataclass(frozen=True)
class Drive:
    """Driving calibration: calibrate's services, the freeze to ask for at the end, and how long to wait (s) for
    a service to come up or answer (`freeze_timeout_s` for the freeze, which reads the whole session)."""

    services: CalibratePort
    freeze: Freeze
    service_timeout_s: float = 15.0
    freeze_timeout_s: float = 300.0


def select_trajectories(routine: Sequence[CalibrationTrajectory], selection: Any) -> tuple[CalibrationTrajectory, ...]:
    """The trajectories `selection` names: an index 3, a list [0, 3] or a string '0,3'; all of them for ''."""
    unusable = TeleopError(f"parameter 'trajectories' must be indices like 3, [0, 3] or '0,3', got {selection!r}")
    if isinstance(selection, bool):  # an int to Python, not an index to the operator
        raise unusable
    try:
        if isinstance(selection, int):
            wanted = [selection]
        elif isinstance(selection, str):
            wanted = [int(x) for x in selection.replace(" ", "").split(",") if x]
        else:
            wanted = [int(x) for x in selection]
    except (TypeError, ValueError):
        raise unusable from None
    if not wanted:
        return tuple(routine)
    bad = [i for i in wanted if not 0 <= i < len(routine)]
    if bad:
        raise TeleopError(f"trajectories {bad} do not exist (0..{len(routine) - 1})")
    return tuple(routine[i] for i in wanted)


class ScriptedSource(Source):
    """Plays `routine` at `rate_hz` (approaches stretched by `duration_scale`, as the routine's moves are);
    single-arm trajectories zero the inactive arm's action dims. With `drive`, it calls calibrate's services
    around each trajectory and freezes at the end; without, it finishes after the last trajectory."""

    def __init__(self, embodiment: Embodiment, routine: Sequence[CalibrationTrajectory], *, rate_hz: float,
                 duration_scale: float, log: Log, drive: Drive | None = None) -> None:
        super().__init__(embodiment)
        self.routine = tuple(routine)
        self.rate = float(rate_hz)
        self.duration_scale = float(duration_scale)
        self.log = log
        self.drive = drive
        self.k = 0  # the trajectory being played
        self.phase = "approach"  # -> [start ->] play -> [stop ->] the next approach ... [-> freeze]
        self.path: list[np.ndarray] = []  # what is left of the approach
        self.step = 0  # the pose being played
        self.hold_target: np.ndarray | None = None  # where the arms wait while calibrate answers
        self.pending: Pending | None = None  # the start, stop or freeze call on its way
        self.marks: list[tuple[str, Pending]] = []  # checklist items sent and not yet answered
        self.marked: set[int] = set()  # the trajectory's tags sent so far
        self.wait_since = 0.0  # when the phase began, or the pending call was sent

    def tick(self, measured: np.ndarray, now: float, commanded: np.ndarray | None) -> list[Command]:
        traj = self.routine[min(self.k, len(self.routine) - 1)]
        self.waiting = False  # set by a phase that only holds until calibrate answers
        match self.phase:
            case "approach":
                command = self._approach(traj, measured, now)
            case "start":
                command = self._start(traj, measured, now)
            case "play":
                command = self._play(traj, measured, now)
            case "stop":
                command = self._stop(traj, measured, now)
            case "freeze":
                command = self._freeze(measured, now)
        return [command]

    def _enter(self, phase: str, now: float) -> None:
        self.phase = phase
        self.wait_since = now

    def _approach(self, traj: CalibrationTrajectory, measured: np.ndarray, now: float) -> Command:
        if not self.path:
            self.path = approach_path(self.emb, measured, traj.positions[0], self.duration_scale, self.rate)
            self.status = f"approaching trajectory {traj.index} ({traj.name})"
        command = self._command(self.path.pop(0), measured, single_arm=traj.single_arm)
        if not self.path:
            self.hold_target = traj.positions[0]
            self.step = 0
            self.marked = set()
            self._enter("start" if self.drive else "play", now)
        return command

    def _start(self, traj: CalibrationTrajectory, measured: np.ndarray, now: float) -> Command:
        command = self._command(self.hold_target, measured, single_arm=traj.single_arm)
        result = self._ask(StartTrajectory(), now, f"calibrate refused to start trajectory {traj.index}")
        if result is not None:
            self.log.info(f"trajectory {traj.index} ({traj.name}): {result.message}")
            self._enter("play", now)
        else:
            self.waiting = self.finished is None
        return command

    def _play(self, traj: CalibrationTrajectory, measured: np.ndarray, now: float) -> Command:
        self.status = f"playing trajectory {traj.index} ({traj.name})"
        command = self._command(traj.positions[self.step], measured, single_arm=traj.single_arm)
        if self.drive:  # each checklist item once the trajectory has done it
            t = self.step / traj.rate_hz
            for n, tag in enumerate(traj.tags):
                if n not in self.marked and tag.end_s <= t + 1e-9:
                    self.marked.add(n)
                    self.marks.append((tag.item, self.drive.services.call(MarkItem(tag.item))))
            self._check_marks()
        self.step += 1
        if self.step >= len(traj.positions):
            self.hold_target = traj.positions[-1]
            if self.drive:
                self._enter("stop", now)
            else:
                self._next(now)
        return command

    def _stop(self, traj: CalibrationTrajectory, measured: np.ndarray, now: float) -> Command:
        command = self._command(self.hold_target, measured, single_arm=traj.single_arm)
        self._check_marks()
        if self.marks:  # the marks belong to this trajectory: answered before it is stopped
            if now - self.wait_since > self.drive.service_timeout_s:
                self._finish(1, f"no answer from {MarkItem.service}")
            self.waiting = self.finished is None
            return command
        result = self._ask(StopTrajectory(), now, f"calibrate could not stop trajectory {traj.index}")
        if result is not None:
            self.log.info(result.message)
            self._next(now)
        else:
            self.waiting = self.finished is None
        return command

    def _next(self, now: float) -> None:
        self.k += 1
        self.path = []
        if self.k < len(self.routine):
            self._enter("approach", now)
        elif self.drive:
            self.status = f"freezing {self.drive.freeze.name}"
            self._enter("freeze", now)
        else:
            self._finish(0, f"played {len(self.routine)} calibration trajectories")

    def _freeze(self, measured: np.ndarray, now: float) -> Command:
        command = self._command(self.hold_target, measured, action=False)
        result = self._ask(self.drive.freeze, now, "calibrate refused to freeze", self.drive.freeze_timeout_s)
        if result is not None:
            self._finish(0, f"calibration done: {result.stats_file} ({result.fingerprint})")
        else:
            self.waiting = self.finished is None
        return command

    def _ask(self, request: Request, now: float, refused: str, timeout_s: float | None = None) -> Any:
        """calibrate's successful answer to `request`, None until then: it waits for the service to come up (then
        sends the request), then for the answer; either taking longer than the timeout, or a refusal (`refused`:
        the answer's message), ends the run with an error."""
        if self.pending is None:
            if not self.drive.services.ready(request.service):
                if now - self.wait_since > self.drive.service_timeout_s:
                    self._finish(1, f"{request.service} is not available (waited {self.drive.service_timeout_s} s): "
                                    "is calibrate running?")
                return None
            self.pending = self.drive.services.call(request)
            self.wait_since = now
        if self.pending.done():
            result, self.pending = self.pending.result(), None
            if not result.success:
                self._finish(1, f"{refused}: {result.message}")
                return None
            return result
        timeout_s = self.drive.service_timeout_s if timeout_s is None else timeout_s
        if now - self.wait_since > timeout_s:
            self._finish(1, f"no answer from {request.service} within {timeout_s} s")
        return None

    def _check_marks(self) -> None:
        """Drop the answered marks, reporting each refusal."""
        pending = []
        for item, call in self.marks:
            if not call.done():
                pending.append((item, call))
            elif not call.result().success:
                self.log.error(f"calibrate refused checklist item {item}: {call.result().message}")
        self.marks = pending
