"""Fit the HOG people detector's box calibration on one MOTChallenge sequence, check it on
another (`stare.vision.tracking.hog.fit_calibration`)::

    python -m benchmarks.hog_calibration ../shared/data/mot15/TUD-Campus \
        ../shared/data/mot15/TUD-Stadtmitte

The detector scans every whole frame (no foreground regions: the fit should not depend
on the background model). Prints the fitted `BoxCalibration` and, on both sequences, the
share of annotated boxes that some detection matches at IoU >= 0.5 and the mean IoU of
those matches, with the raw windows, the shipped calibration and the fitted one.
"""

from __future__ import annotations

import sys

import cv2
import numpy as np

from stare.evaluation.motchallenge import load_sequence
from stare.vision.tracking.assignment import iou_matrix
from stare.vision.tracking.hog import BoxCalibration, HogConfig, HogPeople, fit_calibration


def windows_and_truth(directory: str) -> tuple[list[np.ndarray], list[np.ndarray]]:
    seq = load_sequence(directory)
    hog = HogPeople(HogConfig())
    cap = cv2.VideoCapture(seq.frames)
    dets, gts = [], []
    index = 0
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        dets.append(hog.find_windows(frame, None))
        gts.append(np.array([b for _, b in seq.truth.boxes_at(index)]).reshape(-1, 4))
        index += 1
    return dets, gts


def matched(cal: BoxCalibration | None, dets, gts) -> tuple[float, float]:
    """(share of annotated boxes matched at IoU >= 0.5, mean IoU of the matches)."""
    hits, ious, total = 0, [], 0
    for d, g in zip(dets, gts, strict=True):
        total += len(g)
        if not len(d) or not len(g):
            continue
        best = iou_matrix(g, d if cal is None else cal.apply(d)).max(axis=1)
        hits += int((best >= 0.5).sum())
        ious.extend(best[best >= 0.5])
    return hits / max(total, 1), float(np.mean(ious)) if ious else 0.0


def main(fit_on: str, check_on: str) -> None:
    data = {name: windows_and_truth(name) for name in (fit_on, check_on)}
    fitted, pairs = fit_calibration(*data[fit_on])
    print(f"fitted on {fit_on} ({pairs} pairs): {fitted}")
    for name, (dets, gts) in data.items():
        for label, cal in (("raw windows", None), ("shipped", BoxCalibration()),
                           ("fitted", fitted)):
            share, iou = matched(cal, dets, gts)
            print(f"{name:<40} {label:<12} matched {share:.3f}  mean IoU {iou:.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
