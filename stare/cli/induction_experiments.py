"""``stare experiment balls|hanoi|pruning|speed``: the thesis's chapter-4 experiments,
printed and plotted (one module for the four: they share their settings).

::

    stare experiment balls   [--trials 5] [--noises 0,0.05,0.1,0.15,0.2] [--demos 20] [--settings S]
    stare experiment hanoi   [--participants 5] [--seeds 1] [--jobs 1] [--previous]
                             [--prior-weight W] [--removals K]
    stare experiment pruning [--participants 5] [--taus 0,0.01,0.05,0.1,0.15,0.2]
                             [--prior-weight 2] [--top-symbols]
    stare experiment speed   [--repeats 3] [--settings whole-sequence|thesis]
                             [--seed 0] [--out out/experiments]

Each prints its table and writes ``OUT/NAME.png`` (matplotlib). ``balls``: Figs. 4.4
and 4.5 (description-length ratio and MDL per noise level, proposed and base method);
``hanoi``: Fig. 4.10's table beside the thesis's; ``pruning``: section 4.6 (accuracy
and learning time against tau); ``speed``: learning time for 20 demonstrations of up to
9 symbols. Everything is drawn from ``--seed``.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from stare.cli.args import non_negative_int, positive_float, positive_int

PROG = "stare experiment"
#: The experiments of this module, in `stare.cli.experiment.EXPERIMENTS`.
NAMES = ("balls", "hanoi", "pruning", "speed")
SUMMARIES = {
    "balls": "bag of balls (section 4.3, Figs. 4.4-4.5): description lengths per noise level",
    "hanoi": "simulated Towers of Hanoi (section 4.4, Fig. 4.10): successes per method",
    "pruning": "the pruning study (section 4.6): accuracy and learning time against tau",
    "speed": "learning time for 20 demonstrations of up to 9 symbols",
}


def _floats(text: str) -> list[float]:
    try:
        values = [float(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers separated by commas, got {text!r}"
                                         ) from None
    if not values or any(not 0 <= v < 1 for v in values):
        raise argparse.ArgumentTypeError(f"expected numbers in [0, 1), got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--out", default="out/experiments", metavar="DIR",
                        help="where the plot goes (default out/experiments)")
    parser.add_argument("--trials", type=positive_int, default=5,
                        help="balls: trials per noise level (default 5; the thesis ran 10)")
    parser.add_argument("--demos", type=positive_int, default=20,
                        help="balls, speed: demonstrations per trial (default 20)")
    parser.add_argument("--noises", type=_floats, default=[0.0, 0.05, 0.1, 0.15, 0.2],
                        help="balls: noise levels (default 0,0.05,0.1,0.15,0.2)")
    parser.add_argument("--participants", type=positive_int, default=5,
                        help="hanoi, pruning: simulated participants (default 5)")
    parser.add_argument("--taus", type=_floats, default=[0.0, 0.01, 0.05, 0.1, 0.15, 0.2],
                        help="pruning: thresholds (default 0,0.01,0.05,0.1,0.15,0.2)")
    parser.add_argument("--prior-weight", type=positive_float, metavar="W",
                        help="hanoi, pruning: the weight of -log P(M) (default: the "
                             "methods' own, 1 for hanoi, 2 for pruning)")
    parser.add_argument("--previous", action="store_true",
                        help="hanoi: the settings before 2026-12-24 (hanoi.PREVIOUS: model "
                             "weighted 2, whole-sequence data term, one-hot top symbols)")
    parser.add_argument("--settings", choices=("whole-sequence", "thesis"),
                        default="whole-sequence",
                        help="balls, speed: the library's default settings or the thesis's "
                             "(baselines.THESIS_METHODS, the hanoi experiment's)")
    parser.add_argument("--removals", type=non_negative_int, default=0, metavar="K",
                        help="hanoi: the proposed method also tries removing its K least "
                             "probable rules (Settings.removals; default 0)")
    parser.add_argument("--top-symbols", action="store_true",
                        help="pruning: learn on the top symbols, as the hanoi experiment "
                             "(default: on the detector's soft rows)")
    parser.add_argument("--seeds", type=positive_int, default=1,
                        help="hanoi: run seeds --seed .. --seed + N - 1 and add their "
                             "successes up (default 1)")
    parser.add_argument("--jobs", type=positive_int, default=1,
                        help="hanoi: processes learning the grammars at once (default 1; "
                             "the table does not depend on it)")
    parser.add_argument("--repeats", type=positive_int, default=3,
                        help="speed: trials timed per method (default 3)")


def _figure(path: Path, panels: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path.parent.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, panels, figsize=(5.5 * panels, 4))
    return plt, fig, list(axes) if panels > 1 else [axes]


def _methods(args):
    """balls, speed: the library's default methods or the thesis's (--settings)."""
    from stare.induction import baselines

    return baselines.THESIS_METHODS if args.settings == "thesis" else baselines.METHODS


def _balls(args) -> tuple[list[str], Path]:
    from stare.induction.experiments import balls

    rows = balls.run(args.noises, args.trials, args.demos, args.seed, _methods(args))
    lines = [f"bag of balls: {args.trials} trials of {args.demos} demonstrations per level, "
             f"seed {args.seed}, {args.settings} settings",
             f"{'noise':>6s} {'method':>9s} {'MDL':>8s} {'sd':>7s} {'ratio':>6s} "
             f"{'model MDL':>9s} {'s/run':>6s}"]
    lines += [f"{r.noise:6.2f} {r.method:>9s} {r.mdl:8.2f} {r.sd:7.2f} {r.ratio:6.3f} "
              f"{r.model_mdl:9.2f} {r.seconds:6.1f}" for r in rows]
    path = Path(args.out) / "balls.png"
    plt, fig, (left, right) = _figure(path, 2)
    for method in ("proposed", "base"):
        mine = [r for r in rows if r.method == method]
        x = [100 * r.noise for r in mine]
        left.plot(x, [r.ratio for r in mine], marker="o", label=method)
        right.errorbar(x, [r.mdl for r in mine], [r.sd for r in mine], marker="o",
                       capsize=3, label=method)
    model = [r for r in rows if r.method == "proposed"]
    right.plot([100 * r.noise for r in model], [r.model_mdl for r in model], "k--",
               label="model grammar")
    left.set(xlabel="noise (%)", ylabel="description length ratio, learnt / model",
             title="Fig. 4.4")
    right.set(xlabel="noise (%)", ylabel="MDL (nats)", title="Fig. 4.5")
    left.legend()
    right.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return lines, path


def _hanoi(args) -> tuple[list[str], Path]:
    from dataclasses import replace

    from stare.induction.experiments import hanoi

    chosen = hanoi.PREVIOUS if args.previous else hanoi.METHODS
    weight = args.prior_weight or chosen["proposed"].prior_weight
    methods = {k: replace(v, prior_weight=weight) for k, v in chosen.items()}
    methods["proposed"] = replace(methods["proposed"], removals=args.removals)
    seeds = range(args.seed, args.seed + args.seeds)
    tables = [hanoi.run(args.participants, seed=s, methods=methods, jobs=args.jobs)
              for s in seeds]
    if len(tables) > 1:
        for s, table in zip(seeds, tables, strict=True):
            print(f"seed {s}: " + ", ".join(f"{r.scenario} {r.method} {r.successes}"
                                             for r in table), flush=True)
    return hanoi_report(hanoi.combined(tables), args, weight)


def hanoi_report(rows, args, weight: float) -> tuple[list[str], Path]:
    """The Hanoi table's lines and plot (``OUT/hanoi.png``) from ``hanoi.combined`` rows."""
    from stare.induction.experiments import hanoi

    scale = 75 / rows[0].tests
    lines = [f"simulated Towers of Hanoi: {args.participants} participants, seeds "
             f"{args.seed}..{args.seed + args.seeds - 1}, "
             f"{'previous settings, ' if args.previous else ''}prior weight {weight:g}, "
             f"removals {args.removals}; successes of "
             f"{rows[0].tests} (thesis: of 75); derive: grammars (of "
             f"{args.participants * args.seeds}) that derive the 4-disk sequence at all",
             f"{'scenario':>8s} {'method':>14s} {'success':>8s} {'thesis':>7s} "
             f"{'avg MDL':>8s} {'thesis':>7s} {'derive':>6s}"]
    column = {"proposed": 0, "base": 1, "pure imitation": 2}
    for r in rows:
        ref = hanoi.THESIS[r.scenario]
        k = column[r.method]
        mdl = f"{r.mdl:8.2f}" if r.mdl is not None else f"{'n/a':>8s}"
        ref_mdl = f"{ref[3 + k]:7.2f}" if k < 2 else f"{'n/a':>7s}"
        derive = f"{r.derives:6d}" if r.derives is not None else f"{'':6s}"
        lines.append(f"{r.scenario:>8s} {r.method:>14s} {r.successes:8d} {ref[k]:7d} "
                     f"{mdl} {ref_mdl} {derive}")
    path = Path(args.out) / "hanoi.png"
    plt, fig, (ax,) = _figure(path, 1)
    scenarios = list(hanoi.THESIS)
    width = 0.13
    for k, method in enumerate(column):
        ours = [next(r.successes for r in rows if r.scenario == s and r.method == method)
                * scale for s in scenarios]
        theirs = [hanoi.THESIS[s][k] for s in scenarios]
        xs = [i + (2 * k - 2.5) * width for i in range(len(scenarios))]
        ax.bar(xs, ours, width, label=f"{method} (simulated)")
        ax.bar([x + width for x in xs], theirs, width, alpha=0.45, label=f"{method} (thesis)")
    ax.set_xticks(range(len(scenarios)), scenarios)
    ax.set(ylabel="successes of 75", title="Fig. 4.9 / 4.10")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return lines, path


def _pruning(args) -> tuple[list[str], Path]:
    from dataclasses import replace

    from stare.induction.experiments import hanoi, pruning

    base = hanoi.PREVIOUS["proposed"] if args.top_symbols else pruning.SETTINGS
    weight = args.prior_weight or base.prior_weight
    rows = pruning.run(args.taus, args.participants, seed=args.seed,
                       settings=replace(base, prior_weight=weight))
    read = "the top symbols" if args.top_symbols else "soft input"
    lines = [f"pruning study: {args.participants} participants, seed {args.seed}, prior "
             f"weight {weight:g}, proposed method on {read}",
             f"{'tau':>5s} {'success':>9s} {'accuracy':>8s} {'s/grammar':>9s} {'MDL':>8s} "
             f"{'derive 4 disks':>14s}"]
    lines += [f"{r.tau:5.2f} {r.successes:4d}/{r.tests:<4d} {r.accuracy:8.3f} "
              f"{r.seconds:9.2f} {r.mdl:8.2f} {r.derives:8d} of {r.grammars}" for r in rows]
    path = Path(args.out) / "pruning.png"
    plt, fig, (left, right) = _figure(path, 2)
    taus = [r.tau for r in rows]
    left.plot(taus, [r.accuracy for r in rows], marker="o")
    left.set(xlabel="pruning threshold tau", ylabel="test accuracy", title="Fig. 4.22")
    right.plot(taus, [r.seconds for r in rows], marker="o")
    right.set(xlabel="pruning threshold tau", ylabel="learning time per grammar (s)",
              title="Fig. 4.23")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return lines, path


def _speed(args) -> tuple[list[str], Path]:
    from stare.induction.experiments import speed

    before = os.getloadavg()[0]
    rows = speed.run(args.repeats, args.demos, seed=args.seed, methods=_methods(args))
    lines = [f"learning time: {args.demos} demonstrations of up to 9 symbols, "
             f"{args.repeats} trials per noise level, seed {args.seed}, "
             f"{args.settings} settings; load average "
             f"{before:.1f} before, {os.getloadavg()[0]:.1f} after, {os.cpu_count()} cores",
             f"{'method':>9s} {'noise':>6s} {'median s':>9s} {'slowest s':>9s} "
             f"{'CPU s':>7s} {'rounds':>7s} {'scored':>7s}"]
    lines += [f"{r.method:>9s} {r.noise:6.2f} {r.median:9.2f} {r.slowest:9.2f} "
              f"{r.cpu:7.2f} {r.rounds:7.1f} {r.scored:7.0f}" for r in rows]
    slowest = max(r.slowest for r in rows)
    lines.append(f"slowest run {slowest:.1f} s: "
                 + ("under the minute of the target" if slowest < 60 else
                    "OVER the minute of the target"))
    path = Path(args.out) / "speed.png"
    plt, fig, (ax,) = _figure(path, 1)
    labels = [f"{r.method}\n{100 * r.noise:g} %" for r in rows]
    ax.bar(labels, [r.median for r in rows])
    ax.axhline(60, color="k", linestyle="--", label="target: 1 minute")
    ax.set(ylabel="seconds (median)", title="learning time, 20 demonstrations")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return lines, path


def run(args: argparse.Namespace) -> int:
    """Run one of the thesis's grammar-learning experiments, print its table, plot it."""
    handler = {"balls": _balls, "hanoi": _hanoi, "pruning": _pruning, "speed": _speed}
    try:
        lines, path = handler[args.experiment](args)
    except OSError as error:
        print(f"{PROG}: error: cannot write the plot: {error}", file=sys.stderr)
        return 2
    print("\n".join(lines))
    print(f"wrote {path}")
    return 0
