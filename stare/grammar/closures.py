"""Closures of the grammar's chain relations: the sum over chains for the Earley parser's
R_L and R_U, and the best chain (max-product) for the Viterbi parser's.

Both are reflexive-transitive closures of a nonterminal-by-nonterminal relation
(left corners ``X -> Y ...`` or unit rules ``X -> Y``). Small grammars keep the
dense computations they always had (one LAPACK solve up to ``DENSE_MAX``
nonterminals; Floyd-Warshall, now with numpy rows, up to ``FLOYD_MAX``), so
their numbers do not change by a rounding error. Beyond that those cost O(n^3)
time and O(n^2) memory whatever the relation looks like, while real relations
are sparse and mostly acyclic (chains, alternatives): both closures are then
built one strongly connected component at a time, callees first, a row being
its nonterminal plus its successors' rows; only a cyclic component needs a
dense step (a solve, or Dijkstra on -log weights for the best chains). A
closure holds the pairs ``X =>* Y``, up to n^2 (a chain of n unit rules has
n(n+1)/2), so one with more than ``MAX_ENTRIES`` entries, or a cyclic
component of more than ``MAX_CYCLE`` nonterminals, is refused up front with a
`GrammarError` naming the size and the limit. The limits are module constants
read at each call.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components, dijkstra

from stare.grammar.model import Grammar, GrammarError

__all__ = ["DENSE_MAX", "FLOYD_MAX", "MAX_CYCLE", "MAX_ENTRIES", "max_closure", "max_closure_into",
           "relation", "sum_closure"]

NEG_INF = float("-inf")
# Up to this many nonterminals the dense computations are fast (a 512 x 512 solve takes
# milliseconds) and exactly what earlier versions computed.
DENSE_MAX = 512
# 4 million entries are about 50 MB as a sparse matrix (a unit chain of 2,800 rules).
MAX_ENTRIES = 4_000_000
# A cyclic component is solved densely: 1,500 nonterminals are 18 MB and about 1 s.
MAX_CYCLE = 1_500
# Floyd-Warshall costs n^3 numpy element operations: up to this many nonterminals it
# takes milliseconds, and keeps the numbers and tie-breaks of earlier versions.
FLOYD_MAX = 128


def relation(pairs: dict[tuple[int, int], float], n: int) -> csr_array:
    """The n x n sparse matrix of ``{(x, y): value}`` (explicit zeros kept: log 1 = 0)."""
    if not pairs:
        return csr_array((n, n))
    keys = np.array(list(pairs), dtype=np.int64).reshape(-1, 2)
    vals = np.fromiter(pairs.values(), dtype=float, count=len(pairs))
    order = np.lexsort((keys[:, 1], keys[:, 0]))
    keys, vals = keys[order], vals[order]
    indptr = np.zeros(n + 1, dtype=np.int64)
    np.add.at(indptr, keys[:, 0] + 1, 1)
    return csr_array((vals, np.ascontiguousarray(keys[:, 1]), np.cumsum(indptr)), shape=(n, n))


def _too_large(grammar: Grammar, what: str, size: str, limit: int) -> GrammarError:
    return GrammarError(
        f"grammar {grammar.name!r} is too large for the parser: its {what} closure {size}, "
        f"more than the limit of {limit:,}; split the grammar or shorten its chains of "
        f"{what} rules", grammar.source)


def _too_many(grammar: Grammar, what: str, entries: int, limit: int) -> GrammarError:
    return _too_large(grammar, what, f"would hold at least {entries:,} entries (pairs of "
                      f"nonterminals linked by a chain of {what} rules)", limit)


def _probability_one(grammar: Grammar, what: str) -> GrammarError:
    return GrammarError(
        f"the {what} relation of grammar {grammar.name!r} has a cycle of probability 1, "
        "so the parser's closure matrix does not exist; lower one of the cycle's rules",
        grammar.source,
    )


# ------------------------------------------------------------- sum over chains


def sum_closure(p: csr_array, grammar: Grammar, what: str) -> np.ndarray | csr_array:
    """(I - P)^-1, the total probability of chains of any length (Stolcke's R).

    A dense array up to ``DENSE_MAX`` nonterminals, else a sparse one (the parser
    only multiplies by it, which both support). The limits are read when called.
    """
    if p.shape[0] <= DENSE_MAX:
        return _dense_sum_closure(p.toarray(), grammar, what)
    return _sparse_sum_closure(p, grammar, what, MAX_ENTRIES, MAX_CYCLE)


def _dense_sum_closure(p: np.ndarray, grammar: Grammar, what: str) -> np.ndarray:
    eye = np.eye(len(p))
    try:
        r = np.linalg.solve(eye - p, eye)
    except np.linalg.LinAlgError:
        r = None
    if r is None or not np.all(np.isfinite(r)) or (r < -1e-9).any():
        raise _probability_one(grammar, what)
    return np.maximum(r, 0.0)


def _callees_first(p: csr_array) -> tuple[list[np.ndarray], np.ndarray]:
    """The strongly connected components of ``p``, each after every component it reaches."""
    n = p.shape[0]
    count, labels = connected_components(p, directed=True, connection="strong")
    members = np.split(np.argsort(labels, kind="stable"),
                       np.cumsum(np.bincount(labels, minlength=count))[:-1])
    rows = np.repeat(np.arange(n), np.diff(p.indptr))
    wide = labels.astype(np.int64)  # component pairs are numbered count * src + dst
    src, dst = wide[rows], wide[p.indices]
    cross = src != dst
    edges = np.unique(src[cross] * count + dst[cross])
    src, dst = edges // count, edges % count
    waiting = np.bincount(src, minlength=count)  # callees not yet placed
    callers = np.split(src[np.argsort(dst, kind="stable")],
                       np.cumsum(np.bincount(dst, minlength=count))[:-1])
    ready = list(np.flatnonzero(waiting == 0))
    order = []
    while ready:  # Kahn's algorithm on the component graph: O(components + edges)
        c = ready.pop()
        order.append(c)
        for caller in callers[c]:
            waiting[caller] -= 1
            if waiting[caller] == 0:
                ready.append(caller)
    return [members[c] for c in order], labels


def _sparse_sum_closure(p: csr_array, grammar: Grammar, what: str, max_entries: int,
                        max_cycle: int) -> csr_array:
    """R row by row from R = I + P R, callees first: a row is its node plus its successors'
    rows, weighted; a cyclic component solves its rows together (one dense solve)."""
    n = p.shape[0]
    p = csr_array(p)
    p.sort_indices()
    indptr, indices, data = p.indptr, p.indices, p.data
    row_idx: list[np.ndarray | None] = [None] * n
    row_val: list[np.ndarray | None] = [None] * n
    entries = 0
    order, labels = _callees_first(p)
    for nodes in order:
        if len(nodes) > max_cycle:
            raise _too_large(grammar, what,
                             f"has a cycle of {len(nodes):,} mutually recursive nonterminals",
                             max_cycle)
        # What each member reaches through one rule into components already done.
        parts_idx, parts_val = [], []
        inner = np.zeros((len(nodes), len(nodes)))
        local = {int(x): i for i, x in enumerate(nodes)}
        successors = 0
        for i, x in enumerate(nodes):
            cols, vals = indices[indptr[x]:indptr[x + 1]], data[indptr[x]:indptr[x + 1]]
            same = labels[cols] == labels[x]
            successors += int(np.count_nonzero(~same))
            for y, v in zip(cols[same].tolist(), vals[same].tolist(), strict=True):
                inner[i, local[y]] += v
            idx = [np.array([x])] + [row_idx[y] for y in cols[~same]]
            val = [np.ones(1)] + [row_val[y] * v for y, v in zip(cols[~same], vals[~same],
                                                                 strict=True)]
            parts_idx.append(np.concatenate(idx))
            parts_val.append(np.concatenate(val))
        if len(nodes) == 1:
            if not inner[0, 0] < 1.0:
                raise _probability_one(grammar, what)
            idx, val = parts_idx[0], parts_val[0]
            if successors > 1:  # two successors may reach the same nonterminals
                idx, inv = np.unique(idx, return_inverse=True)
                val = np.bincount(inv, val, len(idx))
            val = val / (1.0 - inner[0, 0])
            keep = val > 0.0  # long chains underflow: their entries add nothing
            row_idx[nodes[0]], row_val[nodes[0]] = idx[keep], val[keep]
            entries += int(np.count_nonzero(keep))
        else:
            # (I - P_CC) R_C = B, B the member rows of I + P[C, done] R[done].
            union, inv = np.unique(np.concatenate(parts_idx), return_inverse=True)
            if entries + len(nodes) * len(union) > max_entries:
                raise _too_many(grammar, what, entries + len(nodes) * len(union), max_entries)
            owner = np.repeat(np.arange(len(nodes)), [len(x) for x in parts_idx])
            b = np.zeros((len(nodes), len(union)))
            np.add.at(b, (owner, inv), np.concatenate(parts_val))
            try:
                r = np.linalg.solve(np.eye(len(nodes)) - inner, b)
            except np.linalg.LinAlgError:
                r = None
            if r is None or not np.all(np.isfinite(r)) or (r < -1e-9).any():
                raise _probability_one(grammar, what)
            for i, x in enumerate(nodes):
                keep = r[i] > 0.0
                row_idx[x], row_val[x] = union[keep], r[i, keep]
            entries += int(np.count_nonzero(r > 0.0))
        if entries > max_entries:
            raise _too_many(grammar, what, entries, max_entries)
    out = _rows_to_csr(row_idx, [row_val], n)[0]
    out.sort_indices()
    return out


def _rows_to_csr(row_idx: list, row_data: list[list], n: int) -> list[csr_array]:
    """Sparse matrices sharing one pattern, given row by row (column indices, then one
    list of row values per matrix), with 32-bit indices: a closure of millions of entries
    then takes 12 bytes per entry, not 16."""
    lengths = np.array([len(x) for x in row_idx], dtype=np.int64)
    indptr = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32)
    cols = np.concatenate(row_idx).astype(np.int32)
    return [csr_array((np.concatenate(rows), cols, indptr), shape=(n, n)) for rows in row_data]


def _narrow(m: csr_array) -> csr_array:
    """The same matrix with 32-bit indices (its entries are limited to MAX_ENTRIES)."""
    return csr_array((m.data, m.indices.astype(np.int32), m.indptr.astype(np.int32)),
                     shape=m.shape)


# --------------------------------------------------------------- best chains


def _floyd_warshall(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Max-plus reflexive-transitive closure and first-hop table of dense log weights.

    Row k of pass k is final before the pass (dist[k, k] = 0), so updating all rows
    at once does the same additions and the same strict comparisons as the triple
    loop it replaces: the same numbers and, on ties, the same paths.
    """
    n = len(w)
    dist = w.copy()
    hop = np.where(dist > NEG_INF, np.arange(n)[None, :], -1)
    diag = np.arange(n)
    low = dist[diag, diag] < 0.0
    dist[diag[low], diag[low]] = 0.0
    hop[diag[low], diag[low]] = diag[low]
    for k in range(n):
        s = dist[:, k:k + 1] + dist[k][None, :]
        better = s > dist
        if better.any():
            np.copyto(dist, s, where=better)
            np.copyto(hop, hop[:, k:k + 1].copy(), where=better)
    return dist, hop


def _inner_best(w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Best chains inside one cyclic component (dense log weights): Dijkstra on -log
    weights, which are non-negative; towards each end on the reversed relation, where
    the predecessor of z is the node z steps to (the first hop)."""
    s = len(w)
    rows, cols = np.nonzero(w > NEG_INF)
    reverse = csr_array((0.0 - w[rows, cols], (cols, rows)), shape=(s, s))
    dist, pred = dijkstra(reverse, directed=True, return_predecessors=True)
    pred[np.arange(s), np.arange(s)] = np.arange(s)
    return 0.0 - dist.T, pred.T


def _dense_to_csr(values: np.ndarray, mask: np.ndarray) -> csr_array:
    rows, cols = np.nonzero(mask)
    indptr = np.concatenate([[0], np.cumsum(mask.sum(axis=1))])
    return csr_array((values[rows, cols], cols, indptr), shape=values.shape)


def _best_of(idx: np.ndarray, val: np.ndarray, hop: np.ndarray):
    """Per distinct index the largest value, ties to the smallest hop (sorted by index)."""
    order = np.lexsort((hop, -val, idx))
    idx, val, hop = idx[order], val[order], hop[order]
    first = np.concatenate([[True], idx[1:] != idx[:-1]])
    return idx[first], val[first], hop[first]


def _sparse_max_closure(logw: csr_array, grammar: Grammar, what: str, max_entries: int,
                        max_cycle: int) -> tuple[csr_array, csr_array]:
    """best[z, y] and hop[z, y] row by row, callees first: the best chain from z is one
    rule into a successor's best chain (or, in a cyclic component, a best chain inside
    it and then one rule out)."""
    n = logw.shape[0]
    logw = csr_array(logw)
    logw.sort_indices()
    indptr, indices, data = logw.indptr, logw.indices, logw.data
    row_idx: list = [None] * n
    row_val: list = [None] * n
    row_hop: list = [None] * n
    entries = 0
    order, labels = _callees_first(logw)
    for nodes in order:
        if len(nodes) > max_cycle:
            raise _too_large(grammar, what,
                             f"has a cycle of {len(nodes):,} mutually recursive nonterminals",
                             max_cycle)
        # Rules out of the component: (member, successor, log weight).
        exits = []
        inner = np.full((len(nodes), len(nodes)), NEG_INF)
        local = {int(x): i for i, x in enumerate(nodes)}
        for i, x in enumerate(nodes):
            lo, hi = indptr[x], indptr[x + 1]
            for y, v in zip(indices[lo:hi].tolist(), data[lo:hi].tolist(), strict=True):
                if y in local:
                    inner[i, local[y]] = max(inner[i, local[y]], v)
                else:
                    exits.append((i, y, v))
        if len(nodes) == 1:
            x = int(nodes[0])
            idx = [np.array([x])] + [row_idx[y] for _, y, _ in exits]
            val = [np.zeros(1)] + [row_val[y] + v for _, y, v in exits]
            hop = [np.array([x])] + [np.full(len(row_idx[y]), y) for _, y, _ in exits]
            idx, val, hop = (np.concatenate(a) for a in (idx, val, hop))
            if len(exits) > 1:  # two successors may reach the same nonterminals
                idx, val, hop = _best_of(idx, val, hop)
            row_idx[x], row_val[x], row_hop[x] = idx, val, hop
            entries += len(idx)
        else:
            dist, first = _inner_best(inner)
            union = np.unique(np.concatenate([row_idx[y] for _, y, _ in exits]
                                             or [np.zeros(0, dtype=np.int64)]))
            if entries + len(nodes) * (len(nodes) + len(union)) > max_entries:
                raise _too_many(grammar, what, entries + len(nodes) * (len(nodes) + len(union)),
                                max_entries)
            # Leaving through exit (m, y, v): dist[z, m] + v + best[y, .]; the first hop
            # is the first inner hop towards m, or y itself when z = m.
            out = np.full((len(nodes), len(union)), NEG_INF)
            out_hop = np.full((len(nodes), len(union)), -1)
            for m, y, v in exits:
                pos = np.searchsorted(union, row_idx[y])
                cand = dist[:, m:m + 1] + (v + row_val[y])[None, :]
                hop_z = np.where(np.arange(len(nodes)) == m, y, nodes[first[:, m]])
                sub, sub_hop = out[:, pos], out_hop[:, pos]
                better = (cand > sub) | ((cand == sub) & (hop_z[:, None] < sub_hop))
                out[:, pos] = np.where(better, cand, sub)
                out_hop[:, pos] = np.where(better, hop_z[:, None], sub_hop)
            for i, x in enumerate(nodes):
                reach = dist[i] > NEG_INF
                keep = out[i] > NEG_INF
                idx = np.concatenate([nodes[reach], union[keep]])
                order_ = np.argsort(idx, kind="stable")
                row_idx[x] = idx[order_]
                row_val[x] = np.concatenate([dist[i, reach], out[i, keep]])[order_]
                row_hop[x] = np.concatenate([nodes[first[i, reach]], out_hop[i, keep]])[order_]
                entries += len(idx)
        if entries > max_entries:
            raise _too_many(grammar, what, entries, max_entries)
    row_hop = [h.astype(np.int32) for h in row_hop]
    best, hops = _rows_to_csr(row_idx, [row_val, row_hop], n)
    return best, hops


def _best_chains(logw: csr_array, grammar: Grammar, what: str) -> tuple[csr_array, csr_array]:
    n = logw.shape[0]
    if n > FLOYD_MAX:
        return _sparse_max_closure(logw, grammar, what, MAX_ENTRIES, MAX_CYCLE)
    w = np.full((n, n), NEG_INF)
    w[np.repeat(np.arange(n), np.diff(logw.indptr)), logw.indices] = logw.data
    dist, hop = _floyd_warshall(w)
    mask = dist > NEG_INF
    return _dense_to_csr(dist, mask), _dense_to_csr(hop, mask)


def max_closure(logw: csr_array, grammar: Grammar, what: str) -> csr_array:
    """best[z, y] = log probability of the best chain z =>* y (0 for z = y), sparse.

    Weights are log probabilities (<= 0), so there are no positive cycles and
    the best chains are simple paths.
    """
    return _narrow(_best_chains(logw, grammar, what)[0])


def max_closure_into(logw: csr_array, grammar: Grammar, what: str
                     ) -> tuple[csr_array, csr_array]:
    """The best chains by their end: ``best[y, z]`` = log probability of the best chain
    z =>* y and ``hop[y, z]`` = the node after z on it (z itself for z = y).

    Indexed by the end because the Viterbi completer asks "who accepts a complete Y".
    """
    best, hop = _best_chains(logw, grammar, what)
    return _narrow(csr_array(best.T)), _narrow(csr_array(hop.T))
