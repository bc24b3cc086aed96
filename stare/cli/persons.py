"""``stare train-persons``: learn the tracker's person-window model from generated clips.

::

    stare train-persons --data DIR [--data DIR ...] --out models/person-windows
                        [--test DIR ...] [--preview-scale 0.5] [--preview-every 2]
                        [--step-frames 15] [--jpeg-quality 95 | --raw] [--hidden 32]
                        [--threshold 0.85] [--seed 0] [--no-progress]

``--data``/``--test`` (repeatable): directories of clips (VIRAT annotation files with
the video next to them, as ``stare synth`` writes them) or clip prefixes. The previews
are made as the ingest makes them (scale, every k-th frame of a step, JPEG round trip;
`stare.vision.tracking.person_training`). Prints the sample counts, and with ``--test`` the
share of the annotated boxes found (IoU >= 0.5) by the foreground blobs and by the
person windows, and how many of their boxes are right; writes ``OUT/model.json`` (with
those figures) and ``OUT/arrays.npz``. Bad input: one ``stare train-persons: error:
...`` line, exit status 2.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.args import fraction, positive_int

PROG = "stare train-persons"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--data", action="append", required=True, metavar="DIR",
                        help="training clips (directory or clip prefix). Repeatable")
    parser.add_argument("--test", action="append", default=[], metavar="DIR",
                        help="held-out clips for the detection scores. Repeatable")
    parser.add_argument("--out", required=True, metavar="DIR", help="model directory to write")
    parser.add_argument("--preview-scale", type=fraction, default=0.5, metavar="S",
                        help="preview size / full size (default 0.5, as the ingest)")
    parser.add_argument("--preview-every", type=positive_int, default=2, metavar="K",
                        help="preview every K-th frame of a step (default 2, as the ingest)")
    parser.add_argument("--step-frames", type=positive_int, default=15, metavar="N",
                        help="frames per step (default 15)")
    quality = parser.add_mutually_exclusive_group()
    quality.add_argument("--jpeg-quality", type=positive_int, default=95, metavar="Q",
                         help="JPEG round trip of each preview at quality Q (default 95)")
    quality.add_argument("--raw", action="store_true", help="no JPEG round trip")
    parser.add_argument("--hidden", type=positive_int, default=32, metavar="N",
                        help="hidden units of the perceptron (default 32)")
    parser.add_argument("--threshold", type=fraction, default=0.85, metavar="P",
                        help="window score kept, for the test scores (default 0.85, the "
                             "tracker's)")
    parser.add_argument("--seed", type=int, default=0, help="sampling and training seed")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _clips(locations: list[str]) -> list[tuple[Path, Path]]:
    from stare.cli.track import clip_prefixes, find_video

    return [(p, find_video(p)) for loc in locations for p in clip_prefixes(loc)]


def run(args: argparse.Namespace) -> int:
    """Learn the tracker's person-window model (stare.vision.tracking.persons) from clips."""
    import numpy as np
    from tqdm import tqdm

    from stare.vision.tracking.person_training import (
        PreviewSettings,
        Samples,
        collect,
        detection_scores,
        fit,
    )
    from stare.vision.tracking.persons import PersonWindows

    if args.jpeg_quality > 100:
        print(f"{PROG}: error: --jpeg-quality must be in 1..100", file=sys.stderr)
        return 2
    settings = PreviewSettings(scale=args.preview_scale, every=args.preview_every,
                               step_frames=args.step_frames,
                               jpeg_quality=None if args.raw else args.jpeg_quality)
    try:
        train, test = _clips(args.data), _clips(args.test)
    except (FileNotFoundError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    bar = tqdm(unit="preview", desc=PROG, file=sys.stderr, disable=args.no_progress)
    started = time.perf_counter()
    samples = Samples()
    rng = np.random.default_rng(args.seed)
    try:
        for prefix, video in train:
            collect(prefix, video, samples, settings=settings, rng=rng, progress=bar.update)
        features, labels = samples.arrays()
        print(f"{len(train)} training clip(s): {len(labels)} windows, "
              f"{int(labels.sum())} person", flush=True)
        meta = {"data": [p.name for p, _ in train], "settings": vars(settings),
                "windows": int(len(labels)), "person_windows": int(labels.sum()),
                "seed": args.seed, "hidden": args.hidden}
        model = fit(features, labels, hidden=args.hidden, seed=args.seed, meta=meta)
        if test:
            finder = PersonWindows(model, threshold=args.threshold)
            total = {"truth": 0, "blobs": {"found": 0, "boxes": 0},
                     "windows": {"found": 0, "boxes": 0}}
            for prefix, video in test:
                one = detection_scores(prefix, video, finder, settings=settings,
                                       progress=bar.update)
                total["truth"] += one["truth"]
                for k in ("blobs", "windows"):
                    for f in ("found", "boxes"):
                        total[k][f] += one[k][f]
            figures = {k: {"recall": total[k]["found"] / max(1, total["truth"]),
                           "precision": total[k]["found"] / max(1, total[k]["boxes"])}
                       for k in ("blobs", "windows")}
            model.meta.update(test=[p.name for p, _ in test], threshold=args.threshold,
                              test_scores=figures)
            for k, f in figures.items():
                print(f"test ({total['truth']} annotated boxes): {k:8s} found "
                      f"{f['recall']:.3f}, right {f['precision']:.3f}")
    except (FileNotFoundError, ValueError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2
    finally:
        bar.close()
    try:
        model.save(args.out)
    except OSError as exc:
        print(f"{PROG}: error: cannot write {args.out}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}/model.json and arrays.npz "
          f"({time.perf_counter() - started:.0f} s)")
    return 0
