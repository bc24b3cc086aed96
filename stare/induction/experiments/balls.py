"""The bag-of-balls experiment (section 4.3): a^n b c^n with insertions and substitutions.

Each trial draws ``demos`` samples of a^n b c^n (n uniform in 1..4, at most 9 symbols)
and corrupts each symbol with probability ``noise``: half the time it is replaced by
another symbol of {a, b, c, d}, half the time a random symbol is inserted before it (d is
the unrelated noise symbol). The detector rows are `confused_rows`' (N(0.85, 0.1) for a
correct report, a less sure report at an error). Both methods learn from the same
demonstrations; every grammar is then scored the same way (the proposed prior and the
soft-input Viterbi likelihood of the noisy demonstrations). The model grammar
``S -> a S c | a b c`` (probabilities fitted to the drawn n) is scored on the
noise-free demonstrations (the same trial before corruption: on the noisy ones an
insertion makes it fail), and the description-length ratio is learnt / model (Fig. 4.4).
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stare.induction.baselines import METHODS
from stare.induction.demos import Demonstration, confused_rows
from stare.induction.rules import CountedGrammar
from stare.induction.score import description_length
from stare.induction.search import Settings, induce

ALPHABET = ("a", "b", "c", "d")


def corrupt(symbols: Sequence[str], noise: float, rng: np.random.Generator
            ) -> tuple[list[str | None], list[str]]:
    """(intended, reported): None in ``intended`` marks an inserted symbol."""
    truth: list[str | None] = []
    reported: list[str] = []
    for s in symbols:
        if rng.random() < noise:
            if rng.random() < 0.5:
                truth.append(s)
                reported.append(str(rng.choice([x for x in ALPHABET if x != s])))
                continue
            truth.append(None)
            reported.append(str(rng.choice(ALPHABET)))
        truth.append(s)
        reported.append(s)
    return truth, reported


def trial_demos(demos: int, noise: float, rng: np.random.Generator
                ) -> tuple[list[Demonstration], list[Demonstration], list[int]]:
    """(noisy, clean, n per sample) for one trial."""
    noisy, clean, ns = [], [], []
    for _ in range(demos):
        n = int(rng.integers(1, 5))
        word = ["a"] * n + ["b"] + ["c"] * n
        truth, reported = corrupt(word, noise, rng)
        noisy.append(confused_rows(truth, reported, ALPHABET, rng))
        clean.append(confused_rows(word, word, ALPHABET, rng))
        ns.append(n)
    return noisy, clean, ns


def model_grammar(ns: Sequence[int]) -> CountedGrammar:
    """S -> a S c | a b c with the maximum-likelihood probabilities for the drawn n."""
    return CountedGrammar.of([("S", ("a", "S", "c"), sum(n - 1 for n in ns) or 1e-9),
                              ("S", ("a", "b", "c"), len(ns))])


@dataclass(frozen=True)
class Row:
    noise: float
    method: str
    mdl: float
    sd: float
    ratio: float
    model_mdl: float
    seconds: float


def run(noises: Sequence[float] = (0.0, 0.05, 0.1, 0.15, 0.2), trials: int = 10,
        demos: int = 20, seed: int = 0, methods: dict[str, Settings] = METHODS) -> list[Row]:
    """Per noise level and method: mean MDL and ratio over the trials, mean time per run."""
    rows = []
    for k, noise in enumerate(noises):
        per: dict[str, list[tuple[float, float, float]]] = {m: [] for m in methods}
        models = []
        for t in range(trials):
            rng = np.random.default_rng([seed, k, t])
            noisy, clean, ns = trial_demos(demos, noise, rng)
            model = sum(description_length(model_grammar(ns), clean))
            models.append(model)
            for name, settings in methods.items():
                started = time.perf_counter()
                learnt = induce(noisy, settings).best.grammar
                seconds = time.perf_counter() - started
                mdl = sum(description_length(learnt, noisy))
                per[name].append((mdl, mdl / model, seconds))
        for name, runs in per.items():
            mdls = [r[0] for r in runs]
            rows.append(Row(noise, name, statistics.fmean(mdls),
                            statistics.pstdev(mdls), statistics.fmean(r[1] for r in runs),
                            statistics.fmean(models), statistics.fmean(r[2] for r in runs)))
    return rows
