"""The ``hazard-revisit`` policy (stare.attention.hazard_revisit): hazard's score plus
revisit's age index, each track scored alone."""

from __future__ import annotations

import numpy as np
import pytest

from stare.attention.hazard import FEATURES, HazardPolicy
from stare.attention.hazard_revisit import HazardRevisitPolicy
from stare.attention.policies import Candidate, make_policy
from stare.attention.revisit import RevisitPolicy

TERMS = ("load", "unload", "wander")
COEF = np.linspace(-1.0, 1.0, len(FEATURES))


def cand(track_id, h, mi, p_disc=0.0):
    return Candidate(track_id, h, max(0.0, h - mi), mi, 0.1,
                     next_symbol=(p_disc / 2, p_disc / 2, 1.0 - p_disc), terminals=TERMS)


def steps(rng, n_steps=12):
    for step in range(n_steps):
        yield step, [cand(i, h, h * f, p) for i, (h, f, p) in
                     enumerate(rng.uniform(0, 1, size=(5, 3)))]


def test_the_score_is_hazards_plus_revisits_age_term():
    both = HazardRevisitPolicy(0.7, 0.4, coefficients=COEF, discriminative=("load", "unload"))
    hazard = HazardPolicy(0.7, coefficients=COEF, discriminative=("load", "unload"))
    for step, cs in steps(np.random.default_rng(2)):
        ages = {c.track_id: step - both.last_looked.get(c.track_id,
                                                       both.first_seen.get(c.track_id, step))
                for c in cs}
        got = {s.track_id: s.score for s in both.select(cs, 1, step=step).scores}
        # hazard alone, fed the same looks, gives the first two terms
        base = {s.track_id: s.score for s in hazard.select(cs, 1, step=step).scores}
        hazard.last_looked, hazard.looks = dict(both.last_looked), dict(both.looks)
        for c in cs:
            share = min(1.0, ages[c.track_id] / len(cs))
            assert got[c.track_id] == pytest.approx(
                base[c.track_id] + 0.4 * c.entropy_bits * share, rel=1e-12)


def test_without_the_hazard_it_ranks_as_revisit():
    both = HazardRevisitPolicy(0.0, 0.3)
    revisit = RevisitPolicy(0.3)
    for step, cs in steps(np.random.default_rng(3), 20):
        assert both.select(cs, 1, step=step).chosen_ids == revisit.select(
            cs, 1, step=step).chosen_ids


def test_registered_with_the_single_policies_weights():
    policy = make_policy("hazard-revisit")
    assert isinstance(policy, HazardRevisitPolicy)
    assert (policy.weight, policy.revisit_weight) == (0.3, 0.3)
