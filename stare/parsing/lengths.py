"""Block length probabilities as the chart reads them, per open block.

Geometric blocks (every block of the shipped grammars) have them in closed form,
``log P(M = m) = (m - 1) log p + log(1 - p)`` and ``log P(M > m) = m log p``, so
they are computed for the blocks that are open; only Catalan blocks (``X -> X X``)
read `stare.grammar.blocks.LengthTables`, which grow with the longest open
segment. A live track whose blocks are all geometric therefore holds no table
that grows with the length of its segments. The values are the tables' own
expressions, so the numbers are the same bit for bit.
"""

from __future__ import annotations

import weakref

import numpy as np

from stare.grammar.compiled import CompiledGrammar

_LOG_P: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _log_p(g: CompiledGrammar) -> tuple[np.ndarray, np.ndarray]:
    """log p and log(1 - p) per block (geometric ones; Catalan ones unused)."""
    out = _LOG_P.get(g)
    if out is None:
        p = np.where(g.block_geometric, g.block_p, 0.5)
        out = (np.log(p), np.log1p(-p))
        _LOG_P[g] = out
    return out


def _read(g: CompiledGrammar, b: np.ndarray, m: np.ndarray, surv: bool) -> np.ndarray:
    geo = g.block_geometric[b]
    log_p, log_q = _log_p(g)
    with np.errstate(invalid="ignore"):
        if surv:
            out = np.where(m >= 1, m * log_p[b], 0.0)
        else:
            out = np.where(m >= 1, (m - 1) * log_p[b] + log_q[b], -np.inf)
    if not geo.all():
        cat = np.flatnonzero(~geo)
        g.lengths.ensure(int(m[cat].max()))
        table = g.lengths.log_surv if surv else g.lengths.log_pmf
        out[cat] = table[b[cat], m[cat]]
    return out


def log_surv(g: CompiledGrammar, b: np.ndarray, m: np.ndarray) -> np.ndarray:
    """log P(M > m) of blocks ``b`` at lengths ``m``."""
    return _read(g, b, m, True)


def log_pmf(g: CompiledGrammar, b: np.ndarray, m: np.ndarray) -> np.ndarray:
    """log P(M = m) of blocks ``b`` at lengths ``m``."""
    return _read(g, b, m, False)
