"""Moving blobs from a static camera: MOG2 background subtraction and connected components.

Start-up (`BlobConfig.bootstrap_frames`, in video frames: fed every k-th frame, the
detector buffers a k-th as many): the first frames are only buffered; their
per-pixel median, in which people walking through do not appear, becomes MOG2's initial
background (learning rate 1). Starting from the first frame instead would put everyone
visible in it into the background and leave a "ghost" blob where each of them stood.

Then per frame (`BlobDetector.detect`):

1. ``cv2.createBackgroundSubtractorMOG2`` gives a foreground mask with shadows marked 127
   (``detectShadows``); only the 255 pixels are kept, so cast shadows do not widen boxes.
   ``shadow_threshold`` 0.8 (MOG2's default is 0.5) counts only pixels at 80-100 % of the
   background's brightness as shadow: dark clothes on grey asphalt are darker than that
   and would otherwise be cut out of the person.
2. A morphological opening (``open_px`` square) removes sensor-noise speckles, then a
   closing with a tall ellipse (``close_px`` wide, twice as high) joins a person's head,
   torso and legs, which the subtractor often returns as separate pieces.
3. ``cv2.connectedComponentsWithStats`` (8-connected) gives one box per component;
   components smaller than ``min_area_px``, larger than ``max_area_fraction`` of the
   frame, or flatter than ``min_aspect`` (height / width; 0 by default: a person merged
   with an open door or trunk lid makes a wide blob, and the tracker's mask fit finds the
   person in it) are dropped.
4. ``still`` (with ``still_frames``): the foreground pixels whose value has stayed within
   ``still_diff`` (every channel) of the previous frame's for ``still_frames`` frames
   or more. An open door, a trunk lid, a box set down are such; a person, even one
   standing at a car, keeps changing somewhere (limbs, gait) and sensor noise flickers
   over the rest. The tracker's mask fit ignores them (`LiveTrackerConfig.still_weight`).
   Dropping them from the blobs instead cut people standing still out of them.
5. ``moved``: the pixels (foreground or not) where some channel differs from the
   previous frame's by more than ``moved_diff``: limbs and gaits, for
   `stare.vision.tracking.persons`.

Sizes are in pixels of the frame handed in (the low-resolution preview); the tracker
scales them back to full resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np


@dataclass(frozen=True)
class BlobConfig:
    """Settings of `BlobDetector` (pixels of the frame it is given).

    ``mixtures``: MOG2's Gaussians per pixel (3; OpenCV's default is 5): the parking lot's
    pixels need few, and with more, someone standing at a trunk becomes one of the
    background's modes sooner (docs/tracking.md: higher IDF1 on the generated
    scenes with 3, and less work per frame).
    ``history``/``var_threshold``: MOG2's model length (frames) and squared Mahalanobis
    threshold (8, below MOG2's 16: trousers nearly as grey as the asphalt still count as
    foreground; the sensor noise stays below it). ``bootstrap_frames``: frames whose
    median starts the background model (no blobs are reported for them; 0 = start from
    the first frame, 1/n learning over ``history``). ``learning_rate``: MOG2's rate
    afterwards (-1 = automatic).
    ``background_ratio``: MOG2's weight share of the background components: a pixel that
    changed and stayed joins the background once its new component's weight
    ``1 - (1 - rate)^n`` exceeds ``1 - background_ratio``; at rate 0.002 and ratio 0.7
    that takes ~180 frames (6 s at 30 fps), so a person standing at a trunk stays
    foreground that long. ``still_frames`` (0 = off) and ``still_diff``: step 4;
    ``moved_diff``: step 5.
    """

    history: int = 300
    mixtures: int = 3
    var_threshold: float = 8.0
    detect_shadows: bool = True
    shadow_threshold: float = 0.8
    bootstrap_frames: int = 30
    bootstrap_stride: int = 1
    learning_rate: float = 0.002
    background_ratio: float = 0.7
    open_px: int = 3
    close_px: int = 7
    min_area_px: float = 200.0
    max_area_fraction: float = 0.25
    min_aspect: float = 0.0
    still_frames: int = 30
    still_diff: int = 12
    moved_diff: int = 15

    def __post_init__(self) -> None:
        _positive_int("still_frames", self.still_frames, zero=True)
        _positive_int("still_diff", self.still_diff)
        _positive_int("moved_diff", self.moved_diff)
        _positive_int("history", self.history)
        _positive_int("mixtures", self.mixtures)
        _positive_int("open_px", self.open_px, zero=True)
        _positive_int("close_px", self.close_px, zero=True)
        _positive_int("bootstrap_frames", self.bootstrap_frames, zero=True)
        _positive_int("bootstrap_stride", self.bootstrap_stride)
        if not 0 < self.shadow_threshold < 1:
            raise ValueError(f"shadow_threshold must be in (0, 1), got {self.shadow_threshold!r}")
        if not (math.isfinite(self.var_threshold) and self.var_threshold > 0):
            raise ValueError(f"var_threshold must be > 0, got {self.var_threshold!r}")
        if not (self.learning_rate == -1 or 0 <= self.learning_rate <= 1):
            raise ValueError(f"learning_rate must be -1 (auto) or in [0, 1], "
                             f"got {self.learning_rate!r}")
        if not 0 < self.background_ratio <= 1:
            raise ValueError(f"background_ratio must be in (0, 1], "
                             f"got {self.background_ratio!r}")
        if not (math.isfinite(self.min_area_px) and self.min_area_px >= 1):
            raise ValueError(f"min_area_px must be >= 1, got {self.min_area_px!r}")
        if not 0 < self.max_area_fraction <= 1:
            raise ValueError(f"max_area_fraction must be in (0, 1], "
                             f"got {self.max_area_fraction!r}")
        if not (math.isfinite(self.min_aspect) and self.min_aspect >= 0):
            raise ValueError(f"min_aspect must be >= 0, got {self.min_aspect!r}")


def _positive_int(name: str, value, *, zero: bool = False) -> None:
    low = 0 if zero else 1
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")


class BlobDetector:
    """Foreground blobs of successive frames of one static view (see the module doc).

    Feed every frame in order to `detect`; it returns an ``(n, 4)`` float array of
    ``(x, y, w, h)`` boxes in the frame's pixels. ``mask`` is the last cleaned mask.
    """

    def __init__(self, config: BlobConfig | None = None) -> None:
        self.config = config or BlobConfig()
        c = self.config
        self._mog = cv2.createBackgroundSubtractorMOG2(
            history=c.history, varThreshold=c.var_threshold, detectShadows=c.detect_shadows)
        self._mog.setNMixtures(c.mixtures)
        self._mog.setBackgroundRatio(c.background_ratio)
        self._mog.setShadowThreshold(c.shadow_threshold)
        self._open = (cv2.getStructuringElement(cv2.MORPH_RECT, (c.open_px, c.open_px))
                      if c.open_px > 1 else None)
        self._close = (cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (c.close_px, 2 * c.close_px))
                       if c.close_px > 1 else None)
        self._shape: tuple[int, ...] | None = None
        self._buffer: list[np.ndarray] | None = [] if c.bootstrap_frames else None
        self.frames_seen = 0
        self._video_frames = 0  # frames_seen counting the frames skipped between calls
        self.mask: np.ndarray | None = None
        self.still: np.ndarray | None = None
        self.moved: np.ndarray | None = None
        self._age: np.ndarray | None = None
        self._previous: np.ndarray | None = None

    @property
    def ready(self) -> bool:
        """True once the background model exists (after the bootstrap frames)."""
        return self._buffer is None

    def detect(self, frame: np.ndarray, protect=(), *, frames: int = 1) -> np.ndarray:
        """Update the background model with ``frame`` and return its blobs' boxes.

        ``frames``: video frames since the previous call (a tracker fed every k-th frame
        passes k): the model learns ``1 - (1 - learning_rate) ** frames`` from this frame,
        so it forgets at the same pace per second whatever the frame stride.

        ``frame``: uint8, ``(H, W, 3)`` BGR or ``(H, W)`` grey, the same size every call.
        ``protect``: ``(x, y, w, h)`` boxes (frame px) whose pixels the model does not
        learn from this frame (selective update): the foreground is found on ``frame``
        without learning, then the model learns from ``frame`` with those boxes replaced
        by its current background image.
        """
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 \
                or frame.ndim not in (2, 3) or (frame.ndim == 3 and frame.shape[2] != 3) \
                or frame.shape[0] < 2 or frame.shape[1] < 2:
            raise ValueError("a frame is a uint8 array of shape (H, W, 3) or (H, W), got "
                             f"{getattr(frame, 'dtype', type(frame))} "
                             f"{getattr(frame, 'shape', '')}")
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ValueError(f"frame shape {frame.shape} differs from the first frame's "
                             f"{self._shape}: one BlobDetector per view and size")
        c = self.config
        if isinstance(frames, bool) or not isinstance(frames, (int, np.integer)) or frames < 1:
            raise ValueError(f"frames must be a positive integer, got {frames!r}")
        rate = c.learning_rate if c.learning_rate in (-1, 0) \
            else 1.0 - (1.0 - c.learning_rate) ** int(frames)
        self.frames_seen += 1
        self._video_frames += 1 if self.frames_seen == 1 else int(frames)
        if self._buffer is not None:
            if (self.frames_seen - 1) % c.bootstrap_stride == 0:
                self._buffer.append(frame.copy())
            if self._video_frames < c.bootstrap_frames:
                self.mask = np.zeros(frame.shape[:2], np.uint8)
                return np.zeros((0, 4))
            background = np.median(np.stack(self._buffer), axis=0).astype(np.uint8)
            self._buffer = None
            self._mog.apply(background, learningRate=1.0)
        if len(protect) and c.learning_rate != 0:
            fg = self._mog.apply(frame, learningRate=0.0)
            learn = frame.copy()
            background = self._mog.getBackgroundImage()
            H, W = frame.shape[:2]
            for x, y, w, h in protect:
                x0, y0 = max(0, int(x)), max(0, int(y))
                x1, y1 = min(W, int(np.ceil(x + w))), min(H, int(np.ceil(y + h)))
                if x1 > x0 and y1 > y0:
                    learn[y0:y1, x0:x1] = background[y0:y1, x0:x1]
            self._mog.apply(learn, learningRate=rate)
        else:
            fg = self._mog.apply(frame, learningRate=rate)
        mask = cv2.compare(fg, 255, cv2.CMP_EQ)
        if self._open is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._open)
        if self._close is not None:
            mask = cv2.morphologyEx(mask, cv2.MORPH_CLOSE, self._close)
        self.mask = mask
        diff = None if self._previous is None else cv2.absdiff(frame, self._previous)
        self._previous = frame.copy()
        self.moved = _above(diff, c.moved_diff, mask.shape)
        if c.still_frames:
            self._still(diff, mask, int(frames))
        # BBDT: the same components and statistics as the default, in a third of the time
        _n, _labels, stats, _centroids = cv2.connectedComponentsWithStatsWithAlgorithm(
            mask, 8, cv2.CV_32S, cv2.CCL_BBDT)
        stats = stats[1:]  # label 0 is the background
        area = stats[:, cv2.CC_STAT_AREA].astype(float)
        width = stats[:, cv2.CC_STAT_WIDTH].astype(float)
        height = stats[:, cv2.CC_STAT_HEIGHT].astype(float)
        max_area = c.max_area_fraction * frame.shape[0] * frame.shape[1]
        keep = (area >= c.min_area_px) & (area <= max_area) & (height >= c.min_aspect * width)
        boxes = stats[keep][:, [cv2.CC_STAT_LEFT, cv2.CC_STAT_TOP, cv2.CC_STAT_WIDTH,
                                cv2.CC_STAT_HEIGHT]]
        return boxes.astype(float).reshape(-1, 4)

    def _still(self, diff: np.ndarray | None, mask: np.ndarray, frames: int) -> None:
        """Step 4: ``still`` (uint8, 255 = still), the foreground pixels unchanged (every
        channel within ``still_diff`` of the previous frame) for ``still_frames`` frames."""
        if self._age is None or diff is None:
            self._age = np.zeros(mask.shape, np.uint16)
        else:
            same = cv2.bitwise_and(cv2.bitwise_not(
                _above(diff, self.config.still_diff - 1, mask.shape)), mask)
            age = cv2.add(self._age, np.full(mask.shape, min(frames, 60_000), np.uint16))
            self._age = cv2.bitwise_and(age, age, mask=same)  # saturating, 0 where moved
        self.still = cv2.compare(self._age, self.config.still_frames, cv2.CMP_GE)


def _above(diff: np.ndarray | None, level: int, shape) -> np.ndarray:
    """255 where some channel of ``diff`` exceeds ``level`` (all 0 without a diff)."""
    if diff is None:
        return np.zeros(shape, np.uint8)
    low, high = ((0, 0, 0), (level, level, level)) if diff.ndim == 3 else (0, level)
    return cv2.bitwise_not(cv2.inRange(diff, low, high))


def mask_integral(mask: np.ndarray, still: np.ndarray | None = None,
                  still_weight: float = 1.0) -> np.ndarray:
    """The integral image of a 0/255 mask, counting foreground pixels (for `fit_box`);
    with ``still`` (nonzero = still), the pixels it marks count ``still_weight`` each."""
    if still is None or still_weight == 1:
        return cv2.integral((mask > 0).astype(np.uint8))
    if still_weight == 0:
        return cv2.integral((cv2.bitwise_and(mask, cv2.bitwise_not(still)) > 0)
                            .astype(np.uint8))
    weights = np.where(mask > 0, np.where(still > 0, np.float32(still_weight),
                                          np.float32(1)), np.float32(0))
    return cv2.integral(weights, sdepth=cv2.CV_64F)


def fit_box(integral: np.ndarray, box_xywh, *, search: float = 0.3,
            min_fill: float = 0.25) -> tuple[float, float, float, float] | None:
    """Slide a box of the given size around its position to cover the most foreground.

    ``integral``: `mask_integral` of the mask; ``box_xywh`` in the mask's pixels. Offsets
    up to ``search`` times the width (horizontally) and half that times the height
    (vertically) are tried; among placements within 5 % of the best count the one closest
    to the given position wins, so a box lying on a larger blob (a person against an open
    door) does not wander. None when even the best covers less than ``min_fill`` of the
    box: nothing there. This measures a tracked person whose blob is merged with
    something else or partly missing, which a whole-blob box would not.
    """
    x, y, w, h = (float(v) for v in box_xywh)
    H, W = integral.shape[0] - 1, integral.shape[1] - 1
    wi, hi = max(1, int(round(w))), max(1, int(round(h)))
    if wi > W or hi > H:
        return None
    rx, ry = max(1, int(round(search * w))), max(1, int(round(search * h / 2)))
    sx = max(1, rx // 6)
    sy = max(1, ry // 6)
    xs = np.clip(np.arange(-rx, rx + 1, sx) + int(round(x)), 0, W - wi)
    ys = np.clip(np.arange(-ry, ry + 1, sy) + int(round(y)), 0, H - hi)
    X, Y = np.meshgrid(xs, ys)
    counts = (integral[Y + hi, X + wi] - integral[Y, X + wi] - integral[Y + hi, X]
              + integral[Y, X]).astype(float)
    best = counts.max()
    if best < min_fill * wi * hi:
        return None
    near = counts >= 0.95 * best
    distance = np.where(near, np.hypot(X - x, Y - y), np.inf)
    k = np.unravel_index(int(np.argmin(distance)), distance.shape)
    return (float(X[k]), float(Y[k]), w, h)
