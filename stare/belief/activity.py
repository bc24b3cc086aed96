"""`ActivityBelief`: one tracked person's parsers, its argument checks and the closed-form
state: which grammar explains what they do.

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

Entropies are in bits, log-likelihoods are natural logs. The computation is
`stare.belief.closed_form`, the checks of the settings `stare.belief.checks`.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence

import numpy as np

from stare.belief.checks import (
    CONFUSION_TOLERANCE,
    PRIOR_TOLERANCE,
    BeliefError,
    check_confusion,
    check_priors,
)
from stare.belief.closed_form import closed_form_state
from stare.belief.state import BeliefState, _normalise_log
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.model import Grammar
from stare.parsing.earley import EarleyParser

__all__ = [
    "CONFUSION_TOLERANCE",
    "OBSERVATION_MODELS",
    "PRIOR_TOLERANCE",
    "ActivityBelief",
    "BeliefError",
]

#: How `ActivityBelief.step` reads a likelihood vector (see `ActivityBelief`).
OBSERVATION_MODELS = ("soft", "report")


class ActivityBelief:
    """Posterior over activity grammars for one person, updated step by step.

    Parameters
    ----------
    grammars:
        One grammar per activity, as `Grammar` or `CompiledGrammar` (pass
        compiled grammars to share the compilation between many tracks).
        Names must be unique.
    alphabet:
        The detector's terminal names, in the order of the likelihood vectors.
    priors:
        P(E) by grammar name; positive, summing to 1 (within 1e-6). Uniform by default.
    confusion:
        C[r, q] = P(detector reports r | true symbol q), shape
        (|alphabet|, |alphabet|), every column summing to 1 (within 1e-6).
        Identity by default. It only shapes the prediction of the next report
        (``next_symbol``, expected entropy, MI): `step` takes likelihoods over
        the *true* terminals as they are. A detector that reports a hard
        symbol r should be fed the likelihood vector ``confusion[r, :]``.
    observation:
        How `step` reads a likelihood vector. ``"soft"`` (default, the thesis):
        as likelihoods over the true terminals, as given. ``"report"``: as a
        detector report, whose top entry r (the first on ties) is the reported
        symbol; the parsers are stepped with ``confusion[r, :]``, the calibrated
        likelihood of that report. Then the updates are exactly the ones the
        MI assumes (above), whatever scale the detector's scores have. Needs a
        confusion matrix (with the identity every report would be certain).
    prune, max_states, group_prune, merge_origins:
        Beam of every parser (see `EarleyParser`; ``group_prune`` is off, 0, by
        default; ``merge_origins`` is off, False, by default: it pays on long inputs
        only, docs/parser.md).
    """

    def __init__(
        self,
        grammars: Sequence[Grammar | CompiledGrammar],
        alphabet: Sequence[str],
        *,
        priors: Mapping[str, float] | None = None,
        confusion: np.ndarray | None = None,
        observation: str = "soft",
        prune: float = 1e-12,
        max_states: int | None = None,
        group_prune: float = 0.0,
        merge_origins: bool = False,
    ):
        alphabet = tuple(alphabet)
        if observation not in OBSERVATION_MODELS:
            raise BeliefError(f"observation must be one of {', '.join(OBSERVATION_MODELS)}, "
                              f"got {observation!r}")
        if observation == "report" and confusion is None:
            raise BeliefError(
                "observation 'report' needs the detector's confusion matrix (give confusion=, "
                "or use observation 'soft')")
        if not grammars:
            raise BeliefError("no grammars: give at least one activity grammar")
        prune = _fraction("prune", prune)
        group_prune = _fraction("group_prune", group_prune)
        if not isinstance(merge_origins, (bool, np.bool_)):
            raise BeliefError(f"merge_origins must be True or False, got {merge_origins!r}")
        given_max = max_states
        if max_states is not None:
            try:
                max_states = operator.index(max_states)
            except TypeError:
                max_states = 0
            if max_states < 1:
                raise BeliefError(f"max_states must be a positive integer, got {given_max!r}")
        compiled = []
        for g in grammars:
            if isinstance(g, CompiledGrammar):
                if g.alphabet != alphabet:
                    raise BeliefError(
                        f"grammar {g.grammar.name!r} was compiled for the alphabet "
                        f"({', '.join(g.alphabet)}), not ({', '.join(alphabet)}); compile it "
                        "for this alphabet")
                compiled.append(g)
            else:
                compiled.append(CompiledGrammar(g, alphabet))
        names = tuple(c.grammar.name for c in compiled)
        seen: set[str] = set()
        for name in names:
            if name in seen:
                raise BeliefError(
                    f"two grammars are named {name!r}: grammar names must be unique (rename "
                    "one of the grammar files)")
            seen.add(name)
        self._names = names
        self._alphabet = alphabet
        self._log_prior, self._prior = check_priors(priors, names)
        self._confusion = check_confusion(confusion, alphabet)
        self._identity = confusion is None
        self._observation = observation
        self._prune = prune
        self._max_states = max_states
        self._group_prune = group_prune
        self._merge_origins = bool(merge_origins)
        self._parsers = [EarleyParser(c, prune=prune, max_states=max_states,
                                      group_prune=group_prune,
                                      merge_origins=self._merge_origins) for c in compiled]
        self._t = 0
        self._observed = False
        self._state: BeliefState | None = None

    # ----------------------------------------------------------------- API
    @property
    def grammar_names(self) -> tuple[str, ...]:
        return self._names

    @property
    def alphabet(self) -> tuple[str, ...]:
        return self._alphabet

    @property
    def prior(self) -> np.ndarray:
        p = self._prior.copy()
        p.setflags(write=False)
        return p

    @property
    def confusion(self) -> np.ndarray:
        return self._confusion

    @property
    def observation(self) -> str:
        """``"soft"`` or ``"report"`` (see the class docstring)."""
        return self._observation

    @property
    def parsers(self) -> tuple[EarleyParser, ...]:
        """The parsers, in grammar order (read them; stepping them directly breaks the belief)."""
        return tuple(self._parsers)

    @property
    def compiled(self) -> tuple[CompiledGrammar, ...]:
        """The compiled grammars, to share with other beliefs over the same alphabet."""
        return tuple(p.compiled for p in self._parsers)

    @property
    def t(self) -> int:
        return self._t

    def step(self, likelihoods: Sequence[float] | np.ndarray | None) -> BeliefState:
        """Step every parser with one observation (None = missing) and return the new state.

        ``likelihoods[a]`` is the likelihood of true terminal ``alphabet[a]``, or with
        ``observation="report"`` the detector's score of ``alphabet[a]`` (only the top one
        counts).
        """
        if likelihoods is not None:
            likelihoods = np.asarray(likelihoods, dtype=float)
            if self._observation == "report":
                if likelihoods.shape != (len(self._alphabet),) or not np.isfinite(
                        likelihoods).all():
                    raise BeliefError(
                        f"a report needs {len(self._alphabet)} finite scores (one per terminal "
                        f"of {', '.join(self._alphabet)}), got {likelihoods.tolist()!r}")
                likelihoods = self._confusion[int(np.argmax(likelihoods)), :]
        for parser in self._parsers:
            parser.step(likelihoods)
        self._t += 1
        self._observed = likelihoods is not None
        self._state = None
        return self.state()

    def state(self) -> BeliefState:
        """The current state without stepping (at t = 0: the prior and first-symbol predictions)."""
        if self._state is None:
            self._state = closed_form_state(
                self._parsers, self._names, self._alphabet, self._log_prior, self._prior,
                self._confusion, self._identity, self._t, self._observed)
        return self._state

    def fork(self) -> ActivityBelief:
        """An independent copy (parsers are forked in O(1)) for what-if stepping."""
        other = object.__new__(ActivityBelief)
        other.__dict__.update(self.__dict__)
        other._parsers = [p.fork() for p in self._parsers]
        return other

    def step_key(self, likelihoods: np.ndarray | None) -> tuple:
        """Equal for beliefs whose next ``step(likelihoods)`` gives the same result: the
        options, the step count and every parser's state (`stare.belief.shared`)."""
        obs = None if likelihoods is None else np.asarray(likelihoods, dtype=float).tobytes()
        return (self._log_prior.tobytes(), self._confusion.tobytes(), self._identity,
                self._observation, self._t, obs, tuple(p.state_key() for p in self._parsers))

    def adopt(self, stepped: ActivityBelief) -> None:
        """Take the state of ``stepped``, a belief with the same options and the same
        `step_key` before its last step: its parsers (forked), step count and state."""
        self._parsers = [p.fork() for p in stepped._parsers]
        self._t = stepped._t
        self._observed = stepped._observed
        self._state = stepped._state

    def final(self, *, viterbi: bool = True) -> dict:
        """Treat the observations so far as the person's whole string.

        Returns a dict with ``sentence_log_likelihood`` (name -> natural log of
        P(o is a whole sentence | E), -inf if impossible), ``posterior``
        (name -> P(E) P(o | E) normalised; the prior if all are impossible),
        ``all_impossible``, ``best`` (the name with the largest posterior, the
        first on ties) and, if ``viterbi``, ``viterbi`` (name -> dict with
        ``log_probability`` and ``symbols``, the best derivation's terminal per
        step; ``()`` when there is none).
        """
        sentence = np.array([p.sentence_log_likelihood() for p in self._parsers])
        possible = np.isfinite(sentence)
        if possible.any():
            post = _normalise_log(self._log_prior + sentence)
        else:
            post = self._prior.copy()
        out = {
            "sentence_log_likelihood": dict(zip(self._names, map(float, sentence), strict=True)),
            "posterior": dict(zip(self._names, map(float, post), strict=True)),
            "all_impossible": not bool(possible.any()),
            "best": self._names[int(np.argmax(post))],
        }
        if viterbi:
            out["viterbi"] = {}
            for name, parser in zip(self._names, self._parsers, strict=True):
                result = parser.viterbi()
                out["viterbi"][name] = {"log_probability": float(result.log_probability),
                                        "symbols": tuple(result.symbols)}
        return out


def _fraction(name: str, value) -> float:
    """A beam setting in [0, 1) as a float; BeliefError naming ``name`` otherwise."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        number = math.nan
    if not 0.0 <= number < 1.0:
        raise BeliefError(f"{name} must be a number in [0, 1), got {value!r}")
    return number
