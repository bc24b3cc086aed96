"""Dropping what can no longer change the parse: dead waiting states, empty columns and
Leo entries nothing can reach."""

from __future__ import annotations

import weakref

import numpy as np
from scipy.sparse import csr_array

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
    ints = c.ints.data[: c.n_store]
    li = c.li.data[: c.n_leo]
    lw = c.lw.data[: c.n_leo]
    jumped = np.zeros((n_live, n), dtype=bool)
    jumped[li[:, 0], li[:, 1]] = True
    # The same marks two ways: Python integers as bit sets over the nonterminals cost far
    # less than a dozen numpy calls per column while columns are small (ROOM's hold two
    # states); wide columns (the thesis grammars') are cheaper as arrays.
    if c.n_store <= _BITS_PER_COLUMN * n_live:
        can, entry_live = _marks_bits(g, c)
    else:
        can, entry_live = _marks_arrays(g, c, jumped)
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
    z_live = (direct.astype(float) @ g.unit_reach.T) > 0  # counts as floats: int8 would wrap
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


def _marks_arrays(g: CompiledGrammar, c: Chart, jumped: np.ndarray):
    """``can[p, X]``: a complete X with origin p can still occur; ``entry_live``: which
    stored states can still advance (boolean arrays, one numpy pass per column)."""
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
    return can, entry_live


# Columns holding at most this many stored states on average are marked with bit sets.
_BITS_PER_COLUMN = 16
_REACH_BITS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _reach_bits(g: CompiledGrammar) -> list[int]:
    """Per nonterminal Z the bit set of the X with ``unit_reach[Z, X] > 0`` (cached)."""
    bits = _REACH_BITS.get(g)
    if bits is None:
        reach = csr_array(g.unit_reach)
        bits = [sum(1 << int(x) for x in reach.indices[reach.indptr[z]:reach.indptr[z + 1]])
                for z in range(g.n_nonterminals)]
        _REACH_BITS[g] = bits
    return bits


def _marks_bits(g: CompiledGrammar, c: Chart):
    """`_marks_arrays` with Python integers as bit sets: the same marks, state by state."""
    n_live, n = c.n_live, g.n_nonterminals
    cur = n_live - 1
    can = [0] * n_live
    for k, x in zip(c.t_k.tolist(), g.dot_lhs[c.t_d].tolist(), strict=True):
        can[k] |= 1 << x
    for k, x in zip(c.b_k.tolist(), g.block_nt[c.b_b].tolist(), strict=True):
        can[k] |= 1 << x
    ints = c.ints.data[: c.n_store]
    origin = ints[:, 1].tolist()
    lhs = g.dot_lhs[ints[:, 2]].tolist()
    waits = g.dot_sym[ints[:, 2]].tolist()
    bounds = c.cols.data[:n_live, COL_STORE].tolist() + [c.n_store]
    li = c.li.data[: c.n_leo].tolist()
    leo_first = c.cols.data[cur, COL_LEO]
    jumped = [0] * n_live
    entry = {}
    for e, (p, x, _) in enumerate(li):
        jumped[p] |= 1 << x
        entry[p, x] = e
    reach = _reach_bits(g)
    live = bytearray(c.n_store)
    for p in range(cur, -1, -1):
        a, b = bounds[p], bounds[p + 1]
        if p == cur:
            for i in range(a, b):
                live[i] = 1
                can[origin[i]] |= 1 << lhs[i]
            for e in range(leo_first, len(li)):
                can[p] |= 1 << li[e][1]
        elif b > a:
            # Marks only grow, so a state once live stays live; repeat while the column's
            # own predictions (origin p) add to what can complete with origin p.
            while can[p]:
                before = can[p]
                direct = before & ~jumped[p]
                for i in range(a, b):
                    if not live[i] and reach[waits[i]] & direct:
                        live[i] = 1
                        can[origin[i]] |= 1 << lhs[i]
                if can[p] == before:
                    break
        hops = can[p] & jumped[p]
        while hops:
            x = hops.bit_length() - 1
            hops ^= 1 << x
            e = entry[p, x]
            can[li[e][2]] |= _nonzero_bits(c.lw.data[e])
    width = (n + 7) // 8
    packed = np.frombuffer(b"".join(m.to_bytes(width, "little") for m in can), dtype=np.uint8)
    marks = np.unpackbits(packed.reshape(n_live, width), axis=1, bitorder="little")[:, :n]
    return marks.astype(bool), np.frombuffer(live, dtype=np.uint8).astype(bool)


def _nonzero_bits(row: np.ndarray) -> int:
    return sum(1 << int(x) for x in np.flatnonzero(row > 0))
