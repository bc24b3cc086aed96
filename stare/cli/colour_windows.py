"""``stare experiment colour-windows``: the thesis's synthetic colour windows (section
6.3.2, Figs. 6.1 and 6.2; `stare.experiments.colour_windows` has the model).

::

    stare experiment colour-windows [--seeds 10] [--scene NAME ...] [--policies P,P,...]
                                    [--sigma 0.3] [--plot-seed 0] [--out OUT]

Runs every policy on every scene for seeds 0 .. N-1 and prints, per scene and policy,
the mean looks per window, the mean looks at window 1 once it is predictable, and in
how many seeds each event was recognised. With ``--out`` it writes ``OUT/report.json``
(the figures per seed) and ``OUT/colour-windows.png``, drawn like the thesis's figures for
one seed: per scene and window the posterior of the window's grammar (``rgb`` for the
random window) at every step under each policy, a marker at every step the policy
observed that window (circles MEA, squares MMIA, as the thesis), and the scripted colours
underneath.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from stare.cli.args import non_negative_int, positive_float, positive_int

PROG = "stare experiment colour-windows"
MARKERS = {"mea": "o", "mmia": "s", "mmia-thesis": "^", "all": ""}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from stare.experiments.colour_windows import POLICIES, SCENES, SIGMA

    parser.add_argument("--seeds", type=positive_int, default=10, metavar="N",
                        help="seeds 0 .. N-1 (default 10)")
    parser.add_argument("--scene", action="append", choices=tuple(SCENES), default=None,
                        help="run only this scene (repeatable; default all: "
                             f"{', '.join(SCENES)})")
    parser.add_argument("--policies", default=",".join(POLICIES), metavar="P,P,...",
                        help=f"comma-separated policies (default {','.join(POLICIES)})")
    parser.add_argument("--sigma", type=positive_float, default=SIGMA, metavar="S",
                        help=f"colour noise, per RGB channel (default {SIGMA})")
    parser.add_argument("--plot-seed", type=non_negative_int, default=0, metavar="SEED",
                        help="the seed drawn in the plot (default 0)")
    parser.add_argument("--out", default=None, metavar="OUT",
                        help="write OUT/report.json and OUT/colour-windows.png")


def run(args: argparse.Namespace) -> int:
    """The thesis's colour windows (Figs. 6.1, 6.2): looks and recognition per policy."""
    from stare.attention.policies import KNOWN_POLICIES
    from stare.experiments.colour_windows import SCENES, run_seeds

    policies = [p.strip() for p in args.policies.split(",") if p.strip()]
    unknown = [p for p in policies if p not in KNOWN_POLICIES]
    if unknown or not policies:
        what = f"unknown policy {unknown[0]!r}" if unknown else "no policies"
        print(f"{PROG}: error: {what}; choose from {', '.join(KNOWN_POLICIES)}",
              file=sys.stderr)
        return 2
    scenes = tuple(dict.fromkeys(args.scene or SCENES))
    started = time.perf_counter()
    report = run_seeds(range(args.seeds), policies, scenes, sigma=args.sigma)
    print(format_table(report))
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "report.json").write_text(json.dumps(report, indent=1, sort_keys=True) + "\n")
        plot(scenes, policies, args.plot_seed, args.sigma, out / "colour-windows.png")
        print(f"wrote {out / 'report.json'} and {out / 'colour-windows.png'}")
    print(f"{args.seeds} seed(s) in {time.perf_counter() - started:.1f} s")
    return 0


def format_table(report: dict) -> str:
    """Per scene and policy: mean looks per window, at window 1 while predictable, and the
    seeds in which each event (and every event) was recognised."""
    lines = []
    n = len(report["settings"]["seeds"])
    for scene, entry in report["scenes"].items():
        windows = entry["windows"]
        named = ", ".join(f"{i + 1}={w}" for i, w in enumerate(windows))
        lines.append(f"scene {scene}: windows {named}")
        head = ["policy", *[f"looks {i + 1}" for i in range(len(windows))],
                "looks 1 predictable", *[f"recognised {w}" for w in entry["summary"][
                    next(iter(entry["summary"]))]["recognised"]], "all recognised"]
        rows = [head]
        for policy, s in entry["summary"].items():
            rows.append([policy, *[f"{v:.1f}" for v in s["mean_looks"]],
                         f"{s['mean_looks_while_predictable']:.1f}",
                         *[f"{v}/{n}" for v in s["recognised"].values()],
                         f"{s['all_recognised']}/{n}"])
        widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
        for k, row in enumerate(rows):
            lines.append("  ".join(c.rjust(w) if i else c.ljust(w)
                                   for i, (c, w) in enumerate(zip(row, widths, strict=True))))
            if k == 0:
                lines.append("-" * len(lines[-1]))
        lines.append("")
    s = report["settings"]
    lines.append(f"budget 1, {s['steps']} steps, sigma {s['sigma']:g}, {n} seed(s); looks are "
                 "means over seeds; 'predictable': after window 1's first observed blue")
    return "\n".join(lines)


def plot(scenes, policies, seed: int, sigma: float, path: Path) -> None:
    """The thesis-style figure of one seed (see the module docstring)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stare.experiments.colour_windows import (
        SCENES,
        WINDOWS,
        colour_grammars,
        make_scene,
        run_policy,
    )

    grammars = colour_grammars()
    names = [g.grammar.name for g in grammars]
    width = max(len(SCENES[s]) for s in scenes)
    fig, axes = plt.subplots(len(scenes), width, figsize=(4.2 * width, 2.9 * len(scenes)),
                             squeeze=False)
    for row, scene_name in enumerate(scenes):
        scene = make_scene(seed, scene_name, sigma)
        runs = [run_policy(scene, p, grammars, sigma=sigma, seed=seed) for p in policies]
        for w, window in enumerate(scene.windows):
            ax = axes[row][w]
            grammar = WINDOWS[window][1] or "rgb"
            g = names.index(grammar)
            steps = range(1, scene.colours.shape[1] + 1)
            for run in runs:
                y = run.posterior[w, :, g]
                style = dict(linestyle="--", color="0.6") if run.policy == "all" else {}
                line, = ax.plot(steps, y, linewidth=1.2, label=run.policy, **style)
                marker = MARKERS.get(run.policy, "x")
                if marker:
                    seen = run.looked[w]
                    ax.plot([t + 1 for t in range(len(y)) if seen[t]], y[seen], marker,
                            color=line.get_color(), markersize=6, fillstyle="none")
            colours = scene.colours[w].clip(0, 1)
            ax.scatter(list(steps), [-0.1] * len(colours), c=colours, marker="s", s=40)
            ax.set_ylim(-0.18, 1.05)
            ax.set_title(f"{scene_name}: window {w + 1} ({window})", fontsize=9)
            ax.set_ylabel(f"P({grammar})", fontsize=8)
            ax.set_xlabel("step")
        for w in range(len(scene.windows), width):
            axes[row][w].axis("off")
    axes[0][0].legend(fontsize=7, loc="center left")
    fig.suptitle(f"colour windows, seed {seed}, budget 1: markers = steps the policy observed "
                 "the window (o MEA, s MMIA, ^ MMIA-thesis); squares below: the colours shown",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
