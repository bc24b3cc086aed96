"""How long learning takes: 20 bag-of-balls demonstrations of up to 9 symbols.

The issue's target is under a minute on this machine. Each repeat draws a new trial
(noise 5 %, the same generator as `balls`) and times `induce` with each method's
default settings; the figures are the median and the slowest.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np

from stare.induction.baselines import METHODS
from stare.induction.experiments.balls import trial_demos
from stare.induction.search import induce


@dataclass(frozen=True)
class Row:
    method: str
    noise: float
    demos: int
    median: float
    slowest: float
    rounds: float
    scored: float


def run(repeats: int = 3, demos: int = 20, noises=(0.05, 0.2), seed: int = 0) -> list[Row]:
    rows = []
    for noise in noises:
        trials = [trial_demos(demos, noise, np.random.default_rng([seed, r]))[0]
                  for r in range(repeats)]
        for name, settings in METHODS.items():
            times, rounds, scored = [], [], []
            for noisy in trials:
                started = time.perf_counter()
                result = induce(noisy, settings)
                times.append(time.perf_counter() - started)
                rounds.append(result.rounds)
                scored.append(result.evaluated)
            rows.append(Row(name, noise, demos, statistics.median(times), max(times),
                            statistics.fmean(rounds), statistics.fmean(scored)))
    return rows
