"""The pruning study (section 4.6): the threshold tau against accuracy and learning time.

As in the thesis, each simulated Hanoi participant's grammar is learnt from all its
training sequences (low and high noise together, 12) by the proposed method with
pruning threshold tau, and tested on every 4-disk test sequence of both noise levels;
a test succeeds when the Viterbi-corrected sequence is exactly the intended one. The
learner reads the soft rows here (`SETTINGS`): on the top symbols alone a rule that a
derivation uses cannot go without making that demonstration impossible, so pruning
would never remove anything. ``derives`` counts the grammars that can derive the
intended 4-disk sequence at all: a grammar that cannot fails every test, whatever tau.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

from stare.induction.demos import from_symbols
from stare.induction.experiments import hanoi
from stare.induction.search import WHOLE_SEQUENCE, Settings, induce
from stare.parsing.viterbi.search import viterbi_parse

#: Soft rows, model term weighted 2: the settings docs/induction.md's pruning table was
#: measured with (not re-run with the Hanoi experiment's settings of 2026-12-24).
SETTINGS = replace(WHOLE_SEQUENCE, prior_weight=2.0)


@dataclass(frozen=True)
class Row:
    tau: float
    successes: int
    tests: int
    seconds: float
    mdl: float
    derives: int = 0
    grammars: int = 0

    @property
    def accuracy(self) -> float:
        return self.successes / self.tests


def run(taus: Sequence[float] = (0.0, 0.01, 0.05, 0.1, 0.15, 0.2), count: int = 5,
        repeats: int = 3, seed: int = 0, settings: Settings = SETTINGS) -> list[Row]:
    """Per tau: successes over all tests, mean learning seconds and MDL per grammar."""
    people = hanoi.participants(count, repeats, seed)
    tests = [t for p in people for level in hanoi.NOISE for t in p.tests[level]]
    intended = from_symbols(hanoi.task(4), hanoi.ALPHABET)
    rows = []
    for tau in taus:
        wins, times, mdls, derives = 0, [], [], 0
        for p in people:
            started = time.perf_counter()
            result = induce([d for level in hanoi.NOISE for d in p.training[level]],
                            replace(settings, tau=tau))
            times.append(time.perf_counter() - started)
            mdls.append(result.total)
            grammar = result.best.grammar.to_grammar()
            wins += hanoi.success(grammar, tests)
            derives += viterbi_parse(grammar, intended.alphabet, intended.rows).tree is not None
        rows.append(Row(tau, wins, len(people) * len(tests), statistics.fmean(times),
                        statistics.fmean(mdls), derives, len(people)))
    return rows
