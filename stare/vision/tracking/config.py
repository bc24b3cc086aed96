"""`LiveTracker`'s settings (`LiveTrackerConfig`) and its output (`TrackState`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from stare.vision.tracking.blobs import BlobConfig
from stare.vision.tracking.hog import HogConfig
from stare.vision.tracking.kalman import KalmanNoise
from stare.vision.tracking.persons import default_model_dir
from stare.vision.tracking.ssd import SsdConfig

#: The detection sources `LiveTrackerConfig.for_detector` knows.
DETECTORS = ("windows", "blobs", "hog", "ssd")

#: Hits (tracked previews in a row) that confirm a track, and missed video frames that end
#: one: the defaults of the tracker service and of the evaluation from pixels too. Five
#: hits rather than three drop most of the short spurious tracks (a door swinging, a
#: half-hidden person's flicker) for a third of a second's delay at every 2nd frame.
MIN_HITS = 5
MAX_MISSES = 60


@dataclass(frozen=True)
class TrackState:
    """One track after a frame.

    ``bbox_xywh_px``: box in full-resolution pixels (top-left x, y, width, height), the
    filtered estimate (the prediction while coasting). ``position_std_px``: RMS standard
    deviation of the centre from the Kalman covariance. ``misses``: frames since the last
    detection (0 = detected in this frame). ``hits``: detections so far.
    """

    track_id: int
    bbox_xywh_px: tuple[float, float, float, float]
    position_std_px: float
    frame_index: int
    velocity_px_per_frame: tuple[float, float] = (0.0, 0.0)
    hits: int = 0
    misses: int = 0
    confirmed: bool = True


@dataclass(frozen=True)
class LiveTrackerConfig:
    """Settings of `LiveTracker`.

    ``preview_scale``: preview pixels per full-resolution pixel when `LiveTracker.update`
    gets no ``scale`` (0.5 = half-size preview). ``min_iou``/``max_distance``: the
    association gate (`assignment`). ``min_hits`` and ``confirm_window``: a track is
    confirmed once it has ``min_hits`` hits among its last ``confirm_window`` detection
    frames (0: ``min_hits``, i.e. that many in a row); a tentative track still dies
    after ``tentative_max_misses`` misses in a row.
    ``max_misses``/``tentative_max_misses``: missed frames tolerated before a confirmed /
    tentative track dies. ``merge_overlap`` (0 = off): see the module docstring, step 3.
    ``birth_max_overlap``: a detection with more than this fraction of its area inside a
    live track's box starts no track (a split blob of a tracked person).
    ``min_travel``, ``still_speed_px`` (px/frame; 0 = no standing rule),
    ``coast_report_frames``, ``max_misses_still``: reporting and death, module docstring
    steps 7 and 8. ``fit_ratio`` (1 = never fit), ``fit_unmatched``, ``fit_search``,
    ``fit_min_fill``: the mask fit of step 5 (see `blobs.fit_box`). ``protect_tracks``:
    step 1 (off: on the synthetic scene wrong tracks then keep their blobs alive).
    ``report_min_aspect``: a track whose box is flatter than this (height / width) is not
    reported (step 7): a person stands upright, an open trunk lid or door alone does not.
    ``slim_aspect`` (0 = off) and ``slim_hits``: a confirmed track at least this slim
    (height / width) with at least ``slim_hits`` hits is reported without having
    travelled (step 7): a person who got out of a car and stands at it is that slim,
    doors, lids and a person merged with them are not. ``still_weight``: how much a
    pixel of `BlobDetector.still` (foreground that has not changed for
    ``BlobConfig.still_frames`` frames: an open door or lid, a parked box) counts in the
    mask fit (step 5); at 0 a track whose person left a door or lid cannot stay on it
    by fitting: it misses and dies.

    ``person_model``: directory of a `persons.PersonWindowModel` (default: the one
    shipped in ``models/person-windows``): the detections are the person windows found
    in the blobs (`persons.PersonWindows`, windows scoring at least ``person_threshold``,
    overlapping by at most ``person_overlap`` IoU); None: the blobs' boxes themselves.
    ``hold_size_on_miss``: a track that misses stops changing size while it coasts
    (`kalman.BoxKalman.hold_size`), so a person hidden behind a car for a second keeps
    a box the gate can match again. ``appearance_gate`` (`appearance.distance`, 1 =
    off) and ``appearance_frames``: a confirmed track whose detections look like
    someone else for that many frames in a row ends there, and the detection starts a
    new track (module docstring, step 4). ``look_weight``: how much the appearance
    distance adds to a confirmed track's association cost (0: position only), so two
    people who pass close to each other keep their own tracks. ``reid_distance`` (in
    track diagonals, 0 = off) and ``reid_size``: the wide gate of the re-identification
    (step 4): a confirmed track left unmatched takes a free detection that looks like
    its person (within ``appearance_gate``) that far from its prediction and with a
    height within that factor of its own, instead of that person starting a new track.

    ``hog``: detect people with OpenCV's HOG people detector inside the foreground
    regions (`hog.HogPeople`, every ``hog.every``-th tracked frame, the filters coasting
    without a miss in between) instead of the person windows or blobs; None: off.
    ``ssd``: the same with the SSDLite pedestrian network (`ssd.SsdPeople`).
    ``occluded_cover`` (0 = off) and ``occluded_report_frames``: a confirmed track that
    missed while at least that share of its predicted box lies inside the box of a
    person detected in the same frame and nearer the camera (`cover.occluded`) is
    reported at its prediction for up to that many missed frames: people walk on
    behind others. ``confirm_at_start``: the tracks born on the first frame with
    detections are confirmed at once (nobody entered: they were there already).
    ``foreground_with_detector``: with ``hog`` or ``ssd``, the foreground model
    (`BlobDetector`) sees only the frames the detector runs on, learning at the same
    pace per second (its ``frames``): in between, only the Kalman filters predict.
    ``max_height_ratio`` (0 = off): a track and a detection whose heights differ by more
    than this factor are never associated (`assignment.cost_matrix`): the box of a
    person nearer the camera contains the prediction of one hidden behind them.
    ``foreground_scale``: the foreground model (`BlobDetector`) runs on the preview
    shrunk by this factor (with a person detector only; `scaled_blobs`): with ``hog`` or
    ``ssd`` it only picks the detector's regions and vets its detections, which a coarser
    mask does as well, at a quarter of the pixels for 0.5.

    The defaults are the best found on the default ``stare synth`` scene
    (docs/tracking.md): with person windows, doors, lids and merged blobs no longer come out as
    detections, so the rules that guarded against them (travel before reporting, the
    mask fit) cost more than they save and are off. `blob_boxes` gives the settings
    that were best with the blobs' boxes as detections.
    """

    preview_scale: float = 1.0
    blobs: BlobConfig = field(default_factory=BlobConfig)
    noise: KalmanNoise = field(default_factory=KalmanNoise)
    min_iou: float = 0.1
    max_distance: float = 0.5
    min_hits: int = MIN_HITS
    confirm_window: int = 0
    max_misses: int = MAX_MISSES
    tentative_max_misses: int = 1
    max_misses_still: int = 150
    still_speed_px: float = 0.0
    coast_report_frames: int = 2
    min_travel: float = 0.0
    merge_overlap: float = 0.5
    birth_max_overlap: float = 0.3
    fit_ratio: float = 1.0
    fit_unmatched: bool = False
    fit_search: float = 0.3
    fit_min_fill: float = 0.25
    protect_tracks: bool = False
    report_min_aspect: float = 1.0
    slim_aspect: float = 2.2
    slim_hits: int = 5
    still_weight: float = 0.0
    person_model: str | None = field(default_factory=lambda: str(default_model_dir()))
    person_threshold: float = 0.85
    person_overlap: float = 0.3
    hold_size_on_miss: bool = True
    appearance_gate: float = 0.66
    appearance_frames: int = 3
    look_weight: float = 1.5
    reid_distance: float = 2.0
    reid_size: float = 1.5
    hog: HogConfig | None = None
    ssd: SsdConfig | None = None
    occluded_cover: float = 0.0
    occluded_report_frames: int = 0
    confirm_at_start: bool = False
    foreground_with_detector: bool = False
    max_height_ratio: float = 0.0
    foreground_scale: float = 1.0

    @classmethod
    def for_detector(cls, detector: str, person_model: str = "",
                     **changes) -> LiveTrackerConfig:
        """The settings for a detection source: ``windows`` (the person-window model
        ``person_model``, `with_person_model`), ``blobs`` (`blob_boxes`) or ``hog``
        (`hog_people`) or ``ssd`` (`ssd_people`)."""
        if detector == "windows":
            return cls.with_person_model(person_model, **changes)
        if detector == "blobs":
            return cls.blob_boxes(**changes)
        if detector == "hog":
            return cls.hog_people(**changes)
        if detector == "ssd":
            return cls.ssd_people(**changes)
        raise ValueError(f"unknown detector {detector!r}: one of {', '.join(DETECTORS)}")

    @classmethod
    def hog_people(cls, **changes) -> LiveTrackerConfig:
        """The settings for the HOG people detector (`hog.HogPeople`), with ``changes``.

        Three hits confirm a track rather than five: the HOG detector is a person
        detector trained on real people, not a blob, and what it takes for a person
        away from the foreground never starts a track (``HogConfig.min_foreground``).
        Blobs of any size are searched (``max_area_fraction`` 1): a crowd close to the
        camera covers much of the view. The background model starts after 5 frames
        rather than 30: a person in the median image leaves a ghost blob, which costs
        the detector a scan but is no person to it (and while the model is learnt, the
        whole frame is scanned).
        """
        settings = {"person_model": None, "hog": HogConfig(), "min_hits": 3,
                    "blobs": BlobConfig(bootstrap_frames=5, max_area_fraction=1.0)}
        return cls(**{**settings, **changes})

    @classmethod
    def ssd_people(cls, **changes) -> LiveTrackerConfig:
        """The settings for the SSDLite pedestrian network (`ssd.SsdPeople`), the
        real-footage detector, with ``changes``.

        Chosen on TUD-Campus and TUD-Stadtmitte, each setting the same on both
        (docs/tracking.md): two hits in a row confirm a track (the network's detections
        are precise, a tentative track still dies at its first miss); a person may be
        born inside half of another's box (real people overlap, rendered doors do
        not); and the rules made for the rendered scene's blobs are off, each of which
        cost identities or precision on real people: the merge rule (a detection over
        two tracks made both coast: two people walking side by side are two
        detections here, not one blob; and the box of a person in front holds the
        predictions of those behind, which at any cover would then miss the person in
        front too), the wide re-identification (in a crowd it hands
        a lost track to a neighbour) and reporting a coasting track (its box drifts off
        the person); the look weighs less in the association cost (0.5: anything in
        0.25-1 scored the same, 1.5 a little worse). Two rules for people among
        people: a track that misses while 70 % of it is behind a person detected
        nearer the camera is reported at its prediction for up to 10 missed frames
        (it walks on behind them), and the people of the first frame are confirmed
        at once (they did not enter: the video started with them there). The
        foreground model runs only on the network's frames (it only picks the tiles and
        vets the detections: the same scores on both sequences, for a third less CPU
        per frame at 1280 x 720), at half the preview's size (the same scores, a
        quarter of its pixels). A track and a detection twice as tall or short as each
        other are never associated: in a group the nearer person's box holds the
        prediction of one behind, and one such pairing swapped identities on TUD-Campus
        whenever the detections moved by a thousandth of a pixel (MOTA 0.49 or 0.60 by
        chance; with the gate 0.60-0.61 whatever the noise).
        """
        settings = {"person_model": None, "ssd": SsdConfig(), "min_hits": 2,
                    "birth_max_overlap": 0.5, "merge_overlap": 0.0, "reid_distance": 0.0,
                    "look_weight": 0.5, "coast_report_frames": 0, "occluded_cover": 0.7,
                    "occluded_report_frames": 10, "confirm_at_start": True,
                    "foreground_with_detector": True, "max_height_ratio": 2.0,
                    "foreground_scale": 0.5,
                    "blobs": BlobConfig(bootstrap_frames=5, max_area_fraction=1.0)}
        return cls(**{**settings, **changes})

    @classmethod
    def with_person_model(cls, person_model: str, **changes) -> LiveTrackerConfig:
        """The settings for a ``person_model`` as services and pipelines name it: a model
        directory, ``''`` for the shipped one, ``'none'`` for `blob_boxes`."""
        if person_model == "none":
            return cls.blob_boxes(**changes)
        return cls(person_model=person_model or str(default_model_dir()), **changes)

    @classmethod
    def blob_boxes(cls, **changes) -> LiveTrackerConfig:
        """The settings that were best with the blobs' boxes as the detections (no
        person-window model), with ``changes`` applied."""
        settings = {"person_model": None, "min_hits": 3, "max_misses": 30, "min_travel": 0.5,
                    "fit_ratio": 2.5, "fit_unmatched": True, "report_min_aspect": 1.3,
                    "hold_size_on_miss": False, "appearance_gate": 1.0, "look_weight": 0.0,
                    "reid_distance": 0.0}
        return cls(**{**settings, **changes})

    def __post_init__(self) -> None:
        _check_scale(self.preview_scale)
        if self.confirm_window and self.confirm_window < self.min_hits:
            raise ValueError(f"confirm_window must be 0 or >= min_hits ({self.min_hits}), "
                             f"got {self.confirm_window!r}")
        for name in ("confirm_at_start", "foreground_with_detector"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name} must be True or False, got {getattr(self, name)!r}")
        if self.hog is not None and self.ssd is not None:
            raise ValueError("hog and ssd are two detectors: set at most one of them")
        if self.person_model is not None and (not isinstance(self.person_model, str)
                                              or not self.person_model):
            raise ValueError(f"person_model must be a model directory or None, "
                             f"got {self.person_model!r}")
        if not 0 < self.person_threshold < 1:
            raise ValueError(f"person_threshold must be in (0, 1), "
                             f"got {self.person_threshold!r}")
        if not 0 < self.appearance_gate <= 1:
            raise ValueError(f"appearance_gate must be in (0, 1] (1: off), "
                             f"got {self.appearance_gate!r}")
        if isinstance(self.appearance_frames, bool) \
                or not isinstance(self.appearance_frames, int) or self.appearance_frames < 1:
            raise ValueError(f"appearance_frames must be an integer >= 1, "
                             f"got {self.appearance_frames!r}")
        if not 0 <= self.person_overlap < 1:
            raise ValueError(f"person_overlap must be in [0, 1), got {self.person_overlap!r}")
        for name in ("min_hits", "max_misses", "tentative_max_misses", "max_misses_still",
                     "coast_report_frames", "slim_hits", "confirm_window",
                     "occluded_report_frames"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0 \
                    or (name == "min_hits" and value < 1):
                raise ValueError(f"{name} must be an integer >= {int(name == 'min_hits')}, "
                                 f"got {value!r}")
        if not (math.isfinite(self.fit_ratio) and self.fit_ratio >= 1):
            raise ValueError(f"fit_ratio must be >= 1 (1: never fit), got {self.fit_ratio!r}")
        for name in ("min_iou", "merge_overlap", "birth_max_overlap", "fit_min_fill",
                     "still_weight", "occluded_cover"):
            value = getattr(self, name)
            if not 0 <= value <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {value!r}")
        if not (isinstance(self.foreground_scale, (int, float))
                and 0.1 <= self.foreground_scale <= 1):
            raise ValueError(f"foreground_scale must be in [0.1, 1], got {self.foreground_scale!r}")
        if self.foreground_scale != 1 and self.hog is None and self.ssd is None:
            raise ValueError("foreground_scale below 1 needs a person detector (hog or ssd): "
                             "the person windows and blob boxes are read off the maps")
        if not (self.max_height_ratio == 0 or (math.isfinite(self.max_height_ratio)
                                               and self.max_height_ratio >= 1)):
            raise ValueError(f"max_height_ratio must be 0 (off) or >= 1, "
                             f"got {self.max_height_ratio!r}")
        if not (math.isfinite(self.reid_size) and self.reid_size >= 1):
            raise ValueError(f"reid_size must be >= 1 (a factor between heights), "
                             f"got {self.reid_size!r}")
        for name in ("max_distance", "still_speed_px", "min_travel", "fit_search",
                     "report_min_aspect", "slim_aspect", "look_weight", "reid_distance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be >= 0, got {value!r}")


def _check_scale(scale) -> float:
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) \
            or not math.isfinite(scale) or not 0 < scale <= 16:
        raise ValueError(f"the preview scale (preview px per full-res px) must be in (0, 16], "
                         f"got {scale!r}")
    return float(scale)


def scaled_blobs(blobs: BlobConfig, scale: float) -> BlobConfig:
    """``blobs`` for a foreground model run on frames shrunk by ``scale``: its pixel
    areas and kernels shrunk alike, so the same people make blobs (kernels odd: an even
    one is off-centre and shifts the mask)."""
    def kernel(px: int) -> int:
        return 2 * round((px * scale - 1) / 2) + 1 if px else 0
    return replace(blobs, min_area_px=blobs.min_area_px * scale * scale,
                   open_px=kernel(blobs.open_px), close_px=kernel(blobs.close_px))
