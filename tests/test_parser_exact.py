"""Exactness of the Earley parser against the slow reference DPs and brute sums."""


import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from parser_helpers import (
    GRAMMAR_DIR,
    THESIS_DIR,
    VIRAT_ALPHABET,
    VIRAT_NAMES,
    check_against_reference,
    check_step_invariants,
    random_case,
)
from reference import g, prefix, random_grammar, random_likelihoods

from stare.grammar.model import SKIP, expectation_matrix, is_nonterminal, spectral_radius
from stare.grammar.reader import load_grammar
from stare.parsing.earley import EarleyParser


def features(grammar) -> set[str]:
    """Which of the hard cases a grammar has."""
    out = set()
    units = set()
    for rule in grammar.rules:
        x, rhs = rule.lhs, rule.rhs
        if len(rhs) > 1 and rhs[0] == x:
            out.add("left")
        if len(rhs) > 1 and rhs[-1] == x:
            out.add("right")
        if len(rhs) == 1 and is_nonterminal(rhs[0]):
            units.add((x, rhs[0]))
        if SKIP in rhs:
            out.add("skip")
    if units:
        out.add("unit")
    closure = set(units)
    while True:
        more = {(a, d) for a, b in closure for c, d in units if b == c} - closure
        if not more:
            break
        closure |= more
    if any(a == b for a, b in closure):
        out.add("cycle")
    return out


def block_grammar(rng, alphabet):
    """A random grammar of action blocks ``B -> B B [p] | leaves``, like the VIRAT ones.

    S is one to three alternatives, each a sequence of blocks (sometimes with a
    terminal). Block recursion probabilities include the critical 0.5; a block
    sometimes also has a unit rule to another block or a right-recursive rule,
    so that not every block has the pure shape. Draws that would be
    supercritical (inconsistent) are rejected.
    """
    while True:
        grammar = _draw_block_grammar(rng, alphabet)
        if spectral_radius(expectation_matrix(grammar)) <= 1.0 + 1e-12:
            return grammar


def _draw_block_grammar(rng, alphabet):
    n_blocks = int(rng.integers(1, 4))
    blocks = [f"B{i}" for i in range(n_blocks)]
    leaves = [*alphabet, SKIP]
    lines = []
    alts = set()
    for _ in range(int(rng.integers(1, 4))):
        seq = [blocks[int(rng.integers(n_blocks))] for _ in range(int(rng.integers(1, 4)))]
        if rng.random() < 0.2:
            seq.insert(int(rng.integers(len(seq) + 1)), alphabet[int(rng.integers(len(alphabet)))])
        alts.add(tuple(seq))
    alts = sorted(alts)
    for rhs, w in zip(alts, rng.dirichlet([1.0] * len(alts)), strict=True):
        lines.append(f"S -> {' '.join(rhs)} {float(w)!r}")
    for i, b in enumerate(blocks):
        p = 0.5 if rng.random() < 0.5 else float(rng.uniform(0.05, 0.5))
        rhss = [(b, b)]
        picks = rng.permutation(len(leaves))[: int(rng.integers(1, len(leaves) + 1))]
        rhss += [(leaves[j],) for j in picks]
        if i + 1 < n_blocks and rng.random() < 0.3:
            rhss.append((blocks[i + 1],))  # unit rule into a later block
        if p < 0.5 and rng.random() < 0.3:
            rhss.append((leaves[int(rng.integers(len(leaves)))], b))  # right recursion
        rest = (1.0 - p) * rng.dirichlet([1.0] * (len(rhss) - 1))
        for rhs, w in zip(rhss, [p, *rest], strict=True):
            lines.append(f"{b} -> {' '.join(rhs)} {float(w)!r}")
    return g(*lines, name="blocks")


# --------------------------------------------------------------------- exactness
def test_random_grammars_equal_the_reference():
    """~200 seeded random grammars, soft input with zeros and missing rows, prune=0."""
    rng = np.random.default_rng(20261213)
    seen = dict.fromkeys(["left", "right", "unit", "cycle", "skip"], 0)
    brute_cases = impossible = 0
    for _ in range(200):
        grammar, alphabet, L = random_case(rng)
        for name in features(grammar):
            seen[name] += 1
        brute = len(alphabet) ** len(L) <= 32
        brute_cases += brute
        check_against_reference(grammar, alphabet, L, brute=brute)
        impossible += prefix(grammar, alphabet, L) == 0.0
    assert all(count >= 15 for count in seen.values()), seen
    assert brute_cases >= 50 and impossible >= 5, (brute_cases, impossible)


@given(seed=st.integers(0, 2**32 - 1), n_nonterminals=st.integers(1, 5),
       k=st.integers(1, 3), n=st.integers(1, 6), skip=st.booleans(),
       cycle=st.sampled_from([None, True, False]), max_len=st.integers(1, 4),
       zeros=st.sampled_from([0.0, 0.2, 0.5]))
def test_random_grammars_equal_the_reference_hypothesis(seed, n_nonterminals, k, n, skip,
                                                         cycle, max_len, zeros):
    rng = np.random.default_rng(seed)
    alphabet = ("a", "b", "c")[:k]
    grammar = random_grammar(rng, n_nonterminals, alphabet, max_len=max_len, skip=skip,
                             unit_cycle=cycle)
    L = random_likelihoods(rng, n, k, zero_prob=zeros, missing_prob=0.2)
    check_against_reference(grammar, alphabet, L, brute=k**n <= 16)


def test_block_grammars_equal_the_reference():
    """Action-block grammars (X -> X X | leaves), including critical blocks (p = 0.5)."""
    rng = np.random.default_rng(77)
    critical = 0
    for i in range(60):
        alphabet = ("a", "b", "c")[: 1 + i % 3]
        grammar = block_grammar(rng, alphabet)
        critical += any(r.rhs == (r.lhs, r.lhs) and r.prob == 0.5 for r in grammar.rules)
        L = random_likelihoods(rng, int(rng.integers(1, 7)), len(alphabet), zero_prob=0.1)
        check_against_reference(grammar, alphabet, L, brute=len(alphabet) ** len(L) <= 27)
    assert critical >= 15


@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 3), n=st.integers(1, 7))
def test_block_grammars_equal_the_reference_hypothesis(seed, k, n):
    rng = np.random.default_rng(seed)
    alphabet = ("a", "b", "c")[:k]
    grammar = block_grammar(rng, alphabet)
    check_against_reference(grammar, alphabet, random_likelihoods(rng, n, k))


@pytest.mark.parametrize("directory", [GRAMMAR_DIR, THESIS_DIR], ids=["shipped", "thesis"])
@pytest.mark.parametrize("name", VIRAT_NAMES)
def test_virat_grammars_equal_the_reference_on_short_inputs(name, directory):
    grammar = load_grammar(directory / f"{name}.scfg")
    rng = np.random.default_rng(len(name))
    L = np.clip(rng.normal(0.3, 0.3, (7, len(VIRAT_ALPHABET))), 0.0, 1.0)
    check_against_reference(grammar, VIRAT_ALPHABET, L)


@pytest.mark.parametrize("directory", [GRAMMAR_DIR, THESIS_DIR], ids=["shipped", "thesis"])
@pytest.mark.parametrize("name", VIRAT_NAMES)
@pytest.mark.parametrize("prune, tol", [(0.0, 1e-12), (1e-12, 1e-9)])
def test_virat_scanned_mass_identity(name, prune, tol, directory):
    """Exact charts satisfy the identity to rounding. With a beam the distribution is
    renormalised over the states kept, so the identity is off by log(kept mass), at
    most about prune x (states in the column): 1e-12 x ~1000 states."""
    grammar = load_grammar(directory / f"{name}.scfg")
    rng = np.random.default_rng(3)
    parser = EarleyParser(grammar, VIRAT_ALPHABET, prune=prune)
    for _ in range(60):
        row = np.clip(rng.normal(0.15, 0.1, len(VIRAT_ALPHABET)), 0.01, 1.0)
        row[rng.integers(len(row))] = np.clip(rng.normal(0.85, 0.1), 0.01, 1.0)
        before, before_next = parser.prefix_log_likelihood, parser.next_symbol_distribution()[0]
        parser.step(row)
        check_step_invariants(parser, before, before_next, row, tol=tol)

