"""The camera ingest: reads a video source, publishes previews and full-resolution frames.

::

    python -m stare.services.ingest --source FILE|DIR|CAMERA_INDEX|URL|synth:K=V,...
        [--rate realtime|max] [--loop] [--step-frames 15] [--preview-scale 0.5]
        [--preview-every 1] [--preview-quality 80] [--decode-threads 1]
        [--frames shm|plain|off] [--frames-every 3] [--wait-for tracker ...] [--connect ...]
        [--max-ahead 2]
    stare service ingest ...

Reads:  the liveliness tokens ``keys.liveliness_all(service)`` of ``--wait-for``;
        ``keys.tracks(camera)`` (`StepTracks`) with ``--max-ahead``.
Writes: ``keys.preview(camera)`` (`Image`, JPEG, the whole view scaled by
        ``--preview-scale``, one per frame, or with ``--preview-every k`` one for every
        k-th frame of each step counted from its first, so every step starts with a
        preview whatever k; the last one has ``final=True``: end of stream),
        ``keys.frames(camera)`` (`Image`, raw ``bgr8`` at full resolution, every
        ``--frames-every``-th frame, unless ``--frames off``: full frames exist only to be
        cropped, so this sets the crop rate, 10 per second at 30 fps by default).

Sources: see `stare.vision.video.open_source`; ``synth:seed=0,seconds=20,size=1280x720,fps=30``
renders a `stare.synth.SceneSpec` directly (no file in between). Every `Image` carries the
frame index and its step (``frame_index // --step-frames``): the tracker turns the
previews into one ``StepTracks`` per step, so the step clock is the frame index. A frame
that cannot be decoded is skipped (logged) but keeps its index. ``--rate realtime`` plays
files at their frame rate, ``max`` as fast as they decode; ``--loop`` rewinds at the end
(the index keeps counting).

Full frames go to the cropper on the same host without passing through the router's
sockets: with ``--frames shm`` each frame's payload is written into a Zenoh shared-memory
buffer (``zenoh.shm.ShmProvider``, a pool of ``--shm-pool-frames`` frames) and only a
reference travels; both sessions (and the router between them) must have
``transport/shared_memory/enabled`` (Zenoh's default; a ``--zenoh-config`` that turns it
off is refused). When the pool is exhausted the frame is published plainly (counted as
``shm_fallbacks``). ``--frames plain`` always publishes the bytes.

Pacing (``--max-ahead N``, for a tracker in lockstep): a frame of step ``s`` is published
only once the tracker has published ``StepTracks(s - N)`` (N >= 2: the tracker completes
step ``t`` on the first frame of ``t + 1``). In lockstep the tracker publishes step ``t +
1`` only after the beliefs of ``t``, so the frames in flight (in the cropper's buffer,
waiting for their step's attention decision) stay within N + 2 steps however slow the loop
is, and none has to be evicted: a loaded machine slows the run down instead of losing
crops. The full frames are then sent reliably, blocking rather than dropped under
congestion (the cropper's ``--frame-queue`` should hold N + 2 steps of them). ``--rate
realtime`` stays the upper pace. If no ``StepTracks`` comes for
``--pace-timeout`` s (a dead tracker) the ingest goes on one step (``pace_timeouts``).
Stats: ``paced_waits`` (frames held back), ``paced_s`` (seconds held).

End of stream: after the last frame (or a source error) the final preview marker is sent
reliably and the service exits 0; 2 if the source cannot be opened, 3 if a live source
stopped delivering for ``--timeout`` s.
"""

from __future__ import annotations

import logging
import sys
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from stare.schemas import codec, keys
from stare.schemas.messages import Image, StepTracks
from stare.services.ingest_source import open_frames
from stare.services.runtime.config import setting
from stare.services.runtime.shell import (
    Service,
    ServiceConfig,
    config_or_exit,
    configure_logging,
    run_program,
)
from stare.vision.previews import preview_size, previewed, shrink

log = logging.getLogger("stare.services.ingest")

NAME = "ingest"
__all__ = ["IngestConfig", "main", "shrink"]
FRAME_MODES = ("shm", "plain", "off")


@dataclass(frozen=True, kw_only=True)
class IngestConfig(ServiceConfig):
    source: str | None = setting(
        None, "video file, frame directory, camera index, rtsp/http URL, or synth:K=V,...")
    rate: str = setting("realtime", "file playback pace", choices=("realtime", "max"))
    loop: bool = setting(False, "rewind files and directories at the end")
    fps: float | None = setting(None, "frame rate (default: the source's; directories 30)",
                                min=0.001, max=10_000.0)
    max_frames: int | None = setting(None, "stop after this many frames", min=1)
    decode_threads: int = setting(
        1, "FFmpeg threads decoding a video file (0: one per CPU; one leaves the other "
           "CPUs to the tracker for nearly the same rate)", min=0, max=256)
    step_frames: int = setting(15, "video frames per step", min=1, max=100_000)
    preview_scale: float = setting(0.5, "preview px per full-res px", min=0.01, max=1.0)
    preview_quality: int = setting(80, "preview JPEG quality", min=1, max=100)
    preview_every: int = setting(
        1, "publish the preview of every k-th frame of each step (its first frame, then "
           "every k-th: the tracking rate)", min=1, max=100_000)
    frames: str = setting("shm", "how full frames reach the cropper", choices=FRAME_MODES)
    frames_every: int = setting(
        3, "publish every k-th full frame (index % k == 0): the crop rate", min=1,
        max=100_000)
    shm_pool_frames: int = setting(8, "shared-memory pool size, in frames", min=2, max=1024)
    timeout: float = setting(5.0, "seconds a live source may deliver nothing", min=0.01,
                             max=3600.0)
    wait_for: tuple[str, ...] = setting(
        (), "services that must be live before the first frame (repeatable)")
    start_timeout: float = setting(
        10.0, "seconds to wait for the --wait-for services", min=0.0, max=3600.0)
    max_ahead: int | None = setting(
        None, "lockstep pacing: publish step s only after the tracker's step s - N "
              "(N >= 2; default: not paced)", min=2, max=100_000)
    pace_timeout: float = setting(
        30.0, "--max-ahead: seconds without a tracker step before going on anyway",
        min=0.01, max=3600.0)

    def __post_init__(self) -> None:
        if not self.source:
            raise ValueError("--source is required (a video file, frame directory, camera "
                             "index, URL or synth:...)")


def shm_enabled(config: ServiceConfig) -> bool:
    """Whether the session ``config`` opens has shared memory on (Zenoh's default)."""
    import zenoh

    if not config.zenoh_config:
        return True
    try:
        value = zenoh.Config.from_file(config.zenoh_config).get_json(
            "transport/shared_memory/enabled")
    except zenoh.ZError:
        return True  # the session itself will report the bad file
    return value.strip().lower() != "false"


class FramePublisher:
    """Publishes full frames on ``keys.frames``: through a shared-memory pool, or plainly."""

    def __init__(self, svc: Service, config: IngestConfig) -> None:
        from stare.services.runtime.session import publisher_options

        self.svc = svc
        self.key = keys.frames(config.camera)
        self.mode = config.frames
        self.pool_frames = config.shm_pool_frames
        self.provider: Any = None
        options = publisher_options(self.key, config.lossless)
        if config.max_ahead:  # paced: few frames in flight, so wait for the link, never drop
            import zenoh

            options.update(congestion_control=zenoh.CongestionControl.BLOCK,
                           reliability=zenoh.Reliability.RELIABLE)
        self._publisher = svc.session.declare_publisher(self.key, **options)

    def publish(self, msg: Image) -> None:
        payload = codec.encode(self.svc.stamp(self.key, msg))
        if self.mode == "shm":
            buffer = self._shm_buffer(len(payload))
            if buffer is not None:
                buffer[:] = payload
                self._publisher.put(buffer)
                self.svc.count("frames_shm")
                return
            self.svc.count("shm_fallbacks")
        self._publisher.put(payload)
        self.svc.count("frames_plain")

    def _shm_buffer(self, size: int) -> Any:
        import zenoh
        from zenoh import shm

        if self.provider is None:
            try:
                # the allocator keeps a little per buffer: a page each is plenty
                self.provider = shm.ShmProvider.default_backend(
                    (size + 4096) * self.pool_frames)
            except zenoh.ZError as exc:  # e.g. a container's small /dev/shm
                log.warning("%s: no shared-memory pool of %d frames (%s): publishing plainly",
                            NAME, self.pool_frames, exc)
                self.mode = "plain"
                return None
        try:  # never block: a full pool (a slow reader) falls back to a plain put
            return self.provider.alloc(size, shm.GarbageCollect())
        except zenoh.ZError:
            return None

    def close(self) -> None:
        self._publisher.undeclare()


def previews_frame(config: IngestConfig, index: int) -> bool:
    """Whether frame ``index`` gets a preview (``--preview-every``, counted from the first
    frame of its step, so the tracker sees every step's first frame)."""
    return previewed(index, config.step_frames, config.preview_every)


def preview_image(config: IngestConfig, image: np.ndarray, index: int, t_ns: int) -> Image:
    import cv2

    height, width = image.shape[:2]
    size = preview_size(width, height, config.preview_scale)
    small = shrink(image, size)
    ok, jpeg = cv2.imencode(".jpg", small, [cv2.IMWRITE_JPEG_QUALITY, config.preview_quality])
    if not ok:
        raise ValueError(f"frame {index}: JPEG encoding failed")
    return Image(camera_id=config.camera, step=index // config.step_frames, t_ns=t_ns,
                 frame_index=index, region_xywh_px=(0.0, 0.0, float(width), float(height)),
                 width_px=size[0], height_px=size[1], encoding="jpeg", data=jpeg.tobytes(),
                 zoom=min(1.0, size[0] / width), final=False)


def full_image(config: IngestConfig, image: np.ndarray, index: int, t_ns: int) -> Image:
    height, width = image.shape[:2]
    # a memoryview: msgpack encoding copies the pixels once, straight from the frame
    data = np.ascontiguousarray(image).reshape(-1).data
    return Image(camera_id=config.camera, step=index // config.step_frames, t_ns=t_ns,
                 frame_index=index, region_xywh_px=(0.0, 0.0, float(width), float(height)),
                 width_px=width, height_px=height, encoding="bgr8", data=data,  # type: ignore[arg-type]
                 zoom=1.0)


class TrackerPacing:
    """``--max-ahead``: holds back the frames of steps too far ahead of the tracker."""

    def __init__(self, svc: Service, config: IngestConfig) -> None:
        self.svc, self.ahead, self.timeout = svc, config.max_ahead or 0, config.pace_timeout
        self.last = -1  # the tracker's last published step
        svc.subscribe(keys.tracks(config.camera), self._on_tracks)

    def _on_tracks(self, msg: StepTracks) -> None:
        self.last = max(self.last, msg.step)

    def wait(self, step: int) -> None:
        if step <= self.last + self.ahead:
            return
        self.svc.count("paced_waits")
        started = time.monotonic()
        while step > self.last + self.ahead and not self.svc.stopping:
            if time.monotonic() - started > self.timeout:
                log.warning("%s: no tracker step %d within %g s: going on", NAME,
                            step - self.ahead, self.timeout)
                self.svc.count("pace_timeouts")
                self.last = step - self.ahead
                break
            self.svc.poll(0.005)
        self.svc.count("paced_s", time.monotonic() - started)


def play(svc: Service, config: IngestConfig, source: Any) -> int:
    """Publish every frame of ``source`` (see the module docstring); the exit status."""
    from stare.services.annotations import _wait_for_peers
    from stare.vision.video import Pacer, SourceTimeout

    pacing = TrackerPacing(svc, config) if config.max_ahead else None
    _wait_for_peers(svc, config)
    pacer = Pacer(source.fps, config.rate)
    frames = FramePublisher(svc, config) if config.frames != "off" else None
    preview_key = keys.preview(config.camera)
    status, size, started, published, cpu = 0, (1, 1), None, 0, 0.0
    log.info("%s: playing %s at %g fps (%s), frames: %s", NAME, source.name, source.fps,
             config.rate, config.frames)
    try:
        while not svc.stopping:
            if config.max_frames is not None and source.next_index >= config.max_frames:
                break
            try:
                frame = source.read()
            except SourceTimeout as exc:
                log.error("%s: %s", NAME, exc)
                status = 3
                break
            if frame is None:
                break
            if pacing is not None:
                pacing.wait(frame.index // config.step_frames)
            wait = pacer.delay(frame.index)
            if wait > 0:
                svc.poll(wait)
            t_ns = time.time_ns()
            size = frame.size_wh
            if started is None:
                started, cpu = time.monotonic(), time.process_time()
            if previews_frame(config, frame.index):
                svc.publish(preview_key, preview_image(config, frame.image, frame.index, t_ns))
                svc.count("previews")
            if frames is not None and frame.index % config.frames_every == 0:
                frames.publish(full_image(config, frame.image, frame.index, t_ns))
            svc.progress(frame.index // config.step_frames)
            published += 1
            svc.poll(0)
    finally:
        if frames is not None:
            frames.close()
    play_s = time.monotonic() - started if started is not None else 0.0
    svc.count("skipped_frames", source.skipped)
    svc.count("frames", published)
    svc.count("play_s", play_s)
    svc.count("fps", published / play_s if play_s > 0 else 0.0)
    svc.count("play_cpu_s", time.process_time() - cpu if started is not None else 0.0)
    _send_end(svc, config, source.next_index, size)
    log.info("%s: end of stream after %d frames (%d skipped, %d loops) in %.2f s", NAME,
             source.next_index, source.skipped, source.loops, play_s)
    return status


def _send_end(svc: Service, config: IngestConfig, n_frames: int, size: tuple[int, int]) -> None:
    """The final preview marker and the final stats, reliably (previews and periodic stats
    are best effort, and a session closing right after a put may lose it)."""
    import zenoh

    marker = Image(camera_id=config.camera, step=max(0, n_frames - 1) // config.step_frames,
                   t_ns=time.time_ns(), frame_index=n_frames,
                   region_xywh_px=(0.0, 0.0, float(size[0]), float(size[1])), width_px=1,
                   height_px=1, encoding="jpeg", data=b"", final=True)
    reliable = {"reliability": zenoh.Reliability.RELIABLE,
                "congestion_control": zenoh.CongestionControl.BLOCK,
                "priority": zenoh.Priority.DATA_LOW}
    svc.count("end_markers")
    for key, msg in ((keys.preview(config.camera), marker),
                     (keys.stats(NAME, svc.instance), None)):
        publisher = svc.session.declare_publisher(key, **reliable)
        try:
            # the marker is numbered like every preview, so consumers' counts include it
            publisher.put(codec.encode(svc.stamp(key, msg) if msg else svc.stats()))
        finally:
            publisher.undeclare()
    svc.poll(0.2)  # let them leave before the session closes


def main(config: IngestConfig) -> int:
    from stare.services.annotations import with_instance
    from stare.vision.video import SourceError

    configure_logging(config.log_level)
    config = with_instance(config, NAME)
    if config.frames == "shm" and not shm_enabled(config):
        log.error("%s: --frames shm, but %s turns transport/shared_memory/enabled off: "
                  "enable it or use --frames plain", NAME, config.zenoh_config)
        return 2
    try:
        source = open_frames(config)
    except (OSError, ValueError, SourceError) as exc:
        log.error("%s: %s", NAME, exc)
        return 2
    try:
        return run_program(NAME, config, lambda svc: play(svc, config, source))
    finally:
        source.close()


if __name__ == "__main__":
    sys.exit(main(config_or_exit(IngestConfig, prog="python -m stare.services.ingest")))
