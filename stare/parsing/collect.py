"""Dropping what can no longer change the parse: dead waiting states, empty columns and
Leo entries nothing can reach."""

from __future__ import annotations

import numpy as np

from stare.grammar.compiled import CompiledGrammar
from stare.parsing.store import COL_LEO, COL_NC, COL_STORE, Buffer, Chart


def collect(g: CompiledGrammar, c: Chart) -> Chart:
    """Drop the waiting states that can never advance again, and the columns left empty.

    A waiting state ``X_q -> ... . Z ...`` stored in column r advances only
    if a Z (or something Z reaches by unit rules) still completes with
    origin r. What can still complete with origin p is known from the top
    down: the left-hand sides of the current column's states and open blocks
    with origin p, and of the live waiting states with origin p in later
    columns. So one pass from the newest column down marks the live waiting
    states; a column stays only while something can complete with its origin.
    A completion that a Leo entry of column p jumps (stare.parsing.leo) makes
    nothing in column p live; it can complete the entry's target instead.
    It runs when the live columns have grown by a quarter since the last
    time, so its cost per step stays constant.
    """
    n_live = c.n_live
    n = g.n_nonterminals
    cur = n_live - 1
    can = np.zeros((n_live, n), dtype=bool)
    can[c.t_k, g.dot_lhs[c.t_d]] = True
    can[c.b_k, g.block_nt[c.b_b]] = True
    starts = c.cols.data[:n_live, COL_STORE]
    ends = np.append(starts[1:], c.n_store)
    ints = c.ints.data[: c.n_store]
    entry_live = np.zeros(c.n_store, dtype=bool)
    entry_live[starts[cur]:] = True
    reaches = g.unit_reach
    li = c.li.data[: c.n_leo]
    jumped = np.zeros((n_live, n), dtype=bool)
    jumped[li[:, 0], li[:, 1]] = True
    entry = np.full((n_live, n), -1, dtype=np.int64)
    entry[li[:, 0], li[:, 1]] = np.arange(len(li))
    lw = c.lw.data[: c.n_leo]
    leo_start = c.cols.data[:n_live, COL_LEO]
    for p in range(cur, -1, -1):
        a, b = starts[p], ends[p]
        if p == cur:
            live = np.arange(a, b)
            can[ints[live, 1], g.dot_lhs[ints[live, 2]]] = True
            can[p, li[leo_start[p]:, 1]] = True  # whatever its entries jump may complete
        elif b > a:
            waits = g.dot_sym[ints[a:b, 2]]
            # The column's own predictions (origin p) can make more of it live: repeat
            # until what can complete with origin p stops growing.
            while can[p].any():
                before = can[p].copy()
                direct = (before & ~jumped[p]).astype(float)
                entry_live[a:b] = (reaches @ direct > 0)[waits]
                live = np.flatnonzero(entry_live[a:b]) + a
                can[ints[live, 1], g.dot_lhs[ints[live, 2]]] = True
                if (can[p] == before).all():
                    break
        hops = entry[p, can[p] & jumped[p]]
        for e in hops:
            can[li[e, 2]] |= lw[e] > 0
    alive = can.any(axis=1)
    alive[cur] = True
    gc_at = max(64, int(np.count_nonzero(alive) * 1.25) + 1)
    leo_keep = can[li[:, 0], li[:, 1]]
    ck = c.ck.data[: c.n_cls, 0]
    cls_keep = alive[ck // n]
    if entry_live.all() and alive.all() and leo_keep.all():
        return c.replace(gc_at=gc_at)
    new_pos = np.cumsum(alive) - 1
    keep = entry_live & alive[ints[:, 0]]
    kept = ints[keep]
    sk = c.sk.data[: c.n_store][keep] % (2 * n) + 2 * n * new_pos[kept[:, :1]]
    kept[:, :2] = new_pos[kept[:, :2]]
    flts = c.flts.data[: c.n_store][keep]
    cols = c.cols.data[:n_live].copy()
    nc_owner = np.repeat(np.arange(n_live), np.diff(np.append(cols[:, COL_NC], c.n_nc)))
    nci = c.nci.data[: c.n_nc]
    direct = can & ~jumped
    z_live = (direct.astype(float) @ reaches.T) > 0  # counts as floats: int8 would wrap
    z_live[cur] = True
    nc_keep = alive[nc_owner] & z_live[nc_owner, nci[:, 2]]
    nci = nci[nc_keep]
    nci[:, 0] = new_pos[nci[:, 0]]
    ncf = c.ncf.data[: c.n_nc][nc_keep]
    nc_owner = new_pos[nc_owner[nc_keep]]
    nk = (nc_owner * n + nci[:, 2]).reshape(-1, 1)
    kept_li = li[leo_keep]
    kept_li[:, 0] = new_pos[kept_li[:, 0]]
    kept_li[:, 2] = new_pos[kept_li[:, 2]]
    lw = lw[leo_keep]
    cols = cols[alive]
    counts = np.bincount(kept[:, 0], minlength=len(cols))
    cols[:, COL_STORE] = np.cumsum(counts) - counts
    nc_counts = np.bincount(nc_owner, minlength=len(cols))
    cols[:, COL_NC] = np.cumsum(nc_counts) - nc_counts
    reach = np.full(len(cols), -1, dtype=np.int64)
    np.maximum.at(reach, nc_owner, nci[:, 0])
    cols[:, 3] = reach
    leo_counts = np.bincount(kept_li[:, 0], minlength=len(cols))
    cols[:, COL_LEO] = np.cumsum(leo_counts) - leo_counts
    ck = (new_pos[ck[cls_keep] // n] * n + ck[cls_keep] % n).reshape(-1, 1)
    cid = c.cid.data[: c.n_cls][cls_keep]
    cf = c.cf.data[: c.n_cls][cls_keep]
    return c.replace(
        ck=Buffer(ck, len(ck)), cid=Buffer(cid, len(cid)), cf=Buffer(cf, len(cf)),
        n_cls=len(ck),
        cols=Buffer(cols, len(cols)), n_live=len(cols), ints=Buffer(kept, len(kept)),
        flts=Buffer(flts, len(flts)), sk=Buffer(sk, len(sk)), n_store=len(kept),
        nci=Buffer(nci, len(nci)), ncf=Buffer(ncf, len(ncf)), nk=Buffer(nk, len(nk)),
        n_nc=len(nci), li=Buffer(kept_li, len(kept_li)),
        lw=Buffer(lw, len(lw)), n_leo=len(kept_li), t_k=new_pos[c.t_k], b_k=new_pos[c.b_k],
        gc_at=gc_at)
