"""Merged origins (stare.parsing.classes) change no number.

Random grammars of sequences of actions of several lengths (where one dotted
rule holds many origins whose futures are proportional), with unit rules, unit
cycles and right recursion, are parsed exactly and compared with the reference
DPs; the thesis Delivery grammar on a noisy input is compared step by step with
the default chart, which does not merge (merging is opt-in: ``merge_origins``).
"""

import numpy as np
import pytest
from parser_helpers import THESIS_DIR, check_against_reference
from reference import g, random_likelihoods

import stare.parsing.chart as chart
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import SKIP, expectation_matrix, spectral_radius
from stare.grammar.reader import load_grammar
from stare.parsing.earley import EarleyParser

ALPHABET = ("a", "b")
_SEQUENCES = {
    "S": [("P", "Q"), ("P", "Q", "R"), ("Q", "R"), ("P", "S"), ("R",)],
    "P": [("a",), ("P", "a"), ("a", "P"), (SKIP,), ("P", "P")],
    "Q": [("b",), ("Q", "b"), ("P", "Q"), ("R",), ("b", "Q")],
    "R": [("a",), ("b", "R"), ("R", "a"), ("Q",), (SKIP, "R")],
}


def sequence_grammar(rng):
    while True:
        lines = []
        for x, rhss in _SEQUENCES.items():
            keep = [rhss[0]] + [r for r in rhss[1:] if rng.random() < 0.5]
            for rhs, w in zip(keep, rng.dirichlet([2.0] + [1.0] * (len(keep) - 1)), strict=True):
                lines.append(f"{x} -> {' '.join(rhs)} {float(w)!r}")
        grammar = g(*lines, name="seq")
        if spectral_radius(expectation_matrix(grammar)) < 0.95:
            return grammar


def _counting(monkeypatch):
    """Count the states that merging removes."""
    merged = [0]
    real = chart.merge_origins

    def wrapper(g, c, k, *rest):
        out = real(g, c, k, *rest)
        merged[0] += len(k) - len(out[0])
        return out

    monkeypatch.setattr(chart, "merge_origins", wrapper)
    return merged


def test_merged_origins_equal_the_reference(monkeypatch):
    merged = _counting(monkeypatch)
    rng = np.random.default_rng(1616)
    hit = 0
    for _ in range(40):
        grammar = sequence_grammar(rng)
        before = merged[0]
        lik = random_likelihoods(rng, int(rng.integers(4, 9)), 2, zero_prob=0.05)
        check_against_reference(grammar, ALPHABET, lik, merge_origins=True)
        hit += merged[0] > before
    assert hit >= 10, hit


def test_merging_is_off_by_default(monkeypatch):
    """Without ``merge_origins`` no state is merged (the default chart is main's)."""
    merged = _counting(monkeypatch)
    calls = [0]
    real = chart.merge_origins

    def counted(*args):
        calls[0] += 1
        return real(*args)

    monkeypatch.setattr(chart, "merge_origins", counted)
    rng = np.random.default_rng(1616)
    for _ in range(10):
        grammar = sequence_grammar(rng)
        check_against_reference(grammar, ALPHABET, random_likelihoods(rng, 6, 2))
    assert calls[0] == 0 and merged[0] == 0
    with pytest.raises(ValueError, match="merge_origins"):
        EarleyParser(grammar, ALPHABET, merge_origins="yes")


def _outputs(compiled, obs, **kw):
    parser = EarleyParser(compiled, keep_history=False, **kw)
    out, stored = [], 0
    for row in obs:
        parser.step(row)
        nxt, end = parser.next_symbol_distribution()
        out.append((parser.prefix_log_likelihood, parser.sentence_log_likelihood(), *nxt, end))
        stored = max(stored, parser._chart.n_store)
    return np.array(out), stored


def test_thesis_delivery_equals_the_unmerged_chart():
    """120 noisy steps of a Delivery, parsed exactly: every output of every step equals
    the unmerged chart's, which stores several times more states. With the default beam
    (which keeps other states once merged sums are larger) it stays as close to exact."""
    alphabet = ("getout", "open", "unload", "load", "close", "getin", "wander")
    rng = np.random.default_rng(3)
    truth = [6] * 20 + [0] * 30 + [1] * 10 + [2] * 30 + [4] * 10 + [5] * 20
    obs = np.clip(rng.normal(0.15, 0.1, (len(truth), len(alphabet))), 0.01, 1.0)
    obs[np.arange(len(truth)), truth] = np.clip(rng.normal(0.85, 0.1, len(truth)), 0.01, 1.0)
    compiled = CompiledGrammar(load_grammar(THESIS_DIR / "delivery.scfg"), alphabet)
    merged, n_merged = _outputs(compiled, obs, prune=0.0, merge_origins=True)
    literal, n_literal = _outputs(compiled, obs, prune=0.0)
    finite = np.isfinite(literal)
    assert (np.isfinite(merged) == finite).all()
    np.testing.assert_allclose(merged[finite], literal[finite], rtol=1e-9, atol=1e-300)
    assert 3 * n_merged < n_literal, (n_merged, n_literal)
    beam, _ = _outputs(compiled, obs, merge_origins=True)
    np.testing.assert_allclose(beam[:, 0], literal[:, 0], rtol=1e-9)
