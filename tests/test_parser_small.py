"""The plain-Python step for small charts (stare.parsing.small) against the array step.

Each input is parsed twice, once with the small step allowed and once with every step
through the array step, under each beam; every output of every step must agree to
1e-12 relative (the two add a matrix product's terms in possibly different orders), and
the small step must really have run.
"""

import numpy as np
import pytest
from reference import random_grammar, random_likelihoods

import stare.parsing.chart as chart
import stare.parsing.small as small
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import parse_grammar
from stare.parsing.earley import EarleyParser

ALPHABET = ("a", "b", "c")
BEAMS = [dict(prune=0.0), dict(), dict(max_states=2), dict(group_prune=1e-3, prune=1e-6)]
ROOM = "S -> ROOM [1.0]\nROOM -> enter ROOM exit [0.7] | enter meet exit [0.3]\n"


def _outputs(grammar, alphabet, lik, monkeypatch, allow, **kw):
    taken = [0]
    with monkeypatch.context() as m:
        if allow:
            def counted(*args):
                taken[0] += 1
                return small.advance_small(*args)
            m.setattr(chart, "advance_small", counted)
        else:
            m.setattr(chart, "applies", lambda *args: False)
        parser = EarleyParser(grammar, alphabet, **kw)
        out = []
        for row in lik:
            parser.step(row)
            nxt, end = parser.next_symbol_distribution()
            out.append([parser.prefix_log_likelihood, parser.sentence_log_likelihood(),
                        parser.max_forward_log_probability, end, parser.n_states, *nxt])
    return np.array(out), taken[0]


def _same(a, b):
    assert a.shape == b.shape
    finite = np.isfinite(b)
    assert np.array_equal(np.isfinite(a), finite)
    assert np.array_equal(a[~finite], b[~finite])
    np.testing.assert_allclose(a[finite], b[finite], rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize("beam", BEAMS, ids=["exact", "default", "max2", "group"])
def test_small_step_equals_array_step_on_random_grammars(monkeypatch, beam):
    """Grammars whose every step the small step takes (no rule ending in a nonterminal,
    no closed-form block; left recursion and unit cycles among them), and grammars it
    takes a few first steps of, where the two steps then take turns on one chart."""
    rng = np.random.default_rng(31)
    whole = turns = 0
    for _ in range(300):
        g = random_grammar(rng, int(rng.integers(2, 5)), ALPHABET)
        compiled = CompiledGrammar(g, ALPHABET)
        every = compiled.n_blocks == 0 and not compiled.dot_near_complete.any()
        if (every and whole >= 6) or (not every and turns >= 2):
            continue
        lik = random_likelihoods(rng, 40, len(ALPHABET))
        fast, taken = _outputs(compiled, None, lik, monkeypatch, True, **beam)
        if not taken:
            continue
        slow, _ = _outputs(compiled, None, lik, monkeypatch, False, **beam)
        _same(fast, slow)
        whole += every
        turns += not every
        if whole >= 6 and turns >= 2:
            break
    assert whole >= 6 and turns >= 2, (whole, turns)


def test_small_step_on_room_past_collection(monkeypatch):
    """ROOM's nested input keeps a column per open ``enter``: long enough for collection."""
    rng = np.random.default_rng(5)
    g = parse_grammar(ROOM, "room")
    alphabet = ("enter", "meet", "exit")
    truth = [0] * 70 + [1] + [2] * 70
    lik = np.clip(rng.normal(0.15, 0.1, (len(truth), 3)), 0.01, 1.0)
    lik[np.arange(len(truth)), truth] = np.clip(rng.normal(0.85, 0.1, len(truth)), 0.01, 1.0)
    fast, taken = _outputs(g, alphabet, lik, monkeypatch, True)
    slow, _ = _outputs(g, alphabet, lik, monkeypatch, False)
    assert np.array_equal(fast, slow)  # no matrix product differs here: bit for bit
    assert taken == len(truth)


def test_pairwise_sum_is_numpy_sum():
    rng = np.random.default_rng(2)
    for n in range(0, 300):
        x = rng.uniform(0, 1, n) * 10.0 ** rng.uniform(-8, 8, n)
        assert small.pairwise_sum(x.tolist()) == float(x.sum())


def test_positional_chart_fields_follow_the_slots():
    from stare.parsing.store import Chart

    values = list(range(len(Chart.__slots__)))
    fast = Chart.of(*values)
    slow = Chart(**dict(zip(Chart.__slots__, values, strict=True)))
    assert [getattr(fast, n) for n in Chart.__slots__] == values
    assert [getattr(slow, n) for n in Chart.__slots__] == values
