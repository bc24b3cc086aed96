"""The thesis's VIRAT protocol in ``stare eval`` (section 6.3): the grammars it names and
its ROC figure (Fig. 6.4). The score itself is `stare.evaluation.scores.final_scores`.
"""

from __future__ import annotations

from pathlib import Path


def chosen_grammars(directory: str, names: str) -> list[Path]:
    """The grammar files ``DIR/NAME.scfg`` of ``--activities NAME,NAME``; a name without its
    file is a `FileNotFoundError` listing the directory's grammars."""
    chosen = [n.strip() for n in names.split(",") if n.strip()]
    if not chosen or len(set(chosen)) != len(chosen):
        raise ValueError(f"--activities needs distinct grammar names, got {names!r}")
    folder = Path(directory)
    files = [folder / f"{n}.scfg" for n in chosen]
    missing = [f for f in files if not f.is_file()]
    if missing:
        have = sorted(p.stem for p in folder.glob("*.scfg"))
        raise FileNotFoundError(f"--activities: no grammar {missing[0]} (the directory has "
                                f"{', '.join(have) or 'no .scfg files'})")
    return files


def plot_roc_thesis(report: dict, path: str | Path) -> None:
    """Fig. 6.4's ROC: one panel per grammar against the others (one panel for two
    grammars, the first's), a curve per policy pooled over seeds, its mean AUC in the
    legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stare.evaluation.metrics import roc_curve

    names = report["settings"]["grammars"]
    panels = names if len(names) > 2 else names[:1]
    fig, axes = plt.subplots(1, len(panels), figsize=(4.4 * len(panels), 4.2), squeeze=False)
    for ax, panel in zip(axes[0], panels, strict=True):
        drawn = 0
        for policy, entry in report["policies"].items():
            tracks = [t for seed in entry["per_seed"] for t in seed["tracks"]]
            labels = [t["activity"] == panel for t in tracks]
            if not any(labels) or all(labels):
                continue
            fpr, tpr, _ = roc_curve([t["final_posterior"][panel] for t in tracks], labels)
            auc = entry["mean"]["auc"][panel]
            ax.plot(fpr, tpr, linewidth=1.4,
                    label=f"{policy} ({auc:.3f})" if auc is not None else policy)
            drawn += 1
        ax.plot([0, 1], [0, 1], color="0.8", linewidth=0.8, linestyle="--")
        rest = [n for n in names if n != panel]
        ax.set_title(f"{panel} vs {rest[0] if len(rest) == 1 else 'rest'}")
        ax.set_xlabel("false positive rate")
        ax.set_ylabel("true positive rate")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.01)
        if drawn:
            ax.legend(fontsize=8, loc="lower right", title="policy (ROC area)")
        else:
            ax.text(0.5, 0.5, "one class only:\nno ROC", ha="center", va="center")
    s = report["settings"]
    n_tracks = len(next(iter(report["policies"].values()))["per_seed"][0]["tracks"])
    fig.suptitle(f"thesis protocol: Viterbi log-likelihood per observation\nbudget "
                 f"{s['budget']}, {len(s['seeds'])} seed(s), {n_tracks} tracks scored per seed",
                 fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
