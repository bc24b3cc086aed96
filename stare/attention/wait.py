"""``mmia-wait``: MMIA whose new tracks wait for a belief instead of taking the budget first.

Every other policy observes a track that has no belief yet (its first step) before
anything else (`stare.attention.base.Policy`'s new-track rule). The thesis's MMIA does
not say what to do with such a track: it has no posterior, so no MI to rank. Observing it
first spends a look blind, at the moment a person appears; on the generated 273-track set
a new track appears about every 3.5 steps, so with budget 1 more than a quarter of the
looks go there.

Here a new track gets only the budget that the scored candidates leave (none with budget
1 while any track has a belief; after them in `Choice.chosen_ids`). From its next step it
has a belief, stepped once with a missing observation, and competes by its MI like every
other track. The scored candidates are ranked exactly as ``mmia`` ranks them (thesis eq.
6.12, no phase weight), so the two policies differ only in when a new track's first look
is spent. With no scored candidate (the first step of a clip) the new tracks are observed
first as usual.

Measured (docs/attention.md): above MMIA on the development set and the demo clip, below
it within a seed's spread on the 273-track set; so a candidate, not a replacement.
"""

from __future__ import annotations

from stare.attention.base import Policy, Score

__all__ = ["WaitMmiaPolicy"]


class WaitMmiaPolicy(Policy):
    """Top-``budget`` by MI among the tracks with a belief; new tracks get what is left."""

    name, tag, uses_min_mi, new_first = "mmia-wait", "max-mi-wait", True, False

    def _rate(self, c, step):
        return Score(c.track_id, c.mutual_information_bits, c.mutual_information_bits,
                     c.expected_entropy_bits, c.entropy_bits)

    _pick = Policy._top
