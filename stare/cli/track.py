"""``stare track-eval``: the live tracker on a clip's video, scored against its annotations.

::

    stare track-eval CLIP_PREFIX_OR_DIR [--preview-scale 0.5] [--iou 0.5]
                     [--jpeg-quality Q] [--preview-every K] [--max-frames N]
                     [--detector windows|blobs|hog|ssd] [--person-model DIR|none]
                     [--ssd-model FILE.xml] [--write-mot FILE_OR_DIR] [--json]

For every clip (a VIRAT prefix, each clip of a directory, a MOTChallenge sequence
directory with ``seqinfo.ini``, or a directory of such sequences) the video
``PREFIX.mp4`` (or ``.avi``/``.mkv``/``.mov``; a sequence's ``NAME.mp4`` or its
``img1/`` frames) is decoded, each frame shrunk to the preview scale as the
ingest shrinks it (`stare.vision.previews`; with ``--jpeg-quality`` also JPEG-encoded
and decoded, as the preview travels on the wire) and handed to
`stare.vision.tracking.LiveTracker`; its confirmed tracks are scored against the persons
annotated in that exact frame (`stare.evaluation.mot`, IoU >= ``--iou``).
``--detector``: the tracker's detection source (`LiveTrackerConfig.for_detector`):
``windows`` (default; ``--person-model``: the person-window model, default the shipped
``models/person-windows``, ``none``: the blobs), ``blobs`` (the foreground blobs' boxes)
``hog`` (OpenCV's HOG people detector in the foreground) or ``ssd`` (the SSDLite
pedestrian network, `stare.vision.tracking.ssd`: the one for real footage). ``--write-mot``: the
reported tracks in MOTChallenge format, to FILE (one clip) or DIR/NAME.txt.
A MOTChallenge sequence's bad ground-truth lines are reported on stderr (file:line) and
skipped.
With ``--preview-every K`` only the frames the ingest's ``--preview-every K`` previews
(every K-th of each ``--step-frames`` step, from its first) are tracked and scored.
Prints a table per clip and overall (or ``--json``). Bad input exits 2 with one line.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path

from stare.cli.args import positive_float, positive_int

#: as stare.vision.tracking.config.DETECTORS (not imported here: the CLI starts fast)
DETECTORS = ("windows", "blobs", "hog", "ssd")

PROG = "stare track-eval"
VIDEO_SUFFIXES = (".mp4", ".avi", ".mkv", ".mov")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("clips", metavar="CLIP_PREFIX_OR_DIR",
                        help="a clip prefix (PREFIX.mp4 + PREFIX.viratdata.*.txt) or a "
                             "directory of clips")
    parser.add_argument("--preview-scale", type=positive_float, default=0.5, metavar="S",
                        help="preview size / full size the tracker works on (default 0.5)")
    parser.add_argument("--iou", type=positive_float, default=0.5, metavar="X",
                        help="IoU a track needs with a person to match it (default 0.5)")
    parser.add_argument("--jpeg-quality", type=positive_int, default=None, metavar="Q",
                        help="round-trip each preview through JPEG at quality Q (1-100)")
    parser.add_argument("--preview-every", type=positive_int, default=1, metavar="K",
                        help="track every K-th frame of each step, as the ingest's "
                             "--preview-every K (default 1)")
    parser.add_argument("--step-frames", type=positive_int, default=15, metavar="N",
                        help="frames per step, for --preview-every (default 15)")
    parser.add_argument("--max-frames", type=positive_int, default=None, metavar="N",
                        help="only the first N frames of each clip")
    parser.add_argument("--person-model", default="", metavar="DIR|none",
                        help="person-window model directory (default: models/person-windows;"
                             " none: the blobs' boxes)")
    parser.add_argument("--detector", choices=DETECTORS, default="windows",
                        help="detection source: person windows (default), the foreground "
                             "blobs, OpenCV's HOG people detector, or the SSDLite "
                             "pedestrian network (ssd: for real footage)")
    parser.add_argument("--ssd-model", default=None, metavar="FILE.xml",
                        help="--detector ssd: run this saved OpenVINO model of the network "
                             "(the INT8 one stare quantize-detector writes)")
    parser.add_argument("--write-mot", default=None, metavar="FILE_OR_DIR",
                        help="write the tracks in MOTChallenge format (FILE for one clip, "
                             "else DIR/NAME.txt)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def find_video(prefix: Path) -> Path:
    for suffix in VIDEO_SUFFIXES:
        path = Path(str(prefix) + suffix)
        if path.is_file():
            return path
    raise FileNotFoundError(f"no video for clip {prefix}: expected {prefix}.mp4 (or "
                            f"{', '.join(VIDEO_SUFFIXES[1:])}) next to its annotation files")


def clip_prefixes(location: str) -> list[Path]:
    """The clips a location names: MOTChallenge sequence directories (one, or those in a
    directory), the VIRAT clip prefixes of a directory, or the one clip a prefix (or
    file) names."""
    from stare.evaluation.motchallenge import is_sequence
    from stare.virat import clip_files, list_clips

    path = Path(location)
    if is_sequence(path):
        return [path]
    if path.is_dir():
        sequences = sorted(p for p in path.iterdir() if is_sequence(p))
        if sequences:
            return sequences
        prefixes = list_clips(path)
        if not prefixes:
            raise FileNotFoundError(f"{path} holds no VIRAT clip (*.viratdata.objects.txt) "
                                    f"and no MOTChallenge sequence (*/seqinfo.ini)")
        return prefixes
    return [clip_files(path).prefix]


def _source(prefix: Path):
    """(frames: a video or image pattern, truth with ``boxes_at``/``track_ids``)."""
    from stare.evaluation.motchallenge import is_sequence, load_sequence
    from stare.vision.tracking import GroundTruthTracker

    if is_sequence(prefix):
        seq = load_sequence(prefix)
        for issue in seq.truth.issues:
            print(f"{PROG}: warning: {issue}", file=sys.stderr)
        return seq.frames, seq.truth
    return find_video(prefix), GroundTruthTracker(prefix)


def track_clip(prefix: Path, *, preview_scale: float, iou: float = 0.5,
               jpeg_quality: int | None = None, max_frames: int | None = None,
               config=None, preview_every: int = 1, step_frames: int = 15) -> dict:
    """Run the live tracker on one clip's video (VIRAT prefix or MOTChallenge sequence);
    its `stare.evaluation.mot.MotAccumulator`, the reported tracks per frame
    (``tracks``) and run figures (frames, distinct track ids, people, frames per second,
    CPU ms per tracked frame: the tracker alone, decoding and preview excluded)."""
    from stare.evaluation.mot import MotAccumulator
    from stare.vision.previews import PreviewSettings, previews
    from stare.vision.tracking import LiveTracker, LiveTrackerConfig

    video, truth = _source(prefix)
    tracker = LiveTracker(config or LiveTrackerConfig(preview_scale=preview_scale))
    acc = MotAccumulator(iou)
    settings = PreviewSettings(scale=preview_scale, every=preview_every,
                               step_frames=step_frames, jpeg_quality=jpeg_quality)
    ids: set[int] = set()
    tracks: list[tuple[int, list]] = []
    started = time.perf_counter()
    cpu = 0.0
    frames = tracked = 0
    for index, preview, scale in previews(video, settings, max_frames=max_frames):
        t0 = time.process_time()
        states = tracker.update(preview, index, scale=scale)
        cpu += time.process_time() - t0
        ids.update(s.track_id for s in states)
        acc.update(index, truth.boxes_at(index), states)
        tracks.append((index, states))
        frames, tracked = index + 1, tracked + 1
    elapsed = time.perf_counter() - started
    if frames == 0:
        raise ValueError(f"{video}: no frame could be decoded")
    return {"accumulator": acc, "frames": frames, "track_ids": len(ids),
            "people": len(truth.track_ids), "fps": frames / elapsed if elapsed > 0 else 0.0,
            "tracker_ms": 1000 * cpu / tracked, "tracks": tracks}


def _write_mot(target: str, runs: dict[str, dict]) -> None:
    from stare.evaluation.motchallenge import write_boxes

    path = Path(target)
    if not path.is_dir() and len(runs) > 1:
        raise ValueError(f"--write-mot {target}: {len(runs)} clips need a directory")
    for name, r in runs.items():
        out = path / f"{name}.txt" if path.is_dir() else path
        write_boxes(out, r["tracks"])
        print(f"{PROG}: wrote {out}", file=sys.stderr)


def _fmt(value, spec: str = ".3f") -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    return format(value, spec)


def format_table(rows: dict[str, dict]) -> str:
    head = (f"{'clip':<24} {'frames':>6} {'people':>6} {'tracks':>6} {'MOTA':>7} {'IDF1':>6} "
            f"{'IDsw':>5} {'prec':>6} {'recall':>6} {'MT':>4} {'MOTP':>6} {'fps':>6} {'ms':>6}")
    lines = [head, "-" * len(head)]
    for name, r in rows.items():
        lines.append(
            f"{name:<24} {r['frames']:>6} {r.get('people', '-'):>6} {r.get('track_ids', '-'):>6} "
            f"{_fmt(r['mota']):>7} {_fmt(r['idf1']):>6} {r['id_switches']:>5} "
            f"{_fmt(r['precision']):>6} {_fmt(r['recall']):>6} {r['mostly_tracked']:>4} "
            f"{_fmt(r['motp']):>6} {_fmt(r.get('fps'), '.0f'):>6} "
            f"{_fmt(r.get('tracker_ms'), '.1f'):>6}")
    return "\n".join(lines)


def _config(args: argparse.Namespace):
    from dataclasses import replace

    from stare.vision.tracking import LiveTrackerConfig

    config = LiveTrackerConfig.for_detector(args.detector, args.person_model,
                                            preview_scale=args.preview_scale)
    if args.ssd_model is None:
        return config
    if config.ssd is None:
        raise ValueError("--ssd-model is a model of the SSDLite network: it needs --detector ssd")
    return replace(config, ssd=replace(config.ssd, model=args.ssd_model))


def run(args: argparse.Namespace) -> int:
    """Score the live tracker against a clip's annotations (MOTA, IDF1, ID switches)."""
    from threadpoolctl import threadpool_limits

    from stare.evaluation.mot import summarize

    # as the tracker service: BLAS worker threads only add spinning to the perceptron's
    # small products (stare.services.runtime.config.limit_blas_threads)
    threadpool_limits(limits=1, user_api="blas")

    if args.preview_scale > 1 or args.iou > 1:
        print(f"{PROG}: error: --preview-scale and --iou must be in (0, 1]", file=sys.stderr)
        return 2
    if args.jpeg_quality is not None and args.jpeg_quality > 100:
        print(f"{PROG}: error: --jpeg-quality must be in 1..100", file=sys.stderr)
        return 2
    runs: dict[str, dict] = {}
    try:
        for prefix in clip_prefixes(args.clips):
            runs[prefix.name] = track_clip(
                prefix, preview_scale=args.preview_scale, iou=args.iou,
                jpeg_quality=args.jpeg_quality, max_frames=args.max_frames,
                preview_every=args.preview_every, step_frames=args.step_frames,
                config=_config(args))
        if args.write_mot:
            _write_mot(args.write_mot, runs)
    except (FileNotFoundError, ValueError, OSError) as error:
        print(f"{PROG}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    scores = summarize({name: r["accumulator"] for name, r in runs.items()})
    rows: dict[str, dict] = {}
    for name, s in scores.items():
        row = s.as_dict()
        if name in runs:
            row.update({k: runs[name][k] for k in ("track_ids", "people", "fps",
                                                   "tracker_ms")})
        rows[name] = row
    if args.json:
        print(json.dumps({"preview_scale": args.preview_scale, "iou": args.iou,
                          "jpeg_quality": args.jpeg_quality,
                          "preview_every": args.preview_every, "detector": args.detector,
                          "person_model": args.person_model or "default", "clips": rows},
                         indent=1,
                         allow_nan=False))
    else:
        print(format_table(rows))
    return 0
