"""Writing a rendered scene: an mp4 video and its VIRAT Release 2.0 annotations.

Object ids: cars first (0 .. cars-1, every frame, box = the drawn car with its
lid and door), then persons in order of appearance, with one box per frame in
which any of the figure is inside the frame (the figure's drawn extent clipped
to the frame; with ``SceneSpec.visible_boxes`` the extent of its visible pixels,
and no box in frames where none is, `stare.synth.visible`). Every action is one
event (as in `stare.synth.annotations`): per frame the union of the person's and the car's
boxes, the mapping flagging both.
Walking between actions is not annotated.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2

from stare.synth.annotations import event_records
from stare.synth.figures import car_extent
from stare.synth.render import render_plan
from stare.synth.scene import ScenePlan, plan_scene
from stare.synth.spec import SceneSpec
from stare.synth.visible import visible_boxes
from stare.virat import (
    Clip,
    ClipFiles,
    EventRecord,
    MappingRecord,
    ObjectRecord,
    ObjectType,
    write_clip,
)

__all__ = ["WrittenScene", "annotation_records", "scene_clip", "write_scene"]


@dataclass(frozen=True)
class WrittenScene:
    """The files of one written clip and the plan they came from."""

    video: Path
    files: ClipFiles
    plan: ScenePlan

    @property
    def prefix(self) -> Path:
        return self.files.prefix


def _car_box(car, f: int) -> tuple[int, int, int, int]:
    x0, y0, x1, y1 = car_extent(car.box, float(car.lid[f]), float(car.door[f]))
    return x0, y0, x1 - x0, y1 - y0


def annotation_records(plan: ScenePlan):
    """(objects, events, mapping) records of ``plan``."""
    objects: list[ObjectRecord] = []
    events: list[EventRecord] = []
    mapping: list[MappingRecord] = []
    n = plan.n_frames
    car_boxes = {c.car_id: [_car_box(c, f) for f in range(n)] for c in plan.cars}
    for c in plan.cars:
        objects += [ObjectRecord(c.car_id, n, f, car_boxes[c.car_id][f], ObjectType.CAR)
                    for f in range(n)]
    seen = visible_boxes(plan) if plan.spec.visible_boxes else {}
    for p in plan.people:
        boxes = p.boxes
        if p.track_id in seen:  # events keep the figure's box while it is hidden
            boxes = [v if v[2] > 0 else b for v, b in zip(seen[p.track_id], boxes,
                                                          strict=True)]
            visible = [(p.first_frame + i, b) for i, b in enumerate(seen[p.track_id])
                       if b[2] > 0]
        else:
            visible = [(p.first_frame + i, b) for i, b in enumerate(boxes) if b[2] > 0]
        objects += [ObjectRecord(p.track_id, len(visible), f, b, ObjectType.PERSON)
                    for f, b in visible]
        if p.car_id is None:
            continue
        ev, mp = event_records(p.segments, p.track_id, p.car_id, len(mapping),
                               lambda f, p=p, b=boxes: b[f - p.first_frame],
                               lambda f, c=p.car_id: car_boxes[c][f])
        events += ev
        mapping += mp
    objects.sort(key=lambda r: (r.object_id, r.frame))
    return objects, events, mapping


def scene_clip(spec_or_plan: SceneSpec | ScenePlan, name: str = "") -> Clip:
    """The ground truth of a scene as an in-memory `stare.virat.Clip` (the same records
    `write_scene` writes), e.g. for a live generator source that writes no files."""
    plan = spec_or_plan if isinstance(spec_or_plan, ScenePlan) else plan_scene(spec_or_plan)
    return Clip.from_records(*annotation_records(plan), name=name)


def write_scene(prefix: str | Path, spec: SceneSpec,
                progress: Callable[[int], None] | None = None) -> WrittenScene:
    """Render ``spec`` to ``{prefix}.mp4`` (mp4v) and write its annotation files at
    ``prefix`` (the directory must exist). ``progress(n)`` is called after each frame
    with the frames written so far."""
    prefix = Path(prefix)
    plan = plan_scene(spec)
    video = prefix.with_name(prefix.name + ".mp4")
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), float(spec.fps),
                             (spec.width, spec.height))
    if not writer.isOpened():
        raise OSError(f"cannot write the video {video}: OpenCV could not open an mp4v writer "
                      "there (is the directory writable?)")
    try:
        for i, frame in enumerate(render_plan(plan)):
            writer.write(frame)
            if progress is not None:
                progress(i + 1)
    finally:
        writer.release()
    files = write_clip(prefix, *annotation_records(plan))
    return WrittenScene(video, files, plan)
