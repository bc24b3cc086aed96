"""What the two learnt attention policies' training commands share (`attention_scorer`,
`attention_forecast`): their training-set arguments and the generated training clips."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stare.cli.args import non_negative_int, positive_int


def add_training_arguments(parser: argparse.ArgumentParser) -> None:
    """``--train-seed`` (5: the clips the learnt durations come from, none of the
    evaluation sets), ``--train-clips``, ``--seconds``, ``--grammars`` and ``--out``."""
    parser.add_argument("--train-seed", type=non_negative_int, default=5)
    parser.add_argument("--train-clips", type=positive_int, default=4)
    parser.add_argument("--seconds", type=positive_int, default=120)
    parser.add_argument("--grammars", default="pipelines/virat/grammars-durations")
    parser.add_argument("--out", default="out/experiments", metavar="DIR")


def training_set(args: argparse.Namespace, prog: str, name: str):
    """(compiled grammars, their discriminative terminals, the generated clips under
    ``OUT/NAME/train``); None, after saying why on stderr, when the grammars do not load
    or share every terminal (no action would tell them apart)."""
    from stare.evaluation.hazard_training import discriminative_terminals
    from stare.grammar.model import GrammarError
    from stare.loop.inputs import InputError, load_clips, load_grammars
    from stare.synth.annotations import make_annotation_set

    try:
        compiled = load_grammars(args.grammars)
    except (InputError, GrammarError) as error:
        print(f"{prog}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return None
    disc = discriminative_terminals(compiled)
    if not disc:
        print(f"{prog}: error: every grammar of {args.grammars} uses the same terminals, so "
              "no action tells them apart: give grammars that differ", file=sys.stderr)
        return None
    root = Path(args.out) / name / "train"
    make_annotation_set(root, args.train_clips, seconds=args.seconds, seed=args.train_seed)
    return compiled, disc, load_clips([str(root)])
