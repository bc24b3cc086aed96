"""Per-grammar preparation for `stare.parsing.viterbi.search`: items, max-product closures,
left-linear blocks.

Everything here depends on the grammar and alphabet only, not on the input, so it is
computed once per grammar object and alphabet (`tables_for`) and shared by every parse;
the closures themselves are in `stare.grammar.closures`.
"""

from __future__ import annotations

import math
import weakref

import numpy as np

from stare.grammar.closures import max_closure, max_closure_into, relation
from stare.grammar.compiled import find_blocks
from stare.grammar.model import SKIP_ALIASES, Grammar, GrammarError, Rule, is_nonterminal

__all__ = ["NEG_INF", "left_linear_blocks", "tables_for"]

NEG_INF = float("-inf")

# What follows the dot of an item.
_END, _TERM, _WILD, _NONTERM = 0, 1, 2, 3


class _Rows:
    """Rows of a sparse closure as ``[(column, value), ...]`` lists, made on first use.

    Only the nonterminals a parse actually waits for or completes are ever asked
    for, so a large grammar (a unit chain has n^2/2 closure entries) never turns
    its whole closure into Python tuples. Rows past the matrix are empty.
    """

    def __init__(self, matrix, keep: np.ndarray | None = None):
        self._m = matrix
        self._keep = keep
        self._rows: dict[int, list[tuple[int, float]]] = {}

    def __getitem__(self, i: int) -> list[tuple[int, float]]:
        row = self._rows.get(i)
        if row is None:
            m = self._m
            if i >= m.shape[0]:
                row = []
            else:
                lo, hi = m.indptr[i], m.indptr[i + 1]
                cols, vals = m.indices[lo:hi], m.data[lo:hi]
                if self._keep is not None:
                    sel = self._keep[cols]
                    cols, vals = cols[sel], vals[sel]
                row = list(zip(cols.tolist(), vals.tolist(), strict=True))
            self._rows[i] = row
        return row


class _Tables:
    """Per-grammar item arrays and max-product closures (log space)."""

    def __init__(self, grammar: Grammar, alphabet: tuple[str, ...]):
        names = list(grammar.nonterminals)
        known = set(names)
        for rule in grammar.rules:
            for sym in rule.rhs:
                if is_nonterminal(sym) and sym not in known:
                    names.append(sym)  # used but never defined: derives nothing
                    known.add(sym)
        if grammar.start not in known:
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
        unit: dict[tuple[int, int], float] = {}
        corner: dict[tuple[int, int], float] = {}
        for rule in grammar.rules:
            if not rule.prob > 0.0:
                continue
            lp = math.log(rule.prob)
            x = nt[rule.lhs]
            head = rule.rhs[0]
            if is_nonterminal(head):
                key = (x, nt[head])
                corner[key] = max(corner.get(key, NEG_INF), lp)
                if len(rule.rhs) == 1:
                    unit[key] = max(unit.get(key, NEG_INF), lp)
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

        ru, self._hop = max_closure_into(relation(unit, n_nt), grammar, "unit-production")
        rl = max_closure(relation(corner, n_nt), grammar, "left-corner")
        # unit_up[Y] = [(Z, log R_U(Z, Y))]: parents waiting for Z accept a complete Y.
        self.unit_up = _Rows(ru)
        # predict[Z] = [(Y, log R_L(Z, Y))] for Y with rules to predict.
        self.predict = _Rows(rl, keep=np.array([bool(r) for r in self.rules_of]))

    def unit_hop(self, z: int, y: int) -> int:
        """The nonterminal after ``z`` on the best unit chain z =>* y."""
        hop = self._hop
        lo, hi = hop.indptr[y], hop.indptr[y + 1]
        return int(hop.data[lo + np.searchsorted(hop.indices[lo:hi], z)])


# Tables per grammar object (and alphabet), shared by every parse of that grammar: the
# parser service runs a Viterbi parse at every ended track. Keyed by identity, because
# hashing a large grammar's rules on every call would cost more than a small parse;
# an entry goes when its grammar does.
_CACHE: dict[int, tuple[weakref.ref, dict]] = {}


def tables_for(grammar: Grammar, alphabet: tuple[str, ...]) -> tuple[_Tables, dict[str, str]]:
    """The tables of ``grammar`` (made left-linear) over ``alphabet``, and its renaming."""
    entry = _CACHE.get(id(grammar))
    if entry is None or entry[0]() is not grammar:
        key = id(grammar)
        entry = (weakref.ref(grammar, lambda _, key=key: _CACHE.pop(key, None)), {})
        _CACHE[key] = entry
    per_alphabet = entry[1]
    found = per_alphabet.get(alphabet)
    if found is None:
        work, renames = left_linear_blocks(grammar)
        found = per_alphabet[alphabet] = (_Tables(work, alphabet), renames)
    return found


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
