"""Learning `persons.PersonWindowModel` from generated clips with exact person boxes.

`collect` replays a clip's video as the pipeline's ingest and tracker see it
(`stare.vision.previews.previews`: preview scale, every k-th frame of a step, a JPEG round trip),
runs `BlobDetector` on each preview and labels every candidate window
(`persons.candidate_windows`) by its best IoU with an annotated person's visible box:
positive at ``positive_iou`` or more, negative below ``negative_iou``, left out between
(a window half on a person is neither). All positives are kept and at most
``negatives_per_blob`` negatives per blob, drawn at random. `fit` trains a
one-hidden-layer perceptron (scikit-learn's ``MLPClassifier``, ReLU, early stopping) on
the standardised features and exports its weights, so the tracker needs numpy only.
`detection_scores` counts, on held-out clips, how many annotated boxes the blob boxes
and the person windows each find (IoU >= 0.5, one to one) and how many of their boxes
are right.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.optimize import linear_sum_assignment

from stare.vision.previews import PreviewSettings, previews
from stare.vision.tracking.assignment import iou_matrix
from stare.vision.tracking.blobs import BlobConfig, BlobDetector
from stare.vision.tracking.groundtruth import GroundTruthTracker
from stare.vision.tracking.persons import (
    PersonWindowModel,
    PersonWindows,
    blob_candidates,
    map_integral,
    window_features,
)

__all__ = ["PreviewSettings", "Samples", "collect", "detection_scores", "fit"]


@dataclass
class Samples:
    features: list[np.ndarray] = field(default_factory=list)
    labels: list[np.ndarray] = field(default_factory=list)

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.features:
            return np.zeros((0, 0)), np.zeros(0, bool)
        return np.concatenate(self.features), np.concatenate(self.labels)


def _frames(prefix: Path, video: Path, settings: PreviewSettings, blobs: BlobConfig):
    """Per preview after the background bootstrap: (frame, detector, blob boxes, truth
    boxes in preview px)."""
    truth = GroundTruthTracker(prefix)
    detector = BlobDetector(blobs)
    last = None
    for index, preview, scale in previews(video, settings):
        boxes = detector.detect(preview, frames=1 if last is None else index - last)
        last = index
        if not detector.ready:
            continue
        gt = np.array([b for _tid, b in truth.boxes_at(index)], dtype=float).reshape(-1, 4)
        yield index, detector, boxes, gt * scale


def collect(prefix: Path, video: Path, samples: Samples, *, settings: PreviewSettings,
            blobs: BlobConfig | None = None, positive_iou: float = 0.6,
            negative_iou: float = 0.35, negatives_per_blob: int = 60,
            rng: np.random.Generator, progress: Callable[[], None] | None = None) -> None:
    """Add one clip's labelled windows to ``samples`` (module docstring)."""
    for _index, det, boxes, gt in _frames(prefix, video, settings, blobs or BlobConfig()):
        if progress:
            progress()
        if len(boxes) == 0:
            continue
        windows, owners = blob_candidates(boxes, (det.mask.shape[1], det.mask.shape[0]))
        best = iou_matrix(windows, gt).max(axis=1) if len(gt) else np.zeros(len(windows))
        pos = np.flatnonzero(best >= positive_iou)
        neg = np.flatnonzero(best < negative_iou)
        budget = negatives_per_blob * len(boxes)
        if len(neg) > budget:
            neg = rng.choice(neg, budget, replace=False)
        take = np.concatenate([pos, neg])
        if take.size == 0:
            continue
        f = window_features(map_integral(det.mask, det.still, det.moved), windows[take],
                            owners[take])
        samples.features.append(f)
        samples.labels.append(best[take] >= positive_iou)


def fit(features: np.ndarray, labels: np.ndarray, *, hidden: int = 32, seed: int = 0,
        meta: dict | None = None) -> PersonWindowModel:
    """Train the perceptron (module docstring); ValueError without both classes."""
    if len(labels) == 0 or labels.all() or not labels.any():
        raise ValueError(f"training needs person and non-person windows, got "
                         f"{int(labels.sum())} of {len(labels)} positive")
    from sklearn.exceptions import ConvergenceWarning
    from sklearn.neural_network import MLPClassifier

    mean = features.mean(axis=0)
    scale = features.std(axis=0)
    scale[scale < 1e-9] = 1.0
    net = MLPClassifier(hidden_layer_sizes=(hidden,), activation="relu", alpha=1e-4,
                        batch_size=1024, max_iter=60, early_stopping=True,
                        random_state=seed)
    with warnings.catch_warnings():
        # Stopping at max_iter before the loss settles is expected with early stopping on
        # a million windows; the held-out scores say whether the model is good.
        warnings.simplefilter("ignore", ConvergenceWarning)
        net.fit((features - mean) / scale, labels)
    (w1, w2), (b1, b2) = net.coefs_, net.intercepts_
    return PersonWindowModel(mean=mean, scale=scale, w1=w1, b1=b1, w2=w2[:, 0],
                             b2=float(b2[0]), meta=dict(meta or {}))


def _matched(truth: np.ndarray, boxes: np.ndarray, iou: float) -> int:
    if len(truth) == 0 or len(boxes) == 0:
        return 0
    m = iou_matrix(truth, boxes)
    rows, cols = linear_sum_assignment(-m)
    return int((m[rows, cols] >= iou).sum())


def detection_scores(prefix: Path, video: Path, finder: PersonWindows, *,
                     settings: PreviewSettings, blobs: BlobConfig | None = None,
                     iou: float = 0.5, progress: Callable[[], None] | None = None) -> dict:
    """Per-frame detection counts of the blob boxes and of ``finder``'s windows against
    the annotated boxes (module docstring): ``truth``, and per method ``found`` (matched
    truth boxes) and ``boxes`` (boxes reported)."""
    out = {"truth": 0, "blobs": {"found": 0, "boxes": 0}, "windows": {"found": 0, "boxes": 0}}
    for _index, det, boxes, gt in _frames(prefix, video, settings, blobs or BlobConfig()):
        if progress:
            progress()
        windows = finder.find(boxes, det.mask, det.still, det.moved)
        out["truth"] += len(gt)
        for name, found in (("blobs", boxes), ("windows", windows)):
            out[name]["found"] += _matched(gt, found, iou)
            out[name]["boxes"] += len(found)
    return out
