"""People found by OpenCV's Dalal-Triggs HOG detector, only where the foreground is.

`HogPeople.find(frame, regions)` runs ``cv2.HOGDescriptor`` with the linear SVM OpenCV
4.x ships (``HOGDescriptor_getDefaultPeopleDetector``, trained on INRIA pedestrians; the
weights are inside the opencv wheel, nothing is downloaded) on each region of the frame
(the background model's blobs and the tracks' predicted boxes, padded), not the whole
frame: on a static camera the people are where the foreground is, and a region's height
bounds the heights worth scanning (a person in a blob is at most as tall as the padded
blob and, the blob being that person or a group of people at about the same depth, at
least ``min_fraction`` of it). Each region is resized so its smallest person height
fills the detector's 128-pixel window, then scanned at growing scales (``scale_step``).
Detections of all regions go through one greedy non-maximum suppression
(``nms_iou``), are mapped to the person's extent by `BoxCalibration` and kept within
``[min_height_px, max_height_px]``.

The 64 x 128 window has margins around the person it was trained on: its box is
about twice as wide and a quarter taller than the person. `BoxCalibration` maps it to
the person's box (the centre shift and the size ratios, `fit_calibration`); the
defaults were fitted on TUD-Campus and checked on TUD-Stadtmitte (docs/tracking.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from stare.vision.tracking.assignment import iou_matrix

#: The HOG people detector's window (width, height), OpenCV's default descriptor.
WINDOW = (64, 128)


@dataclass(frozen=True)
class BoxCalibration:
    """Person box from a detector box: centre moved by ``(dx * w, dy * h)``, size scaled by
    ``(width, height)``."""

    # fitted on TUD-Campus by benchmarks/hog_calibration.py (197 pairs; dx 0.0001,
    # dy -0.0086, width 0.604, height 0.756), rounded: on TUD-Stadtmitte it matches 66 % of
    # the annotated boxes at IoU >= 0.5 (the raw windows 5 %)
    dx: float = 0.0
    dy: float = -0.01
    width: float = 0.60
    height: float = 0.76

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"BoxCalibration.{name} must be > 0, got {value!r}")

    def apply(self, boxes) -> np.ndarray:
        """``(n, 4)`` ``(x, y, w, h)`` detector boxes -> person boxes."""
        b = np.asarray(boxes, dtype=float).reshape(-1, 4)
        cx = b[:, 0] + b[:, 2] * (0.5 + self.dx)
        cy = b[:, 1] + b[:, 3] * (0.5 + self.dy)
        w, h = b[:, 2] * self.width, b[:, 3] * self.height
        return np.stack([cx - w / 2, cy - h / 2, w, h], axis=1)


def fit_calibration(detections, truths, *, min_iou: float = 0.5,
                    rounds: int = 3) -> tuple[BoxCalibration, int]:
    """The `BoxCalibration` that best maps detector boxes to annotated person boxes, and
    the number of pairs it was fitted on.

    ``detections`` and ``truths``: per frame, ``(n, 4)`` box arrays. Each round pairs every
    annotated box with the detection whose calibrated box (by the previous round's
    calibration, the default one first) overlaps it most (IoU >= ``min_iou``), and takes
    the medians of the pairs' centre shifts and size ratios (medians: a few wrong pairs,
    a person half hidden, do not pull them)."""
    cal = BoxCalibration()
    pairs: list[tuple[np.ndarray, np.ndarray]] = []
    for _ in range(rounds):
        pairs = []
        for dets, gts in zip(detections, truths, strict=True):
            d = np.asarray(dets, dtype=float).reshape(-1, 4)
            g = np.asarray(gts, dtype=float).reshape(-1, 4)
            if not len(d) or not len(g):
                continue
            iou = iou_matrix(g, cal.apply(d))
            for a in range(len(g)):
                b = int(np.argmax(iou[a]))
                if iou[a, b] >= min_iou:
                    pairs.append((d[b], g[a]))
        if not pairs:
            raise ValueError("no detection overlaps an annotated box: nothing to fit")
        d = np.array([p[0] for p in pairs])
        g = np.array([p[1] for p in pairs])
        cal = BoxCalibration(
            dx=float(np.median((g[:, 0] + g[:, 2] / 2 - d[:, 0] - d[:, 2] / 2) / d[:, 2])),
            dy=float(np.median((g[:, 1] + g[:, 3] / 2 - d[:, 1] - d[:, 3] / 2) / d[:, 3])),
            width=float(np.median(g[:, 2] / d[:, 2])),
            height=float(np.median(g[:, 3] / d[:, 3])))
    return cal, len(pairs)


@dataclass(frozen=True)
class HogConfig:
    """Settings of `HogPeople` (heights in full-resolution pixels).

    ``every``: the detector runs on every k-th tracked frame; the Kalman filters carry the
    tracks in between. ``min_height_px`` / ``max_height_px``: the person heights the view
    has (48 px: HOG's features need about that much of a person; a far, lower bound
    costs more scanning). ``min_fraction``: a region's people are at least this share of
    its height; ``track_fraction``: a track's person is at least this share of its
    predicted height (sizes change slowly). ``min_foreground``: a detection with less
    than this share of foreground pixels starts no track and updates none but a track
    it overlaps (`LiveTracker`): a poster, a pole or a shop window the detector takes
    for a person never moves, a person standing still has a track already.
    ``hit_threshold``: the SVM margin a window needs (0: OpenCV's).
    ``group_threshold``: OpenCV's grouping of overlapping windows (a person makes
    several neighbouring hits; a lone hit is mostly clutter: 1 keeps groups of 2 or
    more). ``nms_iou``: detections overlapping more than this are one person.
    ``stride_px``: window stride (8: one HOG cell). ``pad``: how far each region is
    widened (share of its height on each side) so a person at its edge still fits the
    window with its margins. ``whole_frame``: scan the whole frame while the background
    model is still being learnt (its first frames), instead of finding nobody.
    """

    every: int = 2
    min_height_px: float = 48.0
    max_height_px: float = 600.0
    min_fraction: float = 0.4
    track_fraction: float = 0.7
    min_foreground: float = 0.15
    hit_threshold: float = 0.0
    group_threshold: int = 1
    nms_iou: float = 0.4
    stride_px: int = 8
    scale_step: float = 1.05
    pad: float = 0.25
    whole_frame: bool = True
    calibration: BoxCalibration = field(default_factory=BoxCalibration)

    def __post_init__(self) -> None:
        for name in ("every", "stride_px"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"HogConfig.{name} must be an integer >= 1, got {value!r}")
        if isinstance(self.group_threshold, bool) or not isinstance(self.group_threshold, int) \
                or self.group_threshold < 0:
            raise ValueError(f"HogConfig.group_threshold must be an integer >= 0, "
                             f"got {self.group_threshold!r}")
        if not 0 < self.min_height_px < self.max_height_px:
            raise ValueError(f"HogConfig heights must satisfy 0 < min_height_px < "
                             f"max_height_px, got {self.min_height_px!r}, "
                             f"{self.max_height_px!r}")
        for name in ("min_fraction", "track_fraction", "nms_iou"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"HogConfig.{name} must be in (0, 1], "
                                 f"got {getattr(self, name)!r}")
        if not 0 <= self.min_foreground <= 1:
            raise ValueError(f"HogConfig.min_foreground must be in [0, 1], "
                             f"got {self.min_foreground!r}")
        if not 1 < self.scale_step <= 2 or not 0 <= self.pad <= 2:
            raise ValueError("HogConfig.scale_step must be in (1, 2] and pad in [0, 2]")


class HogPeople:
    """The HOG people detector run on regions of a frame (see the module docstring)."""

    def __init__(self, config: HogConfig | None = None) -> None:
        self.config = config or HogConfig()
        if not hasattr(cv2, "HOGDescriptor"):
            raise RuntimeError("this OpenCV has no HOGDescriptor (removed in OpenCV 5): "
                               "install opencv-python-headless<5")
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())
        # the person's share of the window's height, from the calibration (~0.77)
        self._person_in_window = WINDOW[1] * self.config.calibration.height

    def find(self, frame: np.ndarray, regions, scale: float = 1.0,
             tracks=()) -> np.ndarray:
        """Person boxes ``(n, 4)`` in ``frame`` px, searched in ``regions`` (``(x, y, w, h)``
        frame px, foreground blobs; None: the whole frame) and around ``tracks`` (the
        predicted person boxes of the tracks, frame px: their person is searched for at
        heights from ``track_fraction`` of theirs). ``scale``: frame px per
        full-resolution px."""
        c = self.config
        people = c.calibration.apply(self.find_windows(frame, regions, scale, tracks))
        sizes = people[:, 3]
        return people[(sizes >= c.min_height_px * scale) & (sizes <= c.max_height_px * scale)]

    def find_windows(self, frame: np.ndarray, regions, scale: float = 1.0,
                     tracks=()) -> np.ndarray:
        """The detector's own boxes (windows, before `BoxCalibration`) after the
        non-maximum suppression; arguments as `find`."""
        c = self.config
        H, W = frame.shape[:2]
        lo_px, hi_px = c.min_height_px * scale, c.max_height_px * scale
        if regions is None:
            searched = [((0.0, 0.0, float(W), float(H)), lo_px)]
        else:
            searched = _merge(
                [(r, max(lo_px, c.min_fraction * r[3] / (1 + 2 * c.pad)))
                 for r in _padded(regions, c.pad, W, H)]
                + [(r, max(lo_px, c.track_fraction * r[3] / (1 + 2 * c.pad)))
                   for r in _padded(tracks, c.pad, W, H)])
        boxes, scores = [], []
        for region, lowest in searched:
            if lowest > min(region[3], hi_px):
                continue
            got, weights = self._scan(frame, region, lowest)
            boxes.extend(got)
            scores.extend(weights)
        if not boxes:
            return np.zeros((0, 4))
        return np.array(boxes)[_nms(np.array(boxes), np.array(scores), c.nms_iou)]

    def _scan(self, frame, region, lowest: float):
        c = self.config
        x0, y0 = int(region[0]), int(region[1])
        x1 = int(math.ceil(region[0] + region[2]))
        y1 = int(math.ceil(region[1] + region[3]))
        crop = frame[y0:y1, x0:x1]
        f = self._person_in_window / lowest  # the smallest person fills the window
        size = (max(1, round(crop.shape[1] * f)), max(1, round(crop.shape[0] * f)))
        image = cv2.resize(crop, size, interpolation=cv2.INTER_AREA if f < 1
                           else cv2.INTER_LINEAR)
        # a region narrower or lower than the window is widened with its own edge pixels
        bottom, right = max(0, WINDOW[1] - size[1]), max(0, WINDOW[0] - size[0])
        if bottom or right:
            image = cv2.copyMakeBorder(image, 0, bottom, 0, right, cv2.BORDER_REPLICATE)
        rects, weights = self._hog.detectMultiScale(
            image, hitThreshold=c.hit_threshold, winStride=(c.stride_px, c.stride_px),
            padding=(0, 0), scale=c.scale_step, groupThreshold=c.group_threshold)
        if not len(rects):
            return [], []
        rects = np.asarray(rects, dtype=float) / f
        rects[:, 0] += x0
        rects[:, 1] += y0
        return list(rects), list(np.asarray(weights, dtype=float).ravel())


def _padded(regions, pad: float, W: int, H: int) -> list[tuple[float, float, float, float]]:
    out = []
    for x, y, w, h in np.asarray(regions, dtype=float).reshape(-1, 4):
        m = pad * h  # by the height: a person is ~2.5 times taller than wide
        x0, y0 = max(0.0, x - m), max(0.0, y - m)
        x1, y1 = min(float(W), x + w + m), min(float(H), y + h + m)
        if x1 > x0 and y1 > y0:
            out.append((x0, y0, x1 - x0, y1 - y0))
    return out


def _merge(regions: list[tuple[tuple[float, float, float, float], float]]):
    """``(region, lowest person height)`` pairs whose regions overlap joined into their
    bounding box with the lower of the two heights (until none overlap), so no pixel is
    scanned twice at the same scale."""
    rects = [(list(r), lo) for r, lo in regions]
    merged = True
    while merged and len(rects) > 1:
        merged = False
        for i in range(len(rects)):
            for j in range(i + 1, len(rects)):
                (a, la), (b, lb) = rects[i], rects[j]
                x0, y0 = min(a[0], b[0]), min(a[1], b[1])
                x1 = max(a[0] + a[2], b[0] + b[2])
                y1 = max(a[1] + a[3], b[1] + b[3])
                # the scan's cost grows with the region's area over the squared smallest
                # height (it is resized so that height fills the window): two regions
                # become one only where one scan costs less than both
                if a[0] < b[0] + b[2] and b[0] < a[0] + a[2] \
                        and a[1] < b[1] + b[3] and b[1] < a[1] + a[3] \
                        and (x1 - x0) * (y1 - y0) / min(la, lb) ** 2 \
                        < a[2] * a[3] / la ** 2 + b[2] * b[3] / lb ** 2:
                    rects[i] = ([x0, y0, x1 - x0, y1 - y0], min(la, lb))
                    del rects[j]
                    merged = True
                    break
            if merged:
                break
    return [(tuple(r), lo) for r, lo in rects]


def _nms(boxes: np.ndarray, scores: np.ndarray, max_iou: float) -> list[int]:
    """Greedy non-maximum suppression: indices kept, best score first."""
    order = list(np.argsort(-scores, kind="stable"))
    keep: list[int] = []
    while order:
        i = order.pop(0)
        keep.append(int(i))
        if order:
            iou = iou_matrix(boxes[[i]], boxes[order])[0]
            order = [k for k, v in zip(order, iou, strict=True) if v <= max_iou]
    return keep
