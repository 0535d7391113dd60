"""Foresight calibration: the checklist, live coverage, and the scripted calibration routine.

FAN (paper, "Foresight Action Normalization") collects a small, task-independent calibration set C before the
task stream: 8 teleoperated trajectories that together cover a checklist of motion primitives P (reach, grasp,
push, pick, place, rotate) and an embodiment-level motion range R (workspace regions and heights, motion
directions, wrist motions, gripper operation, single-arm and bimanual coordination). This module holds

- `Checklist` (loaded from a mapping, e.g. config/calibration/checklist.yaml) and `ChecklistProgress` (which
  items are covered so far, which required ones are missing),
- `LiveCoverage`: per dimension, the interval of actions and states seen so far and the share of each
  joint's range [lower, upper] (from the embodiment) that the states covered,
- `calibration_routine`: 8 deterministic (seeded) joint-position trajectories at the action rate, inside the
  joint limits with a margin, each combining several primitives and tagged with the checklist items it
  covers and when. `teleop source:=scripted` plays them like a leader arm; tools/make_sample_bags.py records
  them as the sample calibration set.

numpy and the standard library only.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from .embodiment import Embodiment
from .errors import CalibrationError, NonFiniteError

__all__ = [
    "ITEM_KINDS",
    "ChecklistItem",
    "Checklist",
    "ChecklistMark",
    "ChecklistProgress",
    "LiveCoverage",
    "ChecklistTag",
    "CalibrationTrajectory",
    "calibration_routine",
    "routine_coverage",
    "min_jerk",
    "HOME",
    "REACH",
    "YAW",
]

#: What a checklist item is: a motion primitive (a phase between contact changes) or a range requirement.
ITEM_KINDS = ("primitive", "range")
_ID = re.compile(r"^[a-z][a-z0-9_]*$")


# -- the checklist ------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ChecklistItem:
    id: str
    kind: str  # one of ITEM_KINDS
    description: str
    required: bool
    group: str = ""  # the part of R a range item belongs to (workspace, heights, ...), for reports


@dataclass(frozen=True)
class Checklist:
    """The calibration checklist: items in a fixed order, some required for freezing."""

    name: str
    items: tuple[ChecklistItem, ...]
    trajectories: int | None = None  # how many trajectories the checklist is meant to be walked in

    @classmethod
    def from_mapping(cls, data: Any, source: str = "<mapping>") -> "Checklist":
        """Validate a checklist definition; `source` names the file in error messages."""
        if not isinstance(data, Mapping):
            raise CalibrationError(f"{source}: a checklist must be a mapping, got {type(data).__name__}")
        raw_items = data.get("items")
        if not isinstance(raw_items, list) or not raw_items:
            raise CalibrationError(f"{source}: 'items' must be a non-empty list")
        items: list[ChecklistItem] = []
        seen: set[str] = set()
        for n, raw in enumerate(raw_items):
            where = f"{source}: items[{n}]"
            if not isinstance(raw, Mapping):
                raise CalibrationError(f"{where} must be a mapping")
            for key in ("id", "kind", "description", "required"):
                if key not in raw:
                    raise CalibrationError(f"{where}: '{key}' is missing")
            item_id = raw["id"]
            if not isinstance(item_id, str) or not _ID.match(item_id):
                raise CalibrationError(f"{where}: id {item_id!r} must be lower_snake_case")
            if item_id in seen:
                raise CalibrationError(f"{where}: duplicate id '{item_id}'")
            seen.add(item_id)
            if raw["kind"] not in ITEM_KINDS:
                raise CalibrationError(f"{where} ('{item_id}'): kind {raw['kind']!r} is not one of {list(ITEM_KINDS)}")
            if not isinstance(raw["required"], bool):
                raise CalibrationError(f"{where} ('{item_id}'): 'required' must be true or false, got {raw['required']!r}")
            if not isinstance(raw["description"], str) or not raw["description"].strip():
                raise CalibrationError(f"{where} ('{item_id}'): 'description' must be a non-empty string")
            unknown = set(raw) - {"id", "kind", "description", "required", "group"}
            if unknown:
                raise CalibrationError(f"{where} ('{item_id}'): unknown key(s) {sorted(unknown)}")
            items.append(ChecklistItem(item_id, raw["kind"], raw["description"].strip(), raw["required"], str(raw.get("group", ""))))
        trajectories = data.get("trajectories")
        if trajectories is not None and (not isinstance(trajectories, int) or isinstance(trajectories, bool) or trajectories < 1):
            raise CalibrationError(f"{source}: 'trajectories' must be a positive integer, got {trajectories!r}")
        return cls(str(data.get("name", source)), tuple(items), trajectories)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(i.id for i in self.items)

    @property
    def required_ids(self) -> tuple[str, ...]:
        return tuple(i.id for i in self.items if i.required)

    def item(self, item_id: str) -> ChecklistItem:
        for item in self.items:
            if item.id == item_id:
                return item
        raise CalibrationError(f"'{item_id}' is not an item of checklist {self.name}; its items are {', '.join(self.ids)}")

    def progress(self) -> "ChecklistProgress":
        return ChecklistProgress(self)


@dataclass(frozen=True)
class ChecklistMark:
    """One mark of an item: in which trajectory and when (seconds since the trajectory started)."""

    item: str
    trajectory: int | None = None
    time_s: float | None = None


class ChecklistProgress:
    """Which checklist items a calibration session covered so far."""

    def __init__(self, checklist: Checklist) -> None:
        self.checklist = checklist
        self._marks: dict[str, list[ChecklistMark]] = {}

    def mark(self, item: str, trajectory: int | None = None, time_s: float | None = None) -> bool:
        """Mark `item` covered; True when it was not covered before. An unknown item is an error."""
        self.checklist.item(item)
        new = item not in self._marks
        self._marks.setdefault(item, []).append(ChecklistMark(item, trajectory, time_s))
        return new

    def marks(self, item: str) -> tuple[ChecklistMark, ...]:
        self.checklist.item(item)
        return tuple(self._marks.get(item, ()))

    @property
    def covered(self) -> tuple[str, ...]:
        """Covered items, in checklist order."""
        return tuple(i for i in self.checklist.ids if i in self._marks)

    @property
    def missing_required(self) -> tuple[str, ...]:
        return tuple(i for i in self.checklist.required_ids if i not in self._marks)

    @property
    def missing_optional(self) -> tuple[str, ...]:
        return tuple(i.id for i in self.checklist.items if not i.required and i.id not in self._marks)

    @property
    def complete(self) -> bool:
        """True when every required item is covered."""
        return not self.missing_required

    def summary(self) -> dict[str, Any]:
        """JSON-ready: what a stats file's provenance says about the checklist."""
        required = self.checklist.required_ids
        return {
            "checklist": self.checklist.name,
            "items": len(self.checklist.items),
            "required": len(required),
            "required_covered": sum(1 for i in required if i in self._marks),
            "complete": self.complete,
            "covered": list(self.covered),
            "missing_required": list(self.missing_required),
            "missing_optional": list(self.missing_optional),
            "marks": {
                item: [{"trajectory": m.trajectory, "time_s": m.time_s} for m in self._marks[item]]
                for item in self.covered
            },
        }


# -- live coverage ------------------------------------------------------------------------------------------
class LiveCoverage:
    """Per dimension: the interval of the actions and states seen so far, and the share of each joint's
    position range [lower, upper] (the embodiment's limits) that the states covered.

    The share is that of the interval [min, max] of the states, clipped to the limits: a calibration arm
    moves continuously, so every position between its extremes was passed through.
    """

    def __init__(self, embodiment: Embodiment) -> None:
        self.embodiment = embodiment
        self.names = embodiment.names
        dim = embodiment.dim
        self._lower = embodiment.lower_limits
        self._upper = embodiment.upper_limits
        self._action_lo = np.full(dim, np.inf)
        self._action_hi = np.full(dim, -np.inf)
        self._state_lo = np.full(dim, np.inf)
        self._state_hi = np.full(dim, -np.inf)
        self.action_count = 0
        self.state_count = 0

    def _rows(self, values: np.ndarray, what: str) -> np.ndarray:
        rows = np.atleast_2d(self.embodiment.check_vector(values, what))
        if not np.all(np.isfinite(rows)):
            raise NonFiniteError(f"{what}: non-finite value in {[n for n, ok in zip(self.names, np.isfinite(rows).all(0)) if not ok]}")
        return rows

    def add_actions(self, values: np.ndarray) -> None:
        rows = self._rows(values, "coverage action")
        if len(rows):
            np.minimum(self._action_lo, rows.min(axis=0), out=self._action_lo)
            np.maximum(self._action_hi, rows.max(axis=0), out=self._action_hi)
            self.action_count += len(rows)

    def add_states(self, values: np.ndarray) -> None:
        rows = self._rows(values, "coverage state")
        if len(rows):
            np.minimum(self._state_lo, rows.min(axis=0), out=self._state_lo)
            np.maximum(self._state_hi, rows.max(axis=0), out=self._state_hi)
            self.state_count += len(rows)

    @staticmethod
    def _interval(lo: np.ndarray, hi: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
        if count == 0:
            return np.full(lo.shape, np.nan), np.full(hi.shape, np.nan)
        return lo.copy(), hi.copy()

    @property
    def action_interval(self) -> tuple[np.ndarray, np.ndarray]:
        """(min, max) per dim of the actions so far; NaN before the first."""
        return self._interval(self._action_lo, self._action_hi, self.action_count)

    @property
    def state_interval(self) -> tuple[np.ndarray, np.ndarray]:
        return self._interval(self._state_lo, self._state_hi, self.state_count)

    @property
    def range_share(self) -> np.ndarray:
        """Per dim, the share in [0, 1] of [lower, upper] that the states covered; 0 before the first."""
        if self.state_count == 0:
            return np.zeros(len(self.names))
        lo = np.clip(self._state_lo, self._lower, self._upper)
        hi = np.clip(self._state_hi, self._lower, self._upper)
        return (hi - lo) / (self._upper - self._lower)

    def summary(self) -> dict[str, Any]:
        """JSON-ready, per dim: range share and the state and action intervals (None before any sample)."""
        a_lo, a_hi = self.action_interval
        s_lo, s_hi = self.state_interval
        share = self.range_share

        def pair(lo: float, hi: float) -> list[float] | None:
            return None if math.isnan(lo) else [float(lo), float(hi)]

        return {
            "action_samples": self.action_count,
            "state_samples": self.state_count,
            "range_share_basis": "interval [min, max] of the states within the embodiment's joint limits",
            "dims": {
                name: {
                    "range_share": float(share[d]),
                    "state_interval": pair(s_lo[d], s_hi[d]),
                    "action_interval": pair(a_lo[d], a_hi[d]),
                    "limits": [float(self._lower[d]), float(self._upper[d])],
                }
                for d, name in enumerate(self.names)
            },
        }


# -- the scripted calibration routine -----------------------------------------------------------------------
def min_jerk(q0: np.ndarray, q1: np.ndarray, steps: int) -> np.ndarray:
    """`steps` samples of the minimum-jerk path from q0 to q1, excluding q0 and ending exactly at q1."""
    s = np.linspace(0.0, 1.0, steps + 1)[1:, None]
    return q0 + (q1 - q0) * (10 * s**3 - 15 * s**4 + 6 * s**5)


#: Rest pose of each arm [joint1..joint6] (rad); its gripper is closed (at its lower limit) at rest.
HOME = np.array([0.0, 1.2, -1.2, 0.0, 0.3, 0.0])
#: (joint2, joint3) of a reach and height with the wrist pitched down (joint5 1.0, the posture of top-down
#: grasps), from the forward kinematics of our PiPER-X model (sim_bridge's URDF, built from the DH facts in
#: shared/reference/piper_x_facts.md); the comment is the tool centre point's (forward, up) position from the
#: base in mm. "low" poses end 25-30 mm above the table the arm stands on: a pose below it drives the arm into
#: the table, the joints stall and the recorded actions (command minus measured) become the stall, not motion.
REACH = {
    "mid": (1.31, -0.90),        # (330, 150)
    "low": (1.71, -0.94),        # (330,  25) just above the table
    "high": (0.81, -1.02),       # (280, 360)
    "near_low": (1.32, -0.52),   # (210,  30)
    "near_high": (0.47, -0.77),  # (210, 330)
    "far_low": (2.04, -1.42),    # (470,  30)
    "far_high": (1.47, -1.47),   # (450, 320)
}
#: joint1 of the workspace regions; positive turns towards the robot's left (for either arm).
YAW = {"left": 0.9, "center": 0.0, "right": -0.9}
#: Peak speeds of the minimum-jerk segments: arm joints 1-3, wrist joints 4-6 (rad/s) and gripper (m/s).
#: The recorded action is command minus measured position, i.e. mostly the tracking lag, which grows with
#: speed: these are set so the lags the routine records on the simulated arm span those of the task suite's
#: demonstrations (big joints ~0.05 rad, the light wrist joints that tasks flick faster, up to ~0.1 rad).
_JOINT_SPEED = 1.5
_WRIST_SPEED = 2.5  # with the 0.9x duration jitter still under the 0.1 rad per 30 Hz step limit
_GRIPPER_SPEED = 0.1
#: Mirror of an arm pose across the robot's midplane (joint1, joint4 and joint6 change sign).
_MIRROR = np.array([-1.0, 1.0, 1.0, -1.0, 1.0, -1.0])


def _pose(region: str | float, reach: str, j4: float = 0.0, j5: float = 1.0, j6: float = 0.0) -> np.ndarray:
    yaw = YAW[region] if isinstance(region, str) else float(region)
    j2, j3 = REACH[reach]
    return np.array([yaw, j2, j3, j4, j5, j6])


@dataclass(frozen=True)
class ChecklistTag:
    """A checklist item a trajectory covers, from `start_s` to `end_s` (seconds since its start).
    The item is done at `end_s`: that is when a scripted operator marks it."""

    item: str
    start_s: float
    end_s: float


@dataclass(frozen=True, eq=False)
class CalibrationTrajectory:
    """One calibration trajectory: joint-position commands (T, dim) at `rate_hz`, in the embodiment's order."""

    index: int
    name: str
    coordination: str  # "single_arm" (the inactive arm still at home, gripper closed) or "bimanual"
    positions: np.ndarray
    rate_hz: float
    tags: tuple[ChecklistTag, ...]
    names: tuple[str, ...]
    description: str = ""

    @property
    def single_arm(self) -> bool:
        return self.coordination == "single_arm"

    @property
    def times(self) -> np.ndarray:
        return np.arange(len(self.positions)) / self.rate_hz

    @property
    def duration_s(self) -> float:
        return (len(self.positions) - 1) / self.rate_hz

    @property
    def items(self) -> tuple[str, ...]:
        """The checklist items covered, each once, in the order they are done."""
        out: list[str] = []
        for tag in sorted(self.tags, key=lambda t: (t.end_s, t.start_s)):
            if tag.item not in out:
                out.append(tag.item)
        return tuple(out)

    def metadata(self) -> dict[str, Any]:
        return {"trajectory": self.index, "name": self.name, "coordination": self.coordination,
                "checklist": list(self.items), "duration_s": self.duration_s}


class _Script:
    """Builds one trajectory from moves between poses; every move is a minimum-jerk segment."""

    def __init__(self, embodiment: Embodiment, rng: np.random.Generator, *, rate_hz: float, duration_scale: float,
                 margin: float, jitter: float) -> None:
        self.emb = embodiment
        self.rng = rng
        self.rate = rate_hz
        self.scale = duration_scale
        self.jitter = jitter
        self.grip = embodiment.gripper_mask
        lower, upper = embodiment.lower_limits, embodiment.upper_limits
        self.lo = np.where(self.grip, lower, lower + margin)
        self.hi = np.where(self.grip, upper, upper - margin)
        if np.any(self.lo >= self.hi):
            raise CalibrationError(f"margin {margin} leaves no room inside the joint limits of {embodiment.name}")
        self.closed = float(embodiment.joint_limits[embodiment.gripper_joint][0])
        self.open = float(embodiment.joint_limits[embodiment.gripper_joint][1])
        self.width = len(embodiment.arm_joint_names)
        self.joint_cols = {arm: np.arange(embodiment.arm_slice(arm).start, embodiment.arm_slice(arm).stop)[~self.grip[embodiment.arm_slice(arm)]]
                           for arm in embodiment.arms}
        self.speed = np.full(embodiment.dim, _JOINT_SPEED)
        for arm in embodiment.arms:
            self.speed[self.joint_cols[arm][3:]] = _WRIST_SPEED
        self.grip_col = {arm: embodiment.arm_slice(arm).start + embodiment.arm_joint_names.index(embodiment.gripper_joint)
                         for arm in embodiment.arms}
        home = np.zeros(embodiment.dim)
        for arm in embodiment.arms:
            home[self.joint_cols[arm]] = HOME
            home[self.grip_col[arm]] = self.closed
        self.q = home
        self.rows: list[np.ndarray] = [home[None, :]]
        self.steps = 0
        self.tags: list[ChecklistTag] = []

    def grip_at(self, share: float) -> float:
        return self.closed + share * (self.open - self.closed)

    def move(self, *, right: np.ndarray | None = None, left: np.ndarray | None = None,
             right_grip: float | None = None, left_grip: float | None = None,
             items: Iterable[str] = (), dwell_s: float = 0.0, exact: bool = False) -> None:
        """Move to the given arm poses (the rest stays); `items` are covered by this move."""
        target = self.q.copy()
        for arm, pose in (("right", right), ("left", left)):
            if pose is not None:
                noise = 0.0 if exact else self.rng.uniform(-self.jitter, self.jitter, len(pose))
                target[self.joint_cols[arm]] = np.asarray(pose, dtype=np.float64) + noise
        for arm, grip in (("right", right_grip), ("left", left_grip)):
            if grip is not None:
                target[self.grip_col[arm]] = grip
        target = np.clip(target, self.lo, self.hi)
        delta = np.abs(target - self.q)
        seconds = max(0.5, 1.875 * float((delta / self.speed)[~self.grip].max()),
                      1.875 * float(delta[self.grip].max()) / _GRIPPER_SPEED)
        seconds *= self.rng.uniform(0.9, 1.15) * self.scale
        steps = max(1, int(round(seconds * self.rate)))
        start = self.steps
        self.rows.append(min_jerk(self.q, target, steps))
        self.q = target
        self.steps += steps
        if dwell_s > 0:
            hold = max(1, int(round(dwell_s * self.scale * self.rate)))
            self.rows.append(np.repeat(target[None, :], hold, axis=0))
            self.steps += hold
        for item in items:
            self.tags.append(ChecklistTag(item, start / self.rate, self.steps / self.rate))

    def home(self, items: Iterable[str] = ()) -> None:
        self.move(right=HOME, left=HOME, right_grip=self.closed, left_grip=self.closed, items=items, exact=True)

    def finish(self, index: int, name: str, coordination: str, coordination_item: str | None,
               description: str) -> CalibrationTrajectory:
        """`coordination_item`, when given, is covered by the whole trajectory (done at its end)."""
        positions = np.concatenate(self.rows)
        duration = (len(positions) - 1) / self.rate
        tags = tuple(self.tags) + ((ChecklistTag(coordination_item, 0.0, duration),) if coordination_item else ())
        return CalibrationTrajectory(index, name, coordination, positions, self.rate, tags, self.emb.names, description)


def _t0_pick_place_center(s: _Script) -> None:
    """Single arm: reach the centre, grasp at table height, lift, place further out, retreat."""
    s.move(right=_pose("center", "mid"), right_grip=s.open, items=("reach", "region_center"))
    s.move(right=_pose("center", "low"), items=("direction_vertical", "height_low"))
    s.move(right_grip=s.closed, dwell_s=0.3, items=("grasp", "gripper_open_close"))
    s.move(right=_pose("center", "high"), items=("pick", "height_high"))
    s.move(right=_pose(0.3, "far_low"), items=("region_far",))
    s.move(right_grip=s.open, dwell_s=0.3, items=("place",))
    s.move(right=_pose(0.3, "mid"))
    s.home()


def _t1_sweep_push(s: _Script) -> None:
    """Single arm: close the gripper on the right of the table, sweep it to the left, then push forward from near to far."""
    s.move(right=_pose("right", "mid"), right_grip=s.open, items=("reach", "region_right"))
    s.move(right=_pose("right", "low"), items=("height_low",))
    s.move(right_grip=s.closed, dwell_s=0.2, items=("grasp",))
    s.move(right=_pose("left", "low"), items=("push", "direction_lateral", "region_left"))
    s.move(right=_pose("left", "mid"))
    s.move(right=_pose(0.2, "near_low"), items=("region_near",))
    s.move(right=_pose(0.2, "far_low"), items=("push", "direction_forward_back", "region_far"))
    s.move(right=_pose(0.2, "mid"))
    s.home()


def _t2_wrist_workout(s: _Script) -> None:
    """Single arm: forearm roll, wrist pitch and wrist roll over most of their ranges; a partial grip; rotate."""
    s.move(right=_pose("center", "mid"), items=("reach",))
    s.move(right=_pose("center", "mid", j4=1.35))
    s.move(right=_pose("center", "mid", j4=-1.35), items=("forearm_roll",))
    s.move(right=_pose("center", "mid", j5=-1.3))
    s.move(right=_pose("center", "mid", j5=1.35), items=("wrist_pitch",))
    s.move(right=_pose("center", "mid", j6=1.85))
    s.move(right=_pose("center", "mid", j6=-1.85), items=("wrist_roll",))
    s.move(right=_pose("center", "low"), right_grip=s.grip_at(0.5), dwell_s=0.4, items=("gripper_partial",))
    s.move(right_grip=s.closed, dwell_s=0.2, items=("grasp",))
    s.move(right=_pose("center", "low", j6=1.5), items=("rotate",))
    s.move(right=_pose("center", "low", j6=-0.5))
    s.move(right_grip=s.open)
    s.home()


def _t3_mirror_lift(s: _Script) -> None:
    """Both arms mirrored: reach, grasp at table height, lift together, set down apart."""
    right = _pose(0.35, "mid")
    s.move(right=right, left=right * _MIRROR, right_grip=s.open, left_grip=s.open, items=("reach",))
    s.move(right=_pose(0.35, "low"), left=_pose(0.35, "low") * _MIRROR, items=("height_low",))
    s.move(right_grip=s.closed, left_grip=s.closed, dwell_s=0.3, items=("grasp",))
    s.move(right=_pose(0.35, "near_high"), left=_pose(0.35, "near_high") * _MIRROR, items=("pick", "direction_vertical", "height_high"))
    s.move(right=_pose(-0.2, "low"), left=_pose(-0.2, "low") * _MIRROR)
    s.move(right_grip=s.open, left_grip=s.open, dwell_s=0.3, items=("place",))
    # both arms push out together: the left arm's elbow (joint3) gets the reach motions the right arm has alone
    s.move(right=_pose(0.2, "near_low"), left=_pose(0.2, "near_low") * _MIRROR, right_grip=s.closed, left_grip=s.closed)
    s.move(right=_pose(0.2, "far_low"), left=_pose(0.2, "far_low") * _MIRROR, items=("push", "direction_forward_back"))
    s.move(right=_pose(0.2, "near_low"), left=_pose(0.2, "near_low") * _MIRROR)
    s.home()


def _t4_hold_and_work(s: _Script) -> None:
    """One arm holds, the other works: the left grasps and stays; the right grasps, rotates and pushes."""
    s.move(left=_pose(-0.3, "low"), left_grip=s.open)
    s.move(left_grip=s.closed, dwell_s=0.3, items=("grasp",))
    s.move(right=_pose("center", "mid"), right_grip=s.open, items=("reach", "region_center"))
    s.move(right=_pose("center", "low"))
    s.move(right_grip=s.closed, dwell_s=0.2)
    s.move(right=_pose("center", "low", j6=-1.6), items=("rotate", "wrist_roll"))
    s.move(right=_pose(-0.3, "near_low"))
    s.move(right=_pose(-0.3, "far_low"), items=("push", "direction_forward_back"))
    s.move(left_grip=s.open)
    s.home()


def _t5_handover(s: _Script) -> None:
    """Handover: the right arm picks on the right and brings it up to the centre, the left takes it and places
    it on the left."""
    s.move(right=_pose("right", "mid"), right_grip=s.open, items=("reach", "region_right"))
    s.move(right=_pose("right", "low"))
    s.move(right_grip=s.closed, dwell_s=0.3, items=("grasp", "gripper_open_close"))
    s.move(right=_pose(0.45, "near_high"), items=("pick", "direction_lateral", "height_high"))
    s.move(left=_pose(-0.45, "near_high"), left_grip=s.open)
    s.move(left_grip=s.closed, dwell_s=0.2)
    s.move(right_grip=s.open, items=("bimanual_handover",))
    s.move(right=HOME, right_grip=s.closed, exact=True)
    s.move(left=_pose(-0.45, "near_high", j6=-1.5), items=("rotate",))  # the left wrist turns what it took
    s.move(left=_pose(-0.45, "near_high", j6=1.2))
    s.move(left=_pose("left", "low"), items=("region_left",))
    s.move(left_grip=s.open, dwell_s=0.3, items=("place",))
    s.home()


def _t6_reach_envelope(s: _Script) -> None:
    """Single arm: the reach envelope (far/near, high/low), with a pick and place and partial grips."""
    s.move(right=_pose(-0.4, "far_high"), right_grip=s.open, items=("reach", "region_far", "height_high"))
    s.move(right=_pose(-0.4, "far_low"), items=("direction_vertical", "height_low"))
    s.move(right=_pose(-0.4, "near_low"), items=("direction_forward_back", "region_near"))
    s.move(right_grip=s.closed, dwell_s=0.2, items=("grasp",))
    s.move(right=_pose(-0.4, "near_high"), items=("pick",))
    s.move(right=_pose(0.4, "far_low"), items=("direction_lateral",))
    s.move(right_grip=s.grip_at(0.3), dwell_s=0.3)
    s.move(right_grip=s.grip_at(0.7), dwell_s=0.3, items=("place", "gripper_partial"))
    s.move(right=_pose(0.4, "mid"), right_grip=s.open)
    s.home()


def _t7_mirror_wrists(s: _Script) -> None:
    """Both arms mirrored: forearm and wrist motions, a two-handed rotate, then a sweep across the workspace."""
    right = _pose(0.3, "mid")
    s.move(right=right, left=right * _MIRROR, items=("reach",))
    s.move(right=_pose(0.3, "mid", j4=1.2), left=_pose(0.3, "mid", j4=1.2) * _MIRROR)
    s.move(right=_pose(0.3, "mid", j4=-1.2), left=_pose(0.3, "mid", j4=-1.2) * _MIRROR, items=("forearm_roll",))
    s.move(right=_pose(0.3, "mid", j5=-1.2), left=_pose(0.3, "mid", j5=-1.2) * _MIRROR)
    s.move(right=_pose(0.3, "mid", j5=1.3), left=_pose(0.3, "mid", j5=1.3) * _MIRROR, items=("wrist_pitch",))
    s.move(right=_pose(0.3, "low"), left=_pose(0.3, "low") * _MIRROR, right_grip=s.open, left_grip=s.open)
    s.move(right_grip=s.closed, left_grip=s.closed, dwell_s=0.2, items=("grasp", "gripper_open_close"))
    s.move(right=_pose(0.3, "low", j6=1.7), left=_pose(0.3, "low", j6=1.7) * _MIRROR, items=("rotate", "wrist_roll"))
    s.move(right=_pose(0.3, "low", j6=-1.2), left=_pose(0.3, "low", j6=-1.2) * _MIRROR)
    s.move(right=_pose(0.3, "low", j6=0.8), left=_pose(0.3, "low", j6=0.8) * _MIRROR)
    s.move(right=_pose("left", "mid"), left=_pose("left", "mid"))  # both towards the robot's left
    s.move(right=_pose("right", "mid"), left=_pose("right", "mid"), items=("direction_lateral", "region_left", "region_right"))
    s.home()


#: (name, coordination, coordination item, builder) of the 8 trajectories, in order.
_ROUTINE = (
    ("pick_place_center", "single_arm", "single_arm", _t0_pick_place_center),
    ("sweep_push", "single_arm", "single_arm", _t1_sweep_push),
    ("wrist_workout", "single_arm", "single_arm", _t2_wrist_workout),
    ("mirror_lift", "bimanual", "bimanual_symmetric", _t3_mirror_lift),
    ("hold_and_work", "bimanual", "bimanual_asymmetric", _t4_hold_and_work),
    ("handover", "bimanual", None, _t5_handover),
    ("reach_envelope", "single_arm", "single_arm", _t6_reach_envelope),
    ("mirror_wrists", "bimanual", "bimanual_symmetric", _t7_mirror_wrists),
)


def calibration_routine(
    embodiment: Embodiment,
    seed: int = 0,
    *,
    duration_scale: float = 1.0,
    rate_hz: float | None = None,
    margin: float = 0.1,
    jitter: float = 0.05,
) -> tuple[CalibrationTrajectory, ...]:
    """The 8 scripted calibration trajectories. Deterministic: the same arguments give the same numbers.

    Every trajectory starts and ends with both arms at `HOME`, grippers closed; single-arm ones move only the
    embodiment's `single_arm_active` arm. Joint targets stay `margin` (rad) inside the limits, grippers use their
    full stroke. `seed` varies the poses (uniform jitter of +-`jitter` rad) and the segment durations;
    `duration_scale` stretches (> 1) or shortens (< 1) every segment, e.g. for a quick test run.
    """
    rate = float(embodiment.action_rate_hz if rate_hz is None else rate_hz)
    if not (math.isfinite(duration_scale) and duration_scale > 0):
        raise CalibrationError(f"duration_scale must be a positive number, got {duration_scale!r}")
    if not (math.isfinite(rate) and rate > 0):
        raise CalibrationError(f"rate_hz must be a positive number, got {rate!r}")
    if set(embodiment.arms) != {"left", "right"} or embodiment.single_arm_active != "right":
        raise CalibrationError(f"the scripted routine is written for a left/right bimanual robot with the right arm "
                               f"active in single-arm tasks; {embodiment.name} has arms {list(embodiment.arms)}")
    out = []
    for index, (name, coordination, item, build) in enumerate(_ROUTINE):
        script = _Script(embodiment, np.random.default_rng([seed, 2000 + index]), rate_hz=rate,
                         duration_scale=duration_scale, margin=margin, jitter=jitter)
        build(script)
        out.append(script.finish(index, name, coordination, item, (build.__doc__ or "").strip()))
    return tuple(out)


def routine_coverage(trajectories: Sequence[CalibrationTrajectory], checklist: Checklist) -> ChecklistProgress:
    """The checklist progress the trajectories would make if each were marked at its tags."""
    progress = checklist.progress()
    for traj in trajectories:
        for tag in traj.tags:
            progress.mark(tag.item, traj.index, tag.end_s)
    return progress

