"""Segment vectors from video clips for `stare discover --clips` and `stare experiment
discover-parking`: one segment per step of each annotated person.

Each clip's video is read once (`stare.evaluation.pixel_features.extract_clip`, the
ground-truth tracks: the annotated persons' boxes, held through gaps) and the ePTZ crops
of every person at every step are described (`stare.vision.features.CropFeatures`: HOG,
optical-flow histograms and the signed mean flow). Each person is a demonstration; its
steps' true symbols (from the annotations) are kept as ``truth``, which discovery never
reads. Steps where the person is not in view are left out.

``descriptor`` chooses a step's segment vector: ``motion`` (the default;
`stare.discovery.motion.step_motion`: the person's box and its motion relative to the
nearest annotated vehicle, and the crops' change within the step: the 6 of its values in
`stare.discovery.motion.KEPT`, standardised per dimension over all segments) or
``crops`` (the mean of the step's crop descriptors, 401 numbers) or ``statistics``
(`stare.discovery.statistics.step_statistics`: fractions of the step's frames by place
and by motion relative to the nearest vehicle, the box's shape over the frames, the crops'
signed flow per quarter, and the scene beside the person, `stare.discovery.scene`: the
video is read a second time for the optical flow of the vehicle part next to each person;
``groups`` chooses which groups, `stare.discovery.statistics.weighted` scales them). The
vehicles are the clip's annotated cars and vehicles at the end of each step, as a scene
map would give them (the scene groups use each vehicle's median box instead).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

DESCRIPTORS = ("crops", "motion", "statistics")
#: The statistic groups ``statistics`` uses unless told (`stare.discovery.statistics.GROUPS`),
#: chosen on the development clips only (docs/discovery.md).
DEFAULT_GROUPS = ("place", "speed")


def _vehicles(clip, frame_start: int, frame_end: int) -> list:
    from stare.virat.records import ObjectType

    boxes = []
    for kind in (ObjectType.CAR, ObjectType.VEHICLE):
        for track in clip.tracks(kind).values():
            found = track.last_in(frame_start, frame_end)
            if found is not None:
                boxes.append(found[1])
    return boxes


def _motion_rows(clip, features, config) -> dict:
    """(track, step) -> the step's `step_motion` vector, for every described step."""
    from stare.discovery.motion import step_motion

    rows, last = {}, {}
    for msg in features.steps:
        vehicles = _vehicles(clip, msg.frame_start, msg.frame_end)
        for t in msg.tracks:
            key = (t.track_id, msg.step)
            previous = last.get(t.track_id)
            before = previous[1] if previous and previous[0] == msg.step - 1 else None
            last[t.track_id] = (msg.step, t.bbox_xywh_px)
            d = features.descriptors.get(key)
            if d is not None and len(d):
                rows[key] = step_motion(t.bbox_xywh_px, before, vehicles, d, config)
    return rows


def _scene(clip, video, people) -> tuple:
    """The clip's `stare.discovery.scene.SceneMotion` (the video read once more), its
    parked vehicles, frame shape and rate."""
    from stare.discovery.scene import SceneMotion, parked
    from stare.virat.records import ObjectType
    from stare.vision.video import VideoFileSource

    vehicles = parked([*clip.tracks(ObjectType.CAR).values(),
                       *clip.tracks(ObjectType.VEHICLE).values()])
    motion, shape = SceneMotion(people, vehicles), (0, 0)
    with VideoFileSource(video) as source:
        for frame in source:
            motion.add(frame.index, frame.image)
            shape = frame.image.shape[:2]
        fps = source.fps
    return motion, vehicles, shape, fps


def _statistic_rows(clip, features, config, video) -> dict:
    """(track, step) -> the step's `step_statistics` vector, for every described step."""
    from stare.discovery.scene import presence
    from stare.discovery.statistics import LAG, step_statistics
    from stare.virat.records import ObjectType

    people = clip.tracks(ObjectType.PERSON)
    scene, parked_boxes, shape, fps = _scene(clip, video, people)
    rows = {}
    for msg in features.steps:
        vehicles = _vehicles(clip, msg.frame_start, msg.frame_end)
        for t in msg.tracks:
            key = (t.track_id, msg.step)
            d = features.descriptors.get(key)
            track = people.get(t.track_id)
            if d is None or not len(d) or track is None:
                continue
            inside = (track.frames >= msg.frame_start - LAG) & (track.frames < msg.frame_end)
            boxes = track.boxes[inside] if inside.any() else np.array([t.bbox_xywh_px])
            values = [*scene.step(t.track_id, msg.frame_start, msg.frame_end),
                      *presence(track, msg.frame_start, msg.frame_end, parked_boxes,
                                features.n_frames, shape, fps)]
            rows[key] = step_statistics(boxes, vehicles, d, config, values)
    return rows


def clip_segments(clips: str | Path, step_frames: int = 15,
                  descriptor: str = "motion", groups=DEFAULT_GROUPS):
    """The `stare.discovery.segments.Segments` of every clip in ``clips`` (a directory or
    a clip prefix: ``PREFIX.mp4`` beside its VIRAT annotation files), described by
    ``descriptor`` (one of `DESCRIPTORS`, module docstring; ``groups``: the statistic
    groups of ``statistics``)."""
    from stare.discovery.motion import KEPT, MOTION_NAMES, standardise
    from stare.discovery.segments import Segments
    from stare.discovery.statistics import STATISTIC_NAMES, weighted
    from stare.evaluation.pixel_features import PixelSettings, extract_clip
    from stare.loop.base import camera_id_for
    from stare.loop.inputs import load_clips
    from stare.vision.detectors.dataset import clip_video
    from stare.vision.features import FeatureConfig

    if descriptor not in DESCRIPTORS:
        raise ValueError(f"unknown descriptor {descriptor!r}: use one of "
                         f"{', '.join(DESCRIPTORS)}")
    if descriptor == "statistics":
        weighted([], STATISTIC_NAMES, groups)  # a bad group fails before the video is read
    settings, config = PixelSettings(step_frames=step_frames), FeatureConfig()
    names, vectors, truth = [], [], []
    for clip in load_clips([str(clips)]):
        if clip.files is None:
            raise ValueError(f"clip {clip.name!r} has no files: give a directory of clips")
        video = clip_video(clip.files.prefix)
        features = extract_clip(clip, video, config, settings, "groundtruth",
                                camera_id=camera_id_for(clip.name))
        motion = None
        if descriptor == "motion":
            motion = _motion_rows(clip, features, config)
        elif descriptor == "statistics":
            motion = _statistic_rows(clip, features, config, video)
        per_track: dict[int, list[tuple[int, np.ndarray, str]]] = {}
        for (track, step), d in features.descriptors.items():
            symbol = features.truth.get((track, step))
            if symbol is None or len(d) == 0:
                continue
            vector = d.mean(axis=0) if motion is None else motion[(track, step)]
            per_track.setdefault(track, []).append((step, vector, symbol))
        for track, rows in sorted(per_track.items()):
            rows.sort(key=lambda r: r[0])
            names.append(f"{clip.name}/{track}")
            vectors.append(np.stack([r[1] for r in rows]).astype(float))
            truth.append(tuple(r[2] for r in rows))
    if not names:
        raise ValueError(f"{clips}: no annotated person in view in any clip")
    if descriptor == "motion":
        kept = [MOTION_NAMES.index(n) for n in KEPT]
        return Segments(names, standardise([v[:, kept] for v in vectors]), truth, KEPT)
    if descriptor == "statistics":
        scaled, kept_names = weighted(vectors, STATISTIC_NAMES, groups)
        return Segments(names, scaled, truth, kept_names)
    dim = vectors[0].shape[1]
    return Segments(names, vectors, truth, tuple(f"d{i}" for i in range(dim)))
