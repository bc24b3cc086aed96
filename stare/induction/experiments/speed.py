"""How long learning takes: 20 bag-of-balls demonstrations of up to 9 symbols.

The issue's target is under a minute on this machine. Each repeat draws a new trial
(noise 5 %, the same generator as `balls`) and times `induce` with each method's
default settings; the figures are the median and the slowest wall-clock time, and the
median CPU time of the process (``cpu``: on a shared machine it is what the search costs
by itself, the wall-clock time what a user waits under that load).
"""

from __future__ import annotations

import statistics
import time
from dataclasses import dataclass

import numpy as np

from stare.induction.baselines import METHODS
from stare.induction.experiments.balls import trial_demos
from stare.induction.search import Settings, induce


@dataclass(frozen=True)
class Row:
    method: str
    noise: float
    demos: int
    median: float
    slowest: float
    rounds: float
    scored: float
    cpu: float = 0.0


def run(repeats: int = 3, demos: int = 20, noises=(0.05, 0.2), seed: int = 0,
        methods: dict[str, Settings] = METHODS) -> list[Row]:
    rows = []
    for noise in noises:
        trials = [trial_demos(demos, noise, np.random.default_rng([seed, r]))[0]
                  for r in range(repeats)]
        for name, settings in methods.items():
            times, cpu, rounds, scored = [], [], [], []
            for noisy in trials:
                started, cpu_started = time.perf_counter(), time.process_time()
                result = induce(noisy, settings)
                times.append(time.perf_counter() - started)
                cpu.append(time.process_time() - cpu_started)
                rounds.append(result.rounds)
                scored.append(result.evaluated)
            rows.append(Row(name, noise, demos, statistics.median(times), max(times),
                            statistics.fmean(rounds), statistics.fmean(scored),
                            statistics.median(cpu)))
    return rows
