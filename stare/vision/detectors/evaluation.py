"""Scoring a detector: confusion matrices, per-class precision and recall, their text.

Counts are ``counts[r, q]`` = number of steps whose true symbol is ``q`` and whose
top-1 report is ``r`` (rows: reported, columns: true), the orientation of
`stare.parsing.observations.parse_confusion`. `confusion_probabilities` turns them into
``C[r, q] = P(report r | true q)`` with add-``alpha`` smoothing, so every column
sums to 1 and a symbol never seen in the held-out clips gets a uniform column.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Scores", "confusion_counts", "confusion_probabilities", "format_confusion",
           "format_scores", "score"]


def confusion_counts(true: Sequence[int], reported: Sequence[int], n: int) -> np.ndarray:
    counts = np.zeros((n, n), dtype=np.int64)
    np.add.at(counts, (np.asarray(reported, dtype=np.int64), np.asarray(true, dtype=np.int64)),
              1)
    return counts


def confusion_probabilities(counts: np.ndarray, alpha: float = 1.0) -> np.ndarray:
    c = np.asarray(counts, dtype=float) + alpha
    return c / c.sum(axis=0, keepdims=True)


def format_confusion(matrix: np.ndarray, terminals: Sequence[str]) -> str:
    """``matrix`` (C[r, q]) as CSV that `stare.parsing.observations.read_confusion` reads back
    (columns renormalised against the rounding of the printed digits)."""
    m = np.asarray(matrix, dtype=float)
    m = m / m.sum(axis=0, keepdims=True)
    lines = ["# C[r, q] = P(detector reports r | true symbol q): row r, column q",
             ",".join(terminals)]
    lines += [",".join(f"{v:.9f}" for v in row) for row in m]
    return "\n".join(lines) + "\n"


@dataclass(frozen=True)
class Scores:
    """Top-1 scores over ``terminals``; ``precision``/``recall`` are NaN where undefined."""

    terminals: tuple[str, ...]
    counts: np.ndarray
    accuracy: float
    precision: np.ndarray
    recall: np.ndarray

    @property
    def n(self) -> int:
        return int(self.counts.sum())

    def to_json(self) -> dict:
        def clean(values):
            return [None if np.isnan(v) else round(float(v), 4) for v in values]

        return {"steps": self.n, "accuracy": round(self.accuracy, 4),
                "precision": dict(zip(self.terminals, clean(self.precision), strict=True)),
                "recall": dict(zip(self.terminals, clean(self.recall), strict=True)),
                "counts_reported_by_true": self.counts.tolist()}


def score(true: Sequence[int], reported: Sequence[int], terminals: Sequence[str]) -> Scores:
    counts = confusion_counts(true, reported, len(terminals))
    with np.errstate(invalid="ignore", divide="ignore"):
        precision = np.diag(counts) / counts.sum(axis=1)
        recall = np.diag(counts) / counts.sum(axis=0)
    total = counts.sum()
    accuracy = float(np.trace(counts) / total) if total else float("nan")
    return Scores(tuple(terminals), counts, accuracy, precision, recall)


def format_scores(scores: Scores, title: str) -> str:
    """Accuracy, per-class precision/recall and the confusion counts as a text table."""
    names = scores.terminals
    width = max(8, *(len(t) for t in names)) + 1
    out = [f"{title}: top-1 accuracy {scores.accuracy:.3f} over {scores.n} steps", "",
           f"{'symbol':<{width}}{'precision':>10}{'recall':>8}{'steps':>7}"]
    support = scores.counts.sum(axis=0)
    for i, name in enumerate(names):
        p = "-" if np.isnan(scores.precision[i]) else f"{scores.precision[i]:.3f}"
        r = "-" if np.isnan(scores.recall[i]) else f"{scores.recall[i]:.3f}"
        out.append(f"{name:<{width}}{p:>10}{r:>8}{int(support[i]):>7}")
    out += ["", "confusion (rows: reported, columns: true)",
            " " * width + "".join(f"{t[:7]:>8}" for t in names)]
    for i, name in enumerate(names):
        out.append(f"{name:<{width}}" + "".join(f"{int(v):>8}" for v in scores.counts[i]))
    return "\n".join(out)
