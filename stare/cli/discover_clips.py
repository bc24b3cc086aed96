"""Segment vectors from video clips for `stare discover --clips` and `stare experiment
discover-parking`: one segment per step of each annotated person, described by the
project's own crop descriptors.

Each clip's video is read once (`stare.evaluation.pixel_features.extract_clip`, the
ground-truth tracks: the annotated persons' boxes, held through gaps), the ePTZ crops of
every person at every step are described (`stare.vision.features.CropFeatures`: HOG,
optical-flow histograms and the signed mean flow), and a step's segment vector is the
mean of its crops' descriptors. Each person is a demonstration; its steps' true symbols
(from the annotations) are kept as ``truth``, which discovery never reads. Steps where
the person is not in view are left out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def clip_segments(clips: str | Path, step_frames: int = 15):
    """The `stare.discovery.segments.Segments` of every clip in ``clips`` (a directory or
    a clip prefix: ``PREFIX.mp4`` beside its VIRAT annotation files)."""
    from stare.discovery.segments import Segments
    from stare.evaluation.pixel_features import PixelSettings, extract_clip
    from stare.loop.base import camera_id_for
    from stare.loop.inputs import load_clips
    from stare.vision.detectors.dataset import clip_video
    from stare.vision.features import FeatureConfig

    settings = PixelSettings(step_frames=step_frames)
    names, vectors, truth = [], [], []
    for clip in load_clips([str(clips)]):
        if clip.files is None:
            raise ValueError(f"clip {clip.name!r} has no files: give a directory of clips")
        features = extract_clip(clip, clip_video(clip.files.prefix), FeatureConfig(),
                                settings, "groundtruth", camera_id=camera_id_for(clip.name))
        per_track: dict[int, list[tuple[int, np.ndarray, str]]] = {}
        for (track, step), d in features.descriptors.items():
            symbol = features.truth.get((track, step))
            if symbol is None or len(d) == 0:
                continue
            per_track.setdefault(track, []).append((step, d.mean(axis=0), symbol))
        for track, rows in sorted(per_track.items()):
            rows.sort(key=lambda r: r[0])
            names.append(f"{clip.name}/{track}")
            vectors.append(np.stack([r[1] for r in rows]).astype(float))
            truth.append(tuple(r[2] for r in rows))
    if not names:
        raise ValueError(f"{clips}: no annotated person in view in any clip")
    dim = vectors[0].shape[1]
    return Segments(names, vectors, truth, tuple(f"d{i}" for i in range(dim)))
