"""A rollout's joint plot from its bags: per arm and joint, the commanded against the measured position, and per
dimension the policy's normalized actions against the [-1, 1] band the statistics map the calibration set to.

Series are found by topic suffix (`<arm>/joint_states_single`, `<arm>/joint_ctrl_single`, `fan/action_normalized`),
so namespaced recordings work; each series comes from the first of the given bags that holds it (the policy's
and the bridge's bags both record joint states). Positions are mapped by joint name, never by position.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from ..bagio.errors import BagError
from ..bagio.reader import bag_info, decode, read_messages
from ..config import load_embodiment
from ..core.interfaces import NORMALIZED_ACTION_TOPIC, joint_command_topic, joint_states_topic

__all__ = ["JointPlot", "load_series", "plot_rollout", "find_topic", "first_topic"]

ARMS = ("left", "right")
#: The driver's joint names, in the plot's column order.
JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "gripper")


@dataclass
class JointPlot:
    """What was drawn: the output file and, per series name, how many samples."""

    path: Path
    samples: dict[str, int] = field(default_factory=dict)


def find_topic(topics: Sequence[str], suffix: str, where: str) -> str | None:
    """The one topic ending in `suffix` (at a name boundary); None if none; several is an error."""
    matches = sorted(t for t in topics if t == suffix or t == "/" + suffix or t.endswith("/" + suffix))
    if len(matches) > 1:
        raise BagError(f"{where}: several topics end in {suffix}: {matches}; plot one namespace's bag at a time")
    return matches[0] if matches else None


def first_topic(bags: Sequence[Path], suffix: str) -> tuple[Path, str] | None:
    """(bag, topic) of the first of `bags` holding a topic ending in `suffix`; None if none does."""
    for bag in bags:
        topic = find_topic(list(bag_info(bag).topics), suffix, str(bag))
        if topic is not None:
            return bag, topic
    return None


def _read(bags: Sequence[Path], suffix: str) -> tuple[list, list[int]] | None:
    """(messages, log times) of the first bag holding a topic ending in `suffix`."""
    found = first_topic(bags, suffix)
    if found is None:
        return None
    messages, times = [], []
    for raw in read_messages(found[0], [found[1]]):
        messages.append(decode(raw))
        times.append(raw.log_time_ns)
    return messages, times


def _joint_rows(messages: list, where: str) -> np.ndarray:
    rows = np.full((len(messages), len(JOINTS)), np.nan)
    for i, msg in enumerate(messages):
        if len(msg.name) != len(msg.position):
            raise BagError(f"{where}: a JointState with {len(msg.name)} names and {len(msg.position)} positions")
        for name, value in zip(msg.name, msg.position):
            if name in JOINTS:
                rows[i, JOINTS.index(name)] = value
    return rows


def load_series(bags: Sequence[str | os.PathLike[str]]) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """{'<arm> measured' | '<arm> commanded': (log times ns, (T, 7)), 'normalized': (times, (T, 14))} of what
    the bags hold."""
    paths = [Path(b) for b in bags]
    embodiment = load_embodiment()
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for arm in ARMS:
        for label, suffix in (("measured", joint_states_topic(arm)), ("commanded", joint_command_topic(arm))):
            found = _read(paths, suffix)
            if found:
                out[f"{arm} {label}"] = (np.asarray(found[1], dtype=np.int64), _joint_rows(found[0], suffix))
    found = _read(paths, NORMALIZED_ACTION_TOPIC)
    if found:
        rows = np.full((len(found[0]), embodiment.dim), np.nan)
        for i, msg in enumerate(found[0]):
            for name, value in zip(msg.names, msg.values):
                if name in embodiment.names:
                    rows[i, embodiment.names.index(name)] = value
        out["normalized"] = (np.asarray(found[1], dtype=np.int64), rows)
    return out


def plot_rollout(bags: Sequence[str | os.PathLike[str]], output: str | os.PathLike[str], title: str = "") -> JointPlot:
    """Draw the bags' joint series into `output` (PNG): a row per arm of commanded vs measured joint positions,
    and, when the bags hold the policy's normalized actions, a row per arm of those against [-1, 1]."""
    import matplotlib

    matplotlib.use("Agg")  # no display needed
    import matplotlib.pyplot as plt

    series = load_series(bags)
    if not series:
        raise BagError(f"{', '.join(str(b) for b in bags)}: no joint states, joint commands or normalized actions "
                       "(fan/action_normalized) to plot")
    origin = min(int(t[0]) for t, _ in series.values() if len(t))
    arms = [a for a in ARMS if f"{a} measured" in series or f"{a} commanded" in series]
    rows = [("joints", a) for a in arms] + ([("normalized", a) for a in ARMS] if "normalized" in series else [])
    fig, axes = plt.subplots(len(rows), len(JOINTS), figsize=(3.0 * len(JOINTS), 2.3 * len(rows)), squeeze=False,
                             sharex=True)
    for r, (kind, arm) in enumerate(rows):
        for j, joint in enumerate(JOINTS):
            ax = axes[r, j]
            ax.tick_params(labelsize=7)
            if kind == "joints":
                for label, style in (("measured", dict(color="tab:blue", lw=1.2)),
                                     ("commanded", dict(color="tab:orange", lw=1.0, ls="--"))):
                    if f"{arm} {label}" in series:
                        times, values = series[f"{arm} {label}"]
                        ax.plot((times - origin) / 1e9, values[:, j], label=label, **style)
                ax.set_title(f"{arm} {joint} [{'m' if joint == 'gripper' else 'rad'}]", fontsize=8)
            else:
                times, values = series["normalized"]
                column = (0 if arm == "left" else len(JOINTS)) + j
                ax.axhspan(-1.0, 1.0, color="tab:green", alpha=0.12, lw=0)
                ax.plot((times - origin) / 1e9, values[:, column], color="tab:purple", lw=1.0,
                        label="normalized action (policy output)")
                what = "gripper target" if joint == "gripper" else f"delta {joint}\n(command - measured)"
                ax.set_title(f"{arm} {what}, normalized", fontsize=7)
            if r == len(rows) - 1:
                ax.set_xlabel("time [s]", fontsize=7)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    kinds = [k for k, _ in rows]
    if "normalized" in kinds:  # the normalized rows' line and the band, once in the legend
        import matplotlib.patches as patches

        more, names = axes[kinds.index("normalized"), 0].get_legend_handles_labels()
        handles += more + [patches.Patch(color="tab:green", alpha=0.12)]
        labels += names + ["[-1, 1]: where q(C) maps its 1st-99th percentiles"]
    if handles:
        fig.legend(handles, labels, loc="upper left", fontsize=8, ncol=2)
    fig.suptitle(title or "commanded vs measured joints; normalized actions against [-1, 1]", fontsize=10)
    fig.tight_layout(rect=(0, 0, 1, 0.93))
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(output, dpi=80)
    plt.close(fig)
    return JointPlot(output, {name: len(times) for name, (times, _) in series.items()})
