"""The Earley chart as arrays: one immutable snapshot per step, shared by forks.

A step scans the current column's states, completes (through the store of
waiting states, near-complete chains and Leo jumps), predicts with the
left-corner closure and prunes; the storage is `stare.parsing.store`,
right-recursion jumps `stare.parsing.leo`, and dropping what the future cannot
use `stare.parsing.collect`.
"""

from __future__ import annotations

import math

import numpy as np

from stare.grammar.compiled import END, NONTERM, CompiledGrammar
from stare.parsing.beam import beam_masks
from stare.parsing.classes import merge_origins, origin_classes
from stare.parsing.collect import collect
from stare.parsing.lengths import log_pmf, log_surv
from stare.parsing.leo import leo_entries, leo_jumps
from stare.parsing.small import advance_small, applies
from stare.parsing.store import (
    COL_LEO,
    EMPTY_F,
    EMPTY_I,
    Chart,
    append,
    append_columns,
    empty_chart,
    ranges,
)

__all__ = ["Chart", "advance", "collect", "dead_chart", "initial_chart"]

_CLASS_TRIAL = 32


def initial_chart(g: CompiledGrammar, prune: float, max_states: int | None,
                  group_prune: float = 0.0, merge: bool = False) -> Chart:
    """Column 0: the dummy state "-> . S" (alpha 1) and everything it predicts."""
    seed = np.zeros(g.n_nonterminals)
    seed[g.start] = 1.0
    base = empty_chart(g)
    empty = (EMPTY_I, EMPTY_I, EMPTY_F, EMPTY_F)
    return _finish(g, base, *empty, base.b_b, base.b_k, base.b_la, base.b_lp, base.b_m,
                   end=0.0, log_scale=0.0, prune=prune, max_states=max_states, seed=seed,
                   group_prune=group_prune, merge=merge)


def dead_chart(g: CompiledGrammar, c: Chart) -> Chart:
    """The chart after an impossible observation: nothing can follow, so keep nothing."""
    return empty_chart(g, log_scale=-math.inf, steps=c.steps + 1)


def advance(g: CompiledGrammar, c: Chart, lik: np.ndarray, prune: float,
            max_states: int | None, group_prune: float = 0.0, merge: bool = False) -> Chart:
    """The chart after reading one likelihood vector (scan, complete, predict, prune)."""
    if not math.isfinite(c.log_scale):
        return c.replace(steps=c.steps + 1)
    if applies(g, c, merge):  # a few dozen states: plain Python (stare.parsing.small)
        out = advance_small(g, c, lik, prune, max_states, group_prune)
        if out is None:
            return dead_chart(g, c)
        if out.n_live >= out.gc_at:
            out = collect(g, out)
        return out
    n = g.n_nonterminals
    lik_ext = np.empty(len(lik) + 1)
    lik_ext[:-1] = lik
    lik_ext[-1] = lik.sum() / len(lik)  # the wildcard reads the mean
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
        scanned = np.exp(c.b_la + log_surv(g, b_b, b_m - 1) + b_lp)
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
        ends = np.exp(log_pmf(g, b_b, b_m) + b_lp)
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
    if len(parts) > 1 and len(k) > 1:
        # Merge the states reached twice (np.unique's sums, with fewer calls).
        key = k * g.n_dots + d
        order = np.argsort(key, kind="stable")
        ks = key[order]
        new = np.empty(len(ks), dtype=bool)
        new[0] = True
        np.not_equal(ks[1:], ks[:-1], out=new[1:])
        if not new.all():
            group = np.cumsum(new) - 1
            a = np.bincount(group, a[order])
            gam = np.bincount(group, gam[order])
            ks = ks[new]
            k, d = ks // g.n_dots, ks % g.n_dots
    # One state for the origins of a dotted rule whose futures are proportional (opt-in:
    # exact, and a win on long inputs, but it slows the loop's short tracks; docs/parser.md).
    merged = c.n_merged
    if merge and (merged or c.steps < _CLASS_TRIAL):
        n_before = len(k)
        k, d, a, gam = merge_origins(g, c, k, d, a, gam)
        merged += n_before - len(k)
    # Neumaier-compensated running sum: 100,000 log scales lose no digits.
    total = c.log_scale + log_mass
    if abs(c.log_scale) >= abs(log_mass):
        err = c.log_err + ((c.log_scale - total) + log_mass)
    else:
        err = c.log_err + ((log_mass - total) + c.log_scale)
    out = _finish(g, c, k, d, a, gam, b_b, b_k, c.b_la, b_lp, b_m, end=end,
                  log_scale=total, prune=prune, max_states=max_states, group_prune=group_prune,
                  n_merged=merged, merge=merge)
    out.log_err = err
    return out


def _gather(keys: np.ndarray, want: np.ndarray):
    """Indices of the entries of the sorted ``keys`` equal to each of ``want``, and for
    each index which of ``want`` it matched."""
    lo = np.searchsorted(keys, want, "left")
    hi = np.searchsorted(keys, want, "right")
    return ranges(lo, hi), np.repeat(np.arange(len(want)), hi - lo)


def _advance_waiting(g: CompiledGrammar, c: Chart, rows: np.ndarray, v: np.ndarray):
    """Complete the waiting states of the columns ``rows`` with their complete mass ``v``."""
    r, y = np.nonzero(v)
    idx, src = _gather(c.sk.data[: c.n_store, 0], rows[r] * (2 * g.n_nonterminals) + y)
    ints = c.ints.data[idx]
    flts = c.flts.data[idx]
    f = v[r[src], y[src]]
    nd = ints[:, 2] + 1
    sel = np.flatnonzero(g.dot_kind[nd] != END)  # unit rules: R_U stands for them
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
    until nothing is added. A completion that column j has a Leo entry for
    (stare.parsing.leo) skips its chain and lands at the chain's end in one
    round. Rounds are bounded by the longest chain that is not jumped, which
    for activity grammars is their nesting depth.
    """
    if not len(first) or not (c.n_nc or c.n_leo):
        return
    n_live = c.n_live
    cols = c.cols.data[:n_live]
    leo_start = cols[:, COL_LEO]
    leo_end = np.append(leo_start[1:], c.n_leo)
    has_nc = cols[:, 3] >= 0
    has = has_nc | (leo_end > leo_start)
    n = g.n_nonterminals
    delta = comp
    active = np.unique(first)
    active = active[has[active]]
    while len(active):
        jumps = leo_jumps(c, comp, delta, active, leo_start, leo_end) if c.n_leo else None
        chain = active[has_nc[active]]
        rows = delta[chain]
        v = rows @ g.unit_closure.T if g.has_units else rows
        r, y = np.nonzero(v)
        idx, src = _gather(c.nk.data[: c.n_nc, 0], chain[r] * n + y)
        ints = c.nci.data[idx]
        vals = c.ncf.data[idx, 0] * v[r[src], y[src]]
        hit = np.flatnonzero(vals)
        if not len(hit) and jumps is None:
            return
        k = ints[hit, 0]
        delta = np.zeros_like(comp)
        np.add.at(delta.reshape(-1), k * n + ints[hit, 1], vals[hit])
        if jumps is not None:
            t, mass = jumps
            np.add.at(delta, t, mass)
            k = np.concatenate([k, t])
        comp += delta
        active = np.unique(k)
        active = active[has[active]]


def _finish(g: CompiledGrammar, c: Chart, k, d, a, gam, b_b, b_k, b_la, b_lp, b_m, *, end,
            log_scale, prune, max_states, seed=None, group_prune=0.0, n_merged=0,
            merge=False) -> Chart:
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
        b_log_a = b_la + log_surv(g, b_b, b_m) + b_lp
        b_a = np.exp(b_log_a)  # alpha of "still open"
    else:
        b_a = b_log_a = EMPTY_F
    # Beam (stare.parsing.beam): the column's best, and the best of each group.
    keep, b_keep = beam_masks(d, a, b_b, b_log_a, g.n_dots, g.n_blocks, prune, max_states,
                              group_prune)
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
    near_flag = g.dot_near_complete[wd]
    skey = g.dot_sym[wd] + n * near_flag
    if len(skey) > 1:
        order = np.argsort(skey, kind="stable")
        wk, wd, wa, wg, skey, near_flag = (x[order] for x in (wk, wd, wa, wg, skey, near_flag))
    near = np.flatnonzero(near_flag)
    nd = wd[near]
    reach = int(wk[near].max()) if len(near) else -1
    cols = append(c.cols, pos, np.array([[c.steps + 1, c.n_store, c.n_nc, reach, c.n_leo]]))
    leo_i, leo_w = leo_entries(g, c, pos, wk, wd, wg, near, seed is not None)
    # Classes are computed while they pay: a chart that has merged nothing in its first
    # _CLASS_TRIAL columns (ROOM's, a right-recursive chain's: every context there names
    # its own origin) stops computing them, which saves their cost on small charts.
    if merge and seed is None and (n_merged or c.steps < _CLASS_TRIAL):
        xs = np.unique(np.concatenate([g.dot_lhs[d[k == pos]], g.block_nt[b_b[b_k == pos]]]))
        cls_k, cls_i, cls_f = origin_classes(g, c, pos, c.steps + 1, xs, wk, wd, wa, wg)
    else:
        cls_k = cls_i = EMPTY_I
        cls_f = EMPTY_F
    m = len(wd)
    ints = append_columns(c.ints, c.n_store, m, pos, wk, wd)
    flts = append_columns(c.flts, c.n_store, m, wa, wg)
    sk = append_columns(c.sk, c.n_store, m, pos * 2 * n + skey)
    if len(near):
        nsym = g.dot_sym[nd]
        nci = append_columns(c.nci, c.n_nc, len(nd), wk[near], g.dot_lhs[nd], nsym)
        ncf = append_columns(c.ncf, c.n_nc, len(nd), wg[near])
        nk = append_columns(c.nk, c.n_nc, len(nd), pos * n + nsym)
    else:
        nci, ncf, nk = c.nci, c.ncf, c.nk
    # Positionally, in slot order (Chart.of: a tenth of the keyword constructor's cost).
    out = Chart.of(cols, pos + 1, ints, flts, sk, c.n_store + len(wd), nci, ncf, nk,
                   c.n_nc + len(near), append(c.li, c.n_leo, leo_i),
                   append(c.lw, c.n_leo, leo_w), c.n_leo + len(leo_w),
                   append(c.ck, c.n_cls, cls_k.reshape(-1, 1)),
                   append(c.cid, c.n_cls, cls_i.reshape(-1, 1)),
                   append(c.cf, c.n_cls, cls_f.reshape(-1, 1)), c.n_cls + len(cls_k),
                   k[term], t_d, t_a, gam[term], b_b, b_k, b_la, b_lp, b_m, next_mass,
                   end, log_scale, c.log_err, c.steps + 1, c.gc_at, n_merged)
    if out.n_live >= out.gc_at:
        out = collect(g, out)
    return out
