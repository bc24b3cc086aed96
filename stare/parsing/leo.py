"""Leo's (1991) right-recursion items for the probabilistic chart, with forward and inner
probabilities.

Right recursion (``S -> A S | A``) makes every step complete one state per
earlier origin: a complete S with origin j completes the near-complete
``S -> A . S`` of column j, which is a complete S with origin j - 1, and so on
down to the first column. Each link only passes the completion on, so the
chain can be jumped. Column q has a *Leo entry* for a nonterminal X when a
complete X with origin q has no effect in column q except through
near-complete states that all share one origin p: every waiting state of
column q that a complete X advances (directly or through unit rules) is
near-complete with origin p. Then a complete X with origin q and inner
probability m is exactly the complete states ``m * w[X']`` with origin p,
where ``w[X']`` sums the gammas of those near-complete states with left-hand
side X' (times the unit closure from X to what they wait for). If every X'
with ``w[X'] > 0`` has an entry at p with one common target, the two
compose (``w`` times the entries' vectors), so an entry stores the chain's end
t and a vector over nonterminals: one jump instead of q - t rounds of
completion, with the same sums (linear, in another order: equal to rounding).
Leo's deterministic reduction paths are the case of one X' per link; the
vector also covers chains that alternate through several nonterminals
(``S -> B T``, ``T -> B S | S``).

The condition is decided once, when column q is finished: its waiting
states are final, and the entries of column p are already known because
p < q. A column whose completions are all jumped holds nothing the future
needs, so `stare.parsing.collect` drops it, which is what keeps a
right-recursive parse in a bounded chart.
"""

from __future__ import annotations

import weakref

import numpy as np

from stare.grammar.compiled import END, CompiledGrammar
from stare.parsing.store import EMPTY_F, EMPTY_I, Chart, ranges

_NO_KEY = np.iinfo(np.int64).max
_HEADS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _chain_heads(g: CompiledGrammar) -> np.ndarray:
    """The nonterminals that can head a chain link: left-hand sides of rules whose last
    symbol is a nonterminal (a chain's completions arrive as those). Only they get
    entries, so a grammar with thousands of nonterminals makes a few entries a column."""
    heads = _HEADS.get(g)
    if heads is None:
        heads = np.unique(g.dot_lhs[g.dot_near_complete])
        _HEADS[g] = heads
    return heads


def _dense_rows(m, rows: np.ndarray) -> np.ndarray:
    """Rows ``rows`` of a dense or sparse matrix, dense."""
    if isinstance(m, np.ndarray):
        return m[rows]
    return m[rows].toarray()


def leo_entries(g: CompiledGrammar, c: Chart, pos: int, wk: np.ndarray, wd: np.ndarray,
                wg: np.ndarray, near: np.ndarray, seeded: bool):
    """The Leo entries of the new column ``pos`` from its waiting states.

    ``wk``, ``wd``, ``wg``: origin position, dot and gamma of the column's
    waiting states; ``near``: which of them are near-complete (indices);
    ``seeded``: the column holds the dummy start state (waiting for S, and
    not near-complete). ``c`` is the chart the column is added to (its Leo
    table covers the earlier positions). Returns (rows of ``[pos, X, t]``,
    vectors over nonterminals), sorted by X.
    """
    n = g.n_nonterminals
    if not len(near):
        return EMPTY_I.reshape(0, 3), EMPTY_F.reshape(0, n)
    waits = g.dot_sym[wd]
    # Consumers that are not near-complete rule an entry out; states of unit rules
    # (X -> . Y) are not consumers, the unit closure stands in for their completion.
    # One product over what they wait for, not a row per state (a column of a large
    # grammar can hold thousands).
    other = np.ones(len(wd), dtype=bool)
    other[near] = False
    other &= g.dot_kind[wd + 1] != END
    awaited = np.bincount(waits[other], minlength=n).astype(float)
    if seeded:
        awaited[g.start] += 1.0
    heads = _chain_heads(g)
    blocked = np.asarray(awaited @ g.unit_reach).reshape(-1)[heads] > 0
    r_near = _dense_rows(g.unit_reach, waits[near])[:, heads] > 0
    cand = r_near.any(axis=0) & ~blocked
    if not cand.any():
        return EMPTY_I.reshape(0, 3), EMPTY_F.reshape(0, n)
    origin = wk[near]
    lo = np.where(r_near, origin[:, None], _NO_KEY).min(axis=0)
    hi = np.where(r_near, origin[:, None], -1).max(axis=0)
    ok = np.flatnonzero(cand & (lo == hi))
    if not len(ok):
        return EMPTY_I.reshape(0, 3), EMPTY_F.reshape(0, n)
    xs = heads[ok]
    t = lo[ok]
    # w[X, X'] = sum over the near-complete states e with lhs X' of gamma_e R_U[waits_e, X].
    m = wg[near][:, None] * _dense_rows(g.unit_closure, waits[near])[:, xs]
    onehot = np.zeros((len(near), n))
    onehot[np.arange(len(near)), g.dot_lhs[wd[near]]] = 1.0
    w = m.T @ onehot
    if c.n_leo:
        _compose(c, t, w)
    return np.stack([np.full(len(xs), pos), xs, t], axis=1), w


def _compose(c: Chart, t: np.ndarray, w: np.ndarray) -> None:
    """Extend each entry (``t[i]``, ``w[i]``) by the entries of column ``t[i]`` where they
    all jump to one place, in place."""
    li = c.li.data[: c.n_leo]
    for i in range(len(t)):
        rows = np.flatnonzero(li[:, 0] == t[i])
        if not len(rows):
            continue
        on = np.flatnonzero(w[i])
        at = np.searchsorted(li[rows, 1], on)
        if not len(on) or (at >= len(rows)).any():
            continue
        rows = rows[at]
        if (li[rows, 1] != on).any() or (li[rows, 2] != li[rows[0], 2]).any():
            continue
        w[i] = w[i, on] @ c.lw.data[rows]
        t[i] = li[rows[0], 2]


def leo_jumps(c: Chart, comp: np.ndarray, delta: np.ndarray, active: np.ndarray,
              starts: np.ndarray, ends: np.ndarray):
    """Take the jumped completions out of ``delta`` (and ``comp``), rows ``active``.

    Returns (target positions, the mass each adds there over nonterminals), or
    None when nothing jumps.
    """
    idx = ranges(starts[active], ends[active])
    if not len(idx):
        return None
    li = c.li.data[idx]
    m = delta[li[:, 0], li[:, 1]]
    hit = np.flatnonzero(m)
    if not len(hit):
        return None
    li = li[hit]
    mass = m[hit, None] * c.lw.data[idx[hit]]
    # Its only effect is the jump, so the literal chain below is not run for it.
    delta[li[:, 0], li[:, 1]] = 0.0
    comp[li[:, 0], li[:, 1]] = 0.0
    return li[:, 2], mass
