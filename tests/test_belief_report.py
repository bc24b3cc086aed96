"""ActivityBelief: the phase information against forking, and the ``report`` observation
model (the top score's confusion row)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from belief_helpers import (
    ALPHABET,
    CONFUSION,
    GRAMMARS,
    OBS,
    _posterior,
)

from stare.belief import ActivityBelief, BeliefError, entropy_bits


def _phase_by_forking(belief: ActivityBelief) -> float:
    """I(Q; r | o, cont) from the true next symbol's distribution found by stepping every
    parser with one-hot likelihoods (P(q | o) ∝ sum_E P(E | o) P_pre(o q | E) / P_pre(o | E))."""
    parsers = belief.parsers
    logl = np.array([p.prefix_log_likelihood for p in parsers])
    post = _posterior(np.log(belief.prior), logl)
    n = len(belief.alphabet)
    p_q = np.zeros(n)
    for q in range(n):
        one_hot = np.eye(n)[q]
        for p, w, before in zip(parsers, post, logl, strict=True):
            if w > 0 and np.isfinite(before):
                p_q[q] += w * math.exp(p.fork().step(one_hot) - before)
    p_q /= p_q.sum()
    c = belief.confusion
    p_r = c @ p_q
    info = 0.0
    for q in range(n):
        for r in range(n):
            if p_q[q] > 0 and c[r, q] > 0:
                info += p_q[q] * c[r, q] * math.log2(c[r, q] / p_r[r])
    return info


@pytest.mark.parametrize("confusion", [None, CONFUSION], ids=["identity", "confusion"])
def test_phase_information_is_the_mutual_information_of_symbol_and_report(confusion):
    belief = ActivityBelief(GRAMMARS, ALPHABET, confusion=confusion, prune=0.0,
                            priors={"ab": 0.5, "ba": 0.3, "cyc": 0.2})
    for obs in OBS:
        s = belief.state()
        if s.next_symbol.sum() > 0:
            assert s.phase_information_bits == pytest.approx(_phase_by_forking(belief),
                                                             abs=1e-9)
            assert 0.0 <= s.phase_information_bits <= entropy_bits(s.next_symbol) + 1e-12
        belief.step(obs)


# --------------------------------------------------------------- observation="report"


def test_report_steps_with_the_confusion_row_of_the_top_score():
    soft = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION)
    report = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report")
    assert report.observation == "report" and soft.observation == "soft"
    for obs in OBS:
        row = None if obs is None else CONFUSION[int(np.argmax(obs)), :]
        a, b = soft.step(row), report.step(obs)
        np.testing.assert_allclose(b.posterior, a.posterior, rtol=0, atol=0)
        assert b.mutual_information_bits == a.mutual_information_bits
    # Ties go to the first top score, whatever the scale of the scores.
    tied = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report")
    ref = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION)
    np.testing.assert_array_equal(tied.step([3.0, 3.0, 1.0]).posterior,
                                  ref.step(CONFUSION[0, :]).posterior)


def test_report_mi_is_the_expected_entropy_drop_of_the_next_report():
    # With reports, the MI is what the next look really gives on average: the
    # entropy after a missing step minus the mean entropy over the reports drawn
    # from the belief's own predictive.
    belief = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report",
                            priors={"ab": 0.5, "ba": 0.3, "cyc": 0.2})
    checked = 0
    for obs in OBS:
        s = belief.state()
        if s.mutual_information_bits > 1e-3:
            after_missing = belief.fork().step(None).entropy_bits
            mean_after = sum(
                p * belief.fork().step(np.eye(len(ALPHABET))[r]).entropy_bits
                for r, p in enumerate(s.next_symbol) if p > 0)
            mean_after /= sum(s.next_symbol)
            assert s.mutual_information_bits == pytest.approx(after_missing - mean_after,
                                                              abs=1e-9)
            checked += 1
        belief.step(obs)
    assert checked >= 3


@pytest.mark.parametrize("bad", [[0.1, 0.2], [0.1, float("nan"), 0.3]])
def test_report_rejects_bad_score_vectors(bad):
    belief = ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="report")
    with pytest.raises(BeliefError, match="a report needs 3 finite scores"):
        belief.step(bad)


def test_report_needs_a_confusion_and_a_known_model():
    with pytest.raises(BeliefError, match="needs the detector's confusion matrix"):
        ActivityBelief(GRAMMARS, ALPHABET, observation="report")
    with pytest.raises(BeliefError, match="observation must be one of soft, report"):
        ActivityBelief(GRAMMARS, ALPHABET, confusion=CONFUSION, observation="hard")
