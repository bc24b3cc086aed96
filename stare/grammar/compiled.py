"""A grammar turned into index arrays for one alphabet, as the parser needs it.

Dotted rules are numbered once: rule r with right-hand side of length m owns
the dots ``first[r] .. first[r] + m`` (dot 0 = nothing recognised yet, dot m =
complete). Every per-state quantity in the parser is then an array lookup by
dot, which is what lets a chart column be processed with numpy instead of
Python loops over states.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.sparse import csr_array

from stare.grammar.blocks import LengthTables
from stare.grammar.closures import relation, sum_closure
from stare.grammar.model import SKIP, Grammar, GrammarError, Rule, is_nonterminal

# What follows the dot.
END, TERM, WILD, NONTERM = 0, 1, 2, 3


def check_alphabet(grammar: Grammar, alphabet: Sequence[str]) -> tuple[str, ...]:
    """``alphabet`` as a tuple, checked: not empty, no name twice, every terminal of
    ``grammar`` in it (a `GrammarError` naming the grammar's file otherwise)."""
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
    return alphabet


class CompiledGrammar:
    """Index arrays and closure matrices of ``grammar`` over ``alphabet``.

    ``alphabet`` is the detector's symbol order; it must contain every
    terminal of the grammar and may contain more (those only matter through
    the wildcard, which spreads evenly over the whole alphabet).
    """

    def __init__(self, grammar: Grammar, alphabet: Sequence[str]):
        alphabet = check_alphabet(grammar, alphabet)
        self.grammar = grammar
        self.alphabet = alphabet
        self.nonterminals = grammar.nonterminals
        nt = {n: i for i, n in enumerate(self.nonterminals)}
        term = {a: i for i, a in enumerate(alphabet)}
        self.n_nonterminals = n = len(self.nonterminals)
        self.n_terminals = len(alphabet)
        self.start = nt[grammar.start]

        blocks = find_blocks(grammar)
        geometric = find_geometric_blocks(grammar)
        self.block_geometric = np.array([False] * len(blocks) + [True] * len(geometric))
        blocks = {**blocks, **geometric}
        self.block_nt = np.array([nt[b] for b in blocks], dtype=np.int64)
        self.block_p = np.array([blocks[b][0] for b in blocks])
        # Leaf weights per block over the alphabet plus the wildcard's slot.
        self.block_q = np.zeros((len(blocks), self.n_terminals + 1))
        for i, (_, leaves) in enumerate(blocks.values()):
            for sym, q in leaves:
                self.block_q[i, self.n_terminals if sym == SKIP else term[sym]] += q
        self.n_blocks = len(blocks)
        self.block_of_nt = np.full(n, -1, dtype=np.int64)
        self.block_of_nt[self.block_nt] = np.arange(self.n_blocks)
        self.lengths = LengthTables(self.block_p, geometric=self.block_geometric)
        rules = tuple(r for r in grammar.rules if r.lhs not in blocks)
        self.rules = rules
        self.rule_lhs = np.array([nt[r.lhs] for r in rules], dtype=np.int64)
        self.rule_prob = np.array([r.prob for r in rules], dtype=float)
        self.rule_first = np.zeros(len(rules), dtype=np.int64)
        kinds, syms, lhs, rule_of = [], [], [], []
        for i, rule in enumerate(rules):
            self.rule_first[i] = len(kinds)
            for sym in rule.rhs:
                if sym == SKIP:
                    kinds.append(WILD)
                    syms.append(self.n_terminals)  # the wildcard's slot after the alphabet
                elif is_nonterminal(sym):
                    kinds.append(NONTERM)
                    syms.append(nt[sym])
                else:
                    kinds.append(TERM)
                    syms.append(term[sym])
                lhs.append(nt[rule.lhs])
                rule_of.append(i)
            kinds.append(END)
            syms.append(-1)
            lhs.append(nt[rule.lhs])
            rule_of.append(i)
        self.dot_kind = np.array(kinds, dtype=np.int8)
        self.dot_sym = np.array(syms, dtype=np.int64)
        self.dot_lhs = np.array(lhs, dtype=np.int64)
        self.dot_rule = np.array(rule_of, dtype=np.int64)
        self.n_dots = len(kinds)
        lengths = np.array([len(r.rhs) for r in rules])
        nxt = np.minimum(np.arange(self.n_dots) + 1, self.n_dots - 1)
        # A dot just before the last symbol of a rule of length >= 2 that is a
        # nonterminal: completing it yields a complete state that must itself be
        # completed in the same column (unit rules are covered by R_U instead).
        self.dot_near_complete = (
            (self.dot_kind == NONTERM)
            & (self.dot_kind[nxt] == END)
            & (lengths[self.dot_rule] >= 2)
        )

        # Leftmost and unit rule probabilities, summed in rule order (as the dense matrices
        # of earlier versions were, so small grammars keep the same numbers).
        left: dict[tuple[int, int], float] = {}
        unit: dict[tuple[int, int], float] = {}
        for rule in rules:  # blocks have no rules here, so R_L[X, X] = 1 for them
            first = rule.rhs[0]
            if is_nonterminal(first) and rule.prob > 0.0:
                key = (nt[rule.lhs], nt[first])
                left[key] = left.get(key, 0.0) + rule.prob
                if len(rule.rhs) == 1:
                    unit[key] = unit.get(key, 0.0) + rule.prob
        # Dense arrays for small grammars, sparse ones for large (the chart only multiplies
        # by them); see stare.grammar.closures.
        self.left_closure = sum_closure(relation(left, n), grammar, "left-corner")
        self.unit_closure = sum_closure(relation(unit, n), grammar, "unit-production")
        self.has_units = bool(unit)
        # unit_reach[Y, X] = 1 where a complete X also completes Y through unit rules
        # (Y =>* X), as 0/1 numbers so that both layouts multiply the same way; a sparse
        # one shares the closure's index arrays (its entries are all positive).
        if isinstance(self.unit_closure, np.ndarray):
            self.unit_reach = (self.unit_closure > 0).astype(float)
        else:
            uc = self.unit_closure
            self.unit_reach = csr_array((np.ones(uc.nnz), uc.indices, uc.indptr), shape=uc.shape)


def find_blocks(grammar: Grammar) -> dict[str, tuple[float, list[tuple[str, float]]]]:
    """Nonterminals whose rules are exactly ``X -> X X [p]`` plus single-terminal leaves.

    Returns {name: (p, [(leaf symbol, probability), ...])}; see stare.grammar.blocks.
    """
    out = {}
    for name in grammar.nonterminals:
        rules: tuple[Rule, ...] = grammar.rules_for(name)
        binary = [r for r in rules if r.rhs == (name, name)]
        leaves = [r for r in rules if len(r.rhs) == 1 and not is_nonterminal(r.rhs[0])]
        if len(binary) == 1 and leaves and len(binary) + len(leaves) == len(rules):
            out[name] = (binary[0].prob, [(r.rhs[0], r.prob) for r in leaves])
    return out


# Continuing and final leaf mixes of a geometric block must agree to this relative
# tolerance; otherwise the block is parsed literally (exact, only slower).
_MIX_TOLERANCE = 1e-12


def find_geometric_blocks(grammar: Grammar) -> dict[str, tuple[float, list[tuple[str, float]]]]:
    """Nonterminals whose rules are exactly ``X -> l X [a_l]`` and ``X -> l [c_l]`` over the
    same single-terminal leaves l (SKIP counts as one), with a_l proportional to c_l.

    Returns {name: (p, [(leaf, c_l), ...])} with p = sum(a), the probability that the run
    goes on (the final weights sum to 1 - p); see stare.grammar.blocks.
    """
    out = {}
    for name in grammar.nonterminals:
        go: dict[str, float] = {}
        stop: dict[str, float] = {}
        for r in grammar.rules_for(name):
            if len(r.rhs) == 2 and r.rhs[1] == name and not is_nonterminal(r.rhs[0]):
                go[r.rhs[0]] = go.get(r.rhs[0], 0.0) + r.prob
            elif len(r.rhs) == 1 and not is_nonterminal(r.rhs[0]):
                stop[r.rhs[0]] = stop.get(r.rhs[0], 0.0) + r.prob
            else:
                break
        else:
            if not go or set(go) != set(stop):
                continue
            p, q = sum(go.values()), sum(stop.values())
            if not (0.0 < p < 1.0) or not all(
                    abs(go[x] / p - stop[x] / q) <= _MIX_TOLERANCE * (stop[x] / q) for x in go):
                continue
            out[name] = (p, list(stop.items()))
    return out
