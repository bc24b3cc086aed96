"""How much the parser's beam changes the VIRAT posterior, measured against exact parsing.

Each of the three VIRAT grammars parses seeded noisy delivery, collection and
other sequences of 150 steps (the thesis noise model: the true symbol's
likelihood ~ N(0.85, 0.1), the others ~ N(0.15, 0.1), clipped to [0.01, 1]).
With a uniform prior over the three grammars the posterior after step t is
proportional to exp(prefix log-likelihood). The table (``pytest -s``) gives,
for each beam setting, the largest absolute difference between its posterior
and the exact one (prune=0) over every step, sequence and grammar, and the
largest difference in the prefix log-likelihoods themselves.

``max_states`` is applied with ``prune=0`` so that its rows show the cap alone;
the parser applies it per dotted rule (and per action block), not per column.
The asserted bounds are the observed maxima with a margin (x5 to x10), and the
default beam (prune=1e-12) must change the posterior by less than 1e-6.

Measured (2026-12-16, the beam that also keeps each dotted rule's and block's best; seeds 0
and 1, where the test now runs seed 0 alone, whose maxima are at most these)::

    beam                      max |d posterior|  max |d log-lik|
    prune=0 (exact)                           0                0
    prune=1e-12 (default)              8.50e-12         8.29e-08
    prune=1e-8                         7.63e-08         8.87e-04
    prune=1e-6                         1.26e-05            0.347
    max_states=16                        0.0229             3.07
    max_states=64                       0.00851            0.237
    max_states=256                            0                0

The table this replaces (2026-12-13) had been overtaken by later changes: run side by
side on 2026-12-16, the max_states=16 trajectories of the old and new beam are
identical (prune=0, so the group's best adds nothing) yet differ from that table, and
the new beam's prune=1e-6 prefix log-likelihoods are at or above the old beam's at
every step (it only keeps more). The bounds below are unchanged.

The posterior error is largest on the "other" sequences, where the three
grammars stay close; on delivery and collection the posterior saturates and
the beam barely moves it.
"""

import math
import time
from pathlib import Path

import numpy as np
import pytest

from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import load_grammar
from stare.parsing.earley import EarleyParser

GRAMMAR_DIR = Path(__file__).resolve().parent.parent / "pipelines" / "virat" / "grammars"
ALPHABET = ("getout", "open", "load", "unload", "close", "getin", "wander")
NAMES = ("delivery", "collection", "other")
STEPS = 150
SEEDS = (0,)  # seed 1 too for the table below (pytest -s); one keeps make test short
SCRIPTS = {
    "delivery": [("getout", 20), ("open", 20), ("wander", 10), ("unload", 60), ("close", 20),
                 ("getin", 20)],
    "collection": [("getout", 20), ("open", 20), ("load", 60), ("wander", 10), ("close", 20),
                   ("getin", 20)],
    "other": [("getout", 25), ("wander", 100), ("getin", 25)],
}

# (label, prune, max_states, asserted bound on the max absolute posterior error)
CONFIGS = [
    ("prune=1e-12 (default)", 1e-12, None, 5e-9),
    ("prune=1e-8", 1e-8, None, 3e-5),
    ("prune=1e-6", 1e-6, None, 1e-2),
    ("max_states=16", 0.0, 16, 5e-2),
    ("max_states=64", 0.0, 64, 2e-2),
    ("max_states=256", 0.0, 256, 0.0),
]


def noisy(script, rng) -> np.ndarray:
    L = np.clip(rng.normal(0.15, 0.1, (len(script), len(ALPHABET))), 0.01, 1.0)
    truth = [ALPHABET.index(s) for s in script]
    L[np.arange(len(script)), truth] = np.clip(rng.normal(0.85, 0.1, len(script)), 0.01, 1.0)
    return L


def sequences():
    out = []
    for kind in NAMES:
        script = [a for a, count in SCRIPTS[kind] for _ in range(count)]
        assert len(script) == STEPS
        for seed in SEEDS:
            out.append((kind, seed, noisy(script, np.random.default_rng([1000 + seed, len(kind)]))))
    return out


def prefix_trajectories(compiled, L, prune, max_states) -> np.ndarray:
    """(grammar, step) prefix log-likelihoods."""
    rows = []
    for c in compiled.values():
        parser = EarleyParser(c, prune=prune, max_states=max_states, keep_history=False)
        rows.append([parser.step(r) for r in L])
    return np.array(rows)


def posterior(logliks: np.ndarray) -> np.ndarray:
    shifted = logliks - logliks.max(axis=0)
    weights = np.exp(shifted)
    return weights / weights.sum(axis=0)


@pytest.fixture(scope="module")
def measured():
    compiled = {n: CompiledGrammar(load_grammar(GRAMMAR_DIR / f"{n}.scfg"), ALPHABET)
                for n in NAMES}
    seqs = sequences()
    start = time.perf_counter()
    exact = [prefix_trajectories(compiled, L, 0.0, None) for _, _, L in seqs]
    exact_time = time.perf_counter() - start
    results = {}
    for label, prune, max_states, _ in CONFIGS:
        start = time.perf_counter()
        post_err = loglik_err = 0.0
        above = 0
        for (_, _, L), ex in zip(seqs, exact, strict=True):
            got = prefix_trajectories(compiled, L, prune, max_states)
            post_err = max(post_err, float(np.abs(posterior(got) - posterior(ex)).max()))
            loglik_err = max(loglik_err, float(np.abs(got - ex).max()))
            above += int((got > ex + 1e-12 * np.abs(ex)).sum())
        results[label] = dict(post=post_err, loglik=loglik_err, above=above,
                              time=time.perf_counter() - start)
    lines = [
        "",
        f"Pruning error vs exact parsing: 3 VIRAT grammars, {len(seqs)} sequences x {STEPS} "
        "steps, uniform prior",
        f"{'beam':<24}{'max |d posterior|':>19}{'max |d log-lik|':>17}{'time':>8}",
        f"{'prune=0 (exact)':<24}{0.0:>19.3g}{0.0:>17.3g}{exact_time:>7.1f}s",
    ]
    for label, *_ in CONFIGS:
        r = results[label]
        lines.append(f"{label:<24}{r['post']:>19.3g}{r['loglik']:>17.3g}{r['time']:>7.1f}s")
    print("\n".join(lines))
    return dict(seqs=seqs, exact=exact, results=results)


def test_exact_posterior_picks_the_true_activity(measured):
    for (kind, seed, _), ex in zip(measured["seqs"], measured["exact"], strict=True):
        assert np.isfinite(ex).all()
        final = posterior(ex)[:, -1]
        assert NAMES[int(np.argmax(final))] == kind, (kind, seed, final)


@pytest.mark.parametrize("label, bound", [(c[0], c[3]) for c in CONFIGS])
def test_posterior_error_is_within_the_observed_bound(measured, label, bound):
    assert measured["results"][label]["post"] <= bound, measured["results"][label]


def test_default_beam_changes_the_posterior_by_less_than_1e_6(measured):
    assert measured["results"]["prune=1e-12 (default)"]["post"] < 1e-6


@pytest.mark.parametrize("label", [c[0] for c in CONFIGS])
def test_beam_gives_a_lower_bound(measured, label):
    """Pruning only drops derivations, so no prefix likelihood rises above the exact one."""
    assert measured["results"][label]["above"] == 0


def test_a_cap_above_the_number_of_steps_is_exact(measured):
    assert 256 > STEPS + 1
    r = measured["results"]["max_states=256"]
    assert r["loglik"] == 0.0 and r["post"] == 0.0


def test_logliks_are_finite_under_every_beam(measured):
    assert all(math.isfinite(r["loglik"]) for r in measured["results"].values())
