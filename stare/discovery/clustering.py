"""Candidate symbol systems from a Ward tree (section 5.2.1, eqs. 5.1-5.3).

The segment vectors are clustered bottom-up with Ward's linkage (eq. 5.3: the height of
a node is sqrt(2 n_i n_j / (n_i + n_j)) times the distance between its children's
means), by `scipy.cluster.hierarchy.linkage`. System psi_kappa cuts the tree into kappa
clusters (`fcluster`, ``maxclust``: every node below the cut height tau_kappa is grouped,
as the thesis groups "nodes with height less than tau"; where tied heights allow no cut
into exactly kappa, `cut_tree` undoes the last kappa - 1 merges), for kappa = 1..K. Each system
also records the inconsistency coefficient (eq. 5.2, `inconsistent`: a link's height
less the mean height of the links within ``depth`` levels below it, over their standard
deviation) of the link its cut undid, which says how much that split stands out from
the structure beneath it; the thesis's eq. 5.1 starts the threshold at the largest of
them (one cluster).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.cluster.hierarchy import cut_tree, fcluster, inconsistent, linkage

#: Levels of links below a link that its inconsistency coefficient compares it with.
DEPTH = 3


@dataclass(frozen=True, eq=False)
class System:
    """psi_kappa: ``labels[i]`` in 0..kappa-1 for segment i (clusters numbered by their
    first segment), ``means[k]`` cluster k's mean (its symbol), ``height`` the Ward height
    of the lowest link cut (tau_kappa; 0 for kappa = 1) and ``inconsistency`` that link's
    coefficient (0 for kappa = 1)."""

    kappa: int
    labels: np.ndarray
    means: np.ndarray
    height: float
    inconsistency: float


def ward_tree(vectors: np.ndarray) -> np.ndarray:
    """The Ward linkage matrix of the segment vectors (n x d, n >= 2, finite)."""
    x = np.asarray(vectors, dtype=float)
    if x.ndim != 2 or len(x) < 2:
        raise ValueError(f"need a 2-D array of at least 2 segment vectors, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ValueError("the segment vectors hold NaN or infinite values")
    return linkage(x, method="ward")


def _renumbered(labels: np.ndarray) -> np.ndarray:
    """Cluster numbers 0.. in the order of each cluster's first segment (fcluster's own
    numbering follows the tree, which would make symbol names depend on its layout)."""
    order: dict[int, int] = {}
    for label in labels:
        order.setdefault(int(label), len(order))
    return np.array([order[int(label)] for label in labels])


def cut(vectors: np.ndarray, tree: np.ndarray, kappa: int, coefficients: np.ndarray
        ) -> System:
    """psi_kappa from the tree (kappa at most the number of segments)."""
    x = np.asarray(vectors, dtype=float)
    labels = _renumbered(fcluster(tree, kappa, criterion="maxclust"))
    if int(labels.max()) + 1 != kappa:
        # tied heights: no height cut gives exactly kappa, so undo the last kappa - 1
        # merges in the order they were made
        labels = _renumbered(cut_tree(tree, n_clusters=kappa)[:, 0])
    means = np.stack([x[labels == k].mean(axis=0) for k in range(kappa)])
    if kappa == 1:
        return System(1, labels, means, 0.0, 0.0)
    link = len(tree) - (kappa - 1)  # the (kappa-1)-th highest merge, undone by this cut
    return System(kappa, labels, means, float(tree[link, 2]), float(coefficients[link, 3]))


def candidate_systems(vectors: np.ndarray, max_symbols: int, depth: int = DEPTH
                      ) -> list[System]:
    """psi_1..psi_K, K = ``max_symbols`` (at most the number of distinct vectors)."""
    x = np.asarray(vectors, dtype=float)
    if max_symbols < 1:
        raise ValueError(f"the number of symbols must be at least 1, got {max_symbols}")
    distinct = len(np.unique(x, axis=0)) if x.ndim == 2 else 0
    if max_symbols > distinct:
        raise ValueError(f"{max_symbols} symbols asked for but only {distinct} distinct "
                         "segment vectors: lower the number of symbols")
    tree = ward_tree(x)
    coefficients = inconsistent(tree, depth)
    return [cut(x, tree, k, coefficients) for k in range(1, max_symbols + 1)]
