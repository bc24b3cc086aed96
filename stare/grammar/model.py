"""The grammar data model: rules, grammars and the matrices the parser needs.

A `Grammar` is plain data. Reading `.scfg` files and checking them lives in
`stare.grammar.reader`; turning a grammar into arrays for a given alphabet lives in
`stare.parsing.chart`. Symbols follow the thesis convention: names starting with an
upper-case letter are nonterminals, names starting with a lower-case letter are
terminals, and ``SKIP`` (alias ``NOISE``) is the wildcard terminal that stands
for any one terminal of the alphabet, each with probability 1/|alphabet|.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import csr_array, csr_matrix, issparse
from scipy.sparse.csgraph import connected_components

SKIP = "SKIP"
SKIP_ALIASES = frozenset({"SKIP", "NOISE"})
START = "S"


def is_nonterminal(symbol: str) -> bool:
    """True for nonterminal names (upper-case initial, not the wildcard)."""
    return symbol[:1].isupper() and symbol not in SKIP_ALIASES


def is_terminal(symbol: str) -> bool:
    """True for terminal names (lower-case initial). The wildcard is not one."""
    return symbol[:1].islower()


class GrammarError(ValueError):
    """A grammar that cannot be used, located in its source file.

    ``str(error)`` reads ``path:line:column: message`` so editors can jump to it.
    """

    def __init__(self, message: str, source: str = "<string>", line: int = 0, column: int = 0):
        self.message = message
        self.source = source
        self.line = line
        self.column = column
        where = source if line <= 0 else f"{source}:{line}:{max(column, 1)}"
        super().__init__(f"{where}: {message}")


class GrammarWarning(UserWarning):
    """Something legal but probably unintended (for example an unreachable rule)."""


@dataclass(frozen=True)
class Rule:
    """One production ``lhs -> rhs [prob]``; ``line``/``column`` locate it in its file."""

    lhs: str
    rhs: tuple[str, ...]
    prob: float
    line: int = 0
    column: int = 0

    def __str__(self) -> str:
        return f"{self.lhs} -> {' '.join(self.rhs)} [{self.prob:g}]"


@dataclass(frozen=True)
class Grammar:
    """A stochastic context-free grammar with start symbol ``S``.

    Rules keep their file order. ``name`` is the file stem for grammars read
    from files. The wildcard always appears in ``rhs`` under its canonical
    name ``SKIP``.
    """

    name: str
    rules: tuple[Rule, ...]
    source: str = "<string>"
    start: str = START
    _index: dict[str, tuple[int, ...]] = field(default=None, repr=False, compare=False)

    def __post_init__(self):
        index: dict[str, list[int]] = {}
        for i, rule in enumerate(self.rules):
            index.setdefault(rule.lhs, []).append(i)
        object.__setattr__(self, "_index", {k: tuple(v) for k, v in index.items()})

    @property
    def nonterminals(self) -> tuple[str, ...]:
        """Defined nonterminals: the start symbol first, then in order of definition."""
        names = [self.start] if self.start in self._index else []
        names += [n for n in self._index if n != self.start]
        return tuple(names)

    @property
    def terminals(self) -> tuple[str, ...]:
        """Terminals used in the rules (not the wildcard), in order of first use."""
        seen: dict[str, None] = {}
        for rule in self.rules:
            for sym in rule.rhs:
                if is_terminal(sym):
                    seen.setdefault(sym)
        return tuple(seen)

    @property
    def uses_skip(self) -> bool:
        return any(sym == SKIP for rule in self.rules for sym in rule.rhs)

    def rules_for(self, lhs: str) -> tuple[Rule, ...]:
        return tuple(self.rules[i] for i in self._index.get(lhs, ()))

    def __str__(self) -> str:
        return "\n".join(str(r) for r in self.rules)


def expectation_matrix(grammar: Grammar, *, sparse: bool = False) -> np.ndarray | csr_array:
    """M[X, Y] = expected number of Y's in one expansion of X (nonterminal order).

    The grammar is consistent (no probability lost to infinite derivations)
    when the spectral radius of M is at most 1. ``sparse``: as a `csr_array`,
    for large grammars (M has one entry per nonterminal use, n^2 cells dense).
    """
    nts = grammar.nonterminals
    pos = {n: i for i, n in enumerate(nts)}
    sums: dict[tuple[int, int], float] = {}
    for rule in grammar.rules:  # summed in rule order, as the dense matrix always was
        for sym in rule.rhs:
            if sym in pos:
                key = (pos[rule.lhs], pos[sym])
                sums[key] = sums.get(key, 0.0) + rule.prob
    n = len(nts)
    keys = np.array(list(sums), dtype=np.int64).reshape(-1, 2)
    vals = np.fromiter(sums.values(), dtype=float, count=len(sums))
    if sparse:
        return csr_array((vals, (keys[:, 0], keys[:, 1])), shape=(n, n))
    m = np.zeros((n, n))
    m[keys[:, 0], keys[:, 1]] = vals
    return m


def spectral_radius(matrix: np.ndarray | csr_array) -> float:
    """Largest absolute eigenvalue of a square non-negative matrix (0 for an empty one).

    The matrix is split into the blocks of its strongly connected components
    and the eigenvalues are taken block by block. The spectrum is the same, but
    a whole-matrix eigensolver can be off by about the square root of machine
    precision when several components share the eigenvalue 1 (a Jordan block),
    which is exactly the critical case that must come out as 1, not 1 + 1e-8.
    Each block of a non-negative matrix has a simple Perron root, which
    eigensolvers get right to rounding error. A sparse matrix is only made
    dense block by block.
    """
    if issparse(matrix):
        matrix = csr_array(matrix, dtype=float)
        pattern = csr_array(matrix != 0)
        diagonal = matrix.diagonal()
    else:
        matrix = np.asarray(matrix, dtype=float)
        pattern = csr_array(matrix != 0)
        diagonal = np.diagonal(matrix) if matrix.size else np.zeros(0)
    if matrix.shape[0] == 0:
        return 0.0
    count, labels = connected_components(pattern, directed=True, connection="strong")
    sizes = np.bincount(labels, minlength=count)
    # Singleton components are their diagonal entry; only the others need a solver.
    radius = float(np.max(np.abs(diagonal[sizes[labels] == 1]), initial=0.0))
    order = np.argsort(labels, kind="stable")
    for members in np.split(order, np.cumsum(sizes)[:-1]):
        if len(members) > 1:
            block = matrix[np.ix_(members, members)]
            block = block.toarray() if issparse(block) else block
            radius = max(radius, float(np.max(np.abs(np.linalg.eigvals(block)))))
    return radius


class _RuleArrays:
    """The rules as arrays, for evaluating the generating-function map f and its Jacobian.

    ``kids[r]`` lists the nonterminals in rule r's right-hand side (with
    repeats), padded with index ``n`` (a constant 1: terminals and padding
    multiply by one). Nonterminals that are used but never defined point at
    index ``n + 1``, a constant 0: they can never finish.
    """

    def __init__(self, grammar: Grammar):
        nts = grammar.nonterminals
        pos = {name: i for i, name in enumerate(nts)}
        self.n = n = len(nts)
        rules = grammar.rules
        children = [[pos.get(s, n + 1) for s in r.rhs if is_nonterminal(s)] for r in rules]
        width = max((len(c) for c in children), default=0)
        self.lhs = np.array([pos[r.lhs] for r in rules], dtype=np.intp)
        self.prob = np.array([r.prob for r in rules], dtype=float)
        self.kids = np.full((len(rules), width), n, dtype=np.intp)
        for i, c in enumerate(children):
            self.kids[i, : len(c)] = c

    def extend(self, q: np.ndarray) -> np.ndarray:
        return np.concatenate([q, [1.0, 0.0]])

    def f(self, q: np.ndarray) -> np.ndarray:
        """f(q)[X] = sum over rules of X of prob * product of q over its nonterminals."""
        terms = self.prob * self.extend(q)[self.kids].prod(axis=1)
        return np.bincount(self.lhs, weights=terms, minlength=self.n)

    def jacobian(self, q: np.ndarray) -> np.ndarray:
        """J[X, Y] = d f(q)[X] / d q[Y]."""
        values = self.extend(q)[self.kids]
        rows, width = values.shape
        # Product of all factors but the j-th, from prefix and suffix products
        # (no division, so zeros are fine).
        left = np.ones((rows, width + 1))
        right = np.ones((rows, width + 1))
        left[:, 1:] = np.cumprod(values, axis=1)
        right[:, :-1] = np.cumprod(values[:, ::-1], axis=1)[:, ::-1]
        others = left[:, :-1] * right[:, 1:]
        jac = np.zeros((self.n, self.n + 2))
        np.add.at(jac, (np.broadcast_to(self.lhs[:, None], self.kids.shape), self.kids),
                  self.prob[:, None] * others)
        return jac[:, : self.n]

    def productive(self) -> np.ndarray:
        """Boolean mask of the nonterminals that can derive a finite string."""
        done = np.zeros(self.n + 2, dtype=bool)
        done[self.n] = True
        for _ in range(self.n + 1):
            finishing = done[self.kids].all(axis=1)
            new = done.copy()
            new[: self.n] = np.bincount(self.lhs[finishing], minlength=self.n) > 0
            new[self.n] = True
            if np.array_equal(new, done):
                break
            done = new
        return done[: self.n]


def termination_probabilities(grammar: Grammar, iterations: int = 100_000) -> np.ndarray:
    """Probability that each nonterminal's derivation ends (is finite).

    This is the least fixed point q = f(q) of the generating-function map
    (f(q)[X] = sum over X's rules of prob times the product of q over the
    rule's nonterminals), in nonterminal order. It is 1 for every nonterminal
    of a consistent grammar and tells how much mass an inconsistent one loses.
    Nonterminals that cannot derive any finite string get 0, as do symbols
    used without being defined. ``iterations`` bounds the number of numerical
    steps spent on each group of mutually recursive nonterminals.

    The nonterminals are solved one strongly connected component at a time,
    callees first (the decomposed method of Etessami and Yannakakis). A
    component for which q = 1 is a fixed point with Jacobian spectral radius
    at most 1 terminates with probability exactly 1 (the branching-process
    criterion); this is checked first because numerically a critical
    component only gets to about 1e-8 of the answer, and a critical component
    that depends on another one only to about 1e-4. Other components use
    Newton's method from zero, which increases monotonically to the least
    fixed point once non-productive nonterminals are removed (Esparza, Kiefer
    and Luttenberger), with plain fixed-point iteration as a fallback.
    """
    arrays = _RuleArrays(grammar)
    n = arrays.n
    q = np.zeros(n)
    if n == 0:
        return q
    live = np.flatnonzero(arrays.productive())
    calls = np.zeros((n, n + 2), dtype=bool)
    calls[np.broadcast_to(arrays.lhs[:, None], arrays.kids.shape), arrays.kids] = True
    calls = calls[np.ix_(live, live)]
    count, labels = connected_components(csr_matrix(calls), directed=True, connection="strong")
    # Callees first: repeatedly take the components whose callees are all solved.
    pending = list(range(count))
    solved = np.zeros(count, dtype=bool)
    with np.errstate(all="ignore"):
        while pending:
            for component in pending:
                local = labels == component
                callees = labels[calls[local].any(axis=0)]
                if solved[callees[callees != component]].all():
                    break
            pending.remove(component)
            solved[component] = True
            members = live[local]
            q[members] = _solve_component(arrays, q, members, iterations)
    return q


def _solve_component(arrays: _RuleArrays, q: np.ndarray, members: np.ndarray,
                     iterations: int) -> np.ndarray:
    """Least fixed point for one component's nonterminals, the others held at ``q``."""
    ones = q.copy()
    ones[members] = 1.0
    jacobian = arrays.jacobian(ones)[np.ix_(members, members)]
    if (np.max(np.abs(arrays.f(ones)[members] - 1.0)) <= 1e-12
            and spectral_radius(jacobian) <= 1.0 + 1e-12):
        return np.ones(len(members))
    q = q.copy()
    q[members] = 0.0
    identity = np.eye(len(members))
    steps = 0
    while steps < min(iterations, 200):
        steps += 1
        residual = arrays.f(q)[members] - q[members]
        system = identity - arrays.jacobian(q)[np.ix_(members, members)]
        try:
            delta = np.linalg.solve(system, residual)
        except np.linalg.LinAlgError:
            break
        if not np.all(np.isfinite(delta)):
            break
        # The exact iterates increase towards the fixed point and never pass
        # it; clipping keeps rounding from breaking that.
        new = np.clip(q[members] + delta, q[members], 1.0)
        change = np.max(new - q[members])
        q[members] = new
        if change < 1e-15:
            return q[members]
    # Fallback: plain iteration, which converges from any point below the least
    # fixed point, such as the Newton iterate reached so far.
    while steps < iterations:
        steps += 1
        new = np.minimum(arrays.f(q)[members], 1.0)
        change = np.max(np.abs(new - q[members]))
        q[members] = new
        if change < 1e-15:
            break
    return q[members]
