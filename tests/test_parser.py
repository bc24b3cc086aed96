"""The Earley parser on hand values, long inputs with closed forms and the VIRAT grammars."""

import math

import numpy as np
import pytest
from parser_helpers import (
    GRAMMAR_DIR,
    NEG_INF,
    ROOM,
    ROOM_ALPHABET,
    SS,
    VIRAT_ALPHABET,
    VIRAT_NAMES,
    close_logs,
    feed,
    same_log,
)
from reference import g, one_hot

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import load_grammar, parse_grammar
from stare.parsing.earley import EarleyParser


# --------------------------------------------------------------------- hand values
def catalan(n: int) -> int:
    return math.comb(2 * n, n) // (n + 1)


def test_binary_grammar_sentence_prefix_and_next_symbol():
    """S -> S S [0.3] | a [0.7]: P(a^n) = C_{n-1} 0.3^(n-1) 0.7^n, prefix = P(length >= n)."""
    sentence = [catalan(n - 1) * 0.3 ** (n - 1) * 0.7**n for n in range(1, 7)]
    assert sentence[:4] == pytest.approx([0.7, 0.147, 2 * 0.3**2 * 0.7**3,
                                          5 * 0.3**3 * 0.7**4], rel=1e-15)
    pre = [1.0 - math.fsum(sentence[: n - 1]) for n in range(1, 7)]
    assert pre[:4] == pytest.approx([1.0, 0.3, 0.153, 0.09126], rel=1e-14)
    parser = EarleyParser(SS, ["a"], prune=0.0)
    assert parser.prefix_log_likelihood == 0.0 and parser.n_steps == 0
    assert parser.next_symbol_distribution()[0] == pytest.approx([1.0], rel=1e-12)
    assert parser.next_symbol_distribution()[1] == 0.0
    assert parser.sentence_log_likelihood() == NEG_INF  # no empty sentence
    for n in range(1, 6):
        value = parser.step([1.0])
        assert parser.n_steps == n
        assert same_log(value, pre[n - 1], 1e-12), n
        assert same_log(parser.sentence_log_likelihood(), sentence[n - 1], 1e-12), n
        nxt, end = parser.next_symbol_distribution()
        assert nxt[0] == pytest.approx(pre[n] / pre[n - 1], rel=1e-12)
        assert end == pytest.approx(sentence[n - 1] / pre[n - 1], rel=1e-12)


def test_room_grammar_hand_values():
    """The thesis ROOM grammar: P(enter meet exit) = 0.3, P(enter^2 meet exit^2) = 0.21."""
    cases = [  # string, prefix, sentence, next over (enter, meet, exit), end
        ("enter", 1.0, 0.0, (0.7, 0.3, 0.0), 0.0),
        ("enter meet", 0.3, 0.0, (0.0, 0.0, 1.0), 0.0),
        ("enter meet exit", 0.3, 0.3, (0.0, 0.0, 0.0), 1.0),
        ("enter enter", 0.7, 0.0, (0.7, 0.3, 0.0), 0.0),
        ("enter enter meet", 0.21, 0.0, (0.0, 0.0, 1.0), 0.0),
        ("enter enter meet exit", 0.21, 0.0, (0.0, 0.0, 1.0), 0.0),
        ("enter enter meet exit exit", 0.21, 0.21, (0.0, 0.0, 0.0), 1.0),
    ]
    for text, pre, sentence, nxt, end in cases:
        parser = EarleyParser(ROOM, ROOM_ALPHABET)
        for row in one_hot(ROOM_ALPHABET, text.split()):
            parser.step(row)
        assert same_log(parser.prefix_log_likelihood, pre, 1e-12), text
        assert same_log(parser.sentence_log_likelihood(), sentence, 1e-12), text
        got_next, got_end = parser.next_symbol_distribution()
        assert got_next == pytest.approx(nxt, rel=1e-12, abs=1e-15), text
        assert got_end == pytest.approx(end, rel=1e-12, abs=1e-15), text


def test_room_grammar_soft_hand_value():
    # After a sure "enter", L = (0.5, 0.2, 0.1) weighs enter by 0.7 and meet by 0.3.
    parser = EarleyParser(ROOM, ROOM_ALPHABET)
    parser.step([1.0, 0.0, 0.0])
    value = parser.step([0.5, 0.2, 0.1])
    assert same_log(value, 0.7 * 0.5 + 0.3 * 0.2, 1e-12)
    nxt, end = parser.next_symbol_distribution()  # enter enter -> (.7 .3 0); enter meet -> exit
    assert nxt == pytest.approx(np.array([0.35 * 0.7, 0.35 * 0.3, 0.06]) / 0.41, rel=1e-12)
    assert end == 0.0


def test_impossible_input_stays_impossible():
    parser = EarleyParser(ROOM, ROOM_ALPHABET)
    assert parser.step(one_hot(ROOM_ALPHABET, ["meet"])[0]) == NEG_INF
    for row in [[1.0, 0.0, 0.0], None, [1.0, 1.0, 1.0], [0.0, 0.0, 0.0]]:
        assert parser.prefix_log_likelihood == NEG_INF
        assert parser.sentence_log_likelihood() == NEG_INF
        nxt, end = parser.next_symbol_distribution()
        assert nxt.shape == (3,) and not nxt.any() and end == 0.0
        assert parser.step(row) == NEG_INF
    assert parser.n_steps == 5
    # Impossible later: enter meet exit exit.
    parser = EarleyParser(ROOM, ROOM_ALPHABET)
    values = [parser.step(r) for r in one_hot(ROOM_ALPHABET, "enter meet exit exit".split())]
    assert same_log(values[2], 0.3, 1e-12) and values[3] == NEG_INF
    # An all-zero row is valid input, and impossible for any grammar.
    parser = EarleyParser(SS, ["a"])
    assert parser.step([0.0]) == NEG_INF
    assert parser.step([1.0]) == NEG_INF


def test_missing_observation_is_a_row_of_ones():
    """step(None) == step(ones): the prefix moves by log(1 - P(end)), as P(length > n)."""
    a, b = EarleyParser(SS, ["a"], prune=0.0), EarleyParser(SS, ["a"], prune=0.0)
    for _ in range(4):
        end = a.next_symbol_distribution()[1]
        before = a.prefix_log_likelihood
        assert a.step(None) == b.step(np.ones(1))
        assert a.prefix_log_likelihood - before == pytest.approx(math.log1p(-end), rel=1e-12)


def test_likelihood_input_types_and_scale():
    rows = np.array([[0.9, 0.1], [0.3, 0.6], [0.5, 0.5]])
    grammar = g("S -> S S 0.3", "S -> a 0.4", "S -> b 0.2", "S -> SKIP 0.1")
    base = EarleyParser(grammar, ("a", "b"))
    values = [base.step(r) for r in rows]
    for convert in (list, tuple):
        other = EarleyParser(grammar, ("a", "b"))
        got = [other.step(convert(r)) for r in rows]
        assert got == pytest.approx(values, rel=1e-12)
    single, double = EarleyParser(grammar, ("a", "b")), EarleyParser(grammar, ("a", "b"))
    for r in rows.astype(np.float32):
        assert single.step(r) == pytest.approx(double.step(r.astype(float)), rel=1e-12)
    ints = EarleyParser(grammar, ("a", "b"))
    assert ints.step(np.array([1, 0])) == pytest.approx(
        EarleyParser(grammar, ("a", "b")).step([1.0, 0.0]), abs=0)
    # Likelihoods are on any scale: multiplying every row by c adds n log c.
    for c in (1e-300, 1e-150, 1e150, 1e300):
        scaled = EarleyParser(grammar, ("a", "b"))
        got = [scaled.step(r * c) for r in rows]
        for n, (x, y) in enumerate(zip(got, values, strict=True), 1):
            assert close_logs(x - n * math.log(c), y, 1e-12), (c, n)
        np.testing.assert_allclose(scaled.next_symbol_distribution()[0],
                                   base.next_symbol_distribution()[0], rtol=1e-12)


# --------------------------------------------------------------------- long inputs
def test_hundred_thousand_steps_closed_form():
    """S -> S a [0.9] | a [0.1], L[a] = 0.5: prefix(a^n) = 0.9^(n-1) 0.5^n, P(a^n) = that * 0.1."""
    parser = EarleyParser(parse_grammar("S -> S a [0.9] | a [0.1]", "lr"), ["a"],
                          keep_history=False)
    lik = np.array([0.5])
    most_states = most_origins = 0
    for n in range(1, 100_001):
        value = parser.step(lik)
        if n % 10 == 0:
            most_states = max(most_states, parser.n_states)
            most_origins = max(most_origins, parser.n_live_origins)
        if n in (1, 2, 10, 1000, 100_000):
            want = (n - 1) * math.log(0.9) + n * math.log(0.5)
            assert close_logs(value, want, 1e-9), (n, value, want)
            assert close_logs(parser.sentence_log_likelihood(), want + math.log(0.1), 1e-9)
            nxt, end = parser.next_symbol_distribution()
            assert nxt == pytest.approx([0.9], rel=1e-12) and end == pytest.approx(0.1, 1e-12)
    assert math.isfinite(value) and value < -79_000
    assert most_states <= 4 and most_origins <= 128, (most_states, most_origins)


def test_long_soft_input_with_skip_closed_form():
    """S -> S A [0.9] | A [0.1], A -> a [0.5] | b [0.3] | SKIP [0.2] over (a, b, c):
    prefix = 0.9^(n-1) prod_t (0.5 L_a + 0.3 L_b + 0.2 mean L). 5,000 steps: 100,000
    take ~20 s with the current parser (~0.2 ms a step), too slow for this file."""
    grammar = parse_grammar("S -> S A [0.9] | A [0.1]\nA -> a [0.5] | b [0.3] | SKIP [0.2]",
                            "skip")
    rng = np.random.default_rng(21)
    n = 5_000
    L = rng.random((n, 3))
    L[rng.random(n) < 0.05, :2] = 0.0  # only the wildcard explains these
    missing = rng.random(n) < 0.05
    L[missing] = 1.0
    leaf = 0.5 * L[:, 0] + 0.3 * L[:, 1] + 0.2 * L.mean(axis=1)
    want = np.cumsum(np.log(leaf)) + np.arange(n) * math.log(0.9)
    parser = EarleyParser(grammar, ("a", "b", "c"), keep_history=False)
    most_states = 0
    for t in range(n):
        value = parser.step(None if missing[t] else L[t])
        most_states = max(most_states, parser.n_states)
        if t % 997 == 0 or t == n - 1:
            assert close_logs(value, float(want[t]), 1e-9), (t, value, want[t])
            assert close_logs(parser.sentence_log_likelihood(), want[t] + math.log(0.1), 1e-9)
    assert most_states <= 8 and parser.n_live_origins <= 128


def test_long_soft_critical_block_closed_form():
    """S -> B, B -> B B [0.5] | a [0.3] | b [0.1] | SKIP [0.1] (critical, like VIRAT's blocks).

    With leaf weight w_t = 0.3 L_a + 0.1 L_b + 0.1 mean L, P(B spans exactly n steps) =
    C_{n-1} 0.5^(n-1) prod w_t and prefix = prod (w_t / 0.5) P(M >= n), where for the
    critical Catalan length P(M >= n) = binom(2n-2, n-1) / 4^(n-1). 5,000 steps (100,000
    take ~20 s)."""
    grammar = parse_grammar("S -> B [1.0]\nB -> B B [0.5] | a [0.3] | b [0.1] | SKIP [0.1]",
                            "block")
    rng = np.random.default_rng(22)
    n_steps = 5_000
    L = rng.random((n_steps, 3))
    L[rng.random(n_steps) < 0.05] = 1.0
    log_w = np.cumsum(np.log(0.3 * L[:, 0] + 0.1 * L[:, 1] + 0.1 * L.mean(axis=1)))
    parser = EarleyParser(grammar, ("a", "b", "c"), keep_history=False)
    for t in range(n_steps):
        value = feed(parser, L[t])
        n = t + 1
        if n in (1, 2, 3, 10, 100, 1000, n_steps):
            log_surv = math.lgamma(2 * n - 1) - 2 * math.lgamma(n) - (n - 1) * math.log(4)
            want = log_w[t] - n * math.log(0.5) + log_surv
            assert close_logs(value, want, 1e-9), (n, value, want)
            want_sentence = (math.lgamma(2 * n - 1) - math.lgamma(n) - math.lgamma(n + 1)
                             + (n - 1) * math.log(0.5) + log_w[t])
            assert close_logs(parser.sentence_log_likelihood(), want_sentence, 1e-9), n
    assert parser.n_states <= 8


def log_catalan_sentence(n: int, p: float, q: float) -> float:
    """log P(a^n) for S -> S S [p] | a [q]: log(C_{n-1} p^(n-1) q^n)."""
    m = n - 1
    return (math.lgamma(2 * m + 1) - math.lgamma(m + 1) - math.lgamma(m + 2)
            + m * math.log(p) + n * math.log(q))


def test_long_block_input_closed_form():
    """S -> S S | a for 3000 steps: every split point is live, yet the values stay exact.

    Subcritical (0.3/0.7): prefix = sum_{k>=n} P(a^k), a geometric-like tail summed in
    log space. Critical (0.5/0.5): prefix = 1 - sum_{k<n} P(a^k) ~ n^-1/2.
    """
    checks = (1, 2, 10, 100, 1000, 3000)
    sub = EarleyParser(SS, ["a"], keep_history=False)
    crit = EarleyParser(parse_grammar("S -> S S [0.5] | a [0.5]", "crit"), ["a"],
                        keep_history=False)
    crit_sentences = []
    for n in range(1, 3001):
        v_sub, v_crit = sub.step([1.0]), crit.step([1.0])
        crit_sentences.append(math.exp(log_catalan_sentence(n, 0.5, 0.5)))
        if n in checks:
            tail = np.array([log_catalan_sentence(k, 0.3, 0.7) for k in range(n, n + 3000)])
            top = tail.max()
            want = top + math.log(math.fsum(np.exp(tail - top)))
            assert close_logs(v_sub, want, 1e-9), (n, v_sub, want)
            assert close_logs(sub.sentence_log_likelihood(), log_catalan_sentence(n, 0.3, 0.7),
                              1e-9)
            want_crit = 1.0 - math.fsum(crit_sentences[:-1])
            assert same_log(v_crit, want_crit, 1e-9), (n, v_crit, want_crit)
            assert close_logs(crit.sentence_log_likelihood(),
                              log_catalan_sentence(n, 0.5, 0.5), 1e-9)
    assert sub.n_live_origins <= 256 and crit.n_live_origins <= 256


# --------------------------------------------------------------------- VIRAT grammars
def noisy(script, rng) -> np.ndarray:
    """Thesis noise model: true symbol ~ N(0.85, 0.1), others ~ N(0.15, 0.1), in [0.01, 1]."""
    L = np.clip(rng.normal(0.15, 0.1, (len(script), len(VIRAT_ALPHABET))), 0.01, 1.0)
    truth = [VIRAT_ALPHABET.index(s) for s in script]
    L[np.arange(len(script)), truth] = np.clip(rng.normal(0.85, 0.1, len(script)), 0.01, 1.0)
    return L


SCRIPTS = {
    "delivery": [("getout", 8), ("open", 8), ("wander", 4), ("unload", 24), ("close", 8),
                 ("getin", 8)],
    "collection": [("getout", 8), ("open", 8), ("load", 24), ("wander", 4), ("close", 8),
                   ("getin", 8)],
    "other": [("getout", 10), ("wander", 40), ("getin", 10)],
}


def virat_grammars():
    return {name: CompiledGrammar(load_grammar(GRAMMAR_DIR / f"{name}.scfg"), VIRAT_ALPHABET)
            for name in VIRAT_NAMES}


def test_virat_alphabet_is_the_grammars_terminals():
    terms = set()
    for name in VIRAT_NAMES:
        terms |= set(load_grammar(GRAMMAR_DIR / f"{name}.scfg").terminals)
    assert terms == set(VIRAT_ALPHABET)


@pytest.mark.parametrize("truth", ["delivery", "collection", "other"])
@pytest.mark.parametrize("seed", range(2))
def test_virat_true_activity_has_the_highest_prefix_likelihood(truth, seed):
    script = [a for a, count in SCRIPTS[truth] for _ in range(count)]
    assert len(script) == 60
    L = noisy(script, np.random.default_rng([seed, len(truth)]))
    parsers = {name: EarleyParser(c) for name, c in virat_grammars().items()}
    action = [t for t, a in enumerate(script) if a in ("load", "unload")]
    decisive = action[0] + 5 if action else len(script)
    for t, row in enumerate(L):
        values = {name: p.step(row) for name, p in parsers.items()}
        assert all(math.isfinite(v) for v in values.values())
        if truth != "other" and t >= decisive:
            rival = "collection" if truth == "delivery" else "delivery"
            assert values[truth] > values[rival], t
    assert max(values, key=values.get) == truth, values

