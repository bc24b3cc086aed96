"""The chart's storage: the `Chart` snapshot and the growable buffers it shares with forks.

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

import numpy as np

from stare.grammar.compiled import CompiledGrammar

EMPTY_I = np.zeros(0, dtype=np.int64)
EMPTY_F = np.zeros(0)

# Columns of the columns table.
COL_STEP, COL_STORE, COL_NC, COL_REACH, COL_LEO = range(5)


class Buffer:
    """A growable 2-D array; ``used`` is the longest length any chart has written."""

    __slots__ = ("data", "used")

    def __init__(self, data: np.ndarray, used: int):
        self.data = data
        self.used = used


def append(buf: Buffer, n: int, rows: np.ndarray) -> Buffer:
    """Rows ``[0, n)`` of ``buf`` followed by ``rows``, copying only when shared or full."""
    m = len(rows)
    if m == 0:
        return buf
    if buf.used == n and n + m <= len(buf.data):
        buf.data[n:n + m] = rows
        buf.used = n + m
        return buf
    data = np.empty((max(2 * (n + m), 64), buf.data.shape[1]), dtype=buf.data.dtype)
    data[:n] = buf.data[:n]
    data[n:n + m] = rows
    return Buffer(data, n + m)


def append_columns(buf: Buffer, n: int, m: int, *cols) -> Buffer:
    """`append` of ``m`` rows whose columns are ``cols`` (arrays of length m, or
    scalars), written in place without building the rows first."""
    if m == 0:
        return buf
    if buf.used != n or n + m > len(buf.data):
        data = np.empty((max(2 * (n + m), 64), buf.data.shape[1]), dtype=buf.data.dtype)
        data[:n] = buf.data[:n]
        buf = Buffer(data, n)
    out = buf.data[n:n + m]
    for j, col in enumerate(cols):
        out[:, j] = col
    buf.used = n + m
    return buf


def new_buffer(rows: np.ndarray, width: int, dtype) -> Buffer:
    return append(Buffer(np.empty((0, width), dtype=dtype), 0), 0, rows.reshape(-1, width))


def ranges(starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
    """Concatenation of the index ranges [starts[i], ends[i])."""
    lengths = ends - starts
    total = int(lengths.sum())
    if total == 0:
        return EMPTY_I
    offsets = np.cumsum(lengths) - lengths
    return np.repeat(starts - offsets, lengths) + np.arange(total)


class Chart:
    """The parse after some number of steps.

    Columns table (per position): origin step, store offset, near-complete
    offset, largest origin position its near-complete states point to (-1:
    none), Leo table offset.
    Store (per waiting state): column position, origin position, dot, alpha, gamma.
    Near-complete table (per state one symbol short of complete): origin
    position, left-hand side, next nonterminal, gamma.
    Both are sorted by (column position, awaited nonterminal), with the sort
    keys in ``sk`` (``position * 2n + Y``, plus n for a near-complete state,
    which only the near-complete table advances) and ``nk`` (``position * n +
    Y``): a completion gathers exactly the states waiting for what completed
    (binary search), not every state of the column.
    Leo table (``li``/``lw``, stare.parsing.leo): per (position, nonterminal X)
    whose completions only pass on down a chain, the position at the chain's
    end and what a unit of X completes there (a vector over nonterminals);
    sorted by (position, X).
    Class table (``ck``/``cid``/``cf``, stare.parsing.classes): per (position, X) whose
    completion's effect has a class, the key ``position * n + X``, the class id and its
    scale; sorted by key. ``n_merged`` counts the states merging has saved so far.
    The current column's states waiting for a terminal are ``t_*``; its open
    blocks are ``b_*`` (block, origin position, log alpha at prediction, log
    leaf product, length).
    """

    __slots__ = (
        "cols", "n_live", "ints", "flts", "sk", "n_store", "nci", "ncf", "nk", "n_nc",
        "li", "lw", "n_leo", "ck", "cid", "cf", "n_cls",
        "t_k", "t_d", "t_a", "t_g", "b_b", "b_k", "b_la", "b_lp", "b_m",
        "next_mass", "end", "log_scale", "log_err", "steps", "gc_at", "n_merged",
    )

    def __init__(self, **kw):
        for name in self.__slots__:
            setattr(self, name, kw[name])

    @classmethod
    def of(cls, cols, n_live, ints, flts, sk, n_store, nci, ncf, nk, n_nc, li, lw, n_leo,
           ck, cid, cf, n_cls, t_k, t_d, t_a, t_g, b_b, b_k, b_la, b_lp, b_m, next_mass,
           end, log_scale, log_err, steps, gc_at, n_merged) -> Chart:
        """A chart from its fields in slot order, positionally: about a tenth of the keyword
        constructor's cost (33 keyword lookups and setattr calls), which counts on a
        small-chart step of a hundred microseconds (stare.parsing.small)."""
        out = object.__new__(cls)
        out.cols = cols
        out.n_live = n_live
        out.ints = ints
        out.flts = flts
        out.sk = sk
        out.n_store = n_store
        out.nci = nci
        out.ncf = ncf
        out.nk = nk
        out.n_nc = n_nc
        out.li = li
        out.lw = lw
        out.n_leo = n_leo
        out.ck = ck
        out.cid = cid
        out.cf = cf
        out.n_cls = n_cls
        out.t_k = t_k
        out.t_d = t_d
        out.t_a = t_a
        out.t_g = t_g
        out.b_b = b_b
        out.b_k = b_k
        out.b_la = b_la
        out.b_lp = b_lp
        out.b_m = b_m
        out.next_mass = next_mass
        out.end = end
        out.log_scale = log_scale
        out.log_err = log_err
        out.steps = steps
        out.gc_at = gc_at
        out.n_merged = n_merged
        return out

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
        return self.cols.data[: self.n_live, COL_STEP]

    @property
    def n_states(self) -> int:
        if self.n_live == 0:
            return 0
        return (len(self.t_d) + len(self.b_b) + self.n_store
                - int(self.cols.data[self.n_live - 1, COL_STORE]))


def empty_chart(g: CompiledGrammar, **kw) -> Chart:
    values = dict(
        cols=new_buffer(np.zeros((0, 5), dtype=np.int64), 5, np.int64), n_live=0,
        ints=new_buffer(EMPTY_I, 3, np.int64), flts=new_buffer(EMPTY_F, 2, float),
        sk=new_buffer(EMPTY_I, 1, np.int64), n_store=0, nci=new_buffer(EMPTY_I, 3, np.int64),
        ncf=new_buffer(EMPTY_F, 1, float), nk=new_buffer(EMPTY_I, 1, np.int64), n_nc=0,
        li=new_buffer(EMPTY_I, 3, np.int64), lw=new_buffer(EMPTY_F, g.n_nonterminals, float),
        n_leo=0, ck=new_buffer(EMPTY_I, 1, np.int64), cid=new_buffer(EMPTY_I, 1, np.int64),
        cf=new_buffer(EMPTY_F, 1, float), n_cls=0,
        t_k=EMPTY_I, t_d=EMPTY_I, t_a=EMPTY_F, t_g=EMPTY_F,
        b_b=EMPTY_I, b_k=EMPTY_I, b_la=EMPTY_F, b_lp=EMPTY_F, b_m=EMPTY_I,
        next_mass=np.zeros(g.n_terminals), end=0.0, log_scale=0.0, log_err=0.0, steps=-1,
        gc_at=64, n_merged=0)
    values.update(kw)
    return Chart(**values)
