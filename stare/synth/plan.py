"""The scheduling half of `stare.synth.annotations`: action sequences, durations, slots and events.

Split off because the rendered scenes of `stare.synth` share exactly this part and none of the
annotation geometry; the grammar structure it samples is described in `stare.synth.annotations`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from stare._integers import checked_int
from stare.virat import (
    ACTIVITIES,
    COLLECTION,
    DELIVERY,
    OTHER,
    WANDER,
    EventRecord,
    EventType,
    MappingRecord,
)

_EVENT_TYPE = {
    "load": EventType.LOADING,
    "unload": EventType.UNLOADING,
    "open": EventType.OPEN_TRUNK,
    "close": EventType.CLOSE_TRUNK,
    "getin": EventType.GET_INTO_VEHICLE,
    "getout": EventType.GET_OUT_OF_VEHICLE,
}

_OTHER_SEQUENCES: tuple[tuple[tuple[str, ...], float], ...] = (
    ((WANDER,), 0.40),
    (("getout", WANDER), 0.20),
    ((WANDER, "getin"), 0.20),
    (("getout", WANDER, "getin"), 0.10),
    (("getout",), 0.05),
    (("getin",), 0.05),
)


@dataclass(frozen=True)
class Segment:
    """One symbol over frames ``[start_frame, end_frame)``."""

    symbol: str
    start_frame: int
    end_frame: int

    @property
    def n_frames(self) -> int:
        return self.end_frame - self.start_frame


# --------------------------------------------------------------------------- sampling


def _unit(rng: np.random.Generator, action: str, wander_p: float, wander_first: bool) -> list:
    if rng.random() >= wander_p:
        return [action]
    return [WANDER, action] if wander_first else [action, WANDER]


def sample_actions(activity: str, rng: np.random.Generator,
                   wander_probability: float = 0.25) -> tuple[str, ...]:
    """One action sequence for ``activity`` from the grammars' structure (see the module
    docstring); consecutive symbols are distinct."""
    if activity == OTHER:
        sequences, weights = zip(*_OTHER_SEQUENCES, strict=True)
        return sequences[int(rng.choice(len(sequences), p=np.array(weights)))]
    if activity not in (DELIVERY, COLLECTION):
        raise ValueError(f"unknown activity {activity!r}; choose from {', '.join(ACTIVITIES)}")
    core = "unload" if activity == DELIVERY else "load"
    shape = int(rng.choice(3, p=[0.5, 0.25, 0.25]))  # BEFORE X AFTER | BEFORE X | X AFTER
    out: list[str] = []
    if shape in (0, 1):
        before = int(rng.choice(3, p=[0.5, 0.25, 0.25]))  # getout open | getout | open
        if before in (0, 1):
            out += _unit(rng, "getout", wander_probability, wander_first=False)
        if before in (0, 2):
            out += _unit(rng, "open", wander_probability, wander_first=False)
    out.append(core)
    if shape in (0, 2):
        after = int(rng.choice(3, p=[0.5, 0.25, 0.25]))  # close getin | close | getin
        if after in (0, 1):
            out += _unit(rng, "close", wander_probability, wander_first=True)
        if after in (0, 2):
            out += _unit(rng, "getin", wander_probability, wander_first=True)
    return tuple(out)


def _durations(rng, actions, fps, action_seconds, wander_seconds, loiter_probability=0.0,
               loiter_seconds=(20.0, 240.0)) -> list[int]:
    """Per action its frames: uniform in its range; a wander is, with ``loiter_probability``,
    a loiter instead, log-uniform in ``loiter_seconds`` (a heavy tail: as many loiters of
    20-40 s as of 120-240 s). No loiter draw at all when the probability is 0, so the
    default clips are the ones generated before loitering existed."""
    out = []
    for a in actions:
        lo, hi = wander_seconds if a == WANDER else action_seconds
        seconds = rng.uniform(lo, hi)
        if a == WANDER and loiter_probability > 0 and rng.random() < loiter_probability:
            seconds = math.exp(rng.uniform(*np.log(loiter_seconds)))
        out.append(int(round(seconds * fps)))
    return out


def _fit(durations: list[int], total: int, minimum: int) -> list[int]:
    """Scale ``durations`` to sum to ``total``, none below ``minimum`` (needs
    ``len * minimum <= total``)."""
    n = len(durations)
    spare = total - n * minimum
    extra = np.array(durations, dtype=float) - minimum
    extra = np.maximum(extra, 0.0)
    if extra.sum() > 0:
        share = np.floor(extra * spare / extra.sum()).astype(int)
    else:
        share = np.zeros(n, dtype=int)
    out = [minimum + int(s) for s in share]
    out[int(np.argmax(out))] += total - sum(out)
    return out


def _check_positive_int(name: str, value: object) -> int:
    return checked_int(value, name, minimum=1)


def _check_range(name: str, value) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a (low, high) pair of seconds, got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ValueError(f"{name} must satisfy 0 < low <= high, got {value!r}")
    return lo, hi


def _union(a, b) -> tuple[int, int, int, int]:
    x0, y0 = min(a[0], b[0]), min(a[1], b[1])
    x1, y1 = max(a[0] + a[2], b[0] + b[2]), max(a[1] + a[3], b[1] + b[3])
    return x0, y0, x1 - x0, y1 - y0


@dataclass(frozen=True)
class PlanOptions:
    """Checked planning options shared by `make_clip` and the rendered scenes
    (`stare.synth`); build with `plan_options`."""

    n_frames: int
    fps: int
    names: tuple[str, ...]
    p: np.ndarray
    wander_probability: float
    action_range: tuple[float, float]
    wander_range: tuple[float, float]
    minimum: int
    loiter_probability: float = 0.0
    loiter_range: tuple[float, float] = (20.0, 240.0)


def plan_options(
    *,
    seconds: float = 120.0,
    fps: int = 30,
    activity_weights: Mapping[str, float] | None = None,
    wander_probability: float = 0.25,
    action_seconds: Sequence[float] = (1.5, 5.0),
    wander_seconds: Sequence[float] = (2.0, 8.0),
    min_segment_seconds: float = 1.0,
    loiter_probability: float = 0.0,
    loiter_seconds: Sequence[float] = (20.0, 240.0),
) -> PlanOptions:
    """Check the planning arguments of `make_clip` (ValueError naming the bad one)."""
    fps = _check_positive_int("fps", fps)
    seconds = float(seconds)
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"seconds must be a positive number, got {seconds!r}")
    if not 0.0 <= float(wander_probability) <= 1.0:
        raise ValueError(f"wander_probability must be in [0, 1], got {wander_probability!r}")
    if not 0.0 <= float(loiter_probability) <= 1.0:
        raise ValueError(f"loiter_probability must be in [0, 1], got {loiter_probability!r}")
    loiter_range = _check_range("loiter_seconds", loiter_seconds)
    action_range = _check_range("action_seconds", action_seconds)
    wander_range = _check_range("wander_seconds", wander_seconds)
    weights = dict(activity_weights or {a: 1.0 for a in ACTIVITIES})
    unknown = sorted(set(weights) - set(ACTIVITIES))
    if unknown:
        raise ValueError(f"unknown activity {unknown[0]!r}; choose from {', '.join(ACTIVITIES)}")
    names = [a for a in ACTIVITIES if weights.get(a, 0.0) > 0]
    if not names or any(not math.isfinite(w) or w < 0 for w in weights.values()):
        raise ValueError(f"activity_weights must be >= 0 with one positive, got {weights!r}")
    p = np.array([weights[a] for a in names], dtype=float)
    p /= p.sum()
    n_frames = max(1, int(round(seconds * fps)))
    minimum = max(1, int(round(float(min_segment_seconds) * fps)))
    if minimum > n_frames:
        raise ValueError(
            f"the clip ({n_frames} frames) is shorter than one segment ({minimum} frames)")
    return PlanOptions(n_frames, fps, tuple(names), p, float(wander_probability),
                       action_range, wander_range, minimum, float(loiter_probability),
                       loiter_range)


def clip_rng(seed) -> np.random.Generator:
    """The generator of a clip: ``seed`` is an int or a sequence of ints (SeedSequence
    entropy)."""
    entropy = list(seed) if isinstance(seed, Sequence) else [seed]
    return np.random.default_rng(np.random.SeedSequence(entropy))


def schedule_slots(
    rng: np.random.Generator, slots: int, opts: PlanOptions
) -> list[tuple[int, int, str, list[Segment]]]:
    """Each slot's people back to back over the clip: ``(start frame, slot, activity,
    segments)`` sorted by start frame then slot (the order object ids are given in)."""
    n_frames, minimum, names = opts.n_frames, opts.minimum, opts.names
    planned: list[tuple[int, int, str, list[Segment]]] = []
    for slot in range(slots):
        t = 0
        while t < n_frames:
            remaining = n_frames - t
            activity = names[int(rng.choice(len(names), p=opts.p))]
            actions = sample_actions(activity, rng, opts.wander_probability)
            durations = _durations(rng, actions, opts.fps, opts.action_range, opts.wander_range,
                                   opts.loiter_probability, opts.loiter_range)
            durations = [max(minimum, d) for d in durations]
            if sum(durations) > remaining:
                if len(actions) * minimum <= remaining:
                    durations = _fit(durations, remaining, minimum)
                elif remaining >= minimum or not planned or planned[-1][1] != slot:
                    activity, actions, durations = OTHER, (WANDER,), [remaining]
                else:  # too short for anyone: the slot's previous person stays longer
                    start, s, act, segs = planned.pop()
                    last = segs[-1]
                    segs[-1] = Segment(last.symbol, last.start_frame, n_frames)
                    planned.append((start, s, act, segs))
                    break
            segments, f = [], t
            for a, d in zip(actions, durations, strict=True):
                segments.append(Segment(a, f, f + d))
                f += d
            planned.append((t, slot, activity, segments))
            t = f
    planned.sort(key=lambda item: (item[0], item[1]))
    return planned


def event_records(
    segments: Sequence[Segment], person_id: int, car_id: int, first_event_id: int,
    person_box, car_box,
) -> tuple[list[EventRecord], list[MappingRecord]]:
    """One event per action segment (ids from ``first_event_id``): per frame the union of
    ``person_box(frame)`` and ``car_box(frame)``; the mapping flags person and car."""
    events: list[EventRecord] = []
    mapping: list[MappingRecord] = []
    event_id = first_event_id
    for seg in segments:
        if seg.symbol == WANDER:
            continue
        etype = _EVENT_TYPE[seg.symbol]
        start, end = seg.start_frame, seg.end_frame - 1
        duration = end - start + 1
        events += [EventRecord(event_id, etype, duration, start, end, f,
                               _union(person_box(f), car_box(f)))
                   for f in range(start, end + 1)]
        mapping.append(MappingRecord(event_id, etype, duration, start, end,
                                     tuple(sorted((person_id, car_id)))))
        event_id += 1
    return events, mapping
