"""Parser forks are independent of each other and of the parser they came from."""

import math

import numpy as np
import pytest
from parser_helpers import (
    GRAMMAR_DIR,
    NEG_INF,
    ROOM,
    ROOM_ALPHABET,
    VIRAT_ALPHABET,
    assert_same_state,
    close_logs,
    snapshot,
)
from reference import g, one_hot

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import load_grammar
from stare.parsing.earley import EarleyParser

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
    assert f._history is p._history  # shared until one of them steps: a fork copies nothing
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



def test_parsers_of_one_grammar_share_column_0_and_stay_independent():
    """Every parser of a compiled grammar starts from one shared chart (built once); parsers
    stepped in turn with different inputs give what parsers of separate compilations give."""
    compiled = CompiledGrammar(ROOM, ROOM_ALPHABET)
    a, b = EarleyParser(compiled), EarleyParser(compiled)
    assert a._chart is b._chart
    assert EarleyParser(compiled, prune=0.0)._chart is not a._chart
    alone = [EarleyParser(CompiledGrammar(ROOM, ROOM_ALPHABET)) for _ in range(2)]
    rng = np.random.default_rng(3)
    for _ in range(12):
        rows = rng.uniform(0.05, 1.0, (2, 3))
        for shared, own, row in zip((a, b), alone, rows, strict=True):
            assert shared.step(row) == own.step(row)
            assert_same_state(snapshot(shared), snapshot(own))
