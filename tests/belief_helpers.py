"""The small grammars, observations and brute-force MI shared by the ActivityBelief tests."""

from __future__ import annotations

import numpy as np
from scipy.special import logsumexp

from stare.belief import ActivityBelief, entropy_bits
from stare.grammar.model import Grammar, Rule

ALPHABET = ("a", "b", "c")


def grammar(name: str, *lines: str) -> Grammar:
    """Rules from lines like ``"S -> A b 0.5"`` (probability last)."""
    rules = []
    for text in lines:
        lhs, rhs = text.split("->")
        *syms, prob = rhs.split()
        rules.append(Rule(lhs.strip(), tuple(syms), float(prob)))
    return Grammar(name, tuple(rules))


# Three small consistent grammars with different structure and different end
# probabilities, so posteriors, predictions and endings all disagree.
G_AB = grammar("ab", "S -> A B 0.7", "S -> A 0.3",
               "A -> A A 0.3", "A -> a 0.6", "A -> SKIP 0.1",
               "B -> B B 0.4", "B -> b 0.5", "B -> c 0.1")
G_BA = grammar("ba", "S -> B A 0.6", "S -> B 0.4",
               "A -> A A 0.3", "A -> a 0.6", "A -> SKIP 0.1",
               "B -> B B 0.4", "B -> b 0.5", "B -> SKIP 0.1")
G_C = grammar("cyc", "S -> X S 0.5", "S -> X 0.5",
              "X -> a b 0.4", "X -> c 0.4", "X -> SKIP 0.2")
GRAMMARS = (G_AB, G_BA, G_C)

OBS = [
    [0.9, 0.2, 0.1],
    [0.7, 0.3, 0.2],
    None,
    [0.2, 0.8, 0.3],
    [0.1, 0.9, 0.4],
    None,
    [0.5, 0.5, 0.5],
    [0.3, 0.1, 0.9],
]

CONFUSION = np.array([
    [0.7, 0.2, 0.1],
    [0.2, 0.6, 0.3],
    [0.1, 0.2, 0.6],
])  # C[r, q] = P(report r | true q); columns sum to 1


def _posterior(log_prior, logl):
    finite = np.isfinite(logl)
    if not finite.any():
        return np.exp(log_prior)
    w = np.where(finite, log_prior + logl, -np.inf)
    return np.exp(w - logsumexp(w[finite]))


def brute_force(belief: ActivityBelief) -> dict:
    """E[H'], H(E | o, cont), MI and the report predictive by forking and stepping every parser.

    Uses only the parsers' prefix likelihoods: the report r is fed as the
    likelihood vector C[r, :] over true symbols; its probability given the
    string continues is P(r | o) = sum_E P(E | o) P_pre(o r | E) / P_pre(o | E),
    normalised over r (the sum over r is P(the string continues | o)).
    """
    log_prior = np.log(belief.prior)
    parsers = belief.parsers
    logl = np.array([p.prefix_log_likelihood for p in parsers])
    post = _posterior(log_prior, logl)
    possible = np.isfinite(logl)

    def stepped(lik):
        new = []
        for p, ok in zip(parsers, possible, strict=True):
            if not ok:
                new.append(-np.inf)
                continue
            f = p.fork()
            new.append(f.step(lik))
        return np.array(new)

    # H(E | o, cont): the belief after a missing observation.
    h_cont = entropy_bits(_posterior(log_prior, stepped(None)))
    weights, entropies = [], []
    for r in range(len(belief.alphabet)):
        new = stepped(belief.confusion[r, :])
        with np.errstate(invalid="ignore"):
            ratio = np.where(possible, np.exp(new - np.where(possible, logl, 0.0)), 0.0)
        weights.append(float((post * ratio).sum()))
        entropies.append(entropy_bits(_posterior(log_prior, new)))
    weights = np.array(weights)
    total = weights.sum()
    expected = float(weights @ entropies / total)
    return {"h_cont": h_cont, "expected": expected, "mi": h_cont - expected,
            "predictive": weights / total, "p_continue": total}
