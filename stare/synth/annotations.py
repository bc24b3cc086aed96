"""A synthetic VIRAT-style annotation set: many people near cars, all busy at once.

`make_annotation_set` writes VIRAT Release 2.0 annotation files (objects,
events, mapping; see `stare.virat`) for clips in which ``people_at_once``
people are on screen in every frame. Each clip has one parked car per *slot*;
a slot holds one person at a time, and as soon as one person's track ends the
next one appears at the same car, so the count never drops (at the frame where
one person leaves and the next arrives both are visible).

Every person performs one activity, drawn with ``activity_weights`` (uniform
by default), as a sequence of actions sampled from the structure of the
shipped grammars (pipelines/virat/grammars):

``delivery`` / ``collection``
    S -> BEFORE X AFTER [0.5] | BEFORE X [0.25] | X AFTER [0.25], with X =
    unload (delivery) or load (collection);
    BEFORE -> getout open [0.5] | getout [0.25] | open [0.25];
    AFTER -> close getin [0.5] | close [0.25] | getin [0.25];
    each action in BEFORE may be followed, and each in AFTER preceded, by a
    wander with probability ``wander_probability`` (0.25 in the grammars).
``other``
    wander [0.40] | getout wander [0.20] | wander getin [0.20] |
    getout wander getin [0.10] | getout [0.05] | getin [0.05].

Each action lasts ``action_seconds`` (uniform in the range), each wander
``wander_seconds``; at 30 fps and 15-frame steps the defaults give 3-10 steps
per action and 4-16 per wander. Real people also loiter: with
``loiter_probability`` (default 0) a wander is a loiter instead, log-uniform in
``loiter_seconds`` (20-240 s: 40-480 steps, a heavy tail like VIRAT's 375-step
wander), so that durations learnt from the clips have the tails of real ones.
The last person of a slot is shrunk (every segment scaled down, none below
``min_segment_seconds``) to end with the clip; if even that does not fit it only
wanders.

Annotation: persons (type 1) and cars (type 2) have a box in every frame they
exist; every action is one event (types 1-6) whose events-file lines give the
union of the person's and the car's boxes per frame, and whose mapping line
flags the person and the car. Wandering is not annotated (it is the absence of
an action event, as in VIRAT), so `stare.virat.load_clip` reads back each
person's activity label (delivery iff an unloading event, collection iff a
loading one) and per-step symbols. Object ids: cars 0 .. slots-1, then persons
in order of appearance. Everything is deterministic for ``seed``.

The scheduling (`plan_options` checks the arguments, `schedule_slots` fills the slots,
`event_records` turns a person's segments into events) is shared with the rendered
scenes of `stare.synth`, which use their own geometry and draw the people.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

# Sampling and scheduling live in `synthetic_plan` (shared with `stare.synth`); this module
# keeps the annotation geometry and the file writing, and re-exports the rest.
from stare.synth.plan import (
    PlanOptions,
    Segment,
    _check_positive_int,
    clip_rng,
    event_records,
    plan_options,
    sample_actions,
    schedule_slots,
)
from stare.virat import (
    WANDER,
    ClipFiles,
    EventRecord,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    write_clip,
)

__all__ = [
    "FRAME_HEIGHT",
    "FRAME_WIDTH",
    "PlanOptions",
    "Segment",
    "SyntheticClip",
    "SyntheticPerson",
    "clip_rng",
    "event_records",
    "make_annotation_set",
    "make_clip",
    "plan_options",
    "sample_actions",
    "schedule_slots",
]

FRAME_WIDTH, FRAME_HEIGHT = 1920, 1080
CAR_SIZE = (280, 140)
PERSON_SIZE = (48, 120)

# Where, relative to the car's box, a person stands for each action: the trunk
# (behind the car) or the driver's door.
_AT_TRUNK = {"load", "unload", "open", "close"}


@dataclass(frozen=True)
class SyntheticPerson:
    """One generated person: object id, the car it uses, its activity and its segments."""

    track_id: int
    car_id: int
    activity: str
    segments: tuple[Segment, ...]

    @property
    def first_frame(self) -> int:
        return self.segments[0].start_frame

    @property
    def end_frame(self) -> int:
        """One past the last frame."""
        return self.segments[-1].end_frame

    @property
    def actions(self) -> tuple[str, ...]:
        return tuple(s.symbol for s in self.segments)

    def symbol_at(self, frame: int) -> str:
        for s in self.segments:
            if s.start_frame <= frame < s.end_frame:
                return s.symbol
        raise ValueError(f"person {self.track_id} is not present in frame {frame}")


@dataclass(frozen=True)
class SyntheticClip:
    """A generated clip: where its files are and what was generated."""

    name: str
    files: ClipFiles
    n_frames: int
    fps: int
    car_ids: tuple[int, ...]
    people: tuple[SyntheticPerson, ...]

    @property
    def prefix(self) -> Path:
        return self.files.prefix

    def people_at(self, frame: int) -> int:
        """How many people are visible in ``frame``."""
        return sum(p.first_frame <= frame < p.end_frame for p in self.people)


# --------------------------------------------------------------------------- geometry


def _car_box(slot: int, n_slots: int) -> tuple[int, int, int, int]:
    columns = max(1, math.ceil(math.sqrt(n_slots * FRAME_WIDTH / FRAME_HEIGHT)))
    rows = math.ceil(n_slots / columns)
    cell_w, cell_h = FRAME_WIDTH / columns, FRAME_HEIGHT / rows
    w, h = (min(CAR_SIZE[0], int(cell_w * 0.6)), min(CAR_SIZE[1], int(cell_h * 0.4)))
    cx = int((slot % columns + 0.5) * cell_w)
    cy = int((slot // columns + 0.5) * cell_h)
    return cx - w // 2, cy - h // 2, w, h


def _anchor(symbol: str, car: tuple[int, int, int, int]) -> tuple[float, float]:
    """Top-left corner of the person's box for an action at this car."""
    x, y, w, h = car
    pw, ph = PERSON_SIZE
    if symbol in _AT_TRUNK:
        return x + w, y + h / 2 - ph / 2  # behind the car (its right end)
    return x + w / 3 - pw / 2, y + h - ph / 3  # beside the driver's door


def _clamp_box(x: float, y: float) -> tuple[int, int, int, int]:
    pw, ph = PERSON_SIZE
    xi = int(round(min(max(x, 0.0), FRAME_WIDTH - pw)))
    yi = int(round(min(max(y, 0.0), FRAME_HEIGHT - ph)))
    return xi, yi, pw, ph


def _person_boxes(rng, segments, car) -> list[tuple[int, int, int, int]]:
    """One box per frame: still at the car during actions, walking while wandering (to the
    next action's spot, or to a random spot at the start or end)."""

    def somewhere() -> tuple[float, float]:
        x, y, w, h = car
        return (x + w / 2 + rng.uniform(-1.5, 1.5) * w, y + rng.uniform(-1.0, 2.0) * h)

    points = []
    for i, seg in enumerate(segments):
        if seg.symbol != WANDER:
            a = _anchor(seg.symbol, car)
            points.append((a, a))
            continue
        start = points[-1][1] if points else somewhere()
        nxt = segments[i + 1].symbol if i + 1 < len(segments) else None
        end = _anchor(nxt, car) if nxt is not None else somewhere()
        points.append((start, end))
    boxes = []
    for seg, (a, b) in zip(segments, points, strict=True):
        n = seg.n_frames
        for k in range(n):
            f = k / max(1, n - 1)
            boxes.append(_clamp_box(a[0] + (b[0] - a[0]) * f, a[1] + (b[1] - a[1]) * f))
    return boxes


# --------------------------------------------------------------------------- clips


def make_clip(
    prefix: str | Path,
    *,
    people_at_once: int = 6,
    seconds: float = 120.0,
    fps: int = 30,
    seed: int = 0,
    activity_weights: Mapping[str, float] | None = None,
    wander_probability: float = 0.25,
    action_seconds: Sequence[float] = (1.5, 5.0),
    wander_seconds: Sequence[float] = (2.0, 8.0),
    min_segment_seconds: float = 1.0,
    loiter_probability: float = 0.0,
    loiter_seconds: Sequence[float] = (20.0, 240.0),
) -> SyntheticClip:
    """Generate and write one clip at ``prefix`` (its directory must exist); see the module
    docstring. ``seed`` may be an int or a sequence of ints (a SeedSequence entropy)."""
    slots = _check_positive_int("people_at_once", people_at_once)
    opts = plan_options(seconds=seconds, fps=fps, activity_weights=activity_weights,
                        wander_probability=wander_probability, action_seconds=action_seconds,
                        wander_seconds=wander_seconds, min_segment_seconds=min_segment_seconds,
                        loiter_probability=loiter_probability, loiter_seconds=loiter_seconds)
    n_frames = opts.n_frames
    rng = clip_rng(seed)
    cars = [_car_box(k, slots) for k in range(slots)]
    planned = schedule_slots(rng, slots, opts)

    # Ids: cars first, then persons in order of appearance (ties: slot order).
    objects: list[ObjectRecord] = []
    events: list[EventRecord] = []
    mapping: list[MappingRecord] = []
    for k, car in enumerate(cars):
        objects += [ObjectRecord(k, n_frames, f, car, ObjectType.CAR) for f in range(n_frames)]
    people = []
    for index, (_, slot, activity, segments) in enumerate(planned):
        pid = slots + index
        boxes = _person_boxes(rng, segments, cars[slot])
        first = segments[0].start_frame
        n = len(boxes)
        objects += [ObjectRecord(pid, n, first + i, box, ObjectType.PERSON)
                    for i, box in enumerate(boxes)]
        ev, mp = event_records(segments, pid, slot, len(mapping),
                               lambda f, b=boxes, s=first: b[f - s],
                               lambda f, c=cars[slot]: c)
        events += ev
        mapping += mp
        people.append(SyntheticPerson(pid, slot, activity, tuple(segments)))
    objects.sort(key=lambda r: (r.object_id, r.frame))
    files = write_clip(prefix, objects, events, mapping)
    return SyntheticClip(files.prefix.name, files, n_frames, fps, tuple(range(slots)),
                         tuple(people))


def make_annotation_set(
    out_dir: str | Path,
    n_clips: int,
    people_at_once: int = 6,
    seconds: float = 120.0,
    fps: int = 30,
    seed: int = 0,
    *,
    name: str = "SYNTH",
    **options,
) -> list[SyntheticClip]:
    """Write ``n_clips`` clips ``{name}_{seed}_{i:03d}`` into ``out_dir`` (created if needed).

    Clip ``i`` is generated from the seed sequence ``(seed, i)``, so adding clips never
    changes the earlier ones. ``options`` go to `make_clip` (activity weights, durations,
    wander probability).
    """
    n_clips = _check_positive_int("n_clips", n_clips)
    seed = operator.index(seed)
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [
        make_clip(out / f"{name}_{seed}_{i:03d}", people_at_once=people_at_once,
                  seconds=seconds, fps=fps, seed=(seed, i), **options)
        for i in range(n_clips)
    ]
