"""ePTZ windows: which part of the full-resolution frame to crop for one tracked person.

This is the thesis's low-level attention. A window is centred on the track's predicted
box and grows by a margin proportional to the box (``margin`` of its width/height on each
side) plus ``std_gain`` Kalman position standard deviations on each side: an uncertain
track gets a wider window so the person stays inside, a confident one a tight window and
so a higher resolution on the person.

The window is cut out and resized to the detector input size (``out_size_wh``, default
128x128) with its aspect kept (`crop_window` pads the short side). ``zoom`` is that
resize factor, output px per full-resolution px. It never exceeds 1: a camera cannot
resolve detail finer than its sensor, so a window smaller than the output is enlarged
around its centre to the output size instead of being upsampled. The window is clamped
to the frame by shifting it inside (keeping its size, so the person keeps its
resolution) and only shrunk where it is larger than the frame itself.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Window", "crop_window", "interpolated_box", "propose_window"]


@dataclass(frozen=True)
class Window:
    """A crop in full-resolution pixels, inside the frame; ``zoom`` = output px per frame px
    (<= 1) for the output size it was proposed for."""

    x_px: int
    y_px: int
    w_px: int
    h_px: int
    zoom: float

    @property
    def xywh(self) -> tuple[int, int, int, int]:
        return (self.x_px, self.y_px, self.w_px, self.h_px)

    @property
    def centre_xy(self) -> tuple[float, float]:
        return (self.x_px + self.w_px / 2.0, self.y_px + self.h_px / 2.0)

    @property
    def area_px(self) -> int:
        return self.w_px * self.h_px


def _real(name: str, value: object, *, minimum: float = -math.inf) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number) or number < minimum:
        raise ValueError(f"{name} must be finite and >= {minimum}, got {number!r}")
    return number


def _size(name: str, value: object) -> tuple[int, int]:
    if not isinstance(value, Sequence) or len(value) != 2:
        raise TypeError(f"{name} must be a (width, height) pair, got {value!r}")
    out = []
    for part in value:
        if isinstance(part, bool) or not isinstance(part, int | np.integer) or part < 1:
            raise ValueError(f"{name} must be two positive integers, got {value!r}")
        out.append(int(part))
    return out[0], out[1]


def _scale(w_px: int, h_px: int, out_size_wh: tuple[int, int]) -> float:
    """Resize factor that fits a w x h window into the output with its aspect kept, never > 1."""
    return min(out_size_wh[0] / w_px, out_size_wh[1] / h_px, 1.0)


def _span(centre: float, length: float, limit: int) -> tuple[int, int]:
    """Integer [start, start + size) of ``length`` around ``centre``, shifted inside [0, limit)."""
    size = min(limit, max(1, math.ceil(length - 1e-9)))
    start = round(centre - size / 2.0)
    start = min(max(start, 0), limit - size)
    return start, size


def propose_window(
    bbox_xywh_px: Sequence[float],
    position_std_px: float,
    frame_size_wh: Sequence[int],
    out_size_wh: Sequence[int] = (128, 128),
    margin: float = 0.15,
    std_gain: float = 2.0,
) -> Window:
    """The window for a track whose predicted box is ``bbox_xywh_px`` (full-res px, may lie
    partly outside the frame) with Kalman position standard deviation ``position_std_px``.

    Each side grows by ``margin`` x the box size plus ``std_gain`` x the std; then each
    dimension is raised to at least the output size (zoom <= 1), capped at the frame size,
    and the window is shifted inside the frame. A huge std thus gives the whole frame.
    """
    if not isinstance(bbox_xywh_px, Sequence) or len(bbox_xywh_px) != 4:
        raise TypeError(f"bbox_xywh_px must be (x, y, w, h), got {bbox_xywh_px!r}")
    x, y = (_real(f"bbox_xywh_px[{i}]", v) for i, v in enumerate(bbox_xywh_px[:2]))
    w, h = (_real(f"bbox_xywh_px[{i}]", v, minimum=0.0) for i, v in enumerate(bbox_xywh_px[2:], 2))
    std = _real("position_std_px", position_std_px, minimum=0.0)
    frame_w, frame_h = _size("frame_size_wh", frame_size_wh)
    out = _size("out_size_wh", out_size_wh)
    margin = _real("margin", margin, minimum=0.0)
    std_gain = _real("std_gain", std_gain, minimum=0.0)

    pad = std_gain * std
    want_w = max(w * (1.0 + 2.0 * margin) + 2.0 * pad, float(out[0]))
    want_h = max(h * (1.0 + 2.0 * margin) + 2.0 * pad, float(out[1]))
    x0, w_px = _span(x + w / 2.0, want_w, frame_w)
    y0, h_px = _span(y + h / 2.0, want_h, frame_h)
    return Window(x0, y0, w_px, h_px, _scale(w_px, h_px, out))


def crop_window(
    frame_bgr: np.ndarray, window: Window, out_size_wh: Sequence[int] = (128, 128)
) -> np.ndarray:
    """The window cut from ``frame_bgr`` (H x W or H x W x C uint8) and resized into a fresh
    ``out_size_wh`` image: scaled by min(out/window, 1) with its aspect kept, centred, and
    padded with zeros around it."""
    if not isinstance(frame_bgr, np.ndarray) or frame_bgr.ndim not in (2, 3):
        raise TypeError("frame_bgr must be an H x W or H x W x C numpy array")
    if not isinstance(window, Window):
        raise TypeError(f"window must be a Window, got {type(window).__name__}")
    out_w, out_h = _size("out_size_wh", out_size_wh)
    frame_h, frame_w = frame_bgr.shape[:2]
    x, y, w, h = window.xywh
    if w < 1 or h < 1 or x < 0 or y < 0 or x + w > frame_w or y + h > frame_h:
        raise ValueError(f"window {window.xywh} is not inside the {frame_w}x{frame_h} frame")
    patch = frame_bgr[y : y + h, x : x + w]
    scale = _scale(w, h, (out_w, out_h))
    new_w = min(out_w, max(1, round(w * scale)))
    new_h = min(out_h, max(1, round(h * scale)))
    if (new_w, new_h) != (w, h):
        patch = cv2.resize(patch, (new_w, new_h), interpolation=cv2.INTER_AREA)
    canvas = np.zeros((out_h, out_w, *frame_bgr.shape[2:]), dtype=frame_bgr.dtype)
    top, left = (out_h - new_h) // 2, (out_w - new_w) // 2
    canvas[top : top + new_h, left : left + new_w] = patch.reshape(
        new_h, new_w, *frame_bgr.shape[2:]
    )
    return canvas


def interpolated_box(end: int, box: tuple, before: tuple[int, tuple] | None,
                     frame_index: int) -> tuple:
    """A track's box at ``frame_index`` of a step whose last frame ``end`` has ``box``:
    interpolated from ``before`` = (frame, box) of its previous step, so a person who walks
    across the step stays centred in every frame's window (the step's box without one)."""
    if before is None or before[0] >= end:
        return box
    a = min(1.0, max(0.0, (frame_index - before[0]) / (end - before[0])))
    return tuple(p + a * (c - p) for p, c in zip(before[1], box, strict=True))
