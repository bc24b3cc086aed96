"""The grammar under construction: rules with scores (counts), and the two operators.

A rule's score is its (uncertainty-weighted) count; probabilities are the scores
normalised per left-hand side (eqs. 4.1 and 4.5). `substitute` and `merge` follow
Stolcke & Omohundro's operators with the count bookkeeping of the thesis's Fig. 4.2.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from stare.grammar.model import START, Grammar, Rule, is_nonterminal

Rhs = tuple[str, ...]


@dataclass(frozen=True, eq=False)
class CountedGrammar:
    """Rules ``lhs -> rhs`` with positive scores, the start symbol's rules first.

    Identical rules are summed on construction; ``rules`` groups them by left-hand side,
    in the order of first use.
    """

    rules: tuple[tuple[str, Rhs, float], ...]

    @classmethod
    def of(cls, rules: Iterable[tuple[str, Sequence[str], float]]) -> CountedGrammar:
        summed: dict[tuple[str, Rhs], float] = {}
        for lhs, rhs, count in rules:
            key = (lhs, tuple(rhs))
            summed[key] = summed.get(key, 0.0) + float(count)
        first = {lhs: i for i, (lhs, _) in reversed(list(enumerate(summed)))}
        ordered = sorted(summed.items(), key=lambda kv: (kv[0][0] != START, first[kv[0][0]]))
        return cls(tuple((lhs, rhs, c) for (lhs, rhs), c in ordered))

    @property
    def nonterminals(self) -> tuple[str, ...]:
        return tuple(dict.fromkeys(lhs for lhs, _, _ in self.rules))

    def count(self, lhs: str, rhs: Sequence[str]) -> float:
        """The score of ``lhs -> rhs`` (0 when there is no such rule)."""
        rhs = tuple(rhs)
        return sum(c for l_, r, c in self.rules if l_ == lhs and r == rhs)

    def probabilities(self) -> dict[tuple[str, Rhs], float]:
        """P(lhs -> rhs) = score / sum of the scores of lhs's rules."""
        totals: dict[str, float] = {}
        for lhs, _, c in self.rules:
            totals[lhs] = totals.get(lhs, 0.0) + c
        return {(lhs, rhs): c / totals[lhs] for lhs, rhs, c in self.rules}

    def key(self) -> frozenset:
        """Identity of the structure (rules without scores), for spotting revisits."""
        return frozenset((lhs, rhs) for lhs, rhs, _ in self.rules)

    def fresh_name(self) -> str:
        """An unused nonterminal name X1, X2, ..."""
        used = set(self.nonterminals)
        k = 1
        while f"X{k}" in used:
            k += 1
        return f"X{k}"

    def to_grammar(self, name: str = "induced") -> Grammar:
        """The stare `Grammar` with the normalised probabilities."""
        probs = self.probabilities()
        return Grammar(name, tuple(Rule(lhs, rhs, probs[lhs, rhs]) for lhs, rhs, _ in self.rules))

    def __str__(self) -> str:
        probs = self.probabilities()
        return "\n".join(f"{lhs} -> {' '.join(rhs)} ({c:.2f}) [{probs[lhs, rhs]:.2f}]"
                         for lhs, rhs, c in self.rules)


def naive_grammar(sequences: Sequence[Sequence[str]],
                  weights: Sequence[float] | None = None) -> CountedGrammar:
    """``S -> lambda`` for every demonstration, scored by its weight (1 each by default).

    Repeated demonstrations become one rule with the sum of their weights.
    """
    if not sequences:
        raise ValueError("no demonstrations: give at least one symbol sequence")
    weights = [1.0] * len(sequences) if weights is None else list(weights)
    return CountedGrammar.of((START, tuple(s), w) for s, w in zip(sequences, weights, strict=True))


def replace_runs(rhs: Rhs, pattern: Rhs, symbol: str) -> tuple[Rhs, int]:
    """``rhs`` with the non-overlapping occurrences of ``pattern`` (left to right) replaced
    by ``symbol``, and how many there were."""
    out: list[str] = []
    i = hits = 0
    m = len(pattern)
    while i < len(rhs):
        if rhs[i:i + m] == pattern:
            out.append(symbol)
            i += m
            hits += 1
        else:
            out.append(rhs[i])
            i += 1
    return tuple(out), hits


def substitute(grammar: CountedGrammar, pattern: Sequence[str], name: str | None = None,
               count: float | None = None) -> CountedGrammar:
    """Replace ``pattern`` in every right-hand side by a new nonterminal ``name -> pattern``.

    The new rule's score is ``count`` if given (the search passes the weighted frequency
    f(lambda) mu(lambda)), otherwise the number of replaced occurrences weighted by the
    scores of the rules they were in (Fig. 4.2(b)).
    """
    pattern = tuple(pattern)
    if len(pattern) < 2:
        raise ValueError(f"a substituted pattern needs two or more symbols, got {pattern}")
    name = name or grammar.fresh_name()
    if name in grammar.nonterminals or not is_nonterminal(name):
        raise ValueError(f"{name!r} is not a new nonterminal name")
    rules, uses = [], 0.0
    for lhs, rhs, c in grammar.rules:
        new, hits = replace_runs(rhs, pattern, name)
        uses += hits * c
        rules.append((lhs, new, c))
    if uses == 0:
        raise ValueError(f"pattern {' '.join(pattern)} occurs in no rule")
    rules.append((name, pattern, uses if count is None else count))
    return CountedGrammar.of(rules)


def merge(grammar: CountedGrammar, keep: str, drop: str) -> CountedGrammar:
    """Rename ``drop`` to ``keep`` everywhere (Merge(keep, drop) into keep).

    Rules that become identical add their scores, ``keep -> keep`` disappears, and each
    right-hand side is then rewritten with the nonterminals other than the start symbol
    that have a single rule (``Z -> X X`` turns ``S -> X X Z`` into ``S -> Z Z``, which
    keeps the language: Fig. 4.2(c)).
    """
    names = grammar.nonterminals
    if keep not in names or drop not in names or keep == drop:
        raise ValueError(f"cannot merge {drop!r} into {keep!r}: both must be distinct "
                         "nonterminals of the grammar")
    if drop == START:
        keep, drop = drop, keep
    renamed = [(keep if lhs == drop else lhs, tuple(keep if s == drop else s for s in rhs), c)
               for lhs, rhs, c in grammar.rules]
    renamed = [(lhs, rhs, c) for lhs, rhs, c in renamed if rhs != (lhs,)]
    return _reduce(CountedGrammar.of(renamed))


def _reduce(grammar: CountedGrammar) -> CountedGrammar:
    """Rewrite right-hand sides with the single-rule nonterminals until nothing changes."""
    for _ in range(len(grammar.rules) + 1):
        by_lhs: dict[str, list[Rhs]] = {}
        for lhs, rhs, _ in grammar.rules:
            by_lhs.setdefault(lhs, []).append(rhs)
        singles = [(lhs, rhss[0]) for lhs, rhss in by_lhs.items()
                   if lhs != START and len(rhss) == 1 and len(rhss[0]) >= 2]
        changed = False
        rules = []
        for lhs, rhs, c in grammar.rules:
            for name, body in singles:
                if name != lhs:
                    rhs, hits = replace_runs(rhs, body, name)
                    changed |= hits > 0
            if rhs != (lhs,):
                rules.append((lhs, rhs, c))
        grammar = CountedGrammar.of(rules)
        if not changed:
            break
    return grammar


def prune(grammar: CountedGrammar, tau: float) -> CountedGrammar | None:
    """Drop the rules with probability below ``tau`` and whatever they leave useless.

    Nonterminals that can no longer finish, and the rules using them, go; so do the
    unreachable ones. None when the start symbol is left without rules.
    """
    probs = grammar.probabilities()
    rules = [(lhs, rhs, c) for lhs, rhs, c in grammar.rules if c > 0 and probs[lhs, rhs] >= tau]
    return clean(rules)


def clean(rules: Iterable[tuple[str, Rhs, float]]) -> CountedGrammar | None:
    """The rules without non-productive and unreachable nonterminals (None if S is gone)."""
    rules = list(rules)
    productive: set[str] = set()
    while True:
        more = {lhs for lhs, rhs, _ in rules
                if all(not is_nonterminal(s) or s in productive for s in rhs)}
        if more <= productive:
            break
        productive |= more
    rules = [r for r in rules if r[0] in productive
             and all(not is_nonterminal(s) or s in productive for s in r[1])]
    reach, todo = {START}, [START]
    while todo:
        x = todo.pop()
        for lhs, rhs, _ in rules:
            if lhs == x:
                for s in rhs:
                    if is_nonterminal(s) and s not in reach:
                        reach.add(s)
                        todo.append(s)
    rules = [r for r in rules if r[0] in reach]
    if not any(lhs == START for lhs, _, _ in rules):
        return None
    return CountedGrammar.of(rules)
