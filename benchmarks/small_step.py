"""The small-chart step against the array step, interleaved in one process.

    python -m benchmarks.small_step [--repeat 15]

Parses ROOM's 201-step noisy soft input (the case of `benchmarks.cpp_reference`)
``--repeat`` times each way, alternately: with `stare.parsing.small` taking the
steps it applies to, and with every step through the array step. Prints CPU
µs per step (process time, so the figures hold up better than wall clock on a
loaded machine; median and best of the runs), their ratio, and the largest
relative difference between the two runs' prefix log-likelihoods; then the
same for the collection pass's two ways of marking live states
(`stare.parsing.collect`: bit sets and arrays) on the chart after 150 steps.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

import stare.parsing.chart as chart
from benchmarks.parser_cases import ROOM_ALPHABET, ROOM_GRAMMAR, room_input
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import parse_grammar
from stare.parsing.collect import _marks_arrays, _marks_bits
from stare.parsing.earley import EarleyParser


def _run(g: CompiledGrammar, obs: np.ndarray, small: bool) -> tuple[float, np.ndarray]:
    real = chart.applies
    if not small:
        chart.applies = lambda *args: False
    try:
        parser = EarleyParser(g)
        t0 = time.process_time()
        out = [parser.step(row) for row in obs]
        return time.process_time() - t0, np.array(out)
    finally:
        chart.applies = real


def _timed(f, n: int) -> float:
    t0 = time.process_time()
    for _ in range(n):
        f()
    return 1e6 * (time.process_time() - t0) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=15)
    args = ap.parse_args(argv)
    g = CompiledGrammar(parse_grammar(ROOM_GRAMMAR, "room"), ROOM_ALPHABET)
    obs = room_input()
    times: dict[bool, list[float]] = {True: [], False: []}
    outs = {}
    for _ in range(args.repeat):
        for small in (True, False):
            seconds, outs[small] = _run(g, obs, small)
            times[small].append(1e6 * seconds / len(obs))
    diff = float(np.max(np.abs(outs[True] - outs[False]) / np.abs(outs[False])))
    med = {k: statistics.median(v) for k, v in times.items()}
    best = {k: min(v) for k, v in times.items()}
    print(f"ROOM, {len(obs)} steps, {args.repeat} alternating runs, CPU µs/step")
    print(f"  small-chart step: median {med[True]:,.0f}, best {best[True]:,.0f}")
    print(f"  array step:       median {med[False]:,.0f}, best {best[False]:,.0f}")
    print(f"  ratio small / array: median {med[True] / med[False]:.2f}, "
          f"best {best[True] / best[False]:.2f}; largest relative difference {diff:.1e}")
    parser = EarleyParser(g)
    for row in obs[:150]:
        parser.step(row)
    c = parser._chart
    jumped = np.zeros((c.n_live, g.n_nonterminals), dtype=bool)
    bits = _timed(lambda: _marks_bits(g, c), 200)
    arrays = _timed(lambda: _marks_arrays(g, c, jumped), 200)
    print(f"collection marks at {c.n_live} live columns: bit sets {bits:,.0f} µs, "
          f"arrays {arrays:,.0f} µs ({arrays / bits:.1f}x)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
