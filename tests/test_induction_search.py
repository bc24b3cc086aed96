"""The description length against a hand computation, the substring table, and seeded
end-to-end runs of the search."""

import itertools
import math

import numpy as np
import pytest

from stare.induction.candidates import substring_table
from stare.induction.demos import Demonstration, from_rows, from_symbols, span_probability
from stare.induction.rules import CountedGrammar, naive_grammar
from stare.induction.score import (
    data_length,
    description_length,
    parameter_length,
    parse_trees,
    structure_length,
)
from stare.induction.search import BASE, THESIS, Settings, induce
from stare.parsing.earley import EarleyParser

ABC = ("a", "b", "c")


def test_description_length_by_hand():
    g = CountedGrammar.of([("S", ("a", "S", "c"), 1.0), ("S", ("a", "b", "c"), 3.0)])
    # Poisson(3; 3) = 27 e^-3 / 6 for each length-3 rule, each symbol one of |N| + |T| = 4
    per_rule = -math.log(27 * math.exp(-3) / 6) + 3 * math.log(4)
    assert structure_length(g, 3) == pytest.approx(2 * per_rule)
    assert structure_length(g, 3) == pytest.approx(11.30958, abs=1e-4)
    # Dirichlet(1/2, 1/2) at (1/4, 3/4): Gamma(1) / Gamma(1/2)^2 * (1/4 * 3/4)^(-1/2)
    density = 1 / math.pi * (0.25 * 0.75) ** -0.5
    assert parameter_length(g) == pytest.approx(-math.log(density))
    demos = [from_symbols("abc", ABC), from_symbols("aabcc", ABC)]
    model, data = description_length(g, demos)
    assert model == pytest.approx(2 * per_rule - math.log(density))
    assert data == pytest.approx(-(math.log(0.75) + math.log(0.25 * 0.75)))


def test_soft_data_length_viterbi_and_inside():
    g = CountedGrammar.of([("S", ("a",), 1.0), ("S", ("b",), 1.0)]).to_grammar()
    demo = from_rows(np.array([[0.8, 0.2]]), ("a", "b"))
    assert demo.symbols == ("a",) and demo.confidences == (0.8,)
    assert data_length(g, [demo]) == pytest.approx(-math.log(0.5 * 0.8))
    assert data_length(g, [demo], likelihood="inside") == pytest.approx(-math.log(0.5))
    assert data_length(g, [demo, demo], [2.0, 1.0]) == pytest.approx(-3 * math.log(0.4))
    with pytest.raises(ValueError, match="likelihood must be"):
        data_length(g, [demo], likelihood="best")


def test_substring_table_weights_by_confidence():
    soft = Demonstration(("a", "b"), np.array([[0.81, 0.1], [0.1, 0.64]]), ("a", "b"),
                         (0.81, 0.64))
    demos = [soft, from_symbols("ab", ("a", "b"))]
    g = naive_grammar([d.symbols for d in demos])
    trees = parse_trees(g.to_grammar(), demos)
    (entry,) = substring_table(trees, demos, [1.0, 1.0])
    assert entry.pattern == ("a", "b") and entry.frequency == 2
    assert entry.score == pytest.approx(span_probability([0.81, 0.64]) + 1.0)
    assert span_probability([0.81, 0.64]) == pytest.approx(0.72)
    (plain,) = substring_table(trees, demos, [1.0, 1.0], weighted=False)
    assert plain.score == 2


def _accepts(grammar, word):
    """log P(word) summed over derivations, -inf outside the language."""
    rows = from_symbols(word, ABC).rows
    parser = EarleyParser(grammar, ABC, keep_history=False)
    for row in rows:
        parser.step(row)
    return parser.sentence_log_likelihood()


@pytest.mark.parametrize("settings", [Settings(), BASE, THESIS])
def test_recovers_a_n_b_c_n_and_generalises(settings):
    rng = np.random.default_rng(3)
    ns = rng.integers(1, 5, size=12)
    demos = [from_symbols("a" * n + "b" + "c" * n, ABC) for n in ns]
    result = induce(demos, settings)
    assert result.best.total < result.naive.total
    grammar = result.best.grammar.to_grammar()
    for length in range(1, 6):
        for word in itertools.product(ABC, repeat=length):
            word = "".join(word)
            n = length // 2
            inside = n >= 1 and word == "a" * n + "b" + "c" * n
            assert (_accepts(grammar, word) > -math.inf) == inside, word
    longer = _accepts(grammar, "a" * 6 + "b" + "c" * 6) / 13
    assert longer > _accepts(grammar, "a" * 6 + "b" + "c" * 5) / 12
    assert longer > _accepts(grammar, "a" * 5 + "b" + "c" * 6) / 12


def test_settings_are_checked():
    with pytest.raises(ValueError, match="tau"):
        Settings(tau=1.5)
    with pytest.raises(ValueError, match="different alphabets"):
        induce([from_symbols("ab", ("a", "b")), from_symbols("ab", ("a", "b", "c"))])


def test_inside_likelihood_and_prior_weight():
    demos = [from_symbols("a" * n + "b" + "c" * n, ABC) for n in (1, 2, 3, 1, 2)]
    inside = induce(demos, Settings(likelihood="inside"))
    assert {rhs for _, rhs, _ in inside.best.grammar.rules} == {("a", "S", "c"),
                                                                ("a", "b", "c")}
    heavy = induce(demos, Settings(prior_weight=2.0, max_rounds=0))
    light = induce(demos, Settings(max_rounds=0))
    assert heavy.naive.model == pytest.approx(2 * light.naive.model)
    assert heavy.naive.data == pytest.approx(light.naive.data)


def test_the_naive_grammar_is_weighted_by_confidence():
    rows = np.array([[0.9, 0.1], [0.2, 0.4]])
    demo = from_rows(rows, ("a", "b"))
    result = induce([demo, from_symbols("ab", ("a", "b"))], Settings(max_rounds=0))
    assert result.naive.grammar.count("S", ("a", "b")) == pytest.approx(
        1.0 + span_probability([0.9, 0.4]))
    base = induce([demo, from_symbols("ab", ("a", "b"))], BASE)
    assert base.naive.grammar.count("S", ("a", "b")) == 2.0


def test_reported_rows_and_the_remove_operator():
    demo = from_rows(np.array([[0.8, 0.3, 0.1], [0.2, 0.1, 0.6]]), ABC)
    # the top symbol keeps its confidence, the others share the rest
    assert demo.reported().rows == pytest.approx(np.array([[0.8, 0.1, 0.1],
                                                           [0.2, 0.2, 0.6]]))
    from stare.induction.candidates import neighbours

    g = CountedGrammar.of([("S", ("X",), 3.0), ("S", ("a", "c"), 1.0),
                           ("X", ("a", "b"), 3.0)])
    removed = dict(neighbours(g, [], removals=2))
    # the least probable rule goes first; removing S -> X leaves X unreachable
    assert list(removed) == ["merge X into S", "remove S -> a c", "remove S -> X"]
    assert removed["remove S -> a c"].key() == {("S", ("X",)), ("X", ("a", "b"))}
    assert removed["remove S -> X"].key() == {("S", ("a", "c"))}


def test_reported_likelihood_lets_a_doubtful_error_be_reinterpreted():
    sure = [from_rows(np.array([[0.9, 0.05, 0.05], [0.05, 0.9, 0.05]] * 2), ABC)] * 4
    doubtful = from_rows(np.array([[0.9, 0.05, 0.05], [0.05, 0.3, 0.4]] * 2), ABC)
    settings = Settings(reported=True, removals=2)
    best = induce([*sure, doubtful], settings).best.grammar
    assert "c" not in {s for _, rhs, _ in best.rules for s in rhs}
    # with one-hot rows the error needs a rule of its own
    hard = induce([*sure, doubtful], Settings(soft=False, removals=2)).best.grammar
    assert "c" in {s for _, rhs, _ in hard.rules for s in rhs}


def test_a_pruned_rules_demonstration_counts_for_the_rule_that_takes_it_over():
    ab, ba = from_symbols("ab", ABC), from_symbols("ba", ABC)
    # a c that the rows barely allow to be a b: the naive grammar's parse reads it as c
    noisy = from_rows(np.array([[1.0, 0.0, 0.0], [0.0, 0.01, 0.9]]), ABC)
    best = induce([ab] * 10 + [ba] * 5 + [noisy], Settings(tau=0.1, max_rounds=0)).best
    # S -> a c (0.95 of 15.95) is pruned and its demonstration re-read as a b
    assert best.grammar.key() == {("S", ("a", "b")), ("S", ("b", "a"))}
    assert best.grammar.count("S", ("a", "b")) == pytest.approx(10 + math.sqrt(0.9))
    assert best.grammar.count("S", ("b", "a")) == pytest.approx(5.0)


def test_scaled_data_term_by_hand():
    # the description-length test's grammar: P(abc) = 3/4, P(aabcc) = 1/4 * 3/4, each
    # -log P divided by the demonstration's length (3 and 5 symbols)
    g = CountedGrammar.of([("S", ("a", "S", "c"), 1.0), ("S", ("a", "b", "c"), 3.0)])
    demos = [from_symbols("abc", ABC), from_symbols("aabcc", ABC)]
    want = -math.log(0.75) / 3 - math.log(0.25 * 0.75) / 5
    assert data_length(g.to_grammar(), demos, scaled=True) == pytest.approx(want)
    assert description_length(g, demos, scaled=True)[1] == pytest.approx(want)
    # the search scores the same: the naive grammar S -> abc | aabcc, 1/2 each
    naive = induce(demos, Settings(scaled=True, max_rounds=0)).naive
    assert naive.data == pytest.approx(math.log(2) / 3 + math.log(2) / 5)


def test_scaled_data_term_prefers_the_general_hanoi_grammar():
    """On clean 2- and 3-disk demonstrations (three each) the whole-sequence score
    prefers memorising the two sequences; the scaled one the grammar of any sequence of
    moves, which derives the 4-disk solution (docs/induction.md, the scaled data term).
    Counts are the Viterbi uses, as the search re-estimates them."""
    lmd = ("l", "d", "a", "b", "c")
    two = "ladlbdlcd"
    three = two * 2 + "lad"
    demos = [from_symbols(two, lmd)] * 3 + [from_symbols(three, lmd)] * 3
    general = CountedGrammar.of([("S", ("S", "S", "S"), 12.0), ("S", tuple("lad"), 12.0),
                                 ("S", tuple("lbd"), 9.0), ("S", tuple("lcd"), 9.0)])
    memorise = CountedGrammar.of([("S", ("X1",), 3.0), ("S", ("X1", "X1", "l", "a", "d"), 3.0),
                                  ("X1", tuple(two), 9.0)])
    p = {"sss": 12 / 42, "lad": 12 / 42, "lbd": 9 / 42, "lcd": 9 / 42}
    log_two = math.log(p["sss"] * p["lad"] * p["lbd"] * p["lcd"])
    log_three = math.log(p["sss"] ** 3 * p["lad"] ** 3 * p["lbd"] ** 2 * p["lcd"] ** 2)
    for scaled, (n2, n3) in ((False, (1, 1)), (True, (9, 21))):
        gm, gd = description_length(general, demos, scaled=scaled)
        mm, md = description_length(memorise, demos, scaled=scaled)
        assert gd == pytest.approx(-3 * (log_two / n2 + log_three / n3))
        assert md == pytest.approx(3 * math.log(2) * (1 / n2 + 1 / n3))
        assert (gm + gd < mm + md) is scaled
