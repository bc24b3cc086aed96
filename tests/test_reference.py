"""The slow reference computations against hand-computed values and identities."""

import itertools
import math

import numpy as np
import pytest
from reference import (
    brute_inside,
    brute_prefix,
    derivation_log_prob,
    enumerate_strings,
    g,
    inside,
    one_hot,
    prefix,
    random_grammar,
    random_likelihoods,
    string_weight,
    viterbi_brute,
    viterbi_brute_full,
)

from stare.grammar.model import (
    SKIP,
    expectation_matrix,
    is_nonterminal,
    spectral_radius,
    termination_probabilities,
)

SS = g("S -> S S 0.3", "S -> a 0.7")
ROOM = g(
    "S -> ROOM 1.0",
    "ROOM -> enter ROOM exit 0.7",
    "ROOM -> enter meet exit 0.3",
)
ROOM_ALPHABET = ("enter", "meet", "exit")


def hard(grammar, alphabet, string, fn):
    return fn(grammar, alphabet, one_hot(alphabet, string))


# --------------------------------------------------------------------- hand values
def test_binary_grammar_inside():
    a = ("a",)
    assert hard(SS, a, "a", inside) == pytest.approx(0.7, rel=1e-12)
    assert hard(SS, a, "aa", inside) == pytest.approx(0.3 * 0.49, rel=1e-12)
    assert hard(SS, a, "aaa", inside) == pytest.approx(2 * 0.09 * 0.343, rel=1e-12)


def test_binary_grammar_prefix():
    a = ("a",)
    assert hard(SS, a, "a", prefix) == pytest.approx(1.0, rel=1e-12)
    assert hard(SS, a, "aa", prefix) == pytest.approx(0.3, rel=1e-12)
    assert hard(SS, a, "aaa", prefix) == pytest.approx(0.3 - 0.147, rel=1e-12)
    assert prefix(SS, a, np.zeros((0, 1))) == 1.0


def test_room_inside_and_prefix():
    def room(text, fn):
        return hard(ROOM, ROOM_ALPHABET, text.split(), fn)

    assert room("enter meet exit", inside) == pytest.approx(0.3, rel=1e-12)
    assert room("enter enter meet exit exit", inside) == pytest.approx(0.21, rel=1e-12)
    assert room("enter exit", inside) == 0.0
    assert room("enter", prefix) == pytest.approx(1.0, rel=1e-12)
    assert room("enter enter", prefix) == pytest.approx(0.7, rel=1e-12)
    assert room("enter meet", prefix) == pytest.approx(0.3, rel=1e-12)
    assert room("enter enter meet exit", prefix) == pytest.approx(0.21, rel=1e-12)
    assert room("meet", prefix) == 0.0
    assert room("enter meet exit exit", prefix) == 0.0


def test_room_length_distribution():
    # Sentences have length 2d + 3 with probability 0.3 * 0.7^d.
    for n in range(1, 14):
        ones = np.ones((n, 3))
        expected = 0.3 * 0.7 ** ((n - 3) // 2) if n >= 3 and n % 2 else 0.0
        assert inside(ROOM, ROOM_ALPHABET, ones) == pytest.approx(expected, rel=1e-12, abs=1e-15)


def test_unit_cycle_is_solved_exactly():
    # S -> A | a, A -> S | b: P(a) = 0.5 / (1 - 0.25), P(b) = 0.25 / (1 - 0.25).
    grammar = g("S -> A 0.5", "S -> a 0.5", "A -> S 0.5", "A -> b 0.5")
    ab = ("a", "b")
    assert hard(grammar, ab, "a", inside) == pytest.approx(2 / 3, rel=1e-12)
    assert hard(grammar, ab, "b", inside) == pytest.approx(1 / 3, rel=1e-12)
    assert hard(grammar, ab, "a", prefix) == pytest.approx(2 / 3, rel=1e-12)
    assert hard(grammar, ab, "ab", prefix) == 0.0
    assert viterbi_brute(grammar, ab, one_hot(ab, "b")) == (pytest.approx(math.log(0.25)), ("b",))


def test_left_recursion():
    grammar = g("S -> S a 0.4", "S -> a 0.6")
    for n in range(1, 7):
        x = "a" * n
        assert hard(grammar, ("a",), x, inside) == pytest.approx(0.6 * 0.4 ** (n - 1), rel=1e-12)
        assert hard(grammar, ("a",), x, prefix) == pytest.approx(0.4 ** (n - 1), rel=1e-12)


def test_skip_leaf_weights():
    grammar = g("S -> a SKIP 1.0")
    ab = ("a", "b")
    obs = np.array([[0.5, 0.1], [0.2, 0.6]])
    assert inside(grammar, ab, obs) == pytest.approx(0.5 * (0.2 + 0.6) / 2, rel=1e-12)
    score, symbols, skipped, tree = viterbi_brute_full(grammar, ab, obs)
    assert score == pytest.approx(math.log(0.5 * 0.6 / 2))
    assert symbols == ("a", "b")
    assert skipped == (False, True)
    assert tree == ("S", 0, 2, (("a", 0, 1, ()), (SKIP, 1, 2, (("b", 1, 2, ()),))))


def test_viterbi_brute_hand_values():
    a = ("a",)
    score, symbols = viterbi_brute(SS, a, one_hot(a, "aaa"))
    assert score == pytest.approx(2 * math.log(0.3) + 3 * math.log(0.7), rel=1e-12)
    assert symbols == ("a", "a", "a")
    x = "enter enter meet exit exit".split()
    score, symbols, skipped, tree = viterbi_brute_full(ROOM, ROOM_ALPHABET,
                                                       one_hot(ROOM_ALPHABET, x))
    assert score == pytest.approx(math.log(0.21), rel=1e-12)
    assert symbols == tuple(x) and skipped == (False,) * 5
    assert tree[3][0][3][1][0] == "ROOM"
    assert viterbi_brute(ROOM, ROOM_ALPHABET, one_hot(ROOM_ALPHABET, ["exit"])) == (
        float("-inf"), ())
    assert viterbi_brute(ROOM, ROOM_ALPHABET, np.zeros((0, 3))) == (float("-inf"), ())


# --------------------------------------------------------------------- identities
@pytest.mark.parametrize("seed", range(8))
def test_soft_input_is_linear_in_the_strings(seed):
    """inside/prefix on soft L equal the weighted sums over all hard strings."""
    rng = np.random.default_rng(seed)
    alphabet = ("a", "b", "c")[: 2 + seed % 2]
    grammar = random_grammar(rng, 1 + seed % 4, alphabet)
    for n in range(1, 5):
        obs = random_likelihoods(rng, n, len(alphabet))
        assert prefix(grammar, alphabet, obs) == pytest.approx(
            brute_prefix(grammar, alphabet, obs), rel=1e-9, abs=1e-14)
        assert inside(grammar, alphabet, obs) == pytest.approx(
            brute_inside(grammar, alphabet, obs), rel=1e-9, abs=1e-14)


@pytest.mark.parametrize("seed", range(6))
def test_all_strings_up_to_length_six(seed):
    """Summing over every hard string of length <= 6 recovers the length distribution."""
    rng = np.random.default_rng(100 + seed)
    alphabet = ("a", "b")
    grammar = random_grammar(rng, 1 + seed % 3, alphabet)
    total_inside = 0.0
    for n in range(1, 7):
        pre = sum(hard(grammar, alphabet, x, prefix) for x in enumerate_strings(alphabet, n))
        # With L = ones the prefix likelihood is P(length >= n) ...
        assert pre == pytest.approx(prefix(grammar, alphabet, np.ones((n, 2))), rel=1e-9)
        assert pre == pytest.approx(1.0 - total_inside, rel=1e-9, abs=1e-12)
        total_inside += sum(hard(grammar, alphabet, x, inside)
                            for x in enumerate_strings(alphabet, n))
    # ... so the sentence probabilities of lengths 1..6 plus P(length >= 7) make 1.
    assert total_inside + prefix(grammar, alphabet, np.ones((7, 2))) == pytest.approx(1.0)


@pytest.mark.parametrize("seed", range(6))
def test_prefix_splits_into_sentence_and_continuations(seed):
    """P_pre(x) = P(x) + sum_a P_pre(x a) for consistent grammars."""
    rng = np.random.default_rng(200 + seed)
    alphabet = ("a", "b", "c")
    grammar = random_grammar(rng, 2 + seed % 3, alphabet)
    for n in range(1, 4):
        for x in itertools.islice(enumerate_strings(alphabet, n), 6):
            rest = sum(hard(grammar, alphabet, x + (a,), prefix) for a in alphabet)
            assert hard(grammar, alphabet, x, prefix) == pytest.approx(
                hard(grammar, alphabet, x, inside) + rest, rel=1e-9, abs=1e-14)


def test_sentence_probabilities_sum_to_one():
    grammar = g("S -> a S 0.4", "S -> b 0.6")
    total = sum(inside(grammar, ("a", "b"), np.ones((n, 2))) for n in range(1, 31))
    assert total == pytest.approx(1.0, abs=1e-11)
    room = sum(inside(ROOM, ROOM_ALPHABET, np.ones((n, 3))) for n in range(1, 24))
    assert room == pytest.approx(1.0 - 0.7**11, rel=1e-12)


@pytest.mark.parametrize("seed", range(10))
def test_viterbi_brute_is_a_lower_bound_and_its_tree_scores_itself(seed):
    rng = np.random.default_rng(300 + seed)
    alphabet = ("a", "b", "c")[: 2 + seed % 2]
    grammar = random_grammar(rng, 1 + seed % 4, alphabet)
    for n in range(1, 6):
        obs = random_likelihoods(rng, n, len(alphabet))
        score, symbols, skipped, tree = viterbi_brute_full(grammar, alphabet, obs)
        total = inside(grammar, alphabet, obs)
        if tree is None:
            assert score == float("-inf") and total == pytest.approx(0.0, abs=1e-300)
            continue
        assert score <= math.log(total) + 1e-12
        assert derivation_log_prob(grammar, alphabet, obs, tree) == pytest.approx(score)
        assert len(symbols) == len(skipped) == n
        w = string_weight(alphabet, obs, symbols)
        assert w > 0


# --------------------------------------------------------------------- random grammars
@pytest.mark.parametrize("seed", range(20))
def test_random_grammar_properties(seed):
    rng = np.random.default_rng(400 + seed)
    alphabet = ("a", "b", "c")
    grammar = random_grammar(rng, 1 + seed % 5, alphabet, unit_cycle=seed % 4 == 0)
    assert grammar.start == "S" and grammar.nonterminals[0] == "S"
    assert spectral_radius(expectation_matrix(grammar)) < 0.95
    assert np.allclose(termination_probabilities(grammar), 1.0)  # consistent, all productive
    for x in grammar.nonterminals:
        assert sum(r.prob for r in grammar.rules_for(x)) == pytest.approx(1.0)
    rules = {(r.lhs, r.rhs) for r in grammar.rules}
    assert len(rules) == len(grammar.rules)  # duplicates merged
    for rule in grammar.rules:
        assert 1 <= len(rule.rhs) <= 3
        for sym in rule.rhs:
            assert is_nonterminal(sym) or sym == SKIP or sym in alphabet
    reached, todo = {"S"}, ["S"]
    while todo:
        for rule in grammar.rules_for(todo.pop()):
            for sym in rule.rhs:
                if is_nonterminal(sym) and sym not in reached:
                    reached.add(sym)
                    todo.append(sym)
    assert reached == set(grammar.nonterminals)
    if seed % 4 == 0 and len(grammar.nonterminals) > 1:
        assert ("S", ("X1",)) in rules and ("X1", ("S",)) in rules


def test_random_grammars_cover_the_hard_cases():
    rng = np.random.default_rng(7)
    seen = {"left": 0, "right": 0, "unit": 0, "cycle": 0, "skip": 0, "long": 0}
    for i in range(60):
        grammar = random_grammar(rng, 1 + i % 4, ("a", "b"))
        rules = [(r.lhs, r.rhs) for r in grammar.rules]
        seen["left"] += any(len(rhs) > 1 and rhs[0] == x for x, rhs in rules)
        seen["right"] += any(len(rhs) > 1 and rhs[-1] == x for x, rhs in rules)
        units = {(x, rhs[0]) for x, rhs in rules if len(rhs) == 1 and is_nonterminal(rhs[0])}
        seen["unit"] += bool(units)
        seen["cycle"] += any((y, x) in units or x == y for x, y in units)
        seen["skip"] += grammar.uses_skip
        seen["long"] += any(len(rhs) == 3 for _, rhs in rules)
    assert all(count >= 5 for count in seen.values()), seen
