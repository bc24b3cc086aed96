"""Leo's (1991) right-recursion items for the probabilistic chart, with forward and inner
probabilities.

Right recursion (``S -> A S | A``) makes every step complete one state per
earlier origin: a complete S with origin j completes the near-complete
``S -> A . S`` of column j, which is a complete S with origin j - 1, and so on
down to the first column. Each link only passes the completion on, so the
chain can be jumped. Column q has a *Leo entry* for a nonterminal X when a
complete X with origin q has no effect in column q except through
near-complete states that all share one origin p and one left-hand side X':
every waiting state of column q that a complete X advances (directly or
through unit rules) is near-complete with that origin and left-hand side.
Then a complete X with origin q and inner probability m is exactly a complete
X' with origin p and inner probability ``m * f``, where f sums the gammas of
those near-complete states (times the unit closure from X to what they wait
for). If (p, X') has an entry itself the two compose, so the entry stores the
chain's end (t, X_t) and the product of the factors: one jump instead of q - t
completions, with the same sums (linear, in another order: equal to rounding).

The condition is decided once, when column q is finished: its waiting
states are final, and the entry of (p, X') is already known because p < q.
A column whose completions are all jumped holds nothing the future needs, so
`stare.parsing.collect` drops it, which is what keeps a right-recursive parse
in a bounded chart.
"""

from __future__ import annotations

import numpy as np

from stare.grammar.compiled import END, CompiledGrammar
from stare.parsing.store import EMPTY_F, EMPTY_I, Chart, ranges

_NO_KEY = np.iinfo(np.int64).max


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
    table covers the earlier positions). Returns (rows of ``[pos, X, t,
    X_t]``, factors), sorted by X.
    """
    if not len(near):
        return EMPTY_I.reshape(0, 4), EMPTY_F
    n = g.n_nonterminals
    waits = g.dot_sym[wd]
    reach = _dense_rows(g.unit_reach, waits) > 0
    # Consumers that are not near-complete rule an entry out; states of unit rules
    # (X -> . Y) are not consumers, the unit closure stands in for their completion.
    other = np.ones(len(wd), dtype=bool)
    other[near] = False
    other &= g.dot_kind[wd + 1] != END
    blocked = reach[other].any(axis=0)
    if seeded:
        blocked |= _dense_rows(g.unit_reach, np.array([g.start]))[0] > 0
    r_near = reach[near]
    cand = r_near.any(axis=0) & ~blocked
    if not cand.any():
        return EMPTY_I.reshape(0, 4), EMPTY_F
    key = wk[near] * n + g.dot_lhs[wd[near]]
    lo = np.where(r_near, key[:, None], _NO_KEY).min(axis=0)
    hi = np.where(r_near, key[:, None], -1).max(axis=0)
    xs = np.flatnonzero(cand & (lo == hi))
    if not len(xs):
        return EMPTY_I.reshape(0, 4), EMPTY_F
    lo = lo[xs]
    f = wg[near] @ _dense_rows(g.unit_closure, waits[near])[:, xs]
    t, tx = lo // n, lo % n
    if c.n_leo:
        li = c.li.data[: c.n_leo]
        keys = li[:, 0] * n + li[:, 1]
        j = np.minimum(np.searchsorted(keys, lo), c.n_leo - 1)
        found = keys[j] == lo
        if found.any():
            j = j[found]
            t[found], tx[found] = li[j, 2], li[j, 3]
            f[found] *= c.lf.data[j, 0]
    rows = np.stack([np.full(len(xs), pos), xs, t, tx], axis=1)
    return rows, f


def leo_jumps(c: Chart, comp: np.ndarray, delta: np.ndarray, active: np.ndarray,
              starts: np.ndarray, ends: np.ndarray):
    """Take the jumped completions out of ``delta`` (and ``comp``), rows ``active``.

    Returns (target positions, target nonterminals, masses) to add at the
    chains' ends, or None when nothing jumps.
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
    mass = m[hit] * c.lf.data[idx[hit], 0]
    # Its only effect is the jump, so the literal chain below is not run for it.
    delta[li[:, 0], li[:, 1]] = 0.0
    comp[li[:, 0], li[:, 1]] = 0.0
    return li[:, 2], li[:, 3], mass

