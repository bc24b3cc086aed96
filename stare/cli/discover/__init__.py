"""``stare discover``: discover the action symbols from unlabelled segments (thesis ch. 5).

::

    stare discover SEGMENTS.csv|SEGMENTS.npz --out DIR [--max-symbols 8] [--best 3]
    stare discover --clips DIR [--step-frames 15] [--descriptor motion|crops|statistics]
                   [--groups G,G] [--merge T] [--save-segments FILE.npz] --out DIR
                   [--beam 3] [--depth 3] [--max-rounds 200] [--prior-weight 1]

SEGMENTS holds one vector per segment with a demonstration id (`stare.discovery.segments`
describes both formats), or with ``--clips`` computed from video (`stare.cli.discover.clips`:
one segment per step of each annotated person: ``--descriptor motion`` (default), its
box's motion relative to the nearest vehicle and its crops' change
(`stare.discovery.motion`), ``crops``, the mean of its crops' descriptors, or
``statistics``, fractions and summaries over the step's frames, `stare.discovery.statistics`;
``--merge T`` joins each person's consecutive steps into runs, `stare.discovery.runs`).
Candidate systems psi_1..psi_K are cut from a Ward tree of the
vectors, a grammar is learnt for each (chapter 4's search), every node's (-log P(M),
-log P(D|M)) is recorded, and the systems are ranked by their votes in the Pareto set.
It prints Fig. 5.5's table (with the success rate of parsing the input when the file
gives a ``truth`` column) and writes, for the best-voted system, ``DIR/symbols.json``
(the cluster means; `stare.discovery.symbols.load_symbols` reads it and labels new
segments), ``DIR/grammar.scfg`` (its learnt grammar, which `stare parse` reads) and
``DIR/scatter.png`` (Fig. 5.4). Bad input exits 2 with one line naming the file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.args import non_negative, positive_float, positive_int

PROG = "stare discover"


def add_learner_arguments(parser: argparse.ArgumentParser, max_symbols: int = 8) -> None:
    parser.add_argument("--max-symbols", type=positive_int, default=max_symbols, metavar="K",
                        help=f"candidate systems psi_1..psi_K (default {max_symbols})")
    parser.add_argument("--best", type=positive_int, default=3, metavar="N",
                        help="how many best-voted systems to name (default 3)")
    parser.add_argument("--beam", type=positive_int, default=3,
                        help="the grammar search's beam, per operator kind (default 3)")
    parser.add_argument("--depth", type=positive_int, default=3,
                        help="rounds without improvement before a search stops (default 3)")
    parser.add_argument("--max-rounds", type=positive_int, default=200,
                        help="rounds of a search at most (default 200)")
    parser.add_argument("--prior-weight", type=positive_float, default=1.0,
                        help="weight of -log P(M) in the search (default 1)")


def add_descriptor_argument(parser: argparse.ArgumentParser) -> None:
    from stare.cli.discover.clips import DEFAULT_GROUPS, DESCRIPTORS

    # motion by default: its Ward cuts are purer and its parses more accurate on the
    # generated parking lot than the crops' (docs/discovery.md has the runs)
    parser.add_argument("--descriptor", choices=DESCRIPTORS, default="motion",
                        help="with clips: the segment vector, the box's motion relative to "
                             "the nearest vehicle and the crops' change (motion, default), "
                             "the mean crop descriptor (crops) or statistics over the step's "
                             "frames (statistics; docs/discovery.md)")
    parser.add_argument("--groups", type=_groups, default=DEFAULT_GROUPS, metavar="G,G",
                        help="with --descriptor statistics: which statistic groups (of "
                             "place, velocity, shape, speed, flow, lid, door, "
                             "presence; default "
                             f"{','.join(DEFAULT_GROUPS)})")
    parser.add_argument("--merge", type=non_negative, default=0.0, metavar="T",
                        help="with clips: join each person's consecutive steps into runs "
                             "while the cheapest join's Ward cost is at most T (default 0: "
                             "one segment per step; stare.discovery.runs)")


def _groups(text: str) -> tuple[str, ...]:
    from stare.discovery.statistics import GROUPS

    groups = tuple(g.strip() for g in text.split(",") if g.strip())
    bad = [g for g in groups if g not in GROUPS]
    if bad or not groups:
        raise argparse.ArgumentTypeError(f"unknown statistic groups {', '.join(bad) or '(none)'}"
                                         f": use some of {', '.join(GROUPS)}")
    return groups


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("segments", metavar="SEGMENTS", nargs="?",
                        help="segment vectors: a .csv with a 'sequence' column or a .npz "
                             "with 'vectors' and 'sequence'")
    parser.add_argument("--clips", metavar="DIR",
                        help="instead: clips (PREFIX.mp4 beside VIRAT annotations), one "
                             "segment per step of each annotated person (--descriptor)")
    parser.add_argument("--step-frames", type=positive_int, default=15, metavar="F",
                        help="with --clips: video frames per step (default 15)")
    add_descriptor_argument(parser)
    parser.add_argument("--save-segments", metavar="FILE.npz",
                        help="with --clips: also write the segments computed (.npz)")
    parser.add_argument("--out", required=True, metavar="DIR",
                        help="where symbols.json, grammar.scfg and scatter.png go")
    add_learner_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")


def settings_of(args: argparse.Namespace):
    from dataclasses import replace

    from stare.induction.search import WHOLE_SEQUENCE

    # The settings docs/discovery.md was measured with (not re-run with the thesis
    # defaults of 2026-12-24).
    return replace(WHOLE_SEQUENCE, beam=args.beam, depth=args.depth, max_rounds=args.max_rounds,
                    prior_weight=args.prior_weight)


def fail(message: object) -> int:
    print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
    return 2


def run(args: argparse.Namespace) -> int:
    """Discover action symbols from unlabelled segments; write them and their grammar."""
    from stare.cli.discover.report import print_table, write_outputs
    from stare.discovery.evaluate import prototypes, score
    from stare.discovery.segments import read_segments
    from stare.discovery.select import discover
    from stare.grammar.model import GrammarError

    if (args.segments is None) == (args.clips is None):
        return fail("give either a SEGMENTS file or --clips DIR")
    try:
        if args.clips is None:
            seg = read_segments(args.segments)
        else:
            from stare.cli.discover.clips import clip_segments
            from stare.discovery.segments import write_npz

            seg = clip_segments(args.clips, args.step_frames, args.descriptor, args.groups)
            if args.merge:
                from stare.discovery.runs import merged

                seg = merged(seg, args.merge)
            if args.save_segments:
                Path(args.save_segments).parent.mkdir(parents=True, exist_ok=True)
                write_npz(args.save_segments, seg)
    except (OSError, ValueError) as error:
        return fail(error)
    source = args.segments or args.clips

    def progress(kappa: int) -> None:
        if not args.no_progress:
            print(f"psi_{kappa} learnt ({time.perf_counter() - started:.0f} s)",
                  file=sys.stderr, flush=True)

    started = time.perf_counter()
    try:
        found = discover(seg.vectors, args.max_symbols, settings_of(args), seg.names,
                         progress)
    except ValueError as error:
        return fail(f"{source}: {error}")
    seconds = time.perf_counter() - started
    scores = None
    if seg.truth is not None:
        protos = prototypes(seg.vectors, seg.truth)
        scores = {c.kappa: score(c, protos, seg.vectors, seg.truth)
                  for c in found.candidates}
    n = sum(len(v) for v in seg.vectors)
    print(f"{len(seg.names)} demonstrations, {n} segments of {seg.vectors[0].shape[1]} "
          f"values, psi_1..psi_{args.max_symbols} in {seconds:.1f} s")
    print_table(found, scores)
    best = ", ".join(f"psi_{c.kappa}" for c in found.best(args.best))
    print(f"the {args.best} best-voted: {best}")
    header = [f"Discovered by `stare discover` from {source}: {len(seg.names)} "
              f"demonstrations, {n} segments."]
    try:
        paths = write_outputs(found, Path(args.out), header)
    except GrammarError as error:
        return fail(f"the learnt grammar does not read back ({error})")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
