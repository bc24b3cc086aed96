"""The first stage of reading a `.scfg` file: the tokenizer and the line parser.

Split from `stare.grammar.reader` so each stage reads on its own; `stare.grammar.reader`
documents the notation.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import NoReturn

from stare.grammar.model import SKIP, SKIP_ALIASES, GrammarError, Rule, is_terminal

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

#: Directive lines: ``#!`` then a name, alone on its line (a comment to readers without
#: them, which then apply their default checks).
DIRECTIVE_PREFIX = "#!"
#: Accept a supercritical grammar as written (see `stare.grammar.reader`).
ALLOW_SUPERCRITICAL = "allow-supercritical"
SUPERCRITICAL_DIRECTIVE = f"{DIRECTIVE_PREFIX} {ALLOW_SUPERCRITICAL}"
DIRECTIVES = (ALLOW_SUPERCRITICAL,)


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


# ------------------------------------------------------- tokens and lines


def _directives(text: str, source: str) -> frozenset[str]:
    """The names of the directive lines (``#! NAME``); an unknown name is an error."""
    found = set()
    for number, raw in enumerate(_LINE_BREAK.split(text), start=1):
        line = raw.strip()
        if not line.startswith(DIRECTIVE_PREFIX):
            continue
        name = line[len(DIRECTIVE_PREFIX):].strip()
        if name not in DIRECTIVES:
            raise GrammarError(
                f"unknown directive {line!r}: the directives are "
                f"{', '.join(f'{DIRECTIVE_PREFIX} {d}' for d in DIRECTIVES)} (write '# ' "
                "rather than '#!' to start a comment)",
                source, number, raw.index(DIRECTIVE_PREFIX) + 1,
            )
        found.add(name)
    return frozenset(found)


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
