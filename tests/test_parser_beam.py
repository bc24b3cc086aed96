"""The parser's beam: pruning and max_states bound the exact parse from below and cap states."""

import math

import numpy as np
import pytest
from parser_helpers import GRAMMAR_DIR, NEG_INF, VIRAT_ALPHABET, feed, random_case

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import load_grammar, parse_grammar
from stare.parsing.earley import EarleyParser


# --------------------------------------------------------------------- invariants
@pytest.mark.parametrize("prune, max_states", [(1e-12, None), (1e-6, None), (0.0, 3),
                                               (1e-3, 1)])
def test_pruning_keeps_the_distribution_normalised_and_bounds_below(prune, max_states):
    """With a beam the next-symbol distribution still sums to one and the prefix
    likelihood never exceeds the exact one (pruning only removes derivations)."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        grammar, alphabet, L = random_case(rng)
        exact = EarleyParser(grammar, alphabet, prune=0.0)
        beam = EarleyParser(grammar, alphabet, prune=prune, max_states=max_states)
        for row in L:
            ex, be = feed(exact, row), feed(beam, row)
            assert be == NEG_INF or be <= ex + 1e-12 * max(1.0, abs(ex))
            nxt, end = beam.next_symbol_distribution()
            if math.isfinite(be):
                assert math.fsum(nxt) + end == pytest.approx(1.0, abs=1e-12)


# --------------------------------------------------------------------- the state cap
@pytest.mark.parametrize("cap", [1, 4])
def test_max_states_caps_origins_per_dotted_rule(cap):
    """max_states keeps at most that many origins per dotted rule and per block, so a
    column holds at most cap x (dotted rules + blocks) states however long the input,
    while without a cap the column grows with the input."""
    compiled = CompiledGrammar(load_grammar(GRAMMAR_DIR / "delivery.scfg"), VIRAT_ALPHABET)
    capped = EarleyParser(compiled, prune=0.0, max_states=cap)
    free = EarleyParser(compiled, prune=0.0)
    rng = np.random.default_rng(0)
    bound = cap * (compiled.n_dots + compiled.n_blocks)
    most = most_free = 0
    for row in np.clip(rng.normal(0.15, 0.1, (100, 7)), 0.01, 1.0):
        capped.step(row)
        free.step(row)
        most, most_free = max(most, capped.n_states), max(most_free, free.n_states)
        assert capped.prefix_log_likelihood <= free.prefix_log_likelihood + 1e-9
    assert most <= bound
    assert most_free > bound



# --------------------------------------------------------------------- recovery
def test_the_beam_keeps_a_hypothesis_that_wins_later():
    """The beam keeps an unlikely hypothesis that later observations favour.

    ``B`` explains a run of x at 0.9 a step, ``A`` at 0.5, so after 60 x the
    ``A`` hypothesis is e^-35 below ``B`` (under a beam of 1e-12 = e^-27.6 of
    the column's best), but only ``A`` can read the final z. The beam of the
    column's best alone dropped ``A`` and found the input impossible (-inf);
    keeping each dotted rule's best keeps ``A``'s states (no state of ``B``
    shares their dotted rules), so the parse agrees with exact parsing.
    """
    grammar = parse_grammar("""
        S -> A [0.5] | B [0.5]
        A -> x A [0.5] | z [0.5]
        B -> x B [0.9] | x [0.1]
        """, "recover")
    rows = [[1.0, 0.0]] * 60 + [[0.0, 1.0]]
    exact = EarleyParser(grammar, ("x", "z"), prune=0.0)
    beam = EarleyParser(grammar, ("x", "z"))
    for row in rows:
        ex, be = exact.step(row), beam.step(row)
        assert be == pytest.approx(ex, rel=1e-12, abs=1e-12)
    assert math.isfinite(beam.prefix_log_likelihood)
    assert beam.sentence_log_likelihood() == pytest.approx(exact.sentence_log_likelihood(),
                                                           rel=1e-12)


def test_group_prune_bounds_members_by_their_own_groups_best():
    from stare.parsing.beam import beam_masks

    # Two dotted rules: rule 0's members span 1 .. 1e-9 of its best, rule 1 holds one
    # state far below the column's best (kept: its group's best).
    d = np.array([0, 0, 0, 0, 1])
    a = np.array([1.0, 1e-3, 1e-7, 1e-9, 1e-20])
    b_b = np.array([0, 0, 0])
    b_log_a = np.log(np.array([1e-2, 1e-5, 1e-10]))
    keep, b_keep = beam_masks(d, a, b_b, b_log_a, 2, 1, 1e-12, None)
    assert keep is None and b_keep is None  # all within 1e-12 of the column's best
    keep, b_keep = beam_masks(d, a, b_b, b_log_a, 2, 1, 1e-12, None, group_prune=1e-6)
    assert keep.tolist() == [True, True, False, False, True]
    assert b_keep.tolist() == [True, True, False]
