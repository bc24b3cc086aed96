"""The interface every action detector shares, and the per-track state around it.

A detector (`ActionDetector`) is stateless: `ActionDetector.likelihoods` maps the
crop descriptors of a track's last observed steps (oldest first, each an array
``(n_crops, FeatureConfig.descriptor_size)`` from `stare.vision.features.CropFeatures`)
to a likelihood vector over its ``terminals`` (the parser's order, from
`stare.virat.TERMINALS` by default). The vector sums to 1 and no entry is below
``floor``, so a detector never rules a symbol out (a 0 would make the parser's
belief in every grammar that needs that symbol 0 for good).

`TrackActionDetector` is the per-window object a service keeps for each observed
track: `TrackActionDetector.update` takes the crops of one step, keeps the
previous crop (for the optical flow) and the window of observed steps, and
returns the likelihoods.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar

import numpy as np

from stare.vision.features import CropFeatures, FeatureConfig

__all__ = ["ActionDetector", "ModelError", "TrackActionDetector", "softmax"]


class ModelError(ValueError):
    """A model file that cannot be used; the message names the file and what to do."""


def softmax(z: np.ndarray) -> np.ndarray:
    z = np.asarray(z, dtype=float)
    e = np.exp(z - z.max())
    return e / e.sum()


class ActionDetector(ABC):
    """Likelihoods over ``terminals`` from crop descriptors (see the module docstring).

    ``classes`` are the indices (into ``terminals``) of the symbols the model was
    trained on; the others get the floor.
    """

    kind: ClassVar[str]

    def __init__(self, terminals: Sequence[str], features: FeatureConfig, classes: Sequence[int],
                 floor: float = 0.01) -> None:
        self.terminals = tuple(terminals)
        if len(set(self.terminals)) != len(self.terminals) or not self.terminals:
            raise ValueError(f"terminals must be distinct and non-empty, got {terminals!r}")
        self.features = features
        self.classes = np.asarray(classes, dtype=np.int64)
        if (len(self.classes) < 2 or len(set(self.classes.tolist())) != len(self.classes)
                or self.classes.min() < 0 or self.classes.max() >= len(self.terminals)):
            raise ValueError(f"classes must be >= 2 distinct indices into the terminals, "
                             f"got {self.classes.tolist()}")
        if not 0 < float(floor) < 1.0 / len(self.terminals):
            raise ValueError(f"floor must be in (0, 1/{len(self.terminals)}), got {floor!r}")
        self.floor = float(floor)

    @abstractmethod
    def class_probabilities(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        """Probabilities over ``classes`` (sums to 1) for the descriptors of ``steps``."""

    def likelihoods(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        """The likelihood vector over ``terminals``: sums to 1, no entry below ``floor``."""
        if not steps or not any(len(s) for s in steps):
            raise ValueError("at least one crop descriptor is needed")
        full = np.zeros(len(self.terminals))
        full[self.classes] = self.class_probabilities(steps)
        # Shrink towards the floor: keeps the sum 1 and every entry >= floor.
        n = len(full)
        return full * (1.0 - n * self.floor) + self.floor

    # ---- storage (see stare.vision.detectors.storage)

    @abstractmethod
    def parameters(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        """JSON-able settings and named arrays that `from_parameters` rebuilds from."""

    @classmethod
    @abstractmethod
    def from_parameters(cls, terminals: Sequence[str], features: FeatureConfig,
                        classes: Sequence[int], floor: float, settings: Mapping[str, Any],
                        arrays: Mapping[str, np.ndarray]) -> ActionDetector:
        """The detector from `parameters`' output; KeyError/ValueError when incomplete."""


class TrackActionDetector:
    """The detector state of one window (track); `update` once per observed step.

    The crops of a step must come in frame order, with frames after those of the
    previous update (`stare.vision.features.CropFeatures` computes the flow between
    consecutive crops when they are at most ``flow_max_gap`` frames apart).
    ``calls`` counts the updates.
    """

    def __init__(self, detector: ActionDetector) -> None:
        self.detector = detector
        self._crops = CropFeatures(detector.features)
        self._steps: deque[np.ndarray] = deque(maxlen=detector.features.window_steps)
        self.calls = 0

    def update(self, crops: Sequence[np.ndarray], frame_indices: Sequence[int]) -> np.ndarray:
        """Likelihoods over ``detector.terminals`` for this step's crops (>= 1)."""
        if len(crops) != len(frame_indices):
            raise ValueError(f"{len(crops)} crops but {len(frame_indices)} frame indices")
        if not len(crops):
            raise ValueError("a step needs at least one crop")
        descriptors = np.stack([self._crops.update(c, f) for c, f in zip(crops, frame_indices,
                                                                          strict=True)])
        self._steps.append(descriptors)
        self.calls += 1
        return self.detector.likelihoods(list(self._steps))
