"""A simulated action detector following the thesis noise model.

For a person whose true symbol is ``a``, the detector reports one likelihood per
symbol of the alphabet: the peak symbol gets a draw from N(correct_mean, sigma),
every other symbol a draw from N(other_mean, sigma), and all values are clipped
to ``[floor, 1]`` (so none is ever 0). The peak is the true symbol, except that
with probability ``substitution_rate`` it is a wrong symbol chosen uniformly
among the others: the true and the wrong symbol swap roles.

Draws are reproducible per observation: `SimulatedDetector.observe_for` derives
the generator for ``(track_id, step)`` from ``SeedSequence([seed, track_id,
step])``, so a value never depends on which other tracks or steps were observed
before, or in which process. Every observation consumes the same draws whatever
its outcome (one uniform, one integer, one normal per symbol).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from stare._integers import checked_int

__all__ = ["Observation", "SimulatedDetector", "derived_seed", "detector_confusion"]


@dataclass(frozen=True, eq=False)
class Observation:
    """One simulated detection: ``likelihoods`` in alphabet order (a fresh float64
    array), the symbol that got the peak draw, and whether that was a substitution."""

    likelihoods: np.ndarray
    true_symbol: str
    peak_symbol: str

    @property
    def substituted(self) -> bool:
        return self.peak_symbol != self.true_symbol


def _real(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float | np.integer | np.floating):
        raise TypeError(f"{name} must be a real number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"{name} must be finite, got {number}")
    return number


def _key_part(name: str, value: object) -> int:
    return checked_int(value, name, type_error=TypeError)


class SimulatedDetector:
    """Simulated per-symbol likelihoods for a true symbol (see the module docstring).

    ``alphabet`` fixes the order of the likelihood vector; its symbols must be
    distinct non-empty strings. ``seed`` and the parts of every ``rng_key`` must be
    non-negative integers.
    """

    def __init__(
        self,
        alphabet: Sequence[str],
        *,
        correct_mean: float = 0.85,
        other_mean: float = 0.15,
        sigma: float = 0.1,
        floor: float = 0.01,
        substitution_rate: float = 0.2,
        seed: int = 0,
    ):
        if isinstance(alphabet, str):
            raise TypeError("alphabet must be a sequence of symbols, not one string")
        symbols = tuple(alphabet)
        if not symbols:
            raise ValueError("alphabet must not be empty")
        for symbol in symbols:
            if not isinstance(symbol, str) or not symbol:
                raise ValueError(f"alphabet symbols must be non-empty strings, got {symbol!r}")
        if len(set(symbols)) != len(symbols):
            repeated = sorted({s for s in symbols if symbols.count(s) > 1})
            raise ValueError(f"alphabet symbols must be distinct; repeated: {repeated}")
        self._alphabet = symbols
        self._index = {s: i for i, s in enumerate(symbols)}
        self.correct_mean = _real("correct_mean", correct_mean)
        self.other_mean = _real("other_mean", other_mean)
        self.sigma = _real("sigma", sigma)
        if self.sigma < 0:
            raise ValueError(f"sigma must be >= 0, got {self.sigma}")
        self.floor = _real("floor", floor)
        if not 0 < self.floor <= 1:
            raise ValueError(f"floor must be in (0, 1], got {self.floor}")
        self.substitution_rate = _real("substitution_rate", substitution_rate)
        if not 0 <= self.substitution_rate <= 1:
            raise ValueError(f"substitution_rate must be in [0, 1], got {self.substitution_rate}")
        self.seed = _key_part("seed", seed)
        self._stream = np.random.default_rng(np.random.SeedSequence([self.seed]))

    @property
    def alphabet(self) -> tuple[str, ...]:
        """The symbols, in the order of the likelihood vectors."""
        return self._alphabet

    def index(self, symbol: str) -> int:
        """Position of ``symbol`` in the alphabet; ValueError if it is not in it."""
        try:
            return self._index[symbol]
        except (KeyError, TypeError):
            raise ValueError(
                f"unknown symbol {symbol!r}; the alphabet is {list(self._alphabet)}"
            ) from None

    def generator(self, rng_key: Sequence[int]) -> np.random.Generator:
        """The generator for one observation: ``SeedSequence([seed, *rng_key])``."""
        if isinstance(rng_key, str | bytes):
            raise TypeError(f"rng_key must be a tuple of integers, got {rng_key!r}")
        parts = [_key_part(f"rng_key[{i}]", v) for i, v in enumerate(rng_key)]
        return np.random.default_rng(np.random.SeedSequence([self.seed, *parts]))

    def sample(self, true_symbol: str, rng_key: Sequence[int] | None = None) -> Observation:
        """One observation of ``true_symbol``, with its peak and substitution.

        With ``rng_key`` the draw comes from `generator` and is reproducible on its
        own; without it, it comes from the detector's own stream, so it depends on
        every earlier keyless call.
        """
        truth = self.index(true_symbol)
        rng = self._stream if rng_key is None else self.generator(rng_key)
        n = len(self._alphabet)
        substitute = rng.random() < self.substitution_rate
        offset = int(rng.integers(1, n)) if n > 1 else 0
        noise = rng.standard_normal(n)
        peak = (truth + offset) % n if substitute and n > 1 else truth
        values = self.other_mean + self.sigma * noise
        values[peak] = self.correct_mean + self.sigma * noise[peak]
        np.clip(values, self.floor, 1.0, out=values)
        return Observation(values, true_symbol, self._alphabet[peak])

    def observe(self, true_symbol: str, rng_key: Sequence[int] | None = None) -> np.ndarray:
        """The likelihood vector (alphabet order) for ``true_symbol``; see `sample`."""
        return self.sample(true_symbol, rng_key).likelihoods

    def observe_for(self, track_id: int, step: int, true_symbol: str) -> np.ndarray:
        """The likelihood vector of track ``track_id`` at ``step``: the same numbers
        whatever else was observed, in this process or another."""
        return self.observe(true_symbol, (track_id, step))

    def __repr__(self) -> str:
        return (
            f"SimulatedDetector({list(self._alphabet)!r}, correct_mean={self.correct_mean}, "
            f"other_mean={self.other_mean}, sigma={self.sigma}, floor={self.floor}, "
            f"substitution_rate={self.substitution_rate}, seed={self.seed})"
        )


def detector_confusion(alphabet: Sequence[str], substitution_rate: float) -> np.ndarray:
    """C[r, q] = P(the detector's peak is r | true q) of `SimulatedDetector`: 1 - rate on
    the diagonal, the rate spread evenly over the other symbols."""
    n = len(alphabet)
    if n == 1:
        return np.ones((1, 1))
    c = np.full((n, n), substitution_rate / (n - 1))
    np.fill_diagonal(c, 1.0 - substitution_rate)
    return c


def derived_seed(*entropy: int) -> int:
    """A seed from several integers (the first uint32 of ``SeedSequence(entropy)``): the
    evaluation and the simulated-detector service derive the detector's and the random
    policy's seeds from (seed, clip index[, 1]) with it, so both make the same draws."""
    return int(np.random.SeedSequence(list(entropy)).generate_state(1, dtype=np.uint32)[0])
