"""The thesis's own estimate of the information a look brings (section 6.2), beside the
exact one of `stare.belief.activity`.

The thesis computes the expected entropy after the next observation (eq. 6.3) by
*simulating* the parsers: the expected observation's distribution is the parsers'
prediction (eq. 6.6, the forward probabilities of the predicted states, normalised over
all grammars' hypotheses), and for each symbol q it may take, every grammar's parser is
stepped with q and the activity distribution after that step is read off the maximum
forward probability over the hypotheses at the prediction step::

    P(q | o)            = sum_E P(E | o) next_E(q) / (1 - sum_E P(E | o) end_E)
    P_thesis(E | q, o)  ∝ P(E) max_states alpha_E(state after stepping with q)
    H'_thesis           = sum_q P(q | o) H(P_thesis(E | q, o))
    MI_thesis           = H(E | o) - H'_thesis

It differs from the exact MI of `stare.belief.activity` in three ways: the best
hypothesis stands for the sum over them, the simulated input is the symbol itself (no
detector model: a look is assumed to show the true symbol), and the entropy it is
compared with is H(E | o), not the entropy after a missing observation. So MI_thesis may
come out negative (the policy ranks by it all the same, see `stare.attention.thesis`),
and the reduction of eq. 6.11 is not exact for it. It costs one parser step per grammar
and terminal that may come next.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from stare.belief.activity import ActivityBelief
from stare.belief.state import BeliefState, _normalise_log, entropy_bits

__all__ = ["INFORMATION_MODELS", "thesis_expected_entropy", "with_information"]

#: How a belief's expected entropy and MI are computed: ``exact`` (`stare.belief.activity`)
#: or ``thesis`` (this module).
INFORMATION_MODELS = ("exact", "thesis")


def thesis_expected_entropy(belief: ActivityBelief, state: BeliefState | None = None) -> float:
    """H'_thesis in bits (module docstring) for ``belief`` in ``state`` (default: its
    current state). When nothing can follow it is the current entropy: a look can teach
    nothing."""
    state = belief.state() if state is None else state
    post = np.asarray(state.posterior, dtype=float)
    nxt = np.zeros(len(belief.alphabet))
    for weight, parser in zip(post, belief.parsers, strict=True):
        if weight > 0.0:
            nxt += weight * parser.next_symbol_distribution()[0]
    total = float(nxt.sum())
    if not total > 0.0:
        return state.entropy_bits
    log_prior = np.log(belief.prior)
    expected = 0.0
    for q in np.flatnonzero(nxt > 0.0):
        symbol = np.zeros(len(belief.alphabet))
        symbol[q] = 1.0
        log_best = np.empty(len(log_prior))
        for e, parser in enumerate(belief.parsers):
            simulated = parser.fork()
            simulated.step(symbol)
            log_best[e] = simulated.max_forward_log_probability
        weights = log_prior + log_best
        h = entropy_bits(_normalise_log(weights)) if np.isfinite(weights).any() else 0.0
        expected += nxt[q] / total * h
    return expected


def with_information(belief: ActivityBelief, state: BeliefState, information: str) -> BeliefState:
    """``state`` with its expected entropy and MI computed as ``information`` says
    (`INFORMATION_MODELS`; ``exact`` returns it unchanged). The thesis's MI is stored
    clipped at 0 (a state's MI is a number of bits); its sign is in entropy minus
    expected entropy."""
    if information == "exact":
        return state
    if information != "thesis":
        raise ValueError(f"information must be one of {', '.join(INFORMATION_MODELS)}, got "
                         f"{information!r}")
    expected = thesis_expected_entropy(belief, state)
    return dataclasses.replace(state, expected_entropy_bits=expected,
                               mutual_information_bits=max(0.0, state.entropy_bits - expected))
