"""The embodiment: names and layout of the 14-D state and hybrid action, joint limits, single-arm mask.

The core does not read YAML (it depends on numpy only); `fan_ros.config.load_embodiment` reads
`config/embodiment/*.yaml` and hands the mapping to `Embodiment.from_mapping`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Mapping, Sequence

import numpy as np

from .errors import DimensionError, EmbodimentError, MissingKeyError

__all__ = ["Embodiment", "by_name"]


def by_name(names: Sequence[str], values: np.ndarray, order: Sequence[str], what: str) -> np.ndarray:
    """`values` (..., len(names)) with its last axis reordered to `order`, matched by name, never by position.

    A length mismatch, a name given twice (which of two `joint1` values is the joint?) or a name of `order` that
    `names` lacks is an error naming `what`.
    """
    names = list(names)
    values = np.asarray(values, dtype=np.float64)
    if values.ndim == 0 or len(names) != values.shape[-1]:
        raise DimensionError(f"{what}: {len(names)} names but {values.shape[-1] if values.ndim else 0} values")
    index = {n: i for i, n in enumerate(names)}
    if len(index) != len(names):
        twice = sorted({n for n in names if names.count(n) > 1})
        raise DimensionError(f"{what}: dimension name(s) {twice} given more than once (message has {names})")
    missing = [n for n in order if n not in index]
    if missing:
        raise MissingKeyError(f"{what}: dimension(s) {missing} missing (message has {names})")
    return values[..., [index[n] for n in order]]


@dataclass(frozen=True)
class Embodiment:
    """A multi-arm embodiment whose action is delta joints plus an absolute gripper target per arm."""

    name: str
    arms: tuple[str, ...]
    arm_joint_names: tuple[str, ...]
    gripper_joint: str
    joint_limits: Mapping[str, tuple[float, float]]
    max_joint_delta_per_step: float
    single_arm_active: str
    action_rate_hz: float

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], source: str = "<mapping>") -> "Embodiment":
        """Validate an embodiment definition; `source` names the file in error messages."""
        required = (
            "name", "arms", "arm_joint_names", "gripper_joint", "joint_limits",
            "max_joint_delta_per_step", "single_arm_active", "action_rate_hz",
        )
        if not isinstance(data, Mapping):
            raise EmbodimentError(f"{source}: an embodiment must be a mapping, got {type(data).__name__}")
        for key in required:
            if key not in data:
                raise MissingKeyError(f"{source}: embodiment key '{key}' is missing")
        arms = tuple(str(a) for a in data["arms"])
        joints = tuple(str(j) for j in data["arm_joint_names"])
        gripper = str(data["gripper_joint"])
        if len(set(arms)) != len(arms) or not arms:
            raise EmbodimentError(f"{source}: 'arms' must be non-empty and unique, got {list(arms)}")
        if len(set(joints)) != len(joints) or gripper not in joints:
            raise EmbodimentError(
                f"{source}: 'arm_joint_names' must be unique and contain the gripper '{gripper}', got {list(joints)}"
            )
        limits: dict[str, tuple[float, float]] = {}
        for joint in joints:
            if joint not in data["joint_limits"]:
                raise MissingKeyError(f"{source}: joint_limits has no entry for '{joint}'")
            pair = data["joint_limits"][joint]
            if len(pair) != 2 or not float(pair[0]) < float(pair[1]):
                raise EmbodimentError(f"{source}: joint_limits['{joint}'] must be [lower, upper] with lower < upper")
            limits[joint] = (float(pair[0]), float(pair[1]))
        active = str(data["single_arm_active"])
        if active not in arms:
            raise EmbodimentError(f"{source}: single_arm_active '{active}' is not one of the arms {list(arms)}")
        max_delta = float(data["max_joint_delta_per_step"])
        rate = float(data["action_rate_hz"])
        if not (max_delta > 0 and rate > 0):
            raise EmbodimentError(f"{source}: max_joint_delta_per_step and action_rate_hz must be positive")
        return cls(str(data["name"]), arms, joints, gripper, limits, max_delta, active, rate)

    # -- layout -------------------------------------------------------------------------------------------
    @property
    def names(self) -> tuple[str, ...]:
        """Dimension names of state and action alike: `left_joint1` .. `right_gripper`."""
        return tuple(f"{arm}_{joint}" for arm in self.arms for joint in self.arm_joint_names)

    @property
    def dim(self) -> int:
        return len(self.arms) * len(self.arm_joint_names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise MissingKeyError(f"'{name}' is not a dimension of embodiment {self.name} ({', '.join(self.names)})") from None

    def arm_slice(self, arm: str) -> slice:
        """The dims of one arm, in the 14-D layout."""
        if arm not in self.arms:
            raise MissingKeyError(f"'{arm}' is not an arm of embodiment {self.name} ({', '.join(self.arms)})")
        width = len(self.arm_joint_names)
        start = self.arms.index(arm) * width
        return slice(start, start + width)

    @property
    def gripper_mask(self) -> np.ndarray:
        """True where a dim is an absolute gripper target; False where it is a delta joint command."""
        return np.array([n.endswith("_" + self.gripper_joint) for n in self.names])

    @property
    def delta_joint_mask(self) -> np.ndarray:
        return ~self.gripper_mask

    @property
    def single_arm_mask(self) -> np.ndarray:
        """True on the dims that single-arm tasks use; the other arm's dims are clamped to zero."""
        mask = np.zeros(self.dim, dtype=bool)
        mask[self.arm_slice(self.single_arm_active)] = True
        return mask

    @property
    def lower_limits(self) -> np.ndarray:
        """Per-dim lower position limit of the state layout (rad, m)."""
        return np.array([self.joint_limits[j][0] for _ in self.arms for j in self.arm_joint_names])

    @property
    def upper_limits(self) -> np.ndarray:
        return np.array([self.joint_limits[j][1] for _ in self.arms for j in self.arm_joint_names])

    # -- checks and conversions ------------------------------------------------------------------------------
    def check_names(self, names: Sequence[str], what: str) -> None:
        """Raise unless `names` is exactly this embodiment's layout, in order."""
        if tuple(names) != self.names:
            missing = [n for n in self.names if n not in names]
            extra = [n for n in names if n not in self.names]
            raise DimensionError(
                f"{what}: names do not match embodiment {self.name}"
                + (f"; missing {missing}" if missing else "")
                + (f"; unexpected {extra}" if extra else "")
                + ("; same names in another order" if not missing and not extra else "")
            )

    def check_vector(self, values: np.ndarray, what: str) -> np.ndarray:
        arr = np.asarray(values, dtype=np.float64)
        if arr.ndim == 0 or arr.shape[-1] != self.dim:
            raise DimensionError(f"{what}: expected shape (..., {self.dim}), got {arr.shape}")
        return arr

    def hybrid_action(self, command: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """The hybrid action from a joint-position command and the measured joint position (both 14-D).

        Delta joints are `command - measured`; grippers are the commanded absolute opening.
        """
        command = self.check_vector(command, "command")
        measured = self.check_vector(measured, "measured state")
        return np.where(self.gripper_mask, command, command - measured)

    def joint_targets(self, action: np.ndarray, measured: np.ndarray) -> np.ndarray:
        """Inverse of `hybrid_action`: absolute joint-position targets from an action and the measured state."""
        action = self.check_vector(action, "action")
        measured = self.check_vector(measured, "measured state")
        return np.where(self.gripper_mask, action, measured + action)

    def within_limits(self, positions: np.ndarray) -> np.ndarray:
        """Joint positions and gripper openings (..., D) clamped to the limits (the driver's soft limits are not enough)."""
        return np.clip(self.check_vector(positions, "joint positions"), self.lower_limits, self.upper_limits)

    def clamp_single_arm(self, action: np.ndarray) -> np.ndarray:
        """Zero the inactive arm's dims, as the paper does for single-arm tasks."""
        action = self.check_vector(action, "action")
        return np.where(self.single_arm_mask, action, 0.0)
