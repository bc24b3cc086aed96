"""``stare experiment discover-hanoi|discover-parking``: symbol discovery on simulated
Towers of Hanoi segments over several seeds (section 5.3, Figs. 5.4 and 5.5), and on the
project's generated parking-lot clips.

::

    stare experiment discover-hanoi [--seeds 10] [--max-symbols 8] [--out OUT] ...
    stare experiment discover-parking [--clips DIR | --seconds 30 --seed 3]
                                      [--descriptor motion|crops|statistics]
                                      [--groups G,G] [--purity-only] [--out OUT] ...

``discover-parking`` renders one clip with `stare synth` (or reads ``--clips DIR``), takes
one segment per step of each annotated person (``--descriptor``: the box's motion, default,
or the crop descriptors; `stare.cli.discover.clips`), prints the purity of each Ward
cut (the fraction of steps whose cluster's commonest action is their own), discovers psi_1..psi_K
and prints Fig. 5.5's table with the success rate and per-step accuracy of parsing each
person's steps; the clips' annotated actions are the truth (their number the true kappa,
7 on the generated clips), and it says whether that system is among the three
best-voted (``--purity-only``: stop after the purities). It writes
``OUT/discover-parking.png`` (Fig. 5.4).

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

from stare.cli.args import non_negative_int, positive_int
from stare.cli.discover import add_descriptor_argument, add_learner_arguments, settings_of

#: Fig. 5.5, Towers of Hanoi: kappa -> (votes, success rate).
THESIS_HANOI = {1: (2, 0.00), 2: (6, 0.00), 3: (15, 0.00), 4: (8, 0.00), 5: (13, 0.92),
                6: (9, 0.50), 7: (0, 0.92), 8: (0, 0.67)}
SUMMARIES = {"discover-hanoi": "symbol discovery on simulated Towers of Hanoi (section 5.3, "
                               "Fig. 5.5): votes and parsing success per kappa",
             "discover-parking": "symbol discovery on generated parking-lot clips (crop or "
                                 "motion descriptors per step): votes and parsing per kappa"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=positive_int, default=10, metavar="N",
                        help="discover-hanoi: seeds 0 .. N-1 (default 10)")
    parser.add_argument("--clips", metavar="DIR",
                        help="discover-parking: clips to read instead of rendering one")
    parser.add_argument("--seconds", type=positive_int, default=30,
                        help="discover-parking: length of the clip rendered (default 30)")
    parser.add_argument("--seed", type=non_negative_int, default=3,
                        help="discover-parking: the rendered clip's seed (default 3)")
    add_descriptor_argument(parser)
    parser.add_argument("--purity-only", action="store_true",
                        help="discover-parking: print the Ward cuts' purity and stop (how "
                             "the descriptor settings were chosen on the development clips)")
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
    """Symbol discovery on simulated Hanoi segments or generated parking-lot clips."""
    if args.experiment == "discover-parking":
        return run_parking(args)
    return run_hanoi(args)


def run_parking(args: argparse.Namespace) -> int:
    import numpy as np

    from stare.cli import synth
    from stare.cli.discover.clips import clip_segments
    from stare.cli.discover.report import print_table, scatter
    from stare.discovery.evaluate import prototypes, score
    from stare.discovery.select import discover

    top = 3
    clips = args.clips
    if clips is None:
        clips = str(Path(args.out) / "discover-parking-clips")
        # `stare synth` itself, not through stare.cli.main, which imports this package
        synth_parser = argparse.ArgumentParser(prog="stare synth")
        synth.add_arguments(synth_parser)
        status = synth.run(synth_parser.parse_args([
            "--out", clips, "--clips", "1", "--seconds", str(args.seconds),
            "--size", "640x360", "--seed", str(args.seed), "--no-progress"]))
        if status:
            return status
    started = time.perf_counter()
    try:
        seg = clip_segments(clips, descriptor=args.descriptor, groups=args.groups)
        if args.merge:
            from stare.discovery.runs import merged

            seg = merged(seg, args.merge)
    except (OSError, ValueError) as error:
        print(f"stare experiment discover-parking: error: {error}", file=sys.stderr)
        return 2
    from stare.discovery.clustering import candidate_systems
    from stare.discovery.evaluate import purity

    flat = [s for ts in seg.truth for s in ts]
    cuts = candidate_systems(np.concatenate(seg.vectors), args.max_symbols)
    # the truth (the annotated actions) only scores the result and names the target
    true_kappa = len(set(flat))
    what = f"runs (--merge {args.merge:g})" if args.merge else "steps"
    print(f"{args.descriptor} descriptors ({seg.vectors[0].shape[1]} values: "
          f"{', '.join(seg.columns)}), {len(seg.names)} people, {len(flat)} {what}, "
          f"{true_kappa} true actions; purity per kappa: "
          + ", ".join(f"{c.kappa}: {purity(c.labels, flat):.2f}" for c in cuts))
    if args.purity_only:
        return 0
    found = discover(seg.vectors, args.max_symbols, settings_of(args), seg.names)
    protos = prototypes(seg.vectors, seg.truth)
    scores = {c.kappa: score(c, protos, seg.vectors, seg.truth) for c in found.candidates}
    n = sum(len(v) for v in seg.vectors)
    print(f"{clips}: {len(seg.names)} people, {n} {what}, {len(protos)} true actions, "
          f"psi_1..psi_{args.max_symbols} in {time.perf_counter() - started:.0f} s")
    print_table(found, scores)
    best = [c.kappa for c in found.best(top)]
    print(f"the true {true_kappa} symbols among the {top} best-voted: "
          f"{'yes' if true_kappa in best else 'no'} ({', '.join(f'psi_{k}' for k in best)})")
    scatter(found, Path(args.out) / "discover-parking.png",
            "generated parking-lot clips: every search node; S* as squares")
    print(f"wrote {Path(args.out) / 'discover-parking.png'}")
    return 0


def run_hanoi(args: argparse.Namespace) -> int:
    import numpy as np

    from stare.cli.discover.report import markdown, print_table, scatter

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
