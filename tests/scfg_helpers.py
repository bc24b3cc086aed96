"""Parsing grammar text as the file test.scfg, shared by the tests/test_scfg*.py files."""

from __future__ import annotations

from stare.grammar.model import Grammar
from stare.grammar.reader import parse_grammar


def parse(text: str) -> Grammar:
    return parse_grammar(text, "test", "test.scfg")

