"""Layout conventions between FAN's 14-D vectors and another ecosystem's (openpi's ALOHA layout, ...).

Both sides order the 14 dims alike (`[left joint1..6, left gripper, right joint1..6, right gripper]`); what
differs is convention, and every difference is explicit here, loaded from a config file
(`config/openpi/*_layout.yaml`), never guessed. A layout has two parts:

The wire (what the robot and the server exchange, and what a training dataset in this layout holds):
- a sign per dimension (1 on every dim of the shipped layouts: standard ALOHA joints are measured like ours;
  openpi flips joints 2 and 3 itself, inside its server, when `adapt_to_pi`);
- the gripper: FAN uses the opening in metres (0 = closed, 0.07 = open on PiPER-X); ALOHA a normalized value,
  0 = closed .. 1 = open. The map is affine and applies to absolute values, which the gripper dims are in the
  state and in every action;
- `action_space`: 'delta' (FAN's hybrid action: joint deltas to the state measured when each step runs, absolute
  gripper) or 'absolute' (joint position targets, as ALOHA datasets and openpi's ALOHA servers hold them);
- camera names: our camera namespaces -> the peer's image keys (cam_head -> cam_high, ...).
So one per-dimension affine map `peer = scale * ours + offset` (offset 0 on joints) converts states and
actions both ways, exactly invertible.

The server's model view (`openpi`: the TrainConfig switches of LeRobotAlohaDataConfig, see
core.openpi_transforms): what openpi does to the wire values before it normalizes them. Its statistics are
those of the calibration samples carried through the wire map *and* these transforms (`model_samples`), which
are not all per-dimension affine (the state gripper's angular map, chunk-relative deltas), so they are
computed from samples, not mapped from q01/q99.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import DimensionError, LayoutError, MissingKeyError
from .openpi_transforms import OpenpiAloha, chunk_indices
from .statistics import KeyStats
from .stats_file import NormStats

__all__ = ["GripperMap", "PeerLayout", "LAYOUT_FORMAT", "ACTION_SPACES"]

LAYOUT_FORMAT = "fan_ros/peer_layout@2"
#: What the joint dims of an action mean on the wire (see the module docstring).
ACTION_SPACES = ("delta", "absolute")


@dataclass(frozen=True)
class GripperMap:
    """Gripper opening in metres <-> the peer's gripper value, affine on absolute values.

    kind 'identity': the peer uses metres too. kind 'linear': `open_m` maps to `open_value` and `closed_m`
    to `closed_value` (ALOHA's 0 = closed .. 1 = open: closed_m 0 -> 0, open_m 0.07 -> 1)."""

    kind: str = "identity"
    open_m: float = 0.07
    closed_m: float = 0.0
    open_value: float = 0.0
    closed_value: float = 1.0

    @property
    def scale(self) -> float:
        if self.kind == "identity":
            return 1.0
        return (self.closed_value - self.open_value) / (self.closed_m - self.open_m)

    @property
    def offset(self) -> float:
        if self.kind == "identity":
            return 0.0
        return self.open_value - self.scale * self.open_m

    def to_json(self) -> dict[str, Any]:
        if self.kind == "identity":
            return {"kind": "identity"}
        return {"kind": "linear", "open_m": self.open_m, "closed_m": self.closed_m,
                "open": self.open_value, "closed": self.closed_value}

    @classmethod
    def from_mapping(cls, data: Any, source: str) -> "GripperMap":
        if not isinstance(data, Mapping) or "kind" not in data:
            raise LayoutError(f"{source}: 'gripper' must be a mapping with a 'kind' (identity | linear)")
        kind = data["kind"]
        if kind == "identity":
            return cls("identity")
        if kind != "linear":
            raise LayoutError(f"{source}: gripper.kind must be 'identity' or 'linear', not {kind!r}")
        values = {}
        for key in ("open_m", "closed_m", "open", "closed"):
            if key not in data:
                raise LayoutError(f"{source}: gripper.{key} is missing (a linear gripper map needs open_m, closed_m, open, closed)")
            try:
                values[key] = float(data[key])
            except (TypeError, ValueError):
                raise LayoutError(f"{source}: gripper.{key} must be a number, not {data[key]!r}") from None
            if not np.isfinite(values[key]):
                raise LayoutError(f"{source}: gripper.{key} must be finite")
        if values["open_m"] == values["closed_m"] or values["open"] == values["closed"]:
            raise LayoutError(f"{source}: gripper open and closed must differ (open_m != closed_m, open != closed)")
        return cls("linear", values["open_m"], values["closed_m"], values["open"], values["closed"])


@dataclass(frozen=True)
class PeerLayout:
    """The conventions of one peer ecosystem, for the 14 dims `names` (grippers marked by `gripper_mask`)."""

    name: str
    names: tuple[str, ...]
    signs: np.ndarray  # (D,) +-1, 1 on gripper dims
    gripper_mask: np.ndarray  # (D,) bool
    gripper: GripperMap
    cameras: tuple[tuple[str, str], ...]  # (our camera namespace, peer image key)
    image_size: tuple[int, int] | None = None  # (height, width) the robot side resizes (with padding) to
    action_space: str = "delta"  # one of ACTION_SPACES
    openpi: OpenpiAloha = OpenpiAloha(adapt_to_pi=False, use_delta_joint_actions=False)

    def __post_init__(self) -> None:
        dim = len(self.names)
        signs = np.asarray(self.signs, dtype=np.float64)
        mask = np.asarray(self.gripper_mask, dtype=bool)
        if signs.shape != (dim,) or mask.shape != (dim,):
            raise DimensionError(f"layout {self.name}: signs and gripper_mask need {dim} entries, got {signs.shape}, {mask.shape}")
        if self.action_space not in ACTION_SPACES:
            raise LayoutError(f"layout {self.name}: action_space must be one of {ACTION_SPACES}, not {self.action_space!r}")
        if self.action_space == "delta" and self.openpi.use_delta_joint_actions:
            # openpi's DeltaActions takes the dataset's actions as absolute targets and subtracts the state
            raise LayoutError(f"layout {self.name}: openpi.use_delta_joint_actions needs action_space 'absolute' "
                              "(DeltaActions subtracts the state from absolute targets; these actions are deltas already)")
        scale = np.where(mask, self.gripper.scale, signs)
        offset = np.where(mask, self.gripper.offset, 0.0)
        for field, value in (("signs", signs), ("gripper_mask", mask), ("scale", scale), ("offset", offset)):
            value.setflags(write=False)
            object.__setattr__(self, field, value)
        object.__setattr__(self, "names", tuple(self.names))

    # -- construction ---------------------------------------------------------------------------------------
    @classmethod
    def from_mapping(cls, data: Any, names: Sequence[str], gripper_mask: np.ndarray, source: str) -> "PeerLayout":
        """Validate a layout config (see config/openpi/aloha_layout.yaml) for the embodiment's dims."""
        if not isinstance(data, Mapping):
            raise LayoutError(f"{source}: a layout must be a mapping")
        if data.get("format") == "fan_ros/peer_layout@1":
            raise LayoutError(f"{source}: format fan_ros/peer_layout@1 predates 'action_space' and 'openpi' (and its "
                              "aloha gripper map was reversed); write a fan_ros/peer_layout@2 file (see "
                              "config/openpi/aloha_layout.yaml)")
        if data.get("format") != LAYOUT_FORMAT:
            raise LayoutError(f"{source}: 'format' must be {LAYOUT_FORMAT!r}, not {data.get('format')!r}")
        for key in ("name", "signs", "gripper", "cameras", "action_space", "openpi"):
            if key not in data:
                raise MissingKeyError(f"{source}: layout key '{key}' is missing")
        names = tuple(names)
        mask = np.asarray(gripper_mask, dtype=bool)
        signs = data["signs"]
        if not isinstance(signs, Sequence) or len(signs) != len(names):
            raise LayoutError(f"{source}: 'signs' must list {len(names)} values ({names[0]} .. {names[-1]}), "
                              f"got {len(signs) if isinstance(signs, Sequence) else signs!r}")
        bad = [n for n, s in zip(names, signs) if s not in (1, -1)]
        if bad:
            raise LayoutError(f"{source}: 'signs' must be 1 or -1; not for {bad}")
        flipped_grippers = [n for n, s, g in zip(names, signs, mask) if g and s != 1]
        if flipped_grippers:
            raise LayoutError(f"{source}: signs of gripper dims {flipped_grippers} must be 1 (the 'gripper' map converts grippers)")
        cameras = data["cameras"]
        if not isinstance(cameras, Mapping) or not cameras:
            raise LayoutError(f"{source}: 'cameras' must map our camera namespaces to the peer's image keys")
        peer_keys = [str(v) for v in cameras.values()]
        if len(set(peer_keys)) != len(peer_keys):
            raise LayoutError(f"{source}: 'cameras' maps two cameras to one peer key: {peer_keys}")
        size = data.get("image_size")
        if size is not None:
            if not (isinstance(size, Sequence) and len(size) == 2 and all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in size)):
                raise LayoutError(f"{source}: 'image_size' must be [height, width] (positive integers) or null, not {size!r}")
            size = (int(size[0]), int(size[1]))
        if data["action_space"] not in ACTION_SPACES:
            raise LayoutError(f"{source}: 'action_space' must be one of {ACTION_SPACES}, not {data['action_space']!r}")
        openpi = data["openpi"]
        switches = ("adapt_to_pi", "use_delta_joint_actions")
        if not isinstance(openpi, Mapping) or set(openpi) != set(switches):
            raise LayoutError(f"{source}: 'openpi' must give exactly {list(switches)} (openpi's LeRobotAlohaDataConfig "
                              f"settings), got {openpi!r}")
        bad = [k for k in switches if not isinstance(openpi[k], bool)]
        if bad:
            raise LayoutError(f"{source}: openpi.{bad[0]} must be true or false, not {openpi[bad[0]]!r}")
        gripper = GripperMap.from_mapping(data["gripper"], source)  # its errors name the source already
        try:
            return cls(str(data["name"]), names, np.asarray(signs, dtype=np.float64), mask, gripper,
                       tuple((str(k), str(v)) for k, v in cameras.items()), size, str(data["action_space"]),
                       OpenpiAloha(**{k: openpi[k] for k in switches}))
        except LayoutError as exc:
            raise LayoutError(f"{source}: {exc}") from None

    @classmethod
    def identity(cls, names: Sequence[str], gripper_mask: np.ndarray, cameras: Mapping[str, str], name: str = "identity") -> "PeerLayout":
        return cls(name, tuple(names), np.ones(len(names)), np.asarray(gripper_mask, bool), GripperMap("identity"),
                   tuple(cameras.items()))

    def to_json(self) -> dict[str, Any]:
        return {
            "format": LAYOUT_FORMAT, "name": self.name, "signs": [int(s) for s in self.signs],
            "gripper": self.gripper.to_json(), "action_space": self.action_space,
            "openpi": {"adapt_to_pi": self.openpi.adapt_to_pi,
                       "use_delta_joint_actions": self.openpi.use_delta_joint_actions},
            "cameras": dict(self.cameras), "image_size": list(self.image_size) if self.image_size else None,
        }

    @property
    def fingerprint(self) -> str:
        """sha256 over what defines the conventions (signs, gripper map, action space, openpi's switches, camera
        keys), not the name."""
        body = {k: v for k, v in self.to_json().items() if k in ("signs", "gripper", "cameras", "action_space", "openpi")}
        body["dims"] = list(self.names)
        return "sha256:" + hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode()).hexdigest()

    @property
    def is_identity(self) -> bool:
        """The wire carries FAN's own numbers (no sign, no gripper map, FAN's hybrid actions)."""
        return bool(np.all(self.scale == 1.0) and np.all(self.offset == 0.0)) and self.action_space == "delta"

    @property
    def model_sees_fan_values(self) -> bool:
        """openpi's model sees exactly FAN's numbers, so the frozen file itself is its statistics."""
        return self.is_identity and not self.openpi.adapt_to_pi

    # -- conversions ----------------------------------------------------------------------------------------
    def _check(self, values: Any, what: str) -> np.ndarray:
        arr = np.asarray(values, dtype=np.float64)
        if arr.ndim == 0 or arr.shape[-1] != len(self.names):
            raise DimensionError(f"{what}: expected shape (..., {len(self.names)}), got {arr.shape}")
        return arr

    def to_peer(self, values: Any) -> np.ndarray:
        """Our state (..., 14) or hybrid action (..., 14) in the peer's conventions."""
        return self.scale * self._check(values, f"layout {self.name} input") + self.offset

    def from_peer(self, values: Any) -> np.ndarray:
        """The exact inverse of `to_peer`."""
        return (self._check(values, f"layout {self.name} peer input") - self.offset) / self.scale

    def wire_actions(self, actions: Any, states: Any) -> np.ndarray:
        """FAN hybrid actions (n, 14) with the state each was taken from (n, 14) -> this layout's wire actions
        (absolute targets `state + delta` on the joints when the action space is 'absolute')."""
        actions = self._check(actions, f"layout {self.name} actions")
        if self.action_space == "absolute":
            states = self._check(states, f"layout {self.name} states")
            if states.shape != actions.shape:
                raise DimensionError(f"layout {self.name}: {len(actions)} actions but {len(states)} states (one state per "
                                     "action: an absolute target is state + delta)")
            actions = np.where(self.gripper_mask, actions, states + actions)
        return self.to_peer(actions)

    def model_samples(self, states: Any, episodes: Sequence[tuple[Any, Any]], horizon: int) -> tuple[np.ndarray, np.ndarray]:
        """What an openpi model trained in this layout sees of a calibration set, before Normalize.

        `states` (m, 14): FAN state samples (those the frozen statistics were computed over); `episodes`: per
        episode, (the state at each action (n, 14), the FAN hybrid actions (n, 14)), one training frame per
        action. Returns (the states (m, 14), the action samples) through the wire map and openpi's transforms
        (core.openpi_transforms). With `use_delta_joint_actions` a chunk step's value depends on its offset k
        (`target[t + k] - state[t]`), so the samples are every frame's chunk of `horizon` steps (sum n*H, 14,
        the last action repeated at an episode's end as LeRobot pads); otherwise a step's value is its frame's
        own, and each frame counts once (sum n, 14), as in q(C). openpi's compute_norm_stats counts every frame
        H times plus the end padding (an episode's last action repeated): quantiles of that weighted set are
        other numbers (a review measured q99 of left_joint5 moving by 14.65 % of its width on the sample
        calibration), so its file is not FAN's frozen one, and this export does not reproduce it."""
        if not isinstance(horizon, int) or isinstance(horizon, bool) or horizon < 1:
            raise LayoutError(f"layout {self.name}: the action horizon must be a positive integer, not {horizon!r}")
        seen_states = self.openpi.state_in(self.to_peer(states))
        chunks = []
        for frame_states, actions in episodes:
            frame_states = self._check(frame_states, f"layout {self.name} episode states")
            actions = self._check(actions, f"layout {self.name} actions")
            # before wire_actions: an absolute layout adds the states to the actions, which numpy would broadcast
            if len(actions) != len(frame_states):
                raise DimensionError(f"layout {self.name}: an episode has {len(actions)} actions but {len(frame_states)} states")
            wire = self.wire_actions(actions, frame_states)
            steps = horizon if self.openpi.use_delta_joint_actions else 1
            chunk = wire[chunk_indices(len(wire), steps)]  # (n, steps, 14)
            chunks.append(self.openpi.actions_in(chunk, self.to_peer(frame_states)).reshape(-1, len(self.names)))
        if not chunks:
            raise DimensionError(f"layout {self.name}: no episodes to take action samples from")
        return seen_states, np.concatenate(chunks)

    def peer_key_stats(self, stats: KeyStats) -> KeyStats:
        """A key's statistics carried through the wire map (q01/q99 and min/max swap where the scale is
        negative): the wire's own encoding in normalization 'node' (core.wire), not what openpi normalizes with
        (that is `model_samples`' statistics)."""
        if tuple(stats.names) != self.names:
            raise DimensionError(f"layout {self.name}: statistics dims {list(stats.names)} differ from the layout's {list(self.names)}")
        a, b = self.scale, self.offset
        lo, hi = a * stats.q01 + b, a * stats.q99 + b
        mn, mx = a * stats.min + b, a * stats.max + b
        neg = a < 0
        return KeyStats(stats.names, np.where(neg, hi, lo), np.where(neg, lo, hi), a * stats.mean + b,
                        np.abs(a) * stats.std, np.where(neg, mx, mn), np.where(neg, mn, mx), stats.count)

    def peer_stats(self, stats: NormStats) -> NormStats:
        """The frozen statistics carried through the wire map (the same file when the layout is the identity)."""
        if self.action_space != "delta":
            raise LayoutError(f"layout {self.name}: absolute joint targets have no image of the frozen delta statistics")
        if self.is_identity:
            return stats
        return NormStats(self.peer_key_stats(stats.action), self.peer_key_stats(stats.state), stats.protocol,
                         {"derived_from": stats.fingerprint, "layout": self.name, "layout_fingerprint": self.fingerprint},
                         stats.eps)
