"""Person tracking on the low-resolution view, and ground truth behind the same interface.

Both trackers have ``update(frame_or_detections, frame_index) -> list[TrackState]`` and an
``ended_track_ids`` attribute (the confirmed tracks that died in the last call):

* `LiveTracker`: MOG2 blobs (`blobs`), a constant-velocity Kalman filter per track
  (`kalman`), Hungarian association with gating (`assignment`); boxes in full-resolution
  pixels, ``position_std_px`` from the filter's covariance.
* `GroundTruthTracker`: the persons of a VIRAT clip's annotation files.
"""

from stare.vision.tracking.assignment import Assignment, associate, cost_matrix, iou_matrix
from stare.vision.tracking.blobs import BlobConfig, BlobDetector
from stare.vision.tracking.groundtruth import GroundTruthTracker
from stare.vision.tracking.kalman import BoxKalman, KalmanNoise
from stare.vision.tracking.tracker import LiveTracker, LiveTrackerConfig, TrackState

__all__ = [
    "Assignment",
    "BlobConfig",
    "BlobDetector",
    "BoxKalman",
    "GroundTruthTracker",
    "KalmanNoise",
    "LiveTracker",
    "LiveTrackerConfig",
    "TrackState",
    "associate",
    "cost_matrix",
    "iou_matrix",
]
