"""The .scfg reader's checks: syntax and semantic errors, located and explained."""

from __future__ import annotations

import pytest
from scfg_helpers import parse

from stare.grammar.model import (
    GrammarError,
    GrammarWarning,
    expectation_matrix,
    spectral_radius,
    termination_probabilities,
)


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

