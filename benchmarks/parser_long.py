"""Long-input cases of ``stare bench parser``: right recursion and the memory of a live track,
each case in a fresh process. They run only when named (``--case long``, ``--case memory``).

Cases (``--quick`` lengths in brackets):

``long/rr-10k``
    ``S -> A S [0.9] | A [0.1]``, ``A -> a [0.5] | b [0.5]`` on 10,000 [2,000] soft steps
    (likelihoods uniform in [0.01, 1], fixed seed), default beam. Prints the whole run's
    seconds (wall clock, and the process's CPU time, which the target is judged on
    because other jobs share the machine), the median step time over steps 51-150 and
    over the last 100, their ratio,
    and the largest relative error of the prefix log-likelihood against the closed form
    ``(t - 1) ln 0.9 + sum_s ln(0.5 (L_s[a] + L_s[b]))`` over every step t. Targets: at
    most 10 s in all, end / start <= 1.5, error <= 1e-9.
``long/rr-viterbi``
    The Viterbi parse (`stare.parsing.viterbi.search`) of the same grammar and input at
    1,000 and 10,000 [500, 1,000] steps: seconds per whole-track parse (wall and CPU) and
    the growth of the process's peak RSS.
``memory/shipped/G``, ``memory/durations/G``, ``memory/rr``
    One track stepped 100,000 [10,000] times: the shipped grammars
    (pipelines/virat/grammars, -durations) on the benchmark's noisy Delivery script at
    the pipelines' setting (``max_states=64``), and the right-recursive grammar above
    (default beam). ``keep_history=False``: the chart alone; the observations a parser
    keeps for its end-of-track Viterbi parse are 8 bytes per terminal and step on top
    (``history_mb``). Prints the resident memory (``/proc/self/statm``) after each tenth
    of the steps, the process's peak RSS, and the growth from the first tenth to the
    end. Target: flat (growth within a few MB, the allocator's noise).
"""

from __future__ import annotations

import math
import multiprocessing
import os
import resource
import time
from collections.abc import Sequence

import numpy as np

SEED = 20261216
RR_GRAMMAR = "S -> A S [0.9] | A [0.1]\nA -> a [0.5] | b [0.5]\n"
RR_ALPHABET = ("a", "b")
TARGET_S = 10.0
TARGET_RATIO = 1.5
TARGET_ERR = 1e-9
GRAMMAR_NAMES = ("delivery", "collection", "other")

CASES = (["long/rr-10k", "long/rr-viterbi"]
         + [f"memory/{d}/{g}" for d in ("shipped", "durations") for g in GRAMMAR_NAMES]
         + ["memory/rr"])


def select(filters: Sequence[str] | None) -> list[str]:
    """Case names matching ``filters`` (a name, or a prefix ending at a '/'); None: none."""
    if not filters:
        return []
    return [name for name in CASES
            if any(name == f.rstrip("/") or name.startswith(f.rstrip("/") + "/")
                   for f in filters)]


def rr_input(n: int) -> np.ndarray:
    return np.random.default_rng(SEED).uniform(0.01, 1.0, size=(n, len(RR_ALPHABET)))


def rr_closed_form(lik: np.ndarray) -> np.ndarray:
    """The exact prefix log-likelihood of the right-recursive grammar after each step."""
    t = np.arange(1, len(lik) + 1)
    return (t - 1) * math.log(0.9) + np.cumsum(np.log(0.5 * lik.sum(axis=1)))


def _rss_mb() -> float:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20


def _peak_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _rr_parser():
    from stare.grammar.reader import parse_grammar
    from stare.parsing.earley import EarleyParser

    return EarleyParser(parse_grammar(RR_GRAMMAR, "rr"), RR_ALPHABET, keep_history=False)


def _rr_steps(quick: bool) -> dict:
    n = 2000 if quick else 10000
    lik = rr_input(n)
    want = rr_closed_form(lik)
    parser = _rr_parser()
    times = np.zeros(n)
    got = np.zeros(n)
    clock = time.perf_counter
    cpu = time.process_time()
    for i, row in enumerate(lik):
        t0 = clock()
        got[i] = parser.step(row)
        times[i] = clock() - t0
    start = float(np.median(times[50:150])) * 1e6
    end = float(np.median(times[-100:])) * 1e6
    err = float(np.max(np.abs(got - want) / np.abs(want)))
    cpu = time.process_time() - cpu
    total = float(times.sum())
    return {"steps": n, "total_s": total, "cpu_s": cpu, "us_start": start, "us_end": end,
            "ratio": end / start, "max_rel_err": err, "live_origins": parser.n_live_origins,
            "store": parser._chart.n_store, "peak_rss_mb": _peak_mb(),
            "ok": cpu <= TARGET_S and end / start <= TARGET_RATIO and err <= TARGET_ERR}


def _rr_viterbi(quick: bool) -> dict:
    from stare.grammar.reader import parse_grammar
    from stare.parsing.viterbi.search import viterbi_parse

    grammar = parse_grammar(RR_GRAMMAR, "rr")
    rows = []
    for n in ((500, 1000) if quick else (1000, 10000)):
        lik = rr_input(n)
        before = _peak_mb()
        t0, c0 = time.perf_counter(), time.process_time()
        result = viterbi_parse(grammar, RR_ALPHABET, lik)
        rows.append({"steps": n, "seconds": time.perf_counter() - t0,
                     "cpu_s": time.process_time() - c0,
                     "peak_growth_mb": _peak_mb() - before,
                     "log_probability": result.log_probability})
    return {"viterbi": rows, "peak_rss_mb": _peak_mb(), "ok": None}


def _memory(name: str, quick: bool) -> dict:
    from benchmarks.parser_cases import (
        DURATION_GRAMMARS,
        SHIPPED_GRAMMARS,
        VIRAT_ALPHABET,
        delivery_input,
    )
    from stare.grammar.reader import load_grammar
    from stare.parsing.earley import EarleyParser

    n = 10_000 if quick else 100_000
    if name == "memory/rr":
        parser, obs = _rr_parser(), rr_input(n)
    else:
        _, kind, grammar = name.split("/")
        directory = SHIPPED_GRAMMARS if kind == "shipped" else DURATION_GRAMMARS
        parser = EarleyParser(load_grammar(directory / f"{grammar}.scfg"), VIRAT_ALPHABET,
                              max_states=64, keep_history=False)
        obs = delivery_input(n)
    rss, t0 = [], time.perf_counter()
    tenth = n // 10
    for i, row in enumerate(obs, 1):
        parser.step(row)
        if i % tenth == 0:
            rss.append(_rss_mb())
    return {"steps": n, "rss_mb": rss, "growth_mb": rss[-1] - rss[0], "peak_rss_mb": _peak_mb(),
            "seconds": time.perf_counter() - t0, "live_origins": parser.n_live_origins,
            "store": parser._chart.n_store,
            "history_mb": n * obs.shape[1] * 8 / 2**20, "ok": None}


def _one(name: str, quick: bool) -> dict:
    if name == "long/rr-10k":
        out = _rr_steps(quick)
    elif name == "long/rr-viterbi":
        out = _rr_viterbi(quick)
    else:
        out = _memory(name, quick)
    return {"case": name, **out}


def measure(name: str, quick: bool) -> dict:
    """One run of case ``name`` in a fresh process (spawned: a fork would inherit our peak)."""
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        return pool.apply(_one, (name, quick))


def format_rows(rows: list[dict]) -> list[str]:
    """The lines for the long and memory cases."""
    lines = []
    for r in rows:
        if r["case"] == "long/rr-10k":
            lines.append(
                f"{r['case']}: {r['steps']:,} steps in {r['total_s']:.2f} s ({r['cpu_s']:.2f} s of "
                f"CPU: the target's measure, as other processes share the machine), "
                f"{r['us_start']:,.0f}"
                f" µs/step at steps 51-150, {r['us_end']:,.0f} at the last 100 (ratio "
                f"{r['ratio']:.2f}), max relative error {r['max_rel_err']:.1e} against the "
                f"closed form, {r['live_origins']} live columns; targets <= {TARGET_S:g} s, "
                f"<= {TARGET_RATIO:g}, <= {TARGET_ERR:g}: {'ok' if r['ok'] else 'OVER'}")
        elif r["case"] == "long/rr-viterbi":
            parts = [f"{v['steps']:,} steps {v['seconds']:.2f} s ({v['cpu_s']:.2f} s CPU, peak RSS "
                     f"+{v['peak_growth_mb']:.0f} MB)" for v in r["viterbi"]]
            lines.append(f"{r['case']}: " + ", ".join(parts))
        else:
            lines.append(
                f"{r['case']}: {r['steps']:,} steps in {r['seconds']:.0f} s; RSS MB per tenth "
                + " ".join(f"{x:.1f}" for x in r["rss_mb"])
                + f"; growth {r['growth_mb']:+.1f} MB, peak {r['peak_rss_mb']:.0f} MB, "
                f"{r['live_origins']} live columns, {r['store']:,} stored states "
                f"(+{r['history_mb']:.1f} MB of observations with keep_history)")
    return lines
