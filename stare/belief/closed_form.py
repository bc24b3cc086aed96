"""The closed-form state of an `ActivityBelief`: posterior, report predictive, expected
entropy, mutual information and phase information from its parsers' prefix likelihoods
and next-symbol predictions. The derivation is the module docstring of
`stare.belief.activity`."""

from __future__ import annotations

import numpy as np

from stare.belief.state import BeliefState, _frozen, _normalise_log, entropy_bits

# MI is a difference of two entropies; rounding may make it slightly negative.
_NEGATIVE_MI_TOLERANCE = 1e-9


def closed_form_state(parsers, names, alphabet, log_prior, prior, confusion, identity, t,
                      observed) -> BeliefState:
    """The `BeliefState` of ``parsers`` (one per grammar of ``names``, after ``t`` steps, the
    last ``observed`` or not): posterior, prediction, expected entropy, MI and phase
    information in closed form (the module docstring of `stare.belief.activity`)."""
    n_e = len(names)
    logl = np.array([p.prefix_log_likelihood for p in parsers])
    nxt = np.zeros((n_e, len(alphabet)))
    end = np.zeros(n_e)
    for i, parser in enumerate(parsers):
        nxt[i], end[i] = parser.next_symbol_distribution()
    possible = np.isfinite(logl)
    all_impossible = not bool(possible.any())
    if all_impossible:
        post = prior.copy()
    else:
        post = _normalise_log(log_prior + logl)
    h = entropy_bits(post)

    # Joint of (E, report r) given that the string continues, unnormalised:
    # P(E | o) * sum_q C[r, q] next_E(q). Impossible grammars have post 0
    # and next 0; a grammar that must end now has next 0: both drop out.
    reports = nxt if identity else nxt @ confusion.T
    joint = post[:, None] * reports
    joint[~possible] = 0.0
    z = float(joint.sum())
    phase = 0.0
    if all_impossible or not z > 0.0:
        h_cont, expected, mi = h, h, 0.0
        predictive = np.zeros(len(alphabet))
    else:
        joint /= z
        predictive = joint.sum(axis=0)
        h_cont = entropy_bits(joint.sum(axis=1))
        # E[H'] = -sum_{E,r} P(E, r) log2 P(E | r), with P(E | r) = P(E, r) / P(r).
        rows, cols = np.nonzero(joint > 0.0)
        cell = joint[rows, cols]
        expected = max(0.0, float(-(cell * np.log2(cell / predictive[cols])).sum()))
        mi = h_cont - expected
        if mi < -_NEGATIVE_MI_TOLERANCE:
            raise AssertionError(
                f"mutual information came out negative ({mi!r} bits): this is a bug")
        mi = max(mi, 0.0)
        phase = phase_information(post, nxt, possible, predictive, confusion, identity)

    return BeliefState(
        t=t,
        observed=observed,
        grammars=names,
        alphabet=alphabet,
        prefix_log_likelihood=dict(zip(names, map(float, logl), strict=True)),
        posterior=_frozen(post),
        posterior_by_name=dict(zip(names, map(float, post), strict=True)),
        entropy_bits=h,
        continuing_entropy_bits=h_cont,
        expected_entropy_bits=expected,
        mutual_information_bits=mi,
        next_symbol=_frozen(predictive),
        end_probability=dict(zip(names, map(float, end), strict=True)),
        all_impossible=all_impossible,
        phase_information_bits=phase,
    )


def phase_information(post, nxt, possible, predictive, confusion, identity) -> float:
    """I(Q; r | o, cont) in bits (see the module docstring of `stare.belief.activity`), >= 0."""
    true_next = post[:, None] * nxt
    true_next[~possible] = 0.0
    true_next = true_next.sum(axis=0)
    true_next /= true_next.sum()
    if identity:
        return entropy_bits(true_next)
    noise = sum(float(pq) * entropy_bits(confusion[:, q])
                for q, pq in enumerate(true_next) if pq > 0.0)
    return max(0.0, entropy_bits(predictive) - noise)
