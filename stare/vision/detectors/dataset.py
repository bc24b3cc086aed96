"""Training samples from annotated clips: each person's ePTZ crops, per step, with labels.

A clip is a VIRAT annotation prefix (`stare.virat.load_clip`) with its video next
to it (``PREFIX.mp4``, the files `stare synth` writes). Every frame of the video is
read once; for every person annotated in that frame the window is proposed and
cut exactly as the ePTZ service does (`stare.vision.windows.propose_window` on the
annotated box with ``position_std_px``, then `stare.vision.windows.crop_window` to
``out_size_wh``), and described by `stare.vision.features.CropFeatures` (one per person,
so the flow is between consecutive crops of the same window). Crops are grouped by
step (``step_frames`` frames); a step's label is the person's true symbol for it
(`stare.virat.Clip.symbol_in`).
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stare.vision.features import CropFeatures, FeatureConfig

__all__ = ["TrackSteps", "clip_video", "read_clip_steps", "step_windows"]

VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv")


@dataclass
class TrackSteps:
    """One person of one clip: its observed steps in order, their labels (indices into
    the terminals) and the crop descriptors of each step."""

    clip: str
    track_id: int
    steps: list[int] = field(default_factory=list)
    labels: list[int] = field(default_factory=list)
    descriptors: list[np.ndarray] = field(default_factory=list)


def clip_video(prefix: str | os.PathLike) -> Path:
    """The video file of the clip with this annotation prefix; FileNotFoundError naming
    the paths tried."""
    prefix = Path(prefix)
    tried = [prefix.with_name(prefix.name + s) for s in VIDEO_SUFFIXES]
    for path in tried:
        if path.is_file():
            return path
    raise FileNotFoundError(f"no video for clip {prefix}: tried {', '.join(map(str, tried))}")


def read_clip_steps(prefix: str | os.PathLike, features: FeatureConfig,
                    terminals: Sequence[str], *, step_frames: int = 15,
                    position_std_px: float = 0.0, out_size_wh: tuple[int, int] = (128, 128),
                    progress: Callable[[int], None] | None = None) -> list[TrackSteps]:
    """The `TrackSteps` of every person of one clip (see the module docstring).
    ``progress(n)`` is called with the number of frames read since the last call."""
    import cv2

    from stare.virat import load_clip
    from stare.vision.windows import crop_window, propose_window

    clip = load_clip(prefix)
    video = clip_video(clip.files.prefix if clip.files else prefix)
    index = {t: i for i, t in enumerate(terminals)}
    persons = clip.person_tracks()
    cap = cv2.VideoCapture(str(video))
    if not cap.isOpened():
        raise ValueError(f"{video}: OpenCV cannot open this video")
    tracks: dict[int, TrackSteps] = {}
    crops: dict[int, CropFeatures] = {}
    try:
        frame_index = 0
        while True:
            ok, frame = cap.read()
            if not ok:
                break
            size = (frame.shape[1], frame.shape[0])
            step = frame_index // step_frames
            for track_id, track in persons.items():
                box = track.box_at(frame_index)
                if box is None or box[2] < 1 or box[3] < 1:
                    continue
                window = propose_window(box, position_std_px, size, out_size_wh)
                crop = crop_window(frame, window, out_size_wh)
                desc = crops.setdefault(track_id, CropFeatures(features)).update(crop,
                                                                                 frame_index)
                ts = tracks.setdefault(track_id, TrackSteps(clip.name, track_id))
                if not ts.steps or ts.steps[-1] != step:
                    symbol, _ = clip.symbol_in(track_id, step * step_frames,
                                               (step + 1) * step_frames)
                    if symbol not in index:
                        raise ValueError(f"{clip.name}: symbol {symbol!r} of person {track_id} "
                                         f"is not one of the terminals {list(terminals)}")
                    ts.steps.append(step)
                    ts.labels.append(index[symbol])
                    ts.descriptors.append(np.empty((0, features.descriptor_size),
                                                   dtype=np.float32))
                ts.descriptors[-1] = np.vstack([ts.descriptors[-1], desc[None, :]])
            frame_index += 1
            if progress is not None:
                progress(1)
    finally:
        cap.release()
    if frame_index == 0:
        raise ValueError(f"{video}: no frames could be read")
    return [tracks[t] for t in sorted(tracks)]


def step_windows(tracks: Sequence[TrackSteps], window_steps: int
                 ) -> tuple[list[list[np.ndarray]], np.ndarray]:
    """For every observed step of every track: the descriptors of it and the
    ``window_steps - 1`` steps before it (the detector's input), and its label."""
    windows, labels = [], []
    for ts in tracks:
        for i in range(len(ts.steps)):
            windows.append(ts.descriptors[max(0, i - window_steps + 1):i + 1])
            labels.append(ts.labels[i])
    return windows, np.asarray(labels, dtype=np.int64)
