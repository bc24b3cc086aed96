"""People inside foreground blobs: learnt window scoring and non-maximum suppression.

A foreground blob is often not one person: someone getting out of a car is merged with
the open door, someone at a trunk with the lid or the box they carry, two people
passing each other with each other, and a blob can be a door or a lid alone. Rather
than taking each blob's box as a detection, `PersonWindows.find` searches each blob for
the windows that look like one whole person:

1. candidates (`candidate_windows`): heights of 100, 85, 70 and 55 % of the blob's
   (at least ``MIN_HEIGHT_PX``), widths of 0.25, 0.35, 0.5 and 0.7 times the height
   (none much wider than the blob), slid over the blob in quarter-width and
   sixth-height steps, plus the blob's own box;
2. features (`window_features`), read from the integral image of three maps of the
   preview: the foreground mask, the still foreground (`BlobDetector.still`: an open
   door, a lid, a box set down) and the moved pixels (`BlobDetector.moved`: changed
   since the previous preview: limbs, a gait). Per map, the fraction of each cell of
   a 3 x 5 grid over the window; the foreground fraction of four strips around it
   (left and right 0.3 widths, above and below 0.15 heights: a lone person has
   background around them); and its geometry (log height, width / height, the bottom
   edge's height in the frame, height and width relative to the blob's, and log height
   minus log bottom edge: people lower in the view are larger);
3. scores: `PersonWindowModel`, a one-hidden-layer perceptron on the standardised
   features (weights learnt by `stare.vision.tracking.person_training` on generated clips
   with exact boxes), probability that the window is one person's visible box;
4. greedy non-maximum suppression over all blobs of the frame: the best window above
   ``threshold``, then the next best overlapping every kept one by at most ``overlap``
   IoU, and so on.

Everything is vectorised over the candidates of a frame (a few thousand).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.special import expit

from stare.vision.model_files import check_npz, read_json

__all__ = ["MODEL_FORMAT", "PersonWindowModel", "PersonWindows", "blob_candidates",
           "candidate_windows", "map_integral", "suppress", "window_features",
           "default_model_dir", "feature_names"]

MODEL_FORMAT = 1
MIN_HEIGHT_PX = 10.0
GRID_X, GRID_Y = 3, 5
HEIGHTS = (1.0, 0.85, 0.7, 0.55)
ASPECTS = (0.25, 0.35, 0.5, 0.7)
MAPS = ("foreground", "still", "moved")
STRIPS = ("left", "right", "above", "below")
GEOMETRY = ("log_height", "aspect", "bottom", "height_in_blob", "width_in_blob",
            "log_height_minus_log_bottom")


def feature_names() -> list[str]:
    """The names of `window_features`' columns, in order."""
    cells = [f"{m}_{i}_{j}" for m in MAPS for j in range(GRID_Y) for i in range(GRID_X)]
    return cells + [f"foreground_{s}" for s in STRIPS] + list(GEOMETRY)


def default_model_dir() -> Path:
    """The model shipped with the source tree (``models/person-windows``)."""
    return Path(__file__).resolve().parents[3] / "models" / "person-windows"


def candidate_windows(blob, frame_wh: tuple[int, int]) -> np.ndarray:
    """Step 1 of the module docstring for one blob box ``(x, y, w, h)``: an ``(n, 4)``
    array of windows, shifted inside the frame, the blob's own box first."""
    return blob_candidates([blob], frame_wh)[0]


def blob_candidates(blobs, frame_wh: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Every blob's `candidate_windows`, blob after blob, and the blob of each (both
    ``(n, 4)``); vectorised over the blobs and the window shapes."""
    blobs = np.asarray(blobs, dtype=float).reshape(-1, 4)
    n_shapes = len(HEIGHTS) * len(ASPECTS)
    if len(blobs) == 0:
        return np.zeros((0, 4)), np.zeros((0, 4))
    W, H = frame_wh
    bx, by, bw, bh = (np.repeat(blobs[:, k], n_shapes) for k in range(4))
    h = bh * np.repeat(np.tile(HEIGHTS, len(blobs)), len(ASPECTS))
    w = h * np.tile(ASPECTS, len(blobs) * len(HEIGHTS))
    ok = (h >= MIN_HEIGHT_PX) & (w <= 1.15 * bw + 2)
    sx, sy = np.maximum(1.0, w / 4), np.maximum(1.0, h / 6)
    x0, x1 = bx - 0.1 * w, bx + bw - 0.9 * w + 1e-9
    y0, y1 = by - 0.05 * h, by + bh - 0.95 * h + 1e-9
    # as many as np.arange(x0, x1, sx) has, or one centred on the blob where it has none
    nx = np.maximum(0, np.ceil((x1 - x0) / sx)).astype(np.intp)
    ny = np.maximum(0, np.ceil((y1 - y0) / sy)).astype(np.intp)
    x0 = np.where(nx > 0, x0, bx + (bw - w) / 2)
    y0 = np.where(ny > 0, y0, by + (bh - h) / 2)
    nx, ny = np.maximum(nx, 1), np.maximum(ny, 1)
    count = np.where(ok, nx * ny, 0)
    # each blob's block: its own box, then its shapes' windows (row by row)
    count = np.insert(count.reshape(len(blobs), n_shapes), 0, 1, axis=1).ravel()
    shape = np.repeat(np.arange(count.size), count)
    local = np.arange(shape.size) - np.repeat(np.cumsum(count) - count, count)
    own = shape % (n_shapes + 1) == 0
    k = shape - shape // (n_shapes + 1) - 1  # index into the per-shape arrays
    k[own] = 0
    gx, gy = local % nx[k], local // nx[k]
    out = np.stack([x0[k] + gx * sx[k], y0[k] + gy * sy[k], w[k], h[k]], axis=1)
    owners = blobs[shape // (n_shapes + 1)]
    out[own] = owners[own]
    out[:, 2] = np.minimum(out[:, 2], W)
    out[:, 3] = np.minimum(out[:, 3], H)
    out[:, 0] = np.clip(out[:, 0], 0, W - out[:, 2])
    out[:, 1] = np.clip(out[:, 1], 0, H - out[:, 3])
    return out, owners


def map_integral(mask: np.ndarray, still: np.ndarray | None,
                 moved: np.ndarray | None) -> np.ndarray:
    """The ``(H + 1, W + 1, 3)`` integral image of the foreground, still-foreground and
    moved maps (nonzero = set; a missing map counts as empty)."""
    fg = mask > 0
    zeros = np.zeros_like(fg)
    st = fg & (still > 0) if still is not None else zeros
    mv = (moved > 0) if moved is not None else zeros
    # booleans viewed as 0/1 bytes and merged: half the time of stacking and casting
    return cv2.integral(cv2.merge([fg.view(np.uint8), st.view(np.uint8), mv.view(np.uint8)]))


def window_features(integral: np.ndarray, windows: np.ndarray,
                    blobs: np.ndarray) -> np.ndarray:
    """Step 2: the ``(n, len(feature_names()))`` features of ``windows`` (``(n, 4)``),
    each inside the blob box on the same row of ``blobs`` (``(n, 4)``)."""
    H, W = integral.shape[0] - 1, integral.shape[1] - 1
    flat = integral.reshape(-1, integral.shape[2])
    n = len(windows)

    def at(yy, xx, maps=flat):  # integral values at (row, column) index arrays: np.take on
        # the flattened image is several times faster than 2-D fancy indexing; the
        # differences stay integers (exact) until the division
        out = np.take(maps, (yy * (W + 1) + xx).ravel(), axis=0)
        return out.reshape(*np.broadcast(yy, xx).shape, *maps.shape[1:])

    x, y, w, h = windows.T
    xe = np.clip(np.rint(x[:, None] + w[:, None] * np.arange(GRID_X + 1) / GRID_X),
                 0, W).astype(np.intp)
    ye = np.clip(np.rint(y[:, None] + h[:, None] * np.arange(GRID_Y + 1) / GRID_Y),
                 0, H).astype(np.intp)
    # cells: one gather of the grid's corners, then differences along both axes
    corners = at(ye[:, :, None], xe[:, None, :])  # (n, GRID_Y + 1, GRID_X + 1, maps)
    sums = corners[:, 1:, 1:] - corners[:, :-1, 1:] - corners[:, 1:, :-1] + corners[:, :-1, :-1]
    area = np.maximum(1, np.diff(ye, axis=1)[:, :, None] * np.diff(xe, axis=1)[:, None, :])
    cells = (sums / area[..., None]).transpose(0, 3, 1, 2).reshape(n, -1)
    X0, Y0 = np.rint(x).astype(np.intp), np.rint(y).astype(np.intp)
    X1, Y1 = np.rint(x + w).astype(np.intp), np.rint(y + h).astype(np.intp)
    dw = np.maximum(1, np.rint(0.3 * w)).astype(np.intp)
    dh = np.maximum(1, np.rint(0.15 * h)).astype(np.intp)
    # the four strips around the window: (n, 4) corners each, foreground map only
    a0 = np.clip(np.stack([X0 - dw, X1, X0, X0], axis=1), 0, W)
    a1 = np.clip(np.stack([X0, X1 + dw, X1, X1], axis=1), 0, W)
    b0 = np.clip(np.stack([Y0, Y0, Y0 - dh, Y1], axis=1), 0, H)
    b1 = np.clip(np.stack([Y1, Y1, Y0, Y1 + dh], axis=1), 0, H)
    fg_map = np.ascontiguousarray(flat[:, 0])
    fg = at(b1, a1, fg_map) - at(b0, a1, fg_map) - at(b1, a0, fg_map) + at(b0, a0, fg_map)
    strips = fg / np.maximum(1, (a1 - a0) * (b1 - b0))
    bottom = (y + h) / H
    geometry = np.stack([np.log(h), w / h, bottom, h / blobs[:, 3], w / blobs[:, 2],
                         np.log(h) - np.log(np.maximum(1.0, bottom * 100))], axis=1)
    return np.concatenate([cells, strips, geometry], axis=1)


@dataclass(frozen=True)
class PersonWindowModel:
    """Step 3: ``p = sigmoid(w2 . relu(w1 (f - mean) / scale + b1) + b2)``.

    ``mean``/``scale``: per feature; ``w1``: ``(features, hidden)``; ``w2``:
    ``(hidden,)``. ``meta``: what `save` writes next to the arrays (training data and
    scores), kept as read.
    """

    mean: np.ndarray
    scale: np.ndarray
    w1: np.ndarray
    b1: np.ndarray
    w2: np.ndarray
    b2: float
    meta: dict

    def __post_init__(self) -> None:
        n = len(feature_names())
        shapes = {"mean": (n,), "scale": (n,), "w1": (n, self.w1.shape[-1]),
                  "b1": (self.w1.shape[-1],), "w2": (self.w1.shape[-1],)}
        for name, shape in shapes.items():
            value = getattr(self, name)
            if value.shape != shape or not np.all(np.isfinite(value)):
                raise ValueError(f"person-window model: {name} must be a finite array of "
                                 f"shape {shape} (features: {n}), got {value.shape}")
        if not np.all(self.scale > 0):
            raise ValueError("person-window model: every scale must be > 0")
        if not math.isfinite(self.b2):
            raise ValueError("person-window model: b2 must be finite")
        # the standardisation folded into the first layer: one matrix product per call
        object.__setattr__(self, "_w1", self.w1 / self.scale[:, None])
        object.__setattr__(self, "_b1", self.b1 - (self.mean / self.scale) @ self.w1)

    def score(self, features: np.ndarray) -> np.ndarray:
        """Probability per row of ``features`` that the window is one person."""
        hidden = features @ self._w1
        hidden += self._b1
        np.maximum(hidden, 0.0, out=hidden)
        return expit(hidden @ self.w2 + self.b2)

    def save(self, directory: str | Path) -> None:
        """Write ``model.json`` (format, features, meta) and ``arrays.npz``."""
        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        np.savez(d / "arrays.npz", mean=self.mean, scale=self.scale, w1=self.w1, b1=self.b1,
                 w2=self.w2, b2=np.array([self.b2]))
        doc = {"format": MODEL_FORMAT, "kind": "person-windows", "features": feature_names(),
               **self.meta}
        (d / "model.json").write_text(json.dumps(doc, indent=1) + "\n")

    @classmethod
    def load(cls, directory: str | Path) -> PersonWindowModel:
        """Read a model `save` wrote; a clear ``ValueError`` naming the file otherwise."""
        d = Path(directory)
        meta_path, arrays_path = d / "model.json", d / "arrays.npz"
        for p in (meta_path, arrays_path):
            if not p.is_file():
                raise ValueError(f"{p}: no such file (a person-window model directory holds "
                                 f"model.json and arrays.npz; train one with "
                                 f"`stare train-persons`)")
        try:
            doc = read_json(meta_path)
        except (OSError, ValueError) as exc:  # bad JSON or UTF-8, nested too deeply
            raise ValueError(f"{meta_path}: not readable JSON ({exc})") from None
        if not isinstance(doc, dict) or doc.get("kind") != "person-windows":
            raise ValueError(f"{meta_path}: not a person-window model (kind must be "
                             f"'person-windows')")
        if doc.get("format") != MODEL_FORMAT:
            raise ValueError(f"{meta_path}: format {doc.get('format')!r} is not supported "
                             f"(this version reads format {MODEL_FORMAT}); retrain it")
        if doc.get("features") != feature_names():
            raise ValueError(f"{meta_path}: its features differ from this version's "
                             f"({len(feature_names())} named in feature_names()); retrain it")
        check_npz(arrays_path)  # a ValueError naming the file and the limit, before loading
        try:
            with np.load(arrays_path, allow_pickle=False) as z:
                arrays = {k: np.asarray(z[k], dtype=np.float64)
                          for k in ("mean", "scale", "w1", "b1", "w2", "b2")}
        except (OSError, ValueError, KeyError) as exc:
            raise ValueError(f"{arrays_path}: not a person-window array file ({exc})") from None
        meta = {k: v for k, v in doc.items() if k not in ("format", "kind", "features")}
        b2 = arrays.pop("b2").reshape(-1)
        if b2.size != 1:
            raise ValueError(f"{arrays_path}: b2 must hold one value")
        try:
            return cls(b2=float(b2[0]), meta=meta, **arrays)
        except ValueError as exc:
            raise ValueError(f"{arrays_path}: {exc}") from None


def suppress(windows: np.ndarray, scores: np.ndarray, threshold: float,
             overlap: float) -> np.ndarray:
    """Step 4: indices of the windows kept, best first."""
    order = np.flatnonzero(scores >= threshold)
    order = order[np.argsort(-scores[order], kind="stable")]
    if order.size == 0:
        return order
    b = windows[order]
    x1, y1 = b[:, 0] + b[:, 2], b[:, 1] + b[:, 3]
    iw = np.clip(np.minimum(x1[:, None], x1) - np.maximum(b[:, None, 0], b[:, 0]), 0, None)
    ih = np.clip(np.minimum(y1[:, None], y1) - np.maximum(b[:, None, 1], b[:, 1]), 0, None)
    inter = iw * ih
    area = b[:, 2] * b[:, 3]
    iou = inter / (area[:, None] + area - inter)
    keep: list[int] = []
    alive = np.ones(order.size, bool)
    for k in range(order.size):
        if alive[k]:
            keep.append(k)
            alive &= iou[k] <= overlap
    return order[keep]


class PersonWindows:
    """Steps 1-4 per frame: ``find(blobs, mask, still, moved)`` returns the person
    windows ``(n, 4)`` (preview px) found in the blob boxes ``blobs``."""

    def __init__(self, model: PersonWindowModel, *, threshold: float = 0.85,
                 overlap: float = 0.3) -> None:
        if not 0 < threshold < 1:
            raise ValueError(f"threshold must be in (0, 1), got {threshold!r}")
        if not 0 <= overlap < 1:
            raise ValueError(f"overlap must be in [0, 1), got {overlap!r}")
        self.model = model
        self.threshold = float(threshold)
        self.overlap = float(overlap)

    def find(self, blobs, mask: np.ndarray, still: np.ndarray | None,
             moved: np.ndarray | None) -> np.ndarray:
        blobs = np.asarray(blobs, dtype=float).reshape(-1, 4)
        windows, owners = blob_candidates(blobs, (mask.shape[1], mask.shape[0]))
        if len(windows) == 0:
            return np.zeros((0, 4))
        features = window_features(map_integral(mask, still, moved), windows, owners)
        keep = suppress(windows, self.model.score(features), self.threshold, self.overlap)
        return windows[keep]
