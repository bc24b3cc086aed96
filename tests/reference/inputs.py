"""The reference's input model: observation matrices, terminal strings, and the grammar
set-up every dynamic programme shares (`_Model`).
"""

from __future__ import annotations

import itertools

import numpy as np

from stare.grammar.model import (
    SKIP,
    Grammar,
    Rule,
    is_nonterminal,
)

NEG_INF = float("-inf")


# --------------------------------------------------------------------- input helpers
def one_hot(alphabet, string) -> np.ndarray:
    """The observation matrix of a hard terminal string (a row of zeros and one 1 per step)."""
    alphabet = tuple(alphabet)
    m = np.zeros((len(string), len(alphabet)))
    for t, a in enumerate(string):
        m[t, alphabet.index(a)] = 1.0
    return m


def enumerate_strings(alphabet, n):
    """All ``len(alphabet) ** n`` terminal strings of length n, as tuples."""
    return itertools.product(tuple(alphabet), repeat=n)


def string_weight(alphabet, L, string) -> float:
    """``prod_t L[t, x_t]`` for the terminal string x."""
    alphabet = tuple(alphabet)
    w = 1.0
    for t, a in enumerate(string):
        w *= float(L[t, alphabet.index(a)])
    return w


def random_likelihoods(rng, n, k, *, zero_prob=0.1, missing_prob=0.1) -> np.ndarray:
    """A random soft observation matrix: uniform entries, a few exact zeros, a few missing rows."""
    m = rng.random((n, k))
    m[rng.random((n, k)) < zero_prob] = 0.0
    m[rng.random(n) < missing_prob] = 1.0
    return m


# --------------------------------------------------------------------- shared set-up
class _Model:
    def __init__(self, grammar: Grammar, alphabet, L):
        self.grammar = grammar
        self.alphabet = tuple(alphabet)
        self.L = np.asarray(L, dtype=float)
        if self.L.ndim != 2 or self.L.shape[1] != len(self.alphabet):
            raise ValueError(f"L must have shape (n, {len(self.alphabet)}), got {self.L.shape}")
        self.n = self.L.shape[0]
        self.k = len(self.alphabet)
        self.tindex = {a: i for i, a in enumerate(self.alphabet)}
        names = list(grammar.nonterminals)
        for rule in grammar.rules:
            for sym in rule.rhs:
                if is_nonterminal(sym) and sym not in names:
                    names.append(sym)  # used but undefined: generates nothing
        if grammar.start not in names:
            names.insert(0, grammar.start)
        self.nts = names
        self.pos = {x: i for i, x in enumerate(names)}
        self.rules = list(grammar.rules)
        for rule in self.rules:
            for sym in rule.rhs:
                if not is_nonterminal(sym) and sym != SKIP and sym not in self.tindex:
                    raise ValueError(f"terminal {sym!r} is not in the alphabet")

    def is_unit(self, rule: Rule) -> bool:
        return len(rule.rhs) == 1 and is_nonterminal(rule.rhs[0])

    def leaf(self, sym: str, t: int) -> float:
        """Sum-product weight of a terminal or SKIP leaf at step t."""
        if sym == SKIP:
            return float(self.L[t].sum()) / self.k
        return float(self.L[t, self.tindex[sym]])

    def unit_matrix(self) -> np.ndarray:
        u = np.zeros((len(self.nts), len(self.nts)))
        for rule in self.rules:
            if self.is_unit(rule):
                u[self.pos[rule.lhs], self.pos[rule.rhs[0]]] += rule.prob
        return u
