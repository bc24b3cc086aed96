"""Action detectors on ePTZ crops: one interface (`ActionDetector`), two kinds.

* ``svm`` (`SvmDetector`): bag-of-words step histograms, multiclass linear SVM,
  calibrated probabilities;
* ``hmm`` (`HmmDetector`): one Gaussian HMM per action over PCA-reduced per-crop
  descriptors, per-crop log-likelihoods through a softmax.

Both give a likelihood vector over the parser's terminals (`stare.virat.TERMINALS`),
summing to 1 with no entry below the floor. `train_detector` fits either kind from
clips read by `read_clip_steps`; `save_detector` / `load_detector` store a model as
JSON and arrays (see `stare.vision.detectors.storage`); `TrackActionDetector` is the
per-window state a service keeps.
"""

from stare.vision.detectors.base import ActionDetector, ModelError, TrackActionDetector
from stare.vision.detectors.dataset import TrackSteps, read_clip_steps, step_windows
from stare.vision.detectors.evaluation import (
    Scores,
    confusion_probabilities,
    format_confusion,
    format_scores,
)
from stare.vision.detectors.hmm import HmmDetector
from stare.vision.detectors.storage import (
    FORMAT,
    VERSION,
    load_detector,
    read_model_json,
    save_detector,
)
from stare.vision.detectors.svm import SvmDetector
from stare.vision.detectors.training import KINDS, evaluate, predict, split_tracks, train_detector

__all__ = [
    "FORMAT", "KINDS", "VERSION", "ActionDetector", "HmmDetector", "ModelError", "Scores",
    "SvmDetector", "TrackActionDetector", "TrackSteps", "confusion_probabilities", "evaluate",
    "format_confusion", "format_scores", "load_detector", "predict", "read_clip_steps",
    "read_model_json", "save_detector", "split_tracks", "step_windows", "train_detector",
]
