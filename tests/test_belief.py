"""ActivityBelief: closed-form posterior, expected entropy and MI against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from belief_helpers import (
    ALPHABET,
    CONFUSION,
    G_AB,
    GRAMMARS,
    OBS,
    brute_force,
    grammar,
)
from hypothesis import given
from hypothesis import strategies as st

from stare.belief import ActivityBelief, BeliefError, entropy_bits
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar
from stare.parsing.earley import EarleyParser


@pytest.mark.parametrize("confusion", [None, CONFUSION], ids=["identity", "confusion"])
@pytest.mark.parametrize("prune", [0.0, 1e-12])
def test_closed_form_matches_forked_parsers(confusion, prune):
    belief = ActivityBelief(GRAMMARS, ALPHABET, confusion=confusion, prune=prune,
                            priors={"ab": 0.5, "ba": 0.3, "cyc": 0.2})
    mi = []
    for t, obs in enumerate([*OBS, "stop"]):
        s = belief.state()
        mi.append(s.mutual_information_bits)
        assert s.t == t
        ref = brute_force(belief)
        assert s.expected_entropy_bits == pytest.approx(ref["expected"], abs=1e-9)
        assert s.continuing_entropy_bits == pytest.approx(ref["h_cont"], abs=1e-9)
        assert s.mutual_information_bits == pytest.approx(ref["mi"], abs=1e-9)
        np.testing.assert_allclose(s.next_symbol, ref["predictive"], atol=1e-9)
        # The report predictive's normaliser is P(cont | o) = sum_E P(E | o)(1 - end_E).
        ends = np.array([s.end_probability[n] for n in s.grammars])
        assert ref["p_continue"] == pytest.approx(float(s.posterior @ (1 - ends)), abs=1e-9)
        if obs != "stop":
            belief.step(obs)
    assert max(mi) > 0.05  # the check was not vacuous


def test_mi_uses_the_entropy_given_that_the_string_continues():
    # "one" must end after one symbol; "many" goes on. After one 'a', only
    # "many" can produce a next observation, so the next observation cannot
    # tell them apart any more: MI = 0 although H(E | o) > 0.
    one = grammar("one", "S -> a 1.0")
    many = grammar("many", "S -> a T 0.5", "S -> a 0.5", "T -> b 0.5", "T -> c 0.5")
    belief = ActivityBelief([one, many], ("a", "b", "c"))
    s = belief.step([1.0, 0.0, 0.0])
    assert s.end_probability == {"one": 1.0, "many": 0.5}
    assert s.posterior_by_name["one"] == pytest.approx(0.5)
    assert s.entropy_bits == pytest.approx(1.0)
    assert s.continuing_entropy_bits == pytest.approx(0.0, abs=1e-12)
    assert s.mutual_information_bits == pytest.approx(0.0, abs=1e-12)
    # "one" predicts nothing, so the mixture predictive is "many"'s alone.
    np.testing.assert_allclose(s.next_symbol, [0.0, 0.5, 0.5])
    ref = brute_force(belief)
    assert s.expected_entropy_bits == pytest.approx(ref["expected"], abs=1e-12)


def test_all_grammars_must_end_now():
    g1 = grammar("g1", "S -> a 1.0")
    g2 = grammar("g2", "S -> a 0.5", "S -> b 0.5")
    s = ActivityBelief([g1, g2], ("a", "b")).step([1.0, 0.5])
    assert s.posterior_by_name == pytest.approx({"g1": 4 / 7, "g2": 3 / 7})
    assert not s.next_symbol.any() and s.most_likely_next is None
    assert s.mutual_information_bits == 0.0
    assert s.expected_entropy_bits == s.continuing_entropy_bits == s.entropy_bits


def test_impossible_grammar_gets_zero_and_all_impossible_falls_back_to_prior():
    belief = ActivityBelief([grammar("x", "S -> a 1.0"), grammar("y", "S -> b S 0.5",
                                                                 "S -> b 0.5")],
                            ("a", "b", "c"), priors={"x": 0.4, "y": 0.6})
    s = belief.step([0.0, 1.0, 0.0])
    assert s.prefix_log_likelihood["x"] == -math.inf
    assert s.posterior_by_name == {"x": 0.0, "y": 1.0}
    assert not s.all_impossible and s.entropy_bits == 0.0
    s = belief.step([0.0, 0.0, 1.0])
    assert s.all_impossible
    np.testing.assert_allclose(s.posterior, [0.4, 0.6])
    assert s.mutual_information_bits == 0.0 and not s.next_symbol.any()
    assert s.entropy_bits == pytest.approx(entropy_bits(np.array([0.4, 0.6])))
    final = belief.final()
    assert final["all_impossible"] and final["best"] == "y"


def test_initial_state_is_the_prior_with_first_symbol_predictions():
    priors = {"ab": 0.5, "ba": 0.25, "cyc": 0.25}
    belief = ActivityBelief(GRAMMARS, ALPHABET, priors=priors)
    s = belief.state()
    assert s.t == 0 and not s.observed
    assert s.posterior_by_name == pytest.approx(priors)
    assert s.prefix_log_likelihood == {"ab": 0.0, "ba": 0.0, "cyc": 0.0}
    assert s.end_probability == {"ab": 0.0, "ba": 0.0, "cyc": 0.0}
    ref = brute_force(belief)
    assert s.mutual_information_bits == pytest.approx(ref["mi"], abs=1e-12) and ref["mi"] > 0
    assert s.continuing_entropy_bits == pytest.approx(s.entropy_bits)


def test_posterior_is_prior_times_prefix_likelihood():
    priors = {"ab": 0.6, "ba": 0.3, "cyc": 0.1}
    belief = ActivityBelief(GRAMMARS, ALPHABET, priors=priors, prune=0.0)
    solo = {g.name: EarleyParser(g, ALPHABET, prune=0.0) for g in GRAMMARS}
    for obs in OBS:
        s = belief.step(obs)
        logl = {n: p.step(obs) for n, p in solo.items()}
        assert s.prefix_log_likelihood == pytest.approx(logl, abs=1e-12)
        w = {n: priors[n] * math.exp(logl[n]) for n in solo}
        z = sum(w.values())
        assert s.posterior_by_name == pytest.approx({n: v / z for n, v in w.items()}, abs=1e-12)
        np.testing.assert_allclose(s.posterior, [s.posterior_by_name[n] for n in s.grammars])
        assert s.observed == (obs is not None)


def test_long_streams_do_not_underflow():
    # Every step multiplies the prefix likelihoods by about 0.2, so after 1500
    # steps they are near exp(-2400), far below the smallest double.
    # Left recursion keeps the Earley chart small, so this is quick.
    g1 = grammar("g1", "S -> S a 0.6", "S -> S b 0.39", "S -> a 0.01")
    g2 = grammar("g2", "S -> S a 0.39", "S -> S b 0.6", "S -> a 0.01")
    belief = ActivityBelief([g1, g2], ("a", "b"))
    rng = np.random.default_rng(5)
    for _ in range(1500):
        s = belief.step(rng.uniform(0.1, 0.3, size=2))
    assert s.prefix_log_likelihood["g1"] < -1000
    assert np.all(np.isfinite(s.posterior)) and s.posterior.sum() == pytest.approx(1.0)
    diff = s.prefix_log_likelihood["g1"] - s.prefix_log_likelihood["g2"]
    assert s.posterior[0] == pytest.approx(1 / (1 + math.exp(-diff)), rel=1e-9)


def test_state_is_cached_and_frozen():
    belief = ActivityBelief(GRAMMARS, ALPHABET)
    s = belief.step(OBS[0])
    assert belief.state() is s
    with pytest.raises(AttributeError):
        s.t = 3  # frozen dataclass
    with pytest.raises(ValueError):
        s.posterior[0] = 1.0  # read-only array
    assert set(s.next_symbol_by_name) == set(ALPHABET)


def test_fork_is_independent():
    belief = ActivityBelief(GRAMMARS, ALPHABET)
    belief.step(OBS[0])
    before = belief.state()
    other = belief.fork()
    other.step(OBS[1])
    other.step(OBS[3])
    assert belief.t == 1 and other.t == 3
    assert belief.state() is before
    again = belief.step(OBS[1])
    assert again.posterior_by_name != other.state().posterior_by_name


def test_compiled_grammars_can_be_shared():
    first = ActivityBelief(GRAMMARS, ALPHABET)
    second = ActivityBelief(first.compiled, ALPHABET)
    assert all(a is b for a, b in zip(first.compiled, second.compiled, strict=True))
    for obs in OBS:
        s1, s2 = first.step(obs), second.step(obs)
        assert s1.posterior_by_name == s2.posterior_by_name
    with pytest.raises(BeliefError, match="compiled for the alphabet"):
        ActivityBelief([CompiledGrammar(G_AB, ("a", "b", "c", "d"))], ALPHABET)


def test_final_uses_sentence_likelihoods():
    pytest.importorskip("stare.parsing.viterbi.search")
    priors = {"ab": 0.5, "ba": 0.3, "cyc": 0.2}
    belief = ActivityBelief(GRAMMARS, ALPHABET, priors=priors)
    for obs in OBS:
        belief.step(obs)
    final = belief.final()
    sent = {g.name: p.sentence_log_likelihood() for g, p in zip(GRAMMARS, belief.parsers,
                                                                strict=True)}
    assert final["sentence_log_likelihood"] == pytest.approx(sent)
    w = {n: priors[n] * math.exp(x) for n, x in sent.items()}
    z = sum(w.values())
    assert final["posterior"] == pytest.approx({n: v / z for n, v in w.items()})
    assert final["best"] == max(w, key=w.get)
    for n, v in final["viterbi"].items():
        assert len(v["symbols"]) == len(OBS) and set(v["symbols"]) <= set(ALPHABET)
        assert v["log_probability"] <= sent[n] + 1e-9  # one derivation <= all of them
    assert set(belief.final(viterbi=False)) == {"sentence_log_likelihood", "posterior",
                                                "all_impossible", "best"}


def test_final_without_steps():
    final = ActivityBelief(GRAMMARS, ALPHABET).final(viterbi=False)
    assert final["all_impossible"]  # no epsilon rules: the empty string is no sentence
    assert final["posterior"] == pytest.approx({"ab": 1 / 3, "ba": 1 / 3, "cyc": 1 / 3})


# ------------------------------------------------------------------ invariants

likelihood_rows = st.one_of(
    st.none(),
    st.lists(st.sampled_from([0.0, 0.05, 0.3, 0.5, 1.0]) | st.floats(0.0, 1.0),
             min_size=3, max_size=3),
)


@given(rows=st.lists(likelihood_rows, max_size=7),
       prior=st.lists(st.floats(0.05, 1.0), min_size=3, max_size=3),
       use_confusion=st.booleans())
def test_invariants(rows, prior, use_confusion):
    total = sum(prior)
    priors = {g.name: p / total for g, p in zip(GRAMMARS, prior, strict=True)}
    belief = ActivityBelief(GRAMMARS, ALPHABET, priors=priors,
                            confusion=CONFUSION if use_confusion else None)
    previous = belief.state()
    for row in rows:
        s = belief.step(row)
        assert s.posterior.sum() == pytest.approx(1.0, abs=1e-12)
        assert (s.posterior >= 0).all()
        assert -1e-12 <= s.mutual_information_bits <= s.continuing_entropy_bits + 1e-12
        assert s.mutual_information_bits <= math.log2(3) + 1e-12
        assert 0.0 <= s.expected_entropy_bits <= math.log2(3) + 1e-12
        assert s.next_symbol.sum() == pytest.approx(1.0) or not s.next_symbol.any()
        for parser in belief.parsers:
            nxt, end = parser.next_symbol_distribution()
            if math.isfinite(parser.prefix_log_likelihood):
                assert nxt.sum() + end == pytest.approx(1.0, abs=1e-12)
        if row is None and not previous.all_impossible and previous.next_symbol.any():
            # A missing step multiplies each P(E | o) by 1 - end_E (the string goes
            # on), so the entropy after it is the previous H(E | o, cont).
            assert s.entropy_bits == pytest.approx(previous.continuing_entropy_bits, abs=1e-9)
            ends = np.array([previous.end_probability[n] for n in s.grammars])
            expected = previous.posterior * (1 - ends)
            np.testing.assert_allclose(s.posterior, expected / expected.sum(), atol=1e-9)
        previous = s


@given(rows=st.lists(likelihood_rows, max_size=6))
def test_identical_grammars_carry_no_information(rows):
    twins = [Grammar(name, G_AB.rules) for name in ("x", "y", "z")]
    belief = ActivityBelief(twins, ALPHABET, priors={"x": 0.2, "y": 0.3, "z": 0.5})
    states = [belief.state()] + [belief.step(r) for r in rows]
    for s in states:
        assert s.mutual_information_bits == pytest.approx(0.0, abs=1e-12)
        np.testing.assert_allclose(s.posterior, [0.2, 0.3, 0.5], atol=1e-12)


# ------------------------------------------------------------------ configuration
