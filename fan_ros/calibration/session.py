"""A calibration session: a folder of numbered trajectory bags (`<bag_root>/<session>/trajectory_NN.mcap`), the
checklist progress and live coverage they make, and freezing them into q(C) with the checklist and coverage in
the stats file's provenance. No ROS in it: the `calibrate` node records the bags and calls this.

A session started again with the name of an earlier run (after a crash, a restart) continues the numbering and
restores the checklist marks and the coverage from its complete bags; a truncated one is reported with the
command that recovers it.
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ..bagio.dataset import compute_bag_stats
from ..bagio.errors import BagError
from ..bagio.reader import bag_files, check_complete, decode, read_messages
from ..bagio.samples import extract_samples
from ..core.embodiment import Embodiment
from ..core.interfaces import CHECKLIST_TOPIC
from .checklist import Checklist
from .coverage import LiveCoverage
from .quality import MAX_LAGGED_SHARE, TrackingQuality, bag_quality, session_problems
from .errors import SessionError

__all__ = ["CalibrationSession", "Trajectory", "Outcome", "plain_name", "stats_name_problem"]

_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_TRAJECTORY = re.compile(r"^trajectory_(\d+)")


def plain_name(name: str) -> bool:
    """Whether `name` is a plain file name: letters, digits, _ . - (no folders, not hidden)."""
    return bool(_NAME.match(name))


def stats_name_problem(name: str) -> str | None:
    """Why `name` cannot name a frozen statistics file (`<stats_dir>/<name>.json`), or None."""
    stem = name.strip()
    stem = stem[:-5] if stem.endswith(".json") else stem
    if not plain_name(stem):
        return f"stats name {name!r} must be a plain file name (letters, digits, _ . -), without folders"
    return None


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="milliseconds")


@dataclass
class Trajectory:
    """The open trajectory: where it is recorded, its metadata, and what happened in it so far."""

    index: int
    path: Path
    metadata: dict
    start_ns: int
    items: list[str] = field(default_factory=list)
    actions: int = 0
    states: int = 0


@dataclass(frozen=True)
class Outcome:
    """What a request (mark, freeze) did: success, the message for the caller, and for a freeze its file."""

    success: bool
    message: str
    stats_file: str = ""
    fingerprint: str = ""


class CalibrationSession:
    def __init__(self, name: str, bag_root: str | Path, checklist: Checklist, checklist_path: str,
                 embodiment: Embodiment, *, warn: Callable[[str], None] = print) -> None:
        if not plain_name(name):
            raise SessionError(f"session {name!r} must be a plain name (letters, digits, _ . -)")
        self.name = name
        self.folder = Path(bag_root) / name
        self.checklist, self.checklist_path = checklist, str(checklist_path)
        self.embodiment = embodiment
        self.progress = checklist.progress()
        self.coverage = LiveCoverage(embodiment)
        self.quality = TrackingQuality(embodiment)  # the open trajectory's
        self.open: Trajectory | None = None
        self.next_index = 0
        #: how the robot's driver names the arm joints in the recorded JointStates (its driver profile's names, in
        #: the embodiment's order), written into every trajectory's metadata so the readers map them
        self.driver_joint_names: tuple[str, ...] = tuple(embodiment.arm_joint_names)
        self.recorded: list[str] = []  # the session's complete trajectories
        self.aborted: list[tuple[str, str]] = []  # (bag, why) of trajectories whose recording failed
        self._latest: dict[str, np.ndarray] = {}
        self._restore(warn)

    # -- a session recorded before (restart, crash) -------------------------------------------------------
    def _restore(self, warn: Callable[[str], None]) -> None:
        if not self.folder.is_dir():
            return
        indices = [int(m.group(1)) for p in self.folder.glob("*.mcap") if (m := _TRAJECTORY.match(p.name))]
        self.next_index = max(indices, default=-1) + 1
        for path in sorted(self.folder.glob("*.mcap")):
            try:
                check_complete(path)
            except BagError:
                warn(f"{path} is truncated (a crash?): recover it with `fan_ros bag recover {path} -o OUT.mcap` and "
                     "move the original out of the session folder; until then freeze fails on it")
                continue
            try:
                for raw in read_messages(path, [f"/{CHECKLIST_TOPIC}", CHECKLIST_TOPIC]):
                    event = json.loads(decode(raw).data)
                    if event.get("event") == "mark" and event.get("item") in self.checklist.ids:
                        self.progress.mark(event["item"], event.get("trajectory"), event.get("time_s"))
                samples = extract_samples(path, self.embodiment)
                self.coverage.add_actions(samples.actions)
                self.coverage.add_states(samples.states)
                self.recorded.append(str(path))
            except Exception as exc:  # noqa: BLE001 - an unreadable old bag is reported, not fatal
                warn(f"{path}: not used for the live coverage ({exc})")

    # -- trajectories ---------------------------------------------------------------------------------------
    def next_trajectory(self, now_ns: int) -> Trajectory:
        """The trajectory a start would open (its bag path and initial metadata); `opened` makes it the open one
        once its recorder exists, so a failed start uses no index."""
        if self.open is not None:
            raise SessionError(f"trajectory {self.open.index} is open ({self.open.path}); stop it first")
        index = self.next_index
        metadata = {
            "kind": "calibration", "session": self.name, "trajectory": index, "checklist": [],
            "checklist_name": self.checklist.name, "checklist_file": self.checklist_path,
            "embodiment": self.embodiment.name, "recorder": "fan_ros calibrate", "started": now_iso(), "complete": False,
            "driver_joint_names": list(self.driver_joint_names),
        }
        return Trajectory(index, self.folder / f"trajectory_{index:02d}.mcap", metadata, now_ns)

    def opened(self, trajectory: Trajectory) -> None:
        self.open = trajectory
        self.next_index = trajectory.index + 1
        self._latest.clear()
        self.quality = TrackingQuality(self.embodiment)

    def close(self, now_ns: int) -> tuple[dict, str]:
        """Close the open trajectory: (its final metadata, a one-line summary). Its bag is the caller's to close."""
        traj = self.open
        if traj is None:
            raise SessionError("no trajectory is open")
        duration = self.elapsed_s(now_ns)
        final = {**traj.metadata, "checklist": list(traj.items), "complete": True, "stopped": now_iso(),
                 "duration_s": duration, "actions": traj.actions, "states": traj.states,
                 "recording_quality": self.quality.report().summary()}
        self.open = None
        self.recorded.append(str(traj.path))
        summary = (f"trajectory {traj.index}: {duration:.1f} s, {traj.actions} actions, {traj.states} joint states, "
                   f"items {', '.join(traj.items) or 'none'} -> {traj.path}")
        return final, summary

    def abort(self, why: str) -> str:
        """Give up the open trajectory (its recording failed: a full disk): it is not one of the session's
        recorded trajectories, and its torn bag, left for `fan_ros bag recover`, makes freeze refuse until it
        is moved out of the session folder. Returns the line to log."""
        traj = self.open
        if traj is None:
            raise SessionError("no trajectory is open")
        self.open = None
        self.aborted.append((str(traj.path), why))
        return (f"trajectory {traj.index} aborted after {traj.actions} actions: {why}; recover it with "
                f"`fan_ros bag recover {traj.path} -o OUT.mcap` and move it out of {self.folder} before freezing")

    def unwritten(self, trajectory: Trajectory, problem: str) -> str:
        """A closed trajectory whose bag could not be finished (`problem`, "" if it was) is not a complete one:
        it moves from the recorded to the aborted ones. Returns what the close summary should add."""
        if not problem:
            return ""
        self.recorded.remove(str(trajectory.path))
        self.aborted.append((str(trajectory.path), problem))
        return f", but {problem}"

    def elapsed_s(self, now_ns: int) -> float:
        return (now_ns - self.open.start_ns) / 1e9 if self.open is not None else 0.0

    # -- what the open trajectory records -------------------------------------------------------------------
    def add_action(self, values: np.ndarray, stamp_s: float | None = None) -> None:
        """One action of the open trajectory; with its stamp (s) it counts for the recording's quality too
        (fan_ros.calibration.quality)."""
        self.open.actions += 1
        self.coverage.add_actions(values)
        if stamp_s is not None:
            self.quality.add_action(stamp_s, values)

    def add_state(self, arm: str, position: np.ndarray, stamp_s: float | None = None) -> None:
        """One arm's joint state; a 14-D state counts for coverage at each state of the single-arm active arm
        once every arm was heard from, as the statistics combine them. Its stamp as for actions."""
        self.open.states += 1
        if stamp_s is not None:
            self.quality.add_state(arm, stamp_s)
        self._latest[arm] = np.asarray(position, dtype=np.float64)
        if arm == self.embodiment.single_arm_active and len(self._latest) == len(self.embodiment.arms):
            self.coverage.add_states(np.concatenate([self._latest[a] for a in self.embodiment.arms]))

    def mark(self, item: str, now_ns: int) -> Outcome:
        item = item.strip()
        if item not in self.checklist.ids:
            return Outcome(False, f"'{item}' is not an item of checklist {self.checklist.name}; its items are "
                                  f"{', '.join(self.checklist.ids)}")
        if self.open is None:
            return Outcome(False, "no trajectory is open: items are covered by recorded motion (call "
                                  "calibrate/start_trajectory first)")
        before = self.progress.marks(item)
        self.progress.mark(item, self.open.index, self.elapsed_s(now_ns))
        if item not in self.open.items:
            self.open.items.append(item)
        required = self.checklist.required_ids
        done = sum(1 for i in required if self.progress.marks(i))
        first = f"{item}: covered again (first in trajectory {before[0].trajectory})" if before else f"{item}: covered"
        return Outcome(True, f"{first}; {done}/{len(required)} required items covered")

    # -- freezing -------------------------------------------------------------------------------------------
    def freeze(self, name: str, stats_dir: str | Path, *, force: bool = False) -> Outcome:
        """q(C) over the session folder, exactly as `fan_ros stats compute` does, into `<stats_dir>/<name>.json`
        with the checklist and coverage in its provenance. Refused while required items are missing (unless
        `force`), for a name that is not plain, and for a file that exists (frozen statistics are never
        overwritten). Close the open trajectory first."""
        problem = stats_name_problem(name)
        if problem:
            return Outcome(False, problem)
        name = name.strip()
        name = name[:-5] if name.endswith(".json") else name
        target = Path(stats_dir) / f"{name}.json"
        if target.exists():
            return Outcome(False, f"{target}: exists already; frozen statistics are never overwritten (choose a new name)")
        missing = self.progress.missing_required
        try:
            bags = bag_files([self.folder]) if self.folder.is_dir() else []
        except BagError:
            bags = []
        if not bags:
            return Outcome(False, f"no calibration trajectories in {self.folder}: nothing to freeze")
        try:  # judged on the bags themselves, as they will be frozen (restored and recovered ones too)
            quality = {bag.name: bag_quality(bag, self.embodiment) for bag in bags}
        except Exception as exc:  # noqa: BLE001 - a bad bag must not take the node down; the caller hears why
            return Outcome(False, f"freeze failed: {exc}")
        lag = [f"{self.folder}: {problem}" for problem in session_problems(quality)]
        incomplete = ([f"checklist {self.checklist.name} is incomplete: missing required item(s) {', '.join(missing)}; "
                       "record trajectories that cover them, or freeze with force=true"] if missing else [])
        if (incomplete or lag) and not force:
            return Outcome(False, "; and ".join(incomplete + lag))
        try:
            stats = compute_bag_stats([self.folder], self.embodiment, protocol="FAN")
            provenance: dict[str, Any] = {
                **stats.provenance,
                "tool": "fan_ros calibrate (calibrate/freeze)",
                "calibration": {
                    "session": self.name, "session_dir": str(self.folder.resolve()),
                    "checklist_file": str(Path(self.checklist_path).resolve()),
                    "forced": bool(missing or lag), "checklist": self.progress.summary(), "coverage": self.coverage.summary(),
                    "recording_quality": {name: r.summary() for name, r in quality.items()},
                    **({"forced_despite": incomplete + lag} if incomplete or lag else {}),
                },
            }
            stats = dataclasses.replace(stats, provenance=provenance)
            path = stats.save(target)
        except Exception as exc:  # noqa: BLE001 - a bad bag must not take the node down; the caller hears why
            return Outcome(False, f"freeze failed: {exc}")
        return Outcome(True, f"froze {len(bags)} trajectories ({stats.action.count} actions, {stats.state.count} states) "
                             f"into {path}: {stats.fingerprint}" + (f" (forced; missing {', '.join(missing)})" if missing else "")
                             + (" (forced despite lagged actions)" if lag else ""),
                       str(path), stats.fingerprint)

    # -- reports --------------------------------------------------------------------------------------------
    def checklist_report(self) -> tuple[bool, str, dict[str, str]]:
        """(all required items covered, message, values per item) for diagnostics."""
        required, missing = self.checklist.required_ids, self.progress.missing_required
        covered_required = len(required) - len(missing)
        values = {"covered": f"{len(self.progress.covered)}/{len(self.checklist.items)}",
                  "required_covered": f"{covered_required}/{len(required)}", "missing_required": ", ".join(missing)}
        for item in self.checklist.items:
            marks = self.progress.marks(item.id)
            values[f"item {item.id}"] = (f"covered (trajectory {marks[0].trajectory})" if marks
                                         else "missing" + (" (required)" if item.required else ""))
        message = f"{covered_required}/{len(required)} required items covered" + (f"; missing {', '.join(missing)}" if missing else "")
        return not missing, message, values

    def coverage_report(self) -> tuple[str, dict[str, str]]:
        """(message, values per dimension: range share, state and action intervals) for diagnostics."""
        share = self.coverage.range_share
        a_lo, a_hi = self.coverage.action_interval
        s_lo, s_hi = self.coverage.state_interval
        values = {"action_samples": str(self.coverage.action_count), "state_samples": str(self.coverage.state_count)}
        for d, name in enumerate(self.embodiment.names):
            values[f"{name} range_share"] = f"{share[d]:.3f}"
            values[f"{name} state"] = _interval(s_lo[d], s_hi[d])
            values[f"{name} action"] = _interval(a_lo[d], a_hi[d])
        joints = [d for d, g in enumerate(self.embodiment.gripper_mask) if not g]
        message = f"joint range covered: mean {float(np.mean(share[joints])):.0%}, min {float(np.min(share[joints])):.0%}"
        return message, values

    def summary(self) -> str:
        """One line on where the session stands (the node logs it at startup)."""
        return (f"session {self.name} in {self.folder} (next trajectory {self.next_index}); checklist "
                f"{self.checklist.name}: {len(self.progress.covered)}/{len(self.checklist.items)} covered")

    def reports(self, now_ns: int, state_age_s: float) -> list[tuple[str, bool, str, dict[str, str]]]:
        """(name, ok, message, values) of each diagnostics status calibrate publishes: the checklist, the
        coverage (always ok: it informs) and the recording (`recording_report`)."""
        complete, checklist, checklist_values = self.checklist_report()
        coverage, coverage_values = self.coverage_report()
        return [("calibrate: checklist", complete, checklist, checklist_values),
                ("calibrate: coverage", True, coverage, coverage_values),
                ("calibrate: recording", *self.recording_report(now_ns, state_age_s))]

    def recording_report(self, now_ns: int, state_age_s: float) -> tuple[bool, str, dict[str, str]]:
        """(ok, message, values) about the open trajectory for diagnostics: not ok when its joint states stopped
        (`state_age_s`, the time since the last one, over 1 s)."""
        if self.open is None:
            values = {"trajectories": str(len(self.recorded)), "aborted": str(len(self.aborted))}
            if self.aborted:
                path, why = self.aborted[-1]
                return False, f"idle; the last aborted trajectory: {why}", {**values, "aborted_path": path}
            return True, f"idle; {len(self.recorded)} trajectories recorded in {self.folder}", values
        stale = state_age_s > 1.0
        quality = self.quality.report()
        lagged = quality.lagged_share > MAX_LAGGED_SHARE
        message = (f"recording trajectory {self.open.index}" + (" (no joint states for over 1 s)" if stale else "")
                   + (f"; the robot lags behind the commands: {quality.line()}" if lagged else ""))
        return not (stale or lagged), message, {
            "path": str(self.open.path), "elapsed_s": f"{self.elapsed_s(now_ns):.1f}", "actions": str(self.open.actions),
            "joint_states": str(self.open.states), "items": ", ".join(self.open.items), "quality": quality.line(),
            **{f"quality {key}": str(value) for key, value in quality.summary().items()}}


def _interval(lo: float, hi: float) -> str:
    return "none" if np.isnan(lo) else f"[{lo:.4f}, {hi:.4f}]"
