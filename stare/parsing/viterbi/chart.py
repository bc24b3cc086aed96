"""The max-product Earley chart of `stare.parsing.viterbi.search` and the rebuilding of its
best tree.

The input-dependent half of the parse: `_chart` fills the columns from the
per-grammar tables (`stare.parsing.viterbi.tables`), `_build_tree` follows its back-pointers.
"""

from __future__ import annotations

import heapq

import numpy as np

from stare.grammar.model import SKIP
from stare.parsing.viterbi.leo import LEO_BASE, jump, resolve
from stare.parsing.viterbi.tables import _END, _NONTERM, _WILD, NEG_INF, _Tables
from stare.parsing.viterbi.tree import ParseTree

__all__: list[str] = []


def _waiting_for(tab: _Tables, y: int, wait: dict) -> list:
    """The states of one column that a complete ``Y`` advances, best forward score first.

    ``wait[Z]`` holds the column's states waiting for Z as ``(alpha, gamma,
    advanced key, origin of the advanced key if it is complete else -1)``,
    sorted best first. A complete Y advances those of every Z with
    ``R_U(Z, Y) > 0``, its scores raised by ``log R_U(Z, Y)``. A column's
    waiting states are final once the column is done, so the merged list is
    computed once and reused by every later column that completes a Y there.
    """
    ups = tab.unit_up[y]
    if len(ups) == 1:  # only Z = Y itself (R_U(Y, Y) = 1): share the sorted list
        return wait.get(y, [])
    out = []
    for z, lr in ups:
        for a, g, nk, o in wait.get(z, ()):
            out.append((a + lr, g + lr, nk, o))
    out.sort(reverse=True)
    return out


def _chart(tab: _Tables, log_l: list, log_skip: list, log_prune: float, max_states):
    """Run the max-product Earley chart; return (back-pointers per column, best log score).

    ``bps[k][key] = c`` for a state of column k made by completion: ``c`` is the
    key of the complete child (its origin ``c // n_items`` is the column where
    the parent waited, the parent being ``key - 1`` there). Scanned and
    predicted states need no back-pointer.
    """
    n = len(log_l)
    kind, sym, lhs, completes = tab.kind, tab.sym, tab.lhs, tab.completes
    n_items = tab.n_items
    predict, rules_of = tab.predict, tab.rules_of
    final_key = tab.start_item + 1  # "<start> -> S ." with origin 0

    bps: list[dict[int, int]] = []
    # Per column, while it can still be an origin: waiting states by the
    # nonterminal after the dot as (alpha, gamma, key), the origins of those
    # states, and the lazily built parent lists of _waiting_for.
    waits: list[dict[int, list] | None] = []
    wait_origins: list[set[int] | None] = []
    caches: list[dict[int, list] | None] = []
    # Right-recursion jumps per column (stare.parsing.viterbi.leo): the answers while
    # the column lives, the links for rebuilding trees for good.
    memo: list[dict | None] = []
    links: list[dict[int, int]] = []
    refs: list[int] = []  # per column: how many live states / needed columns refer to it
    cur_prev: set[int] = set()

    def release(j: int) -> None:
        todo = [j]
        while todo:
            j = todo.pop()
            for o in wait_origins[j]:
                if o != j:
                    refs[o] -= 1
                    if not refs[o]:
                        todo.append(o)
            waits[j] = wait_origins[j] = caches[j] = memo[j] = None

    # The states of the column being built: key -> [gamma, alpha, back-pointer or -1].
    cells: dict[int, list] = {tab.start_item: [0.0, 0.0, -1]}
    live = [tab.start_item]
    scan: list[tuple[int, float, float, int]] = []
    used: list[int] = []
    threshold = NEG_INF
    k = 0
    while True:
        # ---- carry forward: cap, classify, predict, record the column.
        if max_states is not None and len(live) > max_states:
            live = heapq.nlargest(max_states, live, key=lambda key: cells[key][1])
        # Waiting states are kept as (alpha, gamma, advanced key, origin if the
        # advanced state is complete else -1): the shape completion consumes.
        wait: dict[int, list] = {}
        for key in live:
            item = key % n_items
            g, a, _ = cells[key]
            if kind[item] == _NONTERM:
                z = sym[item]
                e = (a, g, key + 1, key // n_items if completes[item] else -1)
                if z in wait:
                    wait[z].append(e)
                else:
                    wait[z] = [e]
            else:
                scan.append((key, a, g, sym[item]))
        if k < n:
            best_y: dict[int, float] = {}
            for z, entries in wait.items():
                az = max(entries)[0]
                for y, lr in predict[z]:
                    a = az + lr
                    if a > best_y.get(y, NEG_INF):
                        best_y[y] = a
            base = k * n_items
            for y, ay in best_y.items():
                for item, lp in rules_of[y]:
                    a = ay + lp
                    if a < threshold or a == NEG_INF:
                        continue
                    key = base + item
                    if kind[item] == _NONTERM:
                        wait.setdefault(sym[item], []).append(
                            (a, lp, key + 1, k if completes[item] else -1))
                    else:
                        scan.append((key, a, lp, sym[item]))
            if max_states is not None and (
                    len(scan) + sum(map(len, wait.values())) > max_states):
                ranked = [(t[1], t[0]) for t in scan]
                ranked += [(e[0], e[2] - 1) for es in wait.values() for e in es]
                keep = {key for _, key in heapq.nlargest(max_states, ranked)}
                scan = [t for t in scan if t[0] in keep]
                wait = {z: kept for z, es in wait.items()
                        if (kept := [e for e in es if e[2] - 1 in keep])}
        if k == n:
            bps.append({key: v[2] for key, v in cells.items() if v[2] >= 0})
            break
        for es in wait.values():
            es.sort(reverse=True)
        waits.append(wait)
        wait_origins.append({e[2] // n_items for es in wait.values() for e in es})
        caches.append({})
        memo.append({})
        links.append({})
        # Keep only the back-pointers a tree can still reach: those of live
        # states and of the complete children that were used.
        bp: dict[int, int] = {}
        for es in wait.values():
            for e in es:
                c = cells.get(e[2] - 1)
                if c is not None and c[2] >= 0:
                    bp[e[2] - 1] = c[2]
        for t in scan:
            c = cells.get(t[0])
            if c is not None and c[2] >= 0:
                bp[t[0]] = c[2]
        for key in used:
            c = cells[key]
            if c[2] >= 0:
                bp[key] = c[2]
        bps.append(bp)
        # Reference counts drop the columns no live state can complete back to.
        # Column j is needed while a live state has origin j or a needed later
        # column has a waiting state with origin j (references only point back,
        # so counting is exact).
        for o in wait_origins[k]:
            if o != k:
                refs[o] += 1
        refs.append(0)
        cur = {t[0] // n_items for t in scan}
        cur.update(wait_origins[k])
        for o in cur - cur_prev:
            refs[o] += 1
        for o in cur_prev - cur:
            refs[o] -= 1
            if not refs[o]:
                release(o)
        if not refs[k]:  # nothing can complete back to this column
            release(k)
        cur_prev = cur

        # ---- scan step k into column k + 1.
        k += 1
        row = log_l[k - 1]
        wild = log_skip[k - 1]
        best = NEG_INF
        scanned = []
        for key, a, g, ts in scan:
            f = wild if ts < 0 else row[ts]
            if f > NEG_INF:
                a += f
                scanned.append((key + 1, g + f, a))
                if a > best:
                    best = a
        scan = []
        if best == NEG_INF:
            return bps, links, NEG_INF
        threshold = best + log_prune
        cells = {key: [g, a, -1] for key, g, a in scanned if a >= threshold}

        # ---- completion, in decreasing order of origin.
        buckets: dict[int, list[int]] = {}
        for key in cells:
            if kind[key % n_items] == _END:
                buckets.setdefault(key // n_items, []).append(key)
        heap = [-j for j in buckets]
        heapq.heapify(heap)
        used = []
        while heap:
            j = -heapq.heappop(heap)
            cache_j = caches[j]
            # Only the best complete Y over (j, k) matters for each lhs Y: every
            # complete Y there advances the same parents by its own inner score.
            best_c: dict[int, tuple[float, int]] = {}
            for c in buckets.pop(j):
                gc_, ac, _ = cells[c]
                if ac < threshold:
                    continue
                y = lhs[c % n_items]
                other = best_c.get(y)
                if other is None or gc_ > other[0]:
                    best_c[y] = (gc_, c)
            for y, (gc_, c) in best_c.items():
                used.append(c)
                leap = jump(tab, j, y, waits, caches, memo, links, _waiting_for)
                if leap is not None:
                    top, lg, la, lm = leap
                    if gc_ + lm < threshold:
                        continue
                    g, a = gc_ + lg, gc_ + la
                    cell = cells.get(top)
                    if cell is None:
                        cells[top] = [g, a, LEO_BASE + c]
                        o = top // n_items
                        bucket = buckets.get(o)
                        if bucket is None:
                            buckets[o] = [top]
                            heapq.heappush(heap, -o)
                        else:
                            bucket.append(top)
                    else:
                        if g > cell[0]:
                            cell[0] = g
                            cell[2] = LEO_BASE + c
                        if a > cell[1]:
                            cell[1] = a
                    continue
                parents = cache_j.get(y)
                if parents is None:
                    parents = cache_j[y] = _waiting_for(tab, y, waits[j])
                for ap, gp, nk, o in parents:
                    a = ap + gc_
                    if a < threshold:
                        break  # parents are sorted by forward score
                    cell = cells.get(nk)
                    if cell is None:
                        cells[nk] = [gp + gc_, a, c]
                        if o >= 0:  # the new state is complete: complete with it later
                            bucket = buckets.get(o)
                            if bucket is None:
                                buckets[o] = [nk]
                                heapq.heappush(heap, -o)
                            else:
                                bucket.append(nk)
                    else:
                        g = gp + gc_
                        if g > cell[0]:
                            cell[0] = g
                            cell[2] = c
                        if a > cell[1]:
                            cell[1] = a
        live = [key for key, v in cells.items()
                if v[1] >= threshold and kind[key % n_items] != _END]
    final = cells.get(final_key)
    return bps, links, final[0] if final is not None else NEG_INF


def _build_tree(tab: _Tables, bps, links, n: int, obs: np.ndarray, alphabet,
                renames: dict[str, str]) -> ParseTree:
    """Rebuild the best tree from the back-pointers, iteratively."""
    kind, sym, lhs, names = tab.kind, tab.sym, tab.lhs, tab.names
    n_items = tab.n_items
    hop = tab.unit_hop
    # nodes[i] = [symbol, start, end, child ids]; children always get larger ids.
    nodes: list[list] = []

    def chain(z: int, y: int, start: int, end: int) -> tuple[int, int]:
        """Nodes for the best unit chain z =>* y; returns (head id, id of the y node)."""
        head = len(nodes)
        nodes.append([names[z], start, end, []])
        while z != y:
            z = hop(z, y)
            nodes[-1][3].append(len(nodes))
            nodes.append([names[z], start, end, []])
        return head, len(nodes) - 1

    c = resolve(bps[n], tab.start_item + 1, links, tab)
    root, node = chain(sym[tab.start_item], lhs[c % n_items], 0, n)
    stack = [(node, c, n)]  # (node id, key of its complete state, its column)
    while stack:
        node, key, col = stack.pop()
        kids: list[int] = []
        while True:
            item = key % n_items
            if item == 0 or kind[item - 1] == _END:  # dot at the start: done
                break
            before = item - 1
            kd = kind[before]
            if kd == _NONTERM:
                c = resolve(bps[col], key, links, tab)
                j = c // n_items
                head, y_node = chain(sym[before], lhs[c % n_items], j, col)
                kids.append(head)
                stack.append((y_node, c, col))
                key, col = key - 1, j
            else:
                t = col - 1
                leaf = len(nodes)
                if kd == _WILD:
                    nodes.append([SKIP, t, col, [leaf + 1]])
                    nodes.append([alphabet[int(np.argmax(obs[t]))], t, col, []])
                else:
                    nodes.append([alphabet[sym[before]], t, col, []])
                kids.append(leaf)
                key, col = key - 1, t
        kids.reverse()
        nodes[node][3] = kids
    built: list[ParseTree | None] = [None] * len(nodes)
    for i in range(len(nodes) - 1, -1, -1):
        s, a, b, kids = nodes[i]
        built[i] = ParseTree(renames.get(s, s), a, b, tuple(built[x] for x in kids))
    return built[root]
