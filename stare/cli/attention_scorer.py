"""``stare experiment attention-scorer``: train the ``hazard`` policy's model.

::

    stare experiment attention-scorer [--train-seed 5] [--train-clips 4] [--seconds 120]
        [--seeds 0] [--rounds 2] [--weight W] [--grammars pipelines/virat/grammars-durations]
        [--max-states 64] [--out out/experiments] [--write stare/attention/hazard_model.py]

Generates the training clips (`stare synth --annotations-only`, seed 5 by default: none
of the evaluation sets), plays them through the loop under the behaviour policy (round
1: MMIA, weight 0; each further round: the policy with the model so far at ``--weight``,
its rows added to the earlier ones), fits the logistic model of
`stare.evaluation.hazard_training`, prints its held-out-clip ROC AUC beside the belief's
own predicted mass, and with ``--write`` writes the model module the policy imports.
Budget 1, the simulated detector, ``--observation report``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from stare.cli.args import positive_int
from stare.cli.attention_training import add_training_arguments, training_set

PROG = "stare experiment attention-scorer"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_training_arguments(parser)
    parser.add_argument("--seeds", type=positive_int, default=1,
                        help="detector seeds per clip and round (default 1)")
    parser.add_argument("--rounds", type=positive_int, default=2)
    parser.add_argument("--weight", type=float, default=None,
                        help="the behaviour's hazard weight from round 2 (default: the "
                             "policy's)")
    parser.add_argument("--max-states", type=positive_int, default=64)
    parser.add_argument("--write", default=None, metavar="FILE",
                        help="write the model module here (stare/attention/hazard_model.py)")


def run(args: argparse.Namespace) -> int:
    """Train the hazard policy's model of the discriminative action on generated clips."""
    from stare.attention.hazard import DEFAULT_WEIGHT
    from stare.evaluation.hazard_training import collect, fit, module_text
    from stare.evaluation.inputs import DEFAULT_DETECTOR
    from stare.loop.simdetector import detector_confusion

    started = time.perf_counter()
    found = training_set(args, PROG, "attention-scorer")
    if found is None:
        return 2
    compiled, disc, clips = found
    weight = DEFAULT_WEIGHT if args.weight is None else args.weight
    options = dict(observation="report", max_states=args.max_states,
                   confusion=detector_confusion(compiled[0].alphabet,
                                                DEFAULT_DETECTOR["substitution_rate"]))
    xs, ys, gs, coefficients, model = [], [], [], None, None
    for r in range(args.rounds):
        x, y, g = collect(clips, compiled, range(args.seeds), weight=weight if r else 0.0,
                          coefficients=coefficients, discriminative=disc, **options)
        xs.append(x)
        ys.append(y)
        gs.append(g)
        try:
            model = fit(np.concatenate(xs), np.concatenate(ys), np.concatenate(gs))
        except ValueError as error:
            print(f"{PROG}: error: {error}", file=sys.stderr)
            return 2
        coefficients = model["coefficients"]
        held = model["held_out"]
        scores = (f"held-out clips' AUC {np.mean([h['auc'] for h in held]):.3f} (belief's "
                  f"own predicted mass {np.mean([h['auc_belief'] for h in held]):.3f}), log "
                  f"loss {np.mean([h['log_loss'] for h in held]):.3f}" if held
                  else "no clip to hold out")
        print(f"round {r + 1} ({'mmia' if not r else f'hazard w={weight:g}'} behaviour): "
              f"{model['rows']} rows, {model['positives']} discriminative; {scores}",
              flush=True)
        # Written after every round, so a long training leaves each round's model.
        text = module_text(coefficients, disc, _provenance(args, clips, r + 1, weight, model))
        if args.write:
            Path(args.write).write_text(text)
            print(f"wrote {args.write}", flush=True)
        else:
            print(text)
    print(f"{time.perf_counter() - started:.0f} s")
    return 0


def _provenance(args, clips, rounds: int, weight: float, model: dict) -> str:
    names = ", ".join(c.name for c in clips)
    return (f"Trained on {names} (`stare synth --annotations-only --clips "
            f"{args.train_clips} --seconds {args.seconds} --seed {args.train_seed}`), "
            f"{rounds} round(s), {args.seeds} detector seed(s), behaviour weight "
            f"{weight:g} from round 2, grammars {args.grammars}, --max-states "
            f"{args.max_states}: {model['rows']} rows, {model['positives']} discriminative.")
