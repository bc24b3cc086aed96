"""Side by side with the C++ reference parser, in one run (docs/parser.md quotes it).

    python -m benchmarks.cpp_reference --binary PATH/sartparser [--repeat 5]

The reference is the SARTParser command-line parser (Ivanov's stochastic
Earley parser as cleaned up by Sarabia and Lee, the thesis's), built by the
user from its public source outside this repository; nothing of it is kept
here. This module writes each case's grammar in its ``.grm`` format and the
soft input as its ``.seq`` rows (one likelihood per terminal, in the grammar's
terminal order) into a temporary folder, runs ``sartparser GRAMMAR SEQ OUT
--benchmark`` (its own wall-clock total over the per-step ``parse`` calls,
grammar loading and the final Viterbi parse excluded; a build whose Viterbi
backtrack fails after the timing line still gives the time, and no probability),
and times our
`EarleyParser.step` the same way (wall clock summed over the steps, default
beam), the two alternating ``--repeat`` times. It prints the medians per step,
their ratio (ours / C++) and what each parser reports: the C++ parser's final
"Probability" line (its Viterbi parse) and our prefix and Viterbi
log-likelihoods.

Cases: ROOM on the 201-step noisy input of `stare bench parser` (nested
``enter ROOM exit``), and ``S -> A S [0.9] | A [0.1]`` on 500 and 1,000 soft
steps (the right-recursive chain of `benchmarks.parser_long`).
"""

from __future__ import annotations

import argparse
import math
import re
import statistics
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.parser_cases import ROOM_ALPHABET, ROOM_GRAMMAR, room_input
from benchmarks.parser_long import RR_ALPHABET, RR_GRAMMAR, rr_input
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import parse_grammar
from stare.parsing.earley import EarleyParser

ROOM_GRM = """Section Terminals
enter meet exit

Section NonTerminals
S ROOM

Section Axiom
S

Section Productions
S:\tROOM\t[1.0]
ROOM:\tenter ROOM exit\t[0.7]
\t| enter meet exit\t[0.3]
"""
RR_GRM = """Section Terminals
a b

Section NonTerminals
S A

Section Axiom
S

Section Productions
A:\ta\t[0.5]
\t| b\t[0.5]
S:\tA S\t[0.9]
\t| A\t[0.1]
"""
_TIME = re.compile(r"Total parsing time:\s*([0-9.eE+-]+)s")
_PROB = re.compile(r"Probability\s*=\s*([0-9.eE+-]+)")


def cases() -> list[tuple[str, str, str, tuple[str, ...], np.ndarray]]:
    """(label, our grammar text, its .grm text, alphabet, input) per case."""
    return [("ROOM, noisy soft input", ROOM_GRAMMAR, ROOM_GRM, ROOM_ALPHABET, room_input()),
            ("S -> A S, 500 soft steps", RR_GRAMMAR, RR_GRM, RR_ALPHABET, rr_input(500)),
            ("S -> A S, 1,000 soft steps", RR_GRAMMAR, RR_GRM, RR_ALPHABET, rr_input(1000))]


def run_cpp(binary: Path, grm: Path, seq: Path, out: Path) -> tuple[float, float]:
    """(seconds the reference reports for its parse calls, its final probability)."""
    done = subprocess.run([str(binary), str(grm), str(seq), str(out), "--benchmark"],
                          capture_output=True, text=True, timeout=3600)
    text = out.read_text() if out.exists() else ""
    found = _TIME.search(text)
    if found is None:
        raise RuntimeError(f"{binary} failed on {grm.name} (exit {done.returncode}): "
                           f"{(done.stderr or text)[-300:]}")
    prob = _PROB.search(text)  # absent when its Viterbi backtrack fails after the timing
    return float(found.group(1)), float(prob.group(1)) if prob else math.nan


def run_ours(compiled: CompiledGrammar, obs: np.ndarray) -> tuple[float, EarleyParser]:
    """(wall seconds summed over the steps, the parser after the last)."""
    parser = EarleyParser(compiled)
    clock = time.perf_counter
    total = 0.0
    for row in obs:
        t0 = clock()
        parser.step(row)
        total += clock() - t0
    return total, parser


def measure(binary: Path, repeat: int) -> list[dict]:
    rows = []
    with tempfile.TemporaryDirectory(prefix="stare-cpp-") as tmp:
        folder = Path(tmp)
        for i, (label, text, grm_text, alphabet, obs) in enumerate(cases()):
            grm, seq, out = folder / f"{i}.grm", folder / f"{i}.seq", folder / f"{i}.out"
            grm.write_text(grm_text)
            np.savetxt(seq, obs, fmt="%.17g")
            compiled = CompiledGrammar(parse_grammar(text, "case"), alphabet)
            cpp, ours = [], []
            for _ in range(repeat):
                seconds, prob = run_cpp(binary, grm, seq, out)
                cpp.append(seconds)
                seconds, parser = run_ours(compiled, obs)
                ours.append(seconds)
                print(f"  {label}: C++ {cpp[-1]:.3f} s, ours {seconds:.3f} s", flush=True)
            n = len(obs)
            rows.append({
                "case": label, "steps": n,
                "cpp_us": 1e6 * statistics.median(cpp) / n,
                "ours_us": 1e6 * statistics.median(ours) / n,
                "cpp_log_probability": (math.log(prob) if prob > 0 else
                                        -math.inf if prob == 0 else math.nan),
                "ours_prefix": parser.prefix_log_likelihood,
                "ours_viterbi": parser.viterbi().log_probability,
            })
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--binary", type=Path, required=True, help="the built sartparser")
    ap.add_argument("--repeat", type=int, default=5, help="alternating runs of each")
    args = ap.parse_args(argv)
    if not args.binary.is_file():
        ap.error(f"{args.binary}: no such file (build the reference first)")
    rows = measure(args.binary, args.repeat)
    print(f"Medians of {args.repeat} alternating runs, wall clock summed over the steps:")
    print(f"{'case':<28} {'steps':>6} {'C++ µs/step':>12} {'ours µs/step':>13} {'ratio':>6} "
          f"{'C++ log P (Viterbi)':>20} {'ours Viterbi':>13} {'ours prefix':>12}")
    for r in rows:
        print(f"{r['case']:<28} {r['steps']:>6,} {r['cpp_us']:>12,.1f} {r['ours_us']:>13,.1f} "
              f"{r['ours_us'] / r['cpp_us']:>6.2f} {r['cpp_log_probability']:>20.6f} "
              f"{r['ours_viterbi']:>13.6f} {r['ours_prefix']:>12.6f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
