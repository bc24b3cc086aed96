"""The live viewer: the attention loop in rerun.

::

    python -m stare.services.viewer (--save FILE.rrd | --serve | --spawn) [--grpc-port 9876]
        [--web-port 9090] [--bind 127.0.0.1] [--connect ...] [--camera cam0]

Reads:  ``keys.tracks(camera)`` (`StepTracks`), ``keys.attention(camera)``
        (`AttentionDecision`), ``keys.belief_all(camera)`` (`ActivityBelief`),
        ``keys.track_ended(camera)`` (`TrackEnded`), ``keys.preview(camera)`` and
        ``keys.crops_all(camera)`` (`Image`); all with droppable queues (oldest dropped
        when full): viewing never slows the loop down.
Writes: nothing but its heartbeat and stats (``extra``: messages logged per kind,
        ``lag_ms_p50``/``lag_ms_p99``: how long after publishing they were logged,
        ``previews_skipped``: previews over ``--preview-hz``).

What is logged where is `stare.services.viewer_log`. Modes (exactly one):

* ``--save FILE.rrd``: stream to a file (footer written at a clean stop, SIGTERM included);
* ``--serve``: a gRPC server on ``--grpc-port`` and the web viewer on ``--web-port``,
  both on ``--bind`` (127.0.0.1 unless asked otherwise: the data is camera pixels, served
  without authentication; `stare.services.rerun_serve`); both URLs printed at start;
* ``--spawn``: start the desktop viewer (``rerun`` CLI). Never used in tests: the SDK
  itself sends no usage data, the desktop viewer does unless ``rerun analytics disable``.
"""

from __future__ import annotations

import logging
import sys
from dataclasses import dataclass
from pathlib import Path

from stare.schemas import keys
from stare.schemas.messages import ActivityBelief, AttentionDecision, Image, StepTracks, TrackEnded
from stare.services.runtime.config import setting
from stare.services.runtime.shell import (
    Service,
    ServiceConfig,
    config_or_exit,
    configure_logging,
    run_service,
)

log = logging.getLogger("stare.services.viewer")

NAME = "viewer"
APPLICATION_ID = "stare"


@dataclass(frozen=True, kw_only=True)
class ViewerConfig(ServiceConfig):
    save: str | None = setting(None, "stream the recording to this .rrd file")
    serve: bool = setting(False, "serve gRPC + the web viewer on --bind (127.0.0.1)")
    spawn: bool = setting(False, "start the desktop viewer (not for tests or CI)")
    grpc_port: int = setting(9876, "gRPC port for --serve", min=1, max=65535)
    web_port: int = setting(9090, "web viewer port for --serve", min=1, max=65535)
    bind: str = setting(
        "127.0.0.1", "--serve: the address to listen on (0.0.0.0: every interface, serving "
        "camera pixels to the network without authentication)")
    open_browser: bool = setting(False, "--serve: open the web viewer in a browser")
    queue_droppable: int = setting(
        1000, "queue length per subscription (oldest dropped when full)", min=1,
        max=100_000)
    preview_hz: float = setting(
        5.0, "previews drawn per second at most (0: every one); they are most of the data",
        min=0.0, max=1000.0)
    server_memory: str = setting(
        "512MiB", "--serve: history the gRPC server keeps for late joiners (oldest dropped; "
                  "newest sent first)", pattern=r"[0-9]+(\.[0-9]+)?(B|KiB|MiB|GiB|%)")

    def __post_init__(self) -> None:
        modes = [m for m, on in (("--save", bool(self.save)), ("--serve", self.serve),
                                 ("--spawn", self.spawn)) if on]
        if len(modes) != 1:
            raise ValueError("give exactly one of --save FILE.rrd, --serve, --spawn"
                             + (f" (got {', '.join(modes)})" if modes else ""))
        from stare.services.rerun_serve import check_bind

        check_bind(self.bind)


def open_recording(config: ViewerConfig):
    """The explicit recording stream with its sink attached; (stream, `Served` or None).
    """
    import rerun as rr

    from stare.services.rerun_serve import serve_rerun
    from stare.services.viewer_log import blueprint

    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"stare-{config.camera}")
    served = None
    if config.save:
        # like the recorder's --out: a path to a new folder is made, not refused
        Path(config.save).parent.mkdir(parents=True, exist_ok=True)
        rec.save(config.save, default_blueprint=blueprint())
    elif config.serve:
        served = serve_rerun(rec, bind=config.bind, grpc_port=config.grpc_port,
                             web_port=config.web_port, default_blueprint=blueprint(),
                             open_browser=config.open_browser,
                             server_memory_limit=config.server_memory, newest_first=True)
    else:
        rec.spawn(connect=True, default_blueprint=blueprint())
    return rec, served


def make_setup(config: ViewerConfig, viewer):
    """The `run_service` setup: droppable subscriptions feeding ``viewer`` (a ViewerLog),
    each message counted in the stats' ``extra`` by kind."""

    def setup(svc: Service) -> None:
        def counted(kind: str, fn):
            def handler(msg) -> None:
                fn(msg)
                svc.count(kind)

            return handler

        cam = config.camera
        for key, kind, fn, type_ in (
            (keys.tracks(cam), "tracks", viewer.on_tracks, StepTracks),
            (keys.attention(cam), "decisions", viewer.on_decision, AttentionDecision),
            (keys.belief_all(cam), "beliefs", viewer.on_belief, ActivityBelief),
            (keys.track_ended(cam), "ended", viewer.on_ended, TrackEnded),
            (keys.preview(cam), "previews", viewer.on_image, Image),
            (keys.crops_all(cam), "crops", viewer.on_image, Image),
        ):
            svc.subscribe(key, counted(kind, fn), type_, droppable=True)
        shown: dict[str, float] = {}

        def report_lag() -> None:  # extra counters add up: send the change
            lag = viewer.lag_ms()
            values = {"previews_skipped": float(viewer.previews_skipped)}
            if lag is not None:
                values.update(lag_ms_p50=lag[0], lag_ms_p99=lag[1])
            for name, value in values.items():
                svc.count(name, value - shown.get(name, 0.0))
                shown[name] = value

        svc.every(1.0, report_lag)
        log.info("%s: viewing camera %s", NAME, cam)

    return setup


def main(config: ViewerConfig) -> int:
    from stare.services.annotations import with_instance
    from stare.services.viewer_log import ViewerLog

    configure_logging(config.log_level)
    config = with_instance(config, NAME)
    try:
        rec, served = open_recording(config)
    except (OSError, RuntimeError) as exc:  # a port in use, no rerun CLI for --spawn
        log.error("%s: %s", NAME, exc)
        return 1
    for url in served.urls() if served else []:
        print(f"{NAME}: {url}", flush=True)
    if config.save:
        print(f"{NAME}: saving to {config.save}", flush=True)
    viewer = ViewerLog(rec, send_blueprints=True, preview_hz=config.preview_hz)
    try:
        return run_service(NAME, config, make_setup(config, viewer))
    finally:
        rec.flush()
        rec.disconnect()  # writes the .rrd footer
        if served:
            served.close()
        log.info("%s: %s", NAME, viewer.summary())


if __name__ == "__main__":
    sys.exit(main(config_or_exit(ViewerConfig, prog="python -m stare.services.viewer")))
