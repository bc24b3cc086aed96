"""Simulated Towers of Hanoi (section 4.4, Fig. 4.10).

A move is lift (l), the pair of towers it is between (a: 1-2, b: 1-3, c: 2-3) and drop
(d). Every demonstration follows the thesis's ((LAD)(LBD)(LCD))^n (`task`: 2 disks 9
symbols, 3 disks 21, 4 disks 45). Five simulated participants each demonstrate 2 and 3
disks three times (6 training sequences), under a low- and a high-noise detector that
misreports each symbol with probability 2.5 % or 5 %, the thesis's error rates of
Fig. 4.11 (1.13 and 2.20 wrong symbols per 45), with `confused_rows`' soft rows. The
fifteen 4-disk test sequences of a level (three per participant) have exactly
Fig. 4.11's error counts (`four_disk_tests`). Each participant's grammar (learnt by the
proposed and the base method) parses every test sequence of a level (15 per grammar,
75 per scenario); a test succeeds when the Viterbi-corrected sequence is exactly the
intended one. Pure imitation succeeds when the detector's top symbols are. The
methods' settings (`METHODS`) are the thesis's reading of section 4.2 worked out in
docs/induction-experiments.md ("the thesis's score and search, re-derived").
"""

from __future__ import annotations

import multiprocessing
import statistics
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace

import numpy as np

from stare.induction.baselines import corrected, pure_imitation
from stare.induction.demos import Demonstration, confused_rows, from_symbols
from stare.induction.search import (
    THESIS,
    THESIS_BASE,
    WHOLE_SEQUENCE,
    WHOLE_SEQUENCE_BASE,
    Settings,
    induce,
)
from stare.parsing.viterbi.search import viterbi_parse

ALPHABET = ("l", "d", "a", "b", "c")
PAIRS = {frozenset((1, 2)): "a", frozenset((1, 3)): "b", frozenset((2, 3)): "c"}
NOISE = {"L": 0.025, "H": 0.05}
#: Fig. 4.11, per noise level: of the 15 four-disk test sequences, how many hold a wrong
#: symbol, and how many wrong symbols they hold in all (1.13 and 2.20 per sequence).
TEST_ERRORS = {"L": (10, 17), "H": (12, 33)}
#: Fig. 4.10: successes of 75 per scenario (proposed, base, pure imitation) and the
#: average MDL of the proposed and base grammars.
#: Both methods score a grammar as the thesis does (docs/induction-experiments.md, "the
#: thesis's score and search, re-derived"): the model term unweighted (``PRIOR_WEIGHT``,
#: as the text: no weight), the data term as the parser's scaled probability, -(1/T) log P per
#: demonstration (``scaled``: section 4.2.2's 1/l scaling, and section 5.2.2's
#: observation that -log P(M) changes far more than -log P(D|M) in its search). The
#: learner is fed each step's top symbol (section 4.4.1); the proposed method weights
#: the counts by the confidences and its likelihood reads the top symbol with its
#: confidence (``reported``: the uncertain-input parser of section 4.2.3, "unlike"
#: Stolcke & Omohundro's), the base method reads the top symbols as certain. Both
#: consider every substring seen at least twice (4.2.1: counts "for all possible
#: sub-patterns"), of up to ``MAX_LENGTH`` symbols (the thesis limits the length without
#: saying to what; 5 is the longest learnt right-hand side of its Fig. 4.13(a), and the
#: limit of the thesis author's public learner). The test sequences are parsed on their
#: soft rows.
#: These are the library's `THESIS` and `THESIS_BASE` (`stare induce --settings thesis`).
PRIOR_WEIGHT = 1.0
MAX_LENGTH = 5
PROPOSED = replace(THESIS, prior_weight=PRIOR_WEIGHT, max_length=MAX_LENGTH)
METHODS = {"proposed": PROPOSED, "base": replace(THESIS_BASE, prior_weight=PRIOR_WEIGHT,
                                                 max_length=MAX_LENGTH)}
#: The settings of the rounds before 2026-12-24 (model term weighted 2, whole-sequence
#: data term, one-hot top symbols, the 8 best substrings of up to 4 symbols), kept so
#: that their tables can be printed again (`stare experiment hanoi --previous`).
PREVIOUS = {"proposed": replace(WHOLE_SEQUENCE, prior_weight=2.0, soft=False),
            "base": replace(WHOLE_SEQUENCE_BASE, prior_weight=2.0)}
THESIS = {"LL": (55, 43, 25, 284.63, 390.28), "LH": (37, 31, 15, 286.92, 393.26),
          "HL": (49, 11, 25, 306.25, 469.32), "HH": (30, 9, 15, 306.66, 469.46)}


def solution(disks: int, source: int = 1, target: int = 3, spare: int = 2) -> list[str]:
    """The optimal move sequence as symbols: l, the towers' pair, d for each move."""
    if disks == 0:
        return []
    return (solution(disks - 1, source, spare, target)
            + ["l", PAIRS[frozenset((source, target))], "d"]
            + solution(disks - 1, spare, target, source))


def task(disks: int) -> list[str]:
    """The demonstrated solution of ``disks`` disks: to tower 3 for an even count and to
    tower 2 for an odd one, so that every demonstration is the thesis's
    ((LAD)(LBD)(LCD))^n (section 4.4) cut short: the ideal-data grammar of its Fig. 4.13(b),
    S -> LADLBDLCD | SSLAD, derives the 3-disk solution as S S LAD, which moves the tower
    from 1 to 2 (to tower 3 it would be (LBD LAD LCD)^2 LBD)."""
    return solution(disks, 1, 3, 2) if disks % 2 == 0 else solution(disks, 1, 2, 3)


def _wrong(symbol: str, rng: np.random.Generator) -> str:
    return str(rng.choice([x for x in ALPHABET if x != symbol]))


def demonstrate(disks: int, noise: float, rng: np.random.Generator) -> Demonstration:
    """One demonstration with substitution errors at rate ``noise``."""
    truth = task(disks)
    reported = [_wrong(s, rng) if rng.random() < noise else s for s in truth]
    return confused_rows(truth, reported, ALPHABET, rng)


def four_disk_tests(count: int, level: str, rng: np.random.Generator) -> list[Demonstration]:
    """``count`` 4-disk demonstrations with Fig. 4.11's error statistics of ``level``.

    Of the thesis's 15 test sequences per level, exactly ``TEST_ERRORS[level][0]`` hold a
    wrong symbol and they hold ``TEST_ERRORS[level][1]`` in all (scaled to ``count``):
    independent errors at the same mean rate would leave 4.8 of 15 low-noise sequences
    and 1.5 of 15 high-noise ones error-free on average, against the thesis's 5 and 3
    (the real detector's errors come in bursts), and pure imitation succeeds exactly on
    the error-free ones.
    """
    sequences, errors = TEST_ERRORS[level]
    wrong = min(count, max(1, round(sequences * count / 15)))
    total = max(wrong, round(errors * count / 15))
    per = np.zeros(count, dtype=int)
    chosen = rng.choice(count, wrong, replace=False)
    per[chosen] = 1 + rng.multinomial(total - wrong, np.full(wrong, 1.0 / wrong))
    truth = task(4)
    out = []
    for k in per:
        reported = list(truth)
        for t in rng.choice(len(truth), min(int(k), len(truth)), replace=False):
            reported[t] = _wrong(truth[t], rng)
        out.append(confused_rows(truth, reported, ALPHABET, rng))
    return out


@dataclass(frozen=True)
class Participant:
    training: dict[str, list[Demonstration]]
    tests: dict[str, list[Demonstration]]


def participants(count: int = 5, repeats: int = 3, seed: int = 0) -> list[Participant]:
    """Per participant and noise level: the 2- and 3-disk and the 4-disk demonstrations."""
    tests = {level: four_disk_tests(count * repeats, level,
                                   np.random.default_rng([seed, k, 4]))
             for k, level in enumerate(NOISE)}
    out = []
    for p in range(count):
        train = {}
        for k, (level, noise) in enumerate(NOISE.items()):
            rng = np.random.default_rng([seed, p, k])
            train[level] = [demonstrate(d, noise, rng) for d in (2, 3) for _ in range(repeats)]
        out.append(Participant(train, {level: tests[level][p * repeats:(p + 1) * repeats]
                                       for level in NOISE}))
    return out


def success(grammar, tests: Sequence[Demonstration]) -> int:
    intended = tuple(task(4))
    return sum(corrected(grammar, t) == intended for t in tests)


@dataclass(frozen=True)
class Row:
    scenario: str
    method: str
    successes: int
    tests: int
    mdl: float | None
    #: of the grammars, how many derive the intended 4-disk sequence at all (one that
    #: cannot fails every test)
    derives: int | None = None


def combined(tables: Sequence[list[Row]]) -> list[Row]:
    """Several seeds' tables as one: successes and tests added, MDL averaged."""
    out = []
    for rows in zip(*tables, strict=True):
        mdls = [r.mdl for r in rows if r.mdl is not None]
        derives = [r.derives for r in rows if r.derives is not None]
        out.append(Row(rows[0].scenario, rows[0].method, sum(r.successes for r in rows),
                       sum(r.tests for r in rows), statistics.fmean(mdls) if mdls else None,
                       sum(derives) if derives else None))
    return out


def _learn(task: tuple[list[Demonstration], Settings]):
    return induce(*task)


def run(count: int = 5, repeats: int = 3, seed: int = 0,
        methods: dict[str, Settings] = METHODS, jobs: int = 1) -> list[Row]:
    """Fig. 4.10's table: successes and average MDL per scenario and method.

    ``jobs``: processes learning the grammars at once (each search is deterministic, so
    the table does not depend on it)."""
    people = participants(count, repeats, seed)
    keys = [(level, name) for level in NOISE for name in methods]
    tasks = [(p.training[level], methods[name]) for level, name in keys for p in people]
    if jobs > 1:
        with ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("fork")) as pool:
            results = list(pool.map(_learn, tasks))
    else:
        results = [_learn(t) for t in tasks]
    learnt = {key: results[k * len(people):(k + 1) * len(people)]
              for k, key in enumerate(keys)}
    clean = from_symbols(task(4), ALPHABET)
    derive = {key: sum(viterbi_parse(r.best.grammar.to_grammar(), ALPHABET, clean.rows).tree
                       is not None for r in results) for key, results in learnt.items()}
    rows = []
    for train in NOISE:
        for test in NOISE:
            tests = [t for p in people for t in p.tests[test]]
            for name in methods:
                results = learnt[train, name]
                wins = sum(success(r.best.grammar.to_grammar(), tests) for r in results)
                rows.append(Row(train + test, name, wins, len(results) * len(tests),
                                statistics.fmean(r.total for r in results),
                                derive[train, name]))
            intended = tuple(task(4))
            wins = sum(pure_imitation(t) == intended for t in tests)
            rows.append(Row(train + test, "pure imitation", wins * len(people),
                            len(people) * len(tests), None))
    return rows
