"""Multi-object tracking scores (MOTA, IDF1, ID switches, ...) through ``motmetrics``.

`MotAccumulator.update(frame_index, truth, hypotheses)` records one frame; a truth and a
hypothesis box can be matched when their IoU is at least ``iou_threshold`` (0.5, the
MOTChallenge convention), with distance ``1 - IoU``. `summarize` scores several
accumulators and their union (``overall``) as `MotScores`.

The distance matrix is computed here rather than by ``motmetrics.distances.iou_matrix``,
which calls ``np.asfarray`` (removed in NumPy 2).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass

import numpy as np

from stare.vision.tracking.assignment import as_boxes, iou_matrix

#: motmetrics names of the figures `MotScores` reports, in its field order.
_METRICS = {
    "frames": "num_frames",
    "objects": "num_objects",
    "predictions": "num_predictions",
    "unique_objects": "num_unique_objects",
    "mota": "mota",
    "motp": "motp",
    "idf1": "idf1",
    "id_switches": "num_switches",
    "precision": "precision",
    "recall": "recall",
    "false_positives": "num_false_positives",
    "misses": "num_misses",
    "mostly_tracked": "mostly_tracked",
}
_COUNTS = {"frames", "objects", "predictions", "unique_objects", "id_switches",
           "false_positives", "misses", "mostly_tracked"}


def _motmetrics():
    # motmetrics 1.4 still uses pandas/numpy idioms that newer versions deprecate; those
    # warnings (and only those categories) are silenced around its calls.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        import motmetrics
    return motmetrics


@dataclass(frozen=True)
class MotScores:
    """CLEAR-MOT and identity scores of one clip (or of several: ``overall``).

    ``mota`` = 1 - (misses + false positives + id switches) / objects (may be negative);
    ``motp`` = mean IoU of the matched pairs (here 1 - motmetrics' distance); ``idf1``
    = identity F1 (global one-to-one id matching). NaN where undefined (no objects).
    """

    frames: int
    objects: int
    predictions: int
    unique_objects: int
    mota: float
    motp: float
    idf1: float
    id_switches: int
    precision: float
    recall: float
    false_positives: int
    misses: int
    mostly_tracked: int

    def as_dict(self) -> dict[str, float | int | None]:
        """JSON-ready (NaN as None)."""
        return {k: (None if isinstance(v, float) and math.isnan(v) else v)
                for k, v in asdict(self).items()}


def _pairs(items, what: str) -> tuple[list[int], np.ndarray]:
    """Ids and ``(n, 4)`` boxes from ``(id, box)`` pairs or objects with ``track_id`` and
    ``bbox_xywh_px`` (`stare.vision.tracking.TrackState`)."""
    ids: list[int] = []
    boxes = []
    for item in items:
        if hasattr(item, "track_id"):
            track_id, box = item.track_id, item.bbox_xywh_px
        else:
            track_id, box = item
        ids.append(int(track_id))
        boxes.append(box)
    if len(set(ids)) != len(ids):
        raise ValueError(f"{what} ids repeat within one frame: {sorted(ids)}")
    return ids, as_boxes(boxes, what)


class MotAccumulator:
    """Per-frame matches of one clip (a thin layer over ``motmetrics.MOTAccumulator``)."""

    def __init__(self, iou_threshold: float = 0.5) -> None:
        if not 0 < iou_threshold <= 1:
            raise ValueError(f"iou_threshold must be in (0, 1], got {iou_threshold!r}")
        self.iou_threshold = float(iou_threshold)
        self._acc = _motmetrics().MOTAccumulator(auto_id=False)
        self._last: int | None = None
        self.frames = 0

    def update(self, frame_index: int, truth: Iterable, hypotheses: Iterable) -> None:
        """Record frame ``frame_index`` (increasing): ``truth`` and ``hypotheses`` are
        ``(id, (x, y, w, h))`` pairs or `TrackState` objects, in the same pixel frame."""
        if isinstance(frame_index, bool) or not isinstance(frame_index, (int, np.integer)) \
                or frame_index < 0:
            raise ValueError(f"frame_index must be a non-negative integer, got {frame_index!r}")
        if self._last is not None and frame_index <= self._last:
            raise ValueError(f"frame_index {frame_index} does not follow {self._last}")
        self._last = int(frame_index)
        gt_ids, gt = _pairs(truth, "truth")
        hy_ids, hy = _pairs(hypotheses, "hypotheses")
        dist = 1.0 - iou_matrix(gt, hy)
        dist[dist > 1.0 - self.iou_threshold] = np.nan
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            warnings.simplefilter("ignore", DeprecationWarning)
            self._acc.update(gt_ids, hy_ids, dist, frameid=int(frame_index))
        self.frames += 1

    @property
    def accumulator(self):
        """The underlying ``motmetrics.MOTAccumulator``."""
        return self._acc


def summarize(accumulators: Mapping[str, MotAccumulator], *,
              overall: bool = True) -> dict[str, MotScores]:
    """`MotScores` per name, plus ``"overall"`` (all frames of all clips) if asked."""
    if not accumulators:
        raise ValueError("nothing to summarize: no accumulators")
    if overall and "overall" in accumulators:
        raise ValueError("'overall' is reserved for the combined scores")
    mm = _motmetrics()
    names = list(accumulators)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", RuntimeWarning)  # 0/0 for clips without objects
        table = mm.metrics.create().compute_many(
            [accumulators[n].accumulator for n in names], metrics=list(_METRICS.values()),
            names=names, generate_overall=overall)
    rows = dict(zip(names, names, strict=True))
    if overall:
        rows["overall"] = "OVERALL"
    out: dict[str, MotScores] = {}
    for name, label in rows.items():
        row = table.loc[label]
        values = {}
        for field_name, metric in _METRICS.items():
            v = float(row[metric])
            if field_name in _COUNTS:
                values[field_name] = 0 if math.isnan(v) else int(round(v))
            else:
                values[field_name] = v
        values["motp"] = 1.0 - values["motp"] if not math.isnan(values["motp"]) else math.nan
        out[name] = MotScores(**values)
    return out
