"""``stare eval --clips DIR [--pipeline FILE]``: the evaluation from pixels, its options
checked against the pipeline file's defaults."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.evaluate.report import write_report


def run_pixels(args: argparse.Namespace, policies: list[str]) -> int:
    """``stare eval --clips DIR [--pipeline FILE]``: `stare.evaluation.pixels.evaluate_pixels`."""
    from stare.cli.evaluate import PROG
    from stare.evaluation.pixel_features import PixelSettings
    from stare.evaluation.pixels import evaluate_pixels, format_cpu
    from stare.evaluation.scores import format_table
    from stare.grammar.model import GrammarError
    from stare.loop.inputs import InputError
    from stare.services.pipeline import pixel_settings
    from stare.vision.detectors import ModelError

    def fail(message: str) -> int:
        print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
        return 2

    if not args.clips:
        return fail("--pipeline evaluates from pixels: give --clips DIR (videos with their "
                    "VIRAT annotation files)")
    for flag, value in (("--annotations", args.annotations), ("--recording", args.recording),
                        ("--via-zenoh", args.via_zenoh), ("--camera", args.camera),
                        ("--substitution-rate", args.substitution_rate),
                        ("--jobs", args.jobs)):
        if value not in (None, False):
            return fail(f"{flag} is not an option of --clips (the detector is the trained "
                        "model; the truth comes from each clip's annotation files)")
    if args.confusion != "detector":
        return fail("--confusion is not an option of --clips (the model's confusion.csv is "
                    "used)")
    started = time.perf_counter()
    try:
        found = pixel_settings(args.pipeline) if args.pipeline else {}
    except ValueError as error:  # PipelineError
        return fail(error)
    given = {"grammars": args.grammars, "model": args.model, "budget": args.budget,
             "step_frames": args.step_frames, "min_mi": args.min_mi, "prune": args.prune,
             "max_states": args.max_states, "observation": args.observation,
             "phase_weight": args.phase_weight or None}
    chosen = {**found, **{k: v for k, v in given.items() if v is not None}}
    if not chosen.get("grammars"):
        return fail("--grammars is required (or a --pipeline whose parser node names them)")
    pixel_fields = ("step_frames", "crop_size", "margin", "std_gain", "crop_every", "crop_quality",
                    "preview_scale", "preview_quality", "preview_every", "min_hits",
                    "max_misses", "person_model")
    try:
        settings = PixelSettings(**{k: chosen[k] for k in pixel_fields if k in chosen})
        report = evaluate_pixels(
            args.clips, chosen["grammars"], policies, budget=chosen.get("budget", 1),
            seeds=args.seeds, tracks=args.tracks, model=chosen.get("model"), settings=settings,
            min_mi=chosen.get("min_mi", 0.0), prune=chosen.get("prune", 1e-12),
            max_states=chosen.get("max_states"), progress=not args.no_progress,
            observation=chosen.get("observation", "soft"),
            phase_weight=chosen.get("phase_weight", 0.0), group_prune=args.group_prune,
            merge_origins=args.merge_origins)
    except (InputError, GrammarError, ModelError, FileNotFoundError, NotADirectoryError,
            ValueError, TypeError) as error:
        return fail(error)
    write_report(report, Path(args.out), time.perf_counter() - started,
                 format_table(report), format_cpu(report))
    return 0
