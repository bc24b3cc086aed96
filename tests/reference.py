"""Slow, exact reference computations for testing the Earley parsers.

Everything here is a plain dynamic programme over spans of the observation
sequence, written for clarity rather than speed (strings up to length ~8 and
grammars with a handful of nonterminals). None of it shares code with
``stare.parsing.earley`` or ``stare.parsing.viterbi.search``, so agreement is real evidence.

Input model (the same as the library's): ``alphabet`` is a tuple of terminal
names containing every terminal of the grammar, and ``L`` is an
``(n_steps, len(alphabet))`` matrix of non-negative likelihoods. A terminal
string ``x_1..x_n`` weighs ``prod_t L[t, x_t]``; the wildcard ``SKIP`` stands
for any one terminal ``a`` with probability ``1/len(alphabet)``, so a SKIP leaf
at step t weighs ``sum_a L[t, a] / len(alphabet)`` (sum-product) or
``max_a L[t, a] / len(alphabet)`` (max-product).

Same-span dependencies (unit rules ``X -> Y`` for the inside probability,
left corners ``X -> Y ...`` for the prefix probability) are solved exactly as
small linear systems, never by iterating to convergence.
"""

from __future__ import annotations

import itertools
import math
from functools import cache

import numpy as np

from stare.grammar.model import (
    SKIP,
    Grammar,
    Rule,
    expectation_matrix,
    is_nonterminal,
    spectral_radius,
    termination_probabilities,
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


def g(*lines: str, name: str = "test") -> Grammar:
    """A grammar from lines ``"X -> a B c 0.3"`` (probability last), for tests."""
    rules = []
    for number, text in enumerate(lines, 1):
        lhs, rhs = text.split("->")
        *syms, prob = rhs.split()
        rules.append(Rule(lhs.strip(), tuple(syms), float(prob), number, 1))
    return Grammar(name, tuple(rules))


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


# --------------------------------------------------------------------- random grammars
def random_grammar(
    rng,
    n_nonterminals: int,
    alphabet,
    *,
    max_extra: int = 3,
    max_len: int = 3,
    skip: bool = True,
    unit_cycle: bool | None = None,
    max_radius: float = 0.95,
    name: str = "random",
    max_tries: int = 10_000,
) -> Grammar:
    """A random small consistent grammar without epsilon rules, start symbol S.

    Every nonterminal is productive (each has a rule whose nonterminals all
    come later in the order S, X1, X2, ...) and reachable (each X_i appears in
    a rule of an earlier one). Extra rules add left recursion ``X -> X Y``,
    right recursion ``X -> Y X``, unit rules ``X -> Y`` and random right-hand
    sides of length 1..max_len over nonterminals, terminals and (if ``skip``)
    SKIP. ``unit_cycle`` forces (True), forbids (False) or randomly adds (None)
    a unit cycle ``S -> X1 -> S``. Duplicate rules are merged. Draws are
    rejected until the expectation matrix has spectral radius < max_radius.
    """
    alphabet = tuple(alphabet)
    names = ["S"] + [f"X{i}" for i in range(1, n_nonterminals)]
    count = len(names)
    leaves = list(alphabet) + ([SKIP] if skip else [])

    def leaf():
        return leaves[rng.integers(len(leaves))]

    def any_symbol():
        if rng.random() < 0.45:
            return names[rng.integers(count)]
        return leaf()

    for _ in range(max_tries):
        rhss: dict[str, list[tuple[str, ...]]] = {x: [] for x in names}
        for i, x in enumerate(names):  # productive base rule
            syms = []
            for _ in range(int(rng.integers(1, max_len + 1))):
                if i + 1 < count and rng.random() < 0.4:
                    syms.append(names[rng.integers(i + 1, count)])
                else:
                    syms.append(leaf())
            rhss[x].append(tuple(syms))
        for i in range(1, count):  # reachability
            parent = names[rng.integers(0, i)]
            shape = rng.integers(3)
            rhs = (names[i],) if shape == 0 else (names[i], leaf()) if shape == 1 else (
                leaf(), names[i])
            rhss[parent].append(rhs)
        for x in names:
            for _ in range(int(rng.integers(0, max_extra + 1))):
                kind = rng.integers(5)
                y = names[rng.integers(count)]
                if kind == 0:
                    rhs = (x, any_symbol())  # left recursive
                elif kind == 1:
                    rhs = (any_symbol(), x)  # right recursive
                elif kind == 2:
                    rhs = (y,)  # unit
                elif kind == 3:
                    rhs = tuple(any_symbol() for _ in range(int(rng.integers(1, max_len + 1))))
                else:
                    rhs = tuple(leaf() for _ in range(int(rng.integers(1, max_len + 1))))
                rhss[x].append(rhs)
        want_cycle = (rng.random() < 0.3) if unit_cycle is None else unit_cycle
        if want_cycle and count > 1:
            rhss["S"].append(("X1",))
            rhss["X1"].append(("S",))
        rules = []
        for x in names:
            unique = list(dict.fromkeys(rhss[x]))
            weights = rng.dirichlet([3.0] + [1.0] * (len(unique) - 1))
            for rhs, w in zip(unique, weights, strict=True):
                rules.append(Rule(x, rhs, float(w), len(rules) + 1, 1))
        grammar = Grammar(name, tuple(rules))
        if spectral_radius(expectation_matrix(grammar)) < max_radius:
            return grammar
    raise RuntimeError("no consistent grammar drawn; loosen the parameters")
