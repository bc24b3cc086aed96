"""Messages -> rerun calls: the pure part of the live viewer (no Zenoh).

`ViewerLog` takes the loop's messages and logs them on an explicit
``rr.RecordingStream`` at ``set_time("step", sequence=step)``:

* ``/tracks/{id}/entropy``, ``/tracks/{id}/expected_entropy``,
  ``/tracks/{id}/mutual_information``: `rr.Scalars` from each `ActivityBelief` (their
  `rr.SeriesLines` styling is logged once per track, static);
* ``/tracks/{id}/posterior/{grammar}``: the activity posterior, one scalar per grammar;
* ``/camera/tracks``: `rr.Boxes2D` of the step's tracks labelled with their ids, each in
  its track's colour (`track_color`, shared with its lines), the attended ones drawn
  thicker and labelled "attended" once the step's `AttentionDecision` is known;
* ``/tracks/{id}/look``: a point on the track's MI line at each step it was attended;
* ``/log/decisions``: `rr.TextLog` of every decision and every `TrackEnded` (with its
  Viterbi symbols);
* ``/camera/image``: the preview (`Image` on ``keys.preview``), placed by a transform over
  the part of the full frame it shows, so the boxes (full-frame px) fall on the people.
  A step's boxes are the tracker's at the step's last tracked preview and come after
  it, so once tracks flow each step's last preview is held back and logged with that
  step's boxes: the picture shows the frame the boxes describe (drawn over the newer
  previews of the next step, they lagged the people by up to a step of walking, about a
  body width). Previews of a step whose tracks have already come are not shown;
  before the first tracks (or with none, e.g. a preview-only recording) every preview
  is logged as it comes;
* ``/crops/attended``: the latest crop of an attended window (``keys.crops``).

Keeping up: previews come at the video's pace (15 per second at 30 fps, every 2nd frame)
and are most of what a viewer draws and a late joiner downloads, so at most
``preview_hz`` of them per second of publish time are logged (0: all). `lag_ms` gives
how far behind the messages' publish times the logging runs (p50, p99 of the last 256).

`blueprint(track_ids)` is the default layout: the camera view and the attended crop on the
left, a TimeSeriesView of entropies and one of mutual information on the right, each
showing the last `WINDOW_STEPS` steps (a long session stays readable and cheap to draw)
without a legend (with dozens of tracks it covered the data; a line's colour is its
box's, and hovering names it). Entity path filters only take wildcards at the end, so
the series views list each track's paths; `ViewerLog` re-sends the blueprint when a new
track appears (``send_blueprints=True``).
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable, Iterable

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from stare.schemas.messages import ActivityBelief, AttentionDecision, Image, StepTracks, TrackEnded

TIMELINE = "step"
#: steps of previews held back waiting for their tracks (the ingest runs at most a few
#: steps ahead of the tracker; a stalled tracker must not grow the viewer)
HELD_STEPS = 16
CAMERA = "/camera/tracks"
DECISIONS = "/log/decisions"
PREVIEW = "/camera/image"
CROP = "/crops/attended"
_MEDIA = {"jpeg": "image/jpeg", "png": "image/png"}
_RAW = {"mono8": ("L", 1), "rgb8": ("RGB", 3), "bgr8": ("BGR", 3)}
SERIES = ("entropy", "expected_entropy", "mutual_information")
LOOK = "look"
#: Steps of history the series views show (relative to the time cursor).
WINDOW_STEPS = 300
#: Matplotlib's tab10: neighbouring track ids get colours far apart.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
           (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))
#: Box outline half-widths (px): attended windows stand out without another colour.
ATTENDED_RADIUS = 4.0
RADIUS = 1.5
#: Line width per series; expected entropy is drawn in a paler shade of the track's colour.
_WIDTH = {"entropy": 2.0, "expected_entropy": 1.0, "mutual_information": 2.0}


def track_color(track_id: int) -> tuple[int, int, int]:
    """The colour of a track's box and lines."""
    return PALETTE[track_id % len(PALETTE)]


def _paler(color: tuple[int, int, int]) -> tuple[int, int, int]:
    return tuple((c + 255) // 2 for c in color)


def track_path(track_id: int, what: str) -> str:
    return f"/tracks/{track_id}/{what}"


def blueprint(track_ids: Iterable[int] = ()) -> rrb.Blueprint:
    ids = sorted(set(track_ids))
    entropy = [track_path(i, s) for i in ids for s in ("entropy", "expected_entropy")]
    mi = [track_path(i, s) for i in ids for s in ("mutual_information", LOOK)]
    recent = rrb.VisibleTimeRange(TIMELINE,
                                  start=rrb.TimeRangeBoundary.cursor_relative(seq=-WINDOW_STEPS),
                                  end=rrb.TimeRangeBoundary.cursor_relative())
    legend = rrb.PlotLegend(visible=False)
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(origin="/camera", name="camera"),
                rrb.Spatial2DView(origin="/crops", name="attended crop"),
                row_shares=[3, 2],
            ),
            rrb.Vertical(
                rrb.TimeSeriesView(origin="/tracks", contents=entropy or [],
                                   name="entropy (bits)", plot_legend=legend,
                                   time_ranges=recent),
                rrb.TimeSeriesView(origin="/tracks", contents=mi or [],
                                   name="mutual information (bits), points: looks",
                                   plot_legend=legend, time_ranges=recent),
            ),
        ),
        collapse_panels=False,
    )


def image_archetype(msg: Image):
    """The rerun archetype of an `Image` message's pixels (encoded or raw)."""
    media = _MEDIA.get(msg.encoding)
    if media is not None:
        return rr.EncodedImage(contents=msg.data, media_type=media)
    model, channels = _RAW[msg.encoding]
    pixels = np.frombuffer(msg.data, dtype=np.uint8).reshape(
        (msg.height_px, msg.width_px, channels) if channels > 1
        else (msg.height_px, msg.width_px))
    return rr.Image(pixels, color_model=model)


class ViewerLog:
    """Logs loop messages on ``rec``; every ``on_*`` method is one message."""

    def __init__(self, rec: rr.RecordingStream, *, send_blueprints: bool = False,
                 preview_hz: float = 0.0, clock: Callable[[], int] = time.time_ns) -> None:
        if not preview_hz >= 0:
            raise ValueError(f"preview_hz must be >= 0, got {preview_hz!r}")
        self.rec = rec
        self.send_blueprints = send_blueprints
        self.preview_gap_ns = int(1e9 / preview_hz) if preview_hz else 0
        self.last_preview_ns: int | None = None
        self.previews_skipped = 0
        self.held: dict[int, Image] = {}  # step -> its latest preview, until its tracks
        self.tracks_step: int | None = None  # the last step whose tracks were logged
        self._clock = clock
        self._lags: deque[float] = deque(maxlen=256)
        self.max_lag_ms = 0.0
        self.styled: set[int] = set()
        self.posterior_styled: set[tuple[int, str]] = set()
        self.tracks: dict[int, StepTracks] = {}  # step -> its tracks (until decided)
        self.decided: dict[int, set[int]] = {}  # step -> attended tracks
        self.logged = 0

    def _at(self, step: int) -> None:
        self.rec.set_time(TIMELINE, sequence=step)

    def _lag(self, t_ns: int) -> None:
        lag = max(0.0, (self._clock() - t_ns) / 1e6)
        self._lags.append(lag)
        self.max_lag_ms = max(self.max_lag_ms, lag)

    def lag_ms(self) -> tuple[float, float] | None:
        """(p50, p99) of how long after publishing the last messages were logged, in ms;
        None before the first."""
        if not self._lags:
            return None
        p50, p99 = np.percentile(np.fromiter(self._lags, float), [50, 99])
        return float(p50), float(p99)

    def summary(self) -> str:
        """The closing line's figures: messages logged and how far the view lagged."""
        lag = self.lag_ms()
        text = f"{self.logged} messages logged"
        if lag is not None:
            text += (f"; lag after publishing p50 {lag[0]:.0f} ms, p99 {lag[1]:.0f} ms (last "
                     f"{len(self._lags)} messages), max {self.max_lag_ms:.0f} ms")
        return text + f"; previews skipped {self.previews_skipped}"

    def _boxes(self, msg: StepTracks, attended: set[int]) -> None:
        self._at(msg.step)
        boxes = msg.tracks
        self.rec.log(CAMERA, rr.Boxes2D(
            mins=[(b.bbox_xywh_px[0], b.bbox_xywh_px[1]) for b in boxes],
            sizes=[(b.bbox_xywh_px[2], b.bbox_xywh_px[3]) for b in boxes],
            labels=[f"{b.track_id} attended" if b.track_id in attended else str(b.track_id)
                    for b in boxes],
            colors=[track_color(b.track_id) for b in boxes],
            radii=[ATTENDED_RADIUS if b.track_id in attended else RADIUS for b in boxes],
            show_labels=True,
        ))
        self.logged += 1

    def on_tracks(self, msg: StepTracks) -> None:
        self._lag(msg.t_ns)
        if msg.step == 0:  # a new stream (its step-0 decision may already be here)
            self.tracks.clear()
            self.decided = {0: self.decided[0]} if 0 in self.decided else {}
        held = self.held.pop(msg.step, None)
        self.held = {s: m for s, m in self.held.items() if s > msg.step}
        self.tracks_step = msg.step
        if held is not None:
            self._preview(held)
        self._boxes(msg, self.decided.pop(msg.step, set()))
        self.tracks[msg.step] = msg
        for old in [s for s in self.tracks if s < msg.step - 16]:
            del self.tracks[old]
        for old in [s for s in self.decided if s < msg.step - 16]:
            del self.decided[old]

    def on_decision(self, msg: AttentionDecision) -> None:
        self._lag(msg.t_ns)
        chosen = set(msg.chosen_track_ids)
        tracks = self.tracks.pop(msg.step, None)
        if tracks is not None:
            self._boxes(tracks, chosen)  # the same step again, now coloured
        else:
            self.decided[msg.step] = chosen
        self._at(msg.step)
        ids = ", ".join(map(str, msg.chosen_track_ids)) or "none"
        scores = " ".join(f"{s.track_id}:{s.mutual_information_bits:.3f}"
                          for s in msg.scores)
        text = f"step {msg.step}: {msg.policy} attends {ids}"
        if scores:
            text += f" (MI bits {scores})"
        if msg.reason:
            text += f"; {msg.reason}"
        self.rec.log(DECISIONS, rr.TextLog(text, level="INFO"))
        mi = {s.track_id: s.mutual_information_bits for s in msg.scores}
        for track_id in msg.chosen_track_ids:  # the look, on the track's MI line
            self._style(track_id)
            self.rec.log(track_path(track_id, LOOK), rr.Scalars([mi.get(track_id, 0.0)]))
        self.logged += 1

    def _style(self, track_id: int) -> None:
        if track_id in self.styled:
            return
        self.styled.add(track_id)
        color = track_color(track_id)
        for what in SERIES:
            shade = _paler(color) if what == "expected_entropy" else color
            self.rec.log(track_path(track_id, what), rr.SeriesLines(
                colors=[shade], widths=[_WIDTH[what]], names=[f"{track_id} {what}"]),
                static=True)
        self.rec.log(track_path(track_id, LOOK), rr.SeriesPoints(
            colors=[color], markers=["circle"], marker_sizes=[5.0],
            names=[f"{track_id} looked at"]), static=True)
        if self.send_blueprints:
            self.rec.send_blueprint(blueprint(self.styled))

    def on_belief(self, msg: ActivityBelief) -> None:
        self._lag(msg.t_ns)
        self._style(msg.track_id)
        self._at(msg.step)
        i = msg.track_id
        self.rec.log(track_path(i, "entropy"), rr.Scalars([msg.entropy_bits]))
        self.rec.log(track_path(i, "expected_entropy"), rr.Scalars([msg.expected_entropy_bits]))
        self.rec.log(track_path(i, "mutual_information"),
                     rr.Scalars([msg.mutual_information_bits]))
        for grammar, p in zip(msg.grammars, msg.posterior, strict=True):
            path = track_path(i, f"posterior/{grammar}")
            if (i, grammar) not in self.posterior_styled:
                self.posterior_styled.add((i, grammar))
                self.rec.log(path, rr.SeriesLines(names=[f"{i} {grammar}"]), static=True)
            self.rec.log(path, rr.Scalars([p]))
        self.logged += 1

    def on_image(self, msg: Image) -> None:
        """A preview (under the boxes) or a crop (the latest attended window)."""
        if msg.final or not msg.data:  # the ingest's end-of-stream marker has no pixels
            return
        if msg.track_id is None and self.tracks_step is not None:
            if msg.step > self.tracks_step or msg.step == 0:  # 0: a new stream
                self.held[msg.step] = msg  # shown with its step's boxes (module docstring)
                if len(self.held) > HELD_STEPS:  # no tracks for a while: keep the newest
                    del self.held[min(self.held)]
            else:
                self.previews_skipped += 1
            return
        if msg.track_id is None and self.preview_gap_ns:
            if self.last_preview_ns is not None and \
                    0 <= msg.t_ns - self.last_preview_ns < self.preview_gap_ns:
                self.previews_skipped += 1
                return
            self.last_preview_ns = msg.t_ns
        if msg.track_id is None:
            self._preview(msg)
            return
        self._lag(msg.t_ns)
        self._at(msg.step)
        self.rec.log(CROP, image_archetype(msg))
        self.logged += 1

    def _preview(self, msg: Image) -> None:
        self._lag(msg.t_ns)
        self._at(msg.step)
        x, y, w, _ = msg.region_xywh_px
        scale = w / msg.width_px  # preview px -> full-frame px
        self.rec.log(PREVIEW, rr.Transform3D(translation=[x, y, 0.0], scale=[scale, scale, 1.0]))
        self.rec.log(PREVIEW, image_archetype(msg))
        self.logged += 1

    def on_ended(self, msg: TrackEnded) -> None:
        self._lag(msg.t_ns)
        self._at(msg.step)
        symbols = msg.viterbi_symbols.get(msg.best, [])
        posterior = dict(zip(msg.grammars, msg.final_posterior, strict=True))
        text = (f"track {msg.track_id} ended at step {msg.step}: best {msg.best} "
                f"(p={posterior[msg.best]:.3f}, observed {msg.n_observed}/{msg.n_steps}); "
                f"viterbi {' '.join(symbols) or '-'}")
        others = {g: s for g, s in msg.viterbi_symbols.items() if g != msg.best}
        for g, s in sorted(others.items()):
            text += f"; {g}: {' '.join(s) or '-'}"
        self.rec.log(DECISIONS, rr.TextLog(text, level="INFO"))
        self.logged += 1
