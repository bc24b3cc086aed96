"""Viterbi parsing: exact against the brute-force DP, hand examples, long inputs."""

import gc
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from reference import (
    derivation_log_prob,
    g,
    inside,
    one_hot,
    random_grammar,
    random_likelihoods,
    viterbi_brute,
)

from stare.grammar.model import SKIP, GrammarError
from stare.parsing.viterbi.search import ParseTree, ViterbiResult, viterbi_parse

NEG_INF = float("-inf")
ROOM = g(
    "S -> ROOM 1.0",
    "ROOM -> enter ROOM exit 0.7",
    "ROOM -> enter meet exit 0.3",
)
ROOM_ALPHABET = ("enter", "meet", "exit")


def as_tuple(tree: ParseTree):
    """ParseTree -> the reference's nested tuples (symbol, start, end, children)."""
    out = {}
    for node in reversed(list(tree._walk())):
        out[id(node)] = (node.symbol, node.start, node.end,
                         tuple(out[id(c)] for c in node.children))
    return out[id(tree)]


def close(a: float, b: float) -> bool:
    if a == b:
        return True
    return abs(a - b) <= 1e-9 * max(1.0, abs(b))


def check_against_brute(grammar, alphabet, obs, *, compare_symbols):
    result = viterbi_parse(grammar, alphabet, obs, prune=0.0)
    score, symbols = viterbi_brute(grammar, alphabet, obs)
    n = obs.shape[0]
    assert close(result.log_probability, score), (result.log_probability, score)
    if score == NEG_INF:
        assert result.tree is None and result.symbols == () and result.skipped == ()
        return result
    tree = result.tree
    assert (tree.symbol, tree.start, tree.end) == ("S", 0, n)
    # The tree really is a derivation with the reported probability (ties in
    # the best derivation may pick a different tree than the reference).
    assert close(derivation_log_prob(grammar, alphabet, obs, as_tuple(tree)), score)
    assert tree.leaves() == list(result.symbols)
    assert len(result.symbols) == len(result.skipped) == n
    skip_steps = [node.start for node in tree._walk() if node.symbol == SKIP]
    assert [t for t in range(n) if result.skipped[t]] == skip_steps
    for t in skip_steps:
        assert result.symbols[t] == alphabet[int(np.argmax(obs[t]))]
    if compare_symbols:
        assert result.symbols == symbols
    total = inside(grammar, alphabet, obs)
    assert result.log_probability <= math.log(total) + 1e-9
    return result


# --------------------------------------------------------------------- exactness
@pytest.mark.parametrize("seed", range(40))
def test_equals_brute_force_on_random_grammars(seed):
    rng = np.random.default_rng(1000 + seed)
    alphabet = ("a", "b", "c")[: 2 + seed % 2]
    for size in (1, 2, 3, 4):
        grammar = random_grammar(rng, size, alphabet, unit_cycle=None)
        for n in range(1, 7):
            # No missing rows: then distinct strings never tie and symbols must match.
            obs = random_likelihoods(rng, n, len(alphabet), missing_prob=0.0)
            check_against_brute(grammar, alphabet, obs, compare_symbols=True)


@pytest.mark.parametrize("seed", range(15))
def test_equals_brute_force_with_unit_cycles_and_missing_rows(seed):
    rng = np.random.default_rng(2000 + seed)
    alphabet = ("a", "b", "c")
    for size in (2, 3, 5):
        grammar = random_grammar(rng, size, alphabet, unit_cycle=True)
        for n in range(1, 7):
            obs = random_likelihoods(rng, n, 3, zero_prob=0.2, missing_prob=0.3)
            check_against_brute(grammar, alphabet, obs, compare_symbols=False)


@given(st.integers(0, 2**32 - 1))
def test_equals_brute_force_hypothesis(seed):
    rng = np.random.default_rng(seed)
    alphabet = ("a", "b", "c", "d")[: 1 + seed % 4]
    grammar = random_grammar(rng, 1 + seed % 5, alphabet, max_extra=2 + seed % 3)
    n = 1 + (seed >> 3) % 6
    obs = random_likelihoods(rng, n, len(alphabet), missing_prob=0.0)
    check_against_brute(grammar, alphabet, obs, compare_symbols=len(alphabet) > 1)


def test_pruned_parses_are_valid_lower_bounds():
    rng = np.random.default_rng(5)
    alphabet = ("a", "b", "c")
    for i in range(30):
        grammar = random_grammar(rng, 2 + i % 4, alphabet)
        obs = random_likelihoods(rng, 6, 3, missing_prob=0.0)
        exact = viterbi_parse(grammar, alphabet, obs, prune=0.0).log_probability
        for kwargs in ({}, {"prune": 1e-2}, {"max_states": 3}, {"max_states": 1}):
            result = viterbi_parse(grammar, alphabet, obs, **kwargs)
            assert result.log_probability <= exact + 1e-9
            if result.tree is not None:
                assert close(derivation_log_prob(grammar, alphabet, obs,
                                                 as_tuple(result.tree)), result.log_probability)
        assert viterbi_parse(grammar, alphabet, obs).log_probability == pytest.approx(exact)


# --------------------------------------------------------------------- hand examples
def test_binary_grammar_best_tree():
    grammar = g("S -> S S 0.3", "S -> a 0.7")
    result = viterbi_parse(grammar, ("a",), np.ones((3, 1)))
    assert result.log_probability == pytest.approx(2 * math.log(0.3) + 3 * math.log(0.7))
    assert result.tree.bracketed() in ("(S (S (S a) (S a)) (S a))", "(S (S a) (S (S a) (S a)))")
    assert result.symbols == ("a", "a", "a") and result.skipped == (False,) * 3


def test_room_nested_tree():
    x = "enter enter meet exit exit".split()
    result = viterbi_parse(ROOM, ROOM_ALPHABET, one_hot(ROOM_ALPHABET, x))
    assert isinstance(result, ViterbiResult)
    assert result.log_probability == pytest.approx(math.log(0.21))
    assert result.tree.bracketed() == "(S (ROOM enter (ROOM enter meet exit) exit))"
    assert result.symbols == tuple(x)
    assert result.skipped == (False,) * 5
    inner = result.tree.children[0].children[1]
    assert (inner.symbol, inner.start, inner.end) == ("ROOM", 1, 4)
    assert result.tree.pretty().splitlines()[:4] == [
        "S [0:5]", "  ROOM [0:5]", "    enter [0:1]", "    ROOM [1:4]"]
    assert result.tree.leaves() == x


def test_room_soft_input_corrects_the_middle():
    # Step 2 looks more like "exit" but only "meet" (or "enter") makes a sentence.
    obs = one_hot(ROOM_ALPHABET, "enter enter meet exit exit".split())
    obs[2] = [0.1, 0.3, 0.6]
    result = viterbi_parse(ROOM, ROOM_ALPHABET, obs)
    assert result.symbols == ("enter", "enter", "meet", "exit", "exit")
    assert result.log_probability == pytest.approx(math.log(0.21 * 0.3))


def test_skip_leaves_report_the_argmax_terminal():
    alphabet = ("enter", "meet", "exit", "other")
    grammar = g("S -> enter X exit 1.0", "X -> SKIP 0.5", "X -> meet 0.5")
    obs = np.array([[1.0, 0, 0, 0], [0.1, 0.05, 0.1, 0.9], [0, 0, 1.0, 0]])
    result = viterbi_parse(grammar, alphabet, obs)
    assert result.log_probability == pytest.approx(math.log(0.5 * 0.9 / 4))
    assert result.symbols == ("enter", "other", "exit")
    assert result.skipped == (False, True, False)
    assert result.tree.bracketed() == "(S enter (X (SKIP other)) exit)"
    # When "meet" is likely enough the explicit rule wins over the wildcard.
    obs[1] = [0.1, 0.5, 0.1, 0.9]
    result = viterbi_parse(grammar, alphabet, obs)
    assert result.symbols == ("enter", "meet", "exit") and result.skipped == (False,) * 3


def test_unit_chain_is_rebuilt():
    grammar = g("S -> A 1.0", "A -> B 0.5", "A -> a 0.5", "B -> b 0.6", "B -> S 0.4")
    result = viterbi_parse(grammar, ("a", "b"), one_hot(("a", "b"), "b"))
    assert result.tree.bracketed() == "(S (A (B b)))"
    assert result.log_probability == pytest.approx(math.log(0.5 * 0.6))
    result = viterbi_parse(grammar, ("a", "b"), one_hot(("a", "b"), "a"))
    assert result.tree.bracketed() == "(S (A a))"  # the cycle S -> A -> B -> S never pays


def test_impossible_and_empty_inputs():
    for x in (["exit"], ["enter", "enter"], ["enter", "meet", "exit", "exit"]):
        result = viterbi_parse(ROOM, ROOM_ALPHABET, one_hot(ROOM_ALPHABET, x))
        assert result == ViterbiResult(NEG_INF, None, (), ())
    obs = one_hot(ROOM_ALPHABET, ["enter", "meet", "exit"])
    obs[1] = 0.0  # nothing observed can be explained
    assert viterbi_parse(ROOM, ROOM_ALPHABET, obs).log_probability == NEG_INF
    assert viterbi_parse(ROOM, ROOM_ALPHABET, np.zeros((0, 3))) == ViterbiResult(
        NEG_INF, None, (), ())


def test_missing_observations_are_rows_of_ones():
    obs = one_hot(ROOM_ALPHABET, "enter enter meet exit exit".split())
    obs[2] = 1.0
    result = viterbi_parse(ROOM, ROOM_ALPHABET, obs)
    assert result.log_probability == pytest.approx(math.log(0.21))
    assert result.symbols[2] == "meet"


def test_input_validation():
    with pytest.raises(GrammarError, match="not in the alphabet"):
        viterbi_parse(ROOM, ("enter", "exit"), np.ones((3, 2)))
    with pytest.raises(ValueError, match="shape"):
        viterbi_parse(ROOM, ROOM_ALPHABET, np.ones((3, 2)))
    with pytest.raises(ValueError, match="non-negative"):
        viterbi_parse(ROOM, ROOM_ALPHABET, -np.ones((3, 3)))
    with pytest.raises(ValueError, match="more than once"):
        viterbi_parse(ROOM, ("enter", "meet", "exit", "meet"), np.ones((3, 4)))


# --------------------------------------------------------------------- long inputs
def test_ten_thousand_steps_left_recursive():
    grammar = g("S -> S a 0.9", "S -> a 0.1")
    n = 10_000
    result = viterbi_parse(grammar, ("a",), np.full((n, 1), 0.5))
    expected = (n - 1) * math.log(0.9) + math.log(0.1) + n * math.log(0.5)
    assert result.log_probability == pytest.approx(expected, rel=1e-12)
    assert result.symbols == ("a",) * n and result.skipped == (False,) * n
    tree = result.tree
    assert tree.size() == 2 * n and len(tree.leaves()) == n
    # Deep trees compare, hash and print without recursion.
    again = viterbi_parse(grammar, ("a",), np.full((n, 1), 0.5)).tree
    assert tree == again and hash(tree) == hash(again)
    assert "20000 nodes" in repr(tree)
    assert gc.isenabled()


def test_long_right_recursive_input_with_skip():
    # Right recursion keeps every origin open: each step would complete a chain
    # back to the start (O(n^2) without the Leo jumps of stare.parsing.viterbi.leo).
    grammar = g("S -> SKIP S 0.8", "S -> a 0.2")
    n = 1500
    obs = np.full((n, 2), 0.25)
    obs[:, 1] = 0.5  # "b" is the likelier terminal everywhere
    result = viterbi_parse(grammar, ("a", "b"), obs)
    expected = (n - 1) * math.log(0.8 * 0.5 / 2) + math.log(0.2 * 0.25)
    assert result.log_probability == pytest.approx(expected, rel=1e-12)
    assert result.symbols == ("b",) * (n - 1) + ("a",)
    assert result.skipped == (True,) * (n - 1) + (False,)


def test_parse_tree_helpers():
    leaf = ParseTree("a", 0, 1)
    tree = ParseTree("S", 0, 2, (ParseTree("A", 0, 1, (leaf,)), ParseTree("b", 1, 2)))
    assert tree.leaves() == ["a", "b"]
    assert tree.pretty() == "S [0:2]\n  A [0:1]\n    a [0:1]\n  b [1:2]"
    assert tree.bracketed() == "(S (A a) b)"
    assert tree == ParseTree("S", 0, 2, (ParseTree("A", 0, 1, (leaf,)), ParseTree("b", 1, 2)))
    assert tree != ParseTree("S", 0, 2, (ParseTree("A", 0, 1, (leaf,)), ParseTree("c", 1, 2)))
    assert repr(tree) == "ParseTree('(S (A a) b)')"
    assert len({tree, tree}) == 1


ACTIVITY = g(
    "S -> S ACT 0.8", "S -> ACT 0.2",
    "ACT -> DELIVERY 0.4", "ACT -> VISIT 0.3", "ACT -> JUNK 0.3",
    "DELIVERY -> ARRIVE DROPOFF DEPART 1.0",
    "VISIT -> ARRIVE enter INSIDE exit DEPART 1.0",
    "ARRIVE -> WALKS approach 0.6", "ARRIVE -> approach 0.3", "ARRIVE -> ARRIVE SKIP 0.1",
    "DEPART -> leave WALKS 0.5", "DEPART -> leave 0.5",
    "WALKS -> WALKS walk 0.5", "WALKS -> walk 0.4", "WALKS -> WALKS SKIP 0.1",
    "DROPOFF -> open drop close 0.6", "DROPOFF -> drop 0.3", "DROPOFF -> drop SKIP 0.1",
    "INSIDE -> INSIDE talk 0.4", "INSIDE -> talk 0.4", "INSIDE -> IDLE 0.2",
    "IDLE -> stand IDLE 0.4", "IDLE -> stand 0.6",
    "JUNK -> SKIP 0.6", "JUNK -> SKIP JUNK 0.4",
)
ACTIVITY_ALPHABET = ("approach", "enter", "exit", "leave", "open", "drop", "close", "walk",
                     "talk", "stand")


def test_default_beam_finds_the_exact_optimum_on_noisy_activity_input():
    rng = np.random.default_rng(11)
    x = ("walk walk approach open drop close leave walk approach enter talk stand talk "
         "exit leave walk walk walk approach drop leave").split()
    obs = rng.random((len(x), len(ACTIVITY_ALPHABET))) * 0.3
    for t, a in enumerate(x):
        obs[t, ACTIVITY_ALPHABET.index(a)] = 0.6 + 0.3 * rng.random()
    obs[5] = 1.0  # a missing observation
    exact = viterbi_parse(ACTIVITY, ACTIVITY_ALPHABET, obs, prune=0.0)
    beam = viterbi_parse(ACTIVITY, ACTIVITY_ALPHABET, obs)
    brute, brute_symbols = viterbi_brute(ACTIVITY, ACTIVITY_ALPHABET, obs)
    assert close(exact.log_probability, brute) and exact.symbols == brute_symbols
    assert beam.log_probability == pytest.approx(exact.log_probability, rel=1e-12)
    assert beam.symbols == exact.symbols
    assert close(derivation_log_prob(ACTIVITY, ACTIVITY_ALPHABET, obs, as_tuple(beam.tree)),
                 beam.log_probability)
    assert sum(a == b for a, b in zip(beam.symbols, x, strict=True)) >= len(x) - 2
