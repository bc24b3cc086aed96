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
"""

from __future__ import annotations

import difflib
import math
import os
import re
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from stare.grammar import (
    SKIP,
    SKIP_ALIASES,
    START,
    Grammar,
    GrammarError,
    GrammarWarning,
    Rule,
    expectation_matrix,
    is_nonterminal,
    is_terminal,
    spectral_radius,
    termination_probabilities,
)

__all__ = ["load_grammar", "parse_grammar"]

SUM_TOLERANCE = 1e-6
CONSISTENCY_TOLERANCE = 1e-9

_RULE_SHAPE = "a rule reads 'A -> b C [0.5]'"

_TOKEN = re.compile(
    r"""
      (?P<space>[ \t]+)
    | (?P<arrow>->)
    | (?P<bar>\|)
    | (?P<prob>\[[^\]]*\])
    | (?P<unclosed>\[)
    | (?P<word>[A-Za-z0-9_]+)
    | (?P<other>.)
    """,
    re.VERBOSE,
)
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
# Plain decimal literals only: float() would also take "inf", "nan" and "1_0".
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")
_LINE_BREAK = re.compile(r"\r\n|\r|\n")


@dataclass(frozen=True)
class _Token:
    kind: str  # arrow, bar, prob, word
    text: str
    column: int  # 1-based
    value: float = 0.0  # the probability, for prob tokens

    @property
    def end(self) -> int:
        """Column just after the token."""
        return self.column + len(self.text)


@dataclass(frozen=True)
class _Alternative:
    """A parsed rule plus the columns of its right-hand-side symbols, for error messages."""

    rule: Rule
    symbol_columns: tuple[int, ...]


# ---------------------------------------------------------------- public API


def parse_grammar(text: str, name: str, source: str = "<string>") -> Grammar:
    """Parse and check the text of a `.scfg` file.

    ``name`` becomes `Grammar.name`; ``source`` names the text in error
    messages (normally its path). Raises `GrammarError` for anything that
    makes the grammar unusable and warns with `GrammarWarning` about
    nonterminals that cannot be reached from ``S``.
    """
    alternatives = _parse_lines(text, source)
    grammar = Grammar(name, tuple(alt.rule for alt in alternatives), source)
    _check_not_empty(grammar)
    _check_duplicates(alternatives, source)
    _check_sums(grammar)
    _check_start(grammar)
    _check_defined(grammar, alternatives)
    _check_productive(grammar)
    reachable = _warn_unreachable(grammar)
    _check_consistent(grammar, reachable)
    return grammar


def load_grammar(path: str | os.PathLike) -> Grammar:
    """Read a UTF-8 `.scfg` file; the grammar is named after the file stem.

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
    return parse_grammar(text, Path(source).stem, source)


# ------------------------------------------------------- tokens and lines


def _parse_lines(text: str, source: str) -> list[_Alternative]:
    """All alternatives in file order; raises on the first malformed line."""
    alternatives: list[_Alternative] = []
    current_lhs: str | None = None
    for number, raw in enumerate(_LINE_BREAK.split(text), start=1):
        tokens = _tokenize(raw.split("#", 1)[0], source, number)
        if not tokens:
            continue
        first = tokens[0]
        if first.kind == "bar":
            if current_lhs is None:
                raise GrammarError(
                    "'|' continues the alternatives of a rule, but no rule comes before it: "
                    f"start with the left-hand side ({_RULE_SHAPE})",
                    source, number, first.column,
                )
            lhs, body = current_lhs, tokens
        else:
            lhs = _parse_lhs(tokens, source, number, continuing=current_lhs is not None)
            body = tokens[1:]  # starts with the arrow
        alternatives += _parse_body(lhs, body, first.column, source, number)
        current_lhs = lhs
    return alternatives


def _tokenize(line: str, source: str, number: int) -> list[_Token]:
    """Tokens of one comment-free line (spaces dropped); rejects bad characters and names."""
    tokens = []
    for match in _TOKEN.finditer(line):
        kind, text, column = match.lastgroup, match.group(), match.start() + 1
        if kind == "space":
            continue
        if kind == "unclosed":
            raise GrammarError(
                "unclosed '[': close the probability with ']' on the same line, e.g. [0.5]",
                source, number, column,
            )
        if kind == "other":
            raise GrammarError(
                f"unexpected character {text!r}: symbol names use letters, digits and "
                f"underscores, {_RULE_SHAPE}, and '#' starts a comment",
                source, number, column,
            )
        if kind == "word" and not _NAME.fullmatch(text):
            raise GrammarError(
                f"{text!r} is not a valid symbol name: names use letters, digits and "
                "underscores and start with a letter (upper case for nonterminals, lower case "
                "for terminals); a probability goes in brackets, e.g. [0.5]",
                source, number, column,
            )
        if kind == "prob":
            tokens.append(_probability(text, column, source, number))
        else:
            tokens.append(_Token(kind, text, column))
    return tokens


def _probability(text: str, column: int, source: str, number: int) -> _Token:
    """A ``[p]`` token; ``p`` must be a decimal literal in (0, 1]."""
    inner = text[1:-1]
    literal = inner.strip()
    at = column + 1 + (len(inner) - len(inner.lstrip()))  # column of the number itself
    if not literal:
        raise GrammarError(
            "empty brackets: write the rule's probability in them, e.g. [0.5]",
            source, number, column,
        )
    if not _NUMBER.fullmatch(literal):
        raise GrammarError(
            f"{literal!r} is not a probability: write a decimal number in the brackets, "
            "e.g. [0.5]",
            source, number, at,
        )
    value = float(literal)
    if not 0.0 < value <= 1.0:
        raise GrammarError(
            f"probability {literal} is outside (0, 1]: a rule's probability must be greater "
            "than 0 and at most 1 (delete a rule that should never apply)",
            source, number, at,
        )
    return _Token("prob", text, column, value)


def _parse_lhs(tokens: list[_Token], source: str, number: int, continuing: bool) -> str:
    """The left-hand side of a rule line ``NAME -> ...``."""
    first = tokens[0]
    if first.kind != "word":
        what = "'->'" if first.kind == "arrow" else repr(first.text)
        raise GrammarError(
            f"missing left-hand side before {what}: start the rule with the nonterminal it "
            f"defines ({_RULE_SHAPE})",
            source, number, first.column,
        )
    if len(tokens) < 2 or tokens[1].kind != "arrow":
        where = tokens[1].column if len(tokens) > 1 else first.end
        hint = "; to add alternatives to the rule above, start the line with '|'"
        if not continuing:
            hint = ""
        raise GrammarError(
            f"missing '->' after {first.text!r}: {_RULE_SHAPE}{hint}", source, number, where
        )
    name = first.text
    if name in SKIP_ALIASES:
        raise GrammarError(
            f"{name!r} is the built-in wildcard terminal and cannot be on the left-hand side: "
            "define a nonterminal with another name",
            source, number, first.column,
        )
    if is_terminal(name):
        raise GrammarError(
            f"terminal {name!r} cannot be on the left-hand side: the symbol a rule defines is a "
            f"nonterminal, whose name starts with an upper-case letter (e.g. "
            f"{name[0].upper() + name[1:]!r})",
            source, number, first.column,
        )
    return name


def _parse_body(lhs: str, tokens: list[_Token], line_column: int, source: str,
                number: int) -> list[_Alternative]:
    """The alternatives after ``->`` (or a leading ``|``): ``symbols [p] | symbols [p] ...``.

    ``tokens`` starts with the ``->`` or ``|`` that introduces the first
    alternative. The first alternative of a rule line starts at the
    left-hand side (``line_column``); every other one at its first symbol.
    """
    alternatives = []
    position = 0
    while position < len(tokens):
        separator = tokens[position]  # an arrow or a bar
        position += 1
        symbols: list[_Token] = []
        while position < len(tokens) and tokens[position].kind == "word":
            symbols.append(tokens[position])
            position += 1
        following = tokens[position] if position < len(tokens) else None
        if following is None or following.kind != "prob":
            _missing_probability(separator, symbols, following, source, number)
        position += 1
        if position < len(tokens) and tokens[position].kind != "bar":
            stray = tokens[position]
            raise GrammarError(
                f"unexpected {stray.text!r} after the probability: the probability ends its "
                "alternative, so separate alternatives with '|' and put each rule with a new "
                "left-hand side on its own line",
                source, number, stray.column,
            )
        if not symbols:
            raise GrammarError(
                f"empty right-hand side for {lhs}: epsilon rules are not supported; make the "
                "symbol optional instead by giving the rules that use it alternatives with and "
                "without it (e.g. 'S -> A B [0.5] | B [0.5]' rather than an empty rule for A)",
                source, number, following.column,
            )
        column = line_column if separator.kind == "arrow" else symbols[0].column
        rhs = tuple(SKIP if s.text in SKIP_ALIASES else s.text for s in symbols)
        rule = Rule(lhs, rhs, following.value, number, column)
        alternatives.append(_Alternative(rule, tuple(s.column for s in symbols)))
    return alternatives


def _missing_probability(separator: _Token, symbols: list[_Token], following: _Token | None,
                         source: str, number: int) -> NoReturn:
    """Raise the right error for an alternative that does not end in ``[p]``."""
    after = f"'{separator.text}'"
    if following is not None and following.kind == "arrow":
        raise GrammarError(
            "unexpected '->': a rule has one '->'; put each rule on its own line and end "
            "every alternative with its probability, e.g. [0.5]",
            source, number, following.column,
        )
    if not symbols:
        where = following.column if following is not None else separator.end
        raise GrammarError(
            f"nothing after {after}: write the alternative's symbols and its probability, e.g. "
            "'a B [0.5]' (epsilon rules are not supported)",
            source, number, where,
        )
    text = " ".join(s.text for s in symbols)
    raise GrammarError(
        f"missing probability: end the alternative {text!r} with its probability in brackets, "
        f"e.g. '{text} [0.5]'",
        source, number, symbols[-1].end,
    )


# ---------------------------------------------------------- semantic checks


def _check_not_empty(grammar: Grammar) -> None:
    if not grammar.rules:
        raise GrammarError(
            "no rules: the grammar is empty or only comments; add rules, starting with the "
            f"start symbol, e.g. '{START} -> a [1.0]'",
            grammar.source,
        )


def _check_duplicates(alternatives: list[_Alternative], source: str) -> None:
    """The same (lhs, rhs) twice is almost always an editing slip, so it is an error."""
    first_seen: dict[tuple[str, tuple[str, ...]], Rule] = {}
    for alt in alternatives:
        rule = alt.rule
        earlier = first_seen.setdefault((rule.lhs, rule.rhs), rule)
        if earlier is not rule:
            total = earlier.prob + rule.prob
            raise GrammarError(
                f"duplicate rule '{rule.lhs} -> {' '.join(rule.rhs)}' (first written at line "
                f"{earlier.line}): merge them into one rule whose probability is their sum "
                f"([{earlier.prob:g}] + [{rule.prob:g}] = [{total:g}])",
                source, rule.line, rule.column,
            )


def _check_sums(grammar: Grammar) -> None:
    """Each left-hand side's probabilities must sum to 1 (a proper grammar)."""
    for lhs in grammar.nonterminals:
        rules = grammar.rules_for(lhs)
        total = math.fsum(r.prob for r in rules)
        if abs(total - 1.0) > SUM_TOLERANCE:
            lines = ", ".join(str(line) for line in dict.fromkeys(r.line for r in rules))
            raise GrammarError(
                f"the probabilities of the rules for {lhs} sum to {total:.10g}, not 1 (rules "
                f"at line {lines}): adjust them so they sum to 1",
                grammar.source, rules[0].line, rules[0].column,
            )


def _check_start(grammar: Grammar) -> None:
    if not grammar.rules_for(grammar.start):
        first = grammar.rules[0]
        raise GrammarError(
            f"no rule for the start symbol {grammar.start}: every derivation starts from "
            f"{grammar.start}, so add rules '{grammar.start} -> ... [p]' (or rename "
            f"{first.lhs}, defined first, to {grammar.start})",
            grammar.source, first.line, first.column,
        )


def _check_defined(grammar: Grammar, alternatives: list[_Alternative]) -> None:
    """Every nonterminal on a right-hand side needs rules of its own."""
    defined = set(grammar.nonterminals)
    for alt in alternatives:
        for symbol, column in zip(alt.rule.rhs, alt.symbol_columns, strict=True):
            if is_nonterminal(symbol) and symbol not in defined:
                close = difflib.get_close_matches(symbol, sorted(defined), n=1)
                guess = f" (did you mean {close[0]}?)" if close else ""
                raise GrammarError(
                    f"nonterminal {symbol} is used but never defined{guess}: add rules "
                    f"'{symbol} -> ... [p]', or write it in lower case if it is meant to be a "
                    "terminal",
                    grammar.source, alt.rule.line, column,
                )


def _productive(grammar: Grammar) -> set[str]:
    """Nonterminals that can derive at least one finite string of terminals."""
    productive: set[str] = set()
    changed = True
    while changed:
        changed = False
        for rule in grammar.rules:
            if rule.lhs not in productive and all(
                not is_nonterminal(s) or s in productive for s in rule.rhs
            ):
                productive.add(rule.lhs)
                changed = True
    return productive


def _check_productive(grammar: Grammar) -> None:
    """Reject nonterminals whose every derivation is infinite (e.g. ``A -> A B``, ``B -> A``)."""
    productive = _productive(grammar)
    stuck = [n for n in grammar.nonterminals if n not in productive]
    if stuck:
        first = grammar.rules_for(stuck[0])[0]
        raise GrammarError(
            f"nonterminal {stuck[0]} can never produce a string of terminals: every rule for "
            f"it uses a nonterminal that never finishes (non-productive: {', '.join(stuck)}); "
            f"give one of them an alternative made of terminals or finishing nonterminals, "
            f"e.g. '{stuck[0]} -> x [p]'",
            grammar.source, first.line, first.column,
        )


def _reachable(grammar: Grammar) -> set[str]:
    seen = {grammar.start}
    todo = [grammar.start]
    while todo:
        for rule in grammar.rules_for(todo.pop()):
            for symbol in rule.rhs:
                if is_nonterminal(symbol) and symbol not in seen:
                    seen.add(symbol)
                    todo.append(symbol)
    return seen


def _warn_unreachable(grammar: Grammar) -> set[str]:
    """Warn once per nonterminal that S never uses; returns the reachable ones."""
    reachable = _reachable(grammar)
    for name in grammar.nonterminals:
        if name not in reachable:
            rule = grammar.rules_for(name)[0]
            warnings.warn(
                f"{grammar.source}:{rule.line}: nonterminal {name} is defined but cannot be "
                f"reached from {grammar.start}, so its rules are never used: use it in a rule "
                "or delete it",
                GrammarWarning,
                stacklevel=3,  # the caller of parse_grammar
            )
    return reachable


def _check_consistent(grammar: Grammar, reachable: set[str]) -> None:
    """Reject grammars that lose probability mass to infinite derivations.

    The expected-count matrix M of the reachable part (all of it productive
    by now) has spectral radius at most 1 exactly when derivations from S
    finish with probability 1. Radius 1 (a critical grammar such as
    ``X -> X X [0.5] | x [0.5]``) is still consistent.
    """
    used = Grammar(grammar.name, tuple(r for r in grammar.rules if r.lhs in reachable),
                   grammar.source, grammar.start)
    matrix = expectation_matrix(used)
    radius = spectral_radius(matrix)
    if radius <= 1.0 + CONSISTENCY_TOLERANCE:
        return
    lost = 1.0 - termination_probabilities(used)[used.nonterminals.index(used.start)]
    members = _supercritical_component(used, matrix)
    recursive = [r for r in used.rules if r.lhs in members and members.intersection(r.rhs)]
    rule = recursive[0]
    raise GrammarError(
        f"the grammar is inconsistent: the spectral radius of its expected-count matrix is "
        f"{radius:.6g} > 1, so derivations from {used.start} never finish with probability "
        f"{lost:.6g} (mass lost to infinite derivations); lower the probability of the "
        f"recursive rules of {', '.join(sorted(members))} (such as '{rule}') until the "
        "spectral radius is at most 1",
        grammar.source, rule.line, rule.column,
    )


def _supercritical_component(grammar: Grammar, matrix: np.ndarray) -> set[str]:
    """Nonterminals of the first mutually recursive group whose own spectral radius exceeds 1."""
    names = grammar.nonterminals
    _, labels = connected_components(csr_matrix(matrix != 0), directed=True, connection="strong")
    for index in range(len(names)):
        members = np.flatnonzero(labels == labels[index])
        if spectral_radius(matrix[np.ix_(members, members)]) > 1.0 + CONSISTENCY_TOLERANCE:
            return {names[i] for i in members}
    return set(names)  # not reached: some component carries the radius
