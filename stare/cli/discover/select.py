"""``stare experiment discover-select``: choose the parking-lot segment settings on
development clips, with their labels, before discovery is run on held-out clips.

::

    stare experiment discover-select --clips DEV [--max-symbols 10] [--kappas 5-10]
                                     [--thresholds 0,1,2,4,8] [--top 8] [--require G,G]

For every subset of the statistic groups (`stare.discovery.statistics.GROUPS`) that holds
``place`` or ``velocity`` and every run threshold (`stare.discovery.runs.merge_runs`), each
development clip is cut by Ward's tree into kappa clusters, kappa = 1..K, and scored by the
adjusted Rand index of its steps (each step takes its run's cluster) against the steps'
annotated actions; a setting's score on a clip is the mean over ``--kappas``. Settings are
ranked by their worse clip (so that one clip's luck does not choose them), and the best
``--top`` are printed with each clip's score. ``--require G,G`` keeps only the subsets
holding at least one of those groups (``--require lid,door,presence``: the
best settings that use the scene beside the person, `stare.discovery.scene`). The labels
are read here only: this is the tuning step of the protocol in docs/discovery.md, never
part of discovery.
"""

from __future__ import annotations

import argparse
import itertools
import sys

import numpy as np

from stare.cli.args import positive_int

SUMMARIES = {"discover-select": "choose the parking-lot segment settings on development "
                                "clips (adjusted Rand index of Ward's cuts, worse clip)"}


def _kappas(text: str) -> tuple[int, int]:
    try:
        low, high = (int(v) for v in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LOW-HIGH, got {text!r}") from None
    if not 1 <= low <= high:
        raise argparse.ArgumentTypeError(f"expected 1 <= LOW <= HIGH, got {text!r}")
    return low, high


def _thresholds(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected numbers, got {text!r}") from None
    if not values or any(not v >= 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected numbers >= 0, got {text!r}")
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from stare.cli.discover import _groups

    parser.add_argument("--clips", required=True, metavar="DIR",
                        help="the development clips (a directory of at least two)")
    parser.add_argument("--max-symbols", type=positive_int, default=10, metavar="K",
                        help="Ward's cuts 1..K (default 10)")
    parser.add_argument("--kappas", type=_kappas, default=(5, 10), metavar="LOW-HIGH",
                        help="the cuts whose scores are averaged (default 5-10)")
    parser.add_argument("--thresholds", type=_thresholds, default=(0, 1, 2, 4, 8),
                        metavar="T,T", help="run thresholds tried (default 0,1,2,4,8)")
    parser.add_argument("--top", type=positive_int, default=8,
                        help="how many settings to print (default 8)")
    parser.add_argument("--require", type=_groups, default=(), metavar="G,G",
                        help="only subsets holding at least one of these groups")


def scores(vectors: list[np.ndarray], truth: list[tuple[str, ...]], columns: tuple[str, ...],
           groups: tuple[str, ...], threshold: float, max_symbols: int) -> list[float]:
    """The adjusted Rand index of each of Ward's cuts 1..max_symbols on one clip's people
    (``vectors``: one array per person over ``columns``; the ``groups`` are standardised
    over the clip and weighted as `stare.discovery.statistics.weighted` does)."""
    from sklearn.metrics import adjusted_rand_score

    from stare.discovery.clustering import candidate_systems
    from stare.discovery.runs import merge_runs
    from stare.discovery.statistics import GROUPS

    keep = [columns.index(n) for g in groups for n in GROUPS[g]]
    scale = np.array([1 / np.sqrt(len(GROUPS[g])) for g in groups for _ in GROUPS[g]])
    # standardised over this clip alone, as discovery on one held-out clip standardises
    stacked = np.concatenate(vectors)[:, keep]
    mean, spread = stacked.mean(axis=0), stacked.std(axis=0)
    spread[spread == 0] = 1.0
    runs, means, steps = [], [], []
    for v, t in zip(vectors, truth, strict=True):
        z = (v[:, keep] - mean) / spread * scale
        for run in merge_runs(z, threshold):
            runs.append(len(run))
            means.append(z[run].mean(axis=0))
            steps.extend(t[i] for i in run)
    cuts = candidate_systems(np.stack(means), max_symbols)
    return [float(adjusted_rand_score(steps, np.repeat(c.labels, runs))) for c in cuts]


def run(args: argparse.Namespace) -> int:
    """Choose the segment settings on development clips (prints the ranking)."""
    from stare.cli.discover.clips import clip_segments
    from stare.discovery.statistics import GROUPS

    try:
        seg = clip_segments(args.clips, descriptor="statistics", groups=tuple(GROUPS))
    except (OSError, ValueError) as error:
        print(f"stare experiment discover-select: error: {error}", file=sys.stderr)
        return 2
    clips: dict[str, list[int]] = {}
    for i, name in enumerate(seg.names):
        clips.setdefault(name.rsplit("/", 1)[0], []).append(i)
    if len(clips) < 2:
        print(f"stare experiment discover-select: error: {args.clips}: give at least two "
              "clips (settings are ranked by the worse one)", file=sys.stderr)
        return 2
    low, high = args.kappas
    rows = []
    for size in range(1, len(GROUPS) + 1):
        for groups in itertools.combinations(GROUPS, size):
            if not {"place", "velocity"} & set(groups) or (
                    args.require and not set(args.require) & set(groups)):
                continue
            for threshold in args.thresholds:
                per_clip = []
                for members in clips.values():
                    ari = scores([seg.vectors[i] for i in members],
                                 [seg.truth[i] for i in members], seg.columns, groups,
                                 threshold, args.max_symbols)
                    per_clip.append(float(np.mean(ari[low - 1:high])))
                rows.append((min(per_clip), groups, threshold, per_clip))
    rows.sort(key=lambda r: -r[0])
    print(f"{args.clips}: {len(clips)} clips ({', '.join(clips)}), {len(rows)} settings; "
          f"mean adjusted Rand index of Ward's cuts {low}-{high}, ranked by the worse clip:")
    for worst, groups, threshold, per_clip in rows[:args.top]:
        print(f"  {worst:.3f}  --groups {','.join(groups)} --merge {threshold:g}  "
              f"(per clip: {', '.join(f'{v:.3f}' for v in per_clip)})")
    return 0
