"""The tracker: turns the ingest's preview frames into one ``StepTracks`` per step.

::

    python -m stare.services.tracker [--tracking live|groundtruth] [--annotations PREFIX]
        [--step-frames 15] [--lockstep | --no-lockstep] [--parser-shards 1] [--opencv-threads 1]
        [--wait-for attention --wait-for parser] [--connect ...]
    stare service tracker ...

Reads:  ``keys.preview(camera)`` (`Image`: JPEG/PNG or raw pixels of the whole view,
        ``region_xywh_px`` = the full frame in full-resolution px; ``final=True`` marks
        the end of the stream); ``keys.beliefs_done(camera)`` (`BeliefsDone`, lockstep);
        the liveliness tokens ``keys.liveliness_all(service)`` of ``--wait-for``.
Writes: ``keys.tracks(camera)`` (`StepTracks`, one per step, boxes in full-resolution px
        with ``position_std_px``, ``ended_track_ids``, ``final=True`` on the last).

``--tracking live``: each preview is decoded (``cv2.imdecode``) and handed to
`stare.vision.tracking.LiveTracker` with scale ``width_px / region width``; its detections are
the people the ``--person-model`` finds in the foreground blobs (default: the model
shipped in ``models/person-windows``; ``none``: the blobs' boxes). ``--tracking
groundtruth``: the persons of ``--annotations`` (`stare.vision.tracking.GroundTruthTracker`) at
each preview's frame index, so a replay or evaluation gets the truth aligned to the
ingest's frames; the pixels are not decoded.

Steps follow the frame index, as the ingest numbers them: step ``s`` covers frames
``[s * step_frames, (s + 1) * step_frames)``. A step is complete when a frame of a later
step or the end marker arrives (so the last step can carry ``final``); steps without any
frame (all dropped) are still published, with the tracks as they were. A track is in every step
from the one where it was first reported to the one before it appears in
``ended_track_ids``; an id never comes back.

Lockstep (default), as ``stare.services.annotations``: step ``t + 1`` is published once every
parser shard's ``BeliefsDone(t)`` is in, or ``--step-timeout`` s after step ``t``; frames
keep being tracked meanwhile and finished steps wait in order. Before step 0 the tracker
waits (up to ``--start-timeout`` s) for the ``--wait-for`` services. ``--no-lockstep``:
each step is published as soon as it is complete. After the final step (and its
``BeliefsDone`` in lockstep) the service exits 0.

A preview that does not decode, has the wrong size, or comes out of order is counted
(``bad_images``, ``stale_frames``) and dropped.
"""

from __future__ import annotations

import collections
import logging
import sys
import time
from dataclasses import dataclass

import numpy as np

from stare.loop.steps import StepAssembler
from stare.schemas import keys
from stare.schemas.messages import BeliefsDone, Image, StepTracks
from stare.services.runtime.config import setting
from stare.services.runtime.shell import (
    Service,
    ServiceConfig,
    config_or_exit,
    run_program,
)
from stare.vision.tracking.config import MAX_MISSES, MIN_HITS

log = logging.getLogger("stare.services.tracker")

NAME = "tracker"
_RAW = {"bgr8": 3, "rgb8": 3, "mono8": 1}


@dataclass(frozen=True, kw_only=True)
class TrackerConfig(ServiceConfig):
    # Not `mode`: that is the Zenoh session mode of every service.
    tracking: str = setting("live", "live (blobs + Kalman on the preview) or groundtruth",
                            choices=("live", "groundtruth"))
    annotations: str | None = setting(
        None, "groundtruth mode: the VIRAT clip prefix (or directory, see --clip-index)")
    clip_index: int = setting(0, "which clip of the --annotations directory (sorted)", min=0)
    step_frames: int = setting(15, "video frames per step (as the ingest's)", min=1,
                               max=100_000)
    lockstep: bool = setting(True, "publish step t + 1 only after every parser shard's "
                                   "BeliefsDone(t) (--no-lockstep: as soon as complete)")
    parser_shards: int = setting(1, "number of parser shards to wait for", min=1, max=1024)
    step_timeout: float = setting(
        10.0, "seconds to wait for a step's BeliefsDone before going on", min=0.01, max=3600.0)
    start_timeout: float = setting(
        10.0, "seconds to wait for the --wait-for services before step 0", min=0.0,
        max=3600.0)
    wait_for: tuple[str, ...] = setting(
        ("attention", "parser"), "services that must be live before step 0 (repeatable; "
                                 "'' for none)")
    preview_queue: int = setting(64, "previews queued while busy (oldest dropped)", min=1,
                                 max=100_000)
    min_hits: int = setting(MIN_HITS, "live: consecutive detections to confirm a track", min=1,
                            max=1000)
    max_misses: int = setting(MAX_MISSES, "live: missed frames before a track ends", min=0,
                              max=100_000)
    detector: str = setting(
        "windows", "live: the detections: windows (the person-window model, learnt from "
                   "rendered scenes: the default), blobs, hog, or ssd (the SSDLite "
                   "pedestrian network, for real footage; --min-hits applies to windows "
                   "only, the others confirm with their own setting)",
        choices=("windows", "blobs", "hog", "ssd"))
    person_model: str = setting(
        "", "live: person-window model directory ('': models/person-windows of the source "
            "tree; 'none': the foreground blobs' boxes are the detections)")
    ssd_model: str = setting(
        "", "live, --detector ssd: a saved OpenVINO model of the network to run instead of "
            "the wheel's graph (the INT8 one `stare quantize-detector` writes; '': the "
            "wheel's float network)")
    opencv_threads: int = setting(
        1, "live: OpenCV worker threads (0: OpenCV's default, one per core)", min=0,
        max=1024)

    def __post_init__(self) -> None:
        if self.tracking == "groundtruth" and not self.annotations:
            raise ValueError("--tracking groundtruth needs --annotations (a VIRAT clip prefix)")


def decode_preview(msg: Image) -> np.ndarray:
    """The preview's pixels (BGR or grey uint8); ValueError if they do not decode or do
    not match ``width_px`` x ``height_px``."""
    import cv2

    if msg.encoding in _RAW:
        channels = _RAW[msg.encoding]
        shape = (msg.height_px, msg.width_px) + ((channels,) if channels > 1 else ())
        image = np.frombuffer(msg.data, np.uint8).reshape(shape)
        return image[:, :, ::-1].copy() if msg.encoding == "rgb8" else image
    image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f"{msg.encoding} data of frame {msg.frame_index} does not decode")
    if image.ndim == 3 and image.shape[2] == 4:
        image = image[:, :, :3].copy()
    if image.shape[:2] != (msg.height_px, msg.width_px):
        raise ValueError(f"frame {msg.frame_index} decodes to {image.shape[1]}x"
                         f"{image.shape[0]}, not the announced {msg.width_px}x{msg.height_px}")
    return image


def make_tracker(config: TrackerConfig):
    if config.tracking == "groundtruth":
        from stare.services.annotations import load_source_clip
        from stare.vision.tracking import GroundTruthTracker

        return GroundTruthTracker(load_source_clip(config.annotations or "", config.clip_index))
    import cv2

    from stare.services.runtime.config import limit_blas_threads
    from stare.vision.tracking import LiveTracker, LiveTrackerConfig

    # The front end's processes share a few cores: OpenCV's own worker threads for MOG2 and
    # the morphology would only compete with the ingest for them, and cost sync overhead.
    if config.opencv_threads:
        cv2.setNumThreads(config.opencv_threads)
    limit_blas_threads()
    # a missing or bad model: ValueError naming the file (exit status 2)
    if config.ssd_model and config.detector != "ssd":
        raise ValueError(f"--ssd-model {config.ssd_model} is a model of the SSDLite network: "
                         f"it needs --detector ssd, not {config.detector}")
    if config.detector == "ssd" and config.ssd_model:
        from stare.vision.tracking.ssd import SsdConfig

        return LiveTracker(LiveTrackerConfig.ssd_people(
            max_misses=config.max_misses, ssd=SsdConfig(model=config.ssd_model)))
    if config.detector != "windows":
        return LiveTracker(LiveTrackerConfig.for_detector(
            config.detector, config.person_model, max_misses=config.max_misses))
    return LiveTracker(LiveTrackerConfig.with_person_model(
        config.person_model, min_hits=config.min_hits, max_misses=config.max_misses))


def run(svc: Service, config: TrackerConfig) -> int:
    """Track until the end of the stream (see the module docstring); the exit status."""
    from stare.services.annotations import _wait_for_peers

    live = config.tracking == "live"
    assembler = StepAssembler(make_tracker(config), config.camera, config.step_frames,
                              live=live)
    pending: collections.deque[StepTracks] = collections.deque()
    done: dict[int, set[int]] = {}
    state = {"waiting": None, "since": 0.0, "ready": False}  # step awaiting BeliefsDone
    tracks_key = keys.tracks(config.camera)

    def on_preview(msg: Image) -> None:
        if assembler.finished:
            svc.count("after_end")
            return
        if msg.final:
            pending.extend(assembler.end(msg.frame_index))
            return
        if assembler.last_frame is not None and msg.frame_index <= assembler.last_frame:
            svc.count("stale_frames")
            return
        region_w = msg.region_xywh_px[2]
        frame = None
        try:
            if region_w <= 0:
                raise ValueError("region_xywh_px has no width")
            if live:
                frame = decode_preview(msg)
        except ValueError as exc:
            svc.count("bad_images")
            log.warning("%s: dropped preview: %s", NAME, exc)
            return
        svc.count("frames")
        pending.extend(assembler.add_frame(frame, msg.frame_index, msg.width_px / region_w))

    def on_done(msg: BeliefsDone) -> None:
        done.setdefault(msg.step, set()).add(msg.shard)

    def flush() -> None:
        while pending and state["ready"]:
            waiting = state["waiting"]
            if config.lockstep and waiting is not None:
                if len(done.get(waiting, ())) < config.parser_shards:
                    if time.monotonic() - state["since"] < config.step_timeout:
                        return
                    svc.count("step_timeouts")
                    log.warning("%s: no BeliefsDone(%d) from every parser shard within %g s; "
                                "going on", NAME, waiting, config.step_timeout)
                done.pop(waiting, None)
            msg = pending.popleft()
            svc.publish(tracks_key, msg)
            svc.progress(msg.step)
            svc.count("steps")
            state["waiting"], state["since"] = msg.step, time.monotonic()
            if msg.final:
                state["final"] = msg.step

    svc.subscribe(keys.preview(config.camera), on_preview, droppable=True,
                  queue_size=config.preview_queue)
    svc.subscribe(keys.beliefs_done(config.camera), on_done)
    _wait_for_peers(svc, config)
    state["ready"] = True
    log.info("%s: %s tracking, %d frames per step, %s", NAME, config.tracking, config.step_frames,
             "lockstep" if config.lockstep else "free-running")
    while not svc.stopping:
        svc.poll(0.02)
        flush()
        final = state.get("final")
        if final is not None and not pending:
            if not config.lockstep or len(done.get(final, ())) >= config.parser_shards \
                    or time.monotonic() - state["since"] >= config.step_timeout:
                log.info("%s: end of stream after %d steps", NAME, final + 1)
                return 0
    return 0


def main(config: TrackerConfig) -> int:
    from stare.services.annotations import with_instance

    config = with_instance(config, NAME)
    return run_program(NAME, config, lambda svc: run(svc, config))


if __name__ == "__main__":
    sys.exit(main(config_or_exit(TrackerConfig, prog="python -m stare.services.tracker")))
