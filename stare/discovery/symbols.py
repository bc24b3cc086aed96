"""A discovered symbol set: the cluster means, soft labels of segments, and its file.

Soft labels (what the grammar learner and the parser read): a segment x gets, for each
symbol k with mean m_k, the posterior of an isotropic Gaussian with equal priors,

    p_k(x) = exp(-|x - m_k|^2 / (2 sigma^2)) / sum_j exp(-|x - m_j|^2 / (2 sigma^2)),

with sigma^2 the per-dimension variance of the training segments about their own
cluster's mean (sum of squared distances / (n d)). Each p_k is then raised to at least
``FLOOR`` and the row renormalised, so that no symbol is ever impossible and the
parser can still correct a segment that fell nearer a wrong mean. A segment close to
its mean and far from the others gets a confident row; one between two means is torn
between them, which the uncertainty weighting of chapter 4 relies on.

The file (``.json``, no pickle): ``{"format": "stare-symbols", "version": 1,
"symbols": [names], "means": [[...], ...], "sigma": s, "floor": f, "dimension": d}``.
`load_symbols` checks every key and says which one is wrong.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

FORMAT = "stare-symbols"
VERSION = 1
#: The least probability a soft label gives any symbol (before renormalising).
FLOOR = 1e-3


def symbol_names(count: int) -> tuple[str, ...]:
    """Terminal names for ``count`` symbols: a, b, ..., z, then s26, s27, ..."""
    letters = "abcdefghijklmnopqrstuvwxyz"
    return tuple(letters[i] if i < 26 else f"s{i}" for i in range(count))


@dataclass(frozen=True, eq=False)
class SymbolSet:
    """Symbols ``names[k]`` with means ``means[k]`` (k x d) and label scale ``sigma``."""

    names: tuple[str, ...]
    means: np.ndarray
    sigma: float
    floor: float = FLOOR

    def __post_init__(self):
        if self.means.ndim != 2 or len(self.means) != len(self.names) or not self.names:
            raise ValueError(f"{len(self.names)} symbol names for means of shape "
                             f"{self.means.shape}: give one mean row per symbol")
        if not (math.isfinite(self.sigma) and self.sigma > 0):
            raise ValueError(f"sigma must be a positive number, got {self.sigma}")
        if not 0 <= self.floor < 1:
            raise ValueError(f"floor must be in [0, 1), got {self.floor}")

    @property
    def dimension(self) -> int:
        return int(self.means.shape[1])

    def soft_labels(self, vectors: np.ndarray) -> np.ndarray:
        """One row of symbol probabilities per segment vector (n x d -> n x k)."""
        x = np.asarray(vectors, dtype=float)
        if x.ndim != 2 or x.shape[1] != self.dimension:
            raise ValueError(f"segment vectors of shape {x.shape} for symbols of dimension "
                             f"{self.dimension}")
        sq = ((x[:, None, :] - self.means[None, :, :]) ** 2).sum(axis=2)
        logits = -sq / (2 * self.sigma ** 2)
        logits -= logits.max(axis=1, keepdims=True)
        p = np.exp(logits)
        p /= p.sum(axis=1, keepdims=True)
        p = np.maximum(p, self.floor)
        return p / p.sum(axis=1, keepdims=True)

    def squared_distances(self, vectors: np.ndarray, scales: np.ndarray) -> np.ndarray:
        """sum_i ((x_i - m_k,i) / scales_i)^2 per segment and symbol (n x k)."""
        x = np.asarray(vectors, dtype=float)
        s = np.asarray(scales, dtype=float)
        if s.shape != (self.dimension,) or not (s > 0).all():
            raise ValueError(f"scales must be {self.dimension} positive numbers")
        return (((x[:, None, :] - self.means[None, :, :]) / s) ** 2).sum(axis=2)

    def likelihoods(self, vectors: np.ndarray, scales: np.ndarray,
                    offsets: np.ndarray | None = None) -> np.ndarray:
        """Per segment and symbol, exp(-(z - offset) / 2) with z the `squared_distances`:
        the Gaussian likelihood of the segment under the symbol with per-dimension spread
        ``scales``, up to a factor per segment (``offsets``, default 0) that does not
        depend on the symbols, so systems compare fairly when they share ``scales`` and
        ``offsets``; offsets at most each segment's smallest z keep every value at most
        1 (and away from underflow in many dimensions). Each value is raised to at least
        ``floor`` times the row's largest, as in `soft_labels`, and to at least 1e-300."""
        z = self.squared_distances(vectors, scales)
        if offsets is not None:
            z = z - np.asarray(offsets, dtype=float)[:, None]
        log_lik = -0.5 * z
        log_lik = np.maximum(log_lik, math.log(self.floor) + log_lik.max(axis=1, keepdims=True))
        return np.exp(np.maximum(log_lik, math.log(1e-300)))

    def label(self, vectors: np.ndarray) -> list[str]:
        """The nearest symbol of each segment vector."""
        return [self.names[i] for i in self.soft_labels(vectors).argmax(axis=1)]


def observation_text(symbols: SymbolSet, vectors: np.ndarray) -> str:
    """The soft labels of ``vectors`` as a `stare parse --obs` file: a header of the
    symbol names, then one row of probabilities per segment."""
    rows = symbols.soft_labels(vectors)
    lines = [",".join(symbols.names)] + [",".join(f"{p:.6g}" for p in r) for r in rows]
    return "\n".join(lines) + "\n"


def fit_symbols(vectors: np.ndarray, labels: np.ndarray, means: np.ndarray) -> SymbolSet:
    """The symbol set of a clustering: sigma from the segments about their own means."""
    x = np.asarray(vectors, dtype=float)
    spread = float(((x - means[labels]) ** 2).sum()) / x.size
    sigma = math.sqrt(spread) if spread > 0 else 1e-6 * (1 + float(np.abs(x).max()))
    return SymbolSet(symbol_names(len(means)), np.asarray(means, dtype=float), sigma)


def save_symbols(symbols: SymbolSet, path: str | os.PathLike) -> None:
    """Write the symbol set as JSON (format above)."""
    doc = {"format": FORMAT, "version": VERSION, "symbols": list(symbols.names),
           "dimension": symbols.dimension, "sigma": symbols.sigma, "floor": symbols.floor,
           "means": symbols.means.tolist()}
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def load_symbols(path: str | os.PathLike) -> SymbolSet:
    """Read a symbol set written by `save_symbols`; a `ValueError` names the bad key."""
    where = str(path)
    try:
        doc = json.loads(Path(path).read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"{where}: not JSON (line {error.lineno}: {error.msg})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise ValueError(f"{where}: key 'format' must be {FORMAT!r}: not a symbol set "
                         "written by `stare discover`")
    if doc.get("version") != VERSION:
        raise ValueError(f"{where}: key 'version' is {doc.get('version')!r}, this stare "
                         f"reads version {VERSION}")
    for key in ("symbols", "means", "sigma", "dimension"):
        if key not in doc:
            raise ValueError(f"{where}: key {key!r} is missing")
    names = doc["symbols"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError(f"{where}: key 'symbols' must be a list of names")
    try:
        means = np.array(doc["means"], dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where}: key 'means' must be a list of number lists") from None
    if means.ndim != 2 or means.shape != (len(names), doc["dimension"]):
        raise ValueError(f"{where}: key 'means' must hold {len(names)} rows of "
                         f"{doc['dimension']} numbers (key 'dimension'), got shape "
                         f"{means.shape}")
    if not np.isfinite(means).all():
        raise ValueError(f"{where}: key 'means' holds a NaN or infinite value")
    sigma, floor = doc["sigma"], doc.get("floor", FLOOR)
    if not isinstance(sigma, int | float) or not isinstance(floor, int | float):
        raise ValueError(f"{where}: keys 'sigma' and 'floor' must be numbers")
    try:
        return SymbolSet(tuple(names), means, float(sigma), float(floor))
    except ValueError as error:
        raise ValueError(f"{where}: {error}") from None
