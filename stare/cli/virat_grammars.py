"""``stare experiment virat-grammars``: learnt VIRAT activity grammars against the shipped.

::

    stare experiment virat-grammars [--train-seed 5] [--train-clips 4] [--test-seed 0]
        [--test-clips 4] [--seconds 120] [--shipped pipelines/virat/grammars-durations]
        [--policies mmia,all] [--seeds 1] [--max-states 64] [--jobs N] [--out DIR]

Generates a training and a held-out set of annotated clips (`stare synth
--annotations-only`; the defaults' training set is the one the shipped
learnt-duration grammars were fitted on), learns the delivery, collection and other
grammars from the training people's action sequences (`stare.induction.virat`, the
same duration models as the shipped grammars: max_steps 6, smoothing 0.5, min_runs 5,
two tail components), writes them to ``OUT/virat-grammars/learnt``, evaluates both sets
of grammars on the held-out clips with the attention budget (`stare eval --observation
report`), prints each policy's macro AUC and accuracy side by side and writes
``OUT/virat-grammars.png``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from stare.cli.args import non_negative_int, positive_int

PROG = "stare experiment virat-grammars"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--train-seed", type=non_negative_int, default=5)
    parser.add_argument("--train-clips", type=positive_int, default=4)
    parser.add_argument("--test-seed", type=non_negative_int, default=0)
    parser.add_argument("--test-clips", type=positive_int, default=4)
    parser.add_argument("--seconds", type=positive_int, default=120,
                        help="length of every generated clip (default 120)")
    parser.add_argument("--shipped", default="pipelines/virat/grammars-durations",
                        metavar="DIR", help="the hand-written grammars to compare with")
    parser.add_argument("--policies", default="mmia,all")
    parser.add_argument("--seeds", type=positive_int, default=1)
    parser.add_argument("--max-states", type=positive_int, default=64)
    parser.add_argument("--jobs", type=positive_int, default=None)
    parser.add_argument("--out", default="out/experiments", metavar="DIR")


def _learn(train_clips, out: Path, activities: list[str]) -> list[str]:
    from stare.grammar.durations import fit_durations, grammar_text
    from stare.grammar.reader import parse_grammar
    from stare.induction.virat import learn_activity_grammars

    models = fit_durations(train_clips, 15, max_steps=6, smoothing=0.5, min_runs=5,
                           tail_components=2)
    learnt = learn_activity_grammars(train_clips, 15, durations=models,
                                     activities=activities)
    out.mkdir(parents=True, exist_ok=True)
    names = ", ".join(c.name for c in train_clips)
    lines = []
    for label, item in learnt.items():
        r = item.search
        header = [f"Learnt by `{PROG}`: the structure from the action sequences of the "
                  f"{item.people} {label} people ({item.sequences} distinct) of {names};",
                  f"description length {r.total:.2f} nats (naive {r.naive.total:.2f}); "
                  "action blocks with the duration models of `stare fit-durations`."]
        text = grammar_text(item.grammar, header)
        path = out / f"{label}.scfg"
        parse_grammar(text, label, str(path))
        path.write_text(text)
        lines.append(f"{label}: {item.people} people, {item.sequences} distinct action "
                     f"sequences, {len(r.best.grammar.rules)} structure rules, "
                     f"{len(item.grammar.rules)} rules with the blocks, MDL {r.total:.1f} "
                     f"(naive {r.naive.total:.1f}), {r.rounds} rounds")
    return lines


def run(args: argparse.Namespace) -> int:
    """Learnt VIRAT activity grammars against the shipped ones under the attention budget."""
    from stare.evaluation.annotations import evaluate
    from stare.loop.inputs import load_clips
    from stare.synth.annotations import make_annotation_set

    policies = [p for p in args.policies.split(",") if p]
    root = Path(args.out) / "virat-grammars"
    shipped = Path(args.shipped)
    if not sorted(shipped.glob("*.scfg")):
        print(f"{PROG}: error: no .scfg grammars in {shipped}: give --shipped DIR",
              file=sys.stderr)
        return 2
    started = time.perf_counter()
    make_annotation_set(root / "train", args.train_clips, seconds=args.seconds,
                        seed=args.train_seed)
    make_annotation_set(root / "test", args.test_clips, seconds=args.seconds,
                        seed=args.test_seed)
    train = load_clips([str(root / "train")])
    try:  # one learnt grammar per shipped one, named alike
        lines = _learn(train, root / "learnt", [g.stem for g in sorted(shipped.glob("*.scfg"))])
    except ValueError as error:
        print(f"{PROG}: error: {' '.join(str(error).split())}", file=sys.stderr)
        return 2
    learnt_s = time.perf_counter() - started
    results = {}
    for name, grammars in (("learnt", root / "learnt"), ("shipped", shipped)):
        try:
            report = evaluate(str(root / "test"), str(grammars), policies, budget=1,
                              seeds=args.seeds, max_states=args.max_states,
                              observation="report", progress=False, jobs=args.jobs)
        except ValueError as error:
            print(f"{PROG}: error: {' '.join(str(error).split())}", file=sys.stderr)
            return 2
        results[name] = report
    tracks = sum(c["n_tracks"] for c in results["learnt"]["clips"])
    lines.append(f"held-out: {args.test_clips} clips of {args.seconds} s, seed "
                 f"{args.test_seed}, {tracks} tracks; budget 1, --observation report, "
                 f"--max-states {args.max_states}, {args.seeds} seed(s)")
    lines.append(f"{'policy':>12s} {'learnt AUC':>11s} {'shipped AUC':>12s} "
                 f"{'learnt acc':>11s} {'shipped acc':>12s}")
    for p in policies:
        m = {k: r["policies"][p]["mean"] for k, r in results.items()}
        lines.append(f"{p:>12s} {m['learnt']['macro']:11.3f} {m['shipped']['macro']:12.3f} "
                     f"{m['learnt']['accuracy']:11.3f} {m['shipped']['accuracy']:12.3f}")
    lines.append(f"learning {learnt_s:.0f} s, total {time.perf_counter() - started:.0f} s")
    path = Path(args.out) / "virat-grammars.png"
    _plot(path, policies, results)
    print("\n".join(lines))
    print(f"wrote {root / 'learnt'} and {path}")
    return 0


def _plot(path: Path, policies: list[str], results: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, ax = plt.subplots(figsize=(5.5, 4))
    x = np.arange(len(policies))
    for k, (name, report) in enumerate(results.items()):
        ax.bar(x + 0.4 * k - 0.2, [report["policies"][p]["mean"]["macro"] for p in policies],
               0.4, label=f"{name} grammars")
    ax.set_xticks(x, policies)
    ax.set(ylabel="macro ROC AUC", ylim=(0.5, 1.0), title="held-out generated set")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
