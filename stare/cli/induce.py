"""``stare induce``: learn a task grammar from demonstrations (the thesis's chapter 4).

::

    stare induce DEMO.csv|DIR [...] --out G.scfg [--method proposed|base]
                 [--settings whole-sequence|thesis]
    stare induce --virat DIR [--activity NAME] [--collapse-runs [--action-blocks]]
                 [--detector-noise R] --out G.scfg
                 [--beam 3] [--depth 3] [--tau 0.01] [--max-length 4] [--substitutes 8]
                 [--likelihood viterbi|inside] [--name NAME] [--no-progress]

Demonstrations are observation files (`stare parse --obs` format; a directory stands for
its ``*.csv`` files) or, with ``--virat``, every annotated person of the clips in DIR:
their per-step true symbols as certain one-hot rows, or with ``--detector-noise R``
passed through the simulated detector (substitution rate R, seeded by ``--seed``).
``--method base`` is the search without uncertainty weighting on the reported symbols
(Stolcke & Omohundro). ``--settings whole-sequence`` (the default, `WHOLE_SEQUENCE`):
the soft rows, the whole-sequence data term -log P, the 8 best substrings of 2-4
symbols; ``--settings thesis`` the thesis's method as docs/induction.md re-derives it
(`THESIS`, the Hanoi experiment's: the top symbol read at its confidence, the scaled
data term -(1/T) log P, every substring seen twice of 2-5 symbols), which reproduces
Fig. 4.10's ordering but is slower (over a minute at 20 % noise under load).
The grammar is written as a `.scfg` file that `stare parse`,
`stare eval` and the parser service read, with comments giving the settings and the
description lengths of the model and of the data. ``--action-blocks`` (with
``--collapse-runs``) makes the grammar learnt over action sequences one over steps, as
`stare eval` reads them: every terminal becomes an action block of the clips' mean run
length (`stare.induction.virat.with_action_blocks`). Bad input exits 2 with one line.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.args import non_negative, non_negative_int, positive_int

PROG = "stare induce"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("demos", nargs="*", metavar="DEMO",
                        help="observation files, or directories of them (*.csv)")
    parser.add_argument("--virat", metavar="DIR", action="append",
                        help="VIRAT clips (a directory or a clip prefix; repeatable): every "
                             "annotated person is a demonstration")
    parser.add_argument("--activity", metavar="NAME",
                        help="with --virat: only the people of this activity "
                             "(delivery, collection, other)")
    parser.add_argument("--collapse-runs", action="store_true",
                        help="with --virat: one symbol per run of a symbol, not per step")
    parser.add_argument("--action-blocks", action="store_true",
                        help="with --collapse-runs: each terminal becomes an action block "
                             "(x X | SKIP X | x | SKIP) of the clips' mean run length")
    parser.add_argument("--step-frames", type=positive_int, default=15, metavar="F",
                        help="with --virat: video frames per step (default 15)")
    parser.add_argument("--detector-noise", type=non_negative, metavar="R",
                        help="with --virat: simulated detector rows with substitution rate R "
                             "instead of certain symbols")
    parser.add_argument("--seed", type=non_negative_int, default=0,
                        help="the simulated detector's seed (default 0)")
    parser.add_argument("--out", required=True, metavar="FILE", help="the .scfg to write")
    parser.add_argument("--name", help="the grammar's name in the header (default: the "
                                       "output file's stem)")
    parser.add_argument("--method", choices=("proposed", "base"), default="proposed",
                        help="proposed: uncertainty-weighted on soft input (default); base: "
                             "plain counts on the reported symbols")
    parser.add_argument("--settings", choices=("whole-sequence", "thesis"),
                        default="whole-sequence",
                        help="whole-sequence: soft rows, data term -log P, the 8 best "
                             "substrings of 2-4 symbols (default); thesis: the Hanoi "
                             "experiment's (top symbol at its confidence, scaled data term "
                             "-(1/T) log P, every substring of 2-5 seen twice; slower)")
    parser.add_argument("--beam", type=positive_int, default=3,
                        help="grammars kept per round, of each operator kind (default 3)")
    parser.add_argument("--depth", type=positive_int, default=3,
                        help="rounds without improvement before the search stops (default 3)")
    parser.add_argument("--tau", type=non_negative, default=0.01,
                        help="rules below this probability are pruned (default 0.01)")
    parser.add_argument("--max-length", type=positive_int, metavar="N",
                        help="longest substring proposed for Substitute (default 4; "
                             "thesis: 5)")
    parser.add_argument("--substitutes", type=positive_int, metavar="N",
                        help="Substitute candidates per grammar, best first (default 8; "
                             "thesis: 1000)")
    parser.add_argument("--max-rounds", type=positive_int, default=200,
                        help="stop after this many rounds in any case (default 200)")
    parser.add_argument("--likelihood", choices=("viterbi", "inside"), default="viterbi",
                        help="P(D|M) from the best derivation (default) or all of them")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _observation_demos(paths: list[str]):
    from stare.induction.demos import read_demonstration

    files: list[Path] = []
    for item in paths:
        path = Path(item)
        if path.is_dir():
            found = sorted(path.glob("*.csv"))
            if not found:
                raise ValueError(f"{path}: no observation files (*.csv) in the directory")
            files += found
        else:
            files.append(path)
    demos = [read_demonstration(files[0])]
    demos += [read_demonstration(f, demos[0].alphabet) for f in files[1:]]
    return demos


def _virat_demos(args: argparse.Namespace):
    from stare.induction.demos import from_rows, from_symbols
    from stare.induction.virat import person_sequences
    from stare.loop.inputs import load_clips
    from stare.loop.simdetector import SimulatedDetector

    clips = load_clips(args.virat)
    people = person_sequences(clips, args.step_frames, activity=args.activity,
                              collapse_runs=args.collapse_runs)
    if not people:
        which = f" of activity {args.activity!r}" if args.activity else ""
        raise ValueError(f"no annotated people{which} in {', '.join(args.virat)}")
    alphabet = tuple(sorted({s for p in people for s in p.symbols}))
    if args.detector_noise is None:
        return [from_symbols(p.symbols, alphabet, p.name) for p in people]
    import numpy as np

    detector = SimulatedDetector(alphabet, substitution_rate=args.detector_noise,
                                 seed=args.seed)
    return [from_rows(np.array([detector.observe_for(p.track_id, s, x)
                                for s, x in zip(p.steps, p.symbols, strict=True)]),
                      alphabet, p.name) for p in people]


def _with_blocks(grammar, args: argparse.Namespace):
    import statistics

    from stare.grammar.durations import run_lengths
    from stare.induction.virat import with_action_blocks
    from stare.loop.inputs import load_clips

    runs = run_lengths(load_clips(args.virat), args.step_frames)
    return with_action_blocks(grammar, {t: statistics.fmean(v) for t, v in runs.items()})


def run(args: argparse.Namespace) -> int:
    """Learn a task grammar from demonstrations and write it as a .scfg file."""
    from dataclasses import replace

    from stare.grammar.durations import grammar_text
    from stare.grammar.model import GrammarError
    from stare.grammar.reader import parse_grammar
    from stare.induction.search import (
        THESIS,
        THESIS_BASE,
        WHOLE_SEQUENCE,
        WHOLE_SEQUENCE_BASE,
        induce,
    )
    from stare.loop.inputs import InputError
    from stare.parsing.observations import ObservationError

    def fail(message: object) -> int:
        print(f"{PROG}: error: {' '.join(str(message).split())}", file=sys.stderr)
        return 2

    if bool(args.demos) == bool(args.virat):
        return fail("give either observation files (DEMO ...) or --virat DIR, not both")
    if not args.virat and (args.activity or args.collapse_runs or args.detector_noise):
        return fail("--activity, --collapse-runs and --detector-noise need --virat")
    if args.action_blocks and not args.collapse_runs:
        return fail("--action-blocks needs --collapse-runs (a grammar over action sequences)")
    if args.detector_noise is not None and args.detector_noise > 1:
        return fail(f"--detector-noise must be at most 1, got {args.detector_noise:g}")
    if args.tau >= 1:
        return fail(f"--tau must be below 1, got {args.tau:g}")
    try:
        demos = _virat_demos(args) if args.virat else _observation_demos(args.demos)
    except (ObservationError, InputError, FileNotFoundError, NotADirectoryError,
            ValueError) as error:
        return fail(error)
    preset = {("thesis", "proposed"): THESIS, ("thesis", "base"): THESIS_BASE,
              ("whole-sequence", "proposed"): WHOLE_SEQUENCE,
              ("whole-sequence", "base"): WHOLE_SEQUENCE_BASE}[args.settings, args.method]
    settings = replace(preset, beam=args.beam, depth=args.depth, tau=args.tau,
                       max_rounds=args.max_rounds, likelihood=args.likelihood,
                       max_length=args.max_length or preset.max_length,
                       substitutes=args.substitutes or preset.substitutes)
    from tqdm import tqdm

    bar = tqdm(total=args.max_rounds, desc="induce", unit="round", file=sys.stderr,
               disable=args.no_progress or not sys.stderr.isatty(), leave=False)

    def progress(rounds: int, best) -> None:
        bar.update(1)
        bar.set_postfix(mdl=f"{best.total:.2f}", rules=len(best.grammar.rules))

    started = time.perf_counter()
    try:
        result = induce(demos, settings, progress)
    except ValueError as error:
        return fail(error)
    finally:
        bar.close()
    seconds = time.perf_counter() - started
    out = Path(args.out)
    name = args.name or out.stem
    steps = sum(len(d) for d in demos)
    header = [
        f"Learnt by `stare induce` ({args.method} method, {args.settings} settings) from "
        f"{len(demos)} demonstration(s), {steps} steps; alphabet "
        f"{', '.join(demos[0].alphabet)}.",
        f"beam {args.beam}, depth {args.depth}, tau {args.tau:g}, max_length "
        f"{settings.max_length}, substitutes {settings.substitutes}, likelihood "
        f"{args.likelihood}, data term {'scaled' if settings.scaled else 'whole-sequence'}.",
        f"Model -log P(M) = {result.best.model:.3f} nats, data -log P(D|M) = "
        f"{result.data:.3f} nats, total {result.total:.3f}",
        f"(the naive grammar: model {result.naive.model:.3f}, data {result.naive.data:.3f}, "
        f"total {result.naive.total:.3f}); {result.rounds} rounds, {result.evaluated} "
        f"grammars scored in {seconds:.1f} s.",
        "Each rule is followed by its score (its count in the derivations, confidence-"
        "weighted for the proposed method).",
    ]
    grammar = result.best.grammar.to_grammar(name)
    if args.action_blocks:
        grammar = _with_blocks(grammar, args)
        header.append("Each terminal is an action block of the clips' mean run length "
                      "(--action-blocks; the blocks have no score).")
    lines = grammar_text(grammar, header).splitlines()
    counts = iter(c for _, _, c in result.best.grammar.rules)

    def scored(line: str) -> str:
        if "->" not in line or line.startswith("#"):
            return line
        count = next(counts, None)  # the action blocks come after the learnt rules
        return line if count is None else f"{line}  # score {count:.3f}"

    text = "\n".join(scored(line) for line in lines) + "\n"
    try:
        parse_grammar(text, name, str(out))  # what we write must read back
    except GrammarError as error:
        return fail(f"the learnt grammar does not read back ({error}); try a larger --tau")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(f"{len(demos)} demonstrations, {steps} steps, {result.rounds} rounds, "
          f"{result.evaluated} grammars scored, {seconds:.1f} s")
    print(f"description length: naive {result.naive.total:.3f}, learnt {result.total:.3f} "
          f"(model {result.best.model:.3f} + data {result.data:.3f}) nats")
    print(f"wrote {out}:")
    print(grammar)
    return 0
