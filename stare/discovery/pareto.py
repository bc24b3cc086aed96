"""The balanced comparison of section 5.2.2: the Pareto filter and the votes.

Every node of every system's grammar search gives a point p = (-log P(M), -log P(D|M)).
A point p_i dominates-worse p_j (eq. 5.7's p_i > p_j) when both of its components are
larger; S* (eq. 5.6) removes every point that is worse than some other point in both,
which leaves the points no other point beats on both description lengths (the Pareto
front, whichever way the two terms would be weighed against each other). Each system
gets a vote for each of its points in S*, and the systems are ranked by their votes.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Hashable, Sequence

import numpy as np


def pareto_front(points: np.ndarray) -> np.ndarray:
    """A mask of the points of S* (eq. 5.6): those that are not larger than some other
    point in both components (n x 2). Equal points and points equal in one component
    survive together, since neither is larger in both."""
    p = np.asarray(points, dtype=float)
    if p.ndim != 2 or p.shape[1] != 2:
        raise ValueError(f"points must be an n x 2 array, got shape {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError("the points hold a NaN or infinite description length")
    # worse[i, j]: p_i is larger than p_j in both components
    worse = (p[:, None, 0] > p[None, :, 0]) & (p[:, None, 1] > p[None, :, 1])
    return ~worse.any(axis=1)


def votes(points: np.ndarray, owners: Sequence[Hashable],
          systems: Sequence[Hashable] | None = None) -> dict[Hashable, int]:
    """Per system, how many of its points are in S* (``owners[i]`` owns point i); every
    system of ``systems`` (default: the owners) appears, with 0 if it has none."""
    if len(owners) != len(points):
        raise ValueError(f"{len(owners)} owners for {len(points)} points")
    front = pareto_front(points)
    counts = Counter(o for o, keep in zip(owners, front, strict=True) if keep)
    return {s: counts.get(s, 0) for s in (dict.fromkeys(owners) if systems is None
                                           else systems)}


def ranked(tally: dict[Hashable, int], best: int | None = None) -> list[Hashable]:
    """The ``best`` systems with the most votes (all by default), most first; ties keep
    the order of ``tally`` (fewer symbols first when it is ordered by kappa)."""
    order = sorted(tally, key=lambda s: -tally[s])
    return order if best is None else order[:best]
