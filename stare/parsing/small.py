"""The step of `stare.parsing.chart.advance` in plain Python, for small charts.

On a chart of a few dozen states (ROOM, ``S -> enter ROOM exit``, holds 10-30
states a column) the array step is a fixed few hundred numpy calls, each a
microsecond or more of dispatch for a handful of numbers; the same arithmetic
on Python floats costs a fraction of that. This module does the same scan,
completion, merge, prediction, beam and store update as the array step,
state by state and in the same order, with numpy's own summation where it
sums (`pairwise_sum`; bincounts are sequential), so the numbers are the same
except where BLAS may add a matrix product's terms in another order
(tests/test_parser_small.py compares the two steps to 1e-12 relative on random
grammars, and bit for bit on ROOM).

It takes the step only where the array step has nothing it leaves out: no
closed-form blocks in the grammar, no merged origins, and no near-complete
chains or Leo entries in the chart (those make the array step's completion
rounds). Everything else, and any chart past `SMALL_STATES` states or a
grammar past `SMALL_NONTERMINALS`, goes through the array step; both read and
write the same chart, so they can take turns on one.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from stare.grammar.compiled import END, NONTERM, CompiledGrammar
from stare.parsing.beam import kept_states
from stare.parsing.leo import leo_entries
from stare.parsing.store import (
    COL_STEP,
    COL_STORE,
    EMPTY_F,
    EMPTY_I,
    Chart,
    append,
    append_columns,
)

SMALL_STATES = 64
SMALL_NONTERMINALS = 32

_TABLES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


class _Tables:
    """The grammar's index arrays as Python lists (and dense closures as nested lists)."""

    def __init__(self, g: CompiledGrammar):
        self.eligible = (g.n_blocks == 0 and g.n_nonterminals <= SMALL_NONTERMINALS
                         and isinstance(g.left_closure, np.ndarray)
                         and (not g.has_units or isinstance(g.unit_closure, np.ndarray)))
        if not self.eligible:
            return
        self.dot_sym = g.dot_sym.tolist()
        self.dot_kind = g.dot_kind.tolist()
        self.dot_lhs = g.dot_lhs.tolist()
        self.near = g.dot_near_complete.tolist()
        # Prediction: per nonterminal Y, the (rule first dot, rule prob, R_L[Y, lhs]) rows.
        left = np.asarray(g.left_closure)
        self.left = [[(z, float(left[y, z])) for z in np.flatnonzero(left[y]).tolist()]
                     for y in range(g.n_nonterminals)]
        self.rules = [(int(lhs), int(first), float(p)) for lhs, first, p in
                      zip(g.rule_lhs, g.rule_first, g.rule_prob, strict=True)]
        unit = np.asarray(g.unit_closure) if g.has_units else None
        # Per y, {x: R_U[y, x]} over the nonzero entries.
        self.unit_rows = None if unit is None else [
            {x: float(unit[y, x]) for x in np.flatnonzero(unit[y]).tolist()}
            for y in range(g.n_nonterminals)]


def _tables(g: CompiledGrammar) -> _Tables:
    t = _TABLES.get(g)
    if t is None:
        t = _TABLES[g] = _Tables(g)
    return t


def applies(g: CompiledGrammar, c: Chart, merge: bool) -> bool:
    """Whether `advance_small` takes this step (else the array step does)."""
    return (not merge and c.n_nc == 0 and c.n_leo == 0 and len(c.t_d) <= SMALL_STATES
            and _tables(g).eligible)


def advance_small(g: CompiledGrammar, c: Chart, lik: np.ndarray, prune: float,
                  max_states: int | None, group_prune: float) -> Chart | None:
    """`advance` for a chart `applies` accepts, before collection (the caller runs
    `stare.parsing.collect.collect` when it is due); None after an impossible observation."""
    t = _tables(g)
    n = g.n_nonterminals
    lik_ext = lik.tolist()
    lik_ext.append(pairwise_sum(lik_ext) / len(lik_ext))  # the wildcard reads the mean
    dot_sym, dot_kind, dot_lhs = t.dot_sym, t.dot_kind, t.dot_lhs
    t_d = c.t_d.tolist()
    w = [lik_ext[dot_sym[d]] for d in t_d]
    a = [x * y for x, y in zip(c.t_a.tolist(), w, strict=True)]
    mass = pairwise_sum(a)
    if not mass > 0.0:
        return None
    log_mass = math.log(mass)
    ks, ds, als, gs = [], [], [], []
    comp: dict[int, dict[int, float]] = {}
    for k, d, x, tg, y in zip(c.t_k.tolist(), t_d, a, c.t_g.tolist(), w, strict=True):
        d += 1
        if dot_kind[d] == END:
            row = comp.get(k)
            if row is None:
                row = comp[k] = {}
            z = dot_lhs[d]
            row[z] = row.get(z, 0.0) + tg * y / mass
        else:
            ks.append(k)
            ds.append(d)
            als.append(x / mass)
            gs.append(tg * y / mass)
    rows = sorted(comp)  # a column whose complete mass is all zero advances nothing
    end = 0.0
    if rows:
        unit = t.unit_rows
        if rows[0] == 0 and int(c.cols.data[0, COL_STEP]) == 0:
            end = _through_units(unit, comp[0], g.start)
        # The stored states of the completed columns, read from one span of the store: it
        # is sorted by column and, within one, by what the states wait for, so reading a
        # column in order visits its nonterminals in the order the array step gathers them.
        two_n = 2 * n
        first, last = rows[0], rows[-1]
        # (rows past n_live in the buffer belong to other charts, or to none)
        bounds = c.cols.data[first:min(last + 2, c.n_live), COL_STORE].tolist()
        if last + 1 == c.n_live:
            bounds.append(c.n_store)
        lo, hi = bounds[0], bounds[last + 1 - first]
        key = c.sk.data[lo:hi, 0].tolist()
        ints = c.ints.data[lo:hi].tolist()
        flts = c.flts.data[lo:hi].tolist()
        for r in rows:
            row = comp[r]
            base = r * two_n
            single = next(iter(row.items())) if len(row) == 1 else None
            for e in range(bounds[r - first] - lo, bounds[r + 1 - first] - lo):
                y = key[e] - base
                if y >= n:
                    continue  # near-complete: only the near-complete table advances it
                if single is None:
                    f = _through_units(unit, row, y)
                elif unit is None:
                    f = single[1] if y == single[0] else 0.0
                else:  # one complete nonterminal (the usual case): one product
                    u = unit[y].get(single[0])
                    f = 0.0 if u is None else 0.0 + single[1] * u
                if f != 0.0:
                    st = ints[e]
                    nd = st[2] + 1
                    if dot_kind[nd] != END:  # unit rules: R_U stands for them
                        fl = flts[e]
                        ks.append(st[1])
                        ds.append(nd)
                        als.append(fl[0] * f)
                        gs.append(fl[1] * f)
        if len(ks) > 1:
            ks, ds, als, gs = _merge_twins(ks, ds, als, gs, g.n_dots)
    total = c.log_scale + log_mass
    if abs(c.log_scale) >= abs(log_mass):
        err = c.log_err + ((c.log_scale - total) + log_mass)
    else:
        err = c.log_err + ((log_mass - total) + c.log_scale)
    out = _finish_small(g, t, c, ks, ds, als, gs, end, total, prune, max_states, group_prune)
    out.log_err = err
    return out


def _through_units(unit, row: dict[int, float], y: int) -> float:
    """What the complete masses ``row`` (by nonterminal) complete of ``y``: sum over x of
    ``row[x] R_U[y, x]``, added in the order of x as the array step's product adds them."""
    if unit is None:
        return row.get(y, 0.0)
    u = unit[y]
    f = 0.0
    for x in sorted(row) if len(row) > 1 else row:
        r = u.get(x)
        if r is not None:
            f += row[x] * r
    return f


def pairwise_sum(a: list[float]) -> float:
    """``np.sum`` of a float64 array, bit for bit: numpy's pairwise summation (eight
    running sums over blocks of at most 128, halves above that)."""
    n = len(a)
    if n < 8:
        res = 0.0
        for x in a:
            res += x
        return res
    if n <= 128:
        r = a[:8]
        stop = n - n % 8
        for i in range(8, stop, 8):
            for j in range(8):
                r[j] += a[i + j]
        res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for x in a[stop:]:
            res += x
        return res
    half = n // 2
    half -= half % 8
    return pairwise_sum(a[:half]) + pairwise_sum(a[half:])


def _merge_twins(ks, ds, als, gs, n_dots):
    """One state per (origin, dot), summed in the stable sorted order (the array step's)."""
    keys = [k * n_dots + d for k, d in zip(ks, ds, strict=True)]
    if len(set(keys)) == len(keys):
        return ks, ds, als, gs
    order = sorted(range(len(keys)), key=keys.__getitem__)
    nk, nd, na, ng = [], [], [], []
    last = None
    for i in order:
        if keys[i] == last:
            na[-1] += als[i]
            ng[-1] += gs[i]
        else:
            last = keys[i]
            nk.append(ks[i])
            nd.append(ds[i])
            na.append(0.0 + als[i])
            ng.append(0.0 + gs[i])
    return nk, nd, na, ng


def _finish_small(g, t, c, ks, ds, als, gs, end, log_scale, prune, max_states,
                  group_prune) -> Chart:
    """`stare.parsing.chart._finish` without blocks, classes or the start seed."""
    pos = c.n_live
    n = g.n_nonterminals
    dot_sym, dot_kind = t.dot_sym, t.dot_kind
    a_nt = [0.0] * n
    for d, x in zip(ds, als, strict=True):
        if dot_kind[d] == NONTERM:
            a_nt[dot_sym[d]] += x
    p = [0.0] * n
    for y in range(n):
        if a_nt[y] != 0.0:
            for z, r in t.left[y]:
                p[z] += a_nt[y] * r
    for lhs, first, prob in t.rules:
        pa = p[lhs] * prob
        if pa > 0.0:
            ks.append(pos)
            ds.append(first)
            als.append(pa)
            gs.append(prob)
    keep = kept_states(ds, als, prune, max_states, group_prune)
    states = zip(ks, ds, als, gs, strict=True)
    if keep is not None:
        states = [(ks[i], ds[i], als[i], gs[i]) for i in keep]
    nt = g.n_terminals
    next_mass = [0.0] * (nt + 1)
    term, wait = [], []
    near = t.near
    for st in states:
        d = st[1]
        if dot_kind[d] != NONTERM:
            term.append(st)
            next_mass[dot_sym[d]] += st[2]
        else:
            wait.append((dot_sym[d] + n * near[d], *st))
    wild = next_mass[nt] / nt
    next_arr = np.array([m + wild for m in next_mass[:nt]])
    wait.sort(key=_first)  # stable: by what the state waits for, then as they came
    m = len(wait)
    near_at = [j for j, w in enumerate(wait) if near[w[2]]]
    reach = max(wait[j][1] for j in near_at) if near_at else -1
    cols = append(c.cols, pos, [(c.steps + 1, c.n_store, c.n_nc, reach, c.n_leo)])
    if m:
        base = pos * 2 * n
        ints = append(c.ints, c.n_store, [(pos, w[1], w[2]) for w in wait])
        flts = append(c.flts, c.n_store, [(w[3], w[4]) for w in wait])
        sk = append(c.sk, c.n_store, [(w[0] + base,) for w in wait])
    else:
        ints, flts, sk = c.ints, c.flts, c.sk
    nci, ncf, nk, li, lw = c.nci, c.ncf, c.nk, c.li, c.lw
    n_leo = c.n_leo
    if near_at:
        near_idx = np.array(near_at, dtype=np.int64)
        wk = np.array([w[1] for w in wait], dtype=np.int64)
        wd = np.array([w[2] for w in wait], dtype=np.int64)
        wg = np.array([w[4] for w in wait])
        leo_i, leo_w = leo_entries(g, c, pos, wk, wd, wg, near_idx, False)
        nd = wd[near_idx]
        nsym = g.dot_sym[nd]
        nci = append_columns(c.nci, c.n_nc, len(nd), wk[near_idx], g.dot_lhs[nd], nsym)
        ncf = append_columns(c.ncf, c.n_nc, len(nd), wg[near_idx])
        nk = append_columns(c.nk, c.n_nc, len(nd), pos * n + nsym)
        li, lw = append(c.li, c.n_leo, leo_i), append(c.lw, c.n_leo, leo_w)
        n_leo += len(leo_w)
    if term:
        tk, td, ta, tg = zip(*term, strict=True)
        t_k, t_d = np.array(tk, dtype=np.int64), np.array(td, dtype=np.int64)
        t_a, t_g = np.array(ta), np.array(tg)
    else:
        t_k = t_d = EMPTY_I
        t_a = t_g = EMPTY_F
    # Positionally, in slot order (Chart.of; tests/test_parser_small.py checks the order).
    out = Chart.of(cols, pos + 1, ints, flts, sk, c.n_store + m, nci, ncf, nk,
                   c.n_nc + len(near_at), li, lw, n_leo, c.ck, c.cid, c.cf, c.n_cls,
                   t_k, t_d, t_a, t_g, c.b_b, c.b_k, c.b_la, c.b_lp, c.b_m,
                   next_arr, end, log_scale, c.log_err, c.steps + 1, c.gc_at, c.n_merged)
    return out


def _first(row: tuple) -> int:
    return row[0]
