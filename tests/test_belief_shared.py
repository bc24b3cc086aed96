"""Shared stepping: beliefs in one state step once (stare.belief.shared), never-observed
parsers walk one chain of charts (stare.parsing.earley); the numbers are each belief's own."""

from __future__ import annotations

import numpy as np

from stare.belief import ActivityBelief
from stare.belief.shared import step_shared
from stare.grammar.compiled import CompiledGrammar
from stare.parsing.earley import EarleyParser
from tests.test_belief import ALPHABET, GRAMMARS

COMPILED = [CompiledGrammar(g, ALPHABET) for g in GRAMMARS]
CONFUSION = np.array([[0.8, 0.1, 0.1], [0.1, 0.8, 0.1], [0.1, 0.1, 0.8]])


def _same(a, b) -> None:
    assert a.t == b.t and a.observed == b.observed
    assert a.prefix_log_likelihood == b.prefix_log_likelihood
    assert np.array_equal(a.posterior, b.posterior)
    assert np.array_equal(a.next_symbol, b.next_symbol)
    assert a.mutual_information_bits == b.mutual_information_bits
    assert a.phase_information_bits == b.phase_information_bits


def test_step_shared_matches_stepping_each_belief():
    # Five tracks over 8 steps: some observed now and then, two with the same
    # observation at the same step, two started late; the rest never observed.
    obs = {(1, 2): [0.9, 0.2, 0.1], (3, 2): [0.2, 0.8, 0.3], (4, 2): [0.2, 0.8, 0.3],
           (2, 5): [0.1, 0.9, 0.4], (0, 6): [0.5, 0.5, 0.5]}
    starts = [0, 0, 0, 2, 2]
    make = lambda: ActivityBelief(COMPILED, ALPHABET, confusion=CONFUSION)  # noqa: E731
    shared = [make() for _ in starts]
    alone = [make() for _ in starts]
    for t in range(8):
        live = [i for i, s in enumerate(starts) if s <= t]
        liks = [obs.get((i, t)) for i in live]
        states = step_shared([shared[i] for i in live], liks)
        for i, lik, state in zip(live, liks, states, strict=True):
            _same(state, alone[i].step(lik))
    for a, b in zip(shared, alone, strict=True):
        fa, fb = a.final(), b.final()
        assert fa == fb


def test_step_shared_applies_finish_once_per_group():
    beliefs = [ActivityBelief(COMPILED, ALPHABET) for _ in range(4)]
    calls = []
    step_shared(beliefs, [None, None, [0.9, 0.2, 0.1], None],
                lambda b, s: calls.append(b) or s)
    assert len(calls) == 2


def test_never_observed_parsers_share_one_chain():
    g = COMPILED[2]
    early, late = EarleyParser(g), EarleyParser(g)
    ones = EarleyParser(g)  # explicit all-ones vectors: the same numbers, not the chain
    for t in range(6):
        early.step(None)
        ones.step(np.ones(len(ALPHABET)))
        if t >= 2:
            late.step(None)
    for _ in range(2):
        late.step(None)
    assert late.n_steps == early.n_steps and late._chart is early._chart
    assert early.prefix_log_likelihood == ones.prefix_log_likelihood
    assert np.array_equal(early.next_symbol_distribution()[0],
                          ones.next_symbol_distribution()[0])
    assert early.viterbi() is late.viterbi()  # the all-missing parse is computed once
    ev, ov = early.viterbi(), ones.viterbi()
    assert (ev.log_probability, ev.symbols) == (ov.log_probability, ov.symbols)
    early.step([0.9, 0.2, 0.1])
    late.step(None)
    assert late._chart is not early._chart and late.state_key() != early.state_key()


def test_past_the_chain_parsers_step_on_their_own(monkeypatch):
    from stare.parsing import earley

    monkeypatch.setattr(earley, "_CHAIN_CAP", 3)
    g = COMPILED[0]
    chained, ones = EarleyParser(g, prune=1e-9), EarleyParser(g, prune=1e-9)
    for _ in range(6):
        assert chained.step(None) == ones.step(np.ones(len(ALPHABET)))
    assert earley._missing_chain(g, chained._beam)[3] is not chained._chart
    ev, ov = chained.viterbi(), ones.viterbi()
    assert (ev.log_probability, ev.symbols) == (ov.log_probability, ov.symbols)
