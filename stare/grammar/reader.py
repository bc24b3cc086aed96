"""Reading and checking `.scfg` grammar files.

A grammar file holds one stochastic context-free grammar in the thesis
notation::

    # Collection activity
    S -> BEFORE LOAD AFTER [0.50]
       | BEFORE LOAD [0.25]
       | LOAD AFTER [0.25]
    LOAD -> LOAD LOAD [0.5] | load [0.4] | SKIP [0.1]

Each alternative is one `Rule`: a right-hand side of one or more symbols and
its probability in brackets. Alternatives for the same left-hand side are
separated by ``|``, on the same line or on continuation lines that start with
``|``; rules for one left-hand side may also be spread over several lines.
Names starting with an upper-case letter are nonterminals, names starting
with a lower-case letter are terminals, ``S`` is the start symbol and
``SKIP`` (alias ``NOISE``) is the wildcard terminal. ``#`` starts a comment.

Reading happens in two stages. A small tokenizer and line parser turn the
text into rules, rejecting malformed lines. Semantic checks then reject
grammars that parse but cannot be used (probabilities that do not sum to 1,
undefined or non-productive nonterminals, duplicate rules, no start rule,
inconsistency) and warn about unreachable nonterminals. Every problem is
reported as a `GrammarError` (or `GrammarWarning`) located by 1-based line and
column, where a tab counts as one column, and says how to fix it.

Supercritical grammars. A grammar whose expected-count matrix has spectral radius
above 1, such as the thesis's colour block ``R -> R R [0.7] | r [0.29] | SKIP [0.01]``,
is refused unless the file has the directive line ``#! allow-supercritical`` or the
reader is called with ``allow_supercritical=True``. The parser still works on it:
prefix probabilities, posteriors and predictions stay finite. What is lost: the
sentences' probabilities sum to less than 1 (the rest goes to derivations that never
finish; for that block P(a finite run) = 0.3 / 0.7 = 0.43), the expected length of a
derivation is infinite, and the closed-form block's length distribution
(`stare.grammar.blocks`) is improper (its terms sum to the same 0.43). The closed-form
block counts finite runs only, so its prefix probabilities are those of the finite
derivations (the next-symbol and end probabilities are renormalised over them: given
that the string is finite); a supercritical rule that is parsed literally gets Stolcke's
prefix probability, which also counts derivations that never finish. The two agree on
consistent grammars and differ here.
"""

from __future__ import annotations

import os
from pathlib import Path

# The two reading stages live in sibling modules; this module stays the entry point.
from stare.grammar.checks import CONSISTENCY_TOLERANCE as CONSISTENCY_TOLERANCE
from stare.grammar.checks import SUM_TOLERANCE as SUM_TOLERANCE
from stare.grammar.checks import (
    _check_consistent,
    _check_defined,
    _check_duplicates,
    _check_not_empty,
    _check_productive,
    _check_start,
    _check_sums,
    _warn_unreachable,
)
from stare.grammar.lines import ALLOW_SUPERCRITICAL, _directives, _parse_lines
from stare.grammar.model import Grammar, GrammarError

__all__ = ["load_grammar", "parse_grammar"]

# ---------------------------------------------------------------- public API


def parse_grammar(text: str, name: str, source: str = "<string>", *,
                  allow_supercritical: bool = False) -> Grammar:
    """Parse and check the text of a `.scfg` file.

    ``name`` becomes `Grammar.name`; ``source`` names the text in error
    messages (normally its path). Raises `GrammarError` for anything that
    makes the grammar unusable and warns with `GrammarWarning` about
    nonterminals that cannot be reached from ``S``. ``allow_supercritical`` (or the
    line ``#! allow-supercritical`` in the text) accepts a supercritical grammar (see
    the module docstring for what that gives up).
    """
    allow_supercritical = allow_supercritical or ALLOW_SUPERCRITICAL in _directives(text, source)
    alternatives = _parse_lines(text, source)
    grammar = Grammar(name, tuple(alt.rule for alt in alternatives), source)
    _check_not_empty(grammar)
    _check_duplicates(alternatives, source)
    _check_sums(grammar)
    _check_start(grammar)
    _check_defined(grammar, alternatives)
    _check_productive(grammar)
    reachable = _warn_unreachable(grammar)
    _check_consistent(grammar, reachable, allow_supercritical=allow_supercritical)
    return grammar


def load_grammar(path: str | os.PathLike, *, allow_supercritical: bool = False) -> Grammar:
    """Read a UTF-8 `.scfg` file; the grammar is named after the file stem.

    ``allow_supercritical``: as for `parse_grammar`.

    A missing or unreadable file, or one that is not UTF-8, raises
    `GrammarError` with the path as given as its source. A leading byte-order
    mark is ignored.
    """
    source = os.fsdecode(path)
    try:
        data = Path(source).read_bytes()
    except OSError as error:
        reason = error.strerror or str(error)
        raise GrammarError(
            f"cannot read the grammar file ({reason}): check that the path names a readable "
            "file",
            source,
        ) from error
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line_start = data.rfind(b"\n", 0, error.start) + 1
        raise GrammarError(
            f"the file is not valid UTF-8 (byte 0x{data[error.start]:02x}): save it as UTF-8",
            source,
            data.count(b"\n", 0, error.start) + 1,
            error.start - line_start + 1,
        ) from error
    return parse_grammar(text, Path(source).stem, source,
                         allow_supercritical=allow_supercritical)
