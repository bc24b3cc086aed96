"""Grammar-size cases of ``stare bench parser``: load, compile, parse and Viterbi time and
peak memory of one large generated grammar, each repetition in a fresh process.

Cases (the same sizes under ``--quick``, which only runs them once):

``size/unit-chain-N``
    ``S -> S X1 [0.5] | X1 [0.5]`` and a unit chain ``Xi -> Xi+1 [0.5] | t [0.5]``
    of N unit rules (N + 1 nonterminals, 2N + 1 rules): its left-corner and unit
    closures hold N^2 / 2 pairs, the dense worst case of a sparse relation.
``size/alternatives-N``
    ``S -> S T [0.5] | T [0.5]`` and ``T -> A0 | ... | AN-1`` (N alternatives of one
    nonterminal, each ``Ai -> t t [0.5] | t [0.5]``): N + 2 nonterminals, 3N + 2 rules.

Both over 8 terminals, on a 20-step soft input (uniform likelihoods in [0.05, 1],
fixed seed). Per repetition: ``load_s`` (read and check the ``.scfg`` file),
``compile_s`` (`CompiledGrammar`), ``parse_s`` (20 `EarleyParser` steps),
``viterbi_s`` (the track's first Viterbi parse, which builds the grammar's Viterbi
tables), ``viterbi_again_s`` (a second one: the tables are shared), ``total_s``
(the four first ones) and ``peak_rss_mb`` (the process's peak resident memory,
`resource.getrusage`, the interpreter and numpy/scipy included; ``base_rss_mb`` is
the peak before the grammar is read). A fresh process per repetition, so the peak
is the case's own. Medians over the repetitions. The target: total < 2 s and peak
RSS < 300 MB for unit-chain-800 and alternatives-5000.
"""

from __future__ import annotations

import multiprocessing
import resource
import statistics
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

ALPHABET = tuple(f"t{i}" for i in range(8))
STEPS = 20
SEED = 20261216
TARGET_S = 2.0
TARGET_MB = 300.0
TARGET_CASES = ("size/unit-chain-800", "size/alternatives-5000")


def unit_chain_text(n: int) -> str:
    k = len(ALPHABET)
    lines = ["S -> S X1 [0.5] | X1 [0.5]"]
    lines += [f"X{i} -> X{i + 1} [0.5] | t{i % k} [0.5]" for i in range(1, n)]
    lines.append(f"X{n} -> t{n % k} [1.0]")
    return "\n".join(lines) + "\n"


def alternatives_text(n: int) -> str:
    k = len(ALPHABET)
    p = 1.0 / n
    lines = ["S -> S T [0.5] | T [0.5]",
             "T -> " + "\n   | ".join(f"A{i} [{p!r}]" for i in range(n))]
    lines += [f"A{i} -> t{i % k} t{(i // k) % k} [0.5] | t{(i // k // k) % k} [0.5]"
              for i in range(n)]
    return "\n".join(lines) + "\n"


CASES = {
    "size/unit-chain-800": (unit_chain_text, 800),
    "size/unit-chain-2000": (unit_chain_text, 2000),
    "size/alternatives-5000": (alternatives_text, 5000),
}


def select(filters: Sequence[str] | None) -> list[str]:
    """Case names matching ``filters`` (a name, or a prefix ending at a '/'); None: all."""
    if filters is None:
        return list(CASES)
    return [name for name in CASES
            if any(name == f.rstrip("/") or name.startswith(f.rstrip("/") + "/")
                   for f in filters)]


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _one(name: str) -> dict:
    """One repetition, in a fresh process (see `measure`)."""
    from stare.grammar.compiled import CompiledGrammar
    from stare.grammar.reader import load_grammar
    from stare.parsing.earley import EarleyParser

    make, n = CASES[name]
    obs = np.random.default_rng(SEED).uniform(0.05, 1.0, size=(STEPS, len(ALPHABET)))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / (name.split("/")[-1] + ".scfg")
        path.write_text(make(n), encoding="utf-8")
        base = _peak_mb()
        clock = time.perf_counter
        t0 = clock()
        grammar = load_grammar(path)
        t1 = clock()
        compiled = CompiledGrammar(grammar, ALPHABET)
        t2 = clock()
        parser = EarleyParser(compiled)
        for row in obs:
            parser.step(row)
        t3 = clock()
        first = parser.viterbi()
        t4 = clock()
        parser.viterbi()
        t5 = clock()
    return {"nonterminals": compiled.n_nonterminals, "rules": len(grammar.rules),
            "load_s": t1 - t0, "compile_s": t2 - t1, "parse_s": t3 - t2,
            "viterbi_s": t4 - t3, "viterbi_again_s": t5 - t4, "total_s": t4 - t0,
            "peak_rss_mb": _peak_mb(), "base_rss_mb": base,
            "prefix_log_likelihood": parser.prefix_log_likelihood,
            "viterbi_log_probability": first.log_probability}


def measure(name: str, repeat: int) -> dict:
    """Medians over ``repeat`` fresh processes (spawned: a fork would inherit our peak)."""
    context = multiprocessing.get_context("spawn")
    runs = []
    for _ in range(repeat):
        with context.Pool(1) as pool:
            runs.append(pool.apply(_one, (name,)))
    out = {"case": name, "repeats": repeat, "steps": STEPS}
    for key, value in runs[0].items():
        out[key] = statistics.median(r[key] for r in runs) if key.endswith(("_s", "_mb")) \
            else value
    out["total_s_runs"] = [r["total_s"] for r in runs]
    if name in TARGET_CASES:
        out["ok"] = out["total_s"] < TARGET_S and out["peak_rss_mb"] < TARGET_MB
    else:
        out["ok"] = None
    return out


def format_rows(rows: list[dict]) -> list[str]:
    """The table lines for the size cases."""
    head = ["case", "NTs", "rules", "load s", "compile s", f"parse s ({STEPS})", "viterbi s",
            "again s", "total s", "peak MB", "base MB", "target"]
    table = [head]
    for r in rows:
        table.append([r["case"], f"{r['nonterminals']:,}", f"{r['rules']:,}",
                      f"{r['load_s']:.3f}", f"{r['compile_s']:.3f}", f"{r['parse_s']:.3f}",
                      f"{r['viterbi_s']:.3f}", f"{r['viterbi_again_s']:.3f}",
                      f"{r['total_s']:.3f}", f"{r['peak_rss_mb']:.0f}", f"{r['base_rss_mb']:.0f}",
                      "" if r["ok"] is None else ("ok" if r["ok"] else "OVER")])
    widths = [max(len(row[i]) for row in table) for i in range(len(head))]
    lines = []
    for k, row in enumerate(table):
        lines.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                               for i, (c, w) in enumerate(zip(row, widths, strict=True))).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return [f"Grammar size (median of {rows[0]['repeats']} fresh process(es); target for "
            f"{' and '.join(TARGET_CASES)}: total < {TARGET_S:g} s, peak RSS < "
            f"{TARGET_MB:g} MB):", ""] + ["  " + line for line in lines] + [
            "", "total: load + compile + parse + first Viterbi (which builds the Viterbi "
            "tables; 'again' reuses them);", "peak MB: peak RSS of the process, interpreter "
            "and imports included (base MB: before the grammar is read)."]
