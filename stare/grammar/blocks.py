"""Closed forms for the ``X -> X X [p] | leaf [q] ...`` idiom ("blocks").

Action grammars spell "one or more observations of x, any of them noise" as
``X -> X X [p] | x [q1] | SKIP [q2]``. Parsed literally, every split point
of a run becomes its own Earley state, so a run of m steps costs O(m) states
per column and O(m^2) work per step. But every binary tree with M leaves has
the same probability p^(M-1) times its leaves, so a block is a segment whose
length M follows

    P(M = m) = Cat(m-1) p^(m-1) (1-p)^m

and whose leaves are independent draws from q / (1-p). The parser therefore
keeps one state per open block (its origin) instead of one per split point,
with exactly the same prefix, sentence and next-symbol probabilities.

The same holds for the right-linear idiom ``X -> x X [a_x] | ... | x [c_x] ...``
("geometric blocks") when the continuing and the final leaves are drawn from
the same mix (a_x / sum(a) = c_x / sum(c) for every leaf x): there a run of m
leaves has the one derivation p^(m-1) (1-p) times its leaves, with
p = sum(a), so

    P(M = m) = p^(m-1) (1-p)

and the leaves are again independent draws from c / (1-p). Parsed literally, a
run of m steps nests m incomplete states, completed in a chain of m rounds
every step; as a block it is one open state.

This module holds the length-distribution tables: log P(M = m) and the
survival function log P(M > m), computed without cancellation.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import gammaln

# Tail terms beyond this many steps are dropped when a subcritical survival
# function is summed backwards; the relative error is below e^-45 unless the
# grammar is within about 1e-5 of critical, where the forward sum is exact enough.
_MAX_TAIL = 2_000_000


def log_length_pmf(p: float, m: np.ndarray) -> np.ndarray:
    """log P(M = m) for the block length M (m >= 1; -inf for m <= 0)."""
    m = np.asarray(m, dtype=float)
    out = np.full(m.shape, -np.inf)
    ok = m >= 1
    mm = m[ok]
    out[ok] = (gammaln(2 * mm - 1) - gammaln(mm) - gammaln(mm + 1)
               + (mm - 1) * math.log(p) + mm * math.log1p(-p))
    return out


def total_mass(p: float) -> float:
    """P(M < infinity): 1 up to p = 1/2, (1-p)/p above (mass lost to infinite trees)."""
    return 1.0 if p <= 0.5 else (1.0 - p) / p


def length_tables(p: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(log P(M = m), log P(M > m)) for m = 0 .. size-1."""
    m = np.arange(size)
    log_pmf = log_length_pmf(p, m)
    rho = 4.0 * p * (1.0 - p)
    extra = math.inf if rho >= 1.0 else math.ceil(45.0 / -math.log(rho)) + 16
    if extra > _MAX_TAIL:
        # Near criticality the survival function decays like m^-1/2, so 1 - CDF
        # loses no significant digits over any table size we build.
        surv = total_mass(p) - np.cumsum(np.exp(log_pmf))
        with np.errstate(divide="ignore"):
            return log_pmf, np.log(np.maximum(surv, 0.0))
    far = log_length_pmf(p, np.arange(1, size + int(extra)))
    # log P(M > m) = logsumexp of log_pmf over M > m, summed from the far end.
    tail = np.logaddexp.accumulate(far[::-1])[::-1]
    log_surv = np.full(size, -np.inf)
    log_surv[: size] = tail[: size]
    return log_pmf, log_surv


def geometric_length_tables(p: float, size: int) -> tuple[np.ndarray, np.ndarray]:
    """(log P(M = m), log P(M > m)) for m = 0 .. size-1 of a geometric block
    (continue with probability p < 1): p^(m-1) (1-p) and p^m."""
    m = np.arange(size, dtype=float)
    log_p = math.log(p) if p > 0.0 else -math.inf
    with np.errstate(invalid="ignore"):
        log_pmf = np.where(m >= 1, (m - 1) * log_p + math.log1p(-p), -np.inf)
        log_surv = np.where(m >= 1, m * log_p, 0.0)
    return log_pmf, log_surv


class LengthTables:
    """Growable per-block tables, extended by doubling as runs get longer.

    ``geometric[i]`` says block i is right-linear (geometric length) rather than
    ``X -> X X`` (Catalan length); default: none is.
    """

    def __init__(self, probs: np.ndarray, size: int = 256, geometric: np.ndarray | None = None):
        self.probs = np.asarray(probs, dtype=float)
        self.geometric = (np.zeros(len(self.probs), dtype=bool) if geometric is None
                          else np.asarray(geometric, dtype=bool))
        if self.geometric.shape != self.probs.shape:
            raise ValueError("one geometric flag per block is needed")
        self.size = 0
        self.log_pmf = np.zeros((len(self.probs), 0))
        self.log_surv = np.zeros((len(self.probs), 0))
        self.ensure(size)

    def ensure(self, m_max: int) -> None:
        if m_max < self.size:
            return
        size = max(2 * self.size, m_max + 1, 256)
        cache: dict[tuple[float, bool], tuple[np.ndarray, np.ndarray]] = {}
        pmf, surv = [], []
        for p, geometric in zip(self.probs, self.geometric, strict=True):
            key = (float(p), bool(geometric))
            if key not in cache:
                tables = geometric_length_tables if geometric else length_tables
                cache[key] = tables(float(p), size)
            pmf.append(cache[key][0])
            surv.append(cache[key][1])
        self.log_pmf = np.array(pmf).reshape(len(self.probs), size)
        self.log_surv = np.array(surv).reshape(len(self.probs), size)
        self.size = size
