"""Origins with proportional futures: one state for many origins of a dotted rule.

A state ``X_j -> lambda . mu`` of the current column differs from the same
dotted rule with another origin j' only in what a complete X with origin j
does to column j's waiting states. Call that the *effect* E(j, X): a linear
map from the complete X's inner probability m to the states and completions
it produces. When E(j', X)[m] = E(j, X)[lambda m] for every m, the two states
can be one: origin j, forward probability alpha + alpha', inner probability
gamma + lambda gamma' (forward and inner probabilities of a state evolve by
the same factors until it completes, and only the inner one enters the
completion). That is exact, with the literal chart's sums in another order.

Where it pays: in a long stretch where many boundaries explain the input about
equally well (the thesis grammars' long actions read as noise), a dotted rule
such as ``W_CLOSE -> WANDER . CLOSE`` holds one origin per possible boundary,
hundreds of them, and every ending block then completes all of them. Their
effects are proportional when each origin's context is: ``AFTER -> . W_CLOSE
W_GETIN`` predicted at j, whose own completion passes on to ``S -> BEFORE
UNLOAD . AFTER`` with origin 0, differs from the same at j' only by the inner
probability of ``BEFORE UNLOAD`` up to j or j'.

How it is decided (`origin_classes`, once per column, when the column is
finished and its waiting states are final): the effect of X at column q is
described by its *terms*, one per waiting state e of column q that a complete
X advances (directly or through unit rules, coefficient c = R_U[waited, X]):

* e near-complete (origin k, left-hand side Y): a complete Y with origin k,
  inner c gamma_e; described by the class of (k, Y) times its scale, or by
  (k's step, Y) when (k, Y) has no class;
* otherwise: a new state (k, dot + 1) with inner c gamma_e and forward
  c alpha_e; described by its dot and the class of (k, Y) (or (k's step, Y)),
  its inner times that class's scale.

Terms with equal descriptions add. The class of (q, X) is a hash of the sorted
descriptions and of the coefficient vector divided by its scale (the sum of
its inner parts), rounded to 40 bits; the scale is kept beside it. Equal
classes mean proportional effects (up to that rounding, far below the
parser's other roundings; a vector that falls on a rounding boundary only
splits a class, which costs a merge, never accuracy). Column 0 (the start
state) and cyclic cases (a column's own prediction whose class needs the
class being decided) get no class: their states are never merged.

`merge_origins` then merges the current column's states of one dotted rule
whose (origin, left-hand side) classes are equal, before the beam. Open blocks
are not merged: two open blocks of one block with different origins have
different lengths, and a Catalan length distribution is not memoryless.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from stare.grammar.compiled import END, CompiledGrammar
from stare.parsing.leo import _dense_rows
from stare.parsing.store import EMPTY_F, EMPTY_I, Chart

_BITS = 40  # the direction's rounding: 2^-40 relative, about 1e-12
# Per grammar: class id -> its terms (descriptions and the coefficient vector over its
# scale), so that a completion passed on to a class is written as that class's terms
# (the canonical form: two effects that are proportional once expanded get one class).
# Bounded: a class missing from it is referred to by its id, which only costs merges.
_TERMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_TERMS_CAP = 4096
_LONG: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _long_lhs(g: CompiledGrammar) -> np.ndarray:
    """Per nonterminal: has it a rule of two or more symbols? Only those are ever looked
    up (a state past its first symbol, or a near-complete consumer, belongs to one), so
    only their classes are computed."""
    out = _LONG.get(g)
    if out is None:
        out = np.zeros(g.n_nonterminals, dtype=bool)
        lengths = np.diff(np.append(g.rule_first, g.n_dots)) - 1
        out[g.rule_lhs[lengths >= 2]] = True
        _LONG[g] = out
    return out


def class_of(c: Chart, n: int, k: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                        np.ndarray]:
    """For origin positions ``k`` and nonterminals ``x``: (has a class, class id, scale)."""
    if not c.n_cls or not len(k):
        z = np.zeros(len(k), dtype=bool)
        return z, np.zeros(len(k), dtype=np.int64), np.ones(len(k))
    keys = c.ck.data[: c.n_cls, 0]
    want = k * n + x
    at = np.searchsorted(keys, want)
    at = np.minimum(at, c.n_cls - 1)
    found = keys[at] == want
    ids = np.where(found, c.cid.data[at, 0], 0)
    scale = np.where(found, c.cf.data[at, 0], 1.0)
    return found, ids, scale


def merge_origins(g: CompiledGrammar, c: Chart, k: np.ndarray, d: np.ndarray, a: np.ndarray,
                  gam: np.ndarray):
    """The new column's states with the origins of equal classes merged (module docstring)."""
    if not c.n_cls or len(k) < 2:
        return k, d, a, gam
    ds = np.sort(d)
    if not (ds[1:] == ds[:-1]).any():  # one origin per dotted rule: nothing to merge
        return k, d, a, gam
    found, ids, scale = class_of(c, g.n_nonterminals, k, g.dot_lhs[d])
    cand = np.flatnonzero(found)
    if len(cand) < 2:
        return k, d, a, gam
    # Group the candidates by (dot, class); the representative is the member of largest
    # forward probability (the one the beam would keep as its group's best).
    order = cand[np.lexsort((-a[cand], ids[cand], d[cand]))]
    dd, ii = d[order], ids[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = (dd[1:] != dd[:-1]) | (ii[1:] != ii[:-1])
    if first.all():
        return k, d, a, gam
    group = np.cumsum(first) - 1
    rep = order[first]
    a_sum = np.bincount(group, a[order])
    g_sum = np.bincount(group, gam[order] * scale[order]) / scale[rep]
    drop = np.ones(len(k), dtype=bool)
    drop[cand] = False
    drop[rep] = True  # non-candidates and representatives stay
    a = a.copy()
    gam = gam.copy()
    a[rep] = a_sum
    gam[rep] = g_sum
    return k[drop], d[drop], a[drop], gam[drop]


def origin_classes(g: CompiledGrammar, c: Chart, pos: int, step: int, xs: np.ndarray,
                   wk: np.ndarray, wd: np.ndarray, wa: np.ndarray, wg: np.ndarray):
    """Classes of (``pos``, X) for the nonterminals ``xs`` that can complete with origin
    ``pos``, from the column's waiting states (origin, dot, alpha, gamma).

    Returns (keys ``pos * n + X``, ids, scales), sorted by key. ``c`` is the chart the
    column is added to (its class table covers the earlier positions)."""
    n = g.n_nonterminals
    none = (EMPTY_I, EMPTY_I, EMPTY_F)
    xs = xs[_long_lhs(g)[xs]]
    if not len(xs) or not len(wd):
        return none
    # Unit-rule states are not consumers: R_U stands for their completion.
    cons = np.flatnonzero(g.dot_near_complete[wd] | (g.dot_kind[wd + 1] != END))
    if not len(cons):
        return none
    wk, wd, wa, wg = wk[cons], wd[cons], wa[cons], wg[cons]
    coef = _dense_rows(g.unit_closure, g.dot_sym[wd])[:, xs]  # consumers x candidates
    if not coef.any():
        return none
    lhs = g.dot_lhs[wd]
    near = g.dot_near_complete[wd]
    steps = c.cols.data[: c.n_live, 0]
    own = wk == pos
    found, ids, scale = class_of(c, n, np.where(own, 0, wk), lhs)
    found &= ~own
    # Each consumer's term is described by (kind, dot or -1, reference), the reference
    # being the class id of (its origin, its lhs), or a hash of (origin step, lhs). Plain
    # Python from here: the vectors are a few numbers, where numpy's calls cost more.
    ostep = np.where(own, step, steps[np.minimum(wk, c.n_live - 1)])
    refs = [(int(i), float(sc)) if f else (hash((-2, s, y)), 1.0)
            for f, i, sc, s, y in zip(found.tolist(), ids.tolist(), scale.tolist(),
                                      ostep.tolist(), lhs.tolist(), strict=True)]
    own_l, near_l, lhs_l = own.tolist(), near.tolist(), lhs.tolist()
    dot_l, a_l, g_l = wd.tolist(), wa.tolist(), wg.tolist()
    jj, ee = np.nonzero(coef.T > 0)  # by candidate, then consumer
    bounds = np.searchsorted(jj, np.arange(len(xs) + 1)).tolist()
    ee_l = ee.tolist()
    cols = [ee_l[bounds[j]:bounds[j + 1]] for j in range(len(xs))]
    coef_l = coef.tolist()
    known = _TERMS.setdefault(g, {})
    done: dict[int, tuple[int, float]] = {}
    todo = [j for j in range(len(xs)) if cols[j]]
    while todo:
        left = []
        for j in todo:
            terms: dict[tuple, list[float]] = {}
            for e in cols[j]:
                if own_l[e]:  # a state predicted here: its lhs's class at this column
                    ref = done.get(lhs_l[e])
                    if ref is None:
                        break
                else:
                    ref = refs[e]
                f = coef_l[e][j] * g_l[e] * ref[1]
                if near_l[e]:
                    expand = known.get(ref[0])
                    if expand is not None:  # passed on to a class: its terms
                        for key, tg, ta in expand:
                            acc = terms.setdefault(key, [0.0, 0.0])
                            acc[0] += f * tg
                            acc[1] += f * ta
                        continue
                    key = (1, -1, ref[0])
                    acc = terms.setdefault(key, [0.0, 0.0])
                    acc[0] += f
                else:
                    key = (3, dot_l[e] + 1, ref[0])
                    acc = terms.setdefault(key, [0.0, 0.0])
                    acc[0] += f
                    acc[1] += coef_l[e][j] * a_l[e]
            else:
                _settle(done, known, int(xs[j]), terms)
                continue
            left.append(j)
        if len(left) == len(todo):
            break  # the rest wait on each other: no class
        todo = left
    if not done:
        return none
    xk = np.array(sorted(done), dtype=np.int64)
    return (pos * n + xk, np.array([done[int(x)][0] for x in xk], dtype=np.int64),
            np.array([done[int(x)][1] for x in xk]))


def _settle(done: dict, known: dict, x: int, terms: dict) -> None:
    """The class of X from its terms: an id and a scale (none if it has no inner mass)."""
    keys = sorted(terms)
    if len(keys) == 1 and keys[0][0] == 1:
        # One completion passed on (a Leo link): the class is its target's, so links
        # to one target compose and their sums add.
        if terms[keys[0]][0] > 0.0:
            done[x] = (keys[0][2], terms[keys[0]][0])
        return
    total = sum(terms[t][0] for t in keys)
    if not total > 0.0:
        return
    unit = [(terms[t][0] / total, terms[t][1] / total) for t in keys]
    rounded = []
    for pair in unit:
        for v in pair:
            m, e = math.frexp(v)
            rounded.append((round(math.ldexp(m, _BITS)), e))
    cid = hash((tuple(keys), tuple(rounded)))
    done[x] = (cid, total)
    if cid not in known:
        if len(known) >= _TERMS_CAP:
            del known[next(iter(known))]
        known[cid] = [(t, tg, ta) for t, (tg, ta) in zip(keys, unit, strict=True)]
