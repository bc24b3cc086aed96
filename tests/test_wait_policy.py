"""``mmia-wait`` (stare.attention.wait): MMIA's ranking, new tracks only with the budget the
scored candidates leave."""

from __future__ import annotations

import pytest

from stare.attention.policies import KNOWN_POLICIES, POLICIES, AttentionError, make_policy

CANDIDATES = {1: (1.0, 0.5, 0.3), 2: (1.0, 0.8, 0.1), 4: (1.5, 1.4, 0.05)}


def test_registered_beside_the_default_comparisons():
    assert "mmia-wait" in KNOWN_POLICIES and "mmia-wait" not in POLICIES


@pytest.mark.parametrize("budget", [0, 1, 2, 3])
def test_the_scored_tracks_are_mmias_and_new_tracks_take_what_is_left(budget):
    mmia = make_policy("mmia").select(CANDIDATES, budget)  # no new track: MMIA's choice
    got = make_policy("mmia-wait").select(CANDIDATES, budget, new_track_ids=[7, 3])
    assert got.chosen_ids[:len(mmia.chosen_ids)] == mmia.chosen_ids
    assert [s.score for s in got.scores] == [s.score for s in mmia.scores]
    assert got.chosen_ids[len(mmia.chosen_ids):] == ()
    more = make_policy("mmia-wait").select(CANDIDATES, budget + 3, new_track_ids=[7, 3])
    assert more.chosen_ids == (1, 2, 4, 3, 7)[:budget + 3]
    assert more.reason == ("new-track,max-mi-wait" if budget + 3 > 3 else "max-mi-wait")


def test_new_tracks_alone_are_observed_and_min_mi_leaves_budget_to_them():
    wait = make_policy("mmia-wait")
    assert wait.select({}, 1, new_track_ids=[5, 2]).chosen_ids == (2,)
    low = wait.select(CANDIDATES, 2, min_mi=0.2, new_track_ids=[9])
    assert low.chosen_ids == (1, 9) and low.skipped_ids == (2, 4)


def test_bad_arguments_are_refused_as_for_every_policy():
    with pytest.raises(AttentionError, match="both a candidate"):
        make_policy("mmia-wait").select(CANDIDATES, 1, new_track_ids=[1])
