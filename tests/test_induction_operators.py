"""The Substitute and Merge operators, step by step on the thesis's Fig. 4.2 ((ab)^n)."""

import pytest

from stare.induction.rules import CountedGrammar, clean, merge, naive_grammar, prune, substitute


def _naive():
    return naive_grammar(["abababab"] * 6 + ["abacabab"])


def _as_dict(g: CountedGrammar):
    probs = g.probabilities()
    return {(lhs, "".join(rhs)): (round(c, 6), round(probs[lhs, rhs], 2))
            for lhs, rhs, c in g.rules}


def test_fig_4_2_step_by_step():
    g = _naive()
    assert _as_dict(g) == {("S", "abababab"): (6, 0.86), ("S", "abacabab"): (1, 0.14)}
    g = substitute(g, "ab", "X")
    g = substitute(g, "ac", "Y")
    g = substitute(g, "XX", "Z")
    # (b): S -> ZZ (6) [0.86] | XYZ (1) [0.14], X -> ab (27), Y -> ac (1), Z -> XX (13)
    assert _as_dict(g) == {("S", "ZZ"): (6, 0.86), ("S", "XYZ"): (1, 0.14),
                           ("X", "ab"): (27, 1.0), ("Y", "ac"): (1, 1.0), ("Z", "XX"): (13, 1.0)}
    g = merge(g, "X", "Y")
    # (c): S -> XXZ became S -> ZZ through Z -> XX, so S -> ZZ (7) [1.00]
    assert _as_dict(g) == {("S", "ZZ"): (7, 1.0), ("X", "ab"): (27, 0.96),
                           ("X", "ac"): (1, 0.04), ("Z", "XX"): (13, 1.0)}
    g = merge(g, "Z", "X")
    # (d): Z -> ab (27) [0.66] | ac (1) [0.02] | ZZ (13) [0.32]
    assert _as_dict(g) == {("S", "ZZ"): (7, 1.0), ("Z", "ab"): (27, 0.66),
                           ("Z", "ac"): (1, 0.02), ("Z", "ZZ"): (13, 0.32)}
    g = merge(g, "S", "Z")
    # (e): S -> SS (20) [0.42] | ab (27) [0.56] | ac (1) [0.02]
    assert _as_dict(g) == {("S", "SS"): (20, 0.42), ("S", "ab"): (27, 0.56),
                           ("S", "ac"): (1, 0.02)}


def test_substitute_given_count_and_errors():
    g = substitute(_naive(), "ab", "X", count=12.5)
    assert g.count("X", "ab") == 12.5
    with pytest.raises(ValueError, match="occurs in no rule"):
        substitute(_naive(), "bb", "X")
    with pytest.raises(ValueError, match="two or more"):
        substitute(_naive(), "a", "X")
    with pytest.raises(ValueError, match="not a new nonterminal"):
        substitute(_naive(), "ab", "S")
    with pytest.raises(ValueError, match="distinct nonterminals"):
        merge(_naive(), "S", "Q")


def test_merge_keeps_the_start_symbol_and_drops_self_units():
    g = substitute(naive_grammar(["abc", "aabcc"]), "abc", "X")
    assert _as_dict(g)[("S", "X")] == (1, 0.5)
    g = merge(g, "X", "S")  # S is kept whichever way round
    assert _as_dict(g) == {("S", "aSc"): (1, 0.33), ("S", "abc"): (2, 0.67)}


def test_prune_and_clean():
    g = CountedGrammar.of([("S", ("a", "X"), 99), ("S", ("b",), 1), ("X", ("b", "Y"), 1),
                           ("Y", ("Y", "a"), 1), ("X", ("c",), 1)])
    # Y never finishes: it goes, and so does the rule that uses it
    assert _as_dict(clean(g.rules)) == {("S", "aX"): (99, 0.99), ("S", "b"): (1, 0.01),
                                        ("X", "c"): (1, 1.0)}
    pruned = prune(g, 0.02)
    assert _as_dict(pruned) == {("S", "aX"): (99, 1.0), ("X", "c"): (1, 1.0)}
    assert prune(CountedGrammar.of([("S", ("S", "a"), 1)]), 0.01) is None
