"""The beam search over grammars (the thesis's Fig. 4.3).

From the naive grammar, every grammar in the beam proposes its neighbours (Substitute
of the best-scoring substrings, Merge of nonterminal pairs). Each neighbour's rule
probabilities are re-estimated from the Viterbi derivations of the demonstrations
(weighted by the confidences of the spans they cover), rules below ``tau`` are pruned,
and it is scored by its description length. The best ``beam`` neighbours form the next
beam; the search stops when ``depth`` rounds in a row found nothing better than the
best so far (so a Substitute may pay off through later Merges), or after ``max_rounds``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace

from stare.induction.candidates import neighbours, substring_table
from stare.induction.demos import Demonstration, span_probability
from stare.induction.rules import CountedGrammar, naive_grammar, prune
from stare.induction.score import (
    data_length,
    model_length,
    parse_trees,
    recount,
    scaled_weights,
    tree_log_probability,
)
from stare.parsing.viterbi.search import ParseTree


@dataclass(frozen=True)
class Settings:
    """How to search. The defaults (`WHOLE_SEQUENCE`): counts weighted by the
    confidences, the likelihood on the detector's rows (``soft``), the whole-sequence
    data term -log P(demonstration | M), Substitute for the best ``substitutes``
    substrings of 2 to ``max_length`` symbols. `THESIS` is the thesis's proposed method
    as docs/induction.md re-derives it (the Hanoi experiment's): the likelihood reads
    `Demonstration.reported` rows (``reported``: each step's top symbol at its
    confidence, the uncertain-input parser of section 4.2.3), the data term sums
    -(1/T) log P, the parser's scaled probability (``scaled``, `score.scaled_weights`),
    and every substring seen at least twice, of 2-5 symbols, is proposed. It is not the
    default because `stare experiment speed` measured it over the issue's minute at 20 %
    noise under load (docs/induction.md, "which settings"). `BASE` and `THESIS_BASE`
    are the base method (Stolcke & Omohundro's merging: plain counts, the top symbols
    read as certain) with each. ``soft`` and ``reported`` off: the one-hot top symbols.
    ``removals``: also propose removing each of that many least probable rules (the
    demonstrations they covered are then reinterpreted)."""

    beam: int = 3
    depth: int = 3
    tau: float = 0.01
    max_length: int = 4
    substitutes: int = 8
    max_merges: int = 45
    max_rounds: int = 200
    mean_length: float = 3.0
    prior_weight: float = 1.0
    weighted: bool = True
    soft: bool = True
    likelihood: str = "viterbi"
    reported: bool = False
    removals: int = 0
    scaled: bool = False

    def __post_init__(self):
        if self.beam < 1 or self.depth < 1 or self.max_rounds < 0:
            raise ValueError("beam and depth must be at least 1 and max_rounds at least 0")
        if not 0.0 <= self.tau < 1.0:
            raise ValueError(f"tau must be in [0, 1), got {self.tau}")
        if self.max_length < 2:
            raise ValueError(f"max_length must be at least 2, got {self.max_length}")


#: The default settings, by name: the bag-of-balls, pruning, VIRAT and discovery
#: tables of docs/ were measured with them, and those studies keep them explicitly.
WHOLE_SEQUENCE = Settings()
WHOLE_SEQUENCE_BASE = BASE = Settings(weighted=False, soft=False)
#: The thesis's method (the Hanoi experiment's settings since 2026-12-24; `stare induce
#: --settings thesis`).
THESIS = Settings(soft=False, reported=True, scaled=True, max_length=5, substitutes=1000)
THESIS_BASE = replace(THESIS, weighted=False, reported=False)


@dataclass(frozen=True, eq=False)
class Scored:
    """A grammar with its description length and the derivations behind its counts."""

    grammar: CountedGrammar
    model: float
    data: float
    trees: list[ParseTree] = field(repr=False)
    steps: tuple[str, ...] = ()

    @property
    def total(self) -> float:
        return self.model + self.data


@dataclass(frozen=True, eq=False)
class Result:
    """The best grammar found and the naive one, with ``data`` the best grammar's
    -log P(D|M) from a fresh parse (the search's figure is its derivations' probability
    under the re-estimated rules, at most this much better), the rounds run, the
    grammars scored and the best description length after each round."""

    best: Scored
    naive: Scored
    data: float
    rounds: int
    evaluated: int
    history: list[float]

    @property
    def total(self) -> float:
        return self.best.model + self.data


def _groups(demos: Sequence[Demonstration]) -> tuple[list[Demonstration], list[float]]:
    """Identical demonstrations once, with their multiplicity."""
    seen: dict[bytes, int] = {}
    unique, weights = [], []
    for d in demos:
        key = d.rows.tobytes() + repr(d.symbols).encode()
        if key in seen:
            weights[seen[key]] += 1.0
        else:
            seen[key] = len(unique)
            unique.append(d)
            weights.append(1.0)
    return unique, weights


class _Evaluator:
    def __init__(self, demos: Sequence[Demonstration], settings: Settings):
        alphabets = {d.alphabet for d in demos}
        if len(alphabets) != 1:
            names = ", ".join(sorted({d.source for d in demos})[:4])
            raise ValueError(f"the demonstrations have different alphabets ({names}): give "
                             "every observation file the same header")
        self.settings = settings
        if settings.reported:
            demos = [d.reported() for d in demos]
        elif not settings.soft:
            demos = [d.hard() for d in demos]
        self.demos, self.weights = _groups(demos)
        # The data term's weights; the counts keep the plain multiplicities.
        self.data_weights = (scaled_weights(self.demos, self.weights) if settings.scaled
                             else self.weights)
        self.n_terminals = len(self.demos[0].alphabet)
        self.evaluated = 0

    def data(self, grammar: CountedGrammar, trees: Sequence[ParseTree]) -> float:
        probs = grammar.probabilities()
        total = 0.0
        for tree, demo, w in zip(trees, self.demos, self.data_weights, strict=True):
            total -= w * tree_log_probability(tree, demo, probs)
        return total

    def score(self, grammar: CountedGrammar, how: tuple[str, ...]) -> Scored | None:
        """Re-estimate, prune and score an operator's result (None if it cannot parse the
        demonstrations)."""
        s = self.settings
        self.evaluated += 1
        trees = parse_trees(grammar.to_grammar(), self.demos)
        if trees is None:
            return None
        counted = recount(trees, self.demos, self.weights, s.weighted)
        pruned = prune(counted, s.tau) if s.tau > 0 else counted
        if pruned is not None and pruned.key() != counted.key():
            again = parse_trees(pruned.to_grammar(), self.demos)
            if again is not None:
                # The demonstrations the pruned rules derived are now read through the
                # remaining rules; counting those derivations gives their weight to the
                # rules that took them over (section 4.3: the correct rules' probability
                # rises once the noise rules go), not to all siblings in proportion.
                return self._finish(recount(again, self.demos, self.weights, s.weighted),
                                    again, how)
        return self._finish(counted, trees, how)

    def _finish(self, grammar: CountedGrammar, trees, how: tuple[str, ...]) -> Scored:
        s = self.settings
        if s.likelihood == "viterbi":
            data = self.data(grammar, trees)
        else:
            data = data_length(grammar.to_grammar(), self.demos, self.data_weights, s.likelihood)
        return Scored(grammar, s.prior_weight * model_length(grammar, self.n_terminals,
                                                              s.mean_length),
                      data, list(trees), how)

    def table(self, node: Scored):
        s = self.settings
        return substring_table(node.trees, self.demos, self.weights,
                               max_length=s.max_length, weighted=s.weighted)


def _next_beam(found: list[Scored], width: int) -> list[Scored]:
    """The best ``width`` grammars made by a Merge and the best ``width`` made by a
    Substitute (``found`` is sorted). Keeping both kinds matters because a Merge that
    generalises usually costs data likelihood for a few rounds before the substitutions
    it enables pay it back, and it would otherwise be crowded out by substitutions."""
    merges = [n for n in found if n.steps[-1].startswith("merge")][:width]
    others = [n for n in found if not n.steps[-1].startswith("merge")][:width]
    return sorted(merges + others, key=lambda n: n.total)


def induce(demos: Sequence[Demonstration], settings: Settings = Settings(),
           progress: Callable[[int, Scored], None] | None = None,
           visit: Callable[[Scored], None] | None = None) -> Result:
    """Learn a grammar from demonstrations; ``progress(round, best)`` after each round,
    ``visit(node)`` for every node of the search scored (the naive grammar first; symbol
    discovery records each node's (-log P(M), -log P(D|M)), section 5.2.2)."""
    if not demos:
        raise ValueError("no demonstrations: give at least one")
    ev = _Evaluator(demos, settings)
    weights = [(span_probability(d.confidences) if settings.weighted else 1.0) * w
               for d, w in zip(ev.demos, ev.weights, strict=True)]
    start = naive_grammar([d.symbols for d in ev.demos], weights)
    root = ev.score(start, ())
    if root is None:
        raise ValueError("the demonstrations' own symbols cannot be parsed from their rows "
                         "(a reported symbol with likelihood 0?)")
    if visit is not None:
        visit(root)
    best, beam, seen = root, [root], {root.grammar.key()}
    history = [root.total]
    stale = rounds = 0
    while stale < settings.depth and rounds < settings.max_rounds:
        found: list[Scored] = []
        for node in beam:
            for how, cand in neighbours(node.grammar, ev.table(node),
                                        substitutes=settings.substitutes,
                                        max_merges=settings.max_merges,
                                        removals=settings.removals):
                if cand.key() in seen:
                    continue
                seen.add(cand.key())
                scored = ev.score(cand, (*node.steps, how))
                if scored is None or not math.isfinite(scored.total):
                    continue
                if scored.grammar.key() in seen and scored.grammar.key() != cand.key():
                    continue
                seen.add(scored.grammar.key())
                found.append(scored)
                if visit is not None:
                    visit(scored)
        rounds += 1
        if not found:
            break
        found.sort(key=lambda n: n.total)
        beam = _next_beam(found, settings.beam)
        if found[0].total < best.total - 1e-9:
            best, stale = found[0], 0
        else:
            stale += 1
        history.append(best.total)
        if progress is not None:
            progress(rounds, best)
    data = data_length(best.grammar.to_grammar(), ev.demos, ev.data_weights, settings.likelihood)
    return Result(best, root, data, rounds, ev.evaluated, history)
