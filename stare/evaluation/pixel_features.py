"""Frames to per-step tracks, ePTZ crops and cached crop descriptors, for `stare.evaluation.pixels`.

`extract_clip` reads a clip's video once (OpenCV) and returns a `ClipFeatures`: the
``StepTracks`` of every step, each track's activity label, and for every (track, step) the
descriptors (`stare.vision.features.CropFeatures`) of the crops the ePTZ service would cut for
that track if the attention controller chose it. Nothing here depends on the policy, so
the policies share one extraction.

Tracks. ``groundtruth``: the clip's persons exactly as the annotation source plays them
(`stare.loop.handlers.AnnotationSourceHandler`: a box per step, held through gaps).
``live``: `stare.vision.tracking.LiveTracker` on a preview of each frame (every
``preview_every``-th of a step, from its first, as the ingest sends them) shrunk by
``preview_scale`` (area averaging, then a JPEG round trip at ``preview_quality`` as the
ingest publishes it), grouped into steps by the tracker service's own
`stare.loop.steps.StepAssembler`. Each live track takes the activity of the annotated
person it overlaps most: the person with the largest sum of per-step IoU over the track's
steps, if the mean IoU over the track's steps reaches ``match_iou``; otherwise the track
is *unmatched* and labelled ``other`` (a blob on a car door is not a person doing an
activity; scoring it as ``other`` charges the policies for attending it, as it would be
charged live).

Crops, as `stare.loop.cropper.Cropper` cuts them: every ``crop_every``-th frame of the step
(frame index % crop_every == 0); the window (`stare.vision.windows.propose_window` with the
track's ``position_std_px``, ``margin``, ``std_gain``) is centred on the box interpolated
from the track's box at the end of the previous step to this step's box (a new track:
this step's box); `stare.vision.windows.crop_window` cuts it to ``crop_size``; with
``crop_quality`` set (default 90, the eptz service's JPEG crops; None for its ``bgr8``)
the crop goes through the JPEG round trip the detector service's input went through.

Descriptors are computed with one `CropFeatures` per track running over all its crops, so
the first crop of a step carries the optical flow from the last crop of the step before.
The detector service only has that previous crop if it observed the track in that step;
`descriptors_for` removes the flow of the first crop otherwise, which gives exactly the
descriptors the service would compute for any observation pattern. CPU seconds
(``time.process_time``) of feature extraction and of cropping are kept per (track, step).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stare.virat import Clip
from stare.vision.features import CropFeatures, FeatureConfig
from stare.vision.tracking.config import MAX_MISSES, MIN_HITS

__all__ = ["ClipFeatures", "PixelSettings", "TRACKS", "descriptors_for", "extract_clip"]

TRACKS = ("groundtruth", "live")


@dataclass(frozen=True)
class PixelSettings:
    """How frames become tracks and crops (the pipeline's ingest, tracker and eptz
    settings; see `stare.services.pipeline.pixel_settings`)."""

    step_frames: int = 15
    crop_size: tuple[int, int] = (128, 128)
    margin: float = 0.15
    std_gain: float = 2.0
    crop_every: int = 1
    crop_quality: int | None = 90
    preview_scale: float = 0.5
    preview_quality: int | None = 80
    preview_every: int = 1
    min_hits: int = MIN_HITS
    max_misses: int = MAX_MISSES
    person_model: str = ""
    match_iou: float = 0.25

    def __post_init__(self) -> None:
        for name in ("step_frames", "crop_every", "min_hits", "preview_every"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        if not 0 < self.preview_scale <= 1:
            raise ValueError(f"preview_scale must be in (0, 1], got {self.preview_scale!r}")
        if not 0 <= self.match_iou <= 1:
            raise ValueError(f"match_iou must be in [0, 1], got {self.match_iou!r}")

    def as_dict(self) -> dict:
        return {"step_frames": self.step_frames, "crop_size": list(self.crop_size),
                "margin": self.margin, "std_gain": self.std_gain, "crop_every": self.crop_every,
                "crop_quality": self.crop_quality,
                "preview_scale": self.preview_scale, "preview_quality": self.preview_quality,
                "preview_every": self.preview_every, "min_hits": self.min_hits,
                "max_misses": self.max_misses, "person_model": self.person_model,
                "match_iou": self.match_iou}


@dataclass
class ClipFeatures:
    """One clip's tracks and cached crop descriptors (see the module docstring).

    ``descriptors[(track, step)]``: ``(n_crops, descriptor_size)`` float32;
    ``first_flow[(track, step)]``: whether its first crop has flow from the previous
    step's last crop; ``feature_cpu_s`` / ``crop_cpu_s``: CPU seconds of those crops;
    ``truth[(track, step)]``: the true terminal (None: unmatched live track or its person
    not in view); ``matched``: live track -> annotated person (None if unmatched).
    """

    name: str
    tracks_mode: str
    steps: list = field(default_factory=list)  # stare.schemas.messages.StepTracks
    activities: dict[int, str] = field(default_factory=dict)
    descriptors: dict[tuple[int, int], np.ndarray] = field(default_factory=dict)
    first_flow: dict[tuple[int, int], bool] = field(default_factory=dict)
    feature_cpu_s: dict[tuple[int, int], float] = field(default_factory=dict)
    crop_cpu_s: dict[tuple[int, int], float] = field(default_factory=dict)
    truth: dict[tuple[int, int], str | None] = field(default_factory=dict)
    matched: dict[int, int | None] = field(default_factory=dict)
    n_frames: int = 0
    n_people: int = 0

    @property
    def n_steps(self) -> int:
        return len(self.steps)

    def summary(self) -> dict:
        counts = [len(s.tracks) for s in self.steps]
        busy = [c for c in counts if c]
        labels: dict[str, int] = {}
        for a in self.activities.values():
            labels[a] = labels.get(a, 0) + 1
        out = {"name": self.name, "n_steps": self.n_steps, "n_tracks": len(self.activities),
               "track_steps": int(sum(counts)), "people_at_once_max": max(busy, default=0),
               "people_at_once_min": min(busy, default=0),
               "activities": dict(sorted(labels.items())), "n_frames": self.n_frames,
               "n_people": self.n_people, "tracks": self.tracks_mode}
        if self.tracks_mode == "live":
            matched = [p for p in self.matched.values() if p is not None]
            out["matched_tracks"] = len(matched)
            out["unmatched_tracks"] = len(self.matched) - len(matched)
            out["people_matched"] = len(set(matched))
            out["matches"] = {str(t): p for t, p in sorted(self.matched.items())}
        return out


def descriptors_for(cf: ClipFeatures, track_id: int, step: int,
                    previous_observed: bool, config: FeatureConfig) -> np.ndarray:
    """The descriptors the detector service computes for (track, step), given whether it
    observed the track in the step before (else the first crop has no flow)."""
    d = cf.descriptors[(track_id, step)]
    if previous_observed or not cf.first_flow.get((track_id, step), False):
        return d
    d = d.copy()
    d[0, config.hog_size:] = 0.0  # flow parts (histograms, signed means) and their flag
    return d


# --------------------------------------------------------------------------- live steps


def _jpeg(image: np.ndarray, quality: int) -> np.ndarray:
    import cv2

    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.imdecode(data, cv2.IMREAD_COLOR) if ok else image


# --------------------------------------------------------------------------- cropping


class _Cropper:
    """Windows, crops and descriptors of every track of each step (policy-independent)."""

    def __init__(self, cf: ClipFeatures, features: FeatureConfig, settings: PixelSettings):
        self.cf, self.features, self.settings = cf, features, settings
        self.last_boxes: dict[int, tuple[int, tuple]] = {}
        self.crops: dict[int, CropFeatures] = {}
        self.last_crop_step: dict[int, int] = {}

    def step(self, msg, frames: Mapping[int, np.ndarray]) -> None:
        from stare.vision.windows import crop_window, interpolated_box, propose_window

        s = self.settings
        previous = {t.track_id: self.last_boxes[t.track_id] for t in msg.tracks
                    if t.track_id in self.last_boxes}
        for track in msg.tracks:
            self.last_boxes[track.track_id] = (msg.frame_end - 1, track.bbox_xywh_px)
        for ended in msg.ended_track_ids:
            self.last_boxes.pop(ended, None)
            self.crops.pop(ended, None)
        indices = [i for i in range(msg.frame_start, msg.frame_end)
                   if i % s.crop_every == 0 and i in frames]
        if not indices:
            return
        for track in msg.tracks:
            key = (track.track_id, msg.step)
            features = self.crops.setdefault(track.track_id, CropFeatures(self.features))
            # Timed per (track, step), not per crop: under load each clock read is a
            # chance to be descheduled, which costs wall time (not CPU time).
            started = time.process_time()
            crops = []
            for index in indices:
                image = frames[index]
                box = interpolated_box(msg.frame_end - 1, track.bbox_xywh_px,
                                       previous.get(track.track_id), index)
                window = propose_window(box, track.position_std_px,
                                        (image.shape[1], image.shape[0]), s.crop_size,
                                        margin=s.margin, std_gain=s.std_gain)
                crop = crop_window(image, window, s.crop_size)
                crops.append(crop if s.crop_quality is None else _jpeg(crop, s.crop_quality))
            middle = time.process_time()
            d = np.stack([features.update(crop, index) for crop, index in zip(
                crops, indices, strict=True)])
            feature_cpu, crop_cpu = time.process_time() - middle, middle - started
            self.cf.descriptors[key] = d
            self.cf.first_flow[key] = bool(
                d[0, -1] > 0 and self.last_crop_step.get(track.track_id) == msg.step - 1)
            self.cf.feature_cpu_s[key] = feature_cpu
            self.cf.crop_cpu_s[key] = crop_cpu
            self.last_crop_step[track.track_id] = msg.step


# --------------------------------------------------------------------------- matching


def _iou(a: tuple, b: tuple) -> float:
    ax, ay, aw, ah = a
    bx, by, bw, bh = b
    iw = min(ax + aw, bx + bw) - max(ax, bx)
    ih = min(ay + ah, by + bh) - max(ay, by)
    if iw <= 0 or ih <= 0:
        return 0.0
    inter = iw * ih
    union = aw * ah + bw * bh - inter
    return float(inter / union) if union > 0 else 0.0


def _match_live(cf: ClipFeatures, source, settings: PixelSettings) -> None:
    """Each live track's person, activity and per-step true symbols (module docstring)."""
    overlap: dict[int, dict[int, float]] = {}
    n_steps: dict[int, int] = {}
    for msg in cf.steps:
        truth = (source.step_message(msg.step).tracks if msg.step < source.n_steps else [])
        for t in msg.tracks:
            n_steps[t.track_id] = n_steps.get(t.track_id, 0) + 1
            row = overlap.setdefault(t.track_id, {})
            for p in truth:
                v = _iou(t.bbox_xywh_px, p.bbox_xywh_px)
                if v > 0:
                    row[p.track_id] = row.get(p.track_id, 0.0) + v
    for track_id in sorted(n_steps):
        row = overlap.get(track_id, {})
        best = max(sorted(row), key=lambda p: row[p], default=None)
        if best is not None and row[best] / n_steps[track_id] < settings.match_iou:
            best = None
        cf.matched[track_id] = best
        cf.activities[track_id] = "other" if best is None else source.activities[best]
    for msg in cf.steps:
        live = set(source.live_at(msg.step)) if msg.step < source.n_steps else set()
        for t in msg.tracks:
            person = cf.matched[t.track_id]
            cf.truth[(t.track_id, msg.step)] = (source.truth_symbol(person, msg.step)
                                                if person in live else None)


# --------------------------------------------------------------------------- one clip


def extract_clip(clip: Clip, video: str | Path, features: FeatureConfig,
                 settings: PixelSettings, tracks: str = "groundtruth", *,
                 camera_id: str = "camera",
                 progress: Callable[[int], None] | None = None) -> ClipFeatures:
    """Read ``video`` once and build the clip's `ClipFeatures` (module docstring).
    ValueError naming the video when OpenCV cannot open it or reads no frame."""
    import cv2

    from stare.loop.handlers import AnnotationSourceHandler
    from stare.vision.previews import preview_of, previewed

    if tracks not in TRACKS:
        raise ValueError(f"tracks must be one of {', '.join(TRACKS)}, got {tracks!r}")
    source = AnnotationSourceHandler(clip, camera_id, settings.step_frames, clock=lambda: 0)
    cf = ClipFeatures(clip.name, tracks, n_people=len(source.spans))
    cropper = _Cropper(cf, features, settings)
    assembler = None
    if tracks == "live":
        from stare.loop.steps import StepAssembler
        from stare.vision.tracking import LiveTracker, LiveTrackerConfig

        assembler = StepAssembler(LiveTracker(LiveTrackerConfig.with_person_model(
            settings.person_model, preview_scale=settings.preview_scale,
            min_hits=settings.min_hits, max_misses=settings.max_misses)), camera_id,
            settings.step_frames, live=True, clock=lambda: 0)
    gt_steps = list(source.steps()) if assembler is None else []
    sf = settings.step_frames
    capture = cv2.VideoCapture(str(video))
    if not capture.isOpened():
        raise ValueError(f"{video}: OpenCV cannot open this video")
    buffered: dict[int, np.ndarray] = {}
    step = 0

    def finish(msgs) -> None:
        for msg in msgs:
            cf.steps.append(msg)
            cropper.step(msg, buffered)
            for i in [i for i in buffered if i < msg.frame_end]:
                del buffered[i]

    index = 0
    try:
        while True:
            if assembler is None and index >= source.n_steps * sf:
                break  # frames past the annotated steps are not played
            ok, frame = capture.read()
            if not ok:
                break
            if index // sf != step:
                if assembler is None:
                    finish(gt_steps[step:index // sf])
                step = index // sf
            # Only the frames the ingest previews (--preview-every, from each step's first).
            if assembler is not None and previewed(index, sf, settings.preview_every):
                small, scale = preview_of(frame, settings.preview_scale,
                                          settings.preview_quality)
                finish(assembler.add_frame(small, index, scale))
            if index % settings.crop_every == 0:
                buffered[index] = frame
            index += 1
            if progress is not None:
                progress(1)
    finally:
        capture.release()
    if index == 0:
        raise ValueError(f"{video}: no frame could be read (not a video, or damaged)")
    cf.n_frames = index
    if assembler is None:
        finish(gt_steps[len(cf.steps):])  # steps past the video's end have no crops
        cf.activities = dict(source.activities)
        for msg in cf.steps:
            for t in msg.tracks:
                cf.truth[(t.track_id, msg.step)] = source.truth_symbol(t.track_id, msg.step)
    else:
        finish(assembler.end(index))
        _match_live(cf, source, settings)
    return cf
