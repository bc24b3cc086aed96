"""`BeliefState`, the snapshot an `ActivityBelief` returns, and the entropy arithmetic behind it.

Split from the belief itself so the record and its helpers read apart from the parsers; "the
module docstring" below means `stare.belief.activity`'s, which holds every definition.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def entropy_bits(p: np.ndarray) -> float:
    """Shannon entropy in bits of a probability vector (0 log 0 = 0)."""
    p = np.asarray(p, dtype=float)
    p = p[p > 0.0]
    return max(0.0, float(-(p * np.log2(p)).sum()))


@dataclass(frozen=True, eq=False)
class BeliefState:
    """The belief about one person's activity after ``t`` steps.

    Arrays are read-only. ``posterior`` and ``prefix_log_likelihood`` are in
    ``grammars`` order / by grammar name; ``next_symbol`` is over
    ``alphabet``. See the module docstring for the definitions.

    Attributes
    ----------
    t: steps taken so far (0 before the first).
    observed: whether the last step was a real observation (False for a
        missing one, and at t = 0).
    prefix_log_likelihood: natural log of P_pre(o | E) per grammar (-inf if impossible).
    posterior: P(E | o), in grammar order; ``posterior_by_name`` the same by name.
    entropy_bits: H(E | o).
    continuing_entropy_bits: H(E | o, cont), the entropy after a missing observation.
    expected_entropy_bits: E[H'] of eq. 6.3 (the MEA score, eq. 6.8).
    mutual_information_bits: eq. 6.2 (the MMIA score, eq. 6.12), in [0, continuing_entropy_bits].
    next_symbol: P(next report = r | o, cont) over the alphabet (all zeros if nothing can follow).
    end_probability: P(string ends here | o, E) per grammar (0 for an impossible grammar).
    all_impossible: every grammar's prefix is impossible, so the posterior is the prior.
    """

    t: int
    observed: bool
    grammars: tuple[str, ...]
    alphabet: tuple[str, ...]
    prefix_log_likelihood: dict[str, float]
    posterior: np.ndarray
    posterior_by_name: dict[str, float]
    entropy_bits: float
    continuing_entropy_bits: float
    expected_entropy_bits: float
    mutual_information_bits: float
    next_symbol: np.ndarray
    end_probability: dict[str, float]
    all_impossible: bool
    phase_information_bits: float = 0.0

    @property
    def next_symbol_by_name(self) -> dict[str, float]:
        return {a: float(p) for a, p in zip(self.alphabet, self.next_symbol, strict=True)}

    @property
    def most_likely_next(self) -> str | None:
        """The report with the largest predictive probability (None if nothing can follow)."""
        if not self.next_symbol.any():
            return None
        return self.alphabet[int(np.argmax(self.next_symbol))]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _normalise_log(log_weights: np.ndarray) -> np.ndarray:
    """exp(log_weights) / sum, by log-sum-exp; entries at -inf get 0. Needs one finite entry."""
    finite = np.isfinite(log_weights)
    shifted = np.where(finite, log_weights - log_weights[finite].max(), -np.inf)
    w = np.exp(shifted)
    return w / w.sum()
