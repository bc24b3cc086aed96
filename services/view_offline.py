"""A recording in rerun, offline: the live viewer's view of an MCAP file (``stare view``).

::

    stare view FILE.mcap [NEXT.mcap ...] (--save OUT.rrd | --serve | --spawn)
        [--camera CAM] [--grpc-port 9876] [--web-port 9090] [--bind 127.0.0.1]

Reads the recorder's files in order (rotated files one after another) and hands every
message of one camera to `stare.services.viewer_log.ViewerLog`, exactly as the live viewer
(`stare.services.viewer`) does with the messages it receives: the same entity paths, the same
``step`` timeline, the same default blueprint (sent with the final set of tracks).
Tracks, decisions, beliefs, ended tracks, previews and crops are shown; full frames are
not (the preview is the camera view). A damaged file is shown as far as it can be read.

No Zenoh here. ``--serve`` keeps serving, on ``--bind`` (127.0.0.1 unless asked
otherwise; `stare.services.rerun_serve`), until interrupted (Ctrl-C); ``--spawn`` starts
the desktop viewer (never in tests).
"""

from __future__ import annotations

import contextlib
import logging
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from stare.schemas import codec, keys

log = logging.getLogger("stare.services.view_offline")

#: Which `ViewerLog` method takes each kind (full frames are left out: the preview shows it).
HANDLERS = {
    keys.Kind.TRACKS: "on_tracks",
    keys.Kind.ATTENTION: "on_decision",
    keys.Kind.BELIEF: "on_belief",
    keys.Kind.TRACK_ENDED: "on_ended",
    keys.Kind.PREVIEW: "on_image",
    keys.Kind.CROPS: "on_image",
}


class ViewError(ValueError):
    """A recording that cannot be shown as asked (no such file, no or several cameras)."""


@dataclass
class ViewSummary:
    """What was shown."""

    camera: str
    logged: Counter = field(default_factory=Counter)  # messages per kind
    undecodable: int = 0
    other_cameras: int = 0  # messages of cameras not shown
    tracks: int = 0  # distinct track ids with a belief
    damaged: list[str] = field(default_factory=list)

    def line(self) -> str:
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(self.logged.items())) or "nothing"
        text = (f"view: camera {self.camera}: {sum(self.logged.values())} messages ({kinds}), "
                f"{self.tracks} tracks; {self.undecodable} undecodable")
        if self.other_cameras:
            text += f"; {self.other_cameras} of other cameras left out (--camera)"
        for damage in self.damaged:
            text += f"\nview: {damage}"
        return text


def cameras(paths: Sequence[str | Path]) -> set[str]:
    """The cameras that the files have per-camera keys of."""
    from stare.services.mcap_io.reader import info

    found: set[str] = set()
    for path in paths:
        for channel in info(path).channels:
            with contextlib.suppress(ValueError):
                camera = keys.parse(channel.topic).fields.get("camera")
                if isinstance(camera, str):
                    found.add(camera)
    return found


def pick_camera(paths: Sequence[str | Path], camera: str | None) -> str:
    for path in paths:
        if not Path(path).is_file():
            raise ViewError(f"no such recording: {path}")
    found = cameras(paths)
    if camera is not None:
        if camera not in found:
            raise ViewError(f"camera {camera} is not in the recording (cameras: "
                            f"{', '.join(sorted(found)) or 'none'})")
        return camera
    if len(found) != 1:
        raise ViewError("the recording has " + (
            f"several cameras ({', '.join(sorted(found))}): say which with --camera"
            if found else "no per-camera messages to show"))
    return found.pop()


def log_recording(rec, paths: Sequence[str | Path], camera: str) -> ViewSummary:
    """Log every message of ``camera`` in ``paths`` on the rerun stream ``rec``."""
    from stare.services.mcap_io.reader import Recording, iter_messages
    from stare.services.viewer_log import ViewerLog, blueprint

    viewer = ViewerLog(rec)
    summary = ViewSummary(camera)
    for path in paths:
        state = Recording(str(path))
        for topic, message in iter_messages(path, state):
            try:
                parsed = keys.parse(topic)
            except ValueError:
                continue
            method = HANDLERS.get(parsed.kind)
            if method is None:
                continue
            if parsed.fields.get("camera") != camera:
                summary.other_cameras += 1
                continue
            try:
                msg = codec.decode_for_key(topic, message.data)
            except (codec.DecodeError, ValueError):
                summary.undecodable += 1
                continue
            getattr(viewer, method)(msg)
            summary.logged[parsed.kind.value] += 1
        if not state.whole:
            summary.damaged.append(f"{path} is damaged ({state.size} bytes), not all of it "
                                   f"is shown: {state.damaged_text()}")
    summary.tracks = len(viewer.styled)
    rec.send_blueprint(blueprint(viewer.styled))
    return summary


def _serve_until_stopped(announce) -> None:
    """Call ``announce`` and sleep until Ctrl-C or SIGTERM (treated alike, so the web viewer
    child is stopped and the stream closed either way). The handlers go in before the
    announcement: a signal sent the moment "serving" is read must not find Python's default
    SIGINT handler, whose KeyboardInterrupt would escape the wait."""
    import signal
    import threading

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda signum, frame: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        announce()
        while not stop.wait(3600):
            pass
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def view(paths: Sequence[str | Path], *, save: str | Path | None = None, serve: bool = False,
         spawn: bool = False, camera: str | None = None, grpc_port: int = 9876,
         web_port: int = 9090, bind: str = "127.0.0.1", on_ready=print) -> ViewSummary:
    """Show ``paths`` in rerun: saved to ``save``, served, or in a spawned viewer (exactly
    one). ``--serve`` blocks until Ctrl-C or SIGTERM; ``on_ready`` gets the lines to print
    (the URLs) once the data is available."""
    import rerun as rr

    from stare.services.rerun_serve import check_bind, serve_rerun
    from stare.services.viewer import APPLICATION_ID
    from stare.services.viewer_log import blueprint

    modes = [m for m, on in (("--save", bool(save)), ("--serve", serve), ("--spawn", spawn))
             if on]
    if len(modes) != 1:
        raise ViewError("give exactly one of --save FILE.rrd, --serve, --spawn"
                        + (f" (got {', '.join(modes)})" if modes else ""))
    try:
        check_bind(bind)
    except ValueError as exc:
        raise ViewError(str(exc)) from None
    camera = pick_camera(paths, camera)
    rec = rr.RecordingStream(APPLICATION_ID, recording_id=f"{Path(paths[0]).stem}-{camera}")
    served = None
    if save:
        rec.save(save, default_blueprint=blueprint())
    elif serve:
        served = serve_rerun(rec, bind=bind, grpc_port=grpc_port, web_port=web_port,
                       default_blueprint=blueprint())
    else:
        rec.spawn(connect=True, default_blueprint=blueprint())
    try:
        summary = log_recording(rec, paths, camera)
        rec.flush()
        on_ready(summary.line())
        if save:
            on_ready(f"view: saved {save} (open it with `rerun {save}`)")
        for url in served.urls() if served else []:
            on_ready(f"view: {url}")
        if served:
            _serve_until_stopped(lambda: on_ready("view: serving until Ctrl-C"))
    finally:
        rec.disconnect()  # the .rrd footer
        if served:
            served.close()
    return summary
