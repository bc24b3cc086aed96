"""Pixels: video sources, previews, ePTZ windows, crop features, tracking and the
trained action detectors.

Modules: `video` (files, frame directories, generators, pacing), `live` (cameras,
streams, read-ahead), `sources` (a source from its name), `previews` (the tracker's
low-resolution frames), `windows` (ePTZ crop windows), `features` (crop descriptors);
subpackages `tracking` and `detectors`.

May import: numpy, OpenCV, scikit-learn, hmmlearn and `stare.virat` (annotations that
training reads); never the loop, the evaluation or the services.
"""
