"""The checks of an `ActivityBelief`'s priors and detector confusion matrix, and the error
every bad setting of a belief raises."""

from __future__ import annotations

import math

import numpy as np

PRIOR_TOLERANCE = 1e-6
CONFUSION_TOLERANCE = 1e-6


class BeliefError(ValueError):
    """Bad configuration of an `ActivityBelief` (grammar names, priors, confusion, beam)."""


def check_priors(priors, names):
    """``(log prior, prior)`` in grammar order from ``priors`` by name (uniform for None);
    `BeliefError` naming the grammar whose prior is missing, unknown or not a probability."""
    if priors is None:
        prior = np.full(len(names), 1.0 / len(names))
        return np.log(prior), prior
    for name in priors:
        if name not in names:
            raise BeliefError(
                f"prior given for unknown grammar {name!r}; the grammars are "
                f"{', '.join(names)}")
    missing = [n for n in names if n not in priors]
    if missing:
        raise BeliefError(
            f"no prior for grammar {missing[0]!r}: give a prior for every grammar "
            f"({', '.join(names)}) or none for a uniform prior")
    values = []
    for name in names:
        p = priors[name]
        try:
            p = float(p)
        except (TypeError, ValueError):
            raise BeliefError(f"prior of {name!r} is not a number: {p!r}") from None
        if not (math.isfinite(p) and p > 0.0):
            raise BeliefError(
                f"prior of {name!r} must be a positive probability, got {p!r} (a grammar "
                "with prior 0 can never win: leave it out instead)")
        values.append(p)
    prior = np.array(values)
    total = float(prior.sum())
    if abs(total - 1.0) > PRIOR_TOLERANCE:
        raise BeliefError(
            f"the priors sum to {total:.9g}, not 1: "
            + ", ".join(f"{n}={p:g}" for n, p in zip(names, values, strict=True)))
    prior = prior / total
    return np.log(prior), prior


def check_confusion(confusion, alphabet):
    """The confusion matrix, read-only (the identity for None); `BeliefError` for a wrong
    shape, a negative or non-finite entry, or a column not summing to 1."""
    n = len(alphabet)
    if confusion is None:
        return np.eye(n)
    c = np.array(confusion, dtype=float)
    if c.shape != (n, n):
        raise BeliefError(
            f"the confusion matrix must be {n}x{n} (reported x true symbol over "
            f"{', '.join(alphabet)}), got shape {c.shape}")
    if not np.all(np.isfinite(c)) or (c < 0).any():
        raise BeliefError("the confusion matrix must hold finite non-negative probabilities")
    sums = c.sum(axis=0)
    for q, s in enumerate(sums):
        if abs(s - 1.0) > CONFUSION_TOLERANCE:
            raise BeliefError(
                f"column {alphabet[q]!r} of the confusion matrix sums to {s:.9g}, not 1: "
                f"C[r, q] = P(report r | true {alphabet[q]}) must sum to 1 over r")
    c.setflags(write=False)
    return c
