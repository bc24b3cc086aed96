"""A person's look on the preview: colour histograms of the upper and lower body.

`appearance` gives, for a box, the normalised 8 x 8 x 8 BGR histogram of the
foreground pixels in its top half (shirt, head) and in its bottom half (trousers).
`distance` is the mean Bhattacharyya distance of the two halves (0 = the same colours,
1 = none in common). On the default ``stare synth`` scene, the same person 20 frames
apart scores below 0.64-0.67 in 99 % of cases (doors, lids and carried boxes in the box
make the tail), two different people above 0.67-0.69 in 99 %. The tracker uses it
three ways: to end a track whose detections have become someone else
(`LiveTrackerConfig.appearance_gate`), as part of the association cost (``look_weight``),
and to give a person seen again after a gap their track back (``reid_distance``).
"""

from __future__ import annotations

import cv2
import numpy as np

__all__ = ["BINS", "MIN_PIXELS", "appearance", "distance", "distances"]

BINS = 8
#: Fewer foreground pixels than this in either half: no appearance (too little to say).
MIN_PIXELS = 12


def appearance(frame: np.ndarray, mask: np.ndarray, box) -> np.ndarray | None:
    """``(2, BINS**3)`` histograms (each summing to 1) of ``box`` (``(x, y, w, h)`` in the
    frame's pixels) on a BGR ``frame`` with its foreground ``mask``; None when the box
    holds too little foreground or the frame is not BGR."""
    if frame.ndim != 3:
        return None
    H, W = mask.shape
    x, y, w, h = (float(v) for v in box)
    x0, x1 = max(0, int(round(x))), min(W, int(round(x + w)))
    halves = []
    for a, b in ((0.0, 0.5), (0.5, 1.0)):
        y0, y1 = max(0, int(round(y + a * h))), min(H, int(round(y + b * h)))
        if x1 - x0 < 2 or y1 - y0 < 2:
            return None
        m = np.ascontiguousarray(mask[y0:y1, x0:x1])
        if cv2.countNonZero(m) < MIN_PIXELS:
            return None
        hist = cv2.calcHist([np.ascontiguousarray(frame[y0:y1, x0:x1])], [0, 1, 2], m,
                            [BINS] * 3, [0, 256] * 3).ravel()
        halves.append(hist / hist.sum())
    return np.stack(halves).astype(np.float32)


def distance(a: np.ndarray, b: np.ndarray) -> float:
    """Mean Bhattacharyya distance of the two halves' histograms (OpenCV's
    ``HISTCMP_BHATTACHARYYA``: ``sqrt(1 - sum(sqrt(a * b)) / sqrt(sum(a) sum(b)))``)."""
    return float(distances([a], [b])[0, 0])


def distances(a, b) -> np.ndarray:
    """``(len(a), len(b))``: `distance` between every look of ``a`` and every look of
    ``b`` (sequences of `appearance` results), in two matrix products."""
    A = np.asarray(a, dtype=np.float64).reshape(-1, 2, BINS ** 3)
    B = np.asarray(b, dtype=np.float64).reshape(-1, 2, BINS ** 3)
    out = np.zeros((len(A), len(B)))
    for k in range(2):
        overlap = np.sqrt(A[:, k]) @ np.sqrt(B[:, k]).T
        norm = np.sqrt(A[:, k].sum(axis=1)[:, None] * B[:, k].sum(axis=1)[None, :])
        out += np.sqrt(np.clip(1.0 - overlap / np.maximum(norm, 1e-300), 0.0, None))
    return out / 2
