"""Activity beliefs of one tracked person: which grammar explains what they do.

Modules: `activity` (`ActivityBelief`: a person's parsers, and the derivation of the
posterior, prediction and mutual information it computes), `closed_form` (that
computation), `checks` (the checks of its priors and confusion matrix, `BeliefError`),
`state` (`BeliefState`, the snapshot it returns, and the entropy arithmetic).

May import: `stare.grammar`, `stare.parsing`.
"""

from __future__ import annotations

from stare.belief.activity import CONFUSION_TOLERANCE as CONFUSION_TOLERANCE
from stare.belief.activity import OBSERVATION_MODELS, ActivityBelief, BeliefError
from stare.belief.activity import PRIOR_TOLERANCE as PRIOR_TOLERANCE
from stare.belief.state import BeliefState, entropy_bits

__all__ = ["OBSERVATION_MODELS", "ActivityBelief", "BeliefError", "BeliefState", "entropy_bits"]
