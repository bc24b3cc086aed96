"""Beam cases of ``stare bench parser``: what each beam setting costs in accuracy and time.

``beam-1k`` and ``beam-10k`` parse the noisy Delivery input of
`benchmarks.bench_parser` (1,000 and 10,000 steps; 200 and 1,000 under
``--quick``) with the three thesis grammars, once per beam setting, and
compare every step with a reference parse of the same input:

* ``max |d posterior|``: the largest absolute difference of the posterior
  over the three grammars (uniform prior) from the reference's, any step;
* ``max |d log-lik|``: the largest difference of a grammar's prefix
  log-likelihood from the reference's, any step and grammar;
* ``same best``: whether the most probable grammar is the reference's at
  every step;
* time per step (µs): the whole run, and the median step over steps
  51-150 ("start") and the last 100 steps ("end"), summed over the grammars.

The reference is the parse with the widest beam that fits in time: exact
parsing (prune = 0) takes over ten minutes on the 1,000-step Delivery
input with the thesis Delivery grammar (its open boundaries grow with the
input), so the reference is ``prune = 1e-30`` (docs/parser.md quotes its own
distance from the exact parse where that was measured). On 10,000 steps the
reference is the default beam (within 5e-9 nats of exact on the 1,000 steps).
Peak states: the largest number of states in a column, summed over the
grammars, over the whole run and over its last tenth (a beam that bounds the
chart keeps the second flat). A setting still running after ``budget`` seconds (per grammar)
stops, and is compared on the steps it reached (marked ``*``). The ``merge_origins``
rows turn on merged origins (`stare.parsing.classes`, off by default): exact, so their
error is the beam's, and much faster on the long input.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from stare.grammar.compiled import CompiledGrammar
from stare.parsing.earley import EarleyParser

CASES = ("beam-1k", "beam-10k")
#: (label, prune, max_states[, group_prune[, merge_origins]]) per case; the first is the
#: reference.
SETTINGS = {
    "beam-1k": [("prune=1e-30 (reference)", 1e-30, None),
                ("prune=1e-12 (default)", 1e-12, None),
                ("prune=1e-8", 1e-8, None),
                ("prune=1e-6", 1e-6, None),
                ("max_states=16", 1e-12, 16),
                ("max_states=64", 1e-12, 64),
                ("max_states=256", 1e-12, 256),
                ("group_prune=1e-6", 1e-12, None, 1e-6),
                ("group_prune=1e-5", 1e-12, None, 1e-5),
                ("group_prune=1e-5, max_states=128", 1e-12, 128, 1e-5),
                ("group_prune=1e-5, max_states=256", 1e-12, 256, 1e-5),
                ("group_prune=1e-6, max_states=512", 1e-12, 512, 1e-6),
                ("merge_origins", 1e-12, None, 0.0, True)],
    "beam-10k": [("prune=1e-12 (default, reference)", 1e-12, None),
                 ("merge_origins", 1e-12, None, 0.0, True),
                 ("group_prune=1e-6", 1e-12, None, 1e-6),
                 ("group_prune=1e-5", 1e-12, None, 1e-5),
                 ("max_states=16", 1e-12, 16),
                 ("max_states=64", 1e-12, 64),
                 ("group_prune=1e-5, max_states=128", 1e-12, 128, 1e-5),
                 ("group_prune=1e-5, max_states=256", 1e-12, 256, 1e-5)],
}


def select(filters) -> list[str]:
    """The beam cases named by ``filters`` (all of them for ``beam``)."""
    if not filters:
        return []
    return [c for c in CASES if any(f.rstrip("/") in (c, "beam") for f in filters)]


def _parse(compiled: CompiledGrammar, obs: np.ndarray, prune: float, max_states,
           deadline: float, group_prune: float = 0.0, merge_origins: bool = False
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Prefix log-likelihoods, step times and states per step, stopping after ``deadline``."""
    parser = EarleyParser(compiled, prune=prune, max_states=max_states, keep_history=False,
                          group_prune=group_prune, merge_origins=merge_origins)
    logl, times, states = [], [], []
    clock = time.perf_counter
    for row in obs:
        t0 = clock()
        logl.append(parser.step(row))
        t1 = clock()
        times.append(t1 - t0)
        states.append(parser.n_states)
        if t1 > deadline:
            break
    return np.array(logl), np.array(times), np.array(states)


def _posterior(logl: np.ndarray) -> np.ndarray:
    shifted = logl - logl.max(axis=0)
    w = np.exp(shifted)
    return w / w.sum(axis=0)


def measure(case: str, grammars: dict[str, Callable], alphabet, obs: np.ndarray,
            budget: float, note: Callable[[str], None], settings=None) -> list[dict]:
    """One row per setting of ``case`` (see the module docstring; ``settings``
    replaces the case's list of (label, prune, max_states), reference first)."""
    compiled = {name: CompiledGrammar(make(), alphabet) for name, make in grammars.items()}
    runs = []
    for label, prune, cap, *options in settings or SETTINGS[case]:
        started = time.perf_counter()
        per = [_parse(c, obs, prune, cap, time.perf_counter() + budget, *options)
               for c in compiled.values()]
        steps = min(len(logl) for logl, _, _ in per)
        logl = np.array([lg[:steps] for lg, _, _ in per])
        times = np.sum([t[:steps] for _, t, _ in per], axis=0)
        states = np.sum([s[:steps] for _, _, s in per], axis=0)
        runs.append((label, prune, cap, logl, times, states))
        note(f"{label}: {steps:,} steps, {time.perf_counter() - started:.1f} s")
    ref = runs[0][3]
    rows = []
    for label, prune, cap, logl, times, states in runs:
        n = min(ref.shape[1], logl.shape[1])
        r, g = ref[:, :n], logl[:, :n]
        post_r, post_g = _posterior(r), _posterior(g)
        w = max(1, min(100, len(times) // 5))
        lo = min(w // 2, max(0, len(times) - w))
        rows.append({
            "case": case, "setting": label, "prune": prune, "max_states": cap,
            "steps": int(logl.shape[1]), "planned_steps": len(obs),
            "compared_steps": n,
            "max_posterior_error": float(np.abs(post_g - post_r).max()),
            "max_loglik_error": float(np.abs(g - r).max()),
            "same_best": bool((post_g.argmax(axis=0) == post_r.argmax(axis=0)).all()),
            "us_per_step": 1e6 * float(times.mean()),
            "us_start": 1e6 * float(np.median(times[lo:lo + w])),
            "us_end": 1e6 * float(np.median(times[-w:])),
            "peak_states": int(states.max()),
            "peak_states_last_tenth": int(states[-max(1, len(states) // 10):].max()),
        })
    return rows


def format_rows(rows: list[dict]) -> list[str]:
    """The table lines for the beam cases."""
    head = ["case", "beam", "steps", "max |d posterior|", "max |d log-lik|", "same best",
            "µs/step", "µs@start", "µs@end", "peak states", "last tenth"]
    table = [head]
    for r in rows:
        table.append([r["case"], r["setting"],
                      f"{r['steps']:,}" + ("*" if r["steps"] < r["planned_steps"] else ""),
                      f"{r['max_posterior_error']:.2g}", f"{r['max_loglik_error']:.2g}",
                      "yes" if r["same_best"] else "NO", f"{r['us_per_step']:,.0f}",
                      f"{r['us_start']:,.0f}", f"{r['us_end']:,.0f}",
                      f"{r['peak_states']:,}", f"{r['peak_states_last_tenth']:,}"])
    widths = [max(len(row[i]) for row in table) for i in range(len(head))]
    lines = ["Beam error against the case's reference (first row), three thesis grammars on "
             "the noisy Delivery input;", "times summed over the grammars (µs@start: steps "
             "51-150, µs@end: the last 100):"]
    for k, row in enumerate(table):
        lines.append("  ".join(c.ljust(w) if i < 2 else c.rjust(w)
                               for i, (c, w) in enumerate(zip(row, widths, strict=True))))
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    if any(r["steps"] < r["planned_steps"] for r in rows):
        lines.append("* stopped at the time budget; compared on the steps reached")
    return lines
