"""``hazard``: MMIA's mutual information plus a learnt hazard of the discriminative action.

MMIA (thesis eq. 6.12) values the next observation only, through the belief's own
prediction of it. Between looks that prediction goes stale: a person unobserved for a few
steps has a belief that no longer knows where they are in their activity, so its
probability that they load or unload *now* is spread thin over many steps, their MI stays
flat, and the few steps in which one look would tell a delivery from a collection pass
unseen. An oracle that looks at people while they load or unload reaches macro AUC 0.991
at the same budget (MMIA 0.967): the gap is *when* MMIA looks.

This policy adds to each track's MI the expected value of catching its discriminative
action now::

    score_k = MI_k + w * H(E_k | o) * P(discriminative action now | features_k)

The probability is a logistic model (`FEATURES`) of what the belief says (MI, entropy,
expected entropy, phase information, its predicted mass on the discriminative reports)
and of what the policy itself knows about the track: steps since it was last observed,
steps since it appeared, looks so far, how its MI and predicted mass changed since the
step before (a mass that falls while the person goes unseen is a window closing). It is
trained on generated sets that are none of the evaluation sets (`stare experiment
attention-scorer` writes `stare.attention.hazard_model`), from the truth of each
track-step under the behaviour of this policy; the discriminative terminals are those
that only some grammars use (load, unload). Each track is scored alone from its own
belief and history (an index policy, linear in tracks, as a Whittle index is), so a
decision is one vectorised pass.
``w = 0`` ranks exactly as ``mmia`` does.

The policy keeps per-track counters between calls: use one object per camera.
"""

from __future__ import annotations

import math

import numpy as np

from stare.attention.base import Policy, Score, _bits

__all__ = ["DEFAULT_WEIGHT", "FEATURES", "HazardPolicy", "features"]

#: The weight of the hazard term, chosen on the development set (docs/attention.md).
DEFAULT_WEIGHT = 0.3

#: The model's inputs, in order (`features`); the constant comes first.
FEATURES = ("bias", "mi", "entropy", "expected_entropy", "phase", "p_disc", "p_disc_x_h",
            "log_age", "log_alive", "log_looks", "p_disc_x_log_age", "h_x_log_age",
            "d_mi", "d_p_disc")


def disc_mass(c, disc_index: tuple[int, ...]) -> float:
    """The belief's predicted probability that the next report is a discriminative one."""
    return math.fsum(c.next_symbol[i] for i in disc_index) if c.next_symbol else 0.0


def features(c, age: int, alive: int, looks: int, disc_index: tuple[int, ...],
             previous: tuple[float, float] | None = None) -> list[float]:
    """One candidate's `FEATURES`: ``age`` steps since last observed (or since it appeared),
    ``alive`` steps since it appeared, ``looks`` observations so far; ``disc_index`` the
    positions of the discriminative terminals in ``c.terminals``; ``previous`` the track's
    (MI, discriminative mass) one step before (None: the changes are 0)."""
    p = disc_mass(c, disc_index)
    h, mi = c.entropy_bits, c.mutual_information_bits
    la = math.log1p(age)
    d_mi, d_p = (0.0, 0.0) if previous is None else (mi - previous[0], p - previous[1])
    return [1.0, mi, h, c.expected_entropy_bits, c.phase_information_bits, p, p * h, la,
            math.log1p(alive), math.log1p(looks), p * la, h * la, d_mi, d_p]


class HazardPolicy(Policy):
    """Top-``budget`` by MI + w x H x P(discriminative action now); see the module docstring.

    ``coefficients``: the logistic model over `FEATURES` (default: the trained one of
    `stare.attention.hazard_model`); ``discriminative``: its terminal names. ``record``, if
    a list, receives ``(step, track_id, features)`` for every scored candidate (training).
    """

    name, tag, uses_min_mi = "hazard", "max-mi-hazard", True

    def __init__(self, weight: float = DEFAULT_WEIGHT, coefficients=None,
                 discriminative=None) -> None:
        if coefficients is None or discriminative is None:
            from stare.attention import hazard_model

            coefficients = hazard_model.COEFFICIENTS if coefficients is None else coefficients
            discriminative = (hazard_model.DISCRIMINATIVE if discriminative is None
                              else discriminative)
        self.weight = _bits(weight, "hazard weight")
        coef = coefficients
        self.coefficients = np.asarray(coef, dtype=float)
        if self.coefficients.shape != (len(FEATURES),) or not np.isfinite(
                self.coefficients).all():
            raise ValueError(f"the hazard model needs {len(FEATURES)} finite coefficients "
                             f"({', '.join(FEATURES)}), got {coef!r}")
        self.discriminative = tuple(discriminative)
        self.record: list | None = None
        self.first_seen: dict[int, int] = {}
        self.last_looked: dict[int, int] = {}
        self.looks: dict[int, int] = {}
        self.previous: dict[int, tuple[float, float]] = {}
        self._index: dict[tuple[str, ...], tuple[int, ...]] = {}
        self._now = 0

    def select(self, candidates, budget, *, min_mi=0.0, step=0, new_track_ids=()):
        self._now = step if isinstance(step, int) else 0
        choice = super().select(candidates, budget, min_mi=min_mi, step=step,
                                new_track_ids=new_track_ids)
        for track_id in choice.chosen_ids:
            self.last_looked[track_id] = step
            self.looks[track_id] = self.looks.get(track_id, 0) + 1
        return choice

    def _seen(self, new, items):
        live = {*new, *(c.track_id for c in items)}
        for table in (self.first_seen, self.last_looked, self.looks, self.previous):
            for gone in [t for t in table if t not in live]:
                del table[gone]
        for track_id in live:
            self.first_seen.setdefault(track_id, self._now)

    def _disc_index(self, terminals: tuple[str, ...]) -> tuple[int, ...]:
        found = self._index.get(terminals)
        if found is None:
            found = tuple(i for i, t in enumerate(terminals) if t in self.discriminative)
            self._index[terminals] = found
        return found

    def _pick(self, eligible, left, step):
        if not eligible:
            return [], []
        rows = []
        for c in eligible:
            first = self.first_seen[c.track_id]
            age = step - self.last_looked.get(c.track_id, first)
            index = self._disc_index(c.terminals)
            rows.append(features(c, age, step - first, self.looks.get(c.track_id, 0), index,
                                 self.previous.get(c.track_id)))
            self.previous[c.track_id] = (c.mutual_information_bits, disc_mass(c, index))
        x = np.asarray(rows)
        hazard = self._hazard(x)
        if self.record is not None:
            self.record.extend((step, c.track_id, r) for c, r in zip(eligible, rows,
                                                                    strict=True))
        scores = [Score(c.track_id, c.mutual_information_bits
                        + self.weight * c.entropy_bits * float(p),
                        c.mutual_information_bits, c.expected_entropy_bits, c.entropy_bits)
                  for c, p in zip(eligible, hazard, strict=True)]
        ranked = sorted(scores, key=lambda s: (-s.score, s.track_id))
        return scores, [s.track_id for s in ranked[:left]]

    def _hazard(self, x: np.ndarray) -> np.ndarray:
        """P(discriminative action now) of each row of features."""
        return 1.0 / (1.0 + np.exp(-(x @ self.coefficients)))

    def _rate(self, c, step):  # a candidate left out by min_mi: its MI alone
        return Score(c.track_id, c.mutual_information_bits, c.mutual_information_bits,
                     c.expected_entropy_bits, c.entropy_bits)

    def __repr__(self) -> str:
        return f"HazardPolicy(weight={self.weight!r})"
