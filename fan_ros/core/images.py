"""Camera frames as they travel in sensor_msgs/Image (numpy only): one reading of the wire layout for every
consumer (the policy node's live frames, recorded demonstrations, the bag video)."""

from __future__ import annotations

import numpy as np

from .errors import DimensionError

__all__ = ["rgb_frame", "frame_problem", "COLOUR_ENCODINGS"]

#: The encodings a frame may have: three bytes a pixel, the D435's colour stream and OpenCV's order.
COLOUR_ENCODINGS = ("rgb8", "bgr8")


def frame_problem(height: int, width: int, step: int, encoding: str, nbytes: int) -> str:
    """Why an Image with these fields cannot be read as a colour frame ("" when it can): an encoding other than
    rgb8/bgr8 (a mono8 or depth frame on a colour topic), no pixels, rows shorter than width*3 bytes, or bytes
    that are not `step * height`."""
    if encoding not in COLOUR_ENCODINGS:
        return f"encoding {encoding!r} is not one of {', '.join(COLOUR_ENCODINGS)}"
    if height <= 0 or width <= 0:
        return f"no pixels ({width}x{height})"
    if step < width * 3:
        return f"row step {step} is shorter than {width} pixels x 3 bytes"
    if nbytes != step * height:
        return f"{nbytes} bytes for {height} rows of {step}"
    return ""


def rgb_frame(data, height: int, width: int, step: int, encoding: str) -> np.ndarray:
    """(height, width, 3) uint8 RGB from an Image's bytes: rows of `step` bytes, padding after width*3 dropped,
    bgr8 reordered to RGB. A frame that `frame_problem` refuses raises DimensionError saying why."""
    rows = np.frombuffer(data, dtype=np.uint8)  # bytes, array.array or a numpy array
    problem = frame_problem(int(height), int(width), int(step), str(encoding), rows.size)
    if problem:
        raise DimensionError(f"malformed image: {problem}")
    image = rows.reshape(height, step)[:, : width * 3].reshape(height, width, 3)
    return image[..., ::-1] if encoding == "bgr8" else image
