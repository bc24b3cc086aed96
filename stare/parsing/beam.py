"""The parser's beam: which states and open blocks of a new column are kept.

A column's states are grouped by dotted rule and its open blocks by block.
Members of one group differ only in their origin, i.e. in where the
hypothesis the group stands for began; different groups stand for
structurally different hypotheses (another rule, another point in a rule).

A state or open block is kept when

* its forward probability is at least ``prune`` times the column's largest
  (the classic beam), or
* it is the most probable member of its group (nonzero).

The second rule is what lets a hypothesis recover. With the first alone,
a hypothesis that is currently far less likely than the column's best (in
the thesis Delivery grammar: the person got out of the car at step 0 and the
first 80 wanders were noise, against "got out briefly, then wandered") falls
under the beam early and can never come back, however strongly later
observations favour it: on the 1,000-step benchmark input the prefix
log-likelihood then ends up 135 nats below the exact one. Keeping each
group's best costs at most one state per dotted rule and per block, and
keeps the best boundary of every structurally different hypothesis alive;
what is dropped are boundaries that are both far below the column's best
and not the best of their own group.

``group_prune`` (default 0: off) bounds the groups themselves: a member is then
kept only if it is also at least ``group_prune`` times its own group's best (the
group's best always stays). On a long uninformative stretch a group can hold
one member per step, each within ``prune`` of the column's best (in the thesis
Delivery grammar's long wander: "a one-step action read as noise, then a new
wander" can start at any step for about 10 nats), and only a bound relative to
the hypothesis's own best thins them without touching other hypotheses.

``max_states`` then keeps at most that many members (the most probable) per
group. Inside a long stretch of evidence that many boundaries explain about
equally well, a group's members really do share its mass (hundreds of
origins within ``group_prune`` of the best), so only the cap bounds a step
there, at a cost in accuracy (docs/parser.md, "What grows on the 10,000-step
input"). Open blocks are compared in the log domain (their forward
probability is held as a log), so a block far below the column's best, even
below the smallest float, can still be its group's best and stay.
"""

from __future__ import annotations

import math

import numpy as np


def beam_masks(d: np.ndarray, a: np.ndarray, b_b: np.ndarray, b_log_a: np.ndarray,
               n_dots: int, n_blocks: int, prune: float, max_states: int | None,
               group_prune: float = 0.0) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Masks of the states and open blocks the beam keeps (None where it keeps them all).

    States are given by dotted rule ``d`` and forward probability ``a``;
    open blocks by block ``b_b`` and log forward probability ``b_log_a``.
    ``prune = 0`` keeps every state with a nonzero forward probability and
    every block with a finite one (up to ``max_states``).
    """
    a_top = float(a.max()) if len(a) else 0.0
    log_top = max(math.log(a_top) if a_top > 0.0 else -math.inf,
                  float(b_log_a.max()) if len(b_log_a) else -math.inf)
    floor = log_top + math.log(prune) if prune > 0.0 else -math.inf
    keep = _kept(d, a, n_dots, math.exp(floor), 0.0, max_states, group_prune)
    log_group = math.log(group_prune) if group_prune > 0.0 else 0.0
    b_keep = _kept(b_b, b_log_a, n_blocks, floor, -math.inf, max_states, log_group, log=True)
    return keep, b_keep


def _kept(group: np.ndarray, value: np.ndarray, n_groups: int, floor: float, zero: float,
          max_states: int | None, group_floor: float, log: bool = False) -> np.ndarray | None:
    """Members above ``floor`` or best of their group (and above ``zero``), capped per group;
    with a ``group_floor`` (a factor, or with ``log`` a log factor; 0 is off) also at least
    that times their group's best."""
    if not len(value):
        return None
    keep = value > floor
    if group_floor and len(value) > 1:
        best = np.full(n_groups, zero)
        np.maximum.at(best, group, value)
        top = best[group]
        keep &= value >= (top + group_floor if log else top * group_floor)
        keep |= (value == top) & (value > zero)
    elif not keep.all():
        best = np.full(n_groups, zero)
        np.maximum.at(best, group, value)
        keep |= (value == best[group]) & (value > zero)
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


def kept_states(ds: list[int], als: list[float], prune: float, max_states: int | None,
                group_prune: float) -> list[int] | None:
    """`beam_masks` for states alone as Python lists (stare.parsing.small's step): the
    indices of the states kept, None for all of them. The same rules, the same ties."""
    if not als:
        return None
    top = max(als)
    log_top = math.log(top) if top > 0.0 else -math.inf
    floor = math.exp(log_top + math.log(prune)) if prune > 0.0 else 0.0
    if not group_prune and min(als) > floor and (max_states is None or len(als) <= max_states):
        return None  # the usual case: every state within the beam
    if not group_prune or len(als) == 1:
        kept = [i for i, x in enumerate(als) if x > floor]
        if len(kept) < len(als):
            # The best of each dotted rule stays too (a hypothesis can recover), so a
            # dropped state comes back if it is its rule's best.
            best: dict[int, float] = {}
            for d, x in zip(ds, als, strict=True):
                if x > best.get(d, 0.0):
                    best[d] = x
            kept = [i for i, (d, x) in enumerate(zip(ds, als, strict=True))
                    if x > floor or (x == best.get(d, 0.0) and x > 0.0)]
        keep = None
    else:
        best = {}
        for d, x in zip(ds, als, strict=True):
            if x > best.get(d, 0.0):
                best[d] = x
        keep = [x > floor for x in als]
        for i, (d, x) in enumerate(zip(ds, als, strict=True)):
            b = best.get(d, 0.0)
            keep[i] = (keep[i] and x >= b * group_prune) or (x == b and x > 0.0)
    if keep is not None:
        kept = [i for i, k in enumerate(keep) if k]
    if max_states is not None and len(kept) > max_states:
        # At most max_states per dotted rule: ranked among all the rule's states, kept or
        # not, the most probable first (ties: the first), as top_per_group ranks them.
        ranked = sorted(range(len(als)), key=lambda i: (ds[i], -als[i], i))
        count: dict[int, int] = {}
        chosen = set()
        for i in ranked:
            seen = count.get(ds[i], 0)
            if seen < max_states:
                chosen.add(i)
            count[ds[i]] = seen + 1
        kept = [i for i in kept if i in chosen]
    return None if len(kept) == len(als) else kept
