"""The incremental Earley parser (stare.parser.EarleyParser) against exact values.

What is shown here:

* hand values: S -> S S | a (Catalan sentence probabilities, prefix = P(length >= n)),
  the thesis ROOM grammar, impossible input;
* exactness on random small grammars (left and right recursion, unit rules and unit
  cycles, SKIP) and on action-block grammars (``X -> X X | x | SKIP``, also critical
  ones): after every step the prefix and sentence likelihoods equal the independent
  slow reference (tests/reference.py) and the brute sums over all terminal strings;
* invariants: the next-symbol distribution sums to one, the scanned-mass identity,
  pruning gives a lower bound, scale invariance;
* forks are independent of each other and of the parser they came from;
* 100,000-step and long block inputs against closed forms, bounded chart size;
* argument errors, and the VIRAT grammars on synthetic noisy sequences.
"""

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from reference import (
    brute_inside,
    brute_prefix,
    g,
    inside,
    one_hot,
    prefix,
    random_grammar,
    random_likelihoods,
)

from stare.compiled import CompiledGrammar
from stare.grammar import (
    SKIP,
    GrammarError,
    expectation_matrix,
    is_nonterminal,
    spectral_radius,
)
from stare.parser import EarleyParser
from stare.scfg import load_grammar, parse_grammar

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


# --------------------------------------------------------------------- helpers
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


def check_against_reference(grammar, alphabet, L, *, brute=False, rel=1e-9) -> None:
    """Step an exact parser through L; compare every step with the reference DPs."""
    parser = EarleyParser(grammar, alphabet, prune=0.0)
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


def features(grammar) -> set[str]:
    """Which of the hard cases a grammar has."""
    out = set()
    units = set()
    for rule in grammar.rules:
        x, rhs = rule.lhs, rule.rhs
        if len(rhs) > 1 and rhs[0] == x:
            out.add("left")
        if len(rhs) > 1 and rhs[-1] == x:
            out.add("right")
        if len(rhs) == 1 and is_nonterminal(rhs[0]):
            units.add((x, rhs[0]))
        if SKIP in rhs:
            out.add("skip")
    if units:
        out.add("unit")
    closure = set(units)
    while True:
        more = {(a, d) for a, b in closure for c, d in units if b == c} - closure
        if not more:
            break
        closure |= more
    if any(a == b for a, b in closure):
        out.add("cycle")
    return out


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


def block_grammar(rng, alphabet):
    """A random grammar of action blocks ``B -> B B [p] | leaves``, like the VIRAT ones.

    S is one to three alternatives, each a sequence of blocks (sometimes with a
    terminal). Block recursion probabilities include the critical 0.5; a block
    sometimes also has a unit rule to another block or a right-recursive rule,
    so that not every block has the pure shape. Draws that would be
    supercritical (inconsistent) are rejected.
    """
    while True:
        grammar = _draw_block_grammar(rng, alphabet)
        if spectral_radius(expectation_matrix(grammar)) <= 1.0 + 1e-12:
            return grammar


def _draw_block_grammar(rng, alphabet):
    n_blocks = int(rng.integers(1, 4))
    blocks = [f"B{i}" for i in range(n_blocks)]
    leaves = [*alphabet, SKIP]
    lines = []
    alts = set()
    for _ in range(int(rng.integers(1, 4))):
        seq = [blocks[int(rng.integers(n_blocks))] for _ in range(int(rng.integers(1, 4)))]
        if rng.random() < 0.2:
            seq.insert(int(rng.integers(len(seq) + 1)), alphabet[int(rng.integers(len(alphabet)))])
        alts.add(tuple(seq))
    alts = sorted(alts)
    for rhs, w in zip(alts, rng.dirichlet([1.0] * len(alts)), strict=True):
        lines.append(f"S -> {' '.join(rhs)} {float(w)!r}")
    for i, b in enumerate(blocks):
        p = 0.5 if rng.random() < 0.5 else float(rng.uniform(0.05, 0.5))
        rhss = [(b, b)]
        picks = rng.permutation(len(leaves))[: int(rng.integers(1, len(leaves) + 1))]
        rhss += [(leaves[j],) for j in picks]
        if i + 1 < n_blocks and rng.random() < 0.3:
            rhss.append((blocks[i + 1],))  # unit rule into a later block
        if p < 0.5 and rng.random() < 0.3:
            rhss.append((leaves[int(rng.integers(len(leaves)))], b))  # right recursion
        rest = (1.0 - p) * rng.dirichlet([1.0] * (len(rhss) - 1))
        for rhs, w in zip(rhss, [p, *rest], strict=True):
            lines.append(f"{b} -> {' '.join(rhs)} {float(w)!r}")
    return g(*lines, name="blocks")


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


# --------------------------------------------------------------------- exactness
def test_random_grammars_equal_the_reference():
    """~200 seeded random grammars, soft input with zeros and missing rows, prune=0."""
    rng = np.random.default_rng(20261213)
    seen = dict.fromkeys(["left", "right", "unit", "cycle", "skip"], 0)
    brute_cases = impossible = 0
    for _ in range(200):
        grammar, alphabet, L = random_case(rng)
        for name in features(grammar):
            seen[name] += 1
        brute = len(alphabet) ** len(L) <= 32
        brute_cases += brute
        check_against_reference(grammar, alphabet, L, brute=brute)
        impossible += prefix(grammar, alphabet, L) == 0.0
    assert all(count >= 15 for count in seen.values()), seen
    assert brute_cases >= 50 and impossible >= 5, (brute_cases, impossible)


@given(seed=st.integers(0, 2**32 - 1), n_nonterminals=st.integers(1, 5),
       k=st.integers(1, 3), n=st.integers(1, 6), skip=st.booleans(),
       cycle=st.sampled_from([None, True, False]), max_len=st.integers(1, 4),
       zeros=st.sampled_from([0.0, 0.2, 0.5]))
def test_random_grammars_equal_the_reference_hypothesis(seed, n_nonterminals, k, n, skip,
                                                         cycle, max_len, zeros):
    rng = np.random.default_rng(seed)
    alphabet = ("a", "b", "c")[:k]
    grammar = random_grammar(rng, n_nonterminals, alphabet, max_len=max_len, skip=skip,
                             unit_cycle=cycle)
    L = random_likelihoods(rng, n, k, zero_prob=zeros, missing_prob=0.2)
    check_against_reference(grammar, alphabet, L, brute=k**n <= 16)


def test_block_grammars_equal_the_reference():
    """Action-block grammars (X -> X X | leaves), including critical blocks (p = 0.5)."""
    rng = np.random.default_rng(77)
    critical = 0
    for i in range(60):
        alphabet = ("a", "b", "c")[: 1 + i % 3]
        grammar = block_grammar(rng, alphabet)
        critical += any(r.rhs == (r.lhs, r.lhs) and r.prob == 0.5 for r in grammar.rules)
        L = random_likelihoods(rng, int(rng.integers(1, 7)), len(alphabet), zero_prob=0.1)
        check_against_reference(grammar, alphabet, L, brute=len(alphabet) ** len(L) <= 27)
    assert critical >= 15


@given(seed=st.integers(0, 2**32 - 1), k=st.integers(1, 3), n=st.integers(1, 7))
def test_block_grammars_equal_the_reference_hypothesis(seed, k, n):
    rng = np.random.default_rng(seed)
    alphabet = ("a", "b", "c")[:k]
    grammar = block_grammar(rng, alphabet)
    check_against_reference(grammar, alphabet, random_likelihoods(rng, n, k))


@pytest.mark.parametrize("directory", [GRAMMAR_DIR, THESIS_DIR], ids=["shipped", "thesis"])
@pytest.mark.parametrize("name", VIRAT_NAMES)
def test_virat_grammars_equal_the_reference_on_short_inputs(name, directory):
    grammar = load_grammar(directory / f"{name}.scfg")
    rng = np.random.default_rng(len(name))
    L = np.clip(rng.normal(0.3, 0.3, (7, len(VIRAT_ALPHABET))), 0.0, 1.0)
    check_against_reference(grammar, VIRAT_ALPHABET, L)


# --------------------------------------------------------------------- invariants
@pytest.mark.parametrize("prune, max_states", [(1e-12, None), (1e-6, None), (0.0, 3),
                                               (1e-3, 1)])
def test_pruning_keeps_the_distribution_normalised_and_bounds_below(prune, max_states):
    """With a beam the next-symbol distribution still sums to one and the prefix
    likelihood never exceeds the exact one (pruning only removes derivations)."""
    rng = np.random.default_rng(5)
    for _ in range(40):
        grammar, alphabet, L = random_case(rng)
        exact = EarleyParser(grammar, alphabet, prune=0.0)
        beam = EarleyParser(grammar, alphabet, prune=prune, max_states=max_states)
        for row in L:
            ex, be = feed(exact, row), feed(beam, row)
            assert be == NEG_INF or be <= ex + 1e-12 * max(1.0, abs(ex))
            nxt, end = beam.next_symbol_distribution()
            if math.isfinite(be):
                assert math.fsum(nxt) + end == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize("directory", [GRAMMAR_DIR, THESIS_DIR], ids=["shipped", "thesis"])
@pytest.mark.parametrize("name", VIRAT_NAMES)
@pytest.mark.parametrize("prune, tol", [(0.0, 1e-12), (1e-12, 1e-9)])
def test_virat_scanned_mass_identity(name, prune, tol, directory):
    """Exact charts satisfy the identity to rounding. With a beam the distribution is
    renormalised over the states kept, so the identity is off by log(kept mass), at
    most about prune x (states in the column): 1e-12 x ~1000 states."""
    grammar = load_grammar(directory / f"{name}.scfg")
    rng = np.random.default_rng(3)
    parser = EarleyParser(grammar, VIRAT_ALPHABET, prune=prune)
    for _ in range(60):
        row = np.clip(rng.normal(0.15, 0.1, len(VIRAT_ALPHABET)), 0.01, 1.0)
        row[rng.integers(len(row))] = np.clip(rng.normal(0.85, 0.1), 0.01, 1.0)
        before, before_next = parser.prefix_log_likelihood, parser.next_symbol_distribution()[0]
        parser.step(row)
        check_step_invariants(parser, before, before_next, row, tol=tol)


# --------------------------------------------------------------------- forks
FORK_GRAMMARS = {
    "blocks": (g("S -> S S 0.3", "S -> a 0.4", "S -> b 0.2", "S -> SKIP 0.1"), ("a", "b")),
    "mixed": (g("S -> A B 0.6", "S -> S A 0.3", "S -> B 0.1", "A -> a A 0.4", "A -> a 0.5",
                "A -> SKIP 0.1", "B -> b 0.6", "B -> A 0.2", "B -> B B 0.2"), ("a", "b", "c")),
    "delivery": (load_grammar(GRAMMAR_DIR / "delivery.scfg"), VIRAT_ALPHABET),
}


@pytest.mark.parametrize("prune", [0.0, 1e-12])
@pytest.mark.parametrize("name", sorted(FORK_GRAMMARS))
def test_forks_are_independent(name, prune):
    """A random tree of forks, stepped in random interleaved order, each checked
    after every step (all of them) against a fresh parser fed the same rows."""
    grammar, alphabet = FORK_GRAMMARS[name]
    compiled = CompiledGrammar(grammar, alphabet)
    rng = np.random.default_rng(11)

    def row():
        r = rng.random(len(alphabet))
        return r if rng.random() > 0.1 else None

    def fresh(rows):
        p = EarleyParser(compiled, prune=prune)
        for r in rows:
            p.step(r)
        return p

    root = EarleyParser(compiled, prune=prune)
    entries = [(root, fresh([]), [])]  # (parser, its fresh twin, rows fed so far)
    ticks = 80 if name == "delivery" else 200
    for _tick in range(ticks):
        if rng.random() < 0.05 and len(entries) < 7:
            parser, _, rows = entries[int(rng.integers(len(entries)))]
            entries.append((parser.fork(), fresh(rows), list(rows)))
        else:
            pick = 0 if rng.random() < 0.35 else int(rng.integers(len(entries)))
            parser, twin, rows = entries[pick]
            r = row()
            assert close_logs(parser.step(r), twin.step(r))
            rows.append(r)
        for parser, twin, _ in entries:
            assert_same_state(snapshot(parser), snapshot(twin))
    assert len(entries) >= 4
    if name != "delivery":
        assert max(len(rows) for _, _, rows in entries) > 70  # buffers regrown, columns freed


def test_fork_leaves_the_original_unchanged():
    grammar, alphabet = FORK_GRAMMARS["mixed"]
    rng = np.random.default_rng(12)
    rows = rng.random((130, 3))
    p = EarleyParser(grammar, alphabet)
    for r in rows[:70]:
        p.step(r)
    frozen = snapshot(p)
    f = p.fork()
    assert_same_state(snapshot(f), frozen)
    for r in rng.random((30, 3)):
        f.step(r)
    assert_same_state(snapshot(p), frozen)
    p.step(rows[70])  # the original after its fork went ahead
    twin = EarleyParser(grammar, alphabet)
    for r in rows[:71]:
        twin.step(r)
    assert_same_state(snapshot(p), snapshot(twin))


def test_many_forks_of_one_parser_with_different_inputs():
    grammar = load_grammar(GRAMMAR_DIR / "collection.scfg")
    compiled = CompiledGrammar(grammar, VIRAT_ALPHABET)
    rng = np.random.default_rng(13)
    common = rng.random((12, 7))
    base = EarleyParser(compiled)
    for r in common:
        base.step(r)
    frozen = snapshot(base)
    forks = [base.fork() for _ in range(8)]
    inputs = [rng.random((24, 7)) * rng.random() for _ in forks]
    inputs[3][5] = 0.0  # one fork becomes impossible
    for t in range(24):
        for f, rows in zip(forks, inputs, strict=True):
            f.step(rows[t])
    assert_same_state(snapshot(base), frozen)
    for f, rows in zip(forks, inputs, strict=True):
        twin = EarleyParser(compiled)
        for r in np.concatenate([common, rows]):
            twin.step(r)
        assert_same_state(snapshot(f), snapshot(twin))
    assert forks[3].prefix_log_likelihood == NEG_INF
    assert len({snapshot(f)[0] for f in forks}) == 8


def test_fork_of_dead_parser_and_history():
    dead = EarleyParser(ROOM, ROOM_ALPHABET)
    dead.step([0.0, 1.0, 0.0])
    f = dead.fork()
    assert f.step([1.0, 0.0, 0.0]) == NEG_INF and dead.n_steps == 1 and f.n_steps == 2
    # Each fork keeps its own observations for viterbi().
    p = EarleyParser(ROOM, ROOM_ALPHABET)
    p.step([1.0, 0.1, 0.1])
    f = p.fork()
    for r in one_hot(ROOM_ALPHABET, "meet exit".split()):
        f.step(r)
    for r in one_hot(ROOM_ALPHABET, "enter meet exit exit".split()):
        p.step(r)
    assert f.viterbi().symbols == ("enter", "meet", "exit")
    assert f.viterbi().log_probability == pytest.approx(math.log(0.3), rel=1e-12)
    assert p.viterbi().symbols == tuple("enter enter meet exit exit".split())
    assert p.viterbi().log_probability == pytest.approx(math.log(0.21), rel=1e-12)
    quiet = EarleyParser(ROOM, ROOM_ALPHABET, keep_history=False)
    quiet.step([1.0, 0.0, 0.0])
    with pytest.raises(RuntimeError, match="keep_history"):
        quiet.fork().viterbi()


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


# --------------------------------------------------------------------- argument errors
@pytest.mark.parametrize("bad", [
    [0.5], [0.5, 0.5, 0.5], [[0.5, 0.5]], 0.5, [],
])
def test_wrong_vector_length(bad):
    parser = EarleyParser(g("S -> a 0.5", "S -> b 0.5"), ("a", "b"))
    with pytest.raises(ValueError, match="expected 2 likelihoods"):
        parser.step(bad)
    assert parser.n_steps == 0


@pytest.mark.parametrize("bad", [[-0.1, 0.5], [math.nan, 0.5], [math.inf, 0.5],
                                 [0.5, -math.inf]])
def test_bad_likelihood_values(bad):
    parser = EarleyParser(g("S -> a 0.5", "S -> b 0.5"), ("a", "b"))
    parser.step([1.0, 0.0])
    before = snapshot(parser)
    with pytest.raises(ValueError, match="finite and non-negative"):
        parser.step(bad)
    assert_same_state(snapshot(parser), before)  # a rejected row changes nothing
    assert len(parser._history) == 1


@pytest.mark.parametrize("prune", [-1e-12, 1.0, 1.5, math.nan, math.inf, -math.inf])
def test_bad_prune(prune):
    with pytest.raises(ValueError, match="prune must be in"):
        EarleyParser(SS, ["a"], prune=prune)


@pytest.mark.parametrize("max_states", [0, -1])
def test_bad_max_states(max_states):
    with pytest.raises(ValueError, match="max_states must be a positive integer"):
        EarleyParser(SS, ["a"], max_states=max_states)


def test_extreme_but_valid_arguments():
    EarleyParser(SS, ["a"], prune=0.0)
    EarleyParser(SS, ["a"], prune=0.999, max_states=1).step([1.0])
    EarleyParser(SS, ["a", "b", "z"]).step([1.0, 0.0, 0.0])  # extra symbols are fine


def test_alphabet_errors():
    with pytest.raises(GrammarError, match="'meet'") as info:
        EarleyParser(ROOM, ("enter", "exit"))
    assert "not in the alphabet" in str(info.value)
    with pytest.raises(GrammarError, match="'unload'"):
        EarleyParser(load_grammar(GRAMMAR_DIR / "delivery.scfg"),
                     tuple(a for a in VIRAT_ALPHABET if a != "unload"))
    with pytest.raises(ValueError, match="more than once") as info:
        EarleyParser(ROOM, ("enter", "meet", "exit", "meet"))
    assert "meet" in str(info.value)
    with pytest.raises(ValueError, match="empty"):
        EarleyParser(ROOM, ())
    with pytest.raises(ValueError, match="alphabet"):
        EarleyParser(ROOM)
    compiled = CompiledGrammar(ROOM, ROOM_ALPHABET)
    assert EarleyParser(compiled).alphabet == ROOM_ALPHABET
    assert EarleyParser(compiled, list(ROOM_ALPHABET)).alphabet == ROOM_ALPHABET
    with pytest.raises(ValueError, match="differs"):
        EarleyParser(compiled, ("exit", "meet", "enter"))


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


# --------------------------------------------------------------------- the state cap
@pytest.mark.parametrize("cap", [1, 4])
def test_max_states_caps_origins_per_dotted_rule(cap):
    """max_states keeps at most that many origins per dotted rule and per block, so a
    column holds at most cap x (dotted rules + blocks) states however long the input,
    while without a cap the column grows with the input."""
    compiled = CompiledGrammar(load_grammar(GRAMMAR_DIR / "delivery.scfg"), VIRAT_ALPHABET)
    capped = EarleyParser(compiled, prune=0.0, max_states=cap)
    free = EarleyParser(compiled, prune=0.0)
    rng = np.random.default_rng(0)
    bound = cap * (compiled.n_dots + compiled.n_blocks)
    most = most_free = 0
    for row in np.clip(rng.normal(0.15, 0.1, (100, 7)), 0.01, 1.0):
        capped.step(row)
        free.step(row)
        most, most_free = max(most, capped.n_states), max(most_free, free.n_states)
        assert capped.prefix_log_likelihood <= free.prefix_log_likelihood + 1e-9
    assert most <= bound
    assert most_free > bound
