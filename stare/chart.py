"""The Earley chart as arrays: one immutable snapshot per step, shared by forks.

Vocabulary. A *position* numbers a live column (an origin that may still be
completed); ``origin`` maps positions back to steps. The *store* holds the
states waiting for a nonterminal, column after column, because those are
what later completions advance. Everything a step needs is reached through
positions, so a step costs what the columns it touches hold, not what the
whole chart holds.

Buffers grow by doubling and are written only past the end of every chart
that uses them, which is what makes a fork O(1): a chart that finds its
buffer already extended by another chart copies before appending.
"""

from __future__ import annotations

import heapq
import math

import numpy as np

from .compiled import END, NONTERM, CompiledGrammar

_EMPTY_I = np.zeros(0, dtype=np.int64)
_EMPTY_F = np.zeros(0)


class _Buffer:
    """A growable 2-D array; ``used`` is the longest length any chart has written."""

    __slots__ = ("data", "used")

    def __init__(self, data: np.ndarray, used: int):
        self.data = data
        self.used = used


def _append(buf: _Buffer, n: int, rows: np.ndarray) -> _Buffer:
    """Rows ``[0, n)`` of ``buf`` followed by ``rows``, copying only when shared or full."""
    m = len(rows)
    if buf.used == n and n + m <= len(buf.data):
        buf.data[n:n + m] = rows
        buf.used = n + m
        return buf
    data = np.empty((max(2 * (n + m), 64), buf.data.shape[1]), dtype=buf.data.dtype)
    data[:n] = buf.data[:n]
    data[n:n + m] = rows
    return _Buffer(data, n + m)


def _new_buffer(rows: np.ndarray, width: int, dtype) -> _Buffer:
    return _append(_Buffer(np.empty((0, width), dtype=dtype), 0), 0, rows.reshape(-1, width))


class Chart:
    """The parse after some number of steps.

    Columns table (per position): origin step, store offset, has-near-complete flag.
    Store (per waiting state): column position, origin position, dot, alpha, gamma.
    ``nc[p]`` are column p's near-complete states as (flat index into the
    complete-state table, next nonterminal, gamma). The current column's
    states waiting for a terminal are ``t_*``.
    """

    __slots__ = (
        "cols", "n_live", "ints", "flts", "n_store", "nc", "t_k", "t_d", "t_a", "t_g",
        "next_mass", "end", "log_scale", "steps", "gc_at",
    )

    def __init__(self, **kw):
        for name in self.__slots__:
            setattr(self, name, kw[name])

    def replace(self, **kw) -> Chart:
        values = {name: getattr(self, name) for name in self.__slots__}
        values.update(kw)
        return Chart(**values)

    @property
    def origins(self) -> np.ndarray:
        return self.cols.data[: self.n_live, 0]

    @property
    def n_states(self) -> int:
        if self.n_live == 0:
            return 0
        return len(self.t_d) + self.n_store - int(self.cols.data[self.n_live - 1, 1])


def initial_chart(g: CompiledGrammar, prune: float, max_states: int | None) -> Chart:
    """Column 0: the dummy state "-> . S" (alpha 1) and everything it predicts."""
    seed = np.zeros(g.n_nonterminals)
    seed[g.start] = 1.0
    base = Chart(
        cols=_new_buffer(np.zeros((0, 3), dtype=np.int64), 3, np.int64), n_live=0,
        ints=_new_buffer(_EMPTY_I, 3, np.int64), flts=_new_buffer(_EMPTY_F, 2, float),
        n_store=0, nc=[], t_k=_EMPTY_I, t_d=_EMPTY_I, t_a=_EMPTY_F, t_g=_EMPTY_F,
        next_mass=np.zeros(g.n_terminals), end=0.0, log_scale=0.0, steps=-1, gc_at=64,
    )
    empty = (_EMPTY_I, _EMPTY_I, _EMPTY_F, _EMPTY_F)
    return _finish(g, base, *empty, end=0.0, log_scale=0.0, prune=prune,
                   max_states=max_states, seed=seed)


def advance(g: CompiledGrammar, c: Chart, lik: np.ndarray, prune: float,
            max_states: int | None) -> Chart:
    """The chart after reading one likelihood vector (scan, complete, predict, prune)."""
    if not math.isfinite(c.log_scale):
        return c.replace(steps=c.steps + 1)
    n_live = c.n_live
    n = g.n_nonterminals
    # Scan: every state waiting for a terminal moves on; the wildcard reads the mean.
    w = np.append(lik, lik.mean())[g.dot_sym[c.t_d]]
    a = c.t_a * w
    mass = float(a.sum())
    if not mass > 0.0:
        return dead_chart(g, c)
    a /= mass
    gam = c.t_g * w / mass
    k = c.t_k
    d = c.t_d + 1
    done = g.dot_kind[d] == END
    comp = np.zeros((n_live, n))
    np.add.at(comp.reshape(-1), k[done] * n + g.dot_lhs[d[done]], gam[done])
    _complete_chains(g, c, comp, k[done])
    rows = np.flatnonzero(comp.any(axis=1))
    v = comp[rows] @ g.unit_closure.T if g.has_units else comp[rows]
    end = float(v[0, g.start]) if len(rows) and rows[0] == 0 and c.origins[0] == 0 else 0.0
    keep = ~done
    parts = [(k[keep], d[keep], a[keep], gam[keep])]
    if len(rows):
        parts.append(_advance_waiting(g, c, rows, v))
    k, d, a, gam = (np.concatenate(x) for x in zip(*parts, strict=True))
    if len(parts) > 1 and len(k):
        key = k * g.n_dots + d
        uniq, inv = np.unique(key, return_inverse=True)
        if len(uniq) < len(key):
            a = np.bincount(inv, a, len(uniq))
            gam = np.bincount(inv, gam, len(uniq))
            k, d = uniq // g.n_dots, uniq % g.n_dots
    return _finish(g, c, k, d, a, gam, end=end, log_scale=c.log_scale + math.log(mass),
                   prune=prune, max_states=max_states)


def _store_rows(c: Chart, positions: np.ndarray) -> np.ndarray:
    """Store indices of the waiting states of the columns at ``positions``."""
    starts = c.cols.data[positions, 1]
    ends = np.append(c.cols.data[1:c.n_live, 1], c.n_store)[positions]
    lengths = ends - starts
    total = int(lengths.sum())
    if total == 0:
        return _EMPTY_I
    offsets = np.cumsum(lengths) - lengths
    return np.repeat(starts - offsets, lengths) + np.arange(total)


def _advance_waiting(g: CompiledGrammar, c: Chart, rows: np.ndarray, v: np.ndarray):
    """Complete the waiting states of the columns ``rows`` with their complete mass ``v``."""
    idx = _store_rows(c, rows)
    ints = c.ints.data[idx]
    flts = c.flts.data[idx]
    row_of = np.searchsorted(rows, ints[:, 0])
    f = v[row_of, g.dot_sym[ints[:, 2]]]
    nd = ints[:, 2] + 1
    sel = np.flatnonzero((f > 0.0) & (g.dot_kind[nd] != END))
    fs = f[sel]
    return ints[sel, 1], nd[sel], flts[sel, 0] * fs, flts[sel, 1] * fs


def _complete_chains(g: CompiledGrammar, c: Chart, comp: np.ndarray, first: np.ndarray) -> None:
    """Add to ``comp`` the complete states that complete states produce in turn.

    A complete ``Y`` with origin j completes the near-complete states of
    column j, which are complete states with smaller origins; so positions
    are taken from the largest down (a heap), each once, when its row of
    ``comp`` can no longer change.
    """
    if not len(first):
        return
    has_nc = c.cols.data[: c.n_live, 2].astype(bool)
    queued = np.zeros(c.n_live, dtype=bool)
    queued[first[has_nc[first]]] = True
    start = np.flatnonzero(queued)
    if not len(start):
        return
    heap = [-int(p) for p in start]
    heapq.heapify(heap)
    flat = comp.reshape(-1)
    n = g.n_nonterminals
    while heap:
        p = -heapq.heappop(heap)
        idx, zs, gs = c.nc[p]
        row = comp[p]
        vrow = g.unit_closure @ row if g.has_units else row
        np.add.at(flat, idx, gs * vrow[zs])
        targets = idx // n
        new = targets[has_nc[targets] & ~queued[targets]]
        if len(new):
            new = np.unique(new)
            queued[new] = True
            for q in new:
                heapq.heappush(heap, -int(q))


def _finish(g: CompiledGrammar, c: Chart, k, d, a, gam, *, end, log_scale, prune,
            max_states, seed=None) -> Chart:
    """Predict, prune and store a new column built from its states (k, d, a, gam)."""
    pos = c.n_live
    wait = g.dot_kind[d] == NONTERM
    a_nt = np.bincount(g.dot_sym[d[wait]], a[wait], g.n_nonterminals)
    if seed is not None:
        a_nt = a_nt + seed
    # Prediction with the left-corner closure: Z_i -> . nu gets sum_Y a[Y] R_L[Y, Z] P(Z -> nu).
    pa = (a_nt @ g.left_closure)[g.rule_lhs] * g.rule_prob
    sel = np.flatnonzero(pa > 0.0)
    k = np.concatenate([k, np.full(len(sel), pos, dtype=np.int64)])
    d = np.concatenate([d, g.rule_first[sel]])
    a = np.concatenate([a, pa[sel]])
    gam = np.concatenate([gam, g.rule_prob[sel]])
    if len(a):
        keep = a > prune * a.max()
        if max_states is not None and np.count_nonzero(keep) > max_states:
            keep &= _top_per_dot(d, a, max_states)
        if not keep.all():
            k, d, a, gam = k[keep], d[keep], a[keep], gam[keep]
    term = g.dot_kind[d] != NONTERM
    wait = ~term
    t_d, t_a = d[term], a[term]
    next_mass = np.bincount(g.dot_sym[t_d], t_a, g.n_terminals + 1)
    next_mass = next_mass[:-1] + next_mass[-1] / g.n_terminals
    wk, wd = k[wait], d[wait]
    near = g.dot_near_complete[wd]
    nc = c.nc if len(c.nc) == pos else c.nc[:pos]  # a fork may have extended the list
    if near.any():
        nd = wd[near]
        nc.append((wk[near] * g.n_nonterminals + g.dot_lhs[nd], g.dot_sym[nd], gam[wait][near]))
    else:
        nc.append(None)
    cols = _append(c.cols, pos, np.array([[c.steps + 1, c.n_store, int(near.any())]]))
    m = len(wd)
    ints = _append(c.ints, c.n_store, np.stack([np.full(m, pos), wk, wd], axis=1))
    flts = _append(c.flts, c.n_store, np.stack([a[wait], gam[wait]], axis=1))
    out = Chart(cols=cols, n_live=pos + 1, ints=ints, flts=flts, n_store=c.n_store + m, nc=nc,
                t_k=k[term], t_d=t_d, t_a=t_a, t_g=gam[term], next_mass=next_mass, end=end,
                log_scale=log_scale, steps=c.steps + 1, gc_at=c.gc_at)
    if out.n_live >= out.gc_at:
        out = collect(g, out)
    return out


def _top_per_dot(d: np.ndarray, a: np.ndarray, m: int) -> np.ndarray:
    """Mask of the ``m`` most probable origins of each dotted rule.

    Capping per dotted rule rather than per column keeps every hypothesis
    about the structure (one dotted rule each) and thins only the split points
    of ambiguous recursions such as ``X -> X X``, which is where the states
    pile up.
    """
    order = np.lexsort((-a, d))
    ds = d[order]
    first = np.flatnonzero(np.r_[True, ds[1:] != ds[:-1]])
    rank = np.arange(len(d)) - np.repeat(first, np.diff(np.r_[first, len(d)]))
    keep = np.zeros(len(d), dtype=bool)
    keep[order[rank < m]] = True
    return keep


def dead_chart(g: CompiledGrammar, c: Chart) -> Chart:
    """The chart after an impossible observation: nothing can follow, so keep nothing."""
    return initial_like(g, c).replace(log_scale=-math.inf, steps=c.steps + 1)


def initial_like(g: CompiledGrammar, c: Chart) -> Chart:
    return c.replace(
        cols=_new_buffer(np.zeros((0, 3), dtype=np.int64), 3, np.int64), n_live=0,
        ints=_new_buffer(_EMPTY_I, 3, np.int64), flts=_new_buffer(_EMPTY_F, 2, float),
        n_store=0, nc=[], t_k=_EMPTY_I, t_d=_EMPTY_I, t_a=_EMPTY_F, t_g=_EMPTY_F,
        next_mass=np.zeros(g.n_terminals), end=0.0)


def collect(g: CompiledGrammar, c: Chart) -> Chart:
    """Drop the columns no state can complete again, and renumber the positions.

    A column stays alive while its origin is the origin of a state in the
    current column, or of a waiting state in another live column (that state
    may still be completed, and its completion then needs this column). It
    runs when the live columns have grown by a quarter since the last time,
    so its cost per step stays constant.
    """
    n_live = c.n_live
    alive = np.zeros(n_live, dtype=bool)
    alive[c.t_k] = True
    alive[n_live - 1] = True
    starts = c.cols.data[:n_live, 1]
    ends = np.append(starts[1:], c.n_store)
    s_k = c.ints.data[:, 1]
    for p in range(n_live - 1, -1, -1):
        if alive[p] and ends[p] > starts[p]:
            alive[s_k[starts[p]:ends[p]]] = True
    gc_at = max(64, int(np.count_nonzero(alive) * 1.25) + 1)
    if alive.all():
        return c.replace(gc_at=gc_at)
    new_pos = np.cumsum(alive) - 1
    n = g.n_nonterminals
    keep = alive[c.ints.data[: c.n_store, 0]]
    ints = c.ints.data[: c.n_store][keep]
    ints[:, 0] = new_pos[ints[:, 0]]
    ints[:, 1] = new_pos[ints[:, 1]]
    flts = c.flts.data[: c.n_store][keep]
    counts = np.bincount(ints[:, 0], minlength=int(alive.sum()))
    cols = c.cols.data[:n_live][alive].copy()
    cols[:, 1] = np.cumsum(counts) - counts
    nc = [None if e is None else (new_pos[e[0] // n] * n + e[0] % n, e[1], e[2])
          for e, ok in zip(c.nc[:n_live], alive, strict=True) if ok]
    return c.replace(
        cols=_Buffer(cols, len(cols)), n_live=len(cols), ints=_Buffer(ints, len(ints)),
        flts=_Buffer(flts, len(flts)), n_store=len(ints), nc=nc, t_k=new_pos[c.t_k],
        gc_at=gc_at)
