"""Sum-product references: the inside and prefix probabilities by exact span DPs, and by
brute force over every terminal string.
"""

from __future__ import annotations

from functools import cache

import numpy as np

from reference.inputs import _Model, enumerate_strings, one_hot, string_weight
from stare.grammar.model import (
    Grammar,
    is_nonterminal,
    termination_probabilities,
)


# --------------------------------------------------------------------- inside
def _inside_table(m: _Model) -> np.ndarray:
    """I[X, i, j] = sum over strings x of span i..j of P(X =>* x) * weight(x)."""
    n, big_n = m.n, len(m.nts)
    table = np.zeros((big_n, n + 1, n + 1))
    rules = m.rules

    def sym(y, i, j):
        if is_nonterminal(y):
            return table[m.pos[y], i, j]
        return m.leaf(y, i) if j == i + 1 else 0.0

    @cache
    def seq(r, p, i, j):
        rhs = rules[r].rhs
        rest = len(rhs) - p
        if j - i < rest:
            return 0.0
        if rest == 1:
            return sym(rhs[p], i, j)
        return sum(sym(rhs[p], i, k) * seq(r, p + 1, k, j) for k in range(i + 1, j - rest + 2))

    system = np.eye(big_n) - m.unit_matrix()
    for length in range(1, n + 1):
        for i in range(0, n - length + 1):
            j = i + length
            b = np.zeros(big_n)
            for r, rule in enumerate(rules):
                if not m.is_unit(rule):
                    b[m.pos[rule.lhs]] += rule.prob * seq(r, 0, i, j)
            table[:, i, j] = np.linalg.solve(system, b)
    return table


def inside(grammar: Grammar, alphabet, L) -> float:
    """Sentence likelihood: sum_x P(S =>* x) * prod_t L[t, x_t] over strings of length n."""
    m = _Model(grammar, alphabet, L)
    if m.n == 0:
        return 0.0  # no epsilon rules
    return float(_inside_table(m)[m.pos[grammar.start], 0, m.n])


# --------------------------------------------------------------------- prefix
def prefix(grammar: Grammar, alphabet, L) -> float:
    """Prefix likelihood: sum_x P(S =>* x w, any w) * prod_t L[t, x_t] over strings of length n.

    ``Pre[X, i, n]`` (X prefix-generates the span i..n) is built from the
    inside table: for a right-hand side Y1..Ym either Y1 generates a proper
    prefix i..k exactly and Y2..Ym prefix-generate k..n, or Y1 prefix-generates
    all of i..n and Y2..Ym are unconstrained (they contribute their termination
    probabilities, 1 for consistent grammars). Left corners make Pre[., i, n]
    depend on itself; that linear system is solved directly.
    """
    m = _Model(grammar, alphabet, L)
    n, big_n = m.n, len(m.nts)
    if n == 0:
        return 1.0
    inner = _inside_table(m)
    term = np.zeros(big_n)
    q = termination_probabilities(grammar)
    for x, value in zip(grammar.nonterminals, q, strict=True):
        term[m.pos[x]] = value
    rules = m.rules

    def mass(rhs):
        out = 1.0
        for y in rhs:
            if is_nonterminal(y):
                out *= term[m.pos[y]]
        return out

    rest_mass = [[mass(rule.rhs[p:]) for p in range(len(rule.rhs) + 1)] for rule in rules]
    pre = np.zeros((big_n, n + 1))  # pre[X, i] = Pre[X, i, n]

    def sym(y, i, j):
        if is_nonterminal(y):
            return inner[m.pos[y], i, j]
        return m.leaf(y, i) if j == i + 1 else 0.0

    def sympre(y, i):
        if is_nonterminal(y):
            return pre[m.pos[y], i]
        return m.leaf(y, i) if i == n - 1 else 0.0

    @cache
    def preseq(r, p, i):
        """rules[r].rhs[p:] prefix-generates i..n (p >= 1, so i > the rule's start)."""
        rhs = rules[r].rhs
        total = sympre(rhs[p], i) * rest_mass[r][p + 1]
        if p + 1 < len(rhs):
            total += sum(sym(rhs[p], i, k) * preseq(r, p + 1, k) for k in range(i + 1, n))
        return total

    corner = np.zeros((big_n, big_n))
    for r, rule in enumerate(rules):
        y = rule.rhs[0]
        if is_nonterminal(y):
            corner[m.pos[rule.lhs], m.pos[y]] += rule.prob * rest_mass[r][1]
    system = np.eye(big_n) - corner
    for i in range(n - 1, -1, -1):
        b = np.zeros(big_n)
        for r, rule in enumerate(rules):
            y = rule.rhs[0]
            part = 0.0
            if not is_nonterminal(y):
                part += sympre(y, i) * rest_mass[r][1]
            if len(rule.rhs) > 1:
                part += sum(sym(y, i, k) * preseq(r, 1, k) for k in range(i + 1, n))
            b[m.pos[rule.lhs]] += rule.prob * part
        pre[:, i] = np.linalg.solve(system, b)
    return float(pre[m.pos[grammar.start], 0])


def brute_prefix(grammar: Grammar, alphabet, L) -> float:
    """``prefix`` by linearity: sum over all |alphabet|^n hard strings x of Pre(x) * weight(x)."""
    L = np.asarray(L, dtype=float)
    total = 0.0
    for x in enumerate_strings(alphabet, L.shape[0]):
        w = string_weight(alphabet, L, x)
        if w:
            total += w * prefix(grammar, alphabet, one_hot(alphabet, x))
    return total


def brute_inside(grammar: Grammar, alphabet, L) -> float:
    """``inside`` by linearity: sum over all hard strings x of P(x) * weight(x)."""
    L = np.asarray(L, dtype=float)
    total = 0.0
    for x in enumerate_strings(alphabet, L.shape[0]):
        w = string_weight(alphabet, L, x)
        if w:
            total += w * inside(grammar, alphabet, one_hot(alphabet, x))
    return total
