"""The live tracker: people in the blobs of the low-resolution view, a Kalman filter each.

`LiveTracker.update(frame_or_detections, frame_index)` handles one frame, like norfair's
``Tracker.update``, and returns the confirmed tracks as `TrackState` (full-resolution
pixels). Per frame:

1. every track's filter predicts ``frame_index - previous frame_index`` frames ahead
   (dropped frames widen the uncertainty instead of confusing the model);
   with ``protect_tracks``, the predicted boxes of the reported tracks are kept out of
   the background model's learning (`BlobDetector.detect`'s ``protect``), so a person
   standing at a trunk does not fade into the background while an open door, a trunk
   lid or a ghost does;
2. detections: the person windows (`persons.PersonWindows`, with ``person_model``) found
   in the `BlobDetector` blobs of the preview frame, or without a model the blobs' boxes,
   divided by the preview scale; or, with ``hog`` (``ssd``), OpenCV's HOG people
   detector (the SSDLite pedestrian network, `ssd.SsdPeople`) run in the blobs and
   around the tracks every ``every``-th frame (`LiveTracker._detect_people`; on the
   other frames the tracks coast and count no miss, and with
   ``foreground_with_detector`` the `BlobDetector` skips them too; ``foreground_scale``
   shrinks the preview the `BlobDetector` sees); or boxes handed in directly
   (already in full-resolution pixels);
3. merges (none with ``merge_overlap`` 0): a detection that covers at least
   ``merge_overlap`` of the predicted boxes of two or more confirmed tracks is people
   passing each other; those tracks coast on their prediction (no miss counted) and the
   merged blob updates nobody and starts nothing, so identities survive a crossing;
4. association (`assignment.associate`, Hungarian with IoU/distance gating, and with
   ``max_height_ratio`` no pair whose heights differ by more than that factor), confirmed
   tracks first, then tentative tracks on the detections left, so a new spurious track
   cannot take a confirmed track's detection. With a preview frame, each confirmed
   track keeps a running mean of its person's colours (`appearance`); when its matched
   detection has looked like someone else (``appearance_gate``) for
   ``appearance_frames`` frames in a row, the track ends and that detection is free to
   start a new one: a person got into a car and another got out of the same door, with
   no frame between them in which the door was empty. The appearance distance also
   weighs in the confirmed tracks' association cost (``look_weight``: people passing
   close keep their tracks). Then re-identification: the confirmed tracks still
   unmatched take the free detections that look like their person (within
   ``appearance_gate``) inside a much wider gate (``reid_distance`` diagonals, height
   within ``reid_size``): a person seen again after being hidden or missed for a while
   is rarely where the constant-velocity prediction has drifted to, and would
   otherwise start a new track (the looks: `looks.FrameLooks`);
5. matched tracks are updated; with a preview frame, a confirmed track whose blob has
   more than ``fit_ratio`` times the area of its last blob (it merged with an open door,
   a trunk lid, a carried box) or that has no blob (``fit_unmatched``: partly hidden or
   fading into the background) is measured instead by sliding a box of its last blob's
   size around its prediction to cover the most foreground (`blobs.fit_box`; foreground
   that has stayed unchanged, `BlobDetector.still`, counts ``still_weight``: a track
   whose person walked away from an open door or lid does not stay on it); unmatched
   tracks without such a fit count a miss per frame elapsed (and, with
   ``hold_size_on_miss``, stop changing size);
6. birth: an unmatched detection lying mostly outside every track's box starts a
   tentative track; it is confirmed after ``min_hits`` consecutive hits (with
   ``confirm_at_start``, at once on the first frame with detections);
7. reporting: a confirmed track is reported (and given the next id, 1, 2, ...) once its
   centre has moved ``min_travel`` box heights from where it was born. Car doors, trunk
   lids and "ghosts" (where a person stood when the background was learnt) make blobs
   that never go anywhere; people walk before and after they stand at a car. A track
   as slim as a standing person (``slim_aspect``, after ``slim_hits`` hits) is reported
   without travelling: someone who got out of a car and stays at it. Ids have
   no gaps from such blobs or from noise. A track flatter than ``report_min_aspect``
   (height / width) is not reported (nor given an id) while it is: people stand
   upright. A reported track that missed this frame is still returned (at its
   prediction) while it is standing (speed below ``still_speed_px``), for
   ``coast_report_frames`` frames, or for ``occluded_report_frames`` while it is
   hidden behind a person detected nearer the camera (``occluded_cover``,
   `cover.occluded`);
8. death: a tentative track after more than ``tentative_max_misses`` missed frames, a
   confirmed one after more than ``max_misses`` (``max_misses_still`` while standing:
   a person standing still fades into the background model and stops being detected
   but has not gone anywhere), or when its predicted centre has left the frame. Reported
   tracks that die are listed in `ended_track_ids`.

Steps 3 and 6-8 (merges, birth, confirmation and reporting, death) are
`lifecycle.TrackLifecycle`, which `LiveTracker` extends.
"""

from __future__ import annotations

import cv2
import numpy as np

from stare.vision.tracking.assignment import as_boxes, associate, iou_matrix
from stare.vision.tracking.blobs import BlobDetector, fit_box, mask_integral
from stare.vision.tracking.config import LiveTrackerConfig, TrackState, _check_scale, scaled_blobs
from stare.vision.tracking.cover import foreground_share, mark_occluded
from stare.vision.tracking.hog import HogPeople
from stare.vision.tracking.lifecycle import TrackLifecycle, _Track
from stare.vision.tracking.looks import FrameLooks
from stare.vision.tracking.persons import PersonWindowModel, PersonWindows
from stare.vision.tracking.ssd import SsdPeople

__all__ = ["LiveTracker", "LiveTrackerConfig", "TrackState"]


class LiveTracker(TrackLifecycle):
    """Multi-person tracker over a static view (see the module docstring).

    ``frame_size_wh``: the full-resolution frame size, to drop tracks that leave it; taken
    from the first frame (divided by the scale) when not given.
    """

    def __init__(self, config: LiveTrackerConfig | None = None, *,
                 frame_size_wh: tuple[int, int] | None = None) -> None:
        self.config = config or LiveTrackerConfig()
        c = self.config
        self.blobs = BlobDetector(c.blobs if c.foreground_scale == 1 else scaled_blobs(
            c.blobs, c.foreground_scale))
        self.persons = None if not c.person_model else PersonWindows(
            PersonWindowModel.load(c.person_model), threshold=c.person_threshold,
            overlap=c.person_overlap)
        # a person detector run every k-th frame (HOG or the SSDLite network), or None
        self.people = HogPeople(c.hog) if c.hog is not None \
            else SsdPeople(c.ssd) if c.ssd is not None else None
        self._tracked = 0  # frames handed in, for the HOG detector's every k-th
        self.frame_size_wh = frame_size_wh
        self._tracks: list[_Track] = []
        self._next_id = 1
        self._last_frame: int | None = None
        self.ended_track_ids: tuple[int, ...] = ()
        self.last_detections = np.zeros((0, 4))
        self._fit: tuple[np.ndarray, float] | None = None
        self._frame = None  # (preview, mask, scale) for the appearance gate
        self._steps = 0  # frames with detections handled, for confirm_at_start
        self._blob_frame: int | None = None  # the last frame the foreground model saw

    @property
    def last_frame_index(self) -> int | None:
        return self._last_frame

    def update(self, frame_or_detections, frame_index: int, *,
               scale: float | None = None) -> list[TrackState]:
        """Handle frame ``frame_index`` and return the reported tracks, by id.

        ``frame_or_detections``: a preview frame (a uint8 numpy array, ``(H, W, 3)`` BGR or
        ``(H, W)`` grey: blobs are found in it and scaled back by ``scale``), or detections
        (anything else: an ``(n, 4)`` array-like of ``(x, y, w, h)`` full-resolution
        boxes, possibly empty). ``frame_index`` must increase from call to call (gaps are
        dropped frames). ``scale``: preview px per full-res px (default
        ``config.preview_scale``). After the call `ended_track_ids` holds the reported
        tracks that died in it.
        """
        if isinstance(frame_index, bool) or not isinstance(frame_index, (int, np.integer)) \
                or frame_index < 0:
            raise ValueError(f"frame_index must be a non-negative integer, got {frame_index!r}")
        frame_index = int(frame_index)
        if self._last_frame is not None and frame_index <= self._last_frame:
            raise ValueError(f"frame_index {frame_index} does not follow the previous one "
                             f"({self._last_frame}): frames must come in increasing order")
        s = self.config.preview_scale if scale is None else _check_scale(scale)
        is_frame = isinstance(frame_or_detections, np.ndarray) \
            and frame_or_detections.dtype == np.uint8
        detections = None if is_frame else as_boxes(frame_or_detections, "detections")
        dt = 1 if self._last_frame is None else frame_index - self._last_frame
        for t in self._tracks:
            t.kf.predict(dt)
        if is_frame:
            frame = frame_or_detections
            protect = [np.asarray(t.kf.box_xywh) * s for t in self._tracks
                       if t.track_id is not None] if self.config.protect_tracks else []
            detecting = self.people is None or self._tracked % self.people.config.every == 0
            fs = self.config.foreground_scale
            small = frame
            if detecting or not self.config.foreground_with_detector:
                since = frame_index - self._blob_frame if self._blob_frame is not None else 1
                if fs != 1:
                    small = cv2.resize(frame, None, fx=fs, fy=fs, interpolation=cv2.INTER_AREA)
                boxes = self.blobs.detect(small, protect=[p * fs for p in protect],
                                          frames=since) / fs
                self._blob_frame = frame_index
            if self.people is not None:
                self._tracked += 1
                if not detecting:
                    # no detection this frame: the tracks coast on their prediction and
                    # count no miss (the foreground model has learnt the frame, unless
                    # foreground_with_detector: then it waits for the next detection's)
                    self._last_frame = frame_index
                    self.last_detections = np.zeros((0, 4))
                    if self.frame_size_wh is None:
                        self.frame_size_wh = (round(frame.shape[1] / s),
                                              round(frame.shape[0] / s))
                    return self.states()
                boxes = self._detect_people(frame, boxes, s)
            elif self.persons is not None and len(boxes):
                boxes = self.persons.find(boxes, self.blobs.mask, self.blobs.still,
                                          self.blobs.moved)
            boxes = boxes / s
            # the looks and the fit read the foreground model's maps at its own scale
            self._frame = (small, self.blobs.mask, s * fs) \
                if self.config.appearance_gate < 1 and self.blobs.mask is not None else None
            fits = self.config.fit_ratio > 1 and self.blobs.mask is not None
            self._fit = (mask_integral(self.blobs.mask, self.blobs.still, self.config.still_weight),
                         s * fs) if fits else None
            if self.frame_size_wh is None:
                self.frame_size_wh = (round(frame.shape[1] / s), round(frame.shape[0] / s))
        else:
            boxes = detections
            self._fit = None
            self._frame = None
        self._last_frame = frame_index
        self.last_detections = boxes
        self._step(boxes, dt)
        return self.states()

    def _detect_people(self, frame: np.ndarray, blobs: np.ndarray, s: float) -> np.ndarray:
        """People (HOG or SSDLite) in the blobs and around every live track's prediction (a person
        standing still fades from the foreground but is still there), in preview px; the
        whole frame while the background model is still being learnt. Away from the
        tracks, a detection needs the detector's ``min_foreground`` of foreground pixels."""
        hog = self.people
        if not self.blobs.ready:
            return hog.find(frame, None, s) if hog.config.whole_frame else np.zeros((0, 4))
        tracks = np.array([t.kf.box_xywh for t in self._tracks]).reshape(-1, 4) * s
        if not len(blobs) and not len(tracks):
            return np.zeros((0, 4))
        people = hog.find(frame, blobs, s, tracks=tracks)
        if not len(people) or hog.config.min_foreground <= 0:
            return people
        fill = foreground_share(mask_integral(self.blobs.mask),
                                people * self.config.foreground_scale)
        near = iou_matrix(people, tracks).max(axis=1) >= 0.3 if len(tracks) \
            else np.zeros(len(people), bool)
        return people[(fill >= hog.config.min_foreground) | near]

    def states(self, *, include_hidden: bool = False) -> list[TrackState]:
        """The tracks reported after the last frame (module docstring, step 7), by id;
        ``include_hidden`` adds every other live track (``track_id`` -1)."""
        c = self.config
        index = self._last_frame or 0
        out = [t.state(index) for t in self._tracks
               if include_hidden or (t.track_id is not None and self._upright(t) and (
                   t.misses <= c.coast_report_frames or t.still(c.still_speed_px)
                   or (t.occluded and t.misses <= c.occluded_report_frames)))]
        return sorted(out, key=lambda st: (st.track_id < 0, st.track_id))

    # --- one frame ----------------------------------------------------------------------

    def _step(self, boxes: np.ndarray, dt: int) -> None:
        c = self.config
        confirmed = [i for i, t in enumerate(self._tracks) if t.confirmed]
        tentative = [i for i, t in enumerate(self._tracks) if not t.confirmed]
        predicted = np.array([t.kf.box_xywh for t in self._tracks]).reshape(-1, 4)
        self._steps += 1
        merged_tracks, merged_dets = self._merges(predicted, confirmed, boxes)
        free = [j for j in range(len(boxes)) if j not in merged_dets]
        looks = FrameLooks(c, self._frame, boxes)
        matched: dict[int, int] = {}
        replaced: set[int] = set()  # tracks whose person someone else took the place of
        for group in ([i for i in confirmed if i not in merged_tracks], tentative):
            if not group or not free:
                continue
            extra = looks.costs([self._tracks[i] for i in group], free) \
                if group is not tentative and c.look_weight > 0 else None
            result = associate(predicted[group], boxes[free], min_iou=c.min_iou,
                               max_distance=c.max_distance, extra=extra,
                               max_height_ratio=c.max_height_ratio)
            strangers = []
            for ti, dj in result.matches:
                if looks.stranger(self._tracks[group[ti]], free[dj]):
                    strangers.append(free[dj])
                    replaced.add(group[ti])
                else:
                    matched[group[ti]] = free[dj]
            free = [free[j] for j in result.unmatched_detections] + strangers
            if group is not tentative and c.reid_distance > 0:
                lost = [i for i in group if i not in matched and i not in replaced]
                for a, j in looks.reidentify([self._tracks[i] for i in lost], free,
                                             predicted[lost]):
                    matched[lost[a]] = j
                    free.remove(j)
        for i, t in enumerate(self._tracks):
            measured = boxes[matched[i]] if i in matched else None
            detection = matched.get(i)
            if t.confirmed and i not in merged_tracks and self._fit is not None and (
                    (measured is None and c.fit_unmatched)
                    or (measured is not None and _larger(measured, t.size, c.fit_ratio))):
                measured, detection = self._fitted(t), None
            elif measured is not None:
                t.size = measured[2:].copy()
            if measured is not None:
                if not t.strange:
                    looks.remember(t, measured, detection)
                t.kf.update(measured)
                t.hits += 1
                t.misses = 0
                t.recent.append(True)
            elif i not in merged_tracks:
                t.misses += dt
                t.recent.append(False)
                if c.hold_size_on_miss:
                    t.kf.hold_size()
            self._promote(t)
        mark_occluded(self._tracks, c.occluded_cover)
        for i in replaced:  # its person is gone: it dies now, and frees its place
            self._tracks[i].misses = max(self._tracks[i].misses, c.max_misses + 1)
        self._births(boxes[free], skip=replaced)
        self._deaths()

    def _fitted(self, t: _Track):
        """`blobs.fit_box` around the track's predicted centre with the size of its last
        blob (not the predicted size, which a run of fits would let drift), in
        full-resolution px."""
        assert self._fit is not None
        integral, s = self._fit
        cx, cy = t.kf.x[0], t.kf.x[1]
        box = np.array([cx - t.size[0] / 2, cy - t.size[1] / 2, t.size[0], t.size[1]])
        got = fit_box(integral, box * s, search=self.config.fit_search,
                      min_fill=self.config.fit_min_fill)
        return None if got is None else np.asarray(got) / s


def _larger(box: np.ndarray, size: np.ndarray, ratio: float) -> bool:
    """``box`` has more than ``ratio`` times the area of a ``size`` (w, h) box."""
    return bool(box[2] * box[3] > ratio * size[0] * size[1])
