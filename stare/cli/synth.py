"""``stare synth``: render synthetic VIRAT-style parking-lot clips (video + annotations).

::

    stare synth --out DIR [--clips N] [--seconds S] [--size WxH] [--fps F] [--seed K]
                [--people P] [--walkers M] [--warmup S] [--figure-boxes] [--no-noise]
                [--no-progress]
    stare synth --annotations-only --out DIR [--clips N] [--seconds S] [--fps F]
                [--seed K] [--people P] [--walkers M] [--loiter P]

Clip ``i`` is written as ``DIR/SYNTH_{K}_{i:03d}.mp4`` plus its
``.viratdata.{objects,events,mapping}.txt`` files (`stare.virat.load_clip` reads
them) and is rendered from the seed ``(K, i)``, so the same arguments give the
same files and frames, and adding clips never changes the earlier ones.

Each clip starts with an empty-lot warm-up (``--warmup``, default 2 s but at most a
quarter of the clip, leaving at least 1 s): nobody is at a car yet, as when a camera is
installed before activity starts, so a tracker can learn the lot's background (walkers
may pass).
Person boxes cover the visible part of each person, as in VIRAT (``--figure-boxes``:
the whole drawn figure, legs hidden behind a car included).

``--annotations-only`` writes no video, only the annotation files of the
annotation-level generator (`stare.synth.annotations.make_annotation_set`, the sets
``stare eval --annotations`` and ``stare fit-durations`` read) with ``--people`` plus
``--walkers`` people at once, for the same names and seeds; ``--loiter P`` makes each
wander, with probability P, a heavy-tailed loiter of 20-240 s (off by default: the
default clips are unchanged).
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from stare.cli.args import non_negative, non_negative_int, positive_float, positive_int

PROG = "stare synth"
DEFAULT_WARMUP_SECONDS = 2.0


def frame_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in pixels, each at least 160."""
    parts = text.lower().split("x")
    try:
        width, height = (int(p) for p in parts)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a frame size like 1280x720, got {text!r}") from None
    if width < 160 or height < 160:
        raise argparse.ArgumentTypeError(f"the frame must be at least 160x160, got {text!r}")
    if width % 2 or height % 2:
        raise argparse.ArgumentTypeError(
            f"width and height must be even (mp4 needs it), got {text!r}")
    return width, height


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="output directory (created if needed)")
    parser.add_argument("--clips", type=positive_int, default=1, metavar="N",
                        help="number of clips (default 1)")
    parser.add_argument("--seconds", type=positive_float, default=20.0, metavar="S",
                        help="length of each clip in seconds (default 20)")
    parser.add_argument("--size", type=frame_size, default=(1280, 720), metavar="WxH",
                        help="frame size in pixels (default 1280x720)")
    parser.add_argument("--fps", type=positive_int, default=30, metavar="F",
                        help="frames per second (default 30)")
    parser.add_argument("--seed", type=non_negative_int, default=0, metavar="K",
                        help="seed (default 0); clip i uses (K, i)")
    parser.add_argument("--people", type=positive_int, default=4, metavar="P",
                        help="people busy at cars at any time (default 4)")
    parser.add_argument("--walkers", type=non_negative_int, default=2, metavar="M",
                        help="lanes of people walking through the lot (default 2)")
    parser.add_argument("--warmup", type=non_negative, default=None, metavar="S",
                        help="seconds of empty lot (no people at cars) at the start "
                             f"(default {DEFAULT_WARMUP_SECONDS:g}, at most a quarter of "
                             "the clip)")
    parser.add_argument("--figure-boxes", action="store_true",
                        help="person boxes around the whole drawn figure instead of its "
                             "visible part")
    parser.add_argument("--no-noise", action="store_true",
                        help="no sensor noise or illumination drift")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--annotations-only", action="store_true",
                        help="no video: annotation files of the annotation-level generator "
                             "with --people + --walkers people at once")
    parser.add_argument("--loiter", type=non_negative, default=0.0, metavar="P",
                        help="--annotations-only: each wander is, with probability P, a "
                             "loiter of 20-240 s (log-uniform: heavy-tailed, like real "
                             "people's; default 0)")


def run(args: argparse.Namespace) -> int:
    """Render synthetic parking-lot clips: mp4 video plus VIRAT annotation files."""
    from tqdm import tqdm

    from stare.synth import SceneSpec, check_scene, write_scene

    width, height = args.size
    if args.seconds < 1.0:
        print(f"{PROG}: error: --seconds must be at least 1 (every action or walk lasts at "
              f"least 1 s), got {args.seconds:g}", file=sys.stderr)
        return 2
    if args.annotations_only:
        return write_annotations(args)
    if args.loiter:
        print(f"{PROG}: error: --loiter is an option of --annotations-only (the rendered "
              "scenes do not loiter)", file=sys.stderr)
        return 2
    warmup = (max(0.0, min(DEFAULT_WARMUP_SECONDS, args.seconds / 4, args.seconds - 1))
              if args.warmup is None else args.warmup)
    specs = []
    try:
        for i in range(args.clips):
            specs.append(SceneSpec(width=width, height=height, fps=args.fps,
                                   seconds=args.seconds, seed=(args.seed, i),
                                   people=args.people, walkers=args.walkers,
                                   noise=not args.no_noise, warmup_seconds=warmup,
                                   visible_boxes=not args.figure_boxes))
        n_frames = check_scene(specs[0])
    except ValueError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"{PROG}: error: --out {out} exists and is not a directory", file=sys.stderr)
        return 2
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        print(f"{PROG}: error: cannot create the output directory {out}: {error.strerror}",
              file=sys.stderr)
        return 2
    if not out.is_dir() or not os.access(out, os.W_OK | os.X_OK):
        print(f"{PROG}: error: the output directory {out} is not writable", file=sys.stderr)
        return 2
    bar = tqdm(total=n_frames * args.clips, unit="frame", disable=args.no_progress,
               desc=PROG, file=sys.stderr)
    try:
        for i, spec in enumerate(specs):
            done = i * n_frames
            written = write_scene(out / f"SYNTH_{args.seed}_{i:03d}", spec,
                                  progress=lambda n, d=done: bar.update(d + n - bar.n))
            if args.no_progress:
                continue
            bar.write(f"wrote {written.video} and {written.prefix}.viratdata.*.txt")
    except (OSError, ValueError) as error:
        bar.close()
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    bar.close()
    return 0


def write_annotations(args: argparse.Namespace) -> int:
    """``--annotations-only``: `stare.synth.annotations.make_annotation_set` into ``--out``."""
    from stare.synth.annotations import make_annotation_set

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"{PROG}: error: --out {out} exists and is not a directory", file=sys.stderr)
        return 2
    try:
        clips = make_annotation_set(out, args.clips, people_at_once=args.people + args.walkers,
                                    seconds=args.seconds, fps=args.fps, seed=args.seed,
                                    loiter_probability=args.loiter)
    except (OSError, ValueError) as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    for clip in clips:
        print(f"wrote {clip.prefix}.viratdata.*.txt")
    return 0
