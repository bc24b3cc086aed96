"""``hazard-revisit``: MMIA plus both the learnt hazard and the revisit index.

`revisit` (`stare.attention.revisit`) wins where MMIA passes a person over until their
unloading has gone by unseen (the demo clip, the VIRAT sample); `hazard`
(`stare.attention.hazard`) adds the learnt probability that the person loads or unloads
now. Each term is one track's own number, so their sum is still an index (linear in
tracks)::

    score_k = MI_k + w_h * H_k * P(discriminative action now | features_k)
                   + w_r * H_k * min(1, age_k * budget / n)

``age_k``: steps since the track was last observed (or appeared), ``n`` the live tracks,
as in `revisit`; the hazard as in `hazard`, with its trained model. Both weights are the
single policies' own (0.3 each), not tuned again: on the development set this sum was
the first of the index policies above MMIA (docs/attention.md). ``w_h = w_r = 0`` is MMIA.
"""

from __future__ import annotations

from stare.attention.base import _bits
from stare.attention.hazard import DEFAULT_WEIGHT as HAZARD_WEIGHT
from stare.attention.hazard import HazardPolicy
from stare.attention.revisit import DEFAULT_WEIGHT as REVISIT_WEIGHT

__all__ = ["HazardRevisitPolicy"]


class HazardRevisitPolicy(HazardPolicy):
    """Top-``budget`` by MI + w_h H P(discriminative now) + w_r H (share of a cycle unseen)."""

    name, tag = "hazard-revisit", "max-mi-hazard-revisit"

    def __init__(self, weight: float = HAZARD_WEIGHT, revisit_weight: float = REVISIT_WEIGHT,
                 coefficients=None, discriminative=None) -> None:
        super().__init__(weight, coefficients=coefficients, discriminative=discriminative)
        # `HazardPolicy._pick` adds the age term in its own pass over the tracks.
        self.revisit_weight = _bits(revisit_weight, "revisit weight")

    def __repr__(self) -> str:
        return (f"HazardRevisitPolicy(weight={self.weight!r}, "
                f"revisit_weight={self.revisit_weight!r})")
