"""Leo's (1991) right-recursion jumps for the max-product chart of `stare.parsing.viterbi.chart`.

In ``S -> A S | A`` a complete S with origin j has exactly one parent in column
j, ``S -> A . S`` with origin j - 1, and advancing it makes a complete S with
origin j - 1, and so on: every step would rebuild a chain as long as the
input. Where a complete Y with origin j has one parent in column j and
advancing it completes it, the link is deterministic, so the chain down to
its first non-deterministic link is computed once per (column, Y) and then
crossed in one jump: the top state's inner score is the child's plus the sum
of the links' inner scores, and the beam test of every link reduces to one
bound on the child's score. The top state's back-pointer names the chain's
first child (offset by `LEO_BASE`); `resolve` rebuilds the intermediate
back-pointers from the recorded links when a tree needs them.
"""

from __future__ import annotations

__all__ = ["LEO_BASE", "jump", "resolve"]

# Back-pointers at or above this name the first child of a jumped chain.
LEO_BASE = 1 << 62

_MISSING = object()


def jump(tab, j: int, y: int, waits, caches, memo, links, waiting_for):
    """The jump for a complete ``y`` with origin ``j``, or None where the link from
    column j is not deterministic.

    Returns ``(top key, G, A, M)``: a child of inner score ``g`` becomes the
    complete top state with inner score ``g + G`` and forward score ``g + A``,
    and every link passes the beam iff ``g + M`` does. ``memo[j]`` caches the
    answer per Y, ``links[j][Y]`` records the advanced key of each link (kept
    for `resolve` after the column is released).
    """
    n_items, lhs = tab.n_items, tab.lhs
    path = []
    start = (j, y)
    while True:
        found = memo[j].get(y, _MISSING)
        if found is not _MISSING:
            break
        cache = caches[j]
        parents = cache.get(y)
        if parents is None:
            parents = cache[y] = waiting_for(tab, y, waits[j])
        # Column 0 stays literal: its dummy start state makes the final state.
        if j == 0 or len(parents) != 1 or parents[0][3] < 0:
            memo[j][y] = found = None
            break
        ap, gp, nk, o = parents[0]
        path.append((j, y, ap, gp, nk))
        links[j][y] = nk
        j, y = o, lhs[nk % n_items]
    for j, y, ap, gp, nk in reversed(path):
        if found is None:
            found = (nk, gp, ap, ap)
        else:
            top, g, a, m = found
            found = (top, gp + g, gp + a, min(ap, gp + m))
        memo[j][y] = found
    return memo[start[0]][start[1]]


def resolve(bps_col: dict, key: int, links, tab) -> int:
    """The back-pointer of ``key`` in this column, writing the back-pointers of a
    jumped chain's intermediate states first if it heads one."""
    c = bps_col[key]
    if c < LEO_BASE:
        return c
    n_items, lhs = tab.n_items, tab.lhs
    cur = c - LEO_BASE
    while True:
        nk = links[cur // n_items][lhs[cur % n_items]]
        if nk == key:
            bps_col[key] = cur
            return cur
        bps_col[nk] = cur
        cur = nk
