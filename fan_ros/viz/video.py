"""A camera's video from recorded bags, as an animated GIF with the time, the task's score so far and the
policy's hold reason drawn under each frame.

The frames are the camera's `<camera>/color/image_raw` (rgb8 or bgr8) from whichever bag holds it; the score is
the latest `sim/score` and the hold reason the latest `policy` status on `diagnostics` at or before each frame,
from any of the bags (a robot's recordings without a score simply show none). Times are the bags' log times
relative to the first frame: sim time for the simulator's recordings.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from ..bagio.errors import BagError
from ..bagio.reader import bag_info, decode, read_messages
from ..core.images import frame_problem, rgb_frame
from ..core.interfaces import DIAGNOSTICS_TOPIC, SCORE_TOPIC, camera_image_topic
from .plot import find_topic, first_topic

__all__ = ["VideoReport", "write_video", "camera_frames"]

@dataclass(frozen=True)
class VideoReport:
    path: Path
    frames: int
    size: tuple[int, int]  # (width, height) of the written frames
    duration_s: float  # log-time span of the frames


def camera_frames(bags: Sequence[Path], camera: str) -> tuple[list[np.ndarray], np.ndarray]:
    """(frames as (H, W, 3) uint8 RGB, log times ns) of `camera` from the first bag that holds it."""
    suffix = camera_image_topic(camera)
    found = first_topic(bags, suffix)
    if found is not None:
        bag, topic = found
        frames, times = [], []
        for raw in read_messages(bag, [topic]):
            msg = decode(raw)
            problem = frame_problem(msg.height, msg.width, msg.step, msg.encoding, len(msg.data))
            if problem:
                raise BagError(f"{bag}: {topic}: frame at t={raw.log_time_ns} ns cannot be shown: {problem}")
            frames.append(rgb_frame(msg.data, msg.height, msg.width, msg.step, msg.encoding))
            times.append(raw.log_time_ns)
        return frames, np.asarray(times, dtype=np.int64)
    raise BagError(f"{', '.join(str(b) for b in bags)}: no topic ends in {suffix} (record the bridge or the camera "
                   "driver with the camera on)")


def _scores(bags: Sequence[Path]) -> list[tuple[int, float]]:
    found = first_topic(bags, SCORE_TOPIC)
    if found is None:
        return []
    bag, topic = found
    return [(raw.log_time_ns, float(decode(raw).data)) for raw in read_messages(bag, [topic])]


def _policy_states(bags: Sequence[Path]) -> list[tuple[int, str]]:
    """(log time, 'acting' or 'holding: <reason>') of every policy status on the bags' diagnostics."""
    for bag in bags:
        topic = find_topic(list(bag_info(bag).topics), DIAGNOSTICS_TOPIC, str(bag))
        if topic is None:
            continue
        out = []
        for raw in read_messages(bag, [topic]):
            for status in decode(raw).status:
                if status.name == "policy":
                    out.append((raw.log_time_ns, str(status.message)))
        if out:
            return out
    return []


def _latest(events: list[tuple[int, object]], t_ns: int) -> object | None:
    value = None
    for when, what in events:
        if when > t_ns:
            break
        value = what
    return value


def write_video(bags: Sequence[str | os.PathLike[str]], camera: str, output: str | os.PathLike[str], *,
                scale: int = 0, fps: float = 0.0) -> VideoReport:
    """Write `camera`'s frames from `bags` as an animated GIF with the overlay (see the module docstring).
    `scale` enlarges each frame by an integer factor (0: enough for frames at least 320 pixels wide); `fps`
    the playback rate (0: the recording's own, so the GIF plays in real time)."""
    from PIL import Image, ImageDraw, ImageFont

    paths = [Path(b) for b in bags]
    frames, times = camera_frames(paths, camera)
    if not frames:
        raise BagError(f"{camera}: the bags hold the topic but no frame")
    scores, states = _scores(paths), _policy_states(paths)
    width, height = frames[0].shape[1], frames[0].shape[0]
    scale = scale or max(1, -(-320 // width))
    if len(times) > 1 and not fps:
        fps = (len(times) - 1) / max((times[-1] - times[0]) / 1e9, 1e-9)
    duration_ms = int(round(1000.0 / (fps or 10.0)))
    font_px = max(11, round(0.035 * width * scale))
    font = ImageFont.load_default(size=font_px)
    strip = int(2.6 * font_px)
    images = []
    for frame, t_ns in zip(frames, times):
        if frame.shape[:2] != (height, width):
            raise BagError(f"{camera}: frames change size ({frame.shape[1]}x{frame.shape[0]} after {width}x{height})")
        picture = Image.fromarray(frame).resize((width * scale, height * scale), Image.NEAREST)
        canvas = Image.new("RGB", (picture.width, picture.height + strip), (0, 0, 0))
        canvas.paste(picture, (0, 0))
        draw = ImageDraw.Draw(canvas)
        score = _latest(scores, int(t_ns))
        state = _latest(states, int(t_ns))
        line = f"t {(t_ns - times[0]) / 1e9:5.2f} s" + (f"   score {score:.0f}" if score is not None else "")
        draw.text((4, picture.height + 2), line, fill=(255, 255, 255), font=font)
        if isinstance(state, str) and state.startswith("holding"):
            draw.text((4, picture.height + int(1.3 * font_px)), state[:80], fill=(255, 120, 80), font=font)
        images.append(canvas.convert("P", palette=Image.ADAPTIVE, colors=255))
    output = Path(output)
    output.parent.mkdir(parents=True, exist_ok=True)
    images[0].save(output, save_all=True, append_images=images[1:], duration=duration_ms, loop=0, optimize=False)
    return VideoReport(output, len(images), (images[0].width, images[0].height), float((times[-1] - times[0]) / 1e9))
