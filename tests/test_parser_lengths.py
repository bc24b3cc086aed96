"""The chart's block length probabilities (stare.parsing.lengths) are the tables' own."""

import numpy as np

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import parse_grammar
from stare.parsing.lengths import log_pmf, log_surv

MIXED = parse_grammar(
    """
    S -> G C [1.0]
    G -> a G [0.6] | b G [0.2] | a [0.15] | b [0.05]
    C -> C C [0.5] | a [0.3] | SKIP [0.2]
    """, "mixed")


def test_closed_form_equals_the_tables_bit_for_bit():
    g = CompiledGrammar(MIXED, ("a", "b"))
    assert sorted(g.block_geometric.tolist()) == [False, True]
    rng = np.random.default_rng(0)
    b = rng.integers(0, g.n_blocks, 500)
    m = rng.integers(0, 3000, 500)
    g.lengths.ensure(int(m.max()))
    assert np.array_equal(log_surv(g, b, m), g.lengths.log_surv[b, m])
    assert np.array_equal(log_pmf(g, b, m), g.lengths.log_pmf[b, m])


def test_geometric_blocks_grow_no_table():
    g = CompiledGrammar(parse_grammar("S -> a S [0.9] | a [0.1]", "geo"), ("a",))
    size = g.lengths.size
    m = np.array([10**6, 5, 0])
    assert log_surv(g, np.zeros(3, dtype=np.int64), m)[0] == 10**6 * np.log(0.9)
    assert g.lengths.size == size
