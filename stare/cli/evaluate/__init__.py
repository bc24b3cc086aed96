"""``stare eval``: compare attention policies on annotated clips with a simulated detector.

::

    stare eval --annotations DIR [--annotations DIR ...] --grammars pipelines/virat/grammars
               --policies mmia,mea,all,random,round-robin,revisit --budget 1 --seeds 5 --out OUT
               [--step-frames 15] [--min-mi X] [--prune X] [--max-states N]
               [--confusion detector|identity] [--substitution-rate R] [--no-progress]
               [--observation soft|report] [--via-zenoh]
               [--score sentence|thesis] [--activities NAME,NAME]
    stare eval --recording FILE.mcap --annotations CLIP ... (the recorded tracks, the clip's
               truth: `stare.evaluation.recording`)
    stare eval --pipeline pipelines/virat-synthetic.yaml --clips DIR
               [--tracks groundtruth|live] [--model DIR] --policies ... --out OUT
               (from pixels: the clips' videos, ePTZ crops and the trained detector,
               `stare.evaluation.pixels`)

With ``--clips`` the pipeline file (optional) gives the defaults: the grammar
directory, ``prune``, ``max_states`` and ``observation`` of its parser node, the ``model``
of its detector node, ``budget``/``min_mi``/``phase_weight`` of its attention node,
``step_frames`` and the preview settings of its ingest node, the window settings of its
eptz node and
``min_hits``/``max_misses`` of its tracker node; the command-line flags override them
(``--grammars``, ``--model``, ``--budget``, ``--step-frames``, ``--min-mi``, ``--prune``,
``--max-states``, ``--observation``, ``--phase-weight``). Without a pipeline:
``--grammars`` is required and the model defaults to the shipped one. ``--tracks``
defaults to ``groundtruth``. The report adds per policy ``cpu`` (detector CPU seconds;
see `stare.evaluation.pixels`), printed after the table.

Runs `stare.evaluation.annotations.evaluate` (the service handlers in one process, see
there for the metrics), or with ``--via-zenoh`` `stare.services.evaluation.evaluate_via_zenoh`
(the same runs through the service processes and a router on loopback: the same report,
much slower), and writes

``OUT/report.json``
    the report (sorted keys, the settings included, per-seed and per-track
    results; no timings, so the same arguments give the same file);
``OUT/roc.png``
    ROC curves, one per policy: one panel per grammar (one-vs-rest) and the
    macro average, pooled over seeds.

The thesis's protocol (section 6.3): ``--score thesis`` scores each track by its Viterbi
log-likelihood per observation and only the tracks of the grammars' activities (ROC drawn
as Fig. 6.4: one panel, one curve per policy), ``--activities delivery,collection`` keeps
only those grammars of the directory, and the policy ``mmia-thesis`` is the thesis's MI
estimate; the three run in process (``--annotations``), not with ``--recording`` or
``--clips``, and only ``mmia-thesis`` with ``--via-zenoh`` (the parser service's
``--information thesis``).

It prints the table of means and the run time, with a tqdm progress bar on
stderr (after a line saying how many runs and steps on how many processes; the bar's
time left is the ETA). ``--jobs N`` runs the policy x seed x clip runs in N processes
(default: every core; `stare.evaluation.parallel`, the same report as one). Bad input
prints one ``stare eval: error: ...`` line and exits with status 2.

This package's ``__init__`` holds the options and the in-process runs; the evaluation from
pixels is `stare.cli.evaluate.pixels`, the files written and lines printed
`stare.cli.evaluate.report`, the thesis's protocol `stare.cli.evaluate.thesis`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.args import non_negative, non_negative_int, positive_int
from stare.cli.evaluate.pixels import run_pixels
from stare.cli.evaluate.report import calls_saved, plot_roc, timing_line, write_report

__all__ = [
    "PROG",
    "add_arguments",
    "calls_saved",
    "plot_roc",
    "run",
    "run_pixels",
    "show_annotation_issues",
    "timing_line",
    "write_report",
]

PROG = "stare eval"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--annotations", action="append", default=None, metavar="DIR",
                        help="a directory of VIRAT annotation files (every clip in it) or one "
                             "clip's prefix. Repeatable")
    parser.add_argument("--grammars", default=None, metavar="DIR",
                        help="directory of activity grammars (*.scfg); each is named after its "
                             "file stem, which is the activity label it scores")
    parser.add_argument("--policies", default="mmia,mea,all,random,round-robin,revisit",
                        metavar="P,P,...", help="comma-separated policies (default: all six)")
    parser.add_argument("--budget", type=positive_int, default=None, metavar="B",
                        help="tracks observed per step (default 1; 'all' ignores it)")
    parser.add_argument("--seeds", type=positive_int, default=5, metavar="N",
                        help="seeds 0 .. N-1 (default 5; see --first-seed)")
    parser.add_argument("--first-seed", type=non_negative_int, default=0, metavar="K",
                        help="start the seeds at K: seeds K .. K+N-1 (default 0), to add "
                             "seeds to an earlier run's without running its seeds again")
    parser.add_argument("--out", required=True, metavar="OUT",
                        help="output directory for report.json and roc.png (created)")
    parser.add_argument("--step-frames", type=positive_int, default=None, metavar="F",
                        help="video frames per step (default 15)")
    parser.add_argument("--min-mi", type=non_negative, default=None, metavar="X",
                        help="mmia/mea do not observe a track whose MI is below X bits "
                             "(default 0)")
    parser.add_argument("--phase-weight", type=non_negative, default=0.0, metavar="W",
                        help="mmia scores MI + W x H x phase information (default 0: the "
                             "thesis's MMIA; in process: --annotations or --clips)")
    parser.add_argument("--prune", type=non_negative, default=None, metavar="X",
                        help="parser beam: drop states below X times the best (default 1e-12)")
    parser.add_argument("--max-states", type=positive_int, default=None, metavar="N",
                        help="parser cap on origins per dotted rule and column (default none)")
    parser.add_argument("--confusion", choices=("detector", "identity"), default="detector",
                        help="detector model in the beliefs' predictions: the simulated "
                             "detector's substitution confusion (default) or identity")
    parser.add_argument("--observation", choices=("soft", "report"), default=None,
                        help="how detector outputs update the beliefs: soft (as likelihoods, "
                             "the thesis; default) or report (the top score's confusion row, "
                             "the update the MI assumes; with --clips: the pipeline's parser "
                             "setting by default)")
    parser.add_argument("--substitution-rate", type=non_negative, default=None, metavar="R",
                        help="simulated detector's substitution rate (default 0.2)")
    parser.add_argument("--score", choices=("sentence", "thesis"), default="sentence",
                        help="tracks' final scores: the whole-sentence posterior (default) or "
                             "the thesis's Viterbi log-likelihood per observation, over the "
                             "tracks of the grammars' activities only")
    parser.add_argument("--activities", default=None, metavar="NAME,NAME",
                        help="only these grammars of --grammars (by file stem), e.g. the "
                             "thesis's delivery,collection")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.add_argument("--jobs", type=positive_int, default=None, metavar="N",
                        help="--annotations and --recording: processes running the policy x "
                             "seed x clip runs at once (default: every core this process may "
                             "use; the report is the same as with 1)")
    parser.add_argument("--via-zenoh", action="store_true",
                        help="run every clip, policy and seed through the service processes "
                             "over a Zenoh router on 127.0.0.1 (same report, slower)")
    parser.add_argument("--recording", metavar="FILE.mcap", default=None,
                        help="evaluate on the tracks of a recorded session (stare replay's "
                             "input) instead of the clip's; --annotations is then the one clip "
                             "it was recorded from, the truth (see stare.evaluation.recording)")
    parser.add_argument("--camera", default=None, metavar="CAM",
                        help="--recording: whose tracks, when it holds several cameras'")
    parser.add_argument("--clips", action="append", default=None, metavar="DIR",
                        help="evaluate from pixels: a directory of clips (PREFIX.mp4 next to "
                             "its VIRAT annotation files, as `stare synth` writes) or one "
                             "clip's prefix. Repeatable")
    parser.add_argument("--pipeline", default=None, metavar="FILE",
                        help="--clips: the pipeline file giving the defaults (grammars, "
                             "model, step frames, budget, parser beam, window settings)")
    parser.add_argument("--tracks", choices=("groundtruth", "live"), default="groundtruth",
                        help="--clips: the annotated persons (default) or the live tracker's "
                             "tracks on the preview")
    parser.add_argument("--model", default=None, metavar="DIR",
                        help="--clips: the detector model directory (default: the pipeline's "
                             "detector model, else models/svm-synthetic)")


def run(args: argparse.Namespace) -> int:
    """Evaluate attention policies on annotated clips; write report.json and roc.png."""
    from stare.attention.policies import KNOWN_POLICIES as POLICIES
    from stare.evaluation.annotations import evaluate
    from stare.evaluation.scores import format_table
    from stare.grammar.model import GrammarError
    from stare.loop.inputs import InputError

    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    unknown = [p for p in policies if p not in POLICIES]
    if unknown or not policies:
        what = f"unknown policy {unknown[0]!r}" if unknown else "no policies"
        print(f"{PROG}: error: {what}; choose from {', '.join(POLICIES)}", file=sys.stderr)
        return 2
    thesis_only = [f for f, on in (("--score thesis", args.score != "sentence"),
                                   ("--activities", args.activities),
                                   ("mmia-thesis", "mmia-thesis" in policies)) if on]
    if args.via_zenoh and not args.recording:
        # The parser service computes the thesis's MI (--information), not its score.
        thesis_only = [f for f in thesis_only if f != "mmia-thesis"]
    if thesis_only and (args.clips or args.pipeline or args.recording or args.via_zenoh):
        print(f"{PROG}: error: {thesis_only[0]} runs in process on --annotations only (not "
              "--clips, --recording or --via-zenoh)", file=sys.stderr)
        return 2
    if args.clips or args.pipeline:
        return run_pixels(args, policies)
    if args.model or args.tracks != "groundtruth":
        print(f"{PROG}: error: --model and --tracks are options of --clips (evaluation from "
              "pixels)", file=sys.stderr)
        return 2
    missing = [f for f, v in (("--annotations", args.annotations), ("--grammars", args.grammars))
               if not v]
    if missing:
        print(f"{PROG}: error: {' and '.join(missing)} required (or --clips to evaluate "
              "from pixels)", file=sys.stderr)
        return 2
    for name, default in (("budget", 1), ("step_frames", 15), ("min_mi", 0.0),
                          ("prune", 1e-12)):
        if getattr(args, name) is None:
            setattr(args, name, default)
    detector = {}
    if args.substitution_rate is not None:
        if args.substitution_rate > 1:
            print(f"{PROG}: error: --substitution-rate must be in [0, 1]", file=sys.stderr)
            return 2
        detector["substitution_rate"] = args.substitution_rate
    if args.prune >= 1:
        print(f"{PROG}: error: --prune must be in [0, 1)", file=sys.stderr)
        return 2
    started = time.perf_counter()
    run_evaluation, failures = evaluate, ()
    extra = {}
    if args.phase_weight:
        if args.recording or args.via_zenoh:
            print(f"{PROG}: error: --phase-weight is an option of the in-process "
                  "evaluations (--annotations, --clips; not --recording or --via-zenoh)",
                  file=sys.stderr)
            return 2
        extra["phase_weight"] = args.phase_weight
    if args.jobs is not None and args.via_zenoh:
        print(f"{PROG}: error: --jobs is an option of the in-process evaluations "
              "(--annotations, --recording; not --via-zenoh)", file=sys.stderr)
        return 2
    timing: dict[str, float] = {}
    if not args.via_zenoh:
        extra["jobs"] = args.jobs
        extra["timing"] = timing
    if args.camera and not args.recording:
        print(f"{PROG}: error: --camera is an option of --recording", file=sys.stderr)
        return 2
    if args.recording:  # the recorded tracks, the annotations' truth
        if args.via_zenoh:
            print(f"{PROG}: error: --recording runs in process: not with --via-zenoh",
                  file=sys.stderr)
            return 2
        import functools

        from stare.evaluation.recording import evaluate_recording
        from stare.services.mcap_io.reader import read_tracks

        run_evaluation = functools.partial(
            evaluate_recording, functools.partial(read_tracks, args.recording, args.camera))
    elif args.via_zenoh:  # the same arguments, the same report
        from stare.services.evaluation import ZenohRunError, evaluate_via_zenoh

        run_evaluation, failures = evaluate_via_zenoh, (ZenohRunError,)
    if args.score != "sentence":
        extra["score"] = args.score
    grammars = args.grammars
    try:
        if args.activities:
            from stare.cli.evaluate.thesis import chosen_grammars

            grammars = chosen_grammars(args.grammars, args.activities)
        show_annotation_issues(args.annotations)
        report = run_evaluation(
            args.annotations, grammars, policies, budget=args.budget,
            seeds=list(range(args.first_seed, args.first_seed + args.seeds)),
            step_frames=args.step_frames, min_mi=args.min_mi, prune=args.prune,
            max_states=args.max_states, confusion=args.confusion, detector=detector,
            progress=not args.no_progress, observation=args.observation or "soft", **extra)
    except (InputError, GrammarError, FileNotFoundError, NotADirectoryError,
            ValueError) as error:
        message = " ".join(str(error).split())
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return 2
    except failures as error:  # a run over Zenoh failed
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 1
    tables = [format_table(report)]
    if timing:
        tables.append(timing_line(timing))
    write_report(report, Path(args.out), time.perf_counter() - started, *tables)
    return 0


def show_annotation_issues(annotations) -> None:
    """Print the clips' annotation issues to stderr, a count and the first few (numbers
    from damaged files are numbers all the same: say so before them); `InputError` for a
    file without one valid record."""
    from stare.loop.inputs import load_clips
    from stare.virat import issue_lines

    for clip in load_clips(annotations):
        for line in issue_lines(clip.issues):
            print(f"{PROG}: warning: {clip.name}: {line}", file=sys.stderr)
