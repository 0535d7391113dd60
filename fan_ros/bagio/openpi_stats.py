"""The statistics an openpi model trained in a peer layout normalizes with: FAN's frozen coordinate system,
seen through the layout's wire map and openpi's input transforms.

openpi normalizes what its transforms made of the data (core.openpi_transforms), and some of those maps do not
carry percentiles over: the state gripper's angular map is nonlinear (numpy's linear percentiles interpolate
between order statistics, which a curved map bends), and the actions openpi sees are chunk-relative deltas
`target[t + k] - state[t]` or absolute targets `state + delta`, functions of two samples, not of one value. So the
statistics are computed again from the very samples the frozen file was computed from, read from its
calibration bags and checked to give back the frozen fingerprint: the same percentile definition over the
same data, in the space the model sees. That is FAN's coordinate system for the model, made where the model
looks at it.

Samples: the states are those of the frozen file (every state message, or the latest state at each action,
as its provenance says); every action of a bag is a training frame, with the latest state at or before it
as its observation (how `stats compute --state-at-actions` pairs them), one episode per bag or per
`fan/episode` marker; its chunk is the next `horizon` actions, the last one repeated at the episode's end
(LeRobot). The frames are the bags' action rate: a dataset trained on must be recorded at that rate for the
chunk to span the same time (the provenance records the rate).
"""

from __future__ import annotations

import os
from typing import Sequence

import numpy as np

from ..core.embodiment import Embodiment
from ..core.errors import ProtocolError, StatsFileError
from ..core.layout import PeerLayout
from ..core.statistics import compute_key_stats
from ..core.stats_file import NormStats, fingerprint_of
from .reader import bag_files
from .samples import episode_slices, extract_samples

__all__ = ["openpi_model_stats"]


def openpi_model_stats(stats: NormStats, layout: PeerLayout, calibration: Sequence[str | os.PathLike[str]],
                       embodiment: Embodiment, horizon: int) -> NormStats:
    """The statistics of what openpi's model sees (`layout.model_samples`) of the calibration set of `stats`.

    Raises StatsFileError when the bags do not give back the frozen statistics (not the calibration set the
    file was frozen from, or read with other topics)."""
    files = bag_files(calibration)
    sampling = stats.provenance.get("state_sampling", "every state message")
    if sampling not in ("every state message", "latest state at each action"):
        raise ProtocolError(f"the frozen statistics' states were sampled as {sampling!r}; the export reads bags "
                            "(every state message, or the latest state at each action)")
    states, actions, episodes, intervals = [], [], [], []
    for path in files:
        plain = extract_samples(path, embodiment, at_actions=sampling == "latest state at each action")
        paired = extract_samples(path, embodiment, at_actions=True)  # one state per action: its observation
        if len(paired.states) != len(paired.actions):
            raise ProtocolError(f"{path}: {len(paired.actions)} actions but {len(paired.states)} states at them")
        episodes += [(paired.states[lo:hi], paired.actions[lo:hi]) for lo, hi in episode_slices(paired)]
        actions.append(plain.actions)
        states.append(plain.states)
        intervals.append(np.diff(paired.action_times))
    all_states, all_actions = np.concatenate(states), np.concatenate(actions)
    names = embodiment.names
    recomputed = fingerprint_of(compute_key_stats(all_actions, names, "actions"),
                                compute_key_stats(all_states, names, "states"), stats.eps)
    if recomputed != stats.fingerprint:
        raise StatsFileError(
            f"--calibration {', '.join(str(c) for c in calibration)}: these bags give the statistics {recomputed}, not "
            f"the frozen {stats.fingerprint}; the export needs the very samples the file was frozen from (its "
            "provenance names its bags)")
    seen_states, seen_actions = layout.model_samples(all_states, episodes, horizon)
    step = np.concatenate(intervals)
    provenance = {
        "derived_from": stats.fingerprint, "layout": layout.name, "layout_fingerprint": layout.fingerprint,
        "openpi": layout.to_json()["openpi"], "action_space": layout.action_space, "action_horizon": horizon,
        "calibration_bags": [str(f) for f in files], "episodes": len(episodes),
        "frame_rate_hz": float(1e9 / np.median(step)) if step.size else None,
        "what": "exact statistics of the calibration samples as openpi's model sees them (wire map, then "
                "AlohaInputs and DeltaActions as configured), before Normalize",
    }
    return NormStats(compute_key_stats(seen_actions, names, "openpi actions"),
                     compute_key_stats(seen_states, names, "openpi states"), stats.protocol, provenance, stats.eps)
