"""The low-resolution previews the tracker sees, made one way wherever they are needed.

The ingest service publishes them (`stare.services.ingest`); the tracking score (`stare
track-eval`), the person-window training (`stare.vision.tracking.person_training`) and the
evaluation from
pixels (`stare.evaluation.pixel_features`) replay a video into the same pixels:
`previewed` says which frames get one (every k-th frame of each step, from its first, so
every step starts with a preview), `shrink` makes it (area averaging), `preview_of`
adds the JPEG round trip of the wire, and `previews` does all three over a video file.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

__all__ = ["PreviewSettings", "preview_of", "preview_size", "previewed", "previews",
           "shrink"]


def previewed(index: int, step_frames: int, every: int) -> bool:
    """Whether frame ``index`` gets a preview when every ``every``-th frame of each step
    of ``step_frames`` frames does, counted from the step's first frame."""
    return (index % step_frames) % every == 0


def preview_size(width: int, height: int, scale: float) -> tuple[int, int]:
    """The preview's ``(width, height)`` for a frame of that size at ``scale``."""
    return max(1, round(width * scale)), max(1, round(height * scale))


def shrink(image: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """``image`` area-averaged down to ``size``: halved while it is at least twice as large
    (OpenCV's 2x area path is several times faster than one large area step), then the
    remainder in one step."""
    while image.shape[1] >= 2 * size[0] and image.shape[0] >= 2 * size[1]:
        image = cv2.resize(image, (image.shape[1] // 2, image.shape[0] // 2),
                           interpolation=cv2.INTER_AREA)
    if (image.shape[1], image.shape[0]) != size:
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return image


def preview_of(frame: np.ndarray, scale: float,
               jpeg_quality: int | None) -> tuple[np.ndarray, float]:
    """The preview of ``frame`` as the tracker gets it (shrunk, and JPEG-encoded and
    decoded unless ``jpeg_quality`` is None) and its actual scale (preview width / frame
    width, as the tracker service computes it)."""
    height, width = frame.shape[:2]
    size = preview_size(width, height, scale)
    small = shrink(frame, size)
    if jpeg_quality is not None:
        ok, data = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality])
        if ok:
            small = cv2.imdecode(data, cv2.IMREAD_COLOR)
    return small, size[0] / width


@dataclass(frozen=True)
class PreviewSettings:
    """How previews are made (``jpeg_quality`` None: raw); the defaults are the pixel
    pipeline's (pipelines/virat-synthetic.yaml)."""

    scale: float = 0.5
    every: int = 2
    step_frames: int = 15
    jpeg_quality: int | None = 95


def previews(video: Path, settings: PreviewSettings, *, max_frames: int | None = None
             ) -> Iterator[tuple[int, np.ndarray, float]]:
    """``(frame index, preview, scale)`` of every previewed frame of ``video`` (of its
    first ``max_frames`` frames); ValueError if OpenCV cannot open it."""
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ValueError(f"{video}: OpenCV cannot open this video")
    index = 0
    try:
        while max_frames is None or index < max_frames:
            ok, frame = cap.read()
            if not ok:
                return
            if previewed(index, settings.step_frames, settings.every):
                small, scale = preview_of(frame, settings.scale, settings.jpeg_quality)
                yield index, small, scale
            index += 1
    finally:
        cap.release()
