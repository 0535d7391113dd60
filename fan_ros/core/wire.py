"""What crosses the wire between the robot (policy node) and a policy server speaking openpi's protocol.

The observation is openpi's ALOHA dict: `state` (14,), `images` {peer camera key: uint8 (3, H, W)}, `prompt`,
and `context` (context_dim,) float for a policy that sees context features (object and tool-centre-point poses,
the episode phase: fan_ros.policy.context), which the server's metadata `fan_context` then describes (key, width,
layout, objects, horizon); the context is the policy's own feature row, sent as is in both normalization modes.
The reply holds `actions` (H, 14). Both sides agree on three things, checked through the server's metadata:
- the layout (core.layout.PeerLayout): the wire is always in the peer's conventions;
- the action space (`fan_action_space`, the layout's `action_space`): 'delta' replies are FAN's hybrid actions
  (joint deltas to the state measured when each step runs); 'absolute' replies are joint position targets, as an
  openpi ALOHA server sends them (its AbsoluteActions adds the state back), and the robot turns each into a
  delta against the state it measures on the tick the step runs (`PolicyRuntime`). Reading one as the other is off by
  the whole joint position, so a server that does not state it is refused;
- who normalizes (`normalization`):
  * 'node': the robot normalizes the state and denormalizes the actions; the server's model sees and emits
    normalized values and the server applies no statistics (identity);
  * 'server': the wire carries physical values; the server normalizes with the frozen statistics.
  'node' carries the frozen FAN file through the wire map (PeerLayout.peer_stats) and needs delta actions
  (there are no frozen statistics of absolute targets); an openpi server normalizes itself ('server').

`OpenpiCodec` is used by both ends, mirror-symmetric: the robot encodes observations and decodes actions,
the server (`fan_ros serve`) decodes observations and encodes actions. Internally every chunk handed to the
robot's deploy pipeline is FAN-normalized in FAN's own layout, whatever the wire carried.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from .errors import ConfigurationError, DimensionError, MissingKeyError, NonFiniteError
from .layout import PeerLayout
from .normalizer import check_finite
from .stats_file import NormStats

__all__ = ["OpenpiCodec", "NORMALIZATION_MODES", "METADATA_KEYS", "CONTEXT_KEY", "check_server_metadata"]

NORMALIZATION_MODES = ("node", "server")

#: The keys of the server metadata FAN relies on (an openpi server gets them from its TrainConfig's
#: policy_metadata; `fan_ros serve` sends them itself).
METADATA_KEYS = {
    "fingerprint": "fan_stats_fingerprint",
    "normalization": "fan_normalization",
    "layout": "fan_layout",
    "layout_fingerprint": "fan_layout_fingerprint",
    "action_space": "fan_action_space",
    # what the policy's context features need ({"key", "dim", "layout", ...}), or None: it sees none
    "context": "fan_context",
}

#: The observation key of a policy's context features, a (context_dim,) row of real numbers.
CONTEXT_KEY = "context"


def check_server_metadata(metadata: Any, *, stats_fingerprint: str, normalization: str, layout: PeerLayout) -> str:
    """'' when a server with this metadata may drive the robot under these statistics, else why not.

    The stats fingerprint and the action space are required (a server that does not say under which
    statistics its model acts, or whether it replies deltas or absolute targets, is refused); normalization and
    layout, when the server states them, must equal ours."""
    if not isinstance(metadata, Mapping):
        return f"server metadata is not a mapping ({type(metadata).__name__})"
    served = metadata.get(METADATA_KEYS["fingerprint"])
    if not served:
        return (f"server metadata has no '{METADATA_KEYS['fingerprint']}': it does not say which statistics its model "
                "was trained under (openpi: set policy_metadata in the TrainConfig)")
    if served != stats_fingerprint:
        return f"server's model was trained under {served} but the statistics here are {stats_fingerprint}"
    key = METADATA_KEYS["action_space"]
    space = metadata.get(key)
    if space is None:
        return (f"server metadata has no '{key}': it does not say whether its actions are joint deltas or absolute "
                f"targets (this node's layout '{layout.name}' expects action_space '{layout.action_space}'; openpi: set "
                f"policy_metadata {{'{key}': ...}} in the TrainConfig)")
    if space != layout.action_space:
        return (f"server replies '{space}' joint actions ({key}) but this node's layout '{layout.name}' has "
                f"action_space '{layout.action_space}' (parameter layout); reading one as the other is off by the "
                "joint positions")
    mode = metadata.get(METADATA_KEYS["normalization"])
    if mode is not None and mode != normalization:
        return f"server normalizes in mode '{mode}' but this node is configured with normalization '{normalization}'"
    theirs = metadata.get(METADATA_KEYS["layout_fingerprint"])
    if theirs is not None and theirs != layout.fingerprint:
        return (f"server speaks layout '{metadata.get(METADATA_KEYS['layout'], '?')}' ({theirs}) but this node uses "
                f"'{layout.name}' ({layout.fingerprint})")
    return ""


def real_array(values: Any, what: str, count: int | None = None, unit: str = "values") -> np.ndarray:
    """`values` (a peer's list or array) as float64, refused with a DimensionError naming `what` (and the `count`
    `unit` expected, where there is one) unless it is a rectangular array of real numbers: a ragged list makes
    numpy raise ValueError, and bools, complex numbers, strings and objects would otherwise be cast silently (an
    object array's bytes read as pointers)."""
    expected = f"expected {count} {unit}" if count is not None else "expected a rectangular array of real numbers"
    try:
        raw = np.asarray(values)
    except (ValueError, TypeError) as exc:  # a ragged list: "inhomogeneous shape"
        raise DimensionError(f"{what}: {expected}, got {type(values).__name__} ({exc})") from None
    if raw.dtype.kind not in "iuf":
        if count is None:
            raise DimensionError(f"{what} has dtype {raw.dtype}; expected real numbers")
        raise DimensionError(f"{what}: expected {count} real numbers, got dtype {raw.dtype}")
    return raw.astype(np.float64)


class OpenpiCodec:
    """Observation/action conversion for one (statistics, layout, normalization) agreement.

    `stats` may be None only for normalization 'node' with an identity layout (nothing to convert).
    `context_dim` is the width of the context row the served policy needs (0: none), for the server's side."""

    def __init__(self, stats: NormStats | None, layout: PeerLayout, normalization: str, context_dim: int = 0) -> None:
        if normalization not in NORMALIZATION_MODES:
            raise ConfigurationError(f"normalization must be one of {NORMALIZATION_MODES}, not {normalization!r}")
        self.layout = layout
        self.normalization = normalization
        self.stats = stats
        self.passthrough = normalization == "node" and layout.is_identity
        if stats is None and not self.passthrough:
            raise ConfigurationError(f"statistics are needed for normalization '{normalization}' with layout '{layout.name}'")
        self.dim = len(layout.names)
        self.context_dim = int(context_dim)
        self.absolute = layout.action_space == "absolute"
        if self.absolute and normalization != "server":
            raise ConfigurationError(f"layout '{layout.name}' replies absolute joint targets: it needs normalization "
                                     "'server' (there are no frozen statistics of absolute targets to normalize them)")
        if stats is not None:
            self.fan_state = stats.normalizer("state", warn=False)
            self.fan_action = stats.normalizer("action", warn=False)
            if normalization == "node":  # the wire's normalized encoding (never with absolute targets, above)
                peer = layout.peer_stats(stats)
                self.peer_state = peer.normalizer("state", warn=False)
                self.peer_action = peer.normalizer("action", warn=False)

    @property
    def fingerprint(self) -> str | None:
        return None if self.stats is None else self.stats.fingerprint

    # -- robot side -----------------------------------------------------------------------------------------
    def encode_observation(self, state: np.ndarray, images: Mapping[str, np.ndarray], prompt: str,
                           context: np.ndarray | None = None) -> dict[str, Any]:
        """Physical state (14,) in FAN's layout, HWC uint8 images by our camera name and, for a server whose
        policy sees context features, its context row -> the wire dict."""
        if self.stats is None:
            raise ConfigurationError("the robot side needs the statistics to encode observations")
        state = self._vector(state, "state")
        if self.passthrough:
            wire = self.fan_state.normalize(state)
        else:
            wire = self.layout.to_peer(state)
            if self.normalization == "node":
                wire = self.peer_state.normalize(wire)
        out_images = {}
        for ours, peer in self.layout.cameras:
            if ours not in images:
                raise MissingKeyError(f"observation: no image from camera '{ours}' (the layout maps it to '{peer}')")
            image = np.asarray(images[ours])
            if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
                raise DimensionError(f"camera '{ours}': expected an (H, W, 3) uint8 image, got {image.shape} {image.dtype}")
            out_images[peer] = np.ascontiguousarray(image.transpose(2, 0, 1))
        out = {"state": np.asarray(wire, dtype=np.float64), "images": out_images, "prompt": str(prompt)}
        if context is not None:
            out[CONTEXT_KEY] = self._context(context, len(np.ravel(context)), "context")
        return out

    def decode_actions(self, reply: Any) -> np.ndarray:
        """The server's reply -> (H, 14) actions in FAN's layout: FAN-normalized (what the deploy pipeline takes),
        or with `absolute` the physical joint targets and gripper openings (made deltas tick by tick)."""
        if not isinstance(reply, Mapping) or "actions" not in reply:
            raise MissingKeyError(f"server reply has no 'actions' (keys: {sorted(reply) if isinstance(reply, Mapping) else type(reply).__name__})")
        actions = real_array(reply["actions"], "server reply 'actions'")
        if actions.ndim == 1:
            actions = actions[None, :]
        if actions.ndim != 2 or actions.shape[1] != self.dim or actions.shape[0] < 1:
            raise DimensionError(f"server reply 'actions' has shape {actions.shape}; expected (H, {self.dim})")
        if not np.all(np.isfinite(actions)):
            raise NonFiniteError("server reply 'actions' holds NaN or Inf")
        if self.passthrough:
            return actions
        physical = actions if self.normalization == "server" else self.peer_action.denormalize(actions)
        if self.absolute:
            return self.layout.from_peer(physical)
        return self.fan_action.normalize(self.layout.from_peer(physical))

    # -- server side ----------------------------------------------------------------------------------------
    def decode_observation(self, observation: Any) -> dict[str, Any]:
        """The wire dict -> what a fan_ros backend takes: 'state' FAN-normalized (14,), 'images' by our camera
        name (as sent, CHW uint8), 'prompt', 'context' (checked: `context_dim` finite real numbers, required when
        the policy sees context), and any other keys passed through unchanged."""
        if not isinstance(observation, Mapping):
            raise DimensionError(f"observation must be a mapping, got {type(observation).__name__}")
        if "state" not in observation:
            raise MissingKeyError(f"observation has no 'state' (keys: {sorted(observation)})")
        wire = self._vector(observation["state"], "observation 'state'")
        if self.passthrough:
            state = wire
        else:
            physical = wire if self.normalization == "server" else self.peer_state.denormalize(wire)
            state = self.fan_state.normalize(self.layout.from_peer(physical))
        by_peer = {peer: ours for ours, peer in self.layout.cameras}
        images = observation.get("images", {})
        if not isinstance(images, Mapping):
            raise DimensionError("observation 'images' must be a mapping of camera key -> image")
        out = {k: v for k, v in observation.items() if k not in ("state", "images")}
        if self.context_dim:
            if CONTEXT_KEY not in observation:
                raise MissingKeyError(
                    f"observation has no '{CONTEXT_KEY}' (keys: {sorted(observation)}): this policy needs "
                    f"{self.context_dim} context features (object and tool-centre-point poses, the episode phase), "
                    f"as the server's metadata '{METADATA_KEYS['context']}' describes")
            out[CONTEXT_KEY] = self._context(observation[CONTEXT_KEY], self.context_dim, f"observation '{CONTEXT_KEY}'")
        out["state"] = state
        out["images"] = {by_peer.get(str(k), str(k)): v for k, v in images.items()}
        return out

    def encode_actions(self, normalized: np.ndarray) -> dict[str, Any]:
        """A backend's (H, 14) FAN-normalized chunk -> the wire reply (delta action spaces only: a fan_ros
        model's joint deltas are to states measured later, which the server does not know)."""
        if self.absolute:
            raise ConfigurationError(f"layout '{self.layout.name}' replies absolute joint targets; a FAN chunk holds "
                                     "deltas to the states measured when each step runs, unknown here")
        chunk = np.asarray(normalized, dtype=np.float64)
        if chunk.ndim != 2 or chunk.shape[1] != self.dim:
            raise DimensionError(f"policy output has shape {chunk.shape}; expected (H, {self.dim})")
        check_finite(chunk, self.layout.names, "policy output")
        if self.passthrough:
            return {"actions": chunk}
        peer = self.layout.to_peer(self.fan_action.denormalize(chunk))
        return {"actions": peer if self.normalization == "server" else self.peer_action.normalize(peer)}

    @staticmethod
    def _context(values: Any, dim: int, what: str) -> np.ndarray:
        """A context row: `dim` finite real numbers, (dim,) or (1, dim), as (dim,) float64."""
        raw = real_array(values, what, dim, "context features")
        if raw.size != dim or (raw.ndim > 1 and raw.shape[0] != 1) or raw.ndim > 2:
            raise DimensionError(f"{what}: expected {dim} context features, got shape {raw.shape}")
        row = raw.astype(np.float64).reshape(-1)
        check_finite(row, [f"{CONTEXT_KEY}[{i}]" for i in range(dim)], what)
        return row

    def _vector(self, values: Any, what: str) -> np.ndarray:
        raw = real_array(values, what, self.dim)
        if raw.ndim > 1 or raw.size != self.dim:
            raise DimensionError(f"{what}: expected {self.dim} values, got shape {raw.shape}")
        arr = raw.reshape(-1)
        check_finite(arr, self.layout.names, what)
        return arr
