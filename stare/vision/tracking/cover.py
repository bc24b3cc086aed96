"""How much of one box others cover: the tracker's overlap rules (merges, births, the
foreground a detection holds) and occlusion by a person nearer the camera."""

from __future__ import annotations

import numpy as np


def inside_fraction(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``(len(a), len(b))``: the fraction of each box of ``a``'s area inside each of ``b``."""
    ax2, ay2 = a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
    bx2, by2 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.minimum(ax2[:, None], bx2[None, :]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(ay2[:, None], by2[None, :]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
    return inter / (a[:, 2] * a[:, 3])[:, None]


def foreground_share(integral: np.ndarray, boxes: np.ndarray) -> np.ndarray:
    """The share of foreground pixels in each box (``integral``: `blobs.mask_integral`)."""
    H, W = integral.shape[0] - 1, integral.shape[1] - 1
    x0 = np.clip(boxes[:, 0].round().astype(int), 0, W)
    y0 = np.clip(boxes[:, 1].round().astype(int), 0, H)
    x1 = np.clip((boxes[:, 0] + boxes[:, 2]).round().astype(int), 0, W)
    y1 = np.clip((boxes[:, 1] + boxes[:, 3]).round().astype(int), 0, H)
    area = np.maximum((x1 - x0) * (y1 - y0), 1)
    inside = integral[y1, x1] - integral[y0, x1] - integral[y1, x0] + integral[y0, x0]
    return inside / area


def occluded(hidden: np.ndarray, seen: np.ndarray, cover: float) -> np.ndarray:
    """For each box of ``hidden`` (people not detected this frame, at their predicted
    boxes), whether one box of ``seen`` (people detected this frame) covers at least
    ``cover`` of its area and stands nearer the camera, its bottom edge lower in the
    picture. Over a ground plane seen from above, the nearer person's feet are lower:
    a person behind another is still there and walks on, while a person who has merely
    stopped being detected in the open has no such excuse."""
    if not len(hidden) or not len(seen):
        return np.zeros(len(hidden), bool)
    share = inside_fraction(hidden, seen)
    nearer = (seen[:, 1] + seen[:, 3])[None, :] > (hidden[:, 1] + hidden[:, 3])[:, None]
    return np.any((share >= cover) & nearer, axis=1)



def mark_occluded(tracks, cover: float) -> None:
    """Set ``occluded`` on each of the tracker's tracks: a confirmed track that missed
    this frame (``misses`` > 0) behind a confirmed one detected in it (`occluded`;
    ``cover`` 0: off, nobody is)."""
    for t in tracks:
        t.occluded = False
    if cover <= 0:
        return
    seen = [t for t in tracks if t.confirmed and t.misses == 0]
    hidden = [t for t in tracks if t.confirmed and t.misses > 0]
    if not seen or not hidden:
        return
    flags = occluded(np.array([t.kf.box_xywh for t in hidden]),
                     np.array([t.kf.box_xywh for t in seen]), cover)
    for t, flag in zip(hidden, flags, strict=True):
        t.occluded = bool(flag)
