"""Training a detector of either kind from `TrackSteps`, and scoring it on others."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from stare.vision.detectors.base import ActionDetector
from stare.vision.detectors.dataset import TrackSteps, step_windows
from stare.vision.detectors.evaluation import Scores, score
from stare.vision.features import Codebook, FeatureConfig

__all__ = ["KINDS", "evaluate", "predict", "split_tracks", "train_detector"]

KINDS = ("svm", "hmm")


def train_detector(kind: str, tracks: Sequence[TrackSteps], terminals: Sequence[str],
                   features: FeatureConfig, *, floor: float = 0.01,
                   seed: int = 0) -> ActionDetector:
    """A detector of ``kind`` (one of `KINDS`) fitted on every observed step of
    ``tracks``; ValueError when the data cannot train it (too few crops or classes)."""
    windows, labels = step_windows(tracks, features.window_steps)
    if not windows:
        raise ValueError("no annotated person was visible in the training clips")
    if kind == "svm":
        from stare.vision.detectors.svm import train_svm

        crops = np.concatenate([d for ts in tracks for d in ts.descriptors])
        codebook = Codebook.fit(crops, features, seed=seed)
        histograms = np.stack([codebook.step_vector(w) for w in windows])
        return train_svm(histograms, labels, terminals, features, codebook, floor=floor,
                         seed=seed)
    if kind == "hmm":
        from stare.vision.detectors.hmm import train_hmm

        sequences = [np.concatenate(w) for w in windows]
        return train_hmm(sequences, labels, terminals, features, floor=floor, seed=seed)
    raise ValueError(f"unknown detector {kind!r}; choose one of {', '.join(KINDS)}")


def predict(detector: ActionDetector, tracks: Sequence[TrackSteps]
            ) -> tuple[np.ndarray, np.ndarray]:
    """(true labels, top-1 reports) of every observed step of ``tracks``."""
    windows, labels = step_windows(tracks, detector.features.window_steps)
    reports = np.array([int(np.argmax(detector.likelihoods(w))) for w in windows],
                       dtype=np.int64)
    return labels, reports


def evaluate(detector: ActionDetector, tracks: Sequence[TrackSteps]) -> Scores:
    labels, reports = predict(detector, tracks)
    return score(labels, reports, detector.terminals)


def split_tracks(tracks: Sequence[TrackSteps], held_out: float = 0.25, seed: int = 0
                 ) -> tuple[list[TrackSteps], list[TrackSteps]]:
    """Whole persons split at random into (training, held out), at least one each when
    there are two or more persons."""
    order = np.random.default_rng(seed).permutation(len(tracks))
    n_out = min(len(tracks) - 1, max(1, round(held_out * len(tracks)))) if len(tracks) > 1 else 0
    out = set(order[:n_out].tolist())
    return ([t for i, t in enumerate(tracks) if i not in out],
            [t for i, t in enumerate(tracks) if i in out])
