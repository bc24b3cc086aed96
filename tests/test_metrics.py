"""ROC AUC (Mann-Whitney with ties), ROC curves and their macro average."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stare.evaluation.metrics import (
    MetricsError,
    interpolate_tpr,
    macro_auc,
    macro_roc,
    one_vs_rest_auc,
    roc_auc,
    roc_curve,
)


@pytest.mark.parametrize(
    ("scores", "labels", "expected"),
    [
        ([0.1, 0.2, 0.8, 0.9], [0, 0, 1, 1], 1.0),  # perfect
        ([0.9, 0.8, 0.2, 0.1], [0, 0, 1, 1], 0.0),  # reversed
        ([0.5, 0.5, 0.5, 0.5], [0, 1, 0, 1], 0.5),  # all tied
        ([0.1, 0.4, 0.35, 0.8], [0, 0, 1, 1], 0.75),  # one swapped pair of four
        # positives {0.5, 0.9} vs negatives {0.5, 0.5}: two ties (1/2 each) and two wins
        ([0.5, 0.5, 0.5, 0.9], [0, 1, 0, 1], 0.75),
        # 1 positive above 2 of 3 negatives, tied with the third: (2 + 0.5) / 3
        ([0.3, 0.7, 0.7, 0.1], [0, 1, 0, 0], 2.5 / 3),
        ([0.2, 0.6], [True, False], 0.0),
    ],
)
def test_auc_hand_cases(scores, labels, expected):
    assert roc_auc(scores, labels) == pytest.approx(expected)


def test_auc_undefined_with_one_class():
    assert roc_auc([0.1, 0.2], [1, 1]) is None
    assert roc_auc([0.1, 0.2], [False, False]) is None
    assert roc_auc([], []) is None


@pytest.mark.parametrize(
    ("scores", "labels", "message"),
    [
        ([0.1, 0.2], [1], "2 scores but 1 labels"),
        ([0.1, float("nan")], [0, 1], "finite"),
        ([0.1, 0.2], [0, 2], "booleans or 0/1"),
        ([[0.1]], [[1]], "one-dimensional"),
    ],
)
def test_bad_input(scores, labels, message):
    with pytest.raises(MetricsError, match=message):
        roc_auc(scores, labels)


def _brute_force_auc(scores, labels):
    pos = [s for s, y in zip(scores, labels, strict=True) if y]
    neg = [s for s, y in zip(scores, labels, strict=True) if not y]
    wins = sum((p > n) + 0.5 * (p == n) for p in pos for n in neg)
    return wins / (len(pos) * len(neg))


@given(st.lists(st.tuples(st.integers(0, 5), st.booleans()), min_size=2, max_size=30))
def test_auc_matches_pair_counting_and_curve_area(pairs):
    scores = [s / 5 for s, _ in pairs]  # few distinct values: many ties
    labels = [y for _, y in pairs]
    auc = roc_auc(scores, labels)
    if all(labels) or not any(labels):
        assert auc is None
        return
    assert auc == pytest.approx(_brute_force_auc(scores, labels))
    fpr, tpr, thresholds = roc_curve(scores, labels)
    assert np.trapezoid(tpr, fpr) == pytest.approx(auc)
    assert (fpr[0], tpr[0], fpr[-1], tpr[-1]) == (0.0, 0.0, 1.0, 1.0)
    assert np.all(np.diff(fpr) >= 0) and np.all(np.diff(tpr) >= 0)
    assert thresholds[0] == np.inf and np.all(np.diff(thresholds) < 0)


def test_roc_curve_points_and_ties():
    fpr, tpr, thr = roc_curve([0.9, 0.5, 0.5, 0.1], [1, 1, 0, 0])
    # One point per distinct score: the tie at 0.5 moves both rates at once (a diagonal).
    assert fpr.tolist() == [0.0, 0.0, 0.5, 1.0]
    assert tpr.tolist() == [0.0, 0.5, 1.0, 1.0]
    assert thr.tolist() == [np.inf, 0.9, 0.5, 0.1]
    with pytest.raises(MetricsError, match="both positives and negatives"):
        roc_curve([0.1, 0.2], [1, 1])


def test_interpolate_tpr_linear_and_top_of_jumps():
    fpr = np.array([0.0, 0.0, 0.5, 0.5, 1.0])
    tpr = np.array([0.0, 0.4, 0.6, 0.9, 1.0])
    got = interpolate_tpr(fpr, tpr, np.array([0.0, 0.25, 0.5, 0.75, 1.0]))
    assert got.tolist() == pytest.approx([0.4, 0.5, 0.9, 0.95, 1.0])


def test_one_vs_rest_and_macro():
    truth = ["a", "a", "b", "c"]
    probs = {"a": [0.9, 0.8, 0.1, 0.2], "b": [0.05, 0.1, 0.7, 0.1], "d": [0.1, 0.1, 0.1, 0.1]}
    aucs = one_vs_rest_auc(probs, truth)
    assert aucs == {"a": 1.0, "b": 1.0, "d": None}  # nobody is d: undefined
    assert macro_auc(aucs) == 1.0
    assert macro_auc({"x": None}) is None
    assert macro_auc({"x": 0.5, "y": 1.0, "z": None}) == 0.75
    with pytest.raises(MetricsError, match="3 scores for 'a' but 4 labels"):
        one_vs_rest_auc({"a": [0.1, 0.2, 0.3]}, truth)


def test_macro_roc_averages_curves_and_skips_one_class_grammars():
    truth = ["a", "a", "b", "b"]
    probs = {"a": [0.9, 0.8, 0.1, 0.2], "b": [0.9, 0.1, 0.8, 0.2], "c": [0.3, 0.3, 0.3, 0.3]}
    grid, tpr = macro_roc(probs, truth)
    assert grid[0] == 0.0 and grid[-1] == 1.0
    area = np.trapezoid(tpr, grid)
    mean_auc = macro_auc(one_vs_rest_auc(probs, truth))
    assert area == pytest.approx(mean_auc, abs=0.01)
    assert macro_roc({"c": [0.1, 0.2]}, ["c", "c"]) is None
