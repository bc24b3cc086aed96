"""Grammars, constants and checks shared by the tests/test_parser*.py files."""

import math
from pathlib import Path

import numpy as np
import pytest
from reference import brute_inside, brute_prefix, inside, prefix, random_grammar, random_likelihoods

from stare.grammar.reader import parse_grammar
from stare.parsing.earley import EarleyParser

NEG_INF = float("-inf")
GRAMMAR_DIR = Path(__file__).resolve().parent.parent / "pipelines" / "virat" / "grammars"
THESIS_DIR = GRAMMAR_DIR.parent / "grammars-thesis"  # X -> X X blocks (closed form)
VIRAT_ALPHABET = ("getout", "open", "load", "unload", "close", "getin", "wander")
VIRAT_NAMES = ("delivery", "collection", "other")

SS = parse_grammar("S -> S S [0.3] | a [0.7]", "ss")
ROOM = parse_grammar(
    """
    S -> ROOM [1.0]
    ROOM -> enter ROOM exit [0.7] | enter meet exit [0.3]
    """,
    "room",
)
ROOM_ALPHABET = ("enter", "meet", "exit")


def same_log(value: float, expected_prob: float, rel: float) -> bool:
    """``value`` (a log) is the log of ``expected_prob`` to ``rel`` relative (-inf for 0)."""
    if expected_prob == 0.0:
        return value == NEG_INF
    return math.isfinite(value) and abs(math.exp(value) / expected_prob - 1.0) <= rel


def close_logs(a: float, b: float, rel: float = 1e-12) -> bool:
    if a == b:
        return True
    return abs(a - b) <= rel * max(1.0, abs(a), abs(b))


def feed(parser: EarleyParser, row: np.ndarray) -> float:
    """Step with ``row``, giving an all-ones row as a missing observation (None)."""
    return parser.step(None if np.all(row == 1.0) else row)


def snapshot(parser: EarleyParser):
    nxt, end = parser.next_symbol_distribution()
    return (parser.prefix_log_likelihood, parser.sentence_log_likelihood(), nxt.copy(), end,
            parser.n_states, parser.n_live_origins, parser.n_steps)


def assert_same_state(a, b, rel: float = 1e-12) -> None:
    assert close_logs(a[0], b[0], rel), (a[0], b[0])
    assert close_logs(a[1], b[1], rel), (a[1], b[1])
    np.testing.assert_allclose(a[2], b[2], rtol=rel, atol=1e-300)
    assert a[3] == pytest.approx(b[3], rel=rel, abs=1e-300)
    assert a[4:] == b[4:]


def check_step_invariants(parser, before_prefix, before_next, row, tol=1e-12) -> None:
    """Next-symbol probabilities plus end sum to one; the scanned-mass identity.

    The parser divides every column by the mass it scans, so the change in the
    prefix log-likelihood is log(sum_a P(next = a) L[a]) with the distribution
    read before the step. That is exact (up to rounding) when the chart is
    exact, i.e. the continuation masses sum to one.
    """
    lik = np.ones(len(before_next)) if row is None else np.asarray(row, dtype=float)
    now = parser.prefix_log_likelihood
    nxt, end = parser.next_symbol_distribution()
    if math.isfinite(now):
        assert math.fsum(nxt) + end == pytest.approx(1.0, abs=1e-12)
        assert (nxt >= 0).all() and end >= 0
    else:
        assert not nxt.any() and end == 0.0
    if math.isfinite(before_prefix):
        scanned = float(before_next @ lik)
        if scanned > 0:
            assert math.isfinite(now)
            assert abs((now - before_prefix) - math.log(scanned)) <= tol, (
                now - before_prefix, math.log(scanned))
        else:
            assert now == NEG_INF


def check_against_reference(grammar, alphabet, L, *, brute=False, rel=1e-9,
                            **parser_options) -> None:
    """Step an exact parser (with ``parser_options``) through L; compare every step with
    the reference DPs."""
    parser = EarleyParser(grammar, alphabet, prune=0.0, **parser_options)
    for t in range(len(L)):
        before_prefix = parser.prefix_log_likelihood
        before_next = parser.next_symbol_distribution()[0]
        row = None if np.all(L[t] == 1.0) else L[t]
        value = parser.step(row)
        assert value == parser.prefix_log_likelihood
        want_prefix = prefix(grammar, alphabet, L[: t + 1])
        want_inside = inside(grammar, alphabet, L[: t + 1])
        assert same_log(value, want_prefix, rel), (t, value, want_prefix)
        sentence = parser.sentence_log_likelihood()
        assert same_log(sentence, want_inside, rel), (t, sentence, want_inside)
        check_step_invariants(parser, before_prefix, before_next, row)
    if brute:
        assert same_log(parser.prefix_log_likelihood, brute_prefix(grammar, alphabet, L), rel)
        assert same_log(parser.sentence_log_likelihood(), brute_inside(grammar, alphabet, L),
                        rel)


def random_case(rng):
    k = int(rng.integers(1, 4))
    alphabet = ("a", "b", "c")[:k]
    grammar = random_grammar(
        rng, int(rng.integers(1, 5)), alphabet,
        max_extra=int(rng.integers(1, 4)), max_len=int(rng.integers(1, 4)),
        skip=bool(rng.random() < 0.7), unit_cycle=(None, True, False)[int(rng.integers(3))])
    n = int(rng.integers(1, 7))
    L = random_likelihoods(rng, n, k, zero_prob=0.15, missing_prob=0.15)
    return grammar, alphabet, L

