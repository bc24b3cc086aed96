"""The parser benchmark's inputs and cases (`benchmarks.bench_parser`): the grammars, the
thesis's noise model over scripted activities, and the named cases ``--case`` selects.

Also read by the benchmarks beside it (`cpp_reference`, `small_step`, `parser_long`) and by
tests/test_bench.py, so that every figure is taken on the same inputs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from stare.grammar.model import Grammar
from stare.grammar.reader import load_grammar, parse_grammar

ROOT = Path(__file__).resolve().parents[1]
# The thesis grammars: their X -> X X blocks are the parser's hardest case (and the
# figures in docs/parser.md are for them; it also gives the shipped grammars' figure).
VIRAT_GRAMMARS = ROOT / "pipelines" / "virat" / "grammars-thesis"
SHIPPED_GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"  # geometric blocks
DURATION_GRAMMARS = ROOT / "pipelines" / "virat" / "grammars-durations"
VIRAT_NAMES = ("delivery", "collection", "other")
VIRAT_ALPHABET = ("getout", "open", "unload", "load", "close", "getin", "wander")
DELIVERY_SCRIPT = (("wander", 1), ("getout", 2), ("wander", 1), ("open", 1),
                   ("unload", 3), ("wander", 1), ("close", 1), ("getin", 2))

SS_GRAMMAR = "S -> S S [0.3] | a [0.7]\n"
ROOM_GRAMMAR = """S -> ROOM [1.0]
ROOM -> enter ROOM exit [0.7] | enter meet exit [0.3]
"""
ROOM_ALPHABET = ("enter", "meet", "exit")

DEFAULT_PRUNE = 1e-12
SEED = 20261213
NOISE_TRUE = (0.85, 0.1)  # mean, standard deviation
NOISE_OTHER = (0.15, 0.1)
NOISE_CLIP = (0.01, 1.0)

GROWTH_TARGET = 2.0  # us_end / us_start on the 10,000-step inputs
WARMUP_STEPS = 20


def script_symbols(script: Sequence[tuple[str, float]], n: int) -> list[str]:
    """``n`` symbols following ``script`` (symbol, relative duration); largest remainders."""
    weights = np.array([w for _, w in script], dtype=float)
    exact = weights / weights.sum() * n
    counts = np.floor(exact).astype(int)
    order = np.argsort(-(exact - counts), kind="stable")
    counts[order[:n - int(counts.sum())]] += 1
    if (counts < 1).any():
        raise ValueError(f"{n} steps are too few for a script of {len(script)} parts")
    return [sym for (sym, _), c in zip(script, counts, strict=True) for _ in range(c)]


def noisy_likelihoods(symbols: Sequence[str], alphabet: Sequence[str], seed: int = SEED
                      ) -> np.ndarray:
    """The thesis noise model: (len(symbols), len(alphabet)) likelihoods, one row per step."""
    rng = np.random.default_rng(seed)
    index = np.array([alphabet.index(s) for s in symbols], dtype=np.int64)
    n = len(symbols)
    lik = rng.normal(*NOISE_OTHER, size=(n, len(alphabet)))
    lik[np.arange(n), index] = rng.normal(*NOISE_TRUE, size=n)
    return np.clip(lik, *NOISE_CLIP)


@cache
def delivery_input(n: int) -> np.ndarray:
    """The noisy Delivery input of ``n`` steps (cached, so read-only)."""
    lik = noisy_likelihoods(script_symbols(DELIVERY_SCRIPT, n), VIRAT_ALPHABET)
    lik.setflags(write=False)
    return lik


def room_input(depth: int = 100) -> np.ndarray:
    return noisy_likelihoods(["enter"] * depth + ["meet"] + ["exit"] * depth, ROOM_ALPHABET)


def ones_input(n: int) -> np.ndarray:
    return np.ones((n, 1))


# ------------------------------------------------------------------- cases

@dataclass(frozen=True)
class Case:
    name: str
    grammar: Callable[[], Grammar]
    alphabet: tuple[str, ...]
    make_input: Callable[[], np.ndarray]
    prune: float = DEFAULT_PRUNE
    max_states: int | None = None
    growth_target: float | None = None  # us_end / us_start to aim for


def virat_grammar(name: str, directory: Path = VIRAT_GRAMMARS) -> Callable[[], Grammar]:
    return lambda: load_grammar(directory / f"{name}.scfg")


def define_cases(quick: bool = False) -> list[Case]:
    """Every case, in the order they run (``quick``: the shorter inputs)."""
    short, long = (200, 1000) if quick else (1000, 10000)
    ss = lambda: parse_grammar(SS_GRAMMAR, "ss")  # noqa: E731
    room = lambda: parse_grammar(ROOM_GRAMMAR, "room")  # noqa: E731
    # The names keep the full lengths under --quick, so that --case filters work for both.
    cases = [Case(f"virat-1k/{g}", virat_grammar(g), VIRAT_ALPHABET, lambda: delivery_input(short))
             for g in VIRAT_NAMES]
    cases += [Case(f"shipped-1k/{g}", virat_grammar(g, SHIPPED_GRAMMARS), VIRAT_ALPHABET,
                   lambda: delivery_input(short)) for g in VIRAT_NAMES]
    cases += [Case(f"durations-1k/{g}", virat_grammar(g, DURATION_GRAMMARS), VIRAT_ALPHABET,
                   lambda: delivery_input(short)) for g in VIRAT_NAMES]
    for kind, directory in (("shipped", SHIPPED_GRAMMARS), ("durations", DURATION_GRAMMARS)):
        cases += [Case(f"{kind}-1k/{g}/max64", virat_grammar(g, directory), VIRAT_ALPHABET,
                       lambda: delivery_input(short), max_states=64) for g in VIRAT_NAMES]
    for g in VIRAT_NAMES:
        for suffix, cap in (("prune", None), ("max64", 64)):
            cases.append(Case(f"virat-10k/{g}/{suffix}", virat_grammar(g), VIRAT_ALPHABET,
                              lambda: delivery_input(long), max_states=cap,
                              growth_target=GROWTH_TARGET))
    for n in (50, 100, 200):
        for suffix, prune in (("exact", 0.0), ("prune", DEFAULT_PRUNE)):
            cases.append(Case(f"ss/a{n}/{suffix}", ss, ("a",), lambda n=n: ones_input(n),
                              prune=prune))
    for suffix, prune in (("prune", DEFAULT_PRUNE), ("exact", 0.0)):
        cases.append(Case(f"room/{suffix}", room, ROOM_ALPHABET, room_input, prune=prune))
    return cases


def select_cases(cases: list[Case], filters: Sequence[str] | None) -> list[Case]:
    """The cases named by ``filters`` (a name, or a prefix of one ending at a '/')."""
    if not filters:
        return cases
    chosen = [c for c in cases
              if any(c.name == f.rstrip("/") or c.name.startswith(f.rstrip("/") + "/")
                     for f in filters)]
    unknown = [f for f in filters
               if not any(c.name == f.rstrip("/") or c.name.startswith(f.rstrip("/") + "/")
                          for c in cases)]
    if unknown:
        raise ValueError(f"no benchmark case matches {', '.join(map(repr, unknown))}; the cases "
                         f"are {', '.join(c.name for c in cases)}")
    return chosen
