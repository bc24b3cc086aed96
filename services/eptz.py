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
from dataclasses import dataclass

from stare.loop.cropper import Cropper
from stare.schemas import keys
from stare.services.runtime.config import setting
from stare.services.runtime.shell import Service, ServiceConfig, config_or_exit, run_service

log = logging.getLogger("stare.services.eptz")

NAME = "eptz"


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
