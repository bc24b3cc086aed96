"""``stare experiment discover-hanoi``: symbol discovery on simulated Towers of Hanoi
segments over several seeds (section 5.3, Figs. 5.4 and 5.5).

::

    stare experiment discover-hanoi [--seeds 10] [--max-symbols 8] [--out OUT] ...

Per seed: six demonstrations (2 and 3 disks, three times each; `stare.discovery.hanoi`),
psi_1..psi_K discovered and voted, and each system's grammar parses the input
demonstrations (success: the parsed symbols, mapped to the nearest true action, are the
intended moves; `stare.discovery.evaluate`). Prints, per kappa, both description lengths
(mean +- sd over seeds of each seed's mean over its search nodes), the votes (mean over
seeds), how often the system was among the two best-voted, and its success rate, beside
the thesis's Fig. 5.5; then in how many seeds the true 5 symbols were among the two
best-voted. Writes ``OUT/discover-hanoi.json`` (every seed's figures) and
``OUT/discover-hanoi.png`` (Fig. 5.4 for the first seed).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

from stare.cli.args import positive_int
from stare.cli.discover import add_learner_arguments, settings_of

#: Fig. 5.5, Towers of Hanoi: kappa -> (votes, success rate).
THESIS_HANOI = {1: (2, 0.00), 2: (6, 0.00), 3: (15, 0.00), 4: (8, 0.00), 5: (13, 0.92),
                6: (9, 0.50), 7: (0, 0.92), 8: (0, 0.67)}
SUMMARIES = {"discover-hanoi": "symbol discovery on simulated Towers of Hanoi (section 5.3, "
                               "Fig. 5.5): votes and parsing success per kappa"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=positive_int, default=10, metavar="N",
                        help="seeds 0 .. N-1 (default 10)")
    parser.add_argument("--out", default="out/experiments", metavar="DIR",
                        help="where the report and the plot go (default out/experiments)")
    add_learner_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no progress lines")


def run_seed(seed: int, args: argparse.Namespace):
    from stare.discovery import hanoi
    from stare.discovery.evaluate import prototypes, score
    from stare.discovery.select import discover

    train, _ = hanoi.dataset(seed)
    vectors, truth = [d.vectors for d in train], [d.truth for d in train]
    found = discover(vectors, args.max_symbols, settings_of(args))
    protos = prototypes(vectors, truth)
    return found, {c.kappa: score(c, protos, vectors, truth) for c in found.candidates}


def run(args: argparse.Namespace) -> int:
    """Symbol discovery on simulated Towers of Hanoi (section 5.3): votes, success."""
    import numpy as np

    from stare.cli.discover_report import markdown, print_table, scatter

    true_kappa, top = 5, 2
    if args.max_symbols < true_kappa:
        print(f"stare experiment discover-hanoi: error: --max-symbols must be at least "
              f"{true_kappa} (the true alphabet)", file=sys.stderr)
        return 2
    started = time.perf_counter()
    seeds = []
    for seed in range(args.seeds):
        found, scores = run_seed(seed, args)
        best = [c.kappa for c in found.best(top)]
        seeds.append({"seed": seed, "best": [c.kappa for c in found.best()],
                      "votes": {str(k): v for k, v in found.votes.items()},
                      "model_mean": {str(c.kappa): float(c.points[:, 0].mean())
                                     for c in found.candidates},
                      "data_mean": {str(c.kappa): float(c.points[:, 1].mean())
                                    for c in found.candidates},
                      "success": {str(k): s.rate for k, s in scores.items()},
                      "accuracy": {str(k): s.accuracy for k, s in scores.items()}})
        if seed == 0:
            print_table(found, scores, title="seed 0:")
            scatter(found, Path(args.out) / "discover-hanoi.png",
                    "simulated Towers of Hanoi, seed 0: every search node; S* as squares")
        if not args.no_progress:
            print(f"seed {seed}: two best-voted psi_{best[0]}, psi_{best[1]} "
                  f"({time.perf_counter() - started:.0f} s)", file=sys.stderr, flush=True)
    rows = []
    for k in range(1, args.max_symbols + 1):
        key = str(k)
        m = np.array([s["model_mean"][key] for s in seeds])
        d = np.array([s["data_mean"][key] for s in seeds])
        v = np.array([s["votes"][key] for s in seeds])
        ok = np.array([s["success"][key] for s in seeds])
        among = sum(k in s["best"][:top] for s in seeds)
        tv, ts = THESIS_HANOI.get(k, ("-", "-"))
        rows.append([key, f"{m.mean():.1f} +- {m.std():.1f}", f"{d.mean():.1f} +- {d.std():.1f}",
                     f"{v.mean():.1f}", f"{among}/{len(seeds)}", f"{ok.mean():.2f}", str(tv),
                     f"{ts:.2f}" if ts != "-" else ts])
    print(f"\n{len(seeds)} seeds, psi_1..psi_{args.max_symbols}, "
          f"{time.perf_counter() - started:.0f} s:")
    print(markdown(("kappa", "-log P(M)", "-log P(D|M)", "votes (mean)", "in best 2",
                    "S", "thesis V", "thesis S"), rows))
    hits = sum(true_kappa in s["best"][:top] for s in seeds)
    print(f"the true {true_kappa} symbols among the {top} best-voted in {hits} of "
          f"{len(seeds)} seeds")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "discover-hanoi.json").write_text(json.dumps(
        {"seeds": seeds, "hits": hits, "settings": vars(args) | {"_experiment": None}},
        indent=1, default=str) + "\n")
    print(f"wrote {out / 'discover-hanoi.json'}, {out / 'discover-hanoi.png'}")
    return 0
