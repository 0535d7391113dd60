"""A person on a master arm: the simulated demonstrator's hand is never perfectly steady.

A scripted expert computes the joint targets an ideal operator would command. A real one holds the master
arm's handle, and the follower receives the master's joint positions, which wander around the intended motion:
postural drift of the hand and arm at a fraction of a hertz to a few hertz, on every joint, the ones the task
does not use included (nobody holds a forearm roll at exactly zero for a minute). `HandVariation` is that
wander: per joint, a smooth zero-mean Gaussian process (white noise through two identical first-order low-pass
filters, so its increments are small and smooth, not jumpy), stationary std `HAND_STD` and time constant
`HAND_TIME_CONSTANT_S`, faded in over `HAND_FADE_IN_S` after the operator takes the handle.

`TeleoperatedExpert` is the controller that drives the robot as such an operator: the command sent (and, as on
a real teleoperation rig, recorded: the action is command minus measured position) is the expert's target plus
the hand's variation on the active arms. Everything built on the demonstrations sees the same hand, whatever
normalization protocol consumes them; the calibration routine is played through the same model.

Why these numbers: a hand resting on a handle drifts by a few millimetres over a second (postural sway, far
above physiological tremor's ~0.1 mm); at the PiPER-X's link lengths (0.28 m upper arm, 0.25 m forearm, 0.09 m
to the flange) that is a few milliradians at the shoulder and elbow and about twice as much at the lighter
wrist joints, which the hand turns directly. The time constant 0.3 s puts the variation's power below ~1 Hz.
At 30 Hz this gives idle joints per-step action widths (q99 - q01 of command minus measured) of a few 1e-3 rad,
where the ideal expert gave 1e-5 (test_teleoperator measures it), and the experts still do their tasks
(bench/expert_noise.py --hand).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["HAND_STD", "HAND_TIME_CONSTANT_S", "HAND_FADE_IN_S", "HandVariation", "TeleoperatedExpert"]

#: Stationary std of the hand's variation per joint, joint1..6 (rad) and the gripper opening (m).
HAND_STD = np.array([0.004, 0.004, 0.004, 0.008, 0.008, 0.008, 0.0005])
#: Time constant of each of the two low-pass stages (s).
HAND_TIME_CONSTANT_S = 0.3
#: The variation ramps from 0 to full over this long after the episode starts (s).
HAND_FADE_IN_S = 0.5


class HandVariation:
    """The hand's wander as a sequence of (dim,) offsets, one per control step at `rate_hz`.

    `std` (dim,) is the stationary std per dimension (0 switches a dimension off); deterministic under `seed`.
    """

    def __init__(self, std: np.ndarray, rate_hz: float, seed, *, time_constant_s: float = HAND_TIME_CONSTANT_S,
                 fade_in_s: float = HAND_FADE_IN_S) -> None:
        self.std = np.asarray(std, dtype=np.float64)
        if self.std.ndim != 1 or np.any(self.std < 0) or not np.all(np.isfinite(self.std)):
            raise ValueError(f"hand variation std must be a finite non-negative vector, got {std}")
        if rate_hz <= 0 or time_constant_s <= 0 or fade_in_s < 0:
            raise ValueError("hand variation needs rate_hz > 0, time_constant_s > 0 and fade_in_s >= 0")
        self.rate_hz = float(rate_hz)
        self.c = math.exp(-1.0 / (rate_hz * time_constant_s))
        # two cascaded AR(1) stages x_n = c x_{n-1} + sqrt(1 - c^2) v_n driven by unit-variance AR(1) v: the
        # output's variance is (1 + c^2) / (1 - c^2); this scale makes it 1
        self._unit = math.sqrt((1 - self.c ** 2) / (1 + self.c ** 2))
        self._fade_steps = fade_in_s * rate_hz
        self.rng = np.random.default_rng(seed)
        dim = len(self.std)
        self._v = self.rng.normal(size=dim)  # start both stages in their stationary state
        self._x = self.rng.normal(size=dim) / self._unit
        self.step = 0

    def __call__(self) -> np.ndarray:
        """The next control step's offset."""
        a = math.sqrt(1 - self.c ** 2)
        self._v = self.c * self._v + a * self.rng.normal(size=self._v.shape)
        self._x = self.c * self._x + a * self._v
        fade = 1.0 if self._fade_steps <= 0 else min(1.0, self.step / self._fade_steps)
        self.step += 1
        return fade * self._unit * self._x * self.std


class TeleoperatedExpert:
    """The task's scripted expert commanded through a person's hand: target + HandVariation on the active arms
    (both for bimanual tasks, the right one for single-arm tasks). A controller for sim_bridge.tasks.rollout.

    `scale` multiplies HAND_STD (0: the ideal expert, exactly the scripted targets). The seed fixes the hand:
    the same task seed and hand seed give the same demonstration.
    """

    def __init__(self, expert, *, single_arm: bool, seed, scale: float = 1.0, rate_hz: float = 30.0) -> None:
        if not scale >= 0:
            raise ValueError(f"hand variation scale must be >= 0, got {scale}")
        std = np.concatenate([HAND_STD, HAND_STD]) * float(scale)
        if single_arm:
            std[:len(HAND_STD)] = 0.0  # the left arm is not teleoperated (the rollout holds it at READY_POSE)
        self.expert = expert
        self.scale = float(scale)
        self.hand = HandVariation(std, rate_hz, np.random.SeedSequence([int(s) for s in np.atleast_1d(seed)] + [0x4A4D]))

    def __call__(self, obs: dict) -> np.ndarray:
        target = np.asarray(self.expert(obs), dtype=np.float64)
        if self.scale == 0:
            return target
        return target + self.hand()
