"""Multiclass linear SVM on bag-of-words step histograms, with calibrated probabilities.

Input: the step vector of a track's last ``window_steps`` observed steps
(`stare.vision.features.Codebook.step_vector`: the bag-of-words histogram, then the signed
mean flow per cell and temporal segment), mapped by a signed square root (on the
histogram, the Hellinger map, which suits a linear kernel on histograms; on the
signed flow, a compression that keeps the direction) and standardised. A one-vs-rest linear SVM
(scikit-learn ``LinearSVC``, balanced class weights) gives one decision value per
class; a multinomial logistic regression on those values, fitted on decision
values the SVM produced for training samples it did not see (3-fold cross
validation), turns them into probabilities (Platt scaling generalised to several
classes).

Everything is applied here with numpy from stored arrays (no scikit-learn objects
at prediction time): ``p = softmax(A (W x + b) + c)``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from stare.vision.detectors.base import ActionDetector, softmax
from stare.vision.features import Codebook, FeatureConfig

__all__ = ["SvmDetector", "train_svm"]


def _two_columns(coef: np.ndarray, intercept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """scikit-learn's binary models give one row (for class 1); as two softmax rows."""
    if coef.shape[0] == 1:
        return np.vstack([-0.5 * coef, 0.5 * coef]), np.array([-0.5, 0.5]) * intercept[0]
    return coef, intercept


class SvmDetector(ActionDetector):
    kind = "svm"

    def __init__(self, terminals, features, classes, floor, *, codebook: Codebook,
                 mean: np.ndarray, scale: np.ndarray, coef: np.ndarray, intercept: np.ndarray,
                 calib_coef: np.ndarray, calib_intercept: np.ndarray) -> None:
        super().__init__(terminals, features, classes, floor)
        k, h = len(self.classes), features.step_vector_size
        self.codebook = codebook
        shapes = {"mean": (mean, (h,)), "scale": (scale, (h,)), "coef": (coef, (k, h)),
                  "intercept": (intercept, (k,)), "calib_coef": (calib_coef, (k, k)),
                  "calib_intercept": (calib_intercept, (k,))}
        for name, (array, shape) in shapes.items():
            a = np.asarray(array, dtype=float)
            if a.shape != shape or not np.isfinite(a).all():
                raise ValueError(f"array {name} must be finite with shape {shape}, got {a.shape}")
            setattr(self, name, a)
        if (self.scale <= 0).any():
            raise ValueError("array scale must be positive")

    def decision(self, vector: np.ndarray) -> np.ndarray:
        """The SVM's decision values (one per class) for one step vector."""
        x = (_signed_sqrt(vector) - self.mean) / self.scale
        return self.coef @ x + self.intercept

    def class_probabilities(self, steps: Sequence[np.ndarray]) -> np.ndarray:
        d = self.decision(self.codebook.step_vector(steps))
        return softmax(self.calib_coef @ d + self.calib_intercept)

    def parameters(self) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        arrays = {name: getattr(self, name) for name in
                  ("mean", "scale", "coef", "intercept", "calib_coef", "calib_intercept")}
        arrays["hog_words"] = self.codebook.hog_words
        arrays["flow_words"] = self.codebook.flow_words
        return {}, arrays

    @classmethod
    def from_parameters(cls, terminals, features, classes, floor, settings: Mapping[str, Any],
                        arrays: Mapping[str, np.ndarray]) -> SvmDetector:
        codebook = Codebook(features, arrays["hog_words"], arrays["flow_words"])
        return cls(terminals, features, classes, floor, codebook=codebook,
                   **{name: arrays[name] for name in ("mean", "scale", "coef", "intercept",
                                                      "calib_coef", "calib_intercept")})


def _signed_sqrt(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    return np.sign(x) * np.sqrt(np.abs(x))


def train_svm(histograms: np.ndarray, labels: np.ndarray, terminals: Sequence[str],
              features: FeatureConfig, codebook: Codebook, *, floor: float = 0.01,
              c: float = 0.5, seed: int = 0) -> SvmDetector:
    """Fit on step vectors ``(n, step_vector_size)`` with ``labels`` (indices into
    ``terminals``); at least two classes are needed."""
    from sklearn.linear_model import LogisticRegression
    from sklearn.model_selection import StratifiedKFold, cross_val_predict
    from sklearn.svm import LinearSVC

    labels = np.asarray(labels, dtype=np.int64)
    classes = np.unique(labels)
    if len(classes) < 2:
        raise ValueError(f"training needs at least two action classes; got only "
                         f"{[terminals[i] for i in classes]}")
    x = _signed_sqrt(histograms)
    mean = x.mean(axis=0)
    scale = x.std(axis=0)
    scale[scale < 1e-6] = 1.0
    z = (x - mean) / scale
    svm = LinearSVC(C=c, class_weight="balanced", random_state=seed, max_iter=5000)
    folds = min(3, int(np.bincount(labels)[classes].min()))
    if folds >= 2:
        held_out = cross_val_predict(
            svm, z, labels, method="decision_function",
            cv=StratifiedKFold(folds, shuffle=True, random_state=seed))
    else:  # a class with one sample: calibrate on the training fit itself
        held_out = None
    svm.fit(z, labels)
    coef, intercept = _two_columns(svm.coef_, svm.intercept_)
    if held_out is None:
        held_out = z @ coef.T + intercept
    elif held_out.ndim == 1:
        held_out = np.column_stack([-0.5 * held_out, 0.5 * held_out])
    calib = LogisticRegression(C=1.0, max_iter=2000).fit(held_out, labels)
    calib_coef, calib_intercept = _two_columns(calib.coef_, calib.intercept_)
    return SvmDetector(terminals, features, classes, floor, codebook=codebook, mean=mean,
                       scale=scale, coef=coef, intercept=intercept, calib_coef=calib_coef,
                       calib_intercept=calib_intercept)
