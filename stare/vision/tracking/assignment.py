"""Box association: IoU and centre-distance costs, gated, solved by the Hungarian method.

``cost[i, j] = (1 - IoU(track_i, det_j)) + distance(track_i, det_j) / scale_i`` where the
distance is between box centres and ``scale_i`` is the diagonal of the track's box, so
the cost is unit-free and well-defined for boxes that do not overlap. A pair is allowed
(inside the gate) when ``IoU >= min_iou`` or ``distance <= max_distance * scale_i``;
pairs outside the gate get a prohibitive cost, and a solution pair that landed on one is
discarded, leaving both sides unmatched. With ``max_height_ratio`` (0: off), a pair whose
heights differ by more than that factor is outside the gate too: a person's height does
not jump between two detection frames, while the box of a nearer person can contain the
prediction of one hidden behind them (and its centre be near it).
`scipy.optimize.linear_sum_assignment` then minimises the total cost over one-to-one matches.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import linear_sum_assignment

#: Cost of a pair outside the gate; large but finite so the solver stays well posed.
GATED = 1e6


def as_boxes(boxes, what: str = "boxes") -> np.ndarray:
    """An ``(n, 4)`` float array of ``(x, y, w, h)`` boxes; ValueError on bad shapes,
    non-finite values or non-positive sizes."""
    a = np.asarray(boxes, dtype=float)
    if a.size == 0:
        return np.zeros((0, 4))
    if a.ndim != 2 or a.shape[1] != 4:
        raise ValueError(f"{what} must be an (n, 4) array of (x, y, w, h), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{what} contain non-finite values")
    if np.any(a[:, 2:] <= 0):
        raise ValueError(f"{what} need positive widths and heights")
    return a


def iou_matrix(a, b) -> np.ndarray:
    """``(len(a), len(b))`` intersection over union of ``(x, y, w, h)`` boxes."""
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    ax2, ay2 = a[:, 0] + a[:, 2], a[:, 1] + a[:, 3]
    bx2, by2 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.minimum(ax2[:, None], bx2[None, :]) - np.maximum(a[:, None, 0], b[None, :, 0])
    ih = np.minimum(ay2[:, None], by2[None, :]) - np.maximum(a[:, None, 1], b[None, :, 1])
    inter = np.clip(iw, 0, None) * np.clip(ih, 0, None)
    union = (a[:, 2] * a[:, 3])[:, None] + (b[:, 2] * b[:, 3])[None, :] - inter
    return inter / union


def centre_distance(a, b) -> np.ndarray:
    """``(len(a), len(b))`` Euclidean distance between box centres."""
    a, b = as_boxes(a, "a"), as_boxes(b, "b")
    ca = a[:, :2] + a[:, 2:] / 2.0
    cb = b[:, :2] + b[:, 2:] / 2.0
    return np.linalg.norm(ca[:, None, :] - cb[None, :, :], axis=2)


@dataclass(frozen=True)
class Assignment:
    """Matches ``(track_index, detection_index)`` and the indices left unmatched."""

    matches: tuple[tuple[int, int], ...]
    unmatched_tracks: tuple[int, ...]
    unmatched_detections: tuple[int, ...]


def cost_matrix(tracks, detections, *, min_iou: float = 0.1,
                max_distance: float = 0.5, max_height_ratio: float = 0.0) -> np.ndarray:
    """The gated cost matrix of the module docstring (`GATED` outside the gate)."""
    t, d = as_boxes(tracks, "tracks"), as_boxes(detections, "detections")
    if not 0 <= min_iou <= 1:
        raise ValueError(f"min_iou must be in [0, 1], got {min_iou!r}")
    if not max_distance >= 0:
        raise ValueError(f"max_distance must be >= 0, got {max_distance!r}")
    iou = iou_matrix(t, d)
    scale = np.hypot(t[:, 2], t[:, 3])[:, None]
    dist = centre_distance(t, d) / scale
    cost = (1.0 - iou) + dist
    allowed = ((iou >= min_iou) & (iou > 0)) | (dist <= max_distance)
    if max_height_ratio:
        if not max_height_ratio >= 1:
            raise ValueError(f"max_height_ratio must be 0 (off) or >= 1, "
                             f"got {max_height_ratio!r}")
        ratio = np.abs(np.log(d[None, :, 3] / t[:, None, 3]))
        allowed &= ratio <= np.log(max_height_ratio)
    return np.where(allowed, cost, GATED)


def associate(tracks, detections, *, min_iou: float = 0.1, max_distance: float = 0.5,
              extra: np.ndarray | None = None, max_height_ratio: float = 0.0) -> Assignment:
    """Match predicted track boxes to detected boxes (see the module docstring).

    ``tracks`` and ``detections`` are ``(n, 4)`` / ``(m, 4)`` ``(x, y, w, h)`` arrays in
    the same pixel frame; ``min_iou`` and ``max_distance`` (in track-box diagonals) set the
    gate. ``extra``: an ``(n, m)`` cost added to the pairs inside the gate (the tracker's
    appearance term); it never lets a pair outside the gate in. Every index appears
    exactly once in the result.
    """
    cost = cost_matrix(tracks, detections, min_iou=min_iou, max_distance=max_distance,
                       max_height_ratio=max_height_ratio)
    if extra is not None:
        cost = np.where(cost < GATED, cost + extra, GATED)
    n, m = cost.shape
    matches: list[tuple[int, int]] = []
    if n and m:
        rows, cols = linear_sum_assignment(cost)
        matches = [(int(r), int(c)) for r, c in zip(rows, cols, strict=True)
                   if cost[r, c] < GATED]
    matched_t = {r for r, _ in matches}
    matched_d = {c for _, c in matches}
    return Assignment(
        matches=tuple(sorted(matches)),
        unmatched_tracks=tuple(i for i in range(n) if i not in matched_t),
        unmatched_detections=tuple(j for j in range(m) if j not in matched_d),
    )
