"""Tests for the `.scfg` reader and its checks (stare.scfg) and the grammar analysis helpers."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stare.grammar import (
    SKIP,
    Grammar,
    GrammarError,
    GrammarWarning,
    Rule,
    expectation_matrix,
    spectral_radius,
    termination_probabilities,
)
from stare.scfg import load_grammar, parse_grammar

GRAMMARS = Path(__file__).resolve().parents[1] / "pipelines" / "virat" / "grammars"
THESIS_GRAMMARS = GRAMMARS.parent / "grammars-thesis"
VIRAT_TERMINALS = {"getout", "open", "unload", "load", "close", "getin", "wander"}

EXAMPLE = """\
# Collection activity
S -> BEFORE LOAD AFTER [0.50]
   | BEFORE LOAD [0.25]
   | LOAD AFTER [0.25]
LOAD -> LOAD LOAD [0.5] | load [0.4] | SKIP [0.1]
BEFORE -> getout [1.0]
AFTER -> getin [1.0]
"""


def parse(text: str) -> Grammar:
    return parse_grammar(text, "test", "test.scfg")


def error_for(text: str) -> GrammarError:
    with pytest.raises(GrammarError) as info:
        parse(text)
    return info.value


def assert_error(text: str, line: int, column: int, *fragments: str) -> GrammarError:
    """Parsing ``text`` fails at ``line:column`` with a message containing ``fragments``."""
    error = error_for(text)
    assert (error.line, error.column) == (line, column), str(error)
    assert error.source == "test.scfg"
    assert str(error).startswith(f"test.scfg:{line}:{column}: ")
    for fragment in fragments:
        assert fragment in error.message, error.message
    return error


def triples(grammar: Grammar) -> list[tuple[str, tuple[str, ...], float, int, int]]:
    return [(r.lhs, r.rhs, r.prob, r.line, r.column) for r in grammar.rules]


# ------------------------------------------------------------------ parsing


def test_example_parses_to_rules_with_locations():
    grammar = parse(EXAMPLE)
    assert grammar.name == "test"
    assert grammar.source == "test.scfg"
    assert triples(grammar) == [
        ("S", ("BEFORE", "LOAD", "AFTER"), 0.5, 2, 1),
        ("S", ("BEFORE", "LOAD"), 0.25, 3, 6),
        ("S", ("LOAD", "AFTER"), 0.25, 4, 6),
        ("LOAD", ("LOAD", "LOAD"), 0.5, 5, 1),
        ("LOAD", ("load",), 0.4, 5, 27),
        ("LOAD", (SKIP,), 0.1, 5, 40),
        ("BEFORE", ("getout",), 1.0, 6, 1),
        ("AFTER", ("getin",), 1.0, 7, 1),
    ]
    assert grammar.nonterminals == ("S", "LOAD", "BEFORE", "AFTER")
    assert grammar.terminals == ("load", "getout", "getin")
    assert grammar.uses_skip


def test_alternatives_on_one_line_and_on_continuation_lines_agree():
    same_line = parse("S -> a [0.5] | B [0.5]\nB -> b [0.25] | c [0.75]\n")
    continued = parse("S -> a [0.5]\n  | B [0.5]\nB -> b [0.25]\n\t| c [0.75]\n")
    assert [str(r) for r in same_line.rules] == [str(r) for r in continued.rules]
    assert [(r.line, r.column) for r in continued.rules] == [(1, 1), (2, 5), (3, 1), (4, 4)]


def test_continuation_lines_may_mix_with_same_line_alternatives_and_comments():
    grammar = parse("S -> a [0.25] | b [0.25]  # two here\n\n# a comment\n   | c [0.25] | d [0.25]")
    assert [r.rhs for r in grammar.rules] == [("a",), ("b",), ("c",), ("d",)]
    assert [(r.line, r.column) for r in grammar.rules] == [(1, 1), (1, 17), (4, 6), (4, 17)]


def test_rules_for_one_lhs_may_be_spread_over_lines():
    grammar = parse("S -> a [0.5]\nS -> B [0.5]\nB -> b [1]\n")
    assert [r.prob for r in grammar.rules_for("S")] == [0.5, 0.5]


def test_comments_blank_lines_crlf_and_tabs():
    text = (
        "# header\r\n\r\nS\t->\tA b [0.5]\t# trailing comment\r\n"
        "\t|\tb [0.5]\r\nA -> a [1]#x\r\n"
    )
    grammar = parse(text)
    assert triples(grammar) == [
        ("S", ("A", "b"), 0.5, 3, 1),
        ("S", ("b",), 0.5, 4, 4),
        ("A", ("a",), 1.0, 5, 1),
    ]


def test_old_mac_line_endings_count_as_line_breaks():
    grammar = parse("S -> A [1]\rA -> a [1]\r")
    assert [r.line for r in grammar.rules] == [1, 2]


def test_noise_is_an_alias_for_skip():
    grammar = parse("S -> NOISE [0.5] | a NOISE SKIP [0.5]")
    assert [r.rhs for r in grammar.rules] == [(SKIP,), ("a", SKIP, SKIP)]
    assert grammar.terminals == ("a",)


@pytest.mark.parametrize(
    ("literal", "value"),
    [("1", 1.0), ("1.0", 1.0), (" 1. ", 1.0), ("1e0", 1.0), ("10E-1", 1.0), ("+1", 1.0)],
)
def test_probability_literals(literal, value):
    assert parse(f"S -> a [{literal}]").rules[0].prob == value


def test_symbols_use_letters_digits_and_underscores_without_spaces_around_tokens():
    grammar = parse("S->A_1 b2[0.5]|b_c[0.5]\nA_1->x[1]")
    assert [r.rhs for r in grammar.rules] == [("A_1", "b2"), ("b_c",), ("x",)]


def test_probabilities_summing_to_one_within_tolerance_are_accepted():
    grammar = parse("S -> a [0.333333] | b [0.333333] | c [0.333334]\n")
    assert len(grammar.rules) == 3
    parse("S -> a [0.3333333] | b [0.3333333] | c [0.3333333]\n")


# ------------------------------------------------------------ syntax errors


def test_missing_arrow():
    assert_error("S -> a [1]\nA a [1]\n", 2, 3, "missing '->' after 'A'", "A -> b C [0.5]")


def test_missing_arrow_on_would_be_continuation_suggests_bar():
    assert_error("S -> a [0.5]\n  b [0.5]\n", 2, 5, "missing '->'", "start the line with '|'")


def test_missing_arrow_at_end_of_line():
    assert_error("S\n", 1, 2, "missing '->' after 'S'")


def test_missing_left_hand_side():
    assert_error("-> a [1]\n", 1, 1, "missing left-hand side", "A -> b C [0.5]")
    assert_error("[0.5] a\n", 1, 1, "missing left-hand side before '[0.5]'")


def test_missing_probability():
    assert_error("S -> a B\nB -> b [1]\n", 1, 9, "missing probability", "'a B [0.5]'")


def test_missing_probability_before_next_alternative():
    assert_error("S -> a [0.5] | b | c [0.5]", 1, 17, "missing probability", "'b [0.5]'")


def test_unclosed_bracket():
    assert_error("S -> a [0.5 # comment]\n", 1, 8, "unclosed '['", "close the probability with ']'")


def test_probability_that_is_not_a_number():
    assert_error("S -> a [half]", 1, 9, "'half' is not a probability", "e.g. [0.5]")
    assert_error("S -> a [inf]", 1, 9, "'inf' is not a probability")


def test_empty_brackets():
    assert_error("S -> a []", 1, 8, "empty brackets", "e.g. [0.5]")


@pytest.mark.parametrize(
    ("literal", "column"),
    [("0", 9), ("0.0", 9), ("1.5", 9), ("-0.5", 9), ("  2", 11), ("1e400", 9)],
)
def test_probability_outside_zero_one(literal, column):
    assert_error(f"S -> a [{literal}]", 1, column, "is outside (0, 1]", "at most 1")


@pytest.mark.parametrize(
    ("text", "column", "fragment"),
    [
        ("S -> 9lives [1]", 6, "'9lives' is not a valid symbol name"),
        ("S -> _x [1]", 6, "'_x' is not a valid symbol name"),
        ("S -> get-out [1]", 9, "unexpected character '-'"),
        ("S -> load! [1]", 10, "unexpected character '!'"),
        ("S -> caf\u00e9 [1]", 9, "unexpected character '\u00e9'"),
        ("S -> a ] [1]", 8, "unexpected character ']'"),
        ("S \u2192 a [1]", 3, "unexpected character '\u2192'"),
    ],
)
def test_bad_symbols(text, column, fragment):
    assert_error(text, 1, column, fragment, "letters, digits and underscores")


def test_continuation_without_previous_rule():
    assert_error("# comment\n\n  | a [1]\nS -> a [1]\n", 3, 3, "no rule comes before it")


def test_terminal_on_the_left_hand_side():
    assert_error("S -> a [1]\nload -> l [1]\n", 2, 1, "terminal 'load' cannot be", "'Load'")


@pytest.mark.parametrize("name", ["SKIP", "NOISE"])
def test_wildcard_on_the_left_hand_side(name):
    assert_error(f"S -> a [1]\n  {name} -> a [1]\n", 2, 3, f"'{name}' is the built-in wildcard")


def test_second_arrow_in_a_rule():
    assert_error("S -> a A -> b [1]\n", 1, 10, "unexpected '->'", "each rule on its own line")


def test_symbols_after_the_probability():
    assert_error("S -> a [0.5] b [0.5]\n", 1, 14, "unexpected 'b' after the probability", "'|'")
    assert_error("S -> a [0.5] [0.5]\n", 1, 14, "unexpected '[0.5]' after the probability")


def test_nothing_after_arrow_or_bar():
    assert_error("S ->\n", 1, 5, "nothing after '->'")
    assert_error("S -> a [0.5] |\n", 1, 15, "nothing after '|'")
    assert_error("S -> a [0.5] | | b [0.5]\n", 1, 16, "nothing after '|'")


def test_epsilon_rule():
    assert_error(
        "S -> A b [1.0]\nA -> [1.0]\n", 2, 6,
        "epsilon rules are not supported", "optional", "alternatives with and without it",
    )


def test_epsilon_continuation():
    assert_error("S -> a [0.5]\n   | [0.5]\n", 2, 6, "epsilon rules are not supported")


# ---------------------------------------------------------- semantic errors


@pytest.mark.parametrize("text", ["", "\n\n", "# only\n  # comments\n\n"])
def test_no_rules(text):
    error = error_for(text)
    assert error.line == 0
    assert str(error).startswith("test.scfg: ")
    assert "no rules" in error.message
    assert "S -> a [1.0]" in error.message


def test_probabilities_not_summing_to_one():
    error = assert_error(
        "S -> A [1]\nA -> a [0.5]\n   | b [0.3]\nA -> c [0.1]\n", 2, 1,
        "rules for A sum to 0.9, not 1", "line 2, 3, 4", "adjust them so they sum to 1",
    )
    assert error.message.startswith("the probabilities of the rules for A")


def test_probabilities_summing_to_more_than_one():
    assert_error("S -> a [0.6] | b [0.6]\n", 1, 1, "rules for S sum to 1.2, not 1")


def test_sum_tolerance_is_one_in_a_million():
    assert_error("S -> a [0.5] | b [0.499998]\n", 1, 1, "sum to 0.999998")


def test_undefined_nonterminal_points_at_the_use():
    assert_error(
        "S -> a BEFOR [1]\nBEFORE -> b [1]\n", 1, 8,
        "nonterminal BEFOR is used but never defined", "did you mean BEFORE?",
        "add rules 'BEFOR -> ... [p]'", "lower case",
    )


def test_non_productive_nonterminals():
    assert_error(
        "S -> a [0.5] | A [0.5]\nA -> A B [1]\nB -> A [1]\n", 2, 1,
        "A can never produce a string of terminals", "non-productive: A, B",
        "give one of them an alternative made of terminals",
    )


def test_no_rule_for_the_start_symbol():
    assert_error(
        "# no start\nStart -> a [1]\n", 2, 1,
        "no rule for the start symbol S", "add rules 'S -> ... [p]'", "rename Start",
    )


def test_duplicate_alternative():
    assert_error(
        "S -> a B [0.3]\n  | c [0.5]\n  | a B [0.2]\nB -> b [1]\n", 3, 5,
        "duplicate rule 'S -> a B'", "first written at line 1", "merge them",
        "[0.3] + [0.2] = [0.5]",
    )


def test_skip_and_noise_are_the_same_symbol_for_duplicates():
    assert_error("S -> SKIP [0.5] | NOISE [0.5]", 1, 19, "duplicate rule 'S -> SKIP'")


def test_unreachable_nonterminal_warns_with_file_and_line():
    with pytest.warns(GrammarWarning, match=r"test\.scfg:3: nonterminal Lost .*reached from S"):
        grammar = parse("S -> a [1]\n\nLost -> b [1]\n")
    assert grammar.nonterminals == ("S", "Lost")


def test_each_unreachable_nonterminal_warns_once():
    with pytest.warns(GrammarWarning) as record:
        parse("S -> a [1]\nA -> B [1]\nB -> A [0.5] | b [0.5]\n")
    assert [str(w.message).split(": ")[1] for w in record] == [
        "nonterminal A is defined but cannot be reached from S, so its rules are never used",
        "nonterminal B is defined but cannot be reached from S, so its rules are never used",
    ]


def test_inconsistent_grammar():
    error = assert_error(
        "S -> S S [0.6] | a [0.4]\n", 1, 1,
        "inconsistent", "spectral radius of its expected-count matrix is 1.2 > 1",
        "with probability 0.333333", "lower the probability of the recursive rules",
    )
    assert "S -> S S [0.6]" in error.message


def test_inconsistency_points_at_the_recursive_rule_of_the_offending_part():
    error = assert_error(
        "S -> A [1]\nA -> a [0.2]\n  | A A A [0.8]\n", 3, 5,
        "recursive rules of A", "spectral radius of its expected-count matrix is 2.4",
    )
    assert "A -> A A A [0.8]" in error.message


def test_critical_grammar_is_accepted_silently():
    grammar = parse("S -> X [1]\nX -> X X [0.5] | x [0.5]\n")
    assert spectral_radius(expectation_matrix(grammar)) == pytest.approx(1.0, abs=1e-12)


def test_chained_critical_parts_are_accepted():
    # Two critical components where one uses the other make a Jordan block
    # that a whole-matrix eigensolver puts at about 1 + 1e-8.
    grammar = parse("S -> X Y [1]\nX -> X X [0.5] | Y [0.5]\nY -> Y Y [0.5] | y [0.5]\n")
    assert termination_probabilities(grammar).tolist() == [1.0, 1.0, 1.0]


def test_subcritical_recursion_is_accepted():
    parse("S -> S S [0.3] | a [0.7]")


def test_unreachable_inconsistent_part_only_warns():
    with pytest.warns(GrammarWarning, match="Far"):
        parse("S -> a [1]\nFar -> Far Far [0.9] | b [0.1]\n")


# ------------------------------------------------------------------ files


def test_load_grammar_names_it_after_the_file(tmp_path):
    path = tmp_path / "collection.scfg"
    path.write_bytes(EXAMPLE.replace("\n", "\r\n").encode("utf-8"))
    grammar = load_grammar(path)
    assert grammar.name == "collection"
    assert grammar.source == str(path)
    assert triples(grammar) == triples(parse(EXAMPLE))
    assert load_grammar(str(path)).source == str(path)


def test_load_grammar_errors_carry_the_path(tmp_path):
    path = tmp_path / "bad.scfg"
    path.write_text("S -> a [0.5]\n", encoding="utf-8")
    with pytest.raises(GrammarError, match=r"bad\.scfg:1:1: the probabilities") as info:
        load_grammar(path)
    assert info.value.source == str(path)


def test_load_grammar_ignores_a_byte_order_mark(tmp_path):
    path = tmp_path / "bom.scfg"
    path.write_bytes(b"\xef\xbb\xbfS -> a [1]\n")
    assert load_grammar(path).rules[0].column == 1


def test_missing_file(tmp_path):
    path = tmp_path / "missing.scfg"
    with pytest.raises(GrammarError) as info:
        load_grammar(path)
    assert info.value.source == str(path)
    assert str(info.value).startswith(f"{path}: cannot read the grammar file")
    assert "check that the path" in info.value.message


def test_directory_is_not_a_grammar_file(tmp_path):
    with pytest.raises(GrammarError, match="cannot read the grammar file"):
        load_grammar(tmp_path)


def test_file_that_is_not_utf8(tmp_path):
    path = tmp_path / "latin1.scfg"
    path.write_bytes("S -> a [1]\n# caf\u00e9\n".encode("latin-1"))
    with pytest.raises(GrammarError, match="not valid UTF-8") as info:
        load_grammar(path)
    assert (info.value.line, info.value.column) == (2, 6)
    assert "save it as UTF-8" in info.value.message


# ------------------------------------------------------- shipped grammars


_TRUNK = {"getout", "open", "close", "getin", "wander"}


@pytest.mark.parametrize(
    ("directory", "stem", "terminals"),
    [
        (GRAMMARS, "collection", _TRUNK | {"load"}),
        (GRAMMARS, "delivery", _TRUNK | {"unload"}),
        (GRAMMARS, "other", _TRUNK),  # people who help at a trunk are `other`
        (THESIS_GRAMMARS, "collection", _TRUNK | {"load"}),
        (THESIS_GRAMMARS, "delivery", _TRUNK | {"unload"}),
        (THESIS_GRAMMARS, "other", {"getout", "getin", "wander"}),
    ],
)
def test_shipped_grammars_load_cleanly(directory, stem, terminals):
    grammar = load_grammar(directory / f"{stem}.scfg")  # warnings are errors in this suite
    assert grammar.name == stem
    assert set(grammar.terminals) <= VIRAT_TERMINALS
    assert set(grammar.terminals) == terminals
    assert grammar.uses_skip
    radius = spectral_radius(expectation_matrix(grammar))
    if directory == THESIS_GRAMMARS:  # X -> X X [0.5] | ...: critical, still consistent
        assert radius == pytest.approx(1.0, abs=1e-12)
    else:  # geometric blocks: each block continues with probability 0.85 or 0.9
        assert radius == pytest.approx(0.9, abs=1e-9)
    assert np.all(termination_probabilities(grammar) == 1.0)
    for lhs in grammar.nonterminals:
        assert sum(r.prob for r in grammar.rules_for(lhs)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.parametrize(("stem", "action"), [("collection", "LOAD"), ("delivery", "UNLOAD")])
def test_shipped_activity_grammars_keep_the_thesis_core(stem, action):
    grammar = load_grammar(GRAMMARS / f"{stem}.scfg")
    assert [(r.rhs, r.prob) for r in grammar.rules_for("CORE")] == [
        (("BEFORE", action, "AFTER"), 0.5),
        (("BEFORE", action), 0.25),
        ((action, "AFTER"), 0.25),
    ]
    assert sorted((r.rhs, r.prob) for r in grammar.rules_for("S")) == sorted([
        (("CORE",), 0.70), (("WANDER", "CORE"), 0.15), (("CORE", "WANDER"), 0.10),
        (("WANDER", "CORE", "WANDER"), 0.05)])
    assert [(r.rhs, r.prob) for r in grammar.rules_for(action)] == [
        ((action.lower(), action), 0.765),
        (("SKIP", action), 0.085),
        ((action.lower(),), 0.135),
        (("SKIP",), 0.015),
    ]


@pytest.mark.parametrize(("stem", "action"), [("collection", "LOAD"), ("delivery", "UNLOAD")])
def test_thesis_grammars_keep_the_thesis_structure(stem, action):
    grammar = load_grammar(THESIS_GRAMMARS / f"{stem}.scfg")
    assert [(r.rhs, r.prob) for r in grammar.rules_for("S")] == [
        (("BEFORE", action, "AFTER"), 0.5),
        (("BEFORE", action), 0.25),
        ((action, "AFTER"), 0.25),
    ]
    assert [(r.rhs, r.prob) for r in grammar.rules_for(action)] == [
        ((action, action), 0.5),
        ((action.lower(),), 0.4),
        ((SKIP,), 0.1),
    ]


# ------------------------------------------------------------ robustness

_PIECES = st.sampled_from(
    ["->", "|", "[0.5]", "[1]", "[0.25]", "[0]", "[2]", "[", "]", "#", "\n", "\r\n", " ", "\t",
     "S", "A", "B", "a", "b", "SKIP", "NOISE", "X1", "_", "9", "-", "S -> ", " | ", "\n  | "]
)


def _parses_or_grammar_error(text: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", GrammarWarning)
        try:
            grammar = parse(text)
        except GrammarError as error:
            assert error.message
            return
    assert isinstance(grammar, Grammar)
    assert grammar.rules_for("S")


@given(st.lists(_PIECES, max_size=40).map("".join))
def test_grammar_like_text_parses_or_raises_grammar_error(text):
    _parses_or_grammar_error(text)


@given(st.lists(st.one_of(_PIECES, st.text(max_size=5)), max_size=30).map(" ".join))
def test_mixed_text_parses_or_raises_grammar_error(text):
    _parses_or_grammar_error(text)


@given(st.text())
def test_arbitrary_text_parses_or_raises_grammar_error(text):
    _parses_or_grammar_error(text)


@st.composite
def _proper_rule_sets(draw) -> str:
    """Rules whose probabilities sum to 1 per left-hand side, to reach the semantic checks."""
    lines = []
    for lhs in draw(st.lists(st.sampled_from(["S", "A", "B", "C"]), min_size=1, unique=True)):
        bodies = draw(st.lists(
            st.lists(st.sampled_from(["S", "A", "B", "C", "a", "b", "SKIP"]), min_size=1,
                     max_size=3),
            min_size=1, max_size=3,
        ))
        weights = draw(st.lists(st.integers(1, 9), min_size=len(bodies), max_size=len(bodies)))
        alternatives = [f"{' '.join(body)} [{w / sum(weights)!r}]"
                        for body, w in zip(bodies, weights, strict=True)]
        lines.append(f"{lhs} -> " + "\n   | ".join(alternatives))
    return "\n".join(lines)


@given(_proper_rule_sets())
def test_random_proper_rule_sets_parse_or_raise_grammar_error(text):
    _parses_or_grammar_error(text)


# --------------------------------------------------------- analysis helpers


def _grammar(*rules: tuple[str, str, float]) -> Grammar:
    return Grammar("g", tuple(Rule(lhs, tuple(rhs.split()), p) for lhs, rhs, p in rules))


def test_termination_probabilities():
    supercritical = _grammar(("S", "S S", 0.6), ("S", "a", 0.4))
    assert termination_probabilities(supercritical) == pytest.approx([2 / 3], abs=1e-12)
    critical = _grammar(("S", "S S", 0.5), ("S", "a", 0.5))
    assert termination_probabilities(critical).tolist() == [1.0]
    stuck = _grammar(("S", "A", 0.5), ("S", "a", 0.5), ("A", "A B", 1.0), ("B", "A", 1.0))
    assert termination_probabilities(stuck).tolist() == [0.5, 0.0, 0.0]
    undefined = _grammar(("S", "Nowhere", 0.5), ("S", "a", 0.5))
    assert termination_probabilities(undefined).tolist() == [0.5]
    assert termination_probabilities(_grammar()).size == 0


def test_termination_probabilities_of_nested_supercritical_parts():
    # A = 0.4 + 0.6 A^2 gives 2/3; S = 0.5 + 0.5 S A (as S -> S A | a) gives 0.5 / (1 - A/2).
    grammar = _grammar(("S", "S A", 0.5), ("S", "a", 0.5), ("A", "A A", 0.6), ("A", "a", 0.4))
    assert termination_probabilities(grammar) == pytest.approx([0.75, 2 / 3], abs=1e-12)


def test_spectral_radius_handles_jordan_blocks_and_empty_matrices():
    assert spectral_radius(np.zeros((0, 0))) == 0.0
    jordan = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    assert spectral_radius(jordan) == 1.0
    assert spectral_radius(np.array([[0.0, 2.0], [2.0, 0.0]])) == pytest.approx(2.0)
