"""Camera frames as they travel in sensor_msgs/Image (numpy only): one reading of the wire layout for every
consumer (the policy node's live frames, recorded demonstrations, the bag video)."""

from __future__ import annotations

import numpy as np

__all__ = ["rgb_frame"]


def rgb_frame(data, height: int, width: int, step: int, encoding: str) -> np.ndarray:
    """(height, width, 3) uint8 RGB from an Image's bytes: rows of `step` bytes, padding after width*3 dropped,
    bgr8 reordered to RGB (any other encoding is taken as rgb8; callers check it first where it matters)."""
    rows = np.frombuffer(data, dtype=np.uint8).reshape(height, step)  # bytes, array.array or a numpy array
    image = rows[:, : width * 3].reshape(height, width, 3)
    return image[..., ::-1] if encoding == "bgr8" else image
