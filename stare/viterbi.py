"""Viterbi (best single derivation) parsing of a whole observation sequence.

This is the max-product variant of Stolcke's (1995) probabilistic Earley
parser (his section 4.7, Viterbi parses) with the soft-input scanning of
Ivanov & Bobick (2000): step t reads the likelihood row ``L[t]`` over the
alphabet, scanning terminal ``a`` multiplies by ``L[t, a]`` and scanning the
wildcard ``SKIP`` by ``max_a L[t, a] / len(alphabet)`` (the wildcard stands for
the terminal that explains the step best).

How it works.

* States are dotted rules with an origin, hashed per column in a dict keyed by
  one integer ``origin * n_items + item``; advancing the dot is ``key + 1``.
  Each state carries its Viterbi inner score (gamma, the best derivation of the
  part before the dot) and its Viterbi forward score (alpha, the best
  derivation prefix from ``S`` reaching it, used only for the beam). Scores are
  natural logs, so 10,000-step inputs never underflow.
* Prediction uses the max-product left-corner closure ``R_L`` (best chain of
  leftmost expansions ``Z => Y ...``), so left recursion is handled in one
  step. Unit rules ``X -> Y`` are never predicted as states; completion
  instead uses the max-product unit closure ``R_U`` (best chain of unit rules
  ``Z =>* Y``), so unit cycles are exact: probabilities are at most 1, hence
  the best chain never goes round a cycle. Both closures are computed once
  per grammar by max-plus Floyd-Warshall.
* Without epsilon rules a completed state only completes states of strictly
  smaller origin, so each column's completions run in decreasing origin order
  and every completed state is final when it is used.
* Back-pointers record, for each state made by completion, the column where
  the completed child starts and the child's key; scanned states need none.
  The tree is rebuilt iteratively (no recursion limit), unit chains are
  re-expanded from the closure's next-hop table.

Exactness: with ``prune=0`` and no ``max_states`` the result is the exact
best derivation (the tests compare it with a CKY-style max-product DP to
1e-9 relative on random grammars with left recursion, unit cycles and SKIP).

Beam. ``prune`` drops every state, and every single completion step, whose
forward score is below ``prune`` times the best forward score of its column
(the best is always a scanned state, so it is known before completion).
Everything dropped lies on derivations whose prefix is already ``1/prune``
times less likely than the best prefix, so the result is a valid derivation
and a lower bound on the exact one; on the tests' activity grammar the
default 1e-12 finds the exact optimum. ``max_states`` additionally keeps
only the best states of each column (by forward score).

Speed (pure Python, measured as CPU time on a loaded 2-core machine). A
20-nonterminal, 48-rule activity grammar with 10 SKIP rules on noisy soft
input over 12 terminals: 1000 steps in 1.2-1.3 s with ``prune=1e-12`` (0.5 s
at 1e-6, 0.16 s at 1e-3, all with the same optimum); exact parsing of the same
input (``prune=0``) takes minutes because every origin stays open. Time is
linear in the input length (10,000 steps: 13 s at 1e-12). A random, highly
ambiguous 20-nonterminal grammar: about 2.5 s per 1000 steps. Memory grows
with the steps times the live states per column (about 150 kB per step on
the activity grammar at 1e-12, half that at 1e-6). Right-recursive chains
(``S -> SKIP S``) keep every origin open and cost O(n^2) (no Leo items).
The cyclic garbage collector is paused during the chart (it allocates many
small objects and no cycles) and restored afterwards.
"""

from __future__ import annotations

import gc
import heapq
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .compiled import find_blocks
from .grammar import SKIP, SKIP_ALIASES, Grammar, GrammarError, Rule, is_nonterminal

__all__ = ["ParseTree", "ViterbiResult", "viterbi_parse"]

NEG_INF = float("-inf")

# What follows the dot of an item.
_END, _TERM, _WILD, _NONTERM = 0, 1, 2, 3


@dataclass(frozen=True, eq=False)
class ParseTree:
    """A node of a derivation tree covering steps ``start .. end - 1``.

    Inner nodes are nonterminals; leaves are terminals. A step explained by
    the wildcard is a ``SKIP`` node whose single child is the terminal it
    stands for, so ``leaves()`` always lists one terminal per step.
    Equality, hashing and ``repr`` are iterative, so trees thousands of levels
    deep (left-recursive grammars on long inputs) are safe to compare.
    """

    symbol: str
    start: int
    end: int
    children: tuple[ParseTree, ...] = ()

    def _walk(self):
        """Pre-order traversal without recursion."""
        stack = [self]
        while stack:
            node = stack.pop()
            yield node
            stack.extend(reversed(node.children))

    def leaves(self) -> list[str]:
        """The terminal at each step, in order."""
        return [node.symbol for node in self._walk() if not node.children]

    def pretty(self) -> str:
        """Indented text, one node per line: ``symbol [start:end]``."""
        lines = []
        stack = [(self, 0)]
        while stack:
            node, depth = stack.pop()
            lines.append(f"{'  ' * depth}{node.symbol} [{node.start}:{node.end}]")
            stack.extend((child, depth + 1) for child in reversed(node.children))
        return "\n".join(lines)

    def bracketed(self) -> str:
        """The tree as ``(S (A a b) c)``; leaves appear bare."""
        out: list[str] = []
        stack: list[ParseTree | str] = [self]
        while stack:
            node = stack.pop()
            if isinstance(node, str):
                out.append(node)
            elif not node.children:
                out.append(node.symbol)
            else:
                out.append(f"({node.symbol}")
                stack.append(")")
                for child in reversed(node.children):
                    stack.append(child)
                    stack.append(" ")
        return "".join(out)

    def size(self) -> int:
        """Number of nodes."""
        return sum(1 for _ in self._walk())

    def __eq__(self, other):
        if not isinstance(other, ParseTree):
            return NotImplemented
        stack = [(self, other)]
        while stack:
            a, b = stack.pop()
            if a is b:
                continue
            if (a.symbol, a.start, a.end, len(a.children)) != (
                b.symbol, b.start, b.end, len(b.children)
            ):
                return False
            stack.extend(zip(a.children, b.children, strict=True))
        return True

    def __hash__(self):
        return hash(tuple((n.symbol, n.start, n.end, len(n.children)) for n in self._walk()))

    def __repr__(self):
        if self.size() <= 200:
            return f"ParseTree({self.bracketed()!r})"
        return (f"ParseTree({self.symbol!r}, {self.start}, {self.end}, "
                f"<{len(self.children)} children, {self.size()} nodes>)")


@dataclass(frozen=True)
class ViterbiResult:
    """The best derivation of the whole observation sequence.

    ``log_probability`` is the natural log of the derivation's probability
    times its observation likelihoods (``-inf`` and ``tree is None`` when no
    derivation exists). ``symbols[t]`` is the terminal the derivation puts at
    step t (for a SKIP leaf: the argmax terminal of ``L[t]``) and
    ``skipped[t]`` says whether step t was explained by SKIP.
    """

    log_probability: float
    tree: ParseTree | None
    symbols: tuple[str, ...]
    skipped: tuple[bool, ...]


class _Tables:
    """Per-grammar item arrays and max-product closures (log space)."""

    def __init__(self, grammar: Grammar, alphabet: tuple[str, ...]):
        names = list(grammar.nonterminals)
        for rule in grammar.rules:
            for sym in rule.rhs:
                if is_nonterminal(sym) and sym not in names:
                    names.append(sym)  # used but never defined: derives nothing
        if grammar.start not in names:
            names.insert(0, grammar.start)
        self.names = names
        nt = {x: i for i, x in enumerate(names)}
        term = {a: i for i, a in enumerate(alphabet)}
        n_nt = len(names)
        start_lhs = n_nt  # the augmented rule "<start> -> S" has its own lhs slot

        # Items. Item 0/1 are "<start> -> . S" and "<start> -> S .".
        kind = [_NONTERM, _END]
        sym = [nt[grammar.start], -1]
        lhs = [start_lhs, start_lhs]
        self.rules_of: list[list[tuple[int, float]]] = [[] for _ in range(n_nt)]
        unit = [[NEG_INF] * n_nt for _ in range(n_nt)]
        corner = [[NEG_INF] * n_nt for _ in range(n_nt)]
        for rule in grammar.rules:
            if not rule.prob > 0.0:
                continue
            lp = math.log(rule.prob)
            x = nt[rule.lhs]
            head = rule.rhs[0]
            if is_nonterminal(head):
                corner[x][nt[head]] = max(corner[x][nt[head]], lp)
                if len(rule.rhs) == 1:
                    unit[x][nt[head]] = max(unit[x][nt[head]], lp)
                    continue  # unit rules act only through R_U and R_L
            item = len(kind)
            self.rules_of[x].append((item, lp))
            for s in rule.rhs:
                if s in SKIP_ALIASES:
                    kind.append(_WILD)
                    sym.append(-1)
                elif is_nonterminal(s):
                    kind.append(_NONTERM)
                    sym.append(nt[s])
                else:
                    if s not in term:
                        raise GrammarError(
                            f"symbol {s!r} of grammar {grammar.name!r} is not in the alphabet "
                            f"({', '.join(alphabet)})", grammar.source, rule.line, rule.column)
                    kind.append(_TERM)
                    sym.append(term[s])
                lhs.append(x)
            kind.append(_END)
            sym.append(-1)
            lhs.append(x)
        self.kind, self.sym, self.lhs = kind, sym, lhs
        self.n_items = len(kind)
        self.start_item = 0
        # For each item: does advancing its dot complete the rule?
        self.completes = [i + 1 < len(kind) and kind[i + 1] == _END for i in range(len(kind))]

        ru, hop = _max_closure(unit)
        rl, _ = _max_closure(corner)
        self.unit_hop = hop
        # unit_up[Y] = [(Z, log R_U(Z, Y))]: parents waiting for Z accept a complete Y.
        self.unit_up: list[list[tuple[int, float]]] = [[] for _ in range(n_nt + 1)]
        for z in range(n_nt):
            for y in range(n_nt):
                if ru[z][y] > NEG_INF:
                    self.unit_up[y].append((z, ru[z][y]))
        # predict[Z] = [(Y, log R_L(Z, Y))] for Y with rules to predict.
        self.predict: list[list[tuple[int, float]]] = [
            [(y, rl[z][y]) for y in range(n_nt) if rl[z][y] > NEG_INF and self.rules_of[y]]
            for z in range(n_nt)
        ]


def _max_closure(weights: list[list[float]]):
    """Max-plus reflexive-transitive closure and first-hop table (Floyd-Warshall).

    All weights are log probabilities (<= 0), so there are no positive cycles
    and the best paths are simple; ``hop[z][y]`` is the node after ``z`` on
    the best path to ``y``.
    """
    n = len(weights)
    dist = [row[:] for row in weights]
    hop = [[y if dist[z][y] > NEG_INF else -1 for y in range(n)] for z in range(n)]
    for z in range(n):
        if dist[z][z] < 0.0:
            dist[z][z] = 0.0
            hop[z][z] = z
    for k in range(n):
        dk = dist[k]
        for z in range(n):
            dzk = dist[z][k]
            if dzk == NEG_INF:
                continue
            dz, hz = dist[z], hop[z]
            for y in range(n):
                s = dzk + dk[y]
                if s > dz[y]:
                    dz[y] = s
                    hz[y] = hz[k]
    return dist, hop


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


def _check_inputs(
    grammar: Grammar, alphabet: Sequence[str], L
) -> tuple[tuple[str, ...], np.ndarray]:
    alphabet = tuple(alphabet)
    if not alphabet:
        raise ValueError("the alphabet is empty: give the detector's terminal names")
    if len(set(alphabet)) != len(alphabet):
        dup = sorted({a for a in alphabet if alphabet.count(a) > 1})
        raise ValueError(f"the alphabet names {', '.join(dup)} more than once")
    missing = [t for t in grammar.terminals if t not in alphabet]
    if missing:
        raise GrammarError(
            f"terminal {missing[0]!r} of grammar {grammar.name!r} is not in the alphabet "
            f"({', '.join(alphabet)}); add it to the detector's symbols or rename it",
            grammar.source,
        )
    obs = np.asarray(L, dtype=float)
    if obs.size == 0:
        obs = obs.reshape(0, len(alphabet))
    if obs.ndim != 2 or obs.shape[1] != len(alphabet):
        raise ValueError(
            f"the observation matrix must have shape (n_steps, {len(alphabet)}), got {obs.shape}")
    if not np.all(np.isfinite(obs)) or np.any(obs < 0):
        raise ValueError("likelihoods must be finite and non-negative")
    return alphabet, obs


def viterbi_parse(
    grammar: Grammar,
    alphabet: Sequence[str],
    L,
    *,
    prune: float = 1e-12,
    max_states: int | None = None,
) -> ViterbiResult:
    """The best derivation of the whole observation matrix ``L`` as one sentence.

    Parameters
    ----------
    grammar:
        Start symbol ``S``, no epsilon rules.
    alphabet:
        Terminal names in the column order of ``L``; must contain every
        terminal of the grammar.
    L:
        ``(n_steps, len(alphabet))`` non-negative likelihoods; a missing
        observation is a row of ones.
    prune:
        Beam: drop states whose Viterbi forward score is below ``prune`` times
        the best in their column. 0 parses exactly.
    max_states:
        If given, keep at most this many incomplete states per column (the
        ones with the best forward scores).

    Exact (for ``prune=0`` and no cap): the result equals the best derivation
    over all strings and derivations. An empty input has no derivation
    (there are no epsilon rules): ``log_probability == -inf``, ``tree is None``.
    """
    alphabet, obs = _check_inputs(grammar, alphabet, L)
    if not prune >= 0:
        raise ValueError(f"prune must be >= 0, got {prune}")
    if max_states is not None and max_states < 1:
        raise ValueError(f"max_states must be at least 1, got {max_states}")
    n = obs.shape[0]
    if n == 0:
        return ViterbiResult(NEG_INF, None, (), ())
    work, renames = left_linear_blocks(grammar)
    tab = _Tables(work, alphabet)
    with np.errstate(divide="ignore"):
        log_l = np.log(obs)
        log_skip = np.log(obs.max(axis=1)) - math.log(len(alphabet))
    log_prune = math.log(prune) if prune > 0 else NEG_INF
    # The parse allocates millions of small objects and no reference cycles;
    # the cyclic collector would only rescan them, so it is paused meanwhile.
    gc_was_enabled = gc.isenabled()
    gc.disable()
    try:
        bps, score = _chart(tab, log_l.tolist(), log_skip.tolist(), log_prune, max_states)
    finally:
        if gc_was_enabled:
            gc.enable()
    if score == NEG_INF:
        return ViterbiResult(NEG_INF, None, (), ())
    tree = _build_tree(tab, bps, n, obs, alphabet, renames)
    symbols: list[str] = []
    skipped: list[bool] = []
    stack = [tree]
    while stack:
        node = stack.pop()
        if node.symbol == SKIP:
            symbols.append(node.children[0].symbol)
            skipped.append(True)
        elif not node.children:
            symbols.append(node.symbol)
            skipped.append(False)
        else:
            stack.extend(reversed(node.children))
    return ViterbiResult(score, tree, tuple(symbols), tuple(skipped))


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
            waits[j] = wait_origins[j] = caches[j] = None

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
            return bps, NEG_INF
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
    return bps, final[0] if final is not None else NEG_INF


def left_linear_blocks(grammar: Grammar) -> tuple[Grammar, dict[str, str]]:
    """The grammar with every block ``X -> X X [p] | leaves`` made left-linear.

    Every binary tree over the same m leaves of a block has the probability
    p^(m-1) times its leaves, so the best one may as well be left-branching:
    ``X -> X X1 [p]``, with ``X1 -> leaf`` one leaf of X. Parsed literally, a
    block keeps a state per split point; left-linear it keeps one. Returns
    the new grammar and the renaming that maps X1 back to X in parse trees
    (which are then derivations of the original grammar).
    """
    blocks = find_blocks(grammar)
    if not blocks:
        return grammar, {}
    taken = set(grammar.nonterminals)
    renames: dict[str, str] = {}
    rules: list[Rule] = []
    for rule in grammar.rules:
        if rule.lhs in blocks and rule.rhs == (rule.lhs, rule.lhs):
            leaf = rule.lhs + "_LEAF"
            while leaf in taken:
                leaf += "_"
            taken.add(leaf)
            renames[leaf] = rule.lhs
            rules.append(Rule(rule.lhs, (rule.lhs, leaf), rule.prob, rule.line, rule.column))
            rules.extend(Rule(leaf, (sym,), q, rule.line, rule.column)
                         for sym, q in blocks[rule.lhs][1])
        else:
            rules.append(rule)
    return Grammar(grammar.name, tuple(rules), grammar.source, grammar.start), renames


def _build_tree(tab: _Tables, bps, n: int, obs: np.ndarray, alphabet,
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
            z = hop[z][y]
            nodes[-1][3].append(len(nodes))
            nodes.append([names[z], start, end, []])
        return head, len(nodes) - 1

    c = bps[n][tab.start_item + 1]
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
                c = bps[col][key]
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
