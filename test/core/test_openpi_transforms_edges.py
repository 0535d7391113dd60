"""core.openpi_transforms at its edges: LeRobot's chunk indices written out by hand, the state gripper's map
below ALOHA's closed finger (openpi clips the linkage's arcsin on both sides), float32 inputs (LeRobot stores
float32) computed in float64, and the shape refusals naming the vector. Expected values from openpi's published
formulas (see the module docstring), not from fan_ros's functions."""

import math
import re

import numpy as np
import pytest

from fan_ros.core.errors import ConfigurationError, DimensionError
from fan_ros.core.openpi_transforms import (OpenpiAloha, chunk_indices, gripper_action_from_pi, gripper_action_to_pi,
                                            gripper_state_to_pi)


def test_chunk_indices_are_lerobots_clamped_frame_offsets():
    assert chunk_indices(3, 2).tolist() == [[0, 1], [1, 2], [2, 2]]
    assert chunk_indices(4, 1).tolist() == [[0], [1], [2], [3]]
    assert chunk_indices(1, 3).tolist() == [[0, 0, 0]]  # one frame: its action repeated (padding)
    assert chunk_indices(2, 4).tolist() == [[0, 1, 1, 1], [1, 1, 1, 1]]


@pytest.mark.parametrize("length, horizon", [(0, 5), (3, 0), (0, 0), (-1, 2)])
def test_an_empty_episode_or_horizon_is_refused(length, horizon):
    with pytest.raises(ConfigurationError, match=re.escape(
            f"an episode needs at least one frame and the horizon at least 1 (got {length}, {horizon})")):
        chunk_indices(length, horizon)


def test_below_alohas_closed_finger_the_state_map_clips_like_openpi():
    """A normalized finger position below -0.112 (14 mm, where the linkage folds: arm 36 mm - horn 22 mm) puts
    the arcsin's argument below -1; openpi clips it to -1, so the angle is -pi/2."""
    folded = (-math.pi / 2 - 0.5476) / (1.6296 - 0.5476)
    assert np.allclose(gripper_state_to_pi(np.array([-0.2, -0.3])), [folded, folded], rtol=0, atol=1e-15)
    assert np.all(np.isfinite(gripper_state_to_pi(np.linspace(-0.4, 1.2, 161))))


def test_float32_inputs_are_computed_in_float64():
    values = np.array([0.0, 0.25, 0.5, 1.0], dtype=np.float32)  # exact in float32
    to_pi = gripper_action_to_pi(values)
    assert to_pi.dtype == np.float64
    assert np.allclose(to_pi, [v * (1.4910 + 0.6213) - 0.6213 - 0.5476 for v in (0.0, 0.25, 0.5, 1.0)], rtol=0, atol=1e-15)
    back = gripper_action_from_pi(np.array([-1.1689, 0.0, 0.5], dtype=np.float32))
    assert back.dtype == np.float64
    assert np.allclose(back, [(float(np.float32(v)) + 0.5476 + 0.6213) / 2.1123 for v in (-1.1689, 0.0, 0.5)],
                       rtol=0, atol=1e-15)
    state = gripper_state_to_pi(np.array([1.0, 0.5], dtype=np.float32))
    assert state.dtype == np.float64
    x = 0.01844 + 0.5 * (0.05800 - 0.01844)
    mid = (math.asin((0.022 ** 2 + x ** 2 - 0.036 ** 2) / (2 * 0.022 * x)) - 0.5476) / 1.082
    assert np.allclose(state, [(math.pi / 2 - 0.5476) / 1.082, mid], rtol=0, atol=1e-15)


@pytest.mark.parametrize("adapt, delta", [(False, False), (True, True)])
def test_the_transforms_return_float64_copies(adapt, delta):
    openpi = OpenpiAloha(adapt, delta)
    state = np.arange(14)  # integers
    seen = openpi.state_in(state)
    assert seen.dtype == np.float64 and seen is not state
    chunk = np.ones((2, 14), dtype=np.int64)
    assert openpi.actions_in(chunk, state).dtype == np.float64
    assert openpi.actions_out(chunk, seen).dtype == np.float64
    if not adapt:
        assert seen.tolist() == list(range(14))


def test_vectors_of_the_wrong_shape_are_refused_naming_the_vector():
    def shape_error(call, what, shape):
        with pytest.raises(DimensionError, match=re.escape(f"openpi ALOHA {what}: expected shape (..., 14), got {shape}")):
            call()

    for openpi in (OpenpiAloha(False, False), OpenpiAloha(True, True)):
        shape_error(lambda: openpi.state_in(np.zeros(13)), "state", "(13,)")
        shape_error(lambda: openpi.state_in(0.5), "state", "()")
        shape_error(lambda: openpi.actions_in(np.zeros((2, 13)), np.zeros(14)), "actions", "(2, 13)")
        shape_error(lambda: openpi.actions_out(np.zeros((2, 13)), np.zeros(14)), "model actions", "(2, 13)")
    with_delta = OpenpiAloha(False, True)
    shape_error(lambda: with_delta.actions_out(np.zeros((2, 14)), np.zeros(13)), "state", "(13,)")
    shape_error(lambda: with_delta.actions_in(np.zeros((2, 14)), np.zeros(13)), "state", "(13,)")
