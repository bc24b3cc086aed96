"""The parser's beam: which states and open blocks of a new column are kept.

A column's states are grouped by dotted rule, its open blocks by block.
Within a group the members differ only in their origin, i.e. in where the
hypothesis the group stands for began; across groups they stand for
structurally different hypotheses (another rule, another point in it).

The beam is relative to each group's own best, not to the column's: a state
is dropped when its forward probability is below ``prune`` times the best
of its group, and ``max_states`` keeps at most that many members per group.
So a hypothesis that is currently far less likely than the column's best
(a person who got out of the car at step 0 and whose first 80 observations
were noise, against one who wandered first) keeps its best boundary and can
win again when later observations favour it; with the column-relative rule
it fell under the beam early and could never come back. What the group
beam drops are alternative boundaries of a hypothesis that are far less
likely than its best one, which is the mass that cannot come back.

Open blocks are compared in the log domain (their forward probability is
held as a log), so a block far below the column's best, even below the
smallest float, survives as long as it is near its group's best.
"""

from __future__ import annotations

import math

import numpy as np


def group_beam(group: np.ndarray, value: np.ndarray, n_groups: int, log_threshold: float,
               max_states: int | None, *, log: bool) -> np.ndarray | None:
    """Mask of the members of ``value`` the beam keeps, or None when it keeps them all.

    ``group`` numbers each member's group (in ``[0, n_groups)``); ``value`` is
    its forward probability (``log=False``) or the log of it (``log=True``).
    A member is kept when it is nonzero (finite in the log domain), within
    ``log_threshold`` (log of the relative beam, ``-inf`` for none) of its
    group's best, and among the ``max_states`` best of its group.
    """
    if not len(value):
        return None
    if log:
        best = np.full(n_groups, -math.inf)
        np.maximum.at(best, group, value)
        keep = value > best[group] + log_threshold
    else:
        best = np.zeros(n_groups)
        np.maximum.at(best, group, value)
        keep = value > best[group] * math.exp(log_threshold)
    if max_states is not None and np.count_nonzero(keep) > max_states:
        keep &= top_per_group(group, value, max_states)
    return None if keep.all() else keep


def top_per_group(group: np.ndarray, value: np.ndarray, m: int) -> np.ndarray:
    """Mask of the ``m`` largest values of ``value`` within each group (ties: the first)."""
    order = np.lexsort((-value, group))
    gs = group[order]
    first = np.flatnonzero(np.r_[True, gs[1:] != gs[:-1]])
    rank = np.arange(len(group)) - np.repeat(first, np.diff(np.r_[first, len(group)]))
    keep = np.zeros(len(group), dtype=bool)
    keep[order[rank < m]] = True
    return keep


def log_prune(prune: float) -> float:
    """log(prune), ``-inf`` for exact parsing (prune = 0)."""
    return math.log(prune) if prune > 0.0 else -math.inf
