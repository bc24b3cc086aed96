"""``stare eval``'s outputs: ``report.json``, the ROC figure, and the lines printed after
the table (decision cost, detector calls saved)."""

from __future__ import annotations

import json
from pathlib import Path


def timing_line(timing: dict[str, float]) -> str:
    """Each policy's mean CPU µs per attention decision, and its ratio to mmia's."""
    base = timing.get("mmia")
    parts = [f"{p} {us:,.0f}" + (f" (x{us / base:.2f})" if base else "")
             for p, us in timing.items()]
    return "decision cost, CPU µs per step (not in report.json): " + ", ".join(parts)


def write_report(report: dict, out: Path, elapsed: float, *tables: str) -> None:
    """``OUT/report.json`` and ``OUT/roc.png``; print ``tables``, the calls saved, where."""
    out.mkdir(parents=True, exist_ok=True)
    (out / "report.json").write_text(
        json.dumps(report, sort_keys=True, indent=1, allow_nan=False) + "\n")
    if report["settings"].get("score") == "thesis":
        from stare.cli.evaluate.thesis import plot_roc_thesis

        plot_roc_thesis(report, out / "roc.png")
    else:
        plot_roc(report, out / "roc.png")
    for table in tables:
        print(table)
    saved = calls_saved(report)
    if saved:
        print(saved)
    print(f"wrote {out / 'report.json'} and {out / 'roc.png'} in {elapsed:.1f} s")


def calls_saved(report: dict) -> str | None:
    """One line: each policy's detector calls saved against ``all`` (None without it)."""
    policies = report["policies"]
    if "all" not in policies or not policies["all"]["mean"]["detector_calls"]:
        return None
    every = policies["all"]["mean"]["detector_calls"]
    parts = [f"{p} {1 - e['mean']['detector_calls'] / every:.1%}"
             for p, e in policies.items() if p != "all"]
    return (f"detector calls saved against `all` ({every:.0f} calls): "
            + (", ".join(parts) or "-"))


def plot_roc(report: dict, path: str | Path) -> None:
    """ROC curves pooled over seeds: a panel per grammar and the macro average, a curve per
    policy (the legend gives the mean AUC over seeds)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from stare.evaluation.metrics import macro_roc, roc_curve

    names = report["settings"]["grammars"]
    panels = [*names, "macro"]
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8), squeeze=False)
    for policy, entry in report["policies"].items():
        tracks = [t for seed in entry["per_seed"] for t in seed["tracks"]]
        truth = [t["activity"] for t in tracks]
        probs = {g: [t["final_posterior"][g] for t in tracks] for g in names}
        for ax, panel in zip(axes[0], panels, strict=True):
            if panel == "macro":
                curve = macro_roc(probs, truth) if tracks else None
                auc = entry["mean"]["macro"]
            else:
                labels = [a == panel for a in truth]
                curve = None
                if any(labels) and not all(labels):
                    fpr, tpr, _ = roc_curve(probs[panel], labels)
                    curve = (fpr, tpr)
                auc = entry["mean"]["auc"][panel]
            if curve is None:
                continue
            label = f"{policy} ({auc:.3f})" if auc is not None else policy
            ax.plot(curve[0], curve[1], label=label, linewidth=1.4)
    for ax, panel in zip(axes[0], panels, strict=True):
        ax.plot([0, 1], [0, 1], color="0.8", linewidth=0.8, linestyle="--")
        ax.set_title(panel if panel == "macro" else f"{panel} vs rest")
        ax.set_xlabel("false positive rate")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.01)
        if ax.lines[:-1]:
            ax.legend(fontsize=7, loc="lower right")
        else:
            ax.text(0.5, 0.5, "one class only:\nno ROC", ha="center", va="center")
    axes[0][0].set_ylabel("true positive rate")
    s = report["settings"]
    fig.suptitle(f"budget {s['budget']}, {len(s['seeds'])} seed(s), "
                 f"{sum(c['n_tracks'] for c in report['clips'])} tracks", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
