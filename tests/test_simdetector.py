"""The simulated detector: noise statistics, substitutions, determinism, checks."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

from stare.loop.simdetector import SimulatedDetector

ROOT = Path(__file__).resolve().parents[1]
ALPHABET = ("load", "unload", "open", "close", "getin", "getout", "wander")


def clipped_normal_mean(mu: float, sigma: float, lo: float, hi: float) -> float:
    """E[clip(X, lo, hi)] for X ~ N(mu, sigma)."""
    a, b = (lo - mu) / sigma, (hi - mu) / sigma
    inside = mu * (norm.cdf(b) - norm.cdf(a)) + sigma * (norm.pdf(a) - norm.pdf(b))
    return float(lo * norm.cdf(a) + inside + hi * norm.sf(b))


def draws(detector, symbol, n, offset=0):
    return np.array([detector.observe_for(k + offset, 0, symbol) for k in range(n)])


def test_vector_shape_and_order():
    det = SimulatedDetector(ALPHABET, substitution_rate=0.0, sigma=0.0)
    v = det.observe("open", (1, 2))
    assert v.shape == (7,) and v.dtype == np.float64
    expected = np.full(7, 0.15)
    expected[ALPHABET.index("open")] = 0.85
    np.testing.assert_allclose(v, expected)


def test_mean_of_correct_and_others_without_substitution():
    det = SimulatedDetector(ALPHABET, substitution_rate=0.0, seed=3)
    v = draws(det, "getin", 6000)
    i = ALPHABET.index("getin")
    assert np.mean(v.argmax(axis=1) == i) > 0.99
    correct = v[:, i]
    others = np.delete(v, i, axis=1)
    assert correct.mean() == pytest.approx(clipped_normal_mean(0.85, 0.1, 0.01, 1.0), abs=0.006)
    assert correct.mean() == pytest.approx(0.85, abs=0.01)
    assert others.mean() == pytest.approx(clipped_normal_mean(0.15, 0.1, 0.01, 1.0), abs=0.004)
    assert correct.std() == pytest.approx(0.1, abs=0.01)


def test_substitution_frequency_and_uniform_wrong_symbol():
    rate = 0.3
    det = SimulatedDetector(ALPHABET, substitution_rate=rate, seed=11)
    n = 7000
    samples = [det.sample("unload", (k, 5)) for k in range(n)]
    substituted = [s for s in samples if s.substituted]
    assert len(substituted) / n == pytest.approx(rate, abs=0.02)
    peaks = [s.peak_symbol for s in substituted]
    assert "unload" not in peaks
    counts = np.array([peaks.count(s) for s in ALPHABET if s != "unload"])
    expected = len(substituted) / 6
    assert np.all(np.abs(counts - expected) < 5 * np.sqrt(expected))
    # roles swap: the wrong peak carries the correct-mean draw, the truth an other-mean one
    i = ALPHABET.index("unload")
    true_values = np.array([s.likelihoods[i] for s in substituted])
    peak_values = np.array([s.likelihoods[ALPHABET.index(s.peak_symbol)] for s in substituted])
    assert true_values.mean() == pytest.approx(0.15, abs=0.015)
    assert peak_values.mean() == pytest.approx(0.85, abs=0.015)


def test_rate_one_always_substitutes_and_zero_never():
    always = SimulatedDetector(ALPHABET, substitution_rate=1.0)
    never = SimulatedDetector(ALPHABET, substitution_rate=0.0)
    assert all(always.sample("close", (k, 0)).substituted for k in range(300))
    assert not any(never.sample("close", (k, 0)).substituted for k in range(300))


def test_single_symbol_alphabet_cannot_substitute():
    det = SimulatedDetector(["wander"], substitution_rate=1.0)
    obs = det.sample("wander", (0, 0))
    assert not obs.substituted and obs.likelihoods.shape == (1,)


def test_floor_respected_and_never_zero():
    det = SimulatedDetector(ALPHABET, other_mean=0.0, sigma=0.5, floor=0.01, seed=2)
    v = draws(det, "wander", 2000)
    assert v.min() == pytest.approx(0.01)
    assert np.all(v >= 0.01) and np.all(v <= 1.0) and np.all(v > 0)
    assert np.mean(v == 0.01) > 0.2  # many draws were clipped up to the floor
    tiny = SimulatedDetector(ALPHABET, other_mean=-5.0, floor=1e-300)
    assert np.all(tiny.observe("load", (0, 0)) > 0)


def test_deterministic_per_track_and_step():
    a = SimulatedDetector(ALPHABET, seed=7)
    b = SimulatedDetector(ALPHABET, seed=7)
    np.testing.assert_array_equal(a.observe_for(4, 9, "open"), b.observe_for(4, 9, "open"))
    np.testing.assert_array_equal(a.observe_for(4, 9, "open"), a.observe("open", (4, 9)))
    assert not np.array_equal(a.observe_for(4, 9, "open"), a.observe_for(4, 10, "open"))
    assert not np.array_equal(a.observe_for(4, 9, "open"), a.observe_for(5, 9, "open"))
    c = SimulatedDetector(ALPHABET, seed=8)
    assert not np.array_equal(a.observe_for(4, 9, "open"), c.observe_for(4, 9, "open"))


def test_order_and_other_tracks_do_not_matter():
    keys = [(t, s) for t in range(6) for s in range(20)]
    truth = {k: ALPHABET[(k[0] + k[1]) % 7] for k in keys}
    forward = SimulatedDetector(ALPHABET, seed=5)
    first = {k: forward.observe_for(*k, truth[k]) for k in keys}
    backward = SimulatedDetector(ALPHABET, seed=5)
    order = np.random.default_rng(0).permutation(len(keys))
    for j in order:
        k = keys[j]
        backward.observe("wander")  # keyless draws in between change nothing
        np.testing.assert_array_equal(backward.observe_for(*k, truth[k]), first[k])
    # only track 3 observed: identical numbers
    alone = SimulatedDetector(ALPHABET, seed=5)
    for s in range(20):
        np.testing.assert_array_equal(alone.observe_for(3, s, truth[(3, s)]), first[(3, s)])


def test_same_numbers_in_another_process():
    det = SimulatedDetector(ALPHABET, seed=42)
    here = det.observe_for(12, 345, "getout")
    code = (
        "import json;"
        "from stare.loop.simdetector import SimulatedDetector as D;"
        f"print(json.dumps(D({list(ALPHABET)!r}, seed=42).observe_for(12, 345, 'getout').tolist()))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, cwd=ROOT
    )
    assert json.loads(out.stdout) == here.tolist()


def test_keyless_stream_is_reproducible_from_seed():
    a = SimulatedDetector(ALPHABET, seed=1)
    b = SimulatedDetector(ALPHABET, seed=1)
    for _ in range(5):
        np.testing.assert_array_equal(a.observe("load"), b.observe("load"))


def test_returned_arrays_are_fresh():
    det = SimulatedDetector(ALPHABET)
    v = det.observe_for(0, 0, "load")
    keep = v.copy()
    v /= v.sum()  # callers may normalise in place
    np.testing.assert_array_equal(det.observe_for(0, 0, "load"), keep)


@pytest.mark.parametrize(
    ("kwargs", "error", "match"),
    [
        ({"substitution_rate": -0.1}, ValueError, "substitution_rate"),
        ({"substitution_rate": 1.5}, ValueError, "substitution_rate"),
        ({"floor": 0.0}, ValueError, "floor"),
        ({"floor": 1.01}, ValueError, "floor"),
        ({"floor": float("nan")}, ValueError, "floor"),
        ({"sigma": -1.0}, ValueError, "sigma"),
        ({"correct_mean": float("inf")}, ValueError, "correct_mean"),
        ({"other_mean": "0.1"}, TypeError, "other_mean"),
        ({"seed": -1}, ValueError, "seed"),
        ({"seed": 1.5}, TypeError, "seed"),
    ],
)
def test_argument_checks(kwargs, error, match):
    with pytest.raises(error, match=match):
        SimulatedDetector(ALPHABET, **kwargs)


def test_alphabet_checks():
    with pytest.raises(ValueError, match="empty"):
        SimulatedDetector([])
    with pytest.raises(ValueError, match="distinct"):
        SimulatedDetector(["load", "load"])
    with pytest.raises(TypeError, match="one string"):
        SimulatedDetector("load")
    with pytest.raises(ValueError, match="non-empty strings"):
        SimulatedDetector(["load", 3])


def test_unknown_symbol_and_bad_keys():
    det = SimulatedDetector(ALPHABET)
    with pytest.raises(ValueError, match="unknown symbol 'dance'"):
        det.observe("dance")
    with pytest.raises(ValueError, match="unknown symbol"):
        det.observe_for(0, 0, "dance")
    with pytest.raises(ValueError, match=r"rng_key\[1\]"):
        det.observe("load", (0, -1))
    with pytest.raises(TypeError, match="rng_key"):
        det.observe("load", (0, 1.5))
    with pytest.raises(ValueError, match=r"rng_key\[0\]"):
        det.observe_for(-3, 0, "load")
    assert det.alphabet == ALPHABET and det.index("wander") == 6
    assert "SimulatedDetector" in repr(det)
