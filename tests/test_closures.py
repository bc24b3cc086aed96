"""The grammar closures in array code (stare.grammar.closures) against the computations they
replace, and the parsers on the sparse layouts against the reference parser.

The old computations are kept here, small and slow: the dense solve (I - P)^-1 and the
pure-Python max-plus Floyd-Warshall that the Viterbi tables ran on every call.
"""

from __future__ import annotations

import gc
import math

import numpy as np
import pytest
from parser_helpers import check_against_reference, random_case
from reference import (
    derivation_log_prob,
    random_grammar,
    random_likelihoods,
    viterbi_brute,
)
from scipy.sparse import csr_array

from stare.grammar import closures
from stare.grammar.checks import _productive
from stare.grammar.closures import max_closure, max_closure_into, relation, sum_closure
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import (
    Grammar,
    GrammarError,
    Rule,
    expectation_matrix,
    is_nonterminal,
    spectral_radius,
)
from stare.grammar.reader import load_grammar, parse_grammar
from stare.parsing.earley import EarleyParser
from stare.parsing.viterbi import tables
from stare.parsing.viterbi.search import viterbi_parse

NEG_INF = float("-inf")
DUMMY = Grammar("dummy", (Rule("S", ("a",), 1.0),), "dummy.scfg")


def old_max_closure(weights: list[list[float]]):
    """The Floyd-Warshall triple loop the Viterbi tables used to run (verbatim)."""
    n = len(weights)
    dist = [row[:] for row in weights]
    hop = [[y if dist[z][y] > NEG_INF else -1 for y in range(n)] for z in range(n)]
    for z in range(n):
        if dist[z][z] < 0.0:
            dist[z][z] = 0.0
            hop[z][z] = z
    for k in range(n):
        dk = dist[k]
        for z in range(n):
            dzk = dist[z][k]
            if dzk == NEG_INF:
                continue
            dz, hz = dist[z], hop[z]
            for y in range(n):
                s = dzk + dk[y]
                if s > dz[y]:
                    dz[y] = s
                    hz[y] = hz[k]
    return dist, hop


def random_relation(rng, n: int) -> dict[tuple[int, int], float]:
    """A random sparse substochastic relation: chains, self-loops and cycles of any size."""
    pairs: dict[tuple[int, int], float] = {}
    for x in range(n):
        for y in rng.choice(n, size=int(rng.integers(0, 4)), replace=False):
            pairs[(x, int(y))] = float(rng.uniform(0.05, 1.0))
        if rng.random() < 0.3 and x + 1 < n:
            pairs[(x, x + 1)] = float(rng.uniform(0.05, 1.0))  # a chain link
    sums = np.zeros(n)
    for (x, _), v in pairs.items():
        sums[x] += v
    scale = rng.uniform(0.5, 0.98, size=n) / np.maximum(sums, 1e-300)
    return {(x, y): v * min(1.0, scale[x]) for (x, y), v in pairs.items()}


def reachability(edges: np.ndarray) -> np.ndarray:
    """x =>* y in the relation (reflexive), by boolean products to a fixed point."""
    reach = np.eye(len(edges), dtype=bool)
    while True:
        more = reach | ((reach.astype(int) @ edges.astype(int)) > 0)
        if (more == reach).all():
            return reach
        reach = more


def grammar_relations(grammar: Grammar) -> tuple[dict, dict, int]:
    """The left-corner and unit relations of a grammar, as CompiledGrammar builds them."""
    nt = {x: i for i, x in enumerate(grammar.nonterminals)}
    left: dict = {}
    unit: dict = {}
    for rule in grammar.rules:
        if is_nonterminal(rule.rhs[0]):
            key = (nt[rule.lhs], nt[rule.rhs[0]])
            left[key] = left.get(key, 0.0) + rule.prob
            if len(rule.rhs) == 1:
                unit[key] = unit.get(key, 0.0) + rule.prob
    return left, unit, len(nt)


def relations(seed: int):
    """Random relations and the relations of random grammars with cycles and recursion."""
    rng = np.random.default_rng(seed)
    for _ in range(6):
        n = int(rng.integers(1, 40))
        yield random_relation(rng, n), n
    for size in (2, 4, 7):
        grammar = random_grammar(rng, size, ("a", "b"), unit_cycle=True, max_extra=4)
        left, unit, n = grammar_relations(grammar)
        yield left, n
        yield unit, n


@pytest.fixture
def sparse_layout(monkeypatch):
    """Every grammar takes the large-grammar path (components, Dijkstra, sparse arrays)."""
    monkeypatch.setattr(closures, "DENSE_MAX", 0)
    monkeypatch.setattr(closures, "FLOYD_MAX", 0)


@pytest.mark.parametrize("seed", range(12))
def test_sum_closure_equals_the_dense_solve(seed, sparse_layout):
    for pairs, n in relations(seed):
        p = relation(pairs, n)
        want = np.linalg.solve(np.eye(n) - p.toarray(), np.eye(n))
        got = sum_closure(p, DUMMY, "test")
        assert isinstance(got, csr_array)
        np.testing.assert_allclose(got.toarray(), want, rtol=1e-12, atol=1e-14)
        assert ((got.toarray() > 0) == reachability(p.toarray() > 0)).all()


def test_small_grammars_keep_the_dense_solve():
    for pairs, n in relations(99):
        p = relation(pairs, n)
        want = np.maximum(np.linalg.solve(np.eye(n) - p.toarray(), np.eye(n)), 0.0)
        got = sum_closure(p, DUMMY, "test")
        assert isinstance(got, np.ndarray)
        assert np.array_equal(got, want)


def log_relation(pairs: dict, n: int) -> tuple[csr_array, list[list[float]]]:
    logs = {k: math.log(v) for k, v in pairs.items()}
    dense = [[NEG_INF] * n for _ in range(n)]
    for (x, y), v in logs.items():
        dense[x][y] = v
    return relation(logs, n), dense


def follow(hop: np.ndarray, z: int, y: int, n: int) -> list[int]:
    """The chain z => ... => y that the first-hop table ``hop[z, y]`` spells out."""
    path = [z]
    while path[-1] != y:
        path.append(int(hop[path[-1], y]))
        assert len(path) <= n + 1, "the hops go round a cycle"
    return path


@pytest.mark.parametrize("seed", range(12))
def test_max_closure_equals_floyd_warshall(seed, sparse_layout):
    for pairs, n in relations(seed):
        logw, dense = log_relation(pairs, n)
        want, _ = old_max_closure(dense)
        want = np.array(want)
        got = max_closure(logw, DUMMY, "test").toarray()
        reach = want > NEG_INF
        assert (reach == reachability(np.array(dense) > NEG_INF)).all()
        rows = max_closure(logw, DUMMY, "test")
        mask = np.zeros((n, n), dtype=bool)
        mask[np.repeat(np.arange(n), np.diff(rows.indptr)), rows.indices] = True
        assert (mask == reach).all()  # stored entries, the zeros of log 1 included
        np.testing.assert_allclose(got[reach], want[reach], rtol=1e-12, atol=1e-12)
        # By the end, with first hops that rebuild a best chain.
        best, hop = max_closure_into(logw, DUMMY, "test")
        np.testing.assert_allclose(best.toarray().T[reach], want[reach], rtol=1e-12, atol=1e-12)
        hop_dense = hop.toarray().T
        for z, y in zip(*np.nonzero(reach), strict=True):
            path = follow(hop_dense, int(z), int(y), n)
            score = sum(dense[a][b] for a, b in zip(path, path[1:], strict=False))
            assert score == pytest.approx(want[z, y], rel=1e-12, abs=1e-12)


def test_small_grammars_keep_floyd_warshall_exactly():
    for pairs, n in relations(7):
        logw, dense = log_relation(pairs, n)
        want, want_hop = old_max_closure(dense)
        best, hop = max_closure_into(logw, DUMMY, "test")
        reach = np.array(want) > NEG_INF
        assert np.array_equal(best.toarray().T[reach], np.array(want)[reach])
        assert np.array_equal(hop.toarray().T[reach], np.array(want_hop)[reach])


@pytest.mark.parametrize("seed", range(40))
def test_sparse_layout_parses_equal_the_reference(seed, sparse_layout):
    """Prefix and sentence probabilities at every step, prune=0, on the sparse layout."""
    rng = np.random.default_rng(7000 + seed)
    for _ in range(3):
        grammar, alphabet, obs = random_case(rng)
        compiled = CompiledGrammar(grammar, alphabet)
        assert not isinstance(compiled.left_closure, np.ndarray)
        check_against_reference(grammar, alphabet, obs, brute=False)


@pytest.mark.parametrize("seed", range(25))
def test_sparse_layout_viterbi_equals_brute_force(seed, sparse_layout):
    rng = np.random.default_rng(8000 + seed)
    alphabet = ("a", "b", "c")
    for size in (2, 3, 5):
        grammar = random_grammar(rng, size, alphabet, unit_cycle=bool(seed % 2))
        for n in range(1, 6):
            obs = random_likelihoods(rng, n, 3, zero_prob=0.2, missing_prob=0.2)
            result = viterbi_parse(grammar, alphabet, obs, prune=0.0)
            want_log, _ = viterbi_brute(grammar, alphabet, obs)
            if want_log == NEG_INF:
                assert result.log_probability == NEG_INF
            else:
                assert result.log_probability == pytest.approx(want_log, rel=1e-9, abs=1e-12)
                # The tree, unit chains rebuilt from the hops, has that probability.
                tree_log = derivation_log_prob(grammar, alphabet, obs, as_tuple(result.tree))
                assert tree_log == pytest.approx(want_log, rel=1e-9, abs=1e-12)


def as_tuple(tree):
    """ParseTree -> the reference's nested tuples (symbol, start, end, children)."""
    out = {}
    for node in reversed(list(tree._walk())):
        out[id(node)] = (node.symbol, node.start, node.end,
                         tuple(out[id(c)] for c in node.children))
    return out[id(tree)]


def chain_text(n: int, k: int = 5) -> str:
    """A left-recursive sequence of a unit chain of n nonterminals (the benchmark's shape)."""
    lines = ["S -> S X1 [0.5] | X1 [0.5]"]
    lines += [f"X{i} -> X{i + 1} [0.5] | t{i % k} [0.5]" for i in range(1, n)]
    lines.append(f"X{n} -> t{n % k} [1.0]")
    return "\n".join(lines) + "\n"


def test_large_grammar_layouts_agree(monkeypatch):
    """A 600-nonterminal unit chain parsed on its sparse layout and forced dense."""
    alphabet = tuple(f"t{i}" for i in range(5))
    obs = np.random.default_rng(3).uniform(0.05, 1.0, size=(8, 5))
    out = []
    for dense in (False, True):
        if dense:
            monkeypatch.setattr(closures, "DENSE_MAX", 10**6)
            monkeypatch.setattr(closures, "FLOYD_MAX", 10**6)
        grammar = parse_grammar(chain_text(600), "chain")
        parser = EarleyParser(grammar, alphabet, prune=0.0)
        assert isinstance(parser.compiled.left_closure, np.ndarray) == dense
        prefixes = [parser.step(row) for row in obs]
        v = viterbi_parse(grammar, alphabet, obs, prune=0.0)
        out.append((prefixes, parser.sentence_log_likelihood(), v.log_probability, v.symbols))
    (p1, s1, v1, sym1), (p2, s2, v2, sym2) = out
    np.testing.assert_allclose(p1, p2, rtol=1e-12)
    assert s1 == pytest.approx(s2, rel=1e-12) and v1 == pytest.approx(v2, rel=1e-12)
    assert sym1 == sym2


# ------------------------------------------------------------------------ limits


def test_too_large_closure_is_refused_naming_file_size_and_limit(tmp_path, monkeypatch):
    path = tmp_path / "chain.scfg"
    path.write_text(chain_text(40), encoding="utf-8")
    grammar = load_grammar(path)
    monkeypatch.setattr(closures, "DENSE_MAX", 10)
    monkeypatch.setattr(closures, "MAX_ENTRIES", 500)
    with pytest.raises(GrammarError) as info:
        CompiledGrammar(grammar, tuple(f"t{i}" for i in range(5)))
    text = str(info.value)
    assert text.startswith(str(path)) and "left-corner closure" in text
    assert "would hold at least" in text and "limit of 500" in text
    monkeypatch.setattr(closures, "FLOYD_MAX", 10)
    with pytest.raises(GrammarError, match="limit of 500"):
        viterbi_parse(grammar, tuple(f"t{i}" for i in range(5)), np.ones((2, 5)))


def test_too_large_cycle_is_refused(monkeypatch):
    grammar = parse_grammar("S -> X1 [0.4] | a [0.6]\nX1 -> X2 [0.4] | a [0.6]\n"
                            "X2 -> S [0.4] | a [0.6]\n", "cycle")
    monkeypatch.setattr(closures, "DENSE_MAX", 0)
    monkeypatch.setattr(closures, "MAX_CYCLE", 2)
    with pytest.raises(GrammarError, match="cycle of 3 mutually recursive nonterminals.*"
                                           "limit of 2"):
        CompiledGrammar(grammar, ("a",))


@pytest.mark.parametrize("pairs", [{(0, 0): 1.0}, {(0, 1): 1.0, (1, 0): 1.0}])
def test_probability_one_cycles_are_refused_on_both_layouts(pairs, monkeypatch):
    for dense_max in (10, 0):
        monkeypatch.setattr(closures, "DENSE_MAX", dense_max)
        with pytest.raises(GrammarError, match="cycle of probability 1"):
            sum_closure(relation(pairs, 2), DUMMY, "unit-production")


# -------------------------------------------------------------- tables, checks


def test_viterbi_tables_are_built_once_per_grammar_and_freed_with_it():
    grammar = parse_grammar("S -> S A [0.3] | A [0.7]\nA -> a [0.5] | B [0.5]\nB -> b [1.0]\n",
                            "shared")
    alphabet = ("a", "b")
    first = tables.tables_for(grammar, alphabet)
    viterbi_parse(grammar, alphabet, np.ones((3, 2)))
    assert tables.tables_for(grammar, alphabet) is first
    # Every track's parser over one compiled grammar shares them at its end.
    compiled = CompiledGrammar(grammar, alphabet)
    parsers = [EarleyParser(compiled) for _ in range(2)]
    for parser in parsers:
        parser.step([0.9, 0.2])
        parser.viterbi()
    assert tables.tables_for(compiled.grammar, alphabet) is first
    assert tables.tables_for(grammar, ("b", "a")) is not first  # per alphabet
    key = id(grammar)
    del grammar, compiled, parsers, parser, first
    gc.collect()
    assert key not in tables._CACHE


def naive_productive(grammar: Grammar) -> set[str]:
    done: set[str] = set()
    while True:
        more = {r.lhs for r in grammar.rules
                if all(not is_nonterminal(s) or s in done for s in r.rhs)} - done
        if not more:
            return done
        done |= more


def test_productive_worklist_equals_the_fixed_point():
    rng = np.random.default_rng(5)
    for _ in range(200):
        names = [f"X{i}" for i in range(int(rng.integers(1, 8)))]
        rules = []
        for x in names:
            for _ in range(int(rng.integers(1, 4))):
                rhs = tuple(names[int(rng.integers(len(names)))] if rng.random() < 0.6 else "a"
                            for _ in range(int(rng.integers(1, 4))))
                rules.append(Rule(x, rhs, 0.5))
        grammar = Grammar("p", tuple(rules), start=names[0])
        assert _productive(grammar) == naive_productive(grammar)


def test_spectral_radius_of_sparse_equals_dense():
    rng = np.random.default_rng(11)
    for _ in range(30):
        grammar = random_grammar(rng, int(rng.integers(1, 8)), ("a", "b"), max_radius=2.0)
        dense = expectation_matrix(grammar)
        sparse = expectation_matrix(grammar, sparse=True)
        assert np.array_equal(sparse.toarray(), dense)
        assert spectral_radius(sparse) == pytest.approx(spectral_radius(dense), rel=1e-12)
