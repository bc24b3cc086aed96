"""The policies' shared part: candidates, scores, choices, argument checks and `Policy`.

`Policy.select` checks the arguments and applies the rules every policy shares (new
tracks first, ``min_mi``, determinism; see `stare.attention.policies`); a policy
subclasses it and implements ``_pick``. Split from `stare.attention.policies` so that
policies in other modules (`stare.attention.revisit`) build on it without an import circle.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from stare._integers import checked_int

__all__ = ["BELOW_MIN_MI", "NEW_TRACK", "NO_CANDIDATES", "AttentionError", "Candidate",
           "Choice", "Policy", "Score"]

NEW_TRACK = "new-track"
BELOW_MIN_MI = "below-min-mi"
NO_CANDIDATES = "no-candidates"


class AttentionError(ValueError):
    """A bad argument to a policy (unknown name, bad budget, bad candidate)."""


def _track_id(value: object, what: str = "track id") -> int:
    return checked_int(value, what, error=AttentionError)


def _bits(value: object, what: str) -> float:
    if isinstance(value, bool):
        raise AttentionError(f"{what} must be a number of bits, got {value!r}")
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise AttentionError(f"{what} must be a number of bits, got {value!r}") from None
    if not math.isfinite(number) or number < 0.0:
        raise AttentionError(f"{what} must be a finite number >= 0, got {value!r}")
    return number


@dataclass(frozen=True)
class Candidate:
    """A live track with a belief, as the policies see it (bits, all >= 0)."""

    track_id: int
    entropy_bits: float
    expected_entropy_bits: float
    mutual_information_bits: float
    phase_information_bits: float = 0.0
    #: The belief's predicted next report over ``terminals`` (empty when not given): what
    #: `stare.attention.hazard` reads; the other policies ignore it.
    next_symbol: tuple[float, ...] = ()
    terminals: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        object.__setattr__(self, "track_id", _track_id(self.track_id))
        for name in ("entropy_bits", "expected_entropy_bits", "mutual_information_bits",
                     "phase_information_bits"):
            value = _bits(getattr(self, name), f"{name} of track {self.track_id}")
            object.__setattr__(self, name, value)
        nxt, terms = tuple(map(float, self.next_symbol)), tuple(map(str, self.terminals))
        if len(nxt) != len(terms) or not all(0.0 <= p <= 1.0 for p in nxt):
            raise AttentionError(
                f"next_symbol of track {self.track_id} must be one probability per terminal "
                f"({len(terms)}), got {list(nxt)!r}")
        object.__setattr__(self, "next_symbol", nxt)
        object.__setattr__(self, "terminals", terms)

    @classmethod
    def of(cls, track_id: int, value: object) -> Candidate:
        """A candidate from a `Candidate`, a ``(H, E[H'], MI)`` triple, or anything with
        ``entropy_bits``, ``expected_entropy_bits`` and ``mutual_information_bits``
        (a `stare.belief.BeliefState`, a ``stare.schemas.messages.ActivityBelief``)."""
        if isinstance(value, Candidate):
            if value.track_id != track_id:
                raise AttentionError(
                    f"candidate for track {value.track_id} given under track id {track_id}")
            return value
        names = ("entropy_bits", "expected_entropy_bits", "mutual_information_bits")
        if all(hasattr(value, a) for a in names):
            # A belief message names its terminals, a `BeliefState` its alphabet.
            terminals = getattr(value, "terminals", None) or getattr(value, "alphabet", ())
            nxt = getattr(value, "next_symbol", ()) if terminals else ()
            return cls(track_id, *(getattr(value, a) for a in names),
                       phase_information_bits=getattr(value, "phase_information_bits", 0.0),
                       next_symbol=tuple(nxt), terminals=tuple(terminals))
        try:
            h, eh, mi = value  # type: ignore[misc]
        except (TypeError, ValueError):
            raise AttentionError(
                f"candidate of track {track_id} must be (entropy, expected entropy, MI) in "
                f"bits, got {value!r}") from None
        return cls(track_id, h, eh, mi)


@dataclass(frozen=True)
class Score:
    """How a policy rated one candidate (higher = preferred) and the numbers behind it."""

    track_id: int
    score: float
    mutual_information_bits: float
    expected_entropy_bits: float
    entropy_bits: float


@dataclass(frozen=True)
class Choice:
    """What a policy decided for one step.

    ``chosen_ids``: the tracks to observe, new tracks first (in id order), then the
    policy's picks best first. ``scores``: one `Score` per scored candidate, by track
    id. ``reason``: comma-separated tags (see the module docstring). ``skipped_ids``:
    candidates left out because their MI was below ``min_mi``. ``budget``: the
    effective budget (the given one; for ``all`` the number of tracks offered).
    """

    chosen_ids: tuple[int, ...]
    scores: tuple[Score, ...] = ()
    reason: str = ""
    skipped_ids: tuple[int, ...] = ()
    budget: int = 0


def _check_budget(budget: object) -> int:
    return _track_id(budget, "budget")


def _check_candidates(candidates) -> list[Candidate]:
    """Candidates sorted by track id, from a mapping id -> value or an iterable of them."""
    if isinstance(candidates, Mapping):
        items = [Candidate.of(_track_id(k), v) for k, v in candidates.items()]
    else:
        items = []
        for c in candidates:
            if not isinstance(c, Candidate):
                raise AttentionError(
                    "candidates must be a mapping track id -> (H, E[H'], MI) or an iterable of "
                    f"Candidate, got an element {c!r}")
            items.append(c)
    items.sort(key=lambda c: c.track_id)
    for a, b in zip(items, items[1:], strict=False):
        if a.track_id == b.track_id:
            raise AttentionError(f"track {a.track_id} is a candidate twice")
    return items


def _check_new(new_track_ids: Iterable[int], candidates: list[Candidate]) -> list[int]:
    if isinstance(new_track_ids, str | bytes):
        raise AttentionError(f"new_track_ids must be track ids, got {new_track_ids!r}")
    new = sorted(_track_id(i, "new track id") for i in new_track_ids)
    for a, b in zip(new, new[1:], strict=False):
        if a == b:
            raise AttentionError(f"track {a} is listed twice in new_track_ids")
    both = sorted(set(new) & {c.track_id for c in candidates})
    if both:
        raise AttentionError(
            f"track {both[0]} is both a candidate (it has a belief) and a new track (it has "
            "none); list it in one of them")
    return new


def _check_min_mi(min_mi: object) -> float:
    return _bits(min_mi, "min_mi")


def _check_step(step: object) -> int:
    return _track_id(step, "step")


def _tags(*tags: str | None) -> str:
    return ",".join(t for t in tags if t)


class Policy:
    """Base of the policies: argument checks and the new-track-first rule.

    Subclasses set ``name``, ``tag`` and ``uses_min_mi`` and implement `_pick`.
    """

    name: str = ""
    tag: str = ""
    uses_min_mi: bool = False
    ignores_budget: bool = False
    #: False: new tracks get only the budget the scored candidates leave, when there are
    #: any (`stare.attention.wait`); True: they are observed first.
    new_first: bool = True
    #: How the beliefs it reads compute their expected entropy and MI
    #: (`stare.belief.thesis.INFORMATION_MODELS`).
    information: str = "exact"

    def select(
        self,
        candidates: Mapping[int, object] | Iterable[Candidate],
        budget: int,
        *,
        min_mi: float = 0.0,
        step: int = 0,
        new_track_ids: Iterable[int] = (),
    ) -> Choice:
        """Choose the tracks to observe at ``step``.

        ``candidates``: the live tracks with a belief, as a mapping track id ->
        ``(entropy, expected entropy, MI)`` (or a `stare.belief.BeliefState` or an
        ``ActivityBelief`` message), or an iterable of `Candidate`.
        ``new_track_ids``: live tracks without a belief yet (observed first).
        """
        budget = _check_budget(budget)
        min_mi = _check_min_mi(min_mi)
        step = _check_step(step)
        items = _check_candidates(candidates)
        new = _check_new(new_track_ids, items)
        self._seen(new, items)
        if self.ignores_budget:
            budget = len(new) + len(items)
        first = new[:budget] if self.new_first or not items else []
        left = budget - len(first)
        eligible, skipped = items, []
        if self.uses_min_mi:
            eligible = [c for c in items if c.mutual_information_bits >= min_mi]
            skipped = [c.track_id for c in items if c.mutual_information_bits < min_mi]
        scores, picked = self._pick(eligible, left, step)
        if not self.new_first and items:
            picked = [*picked, *new[:left - len(picked)]]
        # Candidates that were skipped still get a score row (they were rated).
        if skipped:
            rated = {s.track_id for s in scores}
            extra = [self._rate(c, step) for c in items if c.track_id not in rated]
            scores = sorted([*scores, *extra], key=lambda s: s.track_id)
        # below-min-mi: min_mi left budget unused (not merely: some track was below it).
        tags = _tags(
            NEW_TRACK if first or set(new) & set(picked) else None,
            self.tag if picked else None,
            BELOW_MIN_MI if skipped and len(picked) < left else None,
            NO_CANDIDATES if not new and not items else None,
        )
        return Choice(tuple(first) + tuple(picked), tuple(scores), tags, tuple(skipped), budget)

    # ---------------------------------------------------------------- hooks
    def _seen(self, new: list[int], items: list[Candidate]) -> None:
        """Called with every step's tracks before choosing (round-robin keeps order)."""

    def _rate(self, c: Candidate, step: int) -> Score:
        return Score(c.track_id, 0.0, c.mutual_information_bits, c.expected_entropy_bits,
                     c.entropy_bits)

    def _pick(self, eligible: list[Candidate], left: int, step: int):
        raise NotImplementedError

    def _top(self, eligible: list[Candidate], left: int, step: int):
        """The ``left`` best by score, ties by track id; scores by track id."""
        scores = [self._rate(c, step) for c in eligible]
        ranked = sorted(scores, key=lambda s: (-s.score, s.track_id))
        return scores, [s.track_id for s in ranked[:left]]

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"
