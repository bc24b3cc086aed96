"""``stare experiment attention-forecast``: count the ``ahead`` policy's terminal chain.

::

    stare experiment attention-forecast [--train-seed 5] [--train-clips 4] [--seconds 120]
        [--smoothing 0.5] [--grammars pipelines/virat/grammars-durations]
        [--out out/experiments] [--write stare/attention/ahead_model.py]

Generates the training clips (`stare synth --annotations-only`, seed 5 by default, the
clips the learnt durations come from: none of the evaluation sets), counts the per-step
transitions of every person's true terminal (`stare.evaluation.ahead_training`), prints
the matrix and each terminal's forecast discriminative mass, and with ``--write`` writes
the module the policy imports.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from stare.cli.args import non_negative
from stare.cli.attention_training import add_training_arguments, training_set

PROG = "stare experiment attention-forecast"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_training_arguments(parser)
    parser.add_argument("--smoothing", type=non_negative, default=0.5,
                        help="pseudo-counts per transition (default 0.5)")
    parser.add_argument("--write", default=None, metavar="FILE",
                        help="write the chain module here (stare/attention/ahead_model.py)")


def run(args: argparse.Namespace) -> int:
    """Count the chain on generated clips; print it, and write it with ``--write``."""
    from stare.attention.ahead import forecast_table
    from stare.evaluation.ahead_training import count_transitions, module_text, transition_matrix

    found = training_set(args, PROG, "attention-forecast")
    if found is None:
        return 2
    compiled, disc, clips = found
    terminals = compiled[0].alphabet
    counts = count_transitions(clips, terminals)
    try:
        chain = transition_matrix(counts, args.smoothing)
    except ValueError as error:
        print(f"{PROG}: error: {error}", file=sys.stderr)
        return 2
    table = forecast_table(chain, terminals, disc)
    print(f"{int(counts.sum())} transitions; P(discriminative d steps later), d = 1, 3, 6, 9:")
    for name in terminals:
        row = table[name]
        print(f"  {name:>8s}  " + "  ".join(f"{row[d]:.3f}" for d in (1, 3, 6, 9)))
    names = ", ".join(c.name for c in clips)
    text = module_text(chain, terminals, disc, (
        f"Counted on {names} (`stare synth --annotations-only --clips {args.train_clips} "
        f"--seconds {args.seconds} --seed {args.train_seed}`), smoothing {args.smoothing:g}: "
        f"{int(counts.sum())} transitions."))
    if args.write:
        Path(args.write).write_text(text)
        print(f"wrote {args.write}")
    else:
        print(text)
    return 0
