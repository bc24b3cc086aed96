"""Grammars for the tests: written out line by line (`g`), or drawn at random
(`random_grammar`).
"""

from __future__ import annotations

from stare.grammar.model import (
    SKIP,
    Grammar,
    Rule,
    expectation_matrix,
    spectral_radius,
)


def g(*lines: str, name: str = "test") -> Grammar:
    """A grammar from lines ``"X -> a B c 0.3"`` (probability last), for tests."""
    rules = []
    for number, text in enumerate(lines, 1):
        lhs, rhs = text.split("->")
        *syms, prob = rhs.split()
        rules.append(Rule(lhs.strip(), tuple(syms), float(prob), number, 1))
    return Grammar(name, tuple(rules))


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
