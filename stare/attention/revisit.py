"""``revisit``: MMIA's mutual information plus an index for the value of looking later.

MMIA (thesis eq. 6.12) values the next observation only. A person whose activity is
still uncertain but whose next look would teach little *now* (their discriminative
action is not due yet, or their belief has lost track of where they are in it) gets a
low MI, is passed over step after step, and their MI can stay flat while the unloading
happens unseen: the last look that places them in their activity is too old for the
belief to say when the unloading is due. What a look is worth is then not only the MI
of this step but what it keeps possible later.

The index keeps each track's value independent of the others (as a Whittle index of a
restless bandit does), so a decision costs one pass over the candidates::

    score_k = MI_k + w * H(E_k | o) * min(1, age_k * budget / n)

``age_k``: steps since this policy last chose track k (or since k first appeared), ``n``:
the live tracks. ``age * budget / n`` is the share of a round-robin cycle for which k has
gone unseen: after a whole cycle the revisit term is at its full ``w`` times the entropy
still to resolve, and a track whose activity is known (H = 0) never gains from waiting.
A look resets the age, so the term is what is lost by waiting longer: it grows as the
belief's idea of where the person is in their activity goes stale. ``w = 0`` is MMIA.

Candidates that were tried on a development set (seed 11, not the sets reported;
docs/attention.md gives the figures): this age index at several weights, the phase
information weight of `stare.attention.policies.MmiaPolicy`. The policy keeps its ages
between calls: use one `RevisitPolicy` per camera, like round-robin.
"""

from __future__ import annotations

from stare.attention.base import Policy, Score, _bits

__all__ = ["DEFAULT_WEIGHT", "RevisitPolicy"]

#: The revisit weight picked on the development set (docs/attention.md).
DEFAULT_WEIGHT = 0.3


class RevisitPolicy(Policy):
    """Top-``budget`` by MI + w x H x (share of a cycle unseen); see the module docstring.

    ``last_chosen`` maps each track id to the step this policy last chose it (or first
    saw it); tracks that are gone are forgotten at the next call.
    """

    name, tag, uses_min_mi = "revisit", "max-mi-revisit", True

    def __init__(self, weight: float = DEFAULT_WEIGHT) -> None:
        self.weight = _bits(weight, "revisit weight")
        self.last_chosen: dict[int, int] = {}
        self._live = 1
        self._budget = 1

    def select(self, candidates, budget, *, min_mi=0.0, step=0, new_track_ids=()):
        self._budget = budget if isinstance(budget, int) and budget > 0 else 1
        choice = super().select(candidates, budget, min_mi=min_mi, step=step,
                                new_track_ids=new_track_ids)
        for track_id in choice.chosen_ids:
            self.last_chosen[track_id] = step
        return choice

    def _seen(self, new, items):
        live = {*new, *(c.track_id for c in items)}
        self._live = max(1, len(live))
        for gone in [t for t in self.last_chosen if t not in live]:
            del self.last_chosen[gone]

    def _pick(self, eligible, left, step):
        for c in eligible:
            self.last_chosen.setdefault(c.track_id, step)
        return self._top(eligible, left, step)

    def _rate(self, c, step):
        age = step - self.last_chosen.get(c.track_id, step)
        share = min(1.0, age * self._budget / self._live)
        score = c.mutual_information_bits + self.weight * c.entropy_bits * share
        return Score(c.track_id, score, c.mutual_information_bits, c.expected_entropy_bits,
                     c.entropy_bits)

    def __repr__(self) -> str:
        return f"RevisitPolicy(weight={self.weight!r})"
