"""``ahead``: MMIA that puts off a look whose discriminative action is still ahead.

Where MMIA's looks go on the development set (SYNTH_23_000, docs/attention.md): a person
seen opening a trunk keeps a high MI step after step, because the belief rightly says the
loading or unloading may start at the next step, so MMIA looks again and again while the
trunk is still being opened (six looks at one person's opening in one run), and the looks
the people who are unloading now need go elsewhere. Looking is worth as much at any step
of a window of several steps, so the look at the opener is better spent when their window
has begun, if the window will still be open by then. MMIA cannot see that: it values the
next step only.

This policy compares, per track, the belief's predicted mass on the discriminative reports
at the next step (``p_now``) with a forecast of that mass ``d`` steps later (``p_later``),
``d`` the steps until the track would come round again (live tracks / budget, as in
round-robin): ::

    score_k = MI_k - w * H(E_k | o) * max(0, p_later_k - p_now_k)

``p_later`` is the next-report predictive pushed ``d`` steps through a Markov chain over
the terminals, a per-step transition matrix counted on generated clips that no evaluation
uses (`stare.attention.ahead_model`, written by ``stare experiment attention-forecast``),
so it is one dot product per track: an index policy, each track scored alone, linear in
tracks. A track whose discriminative mass is falling or flat is scored exactly as MMIA
scores it; ``w = 0`` is MMIA. The discriminative terminals are those that only some
grammars use (load, unload).
"""

from __future__ import annotations

import math
import operator

import numpy as np

from stare.attention.base import Policy, Score, _bits

__all__ = ["DEFAULT_WEIGHT", "HORIZON", "AheadPolicy", "forecast_table"]

#: The weight of the deferral term, chosen on the development set (docs/attention.md).
DEFAULT_WEIGHT = 2.0
#: The longest forecast, in steps: beyond it the chain is near its stationary mix.
HORIZON = 12


def forecast_table(transitions, terminals, discriminative, horizon: int = HORIZON
                   ) -> dict[str, tuple[float, ...]]:
    """Per terminal s, ``P(a discriminative terminal d steps after s)`` for d = 0 ..
    ``horizon`` under the chain ``transitions`` (rows: from, in ``terminals`` order)."""
    t = np.asarray(transitions, dtype=float)
    n = len(terminals)
    # The generated module keeps six digits, so the rows sum to 1 within about 1e-5.
    if t.shape != (n, n) or not np.isfinite(t).all() or (t < 0).any() or not np.allclose(
            t.sum(axis=1), 1.0, atol=1e-4):
        raise ValueError(f"the forecast needs a {n} x {n} transition matrix with rows "
                         f"summing to 1 over ({', '.join(terminals)}), got {transitions!r}")
    t = t / t.sum(axis=1, keepdims=True)
    disc = np.array([name in discriminative for name in terminals], dtype=float)
    columns, power = [], np.eye(n)
    for _ in range(horizon + 1):
        columns.append(power @ disc)
        power = power @ t
    table = np.stack(columns, axis=1)
    return {name: tuple(map(float, table[i])) for i, name in enumerate(terminals)}


class AheadPolicy(Policy):
    """Top-``budget`` by MI - w x H x max(0, forecast - current discriminative mass).

    ``transitions``/``terminals``/``discriminative``: the chain and its names (default
    `stare.attention.ahead_model`).
    """

    name, tag, uses_min_mi = "ahead", "max-mi-ahead", True

    def __init__(self, weight: float = DEFAULT_WEIGHT, transitions=None, terminals=None,
                 discriminative=None) -> None:
        if transitions is None or terminals is None or discriminative is None:
            from stare.attention import ahead_model

            transitions = ahead_model.TRANSITIONS if transitions is None else transitions
            terminals = ahead_model.TERMINALS if terminals is None else terminals
            discriminative = (ahead_model.DISCRIMINATIVE if discriminative is None
                              else discriminative)
        self.weight = _bits(weight, "ahead weight")
        self.terminals = tuple(terminals)
        self.discriminative = tuple(discriminative)
        self._table = forecast_table(transitions, self.terminals, self.discriminative)
        #: Per candidate terminal order and horizon d: each position's forecast d steps on
        #: less its own discriminative mass now, so one dot product with the next-report
        #: predictive is p_later - p_now (a terminal the chain does not know counts 0).
        self._gain: dict[tuple[str, ...], list[tuple[float, ...]]] = {}
        self._budget = 1
        self._live = 1

    def select(self, candidates, budget, *, min_mi=0.0, step=0, new_track_ids=()):
        self._budget = budget if isinstance(budget, int) and budget > 0 else 1
        return super().select(candidates, budget, min_mi=min_mi, step=step,
                              new_track_ids=new_track_ids)

    def _seen(self, new, items):
        self._live = max(1, len(new) + len(items))

    def _gain_of(self, terminals: tuple[str, ...]) -> list[tuple[float, ...]]:
        found = self._gain.get(terminals)
        if found is None:
            zero = (0.0,) * (HORIZON + 1)
            rows = [self._table.get(name, zero) for name in terminals]
            now = [float(name in self.discriminative) for name in terminals]
            found = [tuple(r[d] - n for r, n in zip(rows, now, strict=True))
                     for d in range(HORIZON + 1)]
            self._gain[terminals] = found
        return found

    def horizon(self) -> int:
        """Steps until a track passed over now would come round again (1 .. `HORIZON`)."""
        return min(HORIZON, max(1, math.ceil(self._live / self._budget)))

    def _pick(self, eligible, left, step):
        d, weight = self.horizon(), self.weight
        mul = operator.mul
        same = eligible[0].terminals if eligible else ()
        gain = self._gain_of(same)[d]
        scores = []
        for c in eligible:
            mi, h = c.mutual_information_bits, c.entropy_bits
            score = mi
            if c.next_symbol and weight and h:
                g = gain if c.terminals == same else self._gain_of(c.terminals)[d]
                rise = sum(map(mul, c.next_symbol, g))  # p_later - p_now
                if rise > 0.0:
                    score = mi - weight * h * rise
            scores.append(Score(c.track_id, score, mi, c.expected_entropy_bits, h))
        ranked = sorted(scores, key=lambda s: (-s.score, s.track_id))
        return scores, [s.track_id for s in ranked[:left]]

    def _rate(self, c, step):  # a candidate left out by min_mi: its MI alone
        return Score(c.track_id, c.mutual_information_bits, c.mutual_information_bits,
                     c.expected_entropy_bits, c.entropy_bits)

    def __repr__(self) -> str:
        return f"AheadPolicy(weight={self.weight!r})"
