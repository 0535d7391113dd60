"""Whether a calibration recording shows the motion the operator commanded, or the lag of the robot behind it.

The recorded action is command minus measured position. When the measurements fall behind the commands (a
simulation that cannot keep up with wall-clock commands on a busy machine, a slow driver, a starved control loop),
each action sums several periods of commanded motion and q(C) comes out too wide: the task's motion is then
squeezed into a sliver of [-1, 1]. A busy 2-core machine did exactly that to the live demo (action widths 3-10x
those of an idle run) and nothing warned. Two clocks in the recording tell: the commands' stamps (teleop's clock)
and the joint states' stamps (the robot's). While the robot keeps up, its time advances with the commands'.

A HybridAction's stamp is when the position it is a delta against was measured (teleop stamps it so), and
actions come one per control period (the embodiment's action rate): over windows of WINDOW_S of actions,
`progress` = robot time advanced (the stamps) / command time advanced (actions x period). An action in a window
with progress below MIN_PROGRESS, or one received while the robot stopped reporting (the joint states received
just before and just after it lie more than STALE_PERIODS command periods apart on the robot's clock), is
*lagged*. Both judge the robot on its own stamps, never on when the recorder happened to receive a message: a
recorder that falls behind and catches up (a starved calibrate node, a lockstep simulation running faster than
real time) is not mistaken for a robot that lags. A recorder whose actions are stamped on another clock (its
own wall time) keeps progress near 1 and so is judged on stalls alone. q01/q99 rest on the outer 1% of the samples on each
side, so a session where more than MAX_LAGGED_SHARE (half of that) of the actions are lagged may have its frozen
interval set by lag: the freeze refuses it unless forced. What is only reported: the share of each joint's actions
beyond the embodiment's per-step limit, each arm's joint-state rate and its longest gap.

Pure numpy: the calibrate node feeds it live (diagnostics), and `bag_quality` feeds it a recorded trajectory (the
freeze), so both judge the same way.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.embodiment import Embodiment

__all__ = ["TrackingQuality", "QualityReport", "session_problems", "bag_quality", "WINDOW_S", "MIN_PROGRESS", "STALE_PERIODS", "MAX_LAGGED_SHARE"]

#: command time per progress window (s)
WINDOW_S = 1.0
#: a window whose robot time advanced less than this share of its command time is lagged
MIN_PROGRESS = 0.8
#: an action whose latest joint state arrived more than this many command periods before it is lagged
STALE_PERIODS = 3.0
#: the largest share of lagged actions a freeze accepts (half the 1% that q01 and q99 each rest on)
MAX_LAGGED_SHARE = 0.005


@dataclass(frozen=True)
class QualityReport:
    """What TrackingQuality measured. `progress`: the lowest window's robot/command time ratio (nan: no window);
    `lagged`: actions judged lagged of `actions`; `beyond_step`: per joint dimension name, the share of its actions
    beyond the per-step limit (only those above 0); `state_rate_hz` / `max_state_gap_s`: per arm, on the states'
    stamps; `unjudged`: why lag could not be judged (e.g. actions without stamps), else ''."""

    actions: int
    lagged: int
    progress: float
    beyond_step: dict[str, float]
    state_rate_hz: dict[str, float]
    max_state_gap_s: dict[str, float]
    unjudged: str = ""

    @property
    def lagged_share(self) -> float:
        return self.lagged / self.actions if self.actions else 0.0

    def summary(self) -> dict[str, Any]:
        """A JSON-ready summary (stats provenance, bag metadata, diagnostics)."""
        return {"actions": self.actions, "lagged_actions": self.lagged, "lagged_share": round(self.lagged_share, 6),
                "lowest_progress": None if np.isnan(self.progress) else round(self.progress, 4),
                "beyond_step_share": {k: round(v, 6) for k, v in self.beyond_step.items()},
                "state_rate_hz": {k: round(v, 2) for k, v in self.state_rate_hz.items()},
                "max_state_gap_s": {k: round(v, 4) for k, v in self.max_state_gap_s.items()},
                **({"unjudged": self.unjudged} if self.unjudged else {})}

    def line(self) -> str:
        """One line for a person."""
        if self.unjudged:
            return f"lag not judged: {self.unjudged}"
        progress = "n/a" if np.isnan(self.progress) else f"{self.progress:.2f}"
        return (f"{self.lagged}/{self.actions} actions lagged ({self.lagged_share:.1%}); lowest robot/command time "
                f"progress {progress}")


@dataclass
class TrackingQuality:
    """Accumulates a recording's actions and joint states, in the order they were received, with their stamps."""

    embodiment: Embodiment
    # the order of arrival over both streams (all that is used of when a message came), then per action (order,
    # stamp) and its values, per arm per joint state (order, stamp)
    _order: int = 0
    _actions: list[tuple[int, float]] = field(default_factory=list)
    _action_values: list[np.ndarray] = field(default_factory=list)
    _states: dict[str, list[tuple[int, float]]] = field(default_factory=dict)

    def add_action(self, stamp_s: float, values: np.ndarray) -> None:
        """The next action received, with its stamp (s)."""
        self._order += 1
        self._actions.append((self._order, float(stamp_s)))
        self._action_values.append(np.asarray(values, dtype=np.float64))

    def add_state(self, arm: str, stamp_s: float) -> None:
        """The next joint state of `arm` received, with its stamp (s)."""
        self._order += 1
        self._states.setdefault(arm, []).append((self._order, float(stamp_s)))

    def report(self) -> QualityReport:
        emb = self.embodiment
        n = len(self._actions)
        rates, gaps = self._state_timing()
        beyond = self._beyond_step()
        if n == 0:
            return QualityReport(0, 0, float("nan"), beyond, rates, gaps)
        actions = np.asarray(self._actions)
        order, stamps = actions[:, 0], actions[:, 1]
        period = 1.0 / emb.action_rate_hz
        lagged = np.zeros(n, dtype=bool)
        for arm in emb.arms:
            states = np.asarray(self._states.get(arm, np.zeros((0, 2))))
            if len(states) == 0:
                continue
            after = np.searchsorted(states[:, 0], order)  # the first state received after each action
            before = after - 1
            known = before >= 0
            # the robot stopped reporting: the states received around the action are far apart on its own clock
            # (judged on stamps, so a recorder that falls behind and catches up is not mistaken for the robot)
            between = known & (after < len(states))
            gap = np.zeros(n)
            gap[between] = states[after[between], 1] - states[before[between], 1]
            lagged |= gap > STALE_PERIODS * period
        if n < 2 or not np.all(np.diff(stamps) >= 0) or stamps[-1] - stamps[0] <= 0:
            why = "" if n < 2 else "the actions' stamps do not advance (zero or out of order)"
            return QualityReport(n, int(lagged.sum()), float("nan"), beyond, rates, gaps, why)
        # the robot's time (each action's stamp: when the position it is a delta against was measured) against the
        # commands' (one control period per action), window by window
        per_window = max(2, int(round(WINDOW_S / period)))
        lowest = float("nan")
        for first in range(0, n - 1, per_window):
            last = min(first + per_window, n - 1)
            if last - first < per_window // 2 and first > 0:
                continue  # a short tail: too little to judge
            progress = (stamps[last] - stamps[first]) / ((last - first) * period)
            lowest = progress if np.isnan(lowest) else min(lowest, progress)
            if progress < MIN_PROGRESS:  # the window's own actions (its last one opens the next window)
                lagged[first:last if last < n - 1 else n] = True
        return QualityReport(n, int(lagged.sum()), lowest, beyond, rates, gaps)

    def _beyond_step(self) -> dict[str, float]:
        if not self._action_values:
            return {}
        values = np.abs(np.stack(self._action_values))
        joints = self.embodiment.delta_joint_mask
        share = np.mean(values > self.embodiment.max_joint_delta_per_step + 1e-12, axis=0)
        return {name: float(share[d]) for d, name in enumerate(self.embodiment.names) if joints[d] and share[d] > 0}

    def _state_timing(self) -> tuple[dict[str, float], dict[str, float]]:
        rates, gaps = {}, {}
        for arm, rows in self._states.items():
            stamps = np.sort(np.asarray(rows, dtype=np.float64)[:, 1])
            span = stamps[-1] - stamps[0]
            rates[arm] = (len(stamps) - 1) / span if span > 0 else float("nan")
            gaps[arm] = float(np.max(np.diff(stamps))) if len(stamps) > 1 else float("nan")
        return rates, gaps


def session_problems(reports: dict[str, QualityReport]) -> list[str]:
    """Why a set of trajectories (name -> report) must not be frozen: too many lagged actions over all of them
    (naming the trajectories that have any); [] when they may."""
    total = sum(r.actions for r in reports.values())
    lagged = sum(r.lagged for r in reports.values())
    if total == 0 or lagged <= MAX_LAGGED_SHARE * total:
        return []
    worst = ", ".join(f"{name}: {r.line()}" for name, r in reports.items() if r.lagged)
    return [f"{lagged} of {total} actions ({lagged / total:.1%}) were recorded while the robot lagged behind the "
            f"commands (more than {MAX_LAGGED_SHARE:.1%} may set q01/q99): {worst}. Record again on a machine that "
            "keeps up (in simulation: sim_bridge lockstep:=true with teleop use_sim_time:=true), or freeze with "
            "force=true"]


def bag_quality(path: str | Path, embodiment: Embodiment) -> QualityReport:
    """The TrackingQuality of a recorded trajectory: its actions and joint states in log-time order (the order the
    recorder received them), with their header stamps."""
    from ..bagio.reader import decode, read_messages
    from ..bagio.samples import choose_topics
    from ..core.interfaces import joint_states_topic

    choice = choose_topics(path, embodiment)
    if choice.derived:  # actions made of driver commands afterwards: no action stream whose stamps could be judged
        return QualityReport(0, 0, float("nan"), {}, {}, {}, "no HybridAction actions (derived from joint commands)")
    arm_of = {f"/{joint_states_topic(arm)}": arm for arm in embodiment.arms}
    arm_of.update({joint_states_topic(arm): arm for arm in embodiment.arms})
    quality = TrackingQuality(embodiment)
    index = {name: d for d, name in enumerate(embodiment.names)}
    for raw in read_messages(path, list(choice.action_topics) + list(arm_of)):
        msg = decode(raw)
        stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if raw.topic in arm_of:
            quality.add_state(arm_of[raw.topic], stamp)
        elif hasattr(msg, "names") and hasattr(msg, "values"):
            values = np.zeros(len(embodiment.names))
            for name, value in zip(msg.names, msg.values):
                if name in index:
                    values[index[name]] = value
            quality.add_action(stamp, values)
    return quality.report()
