"""Attention policies: whose window the ePTZ camera observes at the next step.

At every step the controller knows, for each live track with a belief, three
numbers from `stare.belief.BeliefState` (all in bits):

``entropy_bits``
    H(E | o), the uncertainty about the person's activity now;
``expected_entropy_bits``
    E[H'], the entropy expected after observing the person once more (eq. 6.3);
``mutual_information_bits``
    MI = H(E | o, cont) - E[H'], what that observation is expected to teach (eq. 6.2).

A policy picks at most ``budget`` of them (`Choice.chosen_ids`):

``mmia``
    the ``budget`` tracks with the largest MI (thesis eq. 6.12). With several
    windows this is still exact: an unobserved track receives a missing
    observation, after which its entropy is H(E | o, cont), so the expected
    total entropy after observing a set A of tracks is
    ``sum_k H(E_k | o, cont) - sum_{k in A} MI_k``; the MI adds up over the
    independent tracks and the top-``budget`` set minimises it (eq. 6.11).
``mea``
    the ``budget`` tracks with the smallest expected entropy (eq. 6.8): it
    follows whoever is about to be best understood.
``all``
    every track; ``budget`` is ignored (the effective budget is the number of
    tracks, see `Choice.budget`). The reference that MMIA is measured against.
``random``
    ``budget`` tracks drawn uniformly without replacement, from a generator
    seeded by ``(seed, step)``: the same seed and step always give the same
    draw, whatever was drawn before.
``round-robin``
    cycles through the tracks in order of appearance (the order they were
    first offered, ties by track id): each step continues after the track it
    chose last, skipping tracks that are gone. It keeps that cursor between
    calls, so use one `RoundRobinPolicy` per camera.
``revisit``
    MI plus the value of looking later: ``w`` x the entropy x the share of a
    round-robin cycle the track has gone unchosen (`stare.attention.revisit`); it
    keeps each track's age between calls, one object per camera.

Rules shared by all policies:

* **New tracks first.** A track with no belief yet (``new_track_ids``) has
  nothing to score; it is observed first, in track-id order, within the
  budget (reason ``new-track``). The remaining budget goes to the policy.
  ``all`` observes every new track as well.
* **When to look** (``min_mi``, mmia and mea only). A track whose MI is below
  ``min_mi`` bits is not observed even if budget is left, so a policy may
  choose fewer than ``budget`` tracks, even none (reason ``below-min-mi``).
  The baselines (``all``, ``random``, ``round-robin``) ignore it: they stand
  for controllers that do not look at the beliefs.
* **Determinism.** Ties are broken by track id (the smaller wins), candidates
  may be given in any order, and `Choice` lists them sorted.

`Choice.scores` rates every scored candidate, higher = preferred: MI for
mmia, minus the expected entropy for mea, the random key for random, and for
round-robin minus the position in the cycle; ``all`` rates everyone 1. New
tracks are not scored. `Choice.reason` is a comma-separated list of tags in a
fixed order, from ``new-track``, the policy's own tag (``max-mi``,
``min-expected-entropy``, ``all``, ``random``, ``round-robin``),
``below-min-mi`` and ``no-candidates``.

Further policies register by name with `register_policy` and are left out of the
default comparisons (`POLICIES`): ``mmia-thesis`` (`stare.attention.thesis`), MMIA on the
thesis's own MI estimate, ``mmia-wait`` (`stare.attention.wait`), MMIA whose new tracks
get only the budget the scored tracks leave, ``hazard`` (`stare.attention.hazard`), MMIA
plus a learnt probability that the track's discriminative action is on now, ``ahead``
(`stare.attention.ahead`), MMIA that puts off a look whose discriminative action is still
ahead, and ``hazard-revisit`` (`stare.attention.hazard_revisit`), hazard plus revisit's age
term.
`KNOWN_POLICIES` lists every name.

Use `make_policy(name, seed=...)` to get a policy object whose
``select(...)`` is called once per step, or the one-shot `choose(...)`.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from stare.attention.base import (  # noqa: F401  (re-exported: the policies' API)
    BELOW_MIN_MI,
    NEW_TRACK,
    NO_CANDIDATES,
    AttentionError,
    Candidate,
    Choice,
    Policy,
    Score,
    _bits,
    _check_budget,
    _check_candidates,
    _track_id,
)
from stare.attention.revisit import RevisitPolicy

__all__ = [
    "POLICIES",
    "AllPolicy",
    "AttentionError",
    "Candidate",
    "Choice",
    "MeaPolicy",
    "MmiaPolicy",
    "Policy",
    "RandomPolicy",
    "RoundRobinPolicy",
    "Score",
    "choose",
    "make_policy",
    "register_policy",
]

#: The policy names, in the order reports list them.
POLICIES: tuple[str, ...] = ("mmia", "mea", "all", "random", "round-robin", "revisit")


class MmiaPolicy(Policy):
    """Maximum mutual information attention (thesis eq. 6.12), top-``budget`` by MI.

    ``phase_weight`` w > 0 scores ``MI + w * H(E | o) * I(Q; r)`` instead: a look also
    tells where the person is in their activity (the phase information of
    `stare.belief.activity`), which makes later looks at them count while their activity is
    still uncertain. The default 0 is the thesis's policy.
    """

    name, tag, uses_min_mi = "mmia", "max-mi", True

    def __init__(self, phase_weight: float = 0.0) -> None:
        self.phase_weight = _bits(phase_weight, "phase_weight")

    def _rate(self, c, step):
        score = c.mutual_information_bits
        if self.phase_weight:
            score += self.phase_weight * c.entropy_bits * c.phase_information_bits
        return Score(c.track_id, score, c.mutual_information_bits,
                     c.expected_entropy_bits, c.entropy_bits)

    def __repr__(self) -> str:
        return f"MmiaPolicy(phase_weight={self.phase_weight!r})"

    _pick = Policy._top


class MeaPolicy(Policy):
    """Minimum expected entropy attention (thesis eq. 6.8), top-``budget`` by -E[H']."""

    name, tag, uses_min_mi = "mea", "min-expected-entropy", True

    def _rate(self, c, step):
        return Score(c.track_id, -c.expected_entropy_bits, c.mutual_information_bits,
                     c.expected_entropy_bits, c.entropy_bits)

    _pick = Policy._top


class AllPolicy(Policy):
    """Observe every track (the budget is ignored)."""

    name, tag, ignores_budget = "all", "all", True

    def _rate(self, c, step):
        return Score(c.track_id, 1.0, c.mutual_information_bits, c.expected_entropy_bits,
                     c.entropy_bits)

    _pick = Policy._top


class RandomPolicy(Policy):
    """``budget`` candidates uniformly at random; deterministic for ``(seed, step)``."""

    name, tag = "random", "random"

    def __init__(self, seed: int = 0):
        self.seed = _track_id(seed, "seed")

    def _pick(self, eligible, left, step):
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, step]))
        keys = rng.random(len(eligible))
        scores = [Score(c.track_id, float(k), c.mutual_information_bits,
                        c.expected_entropy_bits, c.entropy_bits)
                  for c, k in zip(eligible, keys, strict=True)]
        ranked = sorted(scores, key=lambda s: (-s.score, s.track_id))
        return scores, [s.track_id for s in ranked[:left]]

    def __repr__(self) -> str:
        return f"RandomPolicy(seed={self.seed})"


class RoundRobinPolicy(Policy):
    """Cycle through the tracks in order of appearance; keeps its cursor between steps.

    ``order`` lists every track id ever offered, in order of appearance (ties by id);
    ``cursor`` is the position in it of the track chosen last (-1 before any).
    """

    name, tag = "round-robin", "round-robin"

    def __init__(self) -> None:
        self.order: list[int] = []
        self.cursor = -1

    def _seen(self, new, items):
        known = set(self.order)
        fresh = sorted({*new, *(c.track_id for c in items)} - known)
        self.order.extend(fresh)

    def _pick(self, eligible, left, step):
        position = {t: i for i, t in enumerate(self.order)}
        n = len(self.order)
        # Distance after the cursor, going round: 1 for the next track in the cycle.
        distance = {c.track_id: (position[c.track_id] - self.cursor - 1) % n + 1
                    for c in eligible}
        scores = [Score(c.track_id, -float(distance[c.track_id]), c.mutual_information_bits,
                        c.expected_entropy_bits, c.entropy_bits) for c in eligible]
        ranked = sorted(scores, key=lambda s: (-s.score, s.track_id))
        picked = [s.track_id for s in ranked[:left]]
        if picked:
            self.cursor = position[picked[-1]]
        return scores, picked

    def __repr__(self) -> str:
        return f"RoundRobinPolicy(order={self.order!r}, cursor={self.cursor})"


_CLASSES: dict[str, type[Policy]] = {
    "mmia": MmiaPolicy,
    "mea": MeaPolicy,
    "all": AllPolicy,
    "random": RandomPolicy,
    "round-robin": RoundRobinPolicy,
    "revisit": RevisitPolicy,
}
#: Every name `make_policy` knows: `POLICIES` first, then the registered extras, which the
#: default comparisons leave out.
KNOWN_POLICIES = _CLASSES.keys()


def register_policy(cls: type[Policy]) -> None:
    """Make ``cls`` (a `Policy` subclass with a ``name`` and a no-argument constructor) known
    to `make_policy` by its name; a name already taken by another class is an error."""
    if _CLASSES.setdefault(cls.name, cls) is not cls:
        raise AttentionError(f"policy name {cls.name!r} is taken by {_CLASSES[cls.name]!r}")


def make_policy(name: str, *, seed: int = 0, phase_weight: float = 0.0) -> Policy:
    """A fresh policy by name (one of `POLICIES`); ``seed`` is used by ``random`` only,
    ``phase_weight`` by ``mmia`` only (see `MmiaPolicy`); ``revisit`` is
    `stare.attention.revisit.RevisitPolicy`."""
    cls = _CLASSES.get(name) if isinstance(name, str) else None
    if cls is None:
        raise AttentionError(
            f"unknown policy {name!r}; choose from {', '.join(KNOWN_POLICIES)}")
    if cls is RandomPolicy:
        return RandomPolicy(seed)
    _track_id(seed, "seed")
    if cls is MmiaPolicy:
        return MmiaPolicy(phase_weight)
    return cls()


def choose(
    policy: str | Policy,
    candidates: Mapping[int, object] | Sequence[Candidate],
    budget: int,
    *,
    min_mi: float = 0.0,
    rng: int | None = None,
    step: int = 0,
    new_track_ids: Iterable[int] = (),
) -> Choice:
    """One decision. ``policy`` is a `Policy` or a name; ``rng`` is the seed of ``random``.

    ``round-robin`` keeps state between steps, so it must be given as a
    `RoundRobinPolicy` object (by name it would restart at every call).
    """
    if isinstance(policy, Policy):
        if rng is not None:
            raise AttentionError("rng is only for a policy given by name (seed the "
                                 "RandomPolicy object instead)")
        chosen = policy
    else:
        if policy in ("round-robin", "revisit"):
            raise AttentionError(
                f"{policy} keeps {'a cursor' if policy == 'round-robin' else 'ages'} between "
                "steps: create it once with "
                f"make_policy({policy!r}) and call its select() every step")
        if rng is not None and policy != "random":
            raise AttentionError(f"rng is only used by the random policy, not {policy!r}")
        chosen = make_policy(policy, seed=0 if rng is None else rng)
    return chosen.select(candidates, budget, min_mi=min_mi, step=step,
                         new_track_ids=new_track_ids)
