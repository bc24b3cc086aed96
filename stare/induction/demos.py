"""Demonstrations: what the detector reported at each step and how sure it was.

A `Demonstration` keeps, per step, the likelihood row over the alphabet (what the
soft-input parser reads), the reported symbol and its confidence P(s_i) (what the
substring table weights by, eq. 4.3). Read from an observation file, the reported
symbol is the row's argmax and its confidence the row's maximum clipped to [0, 1]
(detector scores are read as probabilities, as in the thesis); a one-hot row is a hard
symbol of confidence 1.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stare.parsing.observations import ObservationError, read_observations


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstration: ``rows[t]`` over ``alphabet``, ``symbols[t]`` reported with
    confidence ``confidences[t]``; ``source`` names it in messages."""

    alphabet: tuple[str, ...]
    rows: np.ndarray
    symbols: tuple[str, ...]
    confidences: tuple[float, ...]
    source: str = "<demonstration>"

    def __len__(self) -> int:
        return len(self.symbols)

    def hard(self) -> Demonstration:
        """The reports as one-hot rows (what the parser reads when the likelihood is not
        soft), keeping their confidences for the substring table."""
        rows = from_symbols(self.symbols, self.alphabet, self.source).rows
        return Demonstration(self.alphabet, rows, self.symbols, self.confidences, self.source)

    def reported(self) -> Demonstration:
        """Rows from the reports alone: the reported symbol gets its confidence c and
        every other terminal (1 - c) / (n - 1). What the soft-input parser reads when the
        learner is given only the top symbol and its certainty (the thesis's Hanoi
        learner): a reinterpretation costs log(c (n - 1) / (1 - c))."""
        n = len(self.alphabet)
        if n < 2:
            return self.hard()
        conf = np.clip(np.asarray(self.confidences, dtype=float), 1e-6, 1.0 - 1e-6)
        rows = np.repeat(((1.0 - conf) / (n - 1))[:, None], n, axis=1)
        index = {a: i for i, a in enumerate(self.alphabet)}
        rows[np.arange(len(self)), [index[s] for s in self.symbols]] = conf
        return Demonstration(self.alphabet, rows, self.symbols, self.confidences, self.source)


def span_probability(confidences: Sequence[float]) -> float:
    """P(lambda) of eq. 4.3: the geometric mean of the symbols' confidences."""
    if not confidences:
        raise ValueError("an empty span has no probability")
    if min(confidences) <= 0.0:
        return 0.0
    return math.exp(sum(math.log(c) for c in confidences) / len(confidences))


def from_symbols(symbols: Sequence[str], alphabet: Sequence[str],
                 source: str = "<demonstration>") -> Demonstration:
    """A clean demonstration: one-hot rows, confidence 1."""
    alphabet = tuple(alphabet)
    index = {a: i for i, a in enumerate(alphabet)}
    rows = np.zeros((len(symbols), len(alphabet)))
    for t, s in enumerate(symbols):
        if s not in index:
            raise ValueError(f"{source}: symbol {s!r} at step {t + 1} is not in the alphabet "
                             f"({', '.join(alphabet)})")
        rows[t, index[s]] = 1.0
    return Demonstration(alphabet, rows, tuple(symbols), (1.0,) * len(symbols), source)


def from_rows(rows: np.ndarray, alphabet: Sequence[str],
              source: str = "<demonstration>") -> Demonstration:
    """A demonstration from likelihood rows: the argmax reported, its value the confidence."""
    rows = np.asarray(rows, dtype=float)
    top = rows.argmax(axis=1)
    alphabet = tuple(alphabet)
    conf = np.clip(rows[np.arange(len(rows)), top], 0.0, 1.0)
    return Demonstration(alphabet, rows, tuple(alphabet[i] for i in top),
                         tuple(float(c) for c in conf), source)


def read_demonstration(path: str | os.PathLike, alphabet: Sequence[str] | None = None
                       ) -> Demonstration:
    """An observation file (`stare parse --obs` format) as a demonstration.

    Missing observations have no reported symbol, so a demonstration may not contain
    any: an `ObservationError` names the line.
    """
    obs = read_observations(path, alphabet)
    for seen, line in zip(obs.observed, obs.lines, strict=True):
        if not seen:
            raise ObservationError(
                "a missing observation (empty row) in a demonstration: a demonstration "
                "needs a reported symbol at every step; remove the row", obs.source, line)
    for lik, line in zip(obs.likelihoods, obs.lines, strict=True):
        if float(lik.max()) <= 0.0:
            raise ObservationError(
                "every likelihood of the row is 0, so no symbol is reported: give the "
                "detector's score for at least one terminal", obs.source, line)
    return from_rows(np.array(obs.likelihoods), obs.terminals, obs.source)


def confused_rows(truth: Sequence[str | None], reported: Sequence[str], alphabet: Sequence[str],
                  rng: np.random.Generator, *, sd: float = 0.1) -> Demonstration:
    """Simulated detector rows for ``reported`` symbols whose intended ones are ``truth``.

    The thesis's model (section 4.3): a correct symbol has confidence N(0.85, sd), a
    wrong one N(0.15, sd). A correct report therefore gets N(0.85, sd) and every other
    terminal N(0.15, sd). At an error (``truth[t] != reported[t]``; None for an inserted
    step) the reported symbol is a wrong one, so it gets N(0.15, sd) too, and stays the
    row's largest (the others, the intended one included, are capped just below it):
    the detector is unsure of the whole step, which is section 4.2.2's assumption that
    noise lowers the certainty of the reported symbol. All clipped to [0.01, 1].
    """
    alphabet = tuple(alphabet)
    index = {a: i for i, a in enumerate(alphabet)}
    rows = np.clip(rng.normal(0.15, sd, size=(len(reported), len(alphabet))), 0.01, 1.0)
    for t, (want, got) in enumerate(zip(truth, reported, strict=True)):
        if want == got:
            rows[t, index[got]] = np.clip(rng.normal(0.85, sd), 0.01, 1.0)
            continue
        top = rows[t, index[got]] = max(float(np.clip(rng.normal(0.15, sd), 0.01, 1.0)), 0.02)
        others = np.arange(len(alphabet)) != index[got]
        rows[t, others] = np.minimum(rows[t, others], top - 0.01)
    return from_rows(rows, alphabet, "<simulated>")
