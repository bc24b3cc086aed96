"""ActivityBelief: closed-form posterior, expected entropy and MI against brute force."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.special import logsumexp

from stare.belief import ActivityBelief, BeliefError, entropy_bits
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar, Rule
from stare.parsing.earley import EarleyParser

ALPHABET = ("a", "b", "c")


def grammar(name: str, *lines: str) -> Grammar:
    """Rules from lines like ``"S -> A b 0.5"`` (probability last)."""
    rules = []
    for text in lines:
        lhs, rhs = text.split("->")
        *syms, prob = rhs.split()
        rules.append(Rule(lhs.strip(), tuple(syms), float(prob)))
    return Grammar(name, tuple(rules))


# Three small consistent grammars with different structure and different end
# probabilities, so posteriors, predictions and endings all disagree.
G_AB = grammar("ab", "S -> A B 0.7", "S -> A 0.3",
               "A -> A A 0.3", "A -> a 0.6", "A -> SKIP 0.1",
               "B -> B B 0.4", "B -> b 0.5", "B -> c 0.1")
G_BA = grammar("ba", "S -> B A 0.6", "S -> B 0.4",
               "A -> A A 0.3", "A -> a 0.6", "A -> SKIP 0.1",
               "B -> B B 0.4", "B -> b 0.5", "B -> SKIP 0.1")
G_C = grammar("cyc", "S -> X S 0.5", "S -> X 0.5",
              "X -> a b 0.4", "X -> c 0.4", "X -> SKIP 0.2")
GRAMMARS = (G_AB, G_BA, G_C)

OBS = [
    [0.9, 0.2, 0.1],
    [0.7, 0.3, 0.2],
    None,
    [0.2, 0.8, 0.3],
    [0.1, 0.9, 0.4],
    None,
    [0.5, 0.5, 0.5],
    [0.3, 0.1, 0.9],
]

CONFUSION = np.array([
    [0.7, 0.2, 0.1],
    [0.2, 0.6, 0.3],
    [0.1, 0.2, 0.6],
])  # C[r, q] = P(report r | true q); columns sum to 1


def _posterior(log_prior, logl):
    finite = np.isfinite(logl)
    if not finite.any():
        return np.exp(log_prior)
    w = np.where(finite, log_prior + logl, -np.inf)
    return np.exp(w - logsumexp(w[finite]))


def brute_force(belief: ActivityBelief) -> dict:
    """E[H'], H(E | o, cont), MI and the report predictive by forking and stepping every parser.

    Uses only the parsers' prefix likelihoods: the report r is fed as the
    likelihood vector C[r, :] over true symbols; its probability given the
    string continues is P(r | o) = sum_E P(E | o) P_pre(o r | E) / P_pre(o | E),
    normalised over r (the sum over r is P(the string continues | o)).
    """
    log_prior = np.log(belief.prior)
    parsers = belief.parsers
    logl = np.array([p.prefix_log_likelihood for p in parsers])
    post = _posterior(log_prior, logl)
    possible = np.isfinite(logl)

    def stepped(lik):
        new = []
        for p, ok in zip(parsers, possible, strict=True):
            if not ok:
                new.append(-np.inf)
                continue
            f = p.fork()
            new.append(f.step(lik))
        return np.array(new)

    # H(E | o, cont): the belief after a missing observation.
    h_cont = entropy_bits(_posterior(log_prior, stepped(None)))
    weights, entropies = [], []
    for r in range(len(belief.alphabet)):
        new = stepped(belief.confusion[r, :])
        with np.errstate(invalid="ignore"):
            ratio = np.where(possible, np.exp(new - np.where(possible, logl, 0.0)), 0.0)
        weights.append(float((post * ratio).sum()))
        entropies.append(entropy_bits(_posterior(log_prior, new)))
    weights = np.array(weights)
    total = weights.sum()
    expected = float(weights @ entropies / total)
    return {"h_cont": h_cont, "expected": expected, "mi": h_cont - expected,
            "predictive": weights / total, "p_continue": total}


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


def test_duplicate_grammar_names():
    with pytest.raises(BeliefError, match="two grammars are named 'ab'"):
        ActivityBelief([G_AB, Grammar("ab", G_BA.rules)], ALPHABET)


def test_no_grammars():
    with pytest.raises(BeliefError, match="at least one"):
        ActivityBelief([], ALPHABET)


@pytest.mark.parametrize("priors, message", [
    ({"ab": 0.5, "ba": 0.3, "cyc": 0.1, "zzz": 0.1}, "unknown grammar 'zzz'"),
    ({"ab": 0.5, "ba": 0.5}, "no prior for grammar 'cyc'"),
    ({"ab": 0.5, "ba": 0.5, "cyc": 0.0}, "prior of 'cyc' must be a positive"),
    ({"ab": 0.5, "ba": 0.7, "cyc": -0.2}, "prior of 'cyc' must be a positive"),
    ({"ab": 0.5, "ba": 0.3, "cyc": float("nan")}, "prior of 'cyc' must be a positive"),
    ({"ab": 0.5, "ba": 0.3, "cyc": 0.3}, "sum to 1.1, not 1"),
    ({"ab": 0.5, "ba": 0.3, "cyc": "x"}, "prior of 'cyc' is not a number"),
])
def test_bad_priors(priors, message):
    with pytest.raises(BeliefError, match=message.replace("(", r"\(")):
        ActivityBelief(GRAMMARS, ALPHABET, priors=priors)


def test_priors_within_tolerance_are_renormalised():
    belief = ActivityBelief(GRAMMARS, ALPHABET, priors={"ab": 0.5, "ba": 0.3, "cyc": 0.2000005})
    assert belief.prior.sum() == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("confusion, message", [
    (np.eye(2), "must be 3x3"),
    (np.eye(3) * 0.9, "column 'a' of the confusion matrix sums to 0.9"),
    (CONFUSION.T, "column 'b' of the confusion matrix sums to 1.1"),
    (np.array([[1.2, 0, 0], [-0.2, 1, 0], [0, 0, 1]]), "non-negative"),
    (np.full((3, 3), np.nan), "finite"),
])
def test_bad_confusion(confusion, message):
    with pytest.raises(BeliefError, match=message):
        ActivityBelief(GRAMMARS, ALPHABET, confusion=confusion)


@pytest.mark.parametrize("kwargs", [{"prune": -0.1}, {"prune": 1.0}, {"prune": float("nan")},
                                    {"prune": "x"}, {"max_states": 2.5},
                                    {"max_states": 0}, {"group_prune": 1.0},
                                    {"group_prune": "x"}])
def test_bad_beam(kwargs):
    with pytest.raises(BeliefError):
        ActivityBelief(GRAMMARS, ALPHABET, **kwargs)


def test_group_prune_reaches_every_parser():
    """The belief's group_prune is its parsers' beam: the same prefix likelihoods as a
    parser built with it."""
    belief = ActivityBelief(GRAMMARS, ALPHABET, group_prune=1e-3)
    alone = EarleyParser(belief.parsers[0].compiled, group_prune=1e-3)
    assert all(p.group_prune == 1e-3 for p in belief.parsers)
    for row in OBS[:20]:
        belief.step(row)
        alone.step(row)
    assert belief.parsers[0].prefix_log_likelihood == alone.prefix_log_likelihood


def test_entropy_bits():
    assert entropy_bits(np.array([0.5, 0.5])) == 1.0
    assert entropy_bits(np.array([1.0, 0.0])) == 0.0
    assert entropy_bits(np.full(8, 1 / 8)) == pytest.approx(3.0)


def test_numpy_beam_values_are_accepted():
    belief = ActivityBelief(GRAMMARS, ALPHABET, prune=np.float32(1e-6), max_states=np.int64(40))
    assert belief.step(OBS[0]).posterior.sum() == pytest.approx(1.0)


def _phase_by_forking(belief: ActivityBelief) -> float:
    """I(Q; r | o, cont) from the true next symbol's distribution found by stepping every
    parser with one-hot likelihoods (P(q | o) ∝ sum_E P(E | o) P_pre(o q | E) / P_pre(o | E))."""
    parsers = belief.parsers
    logl = np.array([p.prefix_log_likelihood for p in parsers])
    post = _posterior(np.log(belief.prior), logl)
    n = len(belief.alphabet)
    p_q = np.zeros(n)
    for q in range(n):
        one_hot = np.eye(n)[q]
        for p, w, before in zip(parsers, post, logl, strict=True):
            if w > 0 and np.isfinite(before):
                p_q[q] += w * math.exp(p.fork().step(one_hot) - before)
    p_q /= p_q.sum()
    c = belief.confusion
    p_r = c @ p_q
    info = 0.0
    for q in range(n):
        for r in range(n):
            if p_q[q] > 0 and c[r, q] > 0:
                info += p_q[q] * c[r, q] * math.log2(c[r, q] / p_r[r])
    return info


@pytest.mark.parametrize("confusion", [None, CONFUSION], ids=["identity", "confusion"])
def test_phase_information_is_the_mutual_information_of_symbol_and_report(confusion):
    belief = ActivityBelief(GRAMMARS, ALPHABET, confusion=confusion, prune=0.0,
                            priors={"ab": 0.5, "ba": 0.3, "cyc": 0.2})
    for obs in OBS:
        s = belief.state()
        if s.next_symbol.sum() > 0:
            assert s.phase_information_bits == pytest.approx(_phase_by_forking(belief),
                                                             abs=1e-9)
            assert 0.0 <= s.phase_information_bits <= entropy_bits(s.next_symbol) + 1e-12
        belief.step(obs)


# --------------------------------------------------------------- observation="report"


def test_report_steps_with_the_confusion_row_of_the_top_score():
    soft = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION)
    report = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report")
    assert report.observation == "report" and soft.observation == "soft"
    for obs in OBS:
        row = None if obs is None else CONFUSION[int(np.argmax(obs)), :]
        a, b = soft.step(row), report.step(obs)
        np.testing.assert_allclose(b.posterior, a.posterior, rtol=0, atol=0)
        assert b.mutual_information_bits == a.mutual_information_bits
    # Ties go to the first top score, whatever the scale of the scores.
    tied = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report")
    ref = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION)
    np.testing.assert_array_equal(tied.step([3.0, 3.0, 1.0]).posterior,
                                  ref.step(CONFUSION[0, :]).posterior)


def test_report_mi_is_the_expected_entropy_drop_of_the_next_report():
    # With reports, the MI is what the next look really gives on average: the
    # entropy after a missing step minus the mean entropy over the reports drawn
    # from the belief's own predictive.
    belief = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report",
                            priors={"ab": 0.5, "ba": 0.3, "cyc": 0.2})
    checked = 0
    for obs in OBS:
        s = belief.state()
        if s.mutual_information_bits > 1e-3:
            after_missing = belief.fork().step(None).entropy_bits
            mean_after = sum(
                p * belief.fork().step(np.eye(len(ALPHABET))[r]).entropy_bits
                for r, p in enumerate(s.next_symbol) if p > 0)
            mean_after /= sum(s.next_symbol)
            assert s.mutual_information_bits == pytest.approx(after_missing - mean_after,
                                                              abs=1e-9)
            checked += 1
        belief.step(obs)
    assert checked >= 3


@pytest.mark.parametrize("bad", [[0.1, 0.2], [0.1, float("nan"), 0.3]])
def test_report_rejects_bad_score_vectors(bad):
    belief = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report")
    with pytest.raises(BeliefError, match="a report needs 3 finite scores"):
        belief.step(bad)


def test_report_needs_a_confusion_and_a_known_model():
    with pytest.raises(BeliefError, match="needs the detector's confusion matrix"):
        ActivityBelief(GRAMMARS, ALPHABET, observation="report")
    with pytest.raises(BeliefError, match="observation must be one of soft, report"):
        ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="hard")
