"""The layout and the per-frame plan of a rendered parking-lot scene.

`plan_scene(spec)` decides everything a clip shows without drawing it: two
rows of cars parked end to end (facing left, trunk at the right end), scaled to
the frame with a simple perspective (things lower in the frame are nearer and
larger); ``spec.people`` people at cars, scheduled by
`stare.synth.annotations.schedule_slots` (the same grammar-based sampling as the
annotation-only clips: delivery and collection with get out, open trunk,
unload/load, close trunk, get in, wandering between) so that one person is
always busy at each used car; and ``spec.walkers`` walker lanes where people
(activity ``other``) cross the whole lot, often along the far side of a row of
cars, where the cars hide their legs. Each person gets a foot point, a size and
a `Pose` per frame; its box is the drawn figure's extent (`PersonShape.extent`)
clipped to the frame. Cars carry per-frame trunk-lid and door openings, and a
box waits on the ground beside a car's trunk after a delivery or before a
collection.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from stare.synth.annotations import (
    PlanOptions,
    Segment,
    clip_rng,
    plan_options,
    schedule_slots,
)
from stare.synth.figures import Look, Pose, drawn_extent, person_shape
from stare.synth.motion import anchor, footprint, person_height, person_motion
from stare.synth.spec import SceneSpec
from stare.virat import OTHER, WANDER

__all__ = ["CarPlan", "PersonPlan", "ScenePlan", "check_scene", "plan_scene"]


@dataclass
class CarPlan:
    car_id: int
    box: tuple[int, int, int, int]
    color: tuple[int, int, int]
    lid: np.ndarray  # per frame, 0 closed .. 1 open
    door: np.ndarray
    ground_box: np.ndarray  # per frame: a box waits beside the trunk
    ground_box_rect: tuple[int, int, int, int]


@dataclass
class PersonPlan:
    track_id: int
    car_id: int | None  # None for walkers
    activity: str
    segments: tuple[Segment, ...]
    look: Look
    foot: np.ndarray  # (n, 2)
    height: np.ndarray  # (n,)
    poses: list[Pose]
    # (x, y, w, h) per frame from the figure's geometry, clipped to the frame, within a
    # pixel of the drawing (w = 0: out of view); the renderer uses these
    rough: list[tuple[int, int, int, int]]
    frame_size: tuple[int, int]

    @cached_property
    def boxes(self) -> list[tuple[int, int, int, int]]:
        """The exact box per frame: the pixels the figure's drawing touches (before
        anything in front of it is drawn), clipped to the frame; computed on first use."""
        width, height = self.frame_size
        out = []
        for (fx, fy), h, pose, rough in zip(self.foot, self.height, self.poses, self.rough,
                                            strict=True):
            drawn = drawn_extent(person_shape((fx, fy), h, pose)) if rough[2] else None
            box = None if drawn is None else _clip(drawn, width, height)
            out.append(box if box is not None else rough)
        return out

    @property
    def first_frame(self) -> int:
        return self.segments[0].start_frame

    @property
    def end_frame(self) -> int:
        return self.segments[-1].end_frame


@dataclass
class ScenePlan:
    spec: SceneSpec
    n_frames: int
    cars: list[CarPlan]
    people: list[PersonPlan]
    rows: list[float]  # bottom y of each car row
    lanes: list[float]  # walker lanes (foot y)


# --------------------------------------------------------------------------- layout


def _layout(spec: SceneSpec, rng: np.random.Generator):
    W, H = spec.width, spec.height
    rows = [0.47 * H, 0.83 * H]
    cars: list[tuple[tuple[int, int, int, int], float]] = []
    for bottom in rows:
        ph = person_height(bottom, H)
        w, h = 2.2 * ph, 0.42 * 2.2 * ph
        gap = 0.9 * ph
        n = max(1, int((W - 0.3 * ph) // (w + gap)))
        span = n * w + (n - 1) * gap
        x0 = (W - span - 0.5 * gap) / 2 + rng.uniform(-0.2, 0.2) * gap
        top = bottom - 0.84 * h
        for k in range(n):
            x = x0 + k * (w + gap)
            cars.append(((int(round(x)), int(round(top)), int(round(w)), int(round(h))), ph))
    lanes = [rows[0] - 0.84 * cars[0][0][3] + 0.62 * cars[0][0][3],  # behind row 1
             (rows[0] + rows[1] - 0.84 * cars[-1][0][3]) / 2,  # between the rows
             rows[1] - 0.84 * cars[-1][0][3] + 0.62 * cars[-1][0][3],  # behind row 2
             0.95 * H]  # the walkway in front
    return rows, cars, lanes


_PALETTE = [(40, 40, 160), (150, 60, 30), (200, 200, 200), (30, 30, 30), (60, 110, 60),
            (120, 120, 130), (30, 140, 200), (90, 40, 90), (170, 150, 120), (50, 70, 110)]


def _look(rng: np.random.Generator) -> Look:
    shirt = tuple(int(v) for v in rng.integers(30, 230, 3))
    pants = tuple(int(v) for v in rng.integers(20, 120, 3))
    tone = rng.uniform(0.45, 1.0)
    skin = (int(120 * tone + 20), int(150 * tone + 25), int(200 * tone + 30))
    hair = tuple(int(v) for v in rng.integers(10, 80, 3))
    return Look(shirt, pants, skin, hair)  # type: ignore[arg-type]


def _clip(extent, width: int, height: int, least: int = 1):
    """(x, y, w, h) of an inclusive extent clipped to the frame; None if less than
    ``least`` pixels wide or high remain."""
    x0, y0, x1, y1 = extent
    x0, y0 = max(x0, 0), max(y0, 0)
    x1, y1 = min(x1, width - 1), min(y1, height - 1)
    if x1 - x0 + 1 < least or y1 - y0 + 1 < least:
        return None
    return x0, y0, x1 - x0 + 1, y1 - y0 + 1


def _rough_boxes(spec: SceneSpec, feet: np.ndarray, heights: np.ndarray, poses: list[Pose]):
    # At least 3 pixels must be in view: the geometry is within a pixel of the drawing
    # on each side, so the drawing then has pixels in view too.
    out = []
    for (fx, fy), h, pose in zip(feet, heights, poses, strict=True):
        box = _clip(person_shape((fx, fy), h, pose).extent(), spec.width, spec.height, 3)
        out.append(box or (0, 0, 0, 0))
    return out


# --------------------------------------------------------------------------- cars' states


def _car_states(car: CarPlan, people: list[tuple[str, list[Segment]]]) -> None:
    """Fill the car's lid, door and ground-box timelines from its people's actions."""
    lid = 0.0
    ground = False
    for activity, segments in people:
        first = segments[0].start_frame
        if activity == "collection" and not ground:
            ground = True
        car.ground_box[first:] = ground
        for seg in segments:
            n = seg.n_frames
            u = np.arange(n) / max(1, n - 1)
            sl = slice(seg.start_frame, seg.end_frame)
            if seg.symbol == "open":
                car.lid[sl] = lid + (1 - lid) * np.clip(u / 0.8, 0, 1)
                lid = 1.0
            elif seg.symbol == "close":
                car.lid[sl] = lid * (1 - np.clip((u - 0.2) / 0.8, 0, 1))
                lid = 0.0
            elif seg.symbol in ("load", "unload"):
                car.lid[sl] = lid + (1 - lid) * np.clip(u / 0.15, 0, 1)
                lid = 1.0
                # the box is on the ground for the last 20% of unloading and the first
                # 20% of loading (see motion._action_pose)
                v = u if seg.symbol == "unload" else 1 - u
                car.ground_box[sl] = v >= 0.8
                ground = seg.symbol == "unload"
            else:
                car.lid[sl] = lid
                if seg.symbol in ("getout", "getin"):
                    car.door[sl] = np.clip(np.minimum(u / 0.3, (1 - u) / 0.3), 0, 1)
                car.ground_box[sl] = ground
        car.lid[segments[-1].end_frame:] = lid
        car.ground_box[segments[-1].end_frame:] = ground


# --------------------------------------------------------------------------- the plan


def _walkers(rng, spec: SceneSpec, lanes: list[float], n_frames: int):
    """Walker tracks: (first frame, lane y, direction, x at first frame, n frames)."""
    out = []
    W = spec.width
    for _ in range(spec.walkers):
        t = 0
        first = True
        while t < n_frames:
            lane = lanes[int(rng.choice(len(lanes), p=[0.3, 0.15, 0.4, 0.15]))]
            y = lane + rng.uniform(-0.01, 0.01) * spec.height
            h = person_height(y, spec.height)
            speed = 0.8 * h * rng.uniform(0.85, 1.25)
            direction = 1 if rng.random() < 0.5 else -1
            margin = 0.3 * h
            x_start = -margin if direction > 0 else W + margin
            if first:  # the first walker of a lane is already in view
                x_start = rng.uniform(0.1, 0.9) * W
            crossing = (W + 2 * margin) if not first else (
                (W + margin - x_start) if direction > 0 else (x_start + margin))
            n = int(math.ceil(crossing / speed * spec.fps))
            n = min(n, n_frames - t)
            if n >= 2:
                out.append((t, y, direction, x_start, n, speed))
            t += n + int(rng.uniform(0.0, 3.0) * spec.fps)
            first = False
    return out


def _after_warmup(rng, spec: SceneSpec, opts: PlanOptions):
    """`schedule_slots` over the frames after the empty-lot warm-up, in clip frames."""
    warm = int(round(spec.warmup_seconds * spec.fps))
    if warm == 0:
        return schedule_slots(rng, spec.people, opts)
    rest = dataclasses.replace(opts, n_frames=opts.n_frames - warm)
    return [(start + warm, slot, activity,
             [Segment(g.symbol, g.start_frame + warm, g.end_frame + warm) for g in segs])
            for start, slot, activity, segs in schedule_slots(rng, spec.people, rest)]


def check_scene(spec: SceneSpec) -> int:
    """Check ``spec`` without planning it (ValueError naming the problem); returns the
    number of frames."""
    opts = plan_options(seconds=spec.seconds, fps=spec.fps,
                        activity_weights=spec.activity_weights)
    _, car_layout, _ = _layout(spec, clip_rng(spec.seed))
    if spec.people > len(car_layout):
        raise ValueError(
            f"at most {len(car_layout)} people at cars fit a {spec.width}x{spec.height} lot, "
            f"got people={spec.people}")
    return opts.n_frames


def plan_scene(spec: SceneSpec, opts: PlanOptions | None = None) -> ScenePlan:
    """Plan the whole clip for ``spec`` (deterministic for its seed)."""
    if opts is None:
        opts = plan_options(seconds=spec.seconds, fps=spec.fps,
                            activity_weights=spec.activity_weights)
    n_frames = opts.n_frames
    rng = clip_rng(spec.seed)
    rows, car_layout, lanes = _layout(spec, rng)
    if spec.people > len(car_layout):
        raise ValueError(
            f"at most {len(car_layout)} people at cars fit a {spec.width}x{spec.height} lot, "
            f"got people={spec.people}")
    used = [int(k) for k in rng.permutation(len(car_layout))[:spec.people]]
    cars = []
    for k, (box, ph) in enumerate(car_layout):
        x, y, w, h = box
        ax, ay = anchor("unload", box)
        bw, bh = int(round(0.24 * ph)), int(round(0.17 * ph))
        ground_rect = (int(round(ax + 0.22 * ph)), int(round(ay - bh)), bw, bh)
        cars.append(CarPlan(k, box, _PALETTE[int(rng.integers(len(_PALETTE)))],
                            np.zeros(n_frames), np.zeros(n_frames), np.zeros(n_frames, bool),
                            ground_rect))
    rects = [footprint(c.box) for c in cars]
    planned = _after_warmup(rng, spec, opts)
    walkers = _walkers(rng, spec, lanes, n_frames)
    entries = [(start, 0, slot, ("slot", activity, segs))
               for start, slot, activity, segs in planned]
    entries += [(w[0], 1, i, ("walker", w)) for i, w in enumerate(walkers)]
    entries.sort(key=lambda e: e[:3])
    made = []
    per_car: dict[int, list] = {c: [] for c in used}
    for _, _, slot, item in entries:
        look = _look(rng)
        scale = rng.uniform(0.92, 1.08)  # people differ in height
        if item[0] == "slot":
            _, activity, segs = item
            car = used[slot]
            feet, poses = person_motion(rng, segs, cars[car].box, spec, rects, scale)
            per_car[car].append((activity, segs))
        else:
            t, y, direction, x_start, n, speed = item[1]
            car, activity = None, OTHER
            segs = [Segment(WANDER, t, t + n)]
            dist = speed * np.arange(n) / spec.fps  # planned to cross the whole frame
            xs = x_start + direction * dist
            feet = np.stack([xs, np.full(n, y)], axis=1)
            h = scale * person_height(y, spec.height)
            poses = [Pose(direction, phase=2 * math.pi * d / (0.8 * h), stride=1.0) for d in dist]
        heights = scale * person_height(feet[:, 1], spec.height)
        boxes = _rough_boxes(spec, feet, heights, poses)
        if car is None:  # a walker exists while some of it is in view: one unbroken run
            seen = [i for i, b in enumerate(boxes) if b[2] > 0]
            if not seen:
                continue
            a = seen[0]
            b = next((i for i in range(a, len(boxes)) if boxes[i][2] == 0), len(boxes))
            t0 = segs[0].start_frame
            segs = [Segment(WANDER, t0 + a, t0 + b)]
            feet, heights, poses, boxes = feet[a:b], heights[a:b], poses[a:b], boxes[a:b]
        made.append((segs[0].start_frame, car is None, car or 0, car, activity, tuple(segs),
                     look, feet, heights, poses, boxes, (spec.width, spec.height)))
    # Ids: cars first, then persons in order of appearance (ties: people at cars first).
    made.sort(key=lambda m: m[:3])
    people = [PersonPlan(len(cars) + i, *m[3:]) for i, m in enumerate(made)]
    for car, items in per_car.items():
        _car_states(cars[car], items)
    return ScenePlan(spec, n_frames, cars, people, rows, lanes)
