"""fan_ros.core.images.rgb_frame: an Image message's bytes as an RGB array."""

from __future__ import annotations

import array

import numpy as np

from fan_ros.core.images import rgb_frame

# two rows of two pixels, each row padded with two bytes (step 8 = 2 * 3 + 2)
DATA = bytes([1, 2, 3, 4, 5, 6, 98, 99,
              7, 8, 9, 10, 11, 12, 98, 99])


def test_rgb8_rows_lose_their_padding():
    frame = rgb_frame(DATA, 2, 2, 8, "rgb8")
    assert frame.shape == (2, 2, 3) and frame.dtype == np.uint8
    assert frame.tolist() == [[[1, 2, 3], [4, 5, 6]], [[7, 8, 9], [10, 11, 12]]]


def test_bgr8_is_reordered_to_rgb():
    assert rgb_frame(DATA, 2, 2, 8, "bgr8").tolist() == [[[3, 2, 1], [6, 5, 4]], [[9, 8, 7], [12, 11, 10]]]


def test_any_buffer_an_image_message_may_hold_is_read():
    for data in (DATA, array.array("B", DATA), np.frombuffer(DATA, dtype=np.uint8), bytearray(DATA)):
        assert rgb_frame(data, 2, 2, 8, "rgb8")[1, 1].tolist() == [10, 11, 12]
    unpadded = bytes(range(12))
    assert rgb_frame(unpadded, 2, 2, 6, "rgb8").reshape(-1).tolist() == list(range(12))
