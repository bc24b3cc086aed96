"""What `stare discover` and the discovery experiments print and write: the table of
the thesis's Fig. 5.5, the scatter of Fig. 5.4, the chosen symbol set and its grammar.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

TABLE_HEAD = ("kappa", "-log P(M) mean +- sd", "-log P(D|M) mean +- sd", "nodes", "votes")


def table_rows(discovery, scores: Mapping[int, object] | None = None) -> list[list[str]]:
    """Per system: kappa, both description lengths over the search's nodes (mean +- sd),
    the nodes scored, the votes, and with ``scores`` (kappa -> evaluate.Score) the
    success rate and the per-segment accuracy."""
    rows = []
    for c in discovery.candidates:
        m, d = c.points[:, 0], c.points[:, 1]
        row = [str(c.kappa), f"{m.mean():.1f} +- {m.std():.1f}", f"{d.mean():.1f} +- {d.std():.1f}",
               str(len(c.points)), str(discovery.votes[c.kappa])]
        if scores is not None:
            s = scores[c.kappa]
            row += [f"{s.rate:.2f}", f"{s.accuracy:.2f}"]
        rows.append(row)
    return rows


def markdown(head, rows) -> str:
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def print_table(discovery, scores=None, title: str | None = None) -> None:
    head = TABLE_HEAD + (("S (success)", "accuracy") if scores is not None else ())
    if title:
        print(title)
    print(markdown(head, table_rows(discovery, scores)))
    best = [c.kappa for c in discovery.best()]
    print("ranked by votes: " + ", ".join(f"psi_{k} ({discovery.votes[k]})" for k in best))


def scatter(discovery, path: Path, title: str = "") -> None:
    """Fig. 5.4: every node's (-log P(M), -log P(D|M)), one colour per system, the points
    of S* as squares."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 5))
    colours = plt.get_cmap("tab10")
    offset = 0
    for i, c in enumerate(discovery.candidates):
        front = discovery.front[offset:offset + len(c.points)]
        offset += len(c.points)
        colour = colours(i % 10)
        ax.scatter(c.points[~front, 0], c.points[~front, 1], s=8, color=colour, alpha=0.5,
                   label=f"psi_{c.kappa} ({discovery.votes[c.kappa]} votes)")
        ax.scatter(c.points[front, 0], c.points[front, 1], s=40, marker="s",
                   facecolor="none", edgecolor=colour)
    ax.set_xlabel("-log P(M) (nats)")
    ax.set_ylabel("-log P(D|M) (nats)")
    ax.set_title(title or "description lengths of every search node; S* as squares")
    ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def grammar_file(candidate, name: str, header: list[str]) -> str:
    """The chosen system's learnt grammar as `.scfg` text, checked by reading it back."""
    from stare.grammar.durations import grammar_text
    from stare.grammar.reader import parse_grammar

    grammar = candidate.result.best.grammar.to_grammar(name)
    text = grammar_text(grammar, header)
    parse_grammar(text, name, f"<{name}>")  # GrammarError if it would not read back
    return text


def write_outputs(discovery, out: Path, header: list[str]) -> tuple[Path, Path, Path]:
    """Write ``symbols.json`` and ``grammar.scfg`` of the best-voted system and the
    scatter ``scatter.png`` into ``out``."""
    from stare.discovery.symbols import save_symbols

    out.mkdir(parents=True, exist_ok=True)
    best = discovery.best(1)[0]
    symbols, grammar, plot = out / "symbols.json", out / "grammar.scfg", out / "scatter.png"
    save_symbols(best.symbols, symbols)
    c = best.result
    grammar.write_text(grammar_file(best, "discovered", header + [
        f"psi_{best.kappa}: {best.kappa} symbols ({', '.join(best.symbols.names)}; means "
        f"in {symbols.name}), {discovery.votes[best.kappa]} votes.",
        f"Model -log P(M) = {c.best.model:.3f}, data -log P(D|M) = {c.data:.3f} nats."]))
    scatter(discovery, plot)
    return symbols, grammar, plot


def spread(values) -> str:
    v = np.asarray(values, dtype=float)
    return f"{v.mean():.2f} +- {v.std():.2f}"
