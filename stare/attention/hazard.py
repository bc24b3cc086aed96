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
    return math.fsum(map(c.next_symbol.__getitem__, disc_index)) if c.next_symbol else 0.0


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
    #: The weight of revisit's age term (`stare.attention.hazard_revisit`; 0 here), added in
    #: the same pass so that the sum costs one loop over the tracks, not two.
    revisit_weight = 0.0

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
        self._coef = tuple(self.coefficients.tolist())
        self.discriminative = tuple(discriminative)
        self.record: list | None = None
        self.first_seen: dict[int, int] = {}
        self.last_looked: dict[int, int] = {}
        self.looks: dict[int, int] = {}
        self.previous_mi: dict[int, float] = {}
        self.previous_mass: dict[int, float] = {}
        self._index: dict[tuple[str, ...], tuple[int, ...]] = {}
        self._now = 0
        self._budget = 1
        self._live: set[int] = set()

    def select(self, candidates, budget, *, min_mi=0.0, step=0, new_track_ids=()):
        self._now = step if isinstance(step, int) else 0
        self._budget = budget if isinstance(budget, int) and budget > 0 else 1
        choice = super().select(candidates, budget, min_mi=min_mi, step=step,
                                new_track_ids=new_track_ids)
        for track_id in choice.chosen_ids:
            self.last_looked[track_id] = step
            self.looks[track_id] = self.looks.get(track_id, 0) + 1
        return choice

    def _seen(self, new, items):
        live = {*new, *(c.track_id for c in items)}
        if live == self._live:  # the usual step: nobody came or went
            return
        self._live = live
        for table in (self.first_seen, self.last_looked, self.looks, self.previous_mi,
                      self.previous_mass):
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
        # One pass of float arithmetic per candidate: no array or tuple per candidate
        # (numpy's fixed cost per call outweighs a handful of tracks, and with hundreds of
        # tracks the garbage collector's passes over short-lived containers would).
        (b0, b_mi, b_h, b_eh, b_ph, b_p, b_ph_h, b_la, b_alive, b_looks, b_p_la, b_h_la,
         b_dmi, b_dp) = self._coef
        first, looked, looks = self.first_seen, self.last_looked, self.looks
        prev_mi, prev_p = self.previous_mi, self.previous_mass
        log1p, weight = math.log1p, self.weight
        same = eligible[0].terminals if eligible else ()
        index = self._disc_index(same)
        record = self.record
        revisit, budget, live = self.revisit_weight, self._budget, max(1, len(self._live))
        scores = []
        for c in eligible:
            t = c.track_id
            idx = index if c.terminals == same else self._disc_index(c.terminals)
            p = disc_mass(c, idx)
            mi, h = c.mutual_information_bits, c.entropy_bits
            start = first[t]
            age = step - looked.get(t, start)
            la = log1p(age) if age > 0 else 0.0
            pm, pp = prev_mi.get(t), prev_p.get(t)
            d_mi, d_p = (0.0, 0.0) if pm is None else (mi - pm, p - pp)
            prev_mi[t], prev_p[t] = mi, p
            z = (b0 + b_mi * mi + b_h * h + b_eh * c.expected_entropy_bits
                 + b_ph * c.phase_information_bits + b_p * p + b_ph_h * p * h + b_la * la
                 + b_alive * log1p(step - start) + b_looks * log1p(looks.get(t, 0))
                 + b_p_la * p * la + b_h_la * h * la + b_dmi * d_mi + b_dp * d_p)
            hazard = self._hazard_of(z)
            if record is not None:
                record.append((step, t, features(c, age, step - start, looks.get(t, 0), idx,
                                                 None if pm is None else (pm, pp))))
            score = mi + weight * h * hazard
            if revisit:
                score = score + revisit * h * min(1.0, age * budget / live)
            scores.append(Score(t, score, mi, c.expected_entropy_bits, h))
        ranked = sorted(scores, key=lambda s: (-s.score, s.track_id))
        return scores, [s.track_id for s in ranked[:left]]

    @staticmethod
    def _hazard_of(z: float) -> float:
        """The logistic function, without overflow for a very negative logit."""
        return 1.0 / (1.0 + math.exp(-z)) if z > -700.0 else 0.0

    def _rate(self, c, step):  # a candidate left out by min_mi: its MI alone
        return Score(c.track_id, c.mutual_information_bits, c.mutual_information_bits,
                     c.expected_entropy_bits, c.entropy_bits)

    def __repr__(self) -> str:
        return f"HazardPolicy(weight={self.weight!r})"
