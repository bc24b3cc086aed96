"""Reading .scfg text and files into rules with locations (stare.grammar.reader)."""

from __future__ import annotations

import pytest
from scfg_helpers import parse

from stare.grammar.model import SKIP, Grammar, GrammarError
from stare.grammar.reader import load_grammar

EXAMPLE = """\
# Collection activity
S -> BEFORE LOAD AFTER [0.50]
   | BEFORE LOAD [0.25]
   | LOAD AFTER [0.25]
LOAD -> LOAD LOAD [0.5] | load [0.4] | SKIP [0.1]
BEFORE -> getout [1.0]
AFTER -> getin [1.0]
"""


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

