"""``stare bench parser``: time per step and peak memory of `stare.parsing.earley.EarleyParser`.

This prints figures; it is not a test and asserts nothing about speed.

Cases (``--quick`` lengths in brackets):

``virat-1k/G``
    Each VIRAT grammar G (delivery, collection, other) on a 1,000-step [200]
    noisy Delivery input, default pruning. ``virat-*`` use the thesis grammars
    (pipelines/virat/grammars-thesis).
``shipped-1k/G``
    The same with the shipped grammars (pipelines/virat/grammars: geometric blocks).
``durations-1k/G``
    The same with the learnt-duration grammars (pipelines/virat/grammars-durations,
    `stare fit-durations`: chains of 6 positions, then a geometric tail).
``shipped-1k/G/max64``, ``durations-1k/G/max64``
    Both with ``max_states=64``, the pipelines' setting.
``virat-10k/G/prune``, ``virat-10k/G/max64``
    The same on 10,000 [1,000] steps, default pruning, and default pruning
    with ``max_states=64``. Per-step time must not grow with the input: the
    target is (time per step at the end) / (time per step at step 100) <= 2.
``ss/aN/exact``, ``ss/aN/prune``
    ``S -> S S [0.3] | a [0.7]`` on a^N for N = 50, 100, 200 (one-hot 'a'),
    exact (``prune=0``) and default pruning.
``room/prune``, ``room/exact``
    The thesis ROOM grammar on the 201-step noisy input enter^100 meet
    exit^100. The C++ reference parser is timed beside ours on these inputs, in
    one run, by `benchmarks.cpp_reference` (it needs the reference's binary,
    built from its public source; docs/parser.md): figures taken on other
    days are not compared here.
``beam-1k``, ``beam-10k``
    Posterior and log-likelihood error and time per step of each beam setting
    on the 1,000- and 10,000-step inputs, three thesis grammars (only when named:
    `benchmarks.beam_error` says how).
``size/unit-chain-800``, ``size/unit-chain-2000``, ``size/alternatives-5000``
    Large generated grammars: load, compile, 20 parse steps, Viterbi, peak RSS,
    each repetition in a fresh process (`benchmarks.grammar_size` says how).
``long/rr-10k``, ``long/rr-viterbi``, ``memory/...``
    Right recursion on 10,000 steps and one track's memory over 100,000 steps, each
    in a fresh process and only when named (`benchmarks.parser_long` says how).

Noisy input (the thesis noise model): the true symbol's likelihood is drawn
from N(0.85, 0.1), every other symbol's from N(0.15, 0.1), all clipped to
[0.01, 1], from a fixed seed. The Delivery input is the script wander,
getout, wander, open, unload, wander, close, getin with durations
proportional to 1, 2, 1, 1, 3, 1, 1, 2, scaled to the input length.

Measurements, per case:

* ``us_per_step``: the median over R runs of (the run's time / steps).
* ``us_start`` / ``us_end``: the median time of one step over a window at
  the start and one at the end of the input, median over the R runs. With
  ``w = min(100, steps // 5)`` the windows are steps ``w/2 + 1 .. w/2 + w``
  (steps 51-150 for long inputs: "at step 100") and the last ``w`` steps.
* ``us_median_step``: the median time of one step over the whole input.
  Steps that another process preempts (a scheduler slice is a few ms) inflate
  ``us_per_step`` on a busy machine, much less this median.
* ``states``: states in the last column; ``live_origins``: columns that may
  still be completed.
* ``peak_mb``: the tracemalloc peak over a separate, untimed run (numpy
  reports its buffers to tracemalloc). It is separate because tracing every
  allocation slows the parser down unevenly, which would distort the times.

Each run builds a fresh parser from the grammar compiled once per case, so
the times are those of ``step`` alone; ``keep_history=False`` because
nothing here needs the Viterbi parse. The grammar compilation and the parser
construction are not timed, and an untimed warm-up run over the first 20
steps comes first.

Time budget: a case whose first run is still going after half the budget
(``budget`` seconds per case, default 300) stops there, and the case is
reported on the steps it reached (marked ``*`` in the table; ``truncated``
and ``planned_steps`` in the JSON). Further runs are only made while they fit
in that half, and the memory run gets the other half (if it stops early its
steps are ``memory_steps`` in the JSON, marked ``+`` in the table).
"""

from __future__ import annotations

import gc
import json
import os
import platform
import statistics
import sys
import time
import tracemalloc
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

import numpy as np

from benchmarks import beam_error, grammar_size, parser_long
from benchmarks.parser_cases import (
    VIRAT_ALPHABET,
    VIRAT_NAMES,
    WARMUP_STEPS,
    Case,
    define_cases,
    delivery_input,
    select_cases,
    virat_grammar,
)
from benchmarks.parser_report import format_report
from stare.grammar.compiled import CompiledGrammar
from stare.parsing.earley import EarleyParser

__all__ = ["Case", "define_cases", "run", "select_cases"]

# ----------------------------------------------------------------- running

@dataclass
class _Run:
    steps: int
    seconds: float
    step_seconds: np.ndarray
    states: int
    live_origins: int
    peak_bytes: int = 0


def _one_run(compiled: CompiledGrammar, obs: np.ndarray, case: Case, deadline: float | None,
             trace: bool = False) -> _Run:
    """Step a fresh parser through ``obs`` (stopping after ``deadline``, a perf_counter time)."""
    # The garbage of earlier runs is collected before, not during, this one.
    # The collector stays enabled while timing: the parser allocates many
    # objects per step, a deployed parser runs with gc on, and a collector
    # cost that grows with the chart is part of what the end-of-input window
    # is meant to show. The window figures are medians, so the rare long
    # collection does not dominate them; the whole-run time includes it.
    times = np.zeros(len(obs))
    gc.collect()
    clock = time.perf_counter
    started_tracing = False
    if trace:
        if not tracemalloc.is_tracing():
            tracemalloc.start()
            started_tracing = True
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
    try:
        parser = EarleyParser(compiled, prune=case.prune, max_states=case.max_states,
                              keep_history=False)
        step = parser.step
        done = 0
        start = clock()
        for row in obs:
            t0 = clock()
            step(row)
            t1 = clock()
            times[done] = t1 - t0
            done += 1
            if deadline is not None and t1 > deadline:
                break
        total = clock() - start
        peak = tracemalloc.get_traced_memory()[1] - base if trace else 0
    finally:
        if started_tracing:
            tracemalloc.stop()
    return _Run(done, total, times[:done], parser.n_states, parser.n_live_origins, peak)


def _windows(steps: int) -> tuple[tuple[int, int], tuple[int, int]]:
    """0-based half-open step ranges of the start and end windows."""
    w = max(1, min(100, steps // 5))
    lo = min(w // 2, max(0, steps - w))
    return (lo, min(steps, lo + w)), (max(0, steps - w), steps)


def _measure(case: Case, budget: float | None, repeat: int,
             note: Callable[[str], None]) -> dict:
    grammar = case.grammar()
    compiled = CompiledGrammar(grammar, case.alphabet)
    obs = case.make_input()
    planned = len(obs)
    half = None if budget is None else budget / 2

    # An untimed warm-up over a few steps first, so that one-off costs (first
    # calls into numpy and the parser's modules) are not charged to run 1.
    _one_run(compiled, obs[:WARMUP_STEPS], case, None)
    # Timed runs.
    phase = time.perf_counter()
    first = _one_run(compiled, obs, case, None if half is None else phase + half)
    runs = [first]
    obs = obs[:first.steps]
    while len(runs) < repeat and (half is None
                                  or time.perf_counter() - phase + first.seconds <= half):
        runs.append(_one_run(compiled, obs, case, None))
    # Memory run.
    mem = _one_run(compiled, obs, case,
                   None if half is None else time.perf_counter() + half, trace=True)

    steps = first.steps
    (s0, s1), (e0, e1) = _windows(steps)
    us = [1e6 * r.seconds / r.steps for r in runs]
    us_start = statistics.median(1e6 * float(np.median(r.step_seconds[s0:s1])) for r in runs)
    us_end = statistics.median(1e6 * float(np.median(r.step_seconds[e0:e1])) for r in runs)
    us_median = statistics.median(1e6 * float(np.median(r.step_seconds)) for r in runs)
    result = {
        "case": case.name,
        "grammar": grammar.name,
        "steps": steps,
        "planned_steps": planned,
        "truncated": steps < planned,
        "prune": case.prune,
        "max_states": case.max_states,
        "repeats": len(runs),
        "us_per_step": statistics.median(us),
        "us_per_step_runs": us,
        "us_median_step": us_median,
        "start_window": [s0 + 1, s1],  # 1-based, inclusive
        "us_start": us_start,
        "end_window": [e0 + 1, e1],
        "us_end": us_end,
        "end_over_start": us_end / us_start if us_start > 0 else None,
        "states": first.states,
        "live_origins": first.live_origins,
        "peak_mb": mem.peak_bytes / 2**20,
        "memory_steps": mem.steps,
        "seconds": sum(r.seconds for r in runs) + mem.seconds,
    }
    note(f"{result['us_per_step']:,.1f} us/step over {steps:,} steps"
         + (f" (stopped at the budget; {planned:,} planned)" if result["truncated"] else "")
         + f", {len(runs)} run(s), {result['seconds']:.1f} s")
    return result


def _growth(results: list[dict], cases: dict[str, Case]) -> list[dict]:
    out = []
    for r in results:
        case = cases[r["case"]]
        if case.growth_target is None:
            continue
        out.append({"case": r["case"], "start_window": r["start_window"], "us_start": r["us_start"],
                    "end_window": r["end_window"], "us_end": r["us_end"],
                    "ratio": r["end_over_start"], "target": case.growth_target,
                    "truncated": r["truncated"],
                    "ok": r["end_over_start"] is not None
                    and r["end_over_start"] <= case.growth_target})
    return out


# --------------------------------------------------------------------- run

def viterbi_timings(n: int, repeat: int) -> list[dict]:
    """Seconds for one Viterbi parse of a whole n-step noisy Delivery, per VIRAT grammar."""
    from stare.parsing.viterbi.search import viterbi_parse

    obs = delivery_input(n)
    rows = []
    for name in ("delivery", "collection", "other"):
        grammar = virat_grammar(name)()
        times = []
        for _ in range(repeat):
            t0 = time.perf_counter()
            viterbi_parse(grammar, VIRAT_ALPHABET, obs)
            times.append(time.perf_counter() - t0)
        rows.append({"grammar": name, "steps": n, "repeats": repeat,
                     "seconds": float(np.median(times))})
    return rows


def run(*, quick: bool = False, repeat: int | None = None, cases: Sequence[str] | None = None,
        json_path: str | os.PathLike | None = None, budget: float | None = 300.0,
        out: TextIO | None = None, progress: TextIO | None = None) -> dict:
    """Run the benchmark, print its table on ``out`` (default stdout) and return the figures.

    ``quick``: 1 run per case and shorter inputs. ``repeat``: runs per case
    (default 3, quick 1). ``cases``: only these (names, or prefixes ending at
    a '/': ``virat-10k``, ``ss/a200``, ``room``).
    ``json_path``: also write the figures there. ``budget``: seconds per
    case before it is cut short (None: no limit). ``progress``: where to
    report each case as it runs (default stderr).
    """
    if repeat is None:
        repeat = 1 if quick else 3
    if repeat < 1:
        raise ValueError(f"repeat must be at least 1, got {repeat}")
    if budget is not None and not budget > 0:
        raise ValueError(f"budget must be positive seconds, got {budget}")
    # The size cases (names starting with "size") run apart: see benchmarks.grammar_size;
    # so do the long and memory ones, only when named (benchmarks.parser_long), and the
    # beam ones, only when named (benchmarks.beam_error).
    apart = ("size", "long", "memory", "beam")
    size_filters = None if cases is None else [f for f in cases if f.startswith("size")]
    long_filters = None if cases is None else [f for f in cases
                                               if f.startswith(("long", "memory"))]
    beam_filters = [f for f in cases or () if f.startswith("beam")]
    step_filters = None if cases is None else [f for f in cases if not f.startswith(apart)]
    beams = beam_error.select(beam_filters)
    sizes = grammar_size.select(size_filters)
    if size_filters and not sizes:
        raise ValueError(f"no benchmark case matches {', '.join(map(repr, size_filters))}; "
                         f"the size cases are {', '.join(grammar_size.CASES)}")
    longs = parser_long.select(long_filters)
    if long_filters and not longs:
        raise ValueError(f"no benchmark case matches {', '.join(map(repr, long_filters))}; "
                         f"the long cases are {', '.join(parser_long.CASES)}")
    if beam_filters and len(beams) < len(beam_filters):
        raise ValueError(f"no benchmark case matches {', '.join(map(repr, beam_filters))}; "
                         f"the beam cases are {', '.join(beam_error.CASES)}")
    chosen = ([] if step_filters == [] else select_cases(define_cases(quick), step_filters))
    out = sys.stdout if out is None else out
    progress = sys.stderr if progress is None else progress

    results = []
    for k, case in enumerate(chosen, 1):
        prefix = f"[{k}/{len(chosen)}] {case.name}: "
        progress.write(prefix + "running\n")
        progress.flush()

        def note(text: str, prefix: str = prefix) -> None:
            progress.write(prefix + text + "\n")
            progress.flush()

        results.append(_measure(case, budget, repeat, note))
    size_rows = []
    for name in sizes:
        progress.write(f"{name}: running {repeat} fresh process(es)\n")
        progress.flush()
        size_rows.append(grammar_size.measure(name, repeat))
        progress.write(f"{name}: {size_rows[-1]['total_s']:.2f} s in all, "
                       f"{size_rows[-1]['peak_rss_mb']:.0f} MB peak RSS\n")
        progress.flush()

    long_rows = []
    for name in longs:
        progress.write(f"{name}: running in a fresh process\n")
        progress.flush()
        long_rows.append(parser_long.measure(name, quick))
        progress.write(parser_long.format_rows(long_rows[-1:])[0] + "\n")
        progress.flush()

    beam_rows = []
    for name in beams:
        n = (200 if quick else 1000) if name == "beam-1k" else (1000 if quick else 10000)

        def note(text: str, name: str = name) -> None:
            progress.write(f"{name}: {text}\n")
            progress.flush()

        beam_rows += beam_error.measure(name, {g: virat_grammar(g) for g in VIRAT_NAMES},
                                        VIRAT_ALPHABET, delivery_input(n),
                                        budget or 300.0, note)

    by_name = {c.name: c for c in chosen}
    report = {
        "suite": "parser",
        "quick": quick,
        "repeat": repeat,
        "budget_s": budget,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "machine": platform.machine(),
        "processor": platform.processor(),
        "cpus": os.cpu_count(),
        "cases": results,
        "growth": _growth(results, by_name),
        "sizes": size_rows,
        "long": long_rows,
        "beam": beam_rows,
    }
    if cases is None:
        report["viterbi"] = viterbi_timings(150 if quick else 450, repeat)
    out.write(format_report(report) + "\n")
    for row in report.get("viterbi", []):
        out.write(f"viterbi {row['grammar']:<11} {row['steps']:>5} steps  "
                  f"{row['seconds']:.3f} s per whole-track parse (median of {row['repeats']})\n")
    out.flush()
    if json_path is not None:
        Path(json_path).write_text(json.dumps(report, indent=2, allow_nan=False) + "\n",
                                   encoding="utf-8")
    return report
