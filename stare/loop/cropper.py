"""The ePTZ cropper: full-resolution crops of the windows the attention controller chose.

What `stare.services.eptz` runs (its docstring has the behaviour and the counters): every
track of a step gets a window; once the step's tracks and decision are in, the frames of
the step are cut for the chosen tracks and handed to ``publish``.
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from stare.schemas import keys
from stare.schemas.messages import AttentionDecision, Image, StepTracks
from stare.vision.windows import crop_window, interpolated_box, propose_window

__all__ = ["Cropper"]

log = logging.getLogger("stare.loop.cropper")

#: Steps of tracks/decisions kept while waiting for their other half.
_KEEP = 64
#: Handled steps whose late frames are still cut on arrival.
_ACTIVE = 4


@dataclass
class _Step:
    """A handled step: its frames and the window of each chosen track, per frame size."""

    frame_start: int
    frame_end: int
    n_tracks: int
    chosen: list  # TrackBox of the chosen tracks
    previous: dict  # track id -> (frame index, box) in the previous step
    windows: dict  # (frame size, track id, frame index) -> Window


class Cropper:
    """The ePTZ cropper's state (behaviour: the `stare.services.eptz` docstring).

    ``settings`` has the eptz service's fields (`stare.services.eptz.EptzConfig`):
    ``camera``, ``crop_every``, ``out_size_wh``, ``margin``, ``std_gain``,
    ``crop_encoding``, ``crop_quality`` and ``max_buffer_frames``. ``publish(key, msg)``
    sends a crop and ``count(name, n=1)`` adds to a counter (the service's; tests pass
    their own)."""

    def __init__(self, settings, publish, count) -> None:
        self.config = settings
        self.out_size = settings.out_size_wh
        self.publish = publish
        self.count = count
        self.tracks: dict[int, StepTracks] = {}
        self.decisions: dict[int, AttentionDecision] = {}
        self.frames: OrderedDict[int, tuple[Image, np.ndarray]] = OrderedDict()
        self.active: OrderedDict[int, _Step] = OrderedDict()
        self.frame_size: tuple[int, int] | None = None
        self.first_frame_at: float | None = None
        self.bytes_sent = 0
        self.bytes_full = 0
        self.crops = 0
        self.track_frames = 0  # (track, frame) pairs of every window, chosen or not
        self.last_boxes: dict[int, tuple[int, tuple]] = {}  # track id -> (frame, box)

    # --- inputs -------------------------------------------------------------------------

    def on_tracks(self, msg: StepTracks) -> None:
        if msg.step == 0 and (self.active or any(s > 0 for s in self.tracks)):
            log.info("eptz: step 0 again: a new stream")
            self.tracks.clear()
            self.decisions.clear()
            self.frames.clear()
            self.active.clear()
            self.last_boxes.clear()
        self.tracks[msg.step] = msg
        self._forget(self.tracks, msg.step)
        self._try(msg.step)

    def on_decision(self, msg: AttentionDecision) -> None:
        self.decisions[msg.step] = msg
        self._forget(self.decisions, msg.step)
        self._try(msg.step)

    def on_frame(self, msg: Image) -> None:
        self.count("frames_in")
        if self.first_frame_at is None:
            self.first_frame_at = time.monotonic()
        if msg.frame_index % self.config.crop_every:
            return
        image = self._pixels(msg)
        if image is None:
            return
        self.frame_size = (image.shape[1], image.shape[0])
        for step in self.active.values():
            if step.frame_start <= msg.frame_index < step.frame_end:
                self._crop_frame(step, msg, image)
                return
        if self.active and msg.frame_index < next(reversed(self.active.values())).frame_end:
            self.count("frames_late")  # its step is handled and gone
            return
        self.frames[msg.frame_index] = (msg, image)
        while len(self.frames) > self.config.max_buffer_frames:
            self.frames.popitem(last=False)
            self.count("frames_evicted")

    def _pixels(self, msg: Image) -> np.ndarray | None:
        if msg.encoding == "bgr8":
            return np.frombuffer(msg.data, np.uint8).reshape(msg.height_px, msg.width_px, 3)
        if msg.encoding in ("jpeg", "png"):
            import cv2

            image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
            if image is not None:
                return image
        self.count("frames_unusable")
        return None

    # --- steps --------------------------------------------------------------------------

    @staticmethod
    def _forget(table: dict, step: int) -> None:
        for old in [s for s in table if s < step - _KEEP]:
            del table[old]

    def _try(self, step: int) -> None:
        if step not in self.tracks or step not in self.decisions or step in self.active:
            return
        tracks, decision = self.tracks.pop(step), self.decisions.pop(step)
        by_id = {t.track_id: t for t in tracks.tracks}
        chosen = [by_id[i] for i in decision.chosen_track_ids if i in by_id]
        if len(chosen) < len(decision.chosen_track_ids):
            self.count("chosen_unknown", len(decision.chosen_track_ids) - len(chosen))
        entry = _Step(tracks.frame_start, tracks.frame_end, len(tracks.tracks), chosen,
                      {t.track_id: self.last_boxes[t.track_id] for t in chosen
                       if t.track_id in self.last_boxes}, {})
        for track in tracks.tracks:
            self.last_boxes[track.track_id] = (tracks.frame_end - 1, track.bbox_xywh_px)
        for ended in tracks.ended_track_ids:
            self.last_boxes.pop(ended, None)
        self.active[step] = entry
        while len(self.active) > _ACTIVE:
            self.active.popitem(last=False)
        if self.frame_size is not None:  # every track's window, chosen or not
            for track in tracks.tracks:
                self._window(entry, track, self.frame_size)
            self.count("windows", len(tracks.tracks))
        for index in [i for i in self.frames if i < tracks.frame_end]:
            msg, image = self.frames.pop(index)
            if index >= tracks.frame_start:
                self._crop_frame(entry, msg, image)
        self.count("steps")

    def _window(self, step: _Step, track, size: tuple[int, int], frame_index: int | None = None):
        key = (size, track.track_id, frame_index)
        window = step.windows.get(key)
        if window is None:
            window = step.windows[key] = propose_window(
                self._box_at(step, track, frame_index), track.position_std_px, size,
                self.out_size, margin=self.config.margin, std_gain=self.config.std_gain)
        return window

    @staticmethod
    def _box_at(step: _Step, track, frame_index: int | None) -> tuple:
        """The track's box at ``frame_index``: interpolated from its previous step's."""
        if frame_index is None:
            return track.bbox_xywh_px
        return interpolated_box(step.frame_end - 1, track.bbox_xywh_px,
                                step.previous.get(track.track_id), frame_index)

    def _crop_frame(self, step: _Step, frame: Image, image: np.ndarray) -> None:
        self.bytes_full += image.nbytes
        self.track_frames += step.n_tracks
        size = (image.shape[1], image.shape[0])
        for track in step.chosen:
            window = self._window(step, track, size, frame.frame_index)
            pixels = crop_window(image, window, self.out_size)
            data = self._encode(pixels)
            self.publish(keys.crops(self.config.camera, track.track_id), Image(
                camera_id=self.config.camera, step=frame.step, t_ns=time.time_ns(),
                frame_index=frame.frame_index, region_xywh_px=tuple(map(float, window.xywh)),
                width_px=self.out_size[0], height_px=self.out_size[1],
                encoding=self.config.crop_encoding, data=data, track_id=track.track_id,
                zoom=window.zoom))
            self.bytes_sent += len(data)
            self.crops += 1

    def _encode(self, pixels: np.ndarray) -> bytes:
        if self.config.crop_encoding == "bgr8":
            return pixels.tobytes()
        import cv2

        ok, jpeg = cv2.imencode(".jpg", pixels, [cv2.IMWRITE_JPEG_QUALITY,
                                                 self.config.crop_quality])
        if not ok:
            raise ValueError("JPEG encoding of a crop failed")
        return jpeg.tobytes()

    # --- stats --------------------------------------------------------------------------

    def rates(self) -> dict[str, float]:
        """Bytes per second sent, had every track been cropped, and of the full frames."""
        elapsed = max(1e-9, time.monotonic() - (self.first_frame_at or time.monotonic()))
        mean_crop = self.bytes_sent / self.crops if self.crops else 0.0
        all_tracks = mean_crop * self.track_frames
        out = {
            "crop_bytes_per_s": self.bytes_sent / elapsed,
            "all_tracks_bytes_per_s": all_tracks / elapsed,
            "full_frame_bytes_per_s": self.bytes_full / elapsed,
            "bytes_vs_all_tracks": self.bytes_sent / all_tracks if all_tracks else 0.0,
            "bytes_vs_full_frame": self.bytes_sent / self.bytes_full if self.bytes_full else 0.0,
            "crops": float(self.crops),
            "frames_buffered": float(len(self.frames)),
        }
        return out
