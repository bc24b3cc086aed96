"""The substring table and the neighbours of a grammar.

Substrings of the right-hand sides are counted over the derivations of the
demonstrations: each occurrence of lambda adds P(lambda), the geometric mean of the
confidences of the steps it covers (eq. 4.3), so a substring's score is
f(lambda) mu(lambda) (eqs. 4.4-4.5); without uncertainty weighting each adds 1 and the
score is the plain frequency f(lambda).
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass

from stare.induction.demos import Demonstration, span_probability
from stare.induction.rules import CountedGrammar, clean, merge, replace_runs, substitute
from stare.induction.score import inner_nodes
from stare.parsing.viterbi.search import ParseTree


@dataclass(frozen=True)
class Entry:
    """A substring's row of the table: occurrences f, weighted score f*mu and mu."""

    pattern: tuple[str, ...]
    frequency: float
    score: float

    @property
    def mu(self) -> float:
        return self.score / self.frequency if self.frequency else 0.0


def substring_table(trees: Sequence[ParseTree], demos: Sequence[Demonstration],
                    weights: Sequence[float], *, max_length: int = 4,
                    weighted: bool = True) -> list[Entry]:
    """Every substring of length 2..max_length of the rules used in the derivations,
    highest score first (ties in order of first occurrence).

    Occurrences in one right-hand side are counted without overlap, left to right, as
    `substitute` replaces them; ``weights`` are the demonstrations' multiplicities.
    """
    freq: dict[tuple[str, ...], float] = {}
    score: dict[tuple[str, ...], float] = {}
    for tree, demo, w in zip(trees, demos, weights, strict=True):
        for node, rhs in inner_nodes(tree):
            kids = node.children
            for length in range(2, min(max_length, len(rhs)) + 1):
                for pattern in dict.fromkeys(rhs[i:i + length]
                                             for i in range(len(rhs) - length + 1)):
                    i = 0
                    while i <= len(rhs) - length:
                        if rhs[i:i + length] != pattern:
                            i += 1
                            continue
                        p = (span_probability(demo.confidences[kids[i].start:
                                                               kids[i + length - 1].end])
                             if weighted else 1.0)
                        freq[pattern] = freq.get(pattern, 0.0) + w
                        score[pattern] = score.get(pattern, 0.0) + w * p
                        i += length
    entries = [Entry(p, freq[p], score[p]) for p in freq]
    entries.sort(key=lambda e: -e.score)
    return entries


def neighbours(grammar: CountedGrammar, table: Sequence[Entry], *, substitutes: int = 8,
               min_frequency: float = 2.0, max_merges: int = 45, removals: int = 0
               ) -> Iterator[tuple[str, CountedGrammar]]:
    """(description, grammar) for every candidate operator: Substitute of the best
    ``substitutes`` substrings seen at least ``min_frequency`` times (new rule scored
    f*mu), Merge of pairs of nonterminals (at most ``max_merges``), then Remove of the
    ``removals`` least probable rules (with what that leaves useless)."""
    made = 0
    for entry in table:
        if made >= substitutes:
            break
        if entry.frequency < min_frequency:
            continue
        if not any(replace_runs(rhs, entry.pattern, "?")[1] for _, rhs, _ in grammar.rules):
            continue
        name = grammar.fresh_name()
        made += 1
        yield (f"substitute {' '.join(entry.pattern)} -> {name}",
               substitute(grammar, entry.pattern, name, count=entry.score))
    names = grammar.nonterminals
    pairs = [(a, b) for i, a in enumerate(names) for b in names[i + 1:]]
    for keep, drop in pairs[:max_merges]:
        yield f"merge {drop} into {keep}", merge(grammar, keep, drop)
    if removals:
        probs = grammar.probabilities()
        ranked = sorted(grammar.rules, key=lambda r: probs[r[0], r[1]])
        for lhs, rhs, _ in ranked[:removals]:
            left = clean(r for r in grammar.rules if (r[0], r[1]) != (lhs, rhs))
            if left is not None:
                yield f"remove {lhs} -> {' '.join(rhs)}", left
