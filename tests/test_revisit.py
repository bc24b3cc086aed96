"""The revisit policy (`stare.attention.revisit`): MI plus an age index, linear in tracks."""

from __future__ import annotations

import pytest

from stare.attention.policies import AttentionError, Candidate, choose, make_policy
from stare.attention.revisit import RevisitPolicy


def cands(**mi_h):
    return [Candidate(int(k[1:]), h, max(0.0, h - mi), mi) for k, (mi, h) in mi_h.items()]


def test_weight_zero_is_mmia_step_after_step():
    revisit, mmia = RevisitPolicy(weight=0.0), make_policy("mmia")
    for step in range(6):
        items = cands(t1=(0.2 + 0.1 * (step % 2), 1.0), t2=(0.25, 1.5), t3=(0.1, 0.2))
        assert (revisit.select(items, 1, step=step).chosen_ids
                == mmia.select(items, 1, step=step).chosen_ids)


def test_an_uncertain_track_passed_over_is_revisited():
    # t1 always has the larger MI; t2 has little MI but a whole bit of entropy left.
    policy = RevisitPolicy(weight=0.3)
    chosen = [policy.select(cands(t1=(0.2, 0.3), t2=(0.05, 1.0)), 1, step=s).chosen_ids[0]
              for s in range(8)]
    assert chosen[0] == 1 and 2 in chosen
    # MMIA never looks at t2.
    mmia = make_policy("mmia")
    assert {mmia.select(cands(t1=(0.2, 0.3), t2=(0.05, 1.0)), 1, step=s).chosen_ids[0]
            for s in range(8)} == {1}


def test_a_known_activity_gains_nothing_from_waiting():
    policy = RevisitPolicy(weight=5.0)
    for step in range(5):
        choice = policy.select(cands(t1=(0.1, 0.5), t2=(0.0, 0.0)), 1, step=step)
        assert choice.chosen_ids == (1,)
        assert [s.score for s in choice.scores if s.track_id == 2] == [0.0]


def test_ages_of_gone_tracks_are_forgotten_and_new_tracks_come_first():
    policy = RevisitPolicy()
    policy.select(cands(t1=(0.1, 1.0), t2=(0.2, 1.0)), 1, step=0)
    assert set(policy.last_chosen) == {1, 2}
    choice = policy.select(cands(t2=(0.2, 1.0)), 1, step=1, new_track_ids=[7])
    assert choice.chosen_ids == (7,) and set(policy.last_chosen) == {2, 7}


def test_bad_arguments():
    with pytest.raises(AttentionError, match="revisit weight"):
        RevisitPolicy(weight=-1)
    with pytest.raises(AttentionError, match="revisit keeps ages between steps"):
        choose("revisit", {1: (1.0, 0.5, 0.5)}, 1)
    assert isinstance(make_policy("revisit"), RevisitPolicy)
