"""The ePTZ cropper: full-resolution crops of the windows the attention controller chose.

::

    python -m stare.services.eptz [--crop-every 1] [--crop-size 128x128] [--margin 0.15]
        [--std-gain 2.0] [--crop-encoding jpeg|bgr8] [--max-buffer-frames 32] [--connect ...]
    stare service eptz ...

Reads:  ``keys.tracks(camera)`` (`StepTracks`), ``keys.attention(camera)``
        (`AttentionDecision`), ``keys.frames(camera)`` (`Image`, full resolution, from
        `stare.services.ingest`; shared memory or plain).
Writes: ``keys.crops(camera, track)`` (`Image` with ``track_id``, ``region_xywh_px`` =
        the window in full-res px, ``zoom`` = output px per full-res px, resized with its
        aspect kept and padded to ``--crop-size``), for the chosen tracks only.

Every track of ``StepTracks(t)`` gets a window (`stare.vision.windows.propose_window`: its box
plus a margin growing with the Kalman position std). The step's box is where the person
is at its end, but the frames cut lie before that: a frame's window is centred on the box
interpolated between the track's previous step and this one (a person walking across the
step stays centred), or on the step's box for a new track. Once both ``StepTracks(t)`` and the
decision for ``t`` are in, the frames of step ``t`` (``[frame_start, frame_end)``, every
``--crop-every``-th by index) are cut for each chosen track; frames of the step that
arrive later are cut on arrival. Only frames that may be cropped are kept, at most
``--max-buffer-frames`` (oldest evicted, counted), and frames of handled steps are
dropped, so unchosen windows cost nothing beyond their proposal.

Stats (``ServiceStats.extra``): ``crops``, ``windows``, ``crop_bytes_per_s`` (crop payloads
sent), ``all_tracks_bytes_per_s`` (had every track's window been cropped, estimated from
the mean crop size), ``full_frame_bytes_per_s`` (the raw full frames the crops were cut
from), and the ratios ``bytes_vs_all_tracks``, ``bytes_vs_full_frame``; per second of
the service's uptime since its first frame. Counters: ``frames_in``, ``frames_late``
(their step was handled and is gone), ``frames_evicted``, ``frames_unusable`` (pixels
that do not decode), ``chosen_unknown`` (a decision names a track its step lacks).

How many frames a chosen track gets per step is set by the ingest's ``--frames-every``
(only those frames are sent at full resolution) and thinned further by ``--crop-every``.
"""

from __future__ import annotations

import logging
import re
import sys
import time
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from stare.schemas import keys
from stare.schemas.messages import AttentionDecision, Image, StepTracks
from stare.services.runtime.config import setting
from stare.services.runtime.shell import Service, ServiceConfig, config_or_exit, run_service

log = logging.getLogger("stare.services.eptz")

NAME = "eptz"
#: Steps of tracks/decisions kept while waiting for their other half.
_KEEP = 64
#: Handled steps whose late frames are still cut on arrival.
_ACTIVE = 4


@dataclass(frozen=True, kw_only=True)
class EptzConfig(ServiceConfig):
    crop_every: int = setting(1, "crop every k-th frame of a step (frame index % k == 0)",
                              min=1, max=100_000)
    crop_size: str = setting("128x128", "detector input size WxH", pattern=r"[1-9][0-9]{0,4}x"
                             r"[1-9][0-9]{0,4}")
    margin: float = setting(0.15, "window margin per side, fraction of the box", min=0.0,
                            max=10.0)
    std_gain: float = setting(2.0, "window margin per side, in position stds", min=0.0,
                              max=100.0)
    crop_encoding: str = setting("jpeg", "crop pixels", choices=("jpeg", "bgr8"))
    crop_quality: int = setting(90, "crop JPEG quality", min=1, max=100)
    max_buffer_frames: int = setting(32, "full frames kept while waiting for a decision",
                                     min=1, max=10_000)
    frame_queue: int = setting(8, "queue length of the frame subscription (oldest dropped)",
                               min=1, max=10_000)

    @property
    def out_size_wh(self) -> tuple[int, int]:
        w, h = re.fullmatch(r"(\d+)x(\d+)", self.crop_size).groups()  # type: ignore[union-attr]
        return int(w), int(h)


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
    """The service's state; ``publish(key, msg)`` and ``count(name, n)`` come from the
    service (tests drive it directly)."""

    def __init__(self, config: EptzConfig, publish, count) -> None:
        self.config = config
        self.out_size = config.out_size_wh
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
            log.info("%s: step 0 again: a new stream", NAME)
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
        from stare.vision.windows import propose_window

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
        end, box = step.frame_end - 1, track.bbox_xywh_px
        before = step.previous.get(track.track_id)
        if frame_index is None or before is None or before[0] >= end:
            return box
        a = min(1.0, max(0.0, (frame_index - before[0]) / (end - before[0])))
        return tuple(p + a * (c - p) for p, c in zip(before[1], box, strict=True))

    def _crop_frame(self, step: _Step, frame: Image, image: np.ndarray) -> None:
        from stare.vision.windows import crop_window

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


def setup(svc: Service) -> None:
    from stare.services.ingest import shm_enabled

    config: EptzConfig = svc.config  # type: ignore[assignment]
    cropper = Cropper(config, svc.publish, svc.count)
    shown: dict[str, float] = {}

    def update_rates() -> None:  # extra counters are additive: add the change
        for name, value in cropper.rates().items():
            svc.count(name, value - shown.get(name, 0.0))
            shown[name] = value

    svc.subscribe(keys.tracks(config.camera), cropper.on_tracks)
    svc.subscribe(keys.attention(config.camera), cropper.on_decision)
    svc.subscribe(keys.frames(config.camera), cropper.on_frame, queue_size=config.frame_queue)
    svc.every(min(1.0, config.stats_interval / 2), update_rates)
    if not shm_enabled(config):
        log.warning("%s: shared memory is off in %s: frames arrive as copies", NAME,
                    config.zenoh_config)
    log.info("%s: crops %s every %d frame(s), margin %g + %g std", NAME, config.crop_size,
             config.crop_every, config.margin, config.std_gain)


def main(config: EptzConfig) -> int:
    from stare.services.annotations import with_instance

    return run_service(NAME, with_instance(config, NAME), setup)


if __name__ == "__main__":
    sys.exit(main(config_or_exit(EptzConfig, prog="python -m stare.services.eptz")))
