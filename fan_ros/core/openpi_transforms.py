"""What openpi's ALOHA pipeline does to states and actions between its dataset (or wire) and its model.

These are openpi's published definitions, restated here as facts (numbers and formulas, not its code), from
Physical-Intelligence/openpi at commit 15a9616:

- src/openpi/training/config.py, `LeRobotAlohaDataConfig`: the data transforms are `AlohaInputs(adapt_to_pi)`
  then, when `use_delta_joint_actions` (default True), `DeltaActions(make_bool_mask(6, -1, 6, -1))`; the
  outputs run in mirror order, `AbsoluteActions` (same mask) then `AlohaOutputs(adapt_to_pi)`. `adapt_to_pi`
  defaults to True. Normalize runs after the data transforms (policy_config.create_trained_policy; the
  statistics script scripts/compute_norm_stats.py sees the same repack + data transforms), so the statistics
  that normalize are those of the *transformed* values. `use_quantile_norm = model_type != PI0`: pi0 normalizes
  with mean/std, pi0.5 and pi0-FAST with `2 (x - q01) / (q99 - q01 + 1e-6) - 1` (transforms.Normalize).
- src/openpi/transforms.py: `make_bool_mask(6, -1, 6, -1)` is True on the six joints of each arm and False on
  the two grippers; `DeltaActions` subtracts the observation's state from every step of the action chunk on the
  True dims, `AbsoluteActions` adds it back. Both act in openpi's internal space (after AlohaInputs).
- src/openpi/policies/aloha_policy.py, with `adapt_to_pi`:
  * joints: multiplied by the flip mask `[1, -1, -1, 1, 1, 1]` per arm (joints 2 and 3 point the other way),
    state and actions alike, in and out;
  * state gripper (`_gripper_to_angular`): the ALOHA value is a normalized finger position, 0 = closed at
    0.01844 m .. 1 = open at 0.05800 m (PUPPET_GRIPPER_POSITION_CLOSE/OPEN in examples/aloha_real/constants.py);
    it is turned into metres, then into the servo angle by the inverse of Interbotix's linkage,
    `arcsin(clip((r^2 + x^2 - L^2) / (2 r x), -1, 1))` with arm length L = 0.036 m and horn radius
    r = 0.022 m, then normalized over (0.5476, 1.6296) rad (pi0's encoder counts 2405..3110 of 4096, zero at
    2048). Not linear, so percentiles do not carry through it: they are taken of the mapped samples.
  * action gripper: the ALOHA value is a normalized gripper joint, 0 = closed at -0.6213 rad .. 1 = open at
    1.4910 rad (PUPPET_GRIPPER_JOINT_CLOSE/OPEN); into the model (`_gripper_from_angular_inv`) it becomes
    `value * (1.4910 + 0.6213) - 0.6213 - 0.5476`, out of the model (`_gripper_from_angular`) the inverse,
    `(value + 0.5476 + 0.6213) / (1.4910 + 0.6213)`. Affine.
  Without `adapt_to_pi` AlohaInputs/AlohaOutputs leave the numbers as they are.
- The action chunk of a training frame: openpi asks LeRobot for `action_horizon` actions at
  `t / fps, t = 0 .. horizon - 1` (training/data_loader.py), and LeRobot clamps the frame index to the
  episode (`max(start, min(end - 1, index + delta))`, marking the clamped steps as padding, which openpi's
  statistics do not skip): near an episode's end the last action repeats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import ConfigurationError, DimensionError

__all__ = [
    "ALOHA_DIM",
    "ALOHA_GRIPPERS",
    "JOINT_FLIP",
    "DELTA_MASK",
    "OpenpiAloha",
    "chunk_indices",
    "gripper_state_to_pi",
    "gripper_action_to_pi",
    "gripper_action_from_pi",
]

#: openpi's ALOHA vectors: [left joint1..6, left gripper, right joint1..6, right gripper], FAN's order too.
ALOHA_DIM = 14
ALOHA_GRIPPERS = np.array([6, 13])
#: aloha_policy._joint_flip_mask: +1 / -1 per dim (grippers +1).
JOINT_FLIP = np.array([1, -1, -1, 1, 1, 1, 1, 1, -1, -1, 1, 1, 1, 1], dtype=np.float64)
#: make_bool_mask(6, -1, 6, -1): the dims DeltaActions/AbsoluteActions shift by the state.
DELTA_MASK = np.array([True] * 6 + [False] + [True] * 6 + [False])

# examples/aloha_real/constants.py (ALOHA's puppet arm)
PUPPET_GRIPPER_POSITION_CLOSE = 0.01844  # m
PUPPET_GRIPPER_POSITION_OPEN = 0.05800  # m
PUPPET_GRIPPER_JOINT_CLOSE = -0.6213  # rad
PUPPET_GRIPPER_JOINT_OPEN = 1.4910  # rad
# aloha_policy._gripper_to_angular: Interbotix's gripper linkage and pi0's angular range
LINKAGE_ARM_LENGTH = 0.036  # m
LINKAGE_HORN_RADIUS = 0.022  # m
PI_GRIPPER_ANGLE_MIN = 0.5476  # rad (encoder count 2405)
PI_GRIPPER_ANGLE_MAX = 1.6296  # rad (encoder count 3110)

for _constant in (ALOHA_GRIPPERS, JOINT_FLIP, DELTA_MASK):
    _constant.setflags(write=False)


def gripper_state_to_pi(value: np.ndarray) -> np.ndarray:
    """ALOHA's normalized finger position (0 closed .. 1 open) -> the model's normalized servo angle."""
    metres = PUPPET_GRIPPER_POSITION_CLOSE + np.asarray(value, dtype=np.float64) * (
        PUPPET_GRIPPER_POSITION_OPEN - PUPPET_GRIPPER_POSITION_CLOSE)
    r, arm = LINKAGE_HORN_RADIUS, LINKAGE_ARM_LENGTH
    angle = np.arcsin(np.clip((r * r + metres * metres - arm * arm) / (2.0 * r * metres), -1.0, 1.0))
    return (angle - PI_GRIPPER_ANGLE_MIN) / (PI_GRIPPER_ANGLE_MAX - PI_GRIPPER_ANGLE_MIN)


def gripper_action_to_pi(value: np.ndarray) -> np.ndarray:
    """ALOHA's normalized gripper joint target (0 closed .. 1 open) -> the model's value (affine)."""
    span = PUPPET_GRIPPER_JOINT_OPEN - PUPPET_GRIPPER_JOINT_CLOSE
    return np.asarray(value, dtype=np.float64) * span + PUPPET_GRIPPER_JOINT_CLOSE - PI_GRIPPER_ANGLE_MIN


def gripper_action_from_pi(value: np.ndarray) -> np.ndarray:
    """The model's gripper output -> ALOHA's normalized gripper joint target; the inverse of gripper_action_to_pi."""
    span = PUPPET_GRIPPER_JOINT_OPEN - PUPPET_GRIPPER_JOINT_CLOSE
    return (np.asarray(value, dtype=np.float64) + PI_GRIPPER_ANGLE_MIN - PUPPET_GRIPPER_JOINT_CLOSE) / span


def chunk_indices(length: int, horizon: int) -> np.ndarray:
    """(length, horizon) frame indices of every frame's action chunk inside one episode, clamped to its last
    frame as LeRobot does."""
    if length < 1 or horizon < 1:
        raise ConfigurationError(f"an episode needs at least one frame and the horizon at least 1 (got {length}, {horizon})")
    return np.minimum(np.arange(length)[:, None] + np.arange(horizon)[None, :], length - 1)


@dataclass(frozen=True)
class OpenpiAloha:
    """openpi's LeRobotAlohaDataConfig transforms for one setting of its two switches."""

    adapt_to_pi: bool = True
    use_delta_joint_actions: bool = True

    def _vectors(self, values: np.ndarray, what: str) -> np.ndarray:
        arr = np.array(values, dtype=np.float64)  # a copy: the maps below write into it
        if arr.ndim == 0 or arr.shape[-1] != ALOHA_DIM:
            raise DimensionError(f"openpi ALOHA {what}: expected shape (..., {ALOHA_DIM}), got {arr.shape}")
        return arr

    def state_in(self, state: np.ndarray) -> np.ndarray:
        """ALOHA states (..., 14) -> what Normalize and the model see (AlohaInputs on the state)."""
        state = self._vectors(state, "state")
        if self.adapt_to_pi:
            state = JOINT_FLIP * state
            state[..., ALOHA_GRIPPERS] = gripper_state_to_pi(state[..., ALOHA_GRIPPERS])
        return state

    def actions_in(self, actions: np.ndarray, state: np.ndarray) -> np.ndarray:
        """A dataset's ALOHA action chunks (..., H, 14) with their frames' ALOHA states (..., 14) -> what
        Normalize and the model see (AlohaInputs, then DeltaActions against the transformed state)."""
        actions = self._vectors(actions, "actions")
        if self.adapt_to_pi:
            actions = JOINT_FLIP * actions
            actions[..., ALOHA_GRIPPERS] = gripper_action_to_pi(actions[..., ALOHA_GRIPPERS])
        if self.use_delta_joint_actions:
            seen = self.state_in(state)
            actions = actions - np.where(DELTA_MASK, seen, 0.0)[..., None, :]
        return actions

    def actions_out(self, model_actions: np.ndarray, seen_state: np.ndarray) -> np.ndarray:
        """The model's (unnormalized) chunk (..., H, 14) and the state it saw (..., 14) -> the ALOHA actions an
        openpi server replies (AbsoluteActions, then AlohaOutputs)."""
        actions = self._vectors(model_actions, "model actions")
        if self.use_delta_joint_actions:
            actions = actions + np.where(DELTA_MASK, self._vectors(seen_state, "state"), 0.0)[..., None, :]
        if self.adapt_to_pi:
            actions = JOINT_FLIP * actions
            actions[..., ALOHA_GRIPPERS] = gripper_action_from_pi(actions[..., ALOHA_GRIPPERS])
        return actions
