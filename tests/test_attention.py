"""Attention policies: what each chooses, new tracks first, min_mi, determinism, errors."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stare.attention.policies import (
    POLICIES,
    AttentionError,
    Candidate,
    RandomPolicy,
    RoundRobinPolicy,
    choose,
    make_policy,
)

# track id -> (entropy, expected entropy, MI)
CANDS = {
    4: (1.0, 0.9, 0.05),
    2: (1.2, 0.3, 0.60),
    7: (0.8, 0.2, 0.40),
    3: (1.5, 1.0, 0.40),
}


def test_mmia_takes_the_largest_mi_ties_by_track_id():
    c = choose("mmia", CANDS, 2)
    assert c.chosen_ids == (2, 3)  # MI 0.6, then 0.4 for tracks 3 and 7: 3 wins the tie
    assert c.reason == "max-mi"
    assert [s.track_id for s in c.scores] == [2, 3, 4, 7]
    assert {s.track_id: s.score for s in c.scores}[7] == 0.40
    assert choose("mmia", CANDS, 1).chosen_ids == (2,)


def test_mea_takes_the_smallest_expected_entropy():
    c = choose("mea", CANDS, 2)
    assert c.chosen_ids == (7, 2)
    assert {s.track_id: s.score for s in c.scores}[7] == -0.2  # higher is preferred
    assert c.reason == "min-expected-entropy"


def test_all_ignores_the_budget_and_includes_new_tracks():
    c = choose("all", CANDS, 1, new_track_ids=[9])
    assert c.chosen_ids == (9, 2, 3, 4, 7)
    assert c.budget == 5
    assert c.reason == "new-track,all"


def test_new_tracks_first_in_id_order_within_budget():
    c = choose("mmia", CANDS, 3, new_track_ids=[11, 10])
    assert c.chosen_ids == (10, 11, 2)
    assert c.reason == "new-track,max-mi"
    assert all(s.track_id not in (10, 11) for s in c.scores)  # new tracks are not scored
    c = choose("mmia", CANDS, 1, new_track_ids=[11, 10])
    assert c.chosen_ids == (10,) and c.reason == "new-track"


def test_min_mi_decides_when_to_look():
    c = choose("mmia", CANDS, 3, min_mi=0.45)
    assert c.chosen_ids == (2,)
    assert c.skipped_ids == (3, 4, 7)
    assert c.reason == "max-mi,below-min-mi"
    assert len(c.scores) == 4  # skipped tracks are still rated
    none = choose("mmia", CANDS, 2, min_mi=1.0)
    assert none.chosen_ids == () and none.reason == "below-min-mi"
    # New tracks are looked at whatever min_mi says.
    assert choose("mmia", CANDS, 2, min_mi=1.0, new_track_ids=[8]).chosen_ids == (8,)
    # min_mi is only for the information-driven policies.
    assert len(choose("random", CANDS, 2, min_mi=1.0, rng=0).chosen_ids) == 2
    # A budget that min_mi did not limit is not reported as below-min-mi.
    assert choose("mmia", CANDS, 1, min_mi=0.45).reason == "max-mi"


def test_no_candidates():
    c = choose("mmia", {}, 2)
    assert c.chosen_ids == () and c.reason == "no-candidates"
    assert choose("mmia", CANDS, 0).chosen_ids == ()


def test_candidate_order_does_not_matter():
    reordered = dict(reversed(list(CANDS.items())))
    for name in ("mmia", "mea", "all"):
        assert choose(name, CANDS, 2) == choose(name, reordered, 2)


def test_random_is_deterministic_for_seed_and_step_and_uniform():
    cands = {i: (1.0, 0.5, 0.5) for i in range(6)}
    a = [choose("random", cands, 2, rng=3, step=s).chosen_ids for s in range(50)]
    b = [RandomPolicy(3).select(cands, 2, step=s).chosen_ids for s in range(50)]
    assert a == b
    assert len(set(a)) > 5  # different steps draw differently
    assert choose("random", cands, 2, rng=4, step=0) != choose("random", cands, 2, rng=3, step=0)
    counts = np.zeros(6)
    for s in range(600):
        for i in choose("random", cands, 1, rng=1, step=s).chosen_ids:
            counts[i] += 1
    assert counts.min() > 60  # about 100 each


def test_round_robin_cycles_in_order_of_appearance():
    rr = make_policy("round-robin")
    cands = {5: (1, 1, 0.1), 3: (1, 1, 0.9)}
    picks = [rr.select(cands, 1, step=s).chosen_ids for s in range(4)]
    assert picks == [(3,), (5,), (3,), (5,)]  # first seen together: id order
    # A track appearing later joins the end of the cycle (right after 5, chosen last).
    cands[1] = (1, 1, 0.5)
    picks = [rr.select(cands, 1, step=s).chosen_ids for s in range(4, 10)]
    assert picks == [(1,), (3,), (5,), (1,), (3,), (5,)]
    # A departed track is skipped; the cursor continues after it.
    del cands[5]
    assert [rr.select(cands, 2, step=s).chosen_ids for s in range(2)] == [(1, 3), (1, 3)]
    assert rr.order == [3, 5, 1]


def test_round_robin_spends_budget_after_new_tracks():
    rr = RoundRobinPolicy()
    c = rr.select({1: (1, 1, 1), 2: (1, 1, 1)}, 2, new_track_ids=[9])
    assert c.chosen_ids == (9, 1)
    assert rr.select({1: (1, 1, 1), 2: (1, 1, 1), 9: (1, 1, 1)}, 1).chosen_ids == (2,)


@given(
    st.lists(st.tuples(st.floats(0, 2), st.floats(0, 1)), min_size=1, max_size=7),
    st.integers(0, 7),
)
def test_mmia_minimises_the_expected_total_entropy(rows, budget):
    """Observing set A leaves sum_k Hc_k - sum_{k in A} MI_k bits expected (eq. 6.11):
    the top-B by MI is the best set of size min(B, n)."""
    cands = {i: Candidate(i, hc, hc * f, hc - hc * f) for i, (hc, f) in enumerate(rows)}
    total = sum(c.entropy_bits for c in cands.values())

    def expected(ids):
        return total - sum(cands[i].mutual_information_bits for i in ids)

    chosen = choose("mmia", cands, budget).chosen_ids
    size = min(budget, len(cands))
    assert len(chosen) == size
    best = min(expected(s) for s in itertools.combinations(cands, size))
    assert expected(chosen) == pytest.approx(best, abs=1e-12)


def test_candidates_from_belief_like_objects():
    class Like:
        entropy_bits, expected_entropy_bits, mutual_information_bits = 1.0, 0.25, 0.5

    c = Candidate.of(3, Like())
    assert (c.track_id, c.mutual_information_bits) == (3, 0.5)
    assert choose("mmia", [Candidate(1, 1, 1, 0.2), c], 1).chosen_ids == (3,)


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: choose("best", CANDS, 1), "unknown policy 'best'"),
        (lambda: choose("mmia", CANDS, -1), "budget must be a non-negative integer"),
        (lambda: choose("mmia", CANDS, True), "budget must be a non-negative integer"),
        (lambda: choose("mmia", CANDS, 1.5), "budget must be a non-negative integer"),
        (lambda: choose("mmia", {1: (1, 1, float("nan"))}, 1), "mutual_information_bits"),
        (lambda: choose("mmia", {1: (1, 1)}, 1), r"\(entropy, expected entropy, MI\)"),
        (lambda: choose("mmia", {-1: (1, 1, 1)}, 1), "track id must be a non-negative"),
        (lambda: choose("mmia", CANDS, 1, new_track_ids=[2]), "both a candidate"),
        (lambda: choose("mmia", CANDS, 1, new_track_ids=[8, 8]), "listed twice"),
        (lambda: choose("mmia", CANDS, 1, min_mi=-0.1), "min_mi must be a finite"),
        (lambda: choose("round-robin", CANDS, 1), "keeps a cursor"),
        (lambda: choose("mmia", CANDS, 1, rng=3), "rng is only used by the random"),
        (lambda: choose("mmia", [Candidate(1, 1, 1, 1)] * 2, 1), "candidate twice"),
        (lambda: choose("mmia", CANDS, 1, step=-1), "step must be"),
    ],
)
def test_argument_errors(call, message):
    with pytest.raises(AttentionError, match=message):
        call()


def test_every_policy_by_name():
    assert POLICIES == ("mmia", "mea", "all", "random", "round-robin", "revisit")
    for name in POLICIES:
        policy = make_policy(name, seed=2)
        assert policy.name == name
        chosen = policy.select(CANDS, 2, step=1).chosen_ids
        assert len(chosen) == (4 if name == "all" else 2)


def test_mmia_phase_weight_adds_the_phase_information_of_uncertain_tracks():
    # Track 1 has the most MI; track 2 less MI but an uncertain activity and phase.
    cands = {1: Candidate(1, 0.2, 0.1, 0.30, phase_information_bits=0.1),
             2: Candidate(2, 1.5, 1.3, 0.20, phase_information_bits=1.0),
             3: Candidate(3, 0.0, 0.0, 0.00, phase_information_bits=2.0)}  # known activity
    assert make_policy("mmia").select(cands, 1).chosen_ids == (1,)
    weighted = make_policy("mmia", phase_weight=0.1)
    choice = weighted.select(cands, 1)
    assert choice.chosen_ids == (2,)
    scores = {s.track_id: s.score for s in choice.scores}
    assert scores[2] == pytest.approx(0.20 + 0.1 * 1.5 * 1.0)
    assert scores[3] == 0.0  # no uncertainty about the activity: the phase is worth nothing
    assert make_policy("mea", phase_weight=0.1).select(cands, 1).chosen_ids == (3,)
    with pytest.raises(AttentionError):
        make_policy("mmia", phase_weight=-1.0)


def test_candidates_read_the_phase_information_of_a_belief_message():
    from stare.schemas.messages import ActivityBelief

    msg = ActivityBelief(camera_id="c", step=0, track_id=4, t_ns=0, grammars=["g"],
                         posterior=[1.0], prefix_log_likelihood=[0.0], entropy_bits=0.0,
                         expected_entropy_bits=0.0, mutual_information_bits=0.0,
                         terminals=["a"], next_symbol=[1.0], observed=True,
                         phase_information_bits=0.5)
    assert Candidate.of(4, msg).phase_information_bits == 0.5
