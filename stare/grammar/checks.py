"""The second stage of reading a `.scfg` file: semantic checks of the parsed rules.

Split from `stare.grammar.reader` so each stage reads on its own; every check raises `GrammarError`
(or warns `GrammarWarning`) located at the offending rule.
"""

from __future__ import annotations

import difflib
import math
import warnings

import numpy as np
from scipy.sparse import csr_array
from scipy.sparse.csgraph import connected_components

from stare.grammar.lines import SUPERCRITICAL_DIRECTIVE, _Alternative
from stare.grammar.model import (
    START,
    Grammar,
    GrammarError,
    GrammarWarning,
    Rule,
    expectation_matrix,
    is_nonterminal,
    spectral_radius,
    termination_probabilities,
)

SUM_TOLERANCE = 1e-6
CONSISTENCY_TOLERANCE = 1e-9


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
    """Nonterminals that can derive at least one finite string of terminals.

    A worklist in time linear in the grammar's size: each rule counts its
    nonterminal occurrences not yet known to be productive, and a nonterminal
    that becomes productive decrements the rules that use it.
    """
    missing: list[int] = []
    users: dict[str, list[int]] = {}
    todo: list[str] = []
    productive: set[str] = set()
    for i, rule in enumerate(grammar.rules):
        uses = [s for s in rule.rhs if is_nonterminal(s)]
        missing.append(len(uses))
        for s in uses:
            users.setdefault(s, []).append(i)
        if not uses and rule.lhs not in productive:
            productive.add(rule.lhs)
            todo.append(rule.lhs)
    while todo:
        for i in users.get(todo.pop(), ()):
            missing[i] -= 1
            lhs = grammar.rules[i].lhs
            if missing[i] == 0 and lhs not in productive:
                productive.add(lhs)
                todo.append(lhs)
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


def _check_consistent(grammar: Grammar, reachable: set[str], *,
                      allow_supercritical: bool = False) -> None:
    """Reject grammars that lose probability mass to infinite derivations.

    The expected-count matrix M of the reachable part (all of it productive
    by now) has spectral radius at most 1 exactly when derivations from S
    finish with probability 1. Radius 1 (a critical grammar such as
    ``X -> X X [0.5] | x [0.5]``) is still consistent. ``allow_supercritical``
    accepts a radius above 1 (the caller opted in, see `stare.grammar.reader`).
    """
    used = Grammar(grammar.name, tuple(r for r in grammar.rules if r.lhs in reachable),
                   grammar.source, grammar.start)
    matrix = expectation_matrix(used, sparse=True)
    radius = spectral_radius(matrix)
    if radius <= 1.0 + CONSISTENCY_TOLERANCE or allow_supercritical:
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
        "spectral radius is at most 1, or, to use it as written (prefix probabilities stay "
        f"defined, but its sentences' probabilities sum to {1.0 - lost:.6g}), opt in with the "
        f"line '{SUPERCRITICAL_DIRECTIVE}' in the file (allow_supercritical=True when "
        "reading it from Python)",
        grammar.source, rule.line, rule.column,
    )


def _supercritical_component(grammar: Grammar, matrix) -> set[str]:
    """Nonterminals of the first mutually recursive group whose own spectral radius exceeds 1."""
    names = grammar.nonterminals
    matrix = csr_array(matrix)
    _, labels = connected_components(csr_array(matrix != 0), directed=True,
                                      connection="strong")
    for index in range(len(names)):
        members = np.flatnonzero(labels == labels[index])
        block = matrix[np.ix_(members, members)].toarray()
        if spectral_radius(block) > 1.0 + CONSISTENCY_TOLERANCE:
            return {names[i] for i in members}
    return set(names)  # not reached: some component carries the radius
