"""``stare train-detector``: train an action detector on annotated clips with video.

::

    stare train-detector --data DIR --detector svm|hmm --out models/NAME [--test DIR]
                         [--step-frames 15] [--position-std PX] [--window-steps N]
                         [--words N] [--floor X] [--held-out F] [--seed K] [--no-progress]

``--data`` (repeatable) is a directory of clips: VIRAT annotation files with the
video next to them (``PREFIX.mp4``), as ``stare synth`` writes them. Every annotated
person is cropped per frame exactly as the ePTZ service does
(`stare.vision.detectors.dataset`), and every step in which it is visible is one sample
labelled with its true symbol; with several ``--position-std`` values every training
person is cropped once per value (the wider windows a less certain track gets, as
augmentation). The model is trained on all of ``--data``; the
confusion matrix (``confusion.csv``, for the parser's noisy-detector model) and the
test scores come from ``--test`` clips, or, without ``--test``, from a random
``--held-out`` fraction of the persons, which are then left out of the training.

It prints the scores on the training and held-out steps (top-1 accuracy, per-class
precision and recall, the confusion counts) and writes ``OUT/model.json``,
``OUT/arrays.npz`` and ``OUT/confusion.csv`` (see `stare.vision.detectors.storage`). A
tqdm bar on stderr counts the video frames read. Bad input prints one
``stare train-detector: error: ...`` line and exits with status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.args import fraction, non_negative, positive_float, positive_int

PROG = "stare train-detector"


#: `stare.vision.detectors.KINDS`, repeated so that ``stare --help`` does not import OpenCV.
KINDS = ("svm", "hmm")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", action="append", required=True, metavar="DIR",
                        help="directory of training clips (annotations + video). Repeatable")
    parser.add_argument("--detector", choices=KINDS, required=True, help="detector kind")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="model directory to write (e.g. models/NAME; created)")
    parser.add_argument("--test", action="append", default=None, metavar="DIR",
                        help="directory of held-out clips for the scores and the confusion "
                             "matrix (default: hold out --held-out of the persons). Repeatable")
    parser.add_argument("--step-frames", type=positive_int, default=15, metavar="F",
                        help="video frames per step (default 15)")
    parser.add_argument("--position-std", type=non_negative, action="append", default=None,
                        metavar="PX",
                        help="track position std given to propose_window (default 0: "
                             "ground-truth boxes). Repeatable: the training clips are "
                             "cropped once per value (wider windows as augmentation); the "
                             "held-out steps use the first")
    parser.add_argument("--window-steps", type=positive_int, default=None, metavar="N",
                        help="observed steps accumulated per sample (default: the feature "
                             "default)")
    parser.add_argument("--words", type=positive_int, default=None, metavar="N",
                        help="codebook size of each of the appearance and motion codebooks")
    parser.add_argument("--floor", type=positive_float, default=0.01, metavar="X",
                        help="smallest likelihood reported (default 0.01)")
    parser.add_argument("--held-out", type=fraction, default=0.25, metavar="F",
                        help="without --test: fraction of persons held out (default 0.25)")
    parser.add_argument("--seed", type=int, default=0, metavar="K", help="random seed")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _clips(directories: list[str]) -> list[Path]:
    from stare.virat import list_clips
    from stare.vision.detectors.dataset import clip_video

    clips = []
    for d in directories:
        found = list_clips(d)
        if not found:
            raise ValueError(f"{d}: no clips (*.viratdata.objects.txt) in this directory")
        for prefix in found:
            clip_video(prefix)  # fail before the long part
        clips += found
    return clips


def _read(clips: list[Path], features, terminals, args, what: str, std: float):
    import cv2
    from tqdm import tqdm

    from stare.vision.detectors import read_clip_steps
    from stare.vision.detectors.dataset import clip_video

    total = 0
    for prefix in clips:
        cap = cv2.VideoCapture(str(clip_video(prefix)))
        total += max(0, int(cap.get(cv2.CAP_PROP_FRAME_COUNT)))
        cap.release()
    bar = tqdm(total=total or None, unit="frame", desc=f"{PROG}: {what}", file=sys.stderr,
               disable=args.no_progress)
    try:
        return [ts for prefix in clips for ts in read_clip_steps(
            prefix, features, terminals, step_frames=args.step_frames,
            position_std_px=std, progress=bar.update)]
    finally:
        bar.close()


def run(args: argparse.Namespace) -> int:
    """Train an action detector (svm or hmm) on clips with video and annotations."""
    import dataclasses

    from stare.virat import TERMINALS
    from stare.vision.detectors import (
        ModelError,
        confusion_probabilities,
        evaluate,
        format_scores,
        save_detector,
        split_tracks,
        train_detector,
    )
    from stare.vision.features import FeatureConfig

    started = time.perf_counter()
    try:
        features = FeatureConfig()
        if args.window_steps is not None:
            features = dataclasses.replace(features, window_steps=args.window_steps)
        if args.words is not None:
            features = dataclasses.replace(features, hog_words=args.words,
                                           flow_words=args.words)
        train_clips = _clips(args.data)
        test_clips = _clips(args.test) if args.test else []
        stds = args.position_std or [0.0]
        views = [_read(train_clips, features, TERMINALS, args,
                       f"training clips, std {std:g} px", std) for std in stds]
        tracks = views[0]
        if test_clips:
            held_out = _read(test_clips, features, TERMINALS, args, "test clips", stds[0])
            held_what = f"test clips ({', '.join(p.name for p in test_clips)})"
        else:
            tracks, held_out = split_tracks(tracks, args.held_out, args.seed)
            held_what = f"held-out persons ({len(held_out)} of {len(tracks) + len(held_out)})"
        # The same persons, cropped with the other stds (never a held-out one).
        kept = {(t.clip, t.track_id) for t in tracks}
        tracks = tracks + [t for view in views[1:] for t in view if (t.clip, t.track_id) in kept]
        detector = train_detector(args.detector, tracks, TERMINALS, features,
                                  floor=args.floor, seed=args.seed)
    except (OSError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    trained = evaluate(detector, tracks)
    print(format_scores(trained, f"{args.detector} on its training steps (every std)"))
    print()
    training = {"detector": args.detector, "seed": args.seed, "step_frames": args.step_frames,
                "position_std_px": stds,
                "train_clips": [p.name for p in train_clips],
                "test_clips": [p.name for p in test_clips],
                "train": trained.to_json()}
    confusion = None
    if held_out:
        tested = evaluate(detector, held_out)
        print(format_scores(tested, f"{args.detector} on the {held_what}"))
        training["held_out"] = tested.to_json()
        confusion = confusion_probabilities(tested.counts)
    else:
        print(f"{PROG}: no held-out steps: confusion.csv not written", file=sys.stderr)
    try:
        out = save_detector(detector, args.out, confusion=confusion, training=training)
    except (OSError, ModelError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    size = sum(p.stat().st_size for p in out.iterdir() if p.is_file())
    print(f"\nwrote {out} ({size / 1024:.0f} KB) in {time.perf_counter() - started:.1f} s")
    return 0
