"""Activity beliefs of one tracked person: which grammar explains what they do.

One `ActivityBelief` runs an incremental Earley parser per activity grammar
(thesis chapter 6: each activity value E_l of the variable **E** is one
grammar) over the person's stream of soft detector outputs, and after every
step computes in closed form everything the attention controller needs.

Notation: o = the observations so far (the thesis' õ_t), E ranges over the
grammars, q over the true next terminal, r over what the detector will
report for it, ``cont`` is the event "the person's string does not end here,
so there is a next symbol to observe".

Posterior (thesis eq. 6.1)
    P(E | o) ∝ P(E) P_pre(o | E), where P_pre is the parser's prefix
    likelihood. It is computed from log prefix likelihoods with a
    log-sum-exp, so arbitrarily long streams neither overflow nor underflow.
    A grammar whose prefix is impossible (log-likelihood -inf) gets posterior
    0; if every grammar is impossible the posterior falls back to the prior
    and ``BeliefState.all_impossible`` is set.

Prediction (thesis eq. 6.6)
    The parser's prediction step gives, per grammar, the probability ``next(q)``
    that the next terminal is q and ``end`` that the string ends here; they
    sum to 1. Given that the string continues,
    P(q | o, E, cont) = next(q) / (1 - end). With a detector confusion matrix
    C[r, q] = P(report r | true q), P(r | o, E, cont) = Σ_q C[r, q] P(q | o, E, cont).

Mutual information (thesis eqs. 6.2 and 6.3)
    A next observation exists only if the string continues, and continuing is
    itself evidence about E: a grammar that is about to end is less likely to
    produce another symbol. So the hypothetical next report is modelled
    jointly with E given ``cont``::

        P(E, r | o, cont) ∝ P(E | o) (1 - end_E) P(r | o, E, cont)
                         = P(E | o) Σ_q C[r, q] next_E(q)

    Its marginals are P(E | o, cont) ∝ P(E | o)(1 - end_E) and the report
    predictive P(r | o, cont) (``next_symbol``), and its conditional
    P(E | o, r, cont) is exactly the posterior the parsers give after being
    stepped with the report's likelihood vector C[r, :] over true symbols
    (tests/test_belief.py checks this by forking the parsers). Then

        E[H'] = Σ_r P(r | o, cont) H(E | o, r, cont)               (eq. 6.3)
        MI    = H(E | o, cont) - E[H']                              (eq. 6.2)

    Phase information
        ``phase_information_bits`` = I(Q; r | o, cont): what the next report tells
        about the person's true next symbol, i.e. where they are in their activity
        (H(r) - sum_q P(q) H(C[:, q]); H(Q) with an identity detector). MMIA's score
        ignores it, but knowing the phase makes later looks count (an option of
        `stare.attention.policies.MmiaPolicy`).

    This is a true mutual information, so 0 <= MI <= H(E | o, cont), and
    H(E | o, cont) (``continuing_entropy_bits``) is exactly the entropy the
    belief has after a missing observation (an all-ones step: the parser
    then multiplies each prefix likelihood by 1 - end_E). That makes the
    MMIA reduction of eq. 6.11 exact for this parser: attending person k
    instead of j changes the expected total entropy by MI_j - MI_k, because an
    unattended person receives a missing observation. It differs from
    ``entropy_bits`` = H(E | o) only when the grammars' end probabilities
    differ; when all grammars must end now, nothing can be observed: MI = 0,
    E[H'] = H(E | o) and the predictive is all zeros. A grammar with
    1 - end = 0 (it can only end now) has weight 0 in the joint, i.e. it is
    excluded from the mixture predictive.

Observation model
    The MI above is exact for a belief that is stepped with C[r, :] after report r.
    ``observation="report"`` does exactly that with every detector output (its top
    score is the report), so what MMIA expects of a look is what the look then does.
    ``"soft"`` (the thesis) steps the parsers with the detector's scores as given,
    which are usually far less sharp than the detector's measured confusion (the
    simulated detector's 0.85 against 0.15 is a ratio of 5.7; its reports are right
    80 % of the time against 3.3 % for each wrong symbol, a ratio of 24), so the
    looks then teach less than the MI promised.

Entropies are in bits, log-likelihoods are natural logs.
"""

from __future__ import annotations

# The record and the belief live in sibling modules; this module stays the entry point.
from stare.belief.activity import CONFUSION_TOLERANCE as CONFUSION_TOLERANCE
from stare.belief.activity import OBSERVATION_MODELS, ActivityBelief, BeliefError
from stare.belief.activity import PRIOR_TOLERANCE as PRIOR_TOLERANCE
from stare.belief.state import BeliefState, entropy_bits

__all__ = ["OBSERVATION_MODELS", "ActivityBelief", "BeliefError", "BeliefState", "entropy_bits"]
