"""Max-product references: the best derivation by a CKY-like DP over spans, and the log
probability of a given derivation tree.
"""

from __future__ import annotations

import itertools
import math
from functools import cache

import numpy as np

from reference.inputs import NEG_INF, _Model
from stare.grammar.model import (
    SKIP,
    Grammar,
    is_nonterminal,
)


# --------------------------------------------------------------------- Viterbi
def _log(x: float) -> float:
    return math.log(x) if x > 0 else NEG_INF


def viterbi_brute_full(grammar: Grammar, alphabet, L):
    """Best single derivation by a max-product inside DP (CKY-like over spans).

    Returns ``(log_prob, symbols, skipped, tree)`` where ``tree`` is nested
    tuples ``(symbol, start, end, children)``; a SKIP leaf is
    ``("SKIP", t, t + 1, ((argmax_terminal, t, t + 1, ()),))``. With no
    derivation: ``(-inf, (), (), None)``.
    """
    m = _Model(grammar, alphabet, L)
    n, big_n = m.n, len(m.nts)
    if n == 0:
        return NEG_INF, (), (), None
    rules = m.rules
    log_l = [[_log(float(v)) for v in row] for row in m.L]
    log_skip = [_log(float(row.max()) / m.k) for row in m.L]
    best = np.full((big_n, n + 1, n + 1), NEG_INF)
    back: dict[tuple[int, int, int], int] = {}

    def leaf(y, i):
        return log_skip[i] if y == SKIP else log_l[i][m.tindex[y]]

    def sym(y, i, j):
        if is_nonterminal(y):
            return best[m.pos[y], i, j]
        return leaf(y, i) if j == i + 1 else NEG_INF

    @cache
    def seq(r, p, i, j):
        """(best log score, split) of rules[r].rhs[p:] over i..j."""
        rhs = rules[r].rhs
        rest = len(rhs) - p
        if j - i < rest:
            return NEG_INF, None
        if rest == 1:
            return sym(rhs[p], i, j), None
        out, arg = NEG_INF, None
        for k in range(i + 1, j - rest + 2):
            s = sym(rhs[p], i, k) + seq(r, p + 1, k, j)[0]
            if s > out:
                out, arg = s, k
        return out, arg

    log_p = [_log(rule.prob) for rule in rules]
    units = [(m.pos[rule.lhs], m.pos[rule.rhs[0]], r) for r, rule in enumerate(rules)
             if m.is_unit(rule)]
    for length in range(1, n + 1):
        for i in range(0, n - length + 1):
            j = i + length
            for r, rule in enumerate(rules):
                if m.is_unit(rule):
                    continue
                s = log_p[r] + seq(r, 0, i, j)[0]
                x = m.pos[rule.lhs]
                if s > best[x, i, j]:
                    best[x, i, j] = s
                    back[x, i, j] = r
            # Max-product unit closure (Bellman-Ford): log probabilities are <= 0,
            # so no cycle improves a score and |N| rounds reach the fixed point.
            for _ in range(big_n + 1):
                changed = False
                for x, y, r in units:
                    s = log_p[r] + best[y, i, j]
                    if s > best[x, i, j]:
                        best[x, i, j] = s
                        back[x, i, j] = r
                        changed = True
                if not changed:
                    break
    start = m.pos[grammar.start]
    score = float(best[start, 0, n])
    if score == NEG_INF:
        return NEG_INF, (), (), None

    def build(y, i, j):
        if not is_nonterminal(y):
            if y == SKIP:
                a = m.alphabet[int(np.argmax(m.L[i]))]
                return (SKIP, i, i + 1, ((a, i, i + 1, ()),))
            return (y, i, i + 1, ())
        r = back[m.pos[y], i, j]
        rhs = rules[r].rhs
        children = []
        p, a = 0, i
        while p < len(rhs):
            split = j if p == len(rhs) - 1 else seq(r, p, a, j)[1]
            children.append(build(rhs[p], a, split))
            p, a = p + 1, split
        return (y, i, j, tuple(children))

    tree = build(grammar.start, 0, n)
    symbols, skipped = [], []
    stack = [(tree, False)]
    while stack:
        (s, _, _, kids), under_skip = stack.pop()
        if not kids:
            symbols.append(s)
            skipped.append(under_skip)
        for kid in reversed(kids):
            stack.append((kid, s == SKIP))
    return score, tuple(symbols), tuple(skipped), tree


def viterbi_brute(grammar: Grammar, alphabet, L):
    """``(log_prob, symbols)`` of the best derivation; ``(-inf, ())`` if there is none."""
    score, symbols, _, _ = viterbi_brute_full(grammar, alphabet, L)
    return score, symbols


def derivation_log_prob(grammar: Grammar, alphabet, L, tree) -> float:
    """Log of P(derivation) * observation factors of a tree given as nested tuples.

    Checks the tree is a well-formed derivation (children's symbols form a rule
    of the node, spans tile the parent's span, leaves are single steps) and
    raises ``AssertionError`` otherwise. A SKIP node's single child is the
    terminal it stands for and contributes ``L[t, a] / len(alphabet)``.
    """
    alphabet = tuple(alphabet)
    L = np.asarray(L, dtype=float)
    probs: dict[tuple[str, tuple[str, ...]], float] = {}
    for rule in grammar.rules:
        key = (rule.lhs, rule.rhs)
        probs[key] = max(probs.get(key, 0.0), rule.prob)
    total = 0.0
    stack = [tree]
    while stack:
        sym, start, end, kids = stack.pop()
        assert end > start
        if sym == SKIP:
            assert len(kids) == 1 and end == start + 1
            a, s2, e2, k2 = kids[0]
            assert (s2, e2, k2) == (start, end, ())
            total += _log(float(L[start, alphabet.index(a)]) / len(alphabet))
            continue
        if not kids:
            assert not is_nonterminal(sym) and end == start + 1
            total += _log(float(L[start, alphabet.index(sym)]))
            continue
        assert is_nonterminal(sym)
        rhs = tuple(k[0] for k in kids)
        assert (sym, rhs) in probs, f"no rule {sym} -> {' '.join(rhs)}"
        total += _log(probs[sym, rhs])
        assert kids[0][1] == start and kids[-1][2] == end
        for a, b in itertools.pairwise(kids):
            assert a[2] == b[1]
        stack.extend(kids)
    return total
