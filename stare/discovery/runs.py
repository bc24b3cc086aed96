"""Segments cut at changes of what a person does, rather than one per fixed step.

The thesis's segment is "a group of consecutive frames which share the similar low-level
descriptions" (section 5.2). `merge_runs` groups a demonstration's consecutive step
vectors bottom-up, as Ward's linkage groups clusters but only between neighbours in time:
it repeatedly joins the two adjacent runs whose join costs least, the cost being Ward's
(the increase of the summed squared distances to the run means, n_a n_b / (n_a + n_b)
times the squared distance between the two means), until the cheapest join costs more than
``threshold``. A run's vector is the mean of its steps' vectors: for the fractions and means
of `stare.discovery.statistics` that is, up to the steps' frame counts, the same statistic
over the run's frames. With ``threshold`` 0 only identical neighbours are joined.

`merged` applies it to every demonstration of a `stare.discovery.segments.Segments`; a run's
true symbol (kept only for scoring) is the commonest of its steps' (the earliest on ties).
"""

from __future__ import annotations

from collections import Counter

import numpy as np

from stare.discovery.segments import Segments

__all__ = ["merge_runs", "merged"]


def merge_runs(vectors: np.ndarray, threshold: float) -> list[list[int]]:
    """The runs of consecutive rows of ``vectors`` (n x d), each a list of row indices, in
    order."""
    vectors = np.asarray(vectors, dtype=float)
    if vectors.ndim != 2:
        raise ValueError(f"vectors must be an n x d array, got shape {vectors.shape}")
    if not threshold >= 0:
        raise ValueError(f"the merge threshold must be >= 0, got {threshold!r}")
    runs = [[i] for i in range(len(vectors))]
    means = [vectors[i] for i in range(len(vectors))]

    def cost(a: int) -> float:
        na, nb = len(runs[a]), len(runs[a + 1])
        return na * nb / (na + nb) * float(((means[a] - means[a + 1]) ** 2).sum())

    costs = [cost(a) for a in range(len(runs) - 1)]
    while costs:
        a = int(np.argmin(costs))
        if costs[a] > threshold:
            break
        na, nb = len(runs[a]), len(runs[a + 1])
        means[a] = (na * means[a] + nb * means[a + 1]) / (na + nb)
        runs[a] += runs.pop(a + 1)
        del means[a + 1], costs[a]
        for b in (a - 1, a):
            if 0 <= b < len(costs):
                costs[b] = cost(b)
    return runs


def merged(segments: Segments, threshold: float) -> Segments:
    """``segments`` with each demonstration's steps joined into runs (`merge_runs`)."""
    vectors, truth = [], [] if segments.truth is not None else None
    for i, v in enumerate(segments.vectors):
        runs = merge_runs(v, threshold)
        vectors.append(np.stack([np.asarray(v, dtype=float)[r].mean(axis=0) for r in runs]))
        if truth is not None:
            steps = segments.truth[i]
            truth.append(tuple(Counter(steps[j] for j in r).most_common(1)[0][0] for r in runs))
    return Segments(list(segments.names), vectors, truth, segments.columns)
