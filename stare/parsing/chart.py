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

import math

import numpy as np

from stare.grammar.compiled import END, NONTERM, CompiledGrammar
from stare.parsing.beam import beam_masks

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

    Columns table (per position): origin step, store offset, near-complete
    offset, largest origin position its near-complete states point to (-1: none).
    Store (per waiting state): column position, origin position, dot, alpha, gamma.
    Near-complete table (per state one symbol short of complete): origin
    position, left-hand side, next nonterminal, gamma. The current column's
    states waiting for a terminal are ``t_*``; its open blocks are ``b_*``
    (block, origin position, log alpha at prediction, log leaf product, length).
    """

    __slots__ = (
        "cols", "n_live", "ints", "flts", "n_store", "nci", "ncf", "n_nc",
        "t_k", "t_d", "t_a", "t_g", "b_b", "b_k", "b_la", "b_lp", "b_m",
        "next_mass", "end", "log_scale", "log_err", "steps", "gc_at",
    )

    def __init__(self, **kw):
        for name in self.__slots__:
            setattr(self, name, kw[name])

    def replace(self, **kw) -> Chart:
        values = {name: getattr(self, name) for name in self.__slots__}
        values.update(kw)
        return Chart(**values)

    @property
    def log_total(self) -> float:
        """The prefix log-likelihood: the summed log scales with their rounding error added back."""
        return self.log_scale + self.log_err

    @property
    def origins(self) -> np.ndarray:
        return self.cols.data[: self.n_live, 0]

    @property
    def n_states(self) -> int:
        if self.n_live == 0:
            return 0
        return (len(self.t_d) + len(self.b_b) + self.n_store
                - int(self.cols.data[self.n_live - 1, 1]))


def _empty_chart(g: CompiledGrammar, **kw) -> Chart:
    values = dict(
        cols=_new_buffer(np.zeros((0, 4), dtype=np.int64), 4, np.int64), n_live=0,
        ints=_new_buffer(_EMPTY_I, 3, np.int64), flts=_new_buffer(_EMPTY_F, 2, float),
        n_store=0, nci=_new_buffer(_EMPTY_I, 3, np.int64), ncf=_new_buffer(_EMPTY_F, 1, float),
        n_nc=0, t_k=_EMPTY_I, t_d=_EMPTY_I, t_a=_EMPTY_F, t_g=_EMPTY_F,
        b_b=_EMPTY_I, b_k=_EMPTY_I, b_la=_EMPTY_F, b_lp=_EMPTY_F, b_m=_EMPTY_I,
        next_mass=np.zeros(g.n_terminals), end=0.0, log_scale=0.0, log_err=0.0, steps=-1,
        gc_at=64)
    values.update(kw)
    return Chart(**values)


def initial_chart(g: CompiledGrammar, prune: float, max_states: int | None) -> Chart:
    """Column 0: the dummy state "-> . S" (alpha 1) and everything it predicts."""
    seed = np.zeros(g.n_nonterminals)
    seed[g.start] = 1.0
    base = _empty_chart(g)
    empty = (_EMPTY_I, _EMPTY_I, _EMPTY_F, _EMPTY_F)
    return _finish(g, base, *empty, base.b_b, base.b_k, base.b_la, base.b_lp, base.b_m,
                   end=0.0, log_scale=0.0, prune=prune, max_states=max_states, seed=seed)


def dead_chart(g: CompiledGrammar, c: Chart) -> Chart:
    """The chart after an impossible observation: nothing can follow, so keep nothing."""
    return _empty_chart(g, log_scale=-math.inf, steps=c.steps + 1)


def advance(g: CompiledGrammar, c: Chart, lik: np.ndarray, prune: float,
            max_states: int | None) -> Chart:
    """The chart after reading one likelihood vector (scan, complete, predict, prune)."""
    if not math.isfinite(c.log_scale):
        return c.replace(steps=c.steps + 1)
    n = g.n_nonterminals
    lik_ext = np.append(lik, lik.mean())  # the wildcard reads the mean
    # Scan: every state waiting for a terminal moves on.
    w = lik_ext[g.dot_sym[c.t_d]]
    a = c.t_a * w
    mass = float(a.sum())
    # Open blocks read one more leaf: weight P(M > m) * leaves so far * new leaf.
    b_b, b_k, b_m = c.b_b, c.b_k, c.b_m + 1
    if len(b_b):
        leaf = (g.block_q @ lik_ext) / (1.0 - g.block_p)
        with np.errstate(divide="ignore"):
            log_leaf = np.log(leaf)
        b_lp = c.b_lp + log_leaf[b_b]
        g.lengths.ensure(int(b_m.max()))
        scanned = np.exp(c.b_la + g.lengths.log_surv[b_b, b_m - 1] + b_lp)
        mass += float(scanned.sum())
    else:
        b_lp = c.b_lp
    if not mass > 0.0:
        return dead_chart(g, c)
    log_mass = math.log(mass)
    a /= mass
    gam = c.t_g * w / mass
    k = c.t_k
    d = c.t_d + 1
    done = g.dot_kind[d] == END
    comp = np.zeros((c.n_live, n))
    flat = comp.reshape(-1)
    np.add.at(flat, k[done] * n + g.dot_lhs[d[done]], gam[done])
    if len(b_b):
        b_lp = b_lp - log_mass
        # Each block ends here with probability P(M = m): a complete state.
        ends = np.exp(g.lengths.log_pmf[b_b, b_m] + b_lp)
        np.add.at(flat, b_k * n + g.block_nt[b_b], ends)
        first = np.concatenate([k[done], b_k])
    else:
        first = k[done]
    _complete_chains(g, c, comp, first)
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
    # Neumaier-compensated running sum: 100,000 log scales lose no digits.
    total = c.log_scale + log_mass
    if abs(c.log_scale) >= abs(log_mass):
        err = c.log_err + ((c.log_scale - total) + log_mass)
    else:
        err = c.log_err + ((log_mass - total) + c.log_scale)
    out = _finish(g, c, k, d, a, gam, b_b, b_k, c.b_la, b_lp, b_m, end=end,
                  log_scale=total, prune=prune, max_states=max_states)
    out.log_err = err
    return out


def _ranges(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Concatenation of the index ranges [starts[i], ends[i])."""
    lengths = ends - starts
    total = int(lengths.sum())
    if total == 0:
        return _EMPTY_I
    offsets = np.cumsum(lengths) - lengths
    return np.repeat(starts - offsets, lengths) + np.arange(total)


def _advance_waiting(g: CompiledGrammar, c: Chart, rows: np.ndarray, v: np.ndarray):
    """Complete the waiting states of the columns ``rows`` with their complete mass ``v``."""
    starts = c.cols.data[: c.n_live, 1]
    ends = np.append(starts[1:], c.n_store)
    idx = _ranges(starts[rows], ends[rows])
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
    column j, which are complete states with smaller origins, and so on. The
    map from complete states to the complete states they produce is linear
    and nilpotent (origins only decrease), so the total is the sum of its
    powers applied to the scanned complete states: each round pushes the mass
    added in the previous round one link further, over all positions at once,
    until nothing is added. Rounds are bounded by the longest chain, which
    for activity grammars is their nesting depth.
    """
    if not len(first) or not c.n_nc:
        return
    n_live = c.n_live
    cols = c.cols.data[:n_live]
    has_nc = cols[:, 3] >= 0
    nc_start = cols[:, 2]
    nc_end = np.append(nc_start[1:], c.n_nc)
    n = g.n_nonterminals
    delta = comp
    active = np.unique(first)
    active = active[has_nc[active]]
    while len(active):
        idx = _ranges(nc_start[active], nc_end[active])
        ints = c.nci.data[idx]
        src = np.repeat(np.arange(len(active)), nc_end[active] - nc_start[active])
        rows = delta[active]
        v = rows @ g.unit_closure.T if g.has_units else rows
        vals = c.ncf.data[idx, 0] * v[src, ints[:, 2]]
        hit = np.flatnonzero(vals)
        if not len(hit):
            return
        k = ints[hit, 0]
        delta = np.zeros_like(comp)
        np.add.at(delta.reshape(-1), k * n + ints[hit, 1], vals[hit])
        comp += delta
        active = np.unique(k)
        active = active[has_nc[active]]


def _finish(g: CompiledGrammar, c: Chart, k, d, a, gam, b_b, b_k, b_la, b_lp, b_m, *, end,
            log_scale, prune, max_states, seed=None) -> Chart:
    """Predict, prune and store a new column built from its states and open blocks."""
    pos = c.n_live
    n = g.n_nonterminals
    wait = g.dot_kind[d] == NONTERM
    a_nt = np.bincount(g.dot_sym[d[wait]], a[wait], n)
    if seed is not None:
        a_nt = a_nt + seed
    # Prediction with the left-corner closure: Z_i -> . nu gets sum_Y a[Y] R_L[Y, Z] P(Z -> nu).
    p = a_nt @ g.left_closure
    pa = p[g.rule_lhs] * g.rule_prob
    sel = np.flatnonzero(pa > 0.0)
    k = np.concatenate([k, np.full(len(sel), pos, dtype=np.int64)])
    d = np.concatenate([d, g.rule_first[sel]])
    a = np.concatenate([a, pa[sel]])
    gam = np.concatenate([gam, g.rule_prob[sel]])
    # ... and a block opens wherever its nonterminal is predicted.
    if g.n_blocks:
        pb = p[g.block_nt]
        new = np.flatnonzero(pb > 0.0)
        with np.errstate(divide="ignore"):
            b_b = np.concatenate([b_b, new])
            b_k = np.concatenate([b_k, np.full(len(new), pos, dtype=np.int64)])
            b_la = np.concatenate([b_la, np.log(pb[new])])
            b_lp = np.concatenate([b_lp, np.zeros(len(new))])
            b_m = np.concatenate([b_m, np.zeros(len(new), dtype=np.int64)])
        g.lengths.ensure(int(b_m.max()) if len(b_m) else 0)
        b_log_a = b_la + g.lengths.log_surv[b_b, b_m] + b_lp
        b_a = np.exp(b_log_a)  # alpha of "still open"
    else:
        b_a = b_log_a = _EMPTY_F
    # Beam (stare.parsing.beam): the column's best, and the best of each group.
    keep, b_keep = beam_masks(d, a, b_b, b_log_a, g.n_dots, g.n_blocks, prune, max_states)
    if keep is not None:
        k, d, a, gam = k[keep], d[keep], a[keep], gam[keep]
    if b_keep is not None:
        b_b, b_k, b_la, b_lp, b_m, b_a = (x[b_keep] for x in (b_b, b_k, b_la, b_lp, b_m, b_a))
    term = g.dot_kind[d] != NONTERM
    wait = ~term
    t_d, t_a = d[term], a[term]
    next_mass = np.bincount(g.dot_sym[t_d], t_a, g.n_terminals + 1)
    if len(b_b):
        open_mass = np.bincount(b_b, b_a, g.n_blocks)
        next_mass = next_mass + (open_mass / (1.0 - g.block_p)) @ g.block_q
    next_mass = next_mass[:-1] + next_mass[-1] / g.n_terminals
    # This column's waiting states join the store; its near-complete ones, the nc table.
    wk, wd, wa, wg = k[wait], d[wait], a[wait], gam[wait]
    near = np.flatnonzero(g.dot_near_complete[wd])
    nd = wd[near]
    reach = int(wk[near].max()) if len(near) else -1
    cols = _append(c.cols, pos, np.array([[c.steps + 1, c.n_store, c.n_nc, reach]]))
    ints = _append(c.ints, c.n_store, np.stack([np.full(len(wd), pos), wk, wd], axis=1))
    flts = _append(c.flts, c.n_store, np.stack([wa, wg], axis=1))
    nci = _append(c.nci, c.n_nc, np.stack([wk[near], g.dot_lhs[nd], g.dot_sym[nd]], axis=1))
    ncf = _append(c.ncf, c.n_nc, wg[near].reshape(-1, 1))
    out = Chart(cols=cols, n_live=pos + 1, ints=ints, flts=flts, n_store=c.n_store + len(wd),
                nci=nci, ncf=ncf, n_nc=c.n_nc + len(near),
                t_k=k[term], t_d=t_d, t_a=t_a, t_g=gam[term],
                b_b=b_b, b_k=b_k, b_la=b_la, b_lp=b_lp, b_m=b_m, next_mass=next_mass,
                end=end, log_scale=log_scale, log_err=c.log_err, steps=c.steps + 1,
                gc_at=c.gc_at)
    if out.n_live >= out.gc_at:
        out = collect(g, out)
    return out


def collect(g: CompiledGrammar, c: Chart) -> Chart:
    """Drop the waiting states that can never advance again, and the columns left empty.

    A waiting state ``X_q -> ... . Z ...`` stored in column r advances only
    if a Z (or something Z reaches by unit rules) still completes with
    origin r. What can still complete with origin p is known from the top
    down: the left-hand sides of the current column's states and open blocks
    with origin p, and of the live waiting states with origin p in later
    columns. So one pass from the newest column down marks the live waiting
    states; a column stays only while something can complete with its origin.
    It runs when the live columns have grown by a quarter since the last
    time, so its cost per step stays constant.
    """
    n_live = c.n_live
    n = g.n_nonterminals
    cur = n_live - 1
    can = np.zeros((n_live, n), dtype=bool)
    can[c.t_k, g.dot_lhs[c.t_d]] = True
    can[c.b_k, g.block_nt[c.b_b]] = True
    starts = c.cols.data[:n_live, 1]
    ends = np.append(starts[1:], c.n_store)
    ints = c.ints.data[: c.n_store]
    entry_live = np.zeros(c.n_store, dtype=bool)
    entry_live[starts[cur]:] = True
    reaches = g.unit_reach
    for p in range(cur, -1, -1):
        a, b = starts[p], ends[p]
        if b == a:
            continue
        if p == cur:
            live = np.arange(a, b)
            can[ints[live, 1], g.dot_lhs[ints[live, 2]]] = True
            continue
        waits = g.dot_sym[ints[a:b, 2]]
        # The column's own predictions (origin p) can make more of it live: repeat
        # until what can complete with origin p stops growing.
        while can[p].any():
            before = can[p].copy()
            entry_live[a:b] = (reaches @ before.astype(float) > 0)[waits]
            live = np.flatnonzero(entry_live[a:b]) + a
            can[ints[live, 1], g.dot_lhs[ints[live, 2]]] = True
            if (can[p] == before).all():
                break
    alive = can.any(axis=1)
    alive[cur] = True
    gc_at = max(64, int(np.count_nonzero(alive) * 1.25) + 1)
    if entry_live.all() and alive.all():
        return c.replace(gc_at=gc_at)
    new_pos = np.cumsum(alive) - 1
    keep = entry_live & alive[ints[:, 0]]
    kept = ints[keep]
    kept[:, :2] = new_pos[kept[:, :2]]
    flts = c.flts.data[: c.n_store][keep]
    cols = c.cols.data[:n_live].copy()
    nc_owner = np.repeat(np.arange(n_live), np.diff(np.append(cols[:, 2], c.n_nc)))
    nci = c.nci.data[: c.n_nc]
    z_live = (can.astype(float) @ reaches.T) > 0  # counts as floats: int8 would wrap
    z_live[cur] = True
    nc_keep = alive[nc_owner] & z_live[nc_owner, nci[:, 2]]
    nci = nci[nc_keep]
    nci[:, 0] = new_pos[nci[:, 0]]
    ncf = c.ncf.data[: c.n_nc][nc_keep]
    nc_owner = new_pos[nc_owner[nc_keep]]
    cols = cols[alive]
    counts = np.bincount(kept[:, 0], minlength=len(cols))
    cols[:, 1] = np.cumsum(counts) - counts
    nc_counts = np.bincount(nc_owner, minlength=len(cols))
    cols[:, 2] = np.cumsum(nc_counts) - nc_counts
    reach = np.full(len(cols), -1, dtype=np.int64)
    np.maximum.at(reach, nc_owner, nci[:, 0])
    cols[:, 3] = reach
    return c.replace(
        cols=_Buffer(cols, len(cols)), n_live=len(cols), ints=_Buffer(kept, len(kept)),
        flts=_Buffer(flts, len(flts)), n_store=len(kept), nci=_Buffer(nci, len(nci)),
        ncf=_Buffer(ncf, len(ncf)), n_nc=len(nci), t_k=new_pos[c.t_k], b_k=new_pos[c.b_k],
        gc_at=gc_at)
