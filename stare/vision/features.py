"""Features of ePTZ crops for the action detectors: per crop, per step, per window.

Per crop (`CropFeatures.update`): the crop is converted to grey and resized to
``size`` x ``size``, then described by

* appearance: a histogram of oriented gradients (HOG) — unsigned gradient
  orientation in ``hog_bins`` bins, weighted by gradient magnitude, on a
  ``hog_cells`` x ``hog_cells`` grid, each cell normalised with its 2x2
  neighbourhood block (L2-Hys, as Dalal & Triggs). OpenCV 5 moved
  ``cv2.HOGDescriptor`` to opencv_contrib, so the gradients come from
  ``cv2.Sobel`` / ``cv2.cartToPolar`` and the binning is done here;
* motion: dense optical flow (``cv2.calcOpticalFlowFarneback``) from the previous
  crop of the same window to this one, as histograms of flow orientation
  (signed, ``flow_bins`` bins) weighted by flow magnitude on a ``flow_cells`` x
  ``flow_cells`` grid, in pixels per frame of the resized crop, compressed by
  ``log1p``; and the signed mean flow ``(dx, dy)`` on a ``motion_cells`` x
  ``motion_cells`` grid (0: none), which keeps the direction of a movement (a lid
  or a box going up or down, a person moving into or out of a car) that the
  orientation words blur: on the generated test clips it lifts the SVM from 0.84
  to 0.92, mostly on the mirror-image pairs (load/unload, open/close). A crop more
  than ``flow_max_gap`` frames after the previous one (or the first of a window)
  has no flow: its motion parts are zero and its flag is 0.

The descriptor of a crop is one float32 vector ``[hog | flow | motion | has_flow]``
(`FeatureConfig.descriptor_size` values); a step's crops form an array of shape
``(n_crops, descriptor_size)``.

Per step (`StepHistograms.update`): a bag of words. `Codebook` holds two k-means
codebooks (scikit-learn MiniBatchKMeans), one for the appearance part and one for
the motion part; each crop votes for its nearest appearance word and, when it has
flow, its nearest motion word. The step's histogram is the two vote counts, each
normalised to sum to 1 (zero when there were no votes), accumulated over the last
``window_steps`` steps in which the track was observed. The detector's input
(`Codebook.step_vector`) is that histogram followed by the mean of the crops' signed
flow over the same steps, per temporal segment (``segments``: 2 splits the crops into
a first and a second half, to keep the order of a movement; it measured no better).
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

__all__ = ["Codebook", "CropFeatures", "FeatureConfig", "StepHistograms"]

_HYS_CLIP = 0.2  # L2-Hys: clip after the first normalisation (Dalal & Triggs)
_EPS = 1e-6


@dataclass(frozen=True)
class FeatureConfig:
    """Feature settings; stored with every model (`to_json` / `from_json`)."""

    size: int = 64
    hog_cells: int = 4
    hog_bins: int = 9
    flow_cells: int = 4
    flow_bins: int = 8
    flow_max_gap: int = 2
    hog_words: int = 96
    flow_words: int = 96
    window_steps: int = 1
    motion_cells: int = 8
    segments: int = 1

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            low = 0 if f.name == "motion_cells" else 1
            if isinstance(value, bool) or not isinstance(value, int) or value < low:
                raise ValueError(f"feature setting {f.name} must be an integer >= {low}, "
                                 f"got {value!r}")
        for name in ("hog_cells", "flow_cells", "motion_cells"):
            if name == "motion_cells" and not self.motion_cells:
                continue
            cells = getattr(self, name)
            if self.size % cells or self.size // cells < 2:
                raise ValueError(f"feature setting size {self.size} must be a multiple of "
                                 f"{name} {cells} with cells of at least 2 pixels")

    @property
    def hog_size(self) -> int:
        return self.hog_cells * self.hog_cells * self.hog_bins

    @property
    def flow_size(self) -> int:
        return self.flow_cells * self.flow_cells * self.flow_bins

    @property
    def motion_size(self) -> int:
        return self.motion_cells * self.motion_cells * 2

    @property
    def descriptor_size(self) -> int:
        return self.hog_size + self.flow_size + self.motion_size + 1

    @property
    def histogram_size(self) -> int:
        return self.hog_words + self.flow_words

    @property
    def step_vector_size(self) -> int:
        return self.histogram_size + self.segments * self.motion_size

    def to_json(self) -> dict[str, int]:
        return dataclasses.asdict(self)

    @classmethod
    def from_json(cls, data: Mapping[str, Any], where: str = "features") -> FeatureConfig:
        """Settings from `to_json`'s mapping; ValueError naming ``where`` on unknown keys."""
        if not isinstance(data, Mapping):
            raise ValueError(f"{where}: expected a mapping of feature settings")
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - names)
        if unknown:
            raise ValueError(f"{where}: unknown feature setting {unknown[0]!r} "
                             f"(valid: {', '.join(sorted(names))})")
        try:
            return cls(**dict(data))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"{where}: {exc}") from None


def _grid_histogram(angle: np.ndarray, weight: np.ndarray, cells: int, bins: int,
                    period: float) -> np.ndarray:
    """(cells, cells, bins) sums of ``weight`` by grid cell and orientation bin, with
    linear interpolation between the two nearest bins (so a small rotation is a small
    change)."""
    size = angle.shape[0]
    position = (angle % period) * (bins / period) - 0.5
    low = np.floor(position).astype(np.int64)
    frac = position - low
    low %= bins
    high = (low + 1) % bins
    cell = size // cells
    rows = (np.arange(size) // cell)[:, None]
    cols = (np.arange(size) // cell)[None, :]
    cell_index = (rows * cells + cols) * bins
    out = np.bincount((cell_index + low).ravel(), (weight * (1 - frac)).ravel(),
                      minlength=cells * cells * bins)
    out += np.bincount((cell_index + high).ravel(), (weight * frac).ravel(),
                       minlength=cells * cells * bins)
    return out.reshape(cells, cells, bins)


def _block_normalise(hist: np.ndarray) -> np.ndarray:
    """Each cell divided by the L2 norm of the 2x2 block starting at it (the last row
    and column use the block ending at them), then clipped at 0.2 (the clip of L2-Hys):
    contrast invariance without one strong edge dominating."""
    cells = hist.shape[0]
    energy = (hist ** 2).sum(axis=2)
    if cells > 1:
        blocks = energy[:-1, :-1] + energy[1:, :-1] + energy[:-1, 1:] + energy[1:, 1:]
        blocks = np.pad(blocks, ((0, 1), (0, 1)), mode="edge")
    else:
        blocks = energy
    return np.minimum(hist / np.sqrt(blocks + _EPS)[..., None], _HYS_CLIP)


class CropFeatures:
    """Descriptors of the successive crops of one window (one track).

    `update` takes the next crop (BGR or grey uint8, any size; resized to
    ``config.size``) with its video frame index and returns its descriptor. The
    previous crop is kept for the optical flow; frame indices must increase (a
    crop at or before the previous frame raises ValueError). `reset` forgets the
    previous crop (the next one has no flow).
    """

    def __init__(self, config: FeatureConfig | None = None) -> None:
        self.config = config or FeatureConfig()
        self._previous: np.ndarray | None = None
        self._previous_frame: int | None = None

    def reset(self) -> None:
        self._previous = None
        self._previous_frame = None

    def grey(self, crop: np.ndarray) -> np.ndarray:
        """The crop as a ``size`` x ``size`` uint8 grey image; ValueError if not an image."""
        if not isinstance(crop, np.ndarray) or crop.dtype != np.uint8:
            raise ValueError("a crop must be a uint8 numpy array (H, W) or (H, W, 3)")
        if crop.ndim == 3 and crop.shape[2] == 3:
            crop = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY)
        elif crop.ndim != 2:
            raise ValueError(f"a crop must be (H, W) or (H, W, 3), got shape {crop.shape}")
        if crop.shape[0] < 2 or crop.shape[1] < 2:
            raise ValueError(f"a crop must be at least 2x2 pixels, got {crop.shape[:2]}")
        size = self.config.size
        return cv2.resize(crop, (size, size), interpolation=cv2.INTER_AREA)

    def update(self, crop: np.ndarray, frame_index: int) -> np.ndarray:
        """The descriptor (float32, ``config.descriptor_size``) of the next crop."""
        if isinstance(frame_index, bool) or not isinstance(frame_index, int | np.integer):
            raise TypeError(f"frame_index must be an integer, got {frame_index!r}")
        frame_index = int(frame_index)
        if self._previous_frame is not None and frame_index <= self._previous_frame:
            raise ValueError(f"crop of frame {frame_index} after frame "
                             f"{self._previous_frame}: frames must increase")
        grey = self.grey(crop)
        c = self.config
        out = np.zeros(c.descriptor_size, dtype=np.float32)
        out[:c.hog_size] = self._hog(grey)
        gap = None if self._previous_frame is None else frame_index - self._previous_frame
        if gap is not None and gap <= c.flow_max_gap and self._previous is not None:
            hist, motion = self._flow(self._previous, grey, gap)
            out[c.hog_size:c.hog_size + c.flow_size] = hist
            out[c.hog_size + c.flow_size:-1] = motion
            out[-1] = 1.0
        self._previous, self._previous_frame = grey, frame_index
        return out

    def _hog(self, grey: np.ndarray) -> np.ndarray:
        image = grey.astype(np.float32)
        gx = cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=1)
        gy = cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=1)
        magnitude, angle = cv2.cartToPolar(gx, gy)  # radians in [0, 2 pi)
        c = self.config
        hist = _grid_histogram(angle, magnitude, c.hog_cells, c.hog_bins, math.pi)
        return _block_normalise(hist).ravel()

    def _flow(self, previous: np.ndarray, grey: np.ndarray, gap: int
              ) -> tuple[np.ndarray, np.ndarray]:
        """(orientation histograms, signed mean flow per motion cell)."""
        flow = cv2.calcOpticalFlowFarneback(previous, grey, None, 0.5, 2, 9, 2, 5, 1.1, 0)
        magnitude, angle = cv2.cartToPolar(flow[..., 0], flow[..., 1])
        c = self.config
        hist = _grid_histogram(angle, magnitude / gap, c.flow_cells, c.flow_bins, 2 * math.pi)
        per_pixel = hist / float((c.size // c.flow_cells) ** 2)
        motion = np.zeros(c.motion_size, dtype=np.float32)
        if c.motion_cells:
            m, cell = c.motion_cells, c.size // c.motion_cells
            # Signed (dx, dy) means: the orientation histograms' magnitude-weighted words
            # blur the direction that tells mirror-image actions (lift/lower, open/close)
            # apart; the plain mean keeps its sign.
            used = flow[:m * cell, :m * cell] / gap
            motion = used.reshape(m, cell, m, cell, 2).mean(axis=(1, 3)).ravel()
        return np.log1p(4.0 * per_pixel).ravel(), motion


def _descriptors(array: np.ndarray, config: FeatureConfig) -> np.ndarray:
    a = np.asarray(array, dtype=np.float32)
    if a.ndim != 2 or a.shape[1] != config.descriptor_size:
        raise ValueError(f"descriptors must have shape (n, {config.descriptor_size}), "
                         f"got {a.shape}")
    return a


class Codebook:
    """The appearance and motion codebooks (k-means centres, float32 arrays)."""

    def __init__(self, config: FeatureConfig, hog_words: np.ndarray, flow_words: np.ndarray):
        self.config = config
        self.hog_words = np.ascontiguousarray(hog_words, dtype=np.float32)
        self.flow_words = np.ascontiguousarray(flow_words, dtype=np.float32)
        if self.hog_words.shape != (config.hog_words, config.hog_size):
            raise ValueError(f"appearance codebook must be ({config.hog_words}, "
                             f"{config.hog_size}), got {self.hog_words.shape}")
        if self.flow_words.shape != (config.flow_words, config.flow_size):
            raise ValueError(f"motion codebook must be ({config.flow_words}, "
                             f"{config.flow_size}), got {self.flow_words.shape}")

    @classmethod
    def fit(cls, descriptors: np.ndarray, config: FeatureConfig, *, seed: int = 0,
            max_samples: int = 20_000) -> Codebook:
        """Learn both codebooks from crop descriptors (a random subset of at most
        ``max_samples``); ValueError when there are fewer crops than words."""
        from sklearn.cluster import MiniBatchKMeans

        d = _descriptors(descriptors, config)
        rng = np.random.default_rng(seed)
        hog = d[:, :config.hog_size]
        flow = d[d[:, -1] > 0, config.hog_size:config.hog_size + config.flow_size]
        centres = []
        for part, words, what in ((hog, config.hog_words, "crops"),
                                  (flow, config.flow_words, "crops with flow")):
            if len(part) < words:
                raise ValueError(f"{len(part)} {what} are too few for {words} words: "
                                 "give more training clips or fewer words")
            if len(part) > max_samples:
                part = part[rng.choice(len(part), max_samples, replace=False)]
            km = MiniBatchKMeans(n_clusters=words, random_state=seed, n_init=3,
                                 batch_size=2048)
            km.fit(part)
            centres.append(km.cluster_centers_)
        return cls(config, centres[0], centres[1])

    @staticmethod
    def _nearest(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
        d = (x * x).sum(1)[:, None] - 2 * x @ centres.T + (centres * centres).sum(1)[None, :]
        return d.argmin(axis=1)

    def counts(self, descriptors: np.ndarray) -> np.ndarray:
        """Votes (float64, ``config.histogram_size``): appearance words, then motion words."""
        c = self.config
        d = _descriptors(descriptors, c)
        out = np.zeros(c.histogram_size)
        if len(d):
            out[:c.hog_words] = np.bincount(self._nearest(d[:, :c.hog_size], self.hog_words),
                                            minlength=c.hog_words)
            moving = d[d[:, -1] > 0, c.hog_size:c.hog_size + c.flow_size]
            if len(moving):
                out[c.hog_words:] = np.bincount(self._nearest(moving, self.flow_words),
                                                minlength=c.flow_words)
        return out

    def histogram(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        """The normalised bag of words of the crops of several steps together."""
        c = self.config
        total = np.zeros(c.histogram_size)
        for d in steps:
            total += self.counts(d)
        for part in (slice(0, c.hog_words), slice(c.hog_words, None)):
            s = total[part].sum()
            if s > 0:
                total[part] /= s
        return total


    def motion_summary(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        """The signed mean flow of the crops of several steps together, per temporal
        segment: the crops (in order) are split into ``segments`` equal parts, each
        giving the mean of its crops' motion cells (zero when none of them has flow).
        Two segments keep the order of a movement (a lid going up then stopping)."""
        c = self.config
        out = np.zeros(c.segments * c.motion_size)
        if not c.motion_size:
            return out
        d = np.concatenate([_descriptors(s, c) for s in steps]) if steps else None
        if d is None or not len(d):
            return out
        start = c.hog_size + c.flow_size
        for i, part in enumerate(np.array_split(d, c.segments)):
            moving = part[part[:, -1] > 0, start:start + c.motion_size]
            if len(moving):
                out[i * c.motion_size:(i + 1) * c.motion_size] = moving.mean(axis=0)
        return out

    def step_vector(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        """The detector input of several steps (``config.step_vector_size``): the bag of
        words (`histogram`, >= 0) then the `motion_summary` (signed)."""
        return np.concatenate([self.histogram(steps), self.motion_summary(steps)])


class StepHistograms:
    """Bag-of-words histograms of one track, one per observed step.

    `update` takes the descriptors of one observed step's crops and returns the
    histogram over that step and the ``window_steps - 1`` observed steps before it
    (`Codebook.histogram`). Steps in which the track was not observed are not
    counted: the window slides over observations, not time.
    """

    def __init__(self, codebook: Codebook, window_steps: int | None = None) -> None:
        self.codebook = codebook
        n = codebook.config.window_steps if window_steps is None else window_steps
        if isinstance(n, bool) or not isinstance(n, int) or n < 1:
            raise ValueError(f"window_steps must be an integer >= 1, got {n!r}")
        self._steps: deque[np.ndarray] = deque(maxlen=n)

    def update(self, descriptors: np.ndarray) -> np.ndarray:
        self._steps.append(_descriptors(descriptors, self.codebook.config))
        return self.codebook.histogram(self._steps)
