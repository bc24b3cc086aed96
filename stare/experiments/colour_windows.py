"""The thesis's synthetic colour windows (section 6.3.2, Figs. 6.1 and 6.2).

Objects in windows change colour in a sequence that an SCFG describes; the camera sees
one window per step (budget 1) and observes a noisy RGB colour there. Two grammars over
the terminals r, g, b, with the thesis's supercritical colour blocks as written (so the
files opt in, see `stare.grammar.reader`)::

    rgb (G1, "(R-G-B)*"):  S -> C [0.5] | C S [0.5]    C -> R G B [1.0]
    rg  (G2, "(R-G)*"):    S -> D [0.5] | D S [0.5]    D -> R G [1.0]
    each colour:           R -> R R [0.7] | r [0.29] | SKIP [0.01]

Three windows, each showing a scripted colour sequence:

``rgb`` red, green, then a strong blue at step 6: from then on only G1 explains it, so it
    is the *predictable* window (window 1 of Figs. 6.1 and 6.2);
``rg`` red, a long green, red again at step 9, green: the reappearance of red is the one
    event that tells G2 from G1 (Fig. 6.2's window 2), and it comes while window 1 is
    the easiest to be sure about;
``random`` colours drawn uniformly from the RGB cube, no activity (Fig. 6.1's window 2).

The scenes (`SCENES`): the thesis's two figures, ``single-random`` (rgb, random: how often
each policy looks at the predictable window) and ``concurrent`` (rgb, rg: are both events
recognised), and ``three``, all three windows at once.

An observed colour x of true colour q is x = mu_q + N(0, sigma^2 I) (mu: the cube's red,
green and blue corners); the parsers read the Gaussian likelihoods
exp(-|x - mu_a|^2 / 2 sigma^2) of every terminal a (soft input, as the thesis). The exact
MI's detector model is the confusion of the nearest corner, in closed form: the corners
are unit vectors, so the nearest one is the largest coordinate, and
P(right) = E_u[Phi(1/sigma + u)^2] over a standard normal u.

A window that is not observed gets a missing observation. A policy sees per window the
belief's entropy, expected entropy and MI (`stare.belief`; ``mmia-thesis`` the thesis's
estimate, `stare.belief.thesis`). Reported per policy and seed: the looks at each window,
the looks at window 1 once it is predictable (after its first observed blue), and whether
windows 1 and 2 are recognised: the posterior after the last step puts most mass on their
grammar.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import integrate, stats

from stare.attention.policies import Candidate, make_policy
from stare.belief import ActivityBelief
from stare.belief.thesis import with_information
from stare.grammar.compiled import CompiledGrammar
from stare.grammar.reader import parse_grammar

__all__ = ["ALPHABET", "POLICIES", "SCENES", "STEPS", "WINDOWS", "Run", "Scene",
           "colour_confusion",
           "colour_grammars", "likelihoods", "make_scene", "run_policy", "run_seeds"]

ALPHABET = ("r", "g", "b")
CORNERS = np.eye(3)  # the red, green and blue corners of the RGB cube
#: The policies compared (the thesis's MEA and MMIA, the exact MMIA, and ALL).
POLICIES = ("mea", "mmia-thesis", "mmia", "all")
STEPS = 16
SIGMA = 0.3
PREDICTABLE = 0  # window 1

_BLOCKS = """
R -> R R [0.7] | r [0.29] | SKIP [0.01]
G -> G G [0.7] | g [0.29] | SKIP [0.01]
"""
_BLUE = "B -> B B [0.7] | b [0.29] | SKIP [0.01]\n"
GRAMMAR_TEXT = {
    "rgb": ("#! allow-supercritical\nS -> C [0.5] | C S [0.5]\nC -> R G B [1.0]\n" + _BLOCKS
            + _BLUE),
    "rg": "#! allow-supercritical\nS -> D [0.5] | D S [0.5]\nD -> R G [1.0]\n" + _BLOCKS,
}
# Each window's true colour per step ('?' = uniform in the cube) and its activity.
WINDOWS: dict[str, tuple[str, str | None]] = {
    "rgb": ("rrrgggbbbrrrgggb", "rgb"),
    "rg": ("rrrggggggrrrgggg", "rg"),
    "random": ("????????????????", None),
}
#: The scenes: their windows, in window order (window 1 is always the predictable one).
SCENES: dict[str, tuple[str, ...]] = {
    "single-random": ("rgb", "random"),
    "concurrent": ("rgb", "rg"),
    "three": ("rgb", "rg", "random"),
}


def colour_grammars() -> tuple[CompiledGrammar, ...]:
    """The two grammars (``rgb``, ``rg``), compiled for `ALPHABET`."""
    return tuple(CompiledGrammar(parse_grammar(text, name, f"<colour-windows {name}>"),
                                 ALPHABET) for name, text in GRAMMAR_TEXT.items())


def colour_confusion(sigma: float = SIGMA) -> np.ndarray:
    """C[r, q] = P(the nearest corner to x is r | true colour q) (module docstring)."""
    right, _ = integrate.quad(lambda u: stats.norm.pdf(u) * stats.norm.cdf(1 / sigma + u) ** 2,
                              -np.inf, np.inf)
    c = np.full((3, 3), (1.0 - right) / 2.0)
    np.fill_diagonal(c, right)
    return c


def likelihoods(x: np.ndarray, sigma: float = SIGMA) -> np.ndarray:
    """The Gaussian likelihood of each terminal for the observed colour ``x``."""
    return np.exp(-((CORNERS - x) ** 2).sum(axis=1) / (2.0 * sigma * sigma))


@dataclass(frozen=True)
class Scene:
    """``colours[w, t]``: the RGB value window w shows at step t; ``truth[w]`` its grammar
    (None: no activity); ``windows[w]`` its name in `WINDOWS`."""

    name: str
    windows: tuple[str, ...]
    colours: np.ndarray
    truth: tuple[str | None, ...]


def make_scene(seed: int, scene: str = "three", sigma: float = SIGMA) -> Scene:
    """The colours of ``scene``'s windows for one seed (the noise and the random window's
    colours vary with it)."""
    if scene not in SCENES:
        raise ValueError(f"unknown scene {scene!r}; choose from {', '.join(SCENES)}")
    sigma = _check_sigma(sigma)
    windows = SCENES[scene]
    rng = np.random.default_rng(seed)
    colours = np.empty((len(windows), STEPS, 3))
    for w, script in enumerate(WINDOWS[name][0] for name in windows):
        for t, name in enumerate(script):
            if name == "?":
                colours[w, t] = rng.random(3)
            else:
                colours[w, t] = CORNERS[ALPHABET.index(name)] + rng.normal(0.0, sigma, 3)
    return Scene(scene, windows, colours, tuple(WINDOWS[name][1] for name in windows))


@dataclass(frozen=True)
class Run:
    """One policy on one scene; ``looked[w, t]``: window w was observed in step t;
    ``posterior[w, t]`` P(E | o) after step t (grammar order ``grammars``); ``mi`` and
    ``expected_entropy`` ``[w, t]`` what the policy saw before deciding step t (``mi``: the
    exact MI, or for ``mmia-thesis`` the thesis's H - H', unclipped)."""

    policy: str
    grammars: tuple[str, ...]
    looked: np.ndarray
    posterior: np.ndarray
    mi: np.ndarray
    expected_entropy: np.ndarray
    predictable_from: int | None

    @property
    def looks(self) -> list[int]:
        """Looks per window."""
        return [int(n) for n in self.looked.sum(axis=1)]

    @property
    def looks_while_predictable(self) -> int:
        """Looks at window 1 after the step of its first observed blue."""
        if self.predictable_from is None:
            return 0
        return int(self.looked[PREDICTABLE, self.predictable_from + 1:].sum())

    def recognised(self, truth: tuple[str | None, ...]) -> list[bool | None]:
        """Per window: the final posterior's largest entry is its grammar (None: no truth)."""
        final = self.posterior[:, -1]
        return [None if g is None else self.grammars[int(np.argmax(final[w]))] == g
                for w, g in enumerate(truth)]


def run_policy(scene: Scene, policy: str, grammars=None, *, sigma: float = SIGMA,
               seed: int = 0) -> Run:
    """``policy`` (a name `make_policy` knows) on ``scene`` with budget 1."""
    grammars = colour_grammars() if grammars is None else grammars
    chooser = make_policy(policy, seed=seed)
    confusion = colour_confusion(sigma)
    n_w, n_t = scene.colours.shape[:2]
    beliefs = [ActivityBelief(grammars, ALPHABET, confusion=confusion, prune=0.0)
               for _ in range(n_w)]
    looked = np.zeros((n_w, n_t), dtype=bool)
    posterior = np.zeros((n_w, n_t, len(grammars)))
    mi = np.zeros((n_w, n_t))
    expected = np.zeros((n_w, n_t))
    states = [b.state() for b in beliefs]
    predictable_from = None
    blue = ALPHABET.index("b")
    for t in range(n_t):
        states = [with_information(b, s, chooser.information)
                  for b, s in zip(beliefs, states, strict=True)]
        candidates = [Candidate(w, s.entropy_bits, s.expected_entropy_bits,
                                s.mutual_information_bits) for w, s in enumerate(states)]
        for w, s in enumerate(states):
            mi[w, t] = (s.entropy_bits - s.expected_entropy_bits
                        if chooser.information == "thesis" else s.mutual_information_bits)
            expected[w, t] = s.expected_entropy_bits
        chosen = set(chooser.select(candidates, 1, step=t).chosen_ids)
        for w, belief in enumerate(beliefs):
            lik = likelihoods(scene.colours[w, t], sigma) if w in chosen else None
            looked[w, t] = w in chosen
            states[w] = belief.step(lik)
            posterior[w, t] = states[w].posterior
            if (w == PREDICTABLE and lik is not None and predictable_from is None
                    and int(np.argmax(lik)) == blue):
                predictable_from = t
    names = tuple(g.grammar.name for g in grammars)
    return Run(policy, names, looked, posterior, mi, expected, predictable_from)


def run_seeds(seeds, policies=POLICIES, scenes=tuple(SCENES), *, sigma: float = SIGMA) -> dict:
    """Every policy on every scene of every seed: per scene and policy the per-seed figures
    and their summary (mean looks per window, mean looks at window 1 while predictable,
    in how many seeds each window with an activity, and all of them, were recognised)."""
    sigma = _check_sigma(sigma)
    grammars = colour_grammars()
    out: dict = {"settings": {"sigma": sigma, "steps": STEPS, "budget": 1,
                              "seeds": [int(s) for s in seeds], "policies": list(policies),
                              "windows": {k: list(v) for k, v in WINDOWS.items()}},
                 "scenes": {}}
    for scene_name in scenes:
        per_seed: dict[str, list[dict]] = {p: [] for p in policies}
        for seed in seeds:
            scene = make_scene(seed, scene_name, sigma)
            for policy in policies:
                run = run_policy(scene, policy, grammars, sigma=sigma, seed=seed)
                per_seed[policy].append({
                    "seed": int(seed), "looks": run.looks,
                    "looks_while_predictable": run.looks_while_predictable,
                    "predictable_from": run.predictable_from,
                    "recognised": run.recognised(scene.truth)})
        summary = {}
        windows = SCENES[scene_name]
        for policy, rows in per_seed.items():
            scored = [w for w, name in enumerate(windows) if WINDOWS[name][1] is not None]
            summary[policy] = {
                "mean_looks": [float(np.mean([r["looks"][w] for r in rows]))
                               for w in range(len(windows))],
                "mean_looks_while_predictable": float(np.mean(
                    [r["looks_while_predictable"] for r in rows])),
                "recognised": {windows[w]: sum(bool(r["recognised"][w]) for r in rows)
                               for w in scored},
                "all_recognised": sum(all(r["recognised"][w] for w in scored) for r in rows),
                "seeds": len(rows),
            }
        out["scenes"][scene_name] = {"windows": list(windows), "summary": summary,
                                     "per_seed": per_seed}
    return out


def _check_sigma(sigma: float) -> float:
    if not (isinstance(sigma, int | float) and math.isfinite(sigma) and sigma > 0):
        raise ValueError(f"sigma must be a positive number, got {sigma!r}")
    return float(sigma)
