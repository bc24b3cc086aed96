"""Classification metrics for the evaluation: ROC AUC (ties handled) and ROC curves.

`roc_auc` is the Mann-Whitney statistic: the probability that a random
positive scores above a random negative, ties counting one half,

    AUC = (R_pos - n_pos (n_pos + 1) / 2) / (n_pos n_neg),

with R_pos the sum of the positives' ranks among all scores, tied scores
sharing their average rank. It equals the area under `roc_curve` (which puts
one point per distinct score, so a tie is a diagonal segment) computed with
the trapezoid rule. With only one class present the AUC is undefined and
`roc_auc` returns None.

`one_vs_rest_auc` scores several classes at once (score = the probability
given to class c, label = the truth is c) and `macro_auc` averages the
defined ones.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = [
    "MetricsError",
    "interpolate_tpr",
    "macro_auc",
    "macro_roc",
    "one_vs_rest_auc",
    "roc_auc",
    "roc_curve",
]


class MetricsError(ValueError):
    """Scores and labels that cannot be scored (lengths differ, non-finite scores, ...)."""


def _check(scores, labels) -> tuple[np.ndarray, np.ndarray]:
    s = np.asarray(scores, dtype=float)
    raw = np.asarray(labels)
    if s.ndim != 1 or raw.ndim != 1:
        raise MetricsError("scores and labels must be one-dimensional")
    if s.shape != raw.shape:
        raise MetricsError(f"{len(s)} scores but {len(raw)} labels")
    if not np.all(np.isfinite(s)):
        raise MetricsError("scores must be finite")
    if raw.dtype != bool:
        if raw.size and not np.isin(raw, (0, 1)).all():
            raise MetricsError("labels must be booleans or 0/1")
        raw = raw.astype(bool)
    return s, raw


def _ranks(x: np.ndarray) -> np.ndarray:
    """1-based ranks, tied values sharing their average rank."""
    order = np.argsort(x, kind="stable")
    sorted_x = x[order]
    # Boundaries of runs of equal values.
    starts = np.flatnonzero(np.r_[True, sorted_x[1:] != sorted_x[:-1]])
    ends = np.r_[starts[1:], len(x)]
    average = (starts + ends + 1) / 2.0  # mean of ranks starts+1 .. ends
    ranks = np.empty(len(x))
    ranks[order] = np.repeat(average, ends - starts)
    return ranks


def roc_auc(scores: Sequence[float] | np.ndarray,
            labels: Sequence[bool] | np.ndarray) -> float | None:
    """Area under the ROC curve (Mann-Whitney, ties = 1/2); None with only one class."""
    s, y = _check(scores, labels)
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    if n_pos == 0 or n_neg == 0:
        return None
    r_pos = float(_ranks(s)[y].sum())
    return (r_pos - n_pos * (n_pos + 1) / 2.0) / (n_pos * n_neg)


def roc_curve(scores, labels) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(fpr, tpr, thresholds)``: one point per distinct score, from (0, 0) to (1, 1).

    Point i is "predict positive when score >= thresholds[i]"; the first point has
    threshold +inf (nothing positive). Raises MetricsError with only one class.
    """
    s, y = _check(scores, labels)
    n_pos = int(y.sum())
    n_neg = len(y) - n_pos
    if n_pos == 0 or n_neg == 0:
        raise MetricsError("a ROC curve needs both positives and negatives")
    order = np.argsort(-s, kind="stable")
    s, y = s[order], y[order]
    last = np.r_[s[1:] != s[:-1], True]  # last index of each run of equal scores
    tp = np.cumsum(y)[last]
    fp = np.cumsum(~y)[last]
    fpr = np.r_[0.0, fp / n_neg]
    tpr = np.r_[0.0, tp / n_pos]
    thresholds = np.r_[np.inf, s[last]]
    return fpr, tpr, thresholds


def interpolate_tpr(fpr: np.ndarray, tpr: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """The curve's TPR at each false positive rate of ``grid``, linear between points;
    at a vertical jump (several points with one FPR) the top of the jump."""
    fpr, tpr, grid = (np.asarray(a, dtype=float) for a in (fpr, tpr, grid))
    j = np.searchsorted(fpr, grid, side="right") - 1
    j = np.clip(j, 0, len(fpr) - 1)
    out = tpr[j].copy()
    inside = (fpr[j] < grid) & (j + 1 < len(fpr))
    k = j[inside]
    x0, x1, y0, y1 = fpr[k], fpr[k + 1], tpr[k], tpr[k + 1]
    out[inside] = y0 + (y1 - y0) * (grid[inside] - x0) / (x1 - x0)
    return out


def one_vs_rest_auc(probabilities: Mapping[str, Sequence[float]],
                    truth: Sequence[str]) -> dict[str, float | None]:
    """Per class c: ROC AUC of score ``probabilities[c]`` for the label ``truth == c``."""
    truth = list(truth)
    out: dict[str, float | None] = {}
    for name, scores in probabilities.items():
        if len(scores) != len(truth):
            raise MetricsError(f"{len(scores)} scores for {name!r} but {len(truth)} labels")
        out[name] = roc_auc(scores, [t == name for t in truth])
    return out


def macro_auc(aucs: Mapping[str, float | None]) -> float | None:
    """Mean of the defined AUCs (None entries are left out); None if none is defined."""
    values = [v for v in aucs.values() if v is not None]
    return float(np.mean(values)) if values else None


def macro_roc(probabilities: Mapping[str, Sequence[float]], truth: Sequence[str],
              grid: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """Macro-average one-vs-rest ROC: mean TPR over the classes with both labels present,
    on an FPR ``grid`` (default 201 points); None when no class qualifies."""
    grid = np.linspace(0.0, 1.0, 201) if grid is None else np.asarray(grid, dtype=float)
    truth = list(truth)
    curves = []
    for name, scores in probabilities.items():
        labels = [t == name for t in truth]
        if all(labels) or not any(labels):
            continue
        fpr, tpr, _ = roc_curve(scores, labels)
        curves.append(interpolate_tpr(fpr, tpr, grid))
    if not curves:
        return None
    return grid, np.mean(curves, axis=0)
