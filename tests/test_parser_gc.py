"""Dropping dead waiting states and columns (stare.parsing.chart.collect) changes no number.

Collection only runs once 64 columns are live, so the short exact tests never
reach it; here long inputs are parsed with and without it and every output of
every step must be bit-for-bit the same, while the store shrinks.
"""

import numpy as np
import pytest
from reference import random_grammar, random_likelihoods

import stare.parsing.chart as chart
from stare.grammar.reader import load_grammar
from stare.parsing.earley import EarleyParser

ALPHABET = ("a", "b", "c")


def _outputs(grammar, alphabet, lik, monkeypatch, collect, **kw):
    with monkeypatch.context() as m:
        if not collect:
            m.setattr(chart, "collect", lambda g, c: c.replace(gc_at=10**12))
        parser = EarleyParser(grammar, alphabet, **kw)
        out = []
        for row in lik:
            parser.step(row)
            nxt, end = parser.next_symbol_distribution()
            out.append((parser.prefix_log_likelihood, parser.sentence_log_likelihood(),
                        tuple(nxt), end))
        return out, parser._chart.n_store


def test_collection_is_exact_on_random_grammars(monkeypatch):
    rng = np.random.default_rng(9)
    for _ in range(12):
        g = random_grammar(rng, int(rng.integers(2, 5)), ALPHABET)
        lik = random_likelihoods(rng, 120, len(ALPHABET))
        with_gc, _ = _outputs(g, ALPHABET, lik, monkeypatch, True, prune=0)
        without, _ = _outputs(g, ALPHABET, lik, monkeypatch, False, prune=0)
        assert with_gc == without, str(g)


@pytest.mark.parametrize("kw", [dict(prune=1e-12), dict(prune=1e-12, max_states=32)])
def test_collection_is_exact_and_shrinks_the_store_on_virat(monkeypatch, kw):
    alphabet = ("getout", "open", "unload", "load", "close", "getin", "wander")
    g = load_grammar("pipelines/virat/grammars-thesis/delivery.scfg")
    rng = np.random.default_rng(4)
    truth = np.repeat(np.arange(len(alphabet)), 40)
    lik = np.clip(rng.normal(0.15, 0.1, (len(truth), len(alphabet))), 0.01, 1.0)
    lik[np.arange(len(truth)), truth] = np.clip(rng.normal(0.85, 0.1, len(truth)), 0.01, 1.0)
    lik[::7] = 1.0  # missing observations
    with_gc, store_gc = _outputs(g, alphabet, lik, monkeypatch, True, **kw)
    without, store_all = _outputs(g, alphabet, lik, monkeypatch, False, **kw)
    assert with_gc == without
    assert store_gc < store_all / 4


def test_bit_set_marks_equal_array_marks():
    """The two ways of marking what can still complete (bit sets for small columns, arrays
    for wide ones) give the same marks on every chart, random grammars with right
    recursion and unit cycles and a shipped grammar with blocks included."""
    from stare.grammar.compiled import CompiledGrammar
    from stare.parsing.collect import _marks_arrays, _marks_bits

    rng = np.random.default_rng(17)
    cases = [(random_grammar(rng, int(rng.integers(2, 6)), ALPHABET), ALPHABET)
             for _ in range(10)]
    virat = ("getout", "open", "unload", "load", "close", "getin", "wander")
    cases.append((load_grammar("pipelines/virat/grammars/delivery.scfg"), virat))
    checked = 0
    for g, alphabet in cases:
        parser = EarleyParser(g, alphabet, prune=0)
        compiled = parser.compiled
        assert isinstance(compiled, CompiledGrammar)
        for row in random_likelihoods(rng, 40, len(alphabet)):
            parser.step(row)
            c = parser._chart
            if c.n_live == 0:  # an impossible input: nothing left to collect
                break
            jumped = np.zeros((c.n_live, compiled.n_nonterminals), dtype=bool)
            li = c.li.data[: c.n_leo]
            jumped[li[:, 0], li[:, 1]] = True
            can_a, live_a = _marks_arrays(compiled, c, jumped)
            can_b, live_b = _marks_bits(compiled, c)
            assert np.array_equal(can_a, can_b) and np.array_equal(live_a, live_b), str(g)
            checked += int((~live_a).sum())
    assert checked > 0  # some stored states were really dead
