"""Choosing the number of symbols (section 5.2.2 and Fig. 5.2).

`discover` clusters the segments of all demonstrations (`clustering`), and for every
candidate system psi_kappa labels each demonstration's segments softly with its symbols
(`symbols`), learns a grammar from them with chapter 4's search (`stare.induction`),
recording (-log P(M), -log P(D|M)) at every node the search scores, then pools the
points of all systems, keeps S* (`pareto`) and ranks the systems by their votes.

What the data D is. The thesis does not say on what its P(D|M) is computed. On the
symbol sequences alone, fewer symbols always describe the data at least as well (one
symbol leaves nothing to explain), so psi_1 would take every vote. Here D is the segment
vectors: the learner's rows are each segment's likelihood under each symbol, a Gaussian
about the symbol's mean with one spread shared by every dimension and every system (the
root mean square spread of all the segments about their mean), so -log P(D|M) is the
cost of the symbol sequence under the grammar plus the cost of each segment's departure
from its symbol's mean.
Merging two real actions into one symbol then costs the second term; splitting one
action into two symbols that the grammar cannot predict costs the first more than it
saves of the second. The reported symbols and their confidences (the weights of the
substring table, eq. 4.5) come from the soft labels, as a detector would report them.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from stare.discovery.clustering import System, candidate_systems
from stare.discovery.pareto import pareto_front, ranked, votes
from stare.discovery.symbols import SymbolSet, fit_symbols
from stare.induction.demos import Demonstration, from_rows
from stare.induction.search import WHOLE_SEQUENCE, Result, Scored, Settings, induce


@dataclass(frozen=True, eq=False)
class Candidate:
    """One system: its clustering, symbol set, learnt grammar and the search's points
    (``points[i]`` = (-log P(M), -log P(D|M)) of the i-th node scored)."""

    system: System
    symbols: SymbolSet
    result: Result
    points: np.ndarray

    @property
    def kappa(self) -> int:
        return self.system.kappa


@dataclass(frozen=True, eq=False)
class Discovery:
    """Every candidate (by kappa), their votes and which points are in S*."""

    candidates: list[Candidate]
    votes: dict[int, int]
    front: np.ndarray  # mask over the points of all candidates, in candidate order

    def best(self, count: int | None = None) -> list[Candidate]:
        """The ``count`` best-voted candidates, most votes first."""
        by_kappa = {c.kappa: c for c in self.candidates}
        return [by_kappa[k] for k in ranked(self.votes, count)]


def labelled(symbols: SymbolSet, segments: Sequence[np.ndarray],
             names: Sequence[str] | None = None) -> list[Demonstration]:
    """Each demonstration's segments as soft-labelled rows over the symbols (what a
    detector loading the symbol set reports, and what the parser reads)."""
    names = names or [f"<demonstration {i + 1}>" for i in range(len(segments))]
    return [from_rows(symbols.soft_labels(s), symbols.names, n)
            for s, n in zip(segments, names, strict=True)]


def _learner_demos(symbols: SymbolSet, segments: Sequence[np.ndarray], names: Sequence[str],
                   scales: np.ndarray, offsets: Sequence[np.ndarray]) -> list[Demonstration]:
    """The learner's view of a system (module docstring): rows p(x | k) with the shared
    ``scales`` and per-segment ``offsets`` (`SymbolSet.likelihoods`), reported symbols and
    confidences from the soft labels."""
    out = []
    for seg, name, off in zip(segments, names, offsets, strict=True):
        soft = symbols.soft_labels(seg)
        top = soft.argmax(axis=1)
        out.append(Demonstration(symbols.names, symbols.likelihoods(seg, scales, off),
                                 tuple(symbols.names[i] for i in top),
                                 tuple(float(c) for c in soft.max(axis=1)), name))
    return out


def discover(segments: Sequence[np.ndarray], max_symbols: int,
             settings: Settings | None = None, names: Sequence[str] | None = None,
             progress: Callable[[int], None] | None = None) -> Discovery:
    """Discover symbol systems from ``segments`` (one n_i x d array per demonstration)
    for kappa = 1..``max_symbols``; ``progress(kappa)`` after each system is learnt."""
    settings = WHOLE_SEQUENCE if settings is None else settings
    if not segments or any(len(s) == 0 for s in segments):
        raise ValueError("every demonstration needs at least one segment")
    dims = {np.asarray(s).shape[1:] for s in segments}
    if len(dims) != 1 or len(next(iter(dims))) != 1:
        raise ValueError(f"the demonstrations' segment vectors differ in shape: {dims}")
    vectors = np.concatenate([np.asarray(s, dtype=float) for s in segments])
    starts = np.cumsum([0] + [len(s) for s in segments])
    names = names or [f"<demonstration {i + 1}>" for i in range(len(segments))]
    parts = [vectors[a:b] for a, b in zip(starts, starts[1:], strict=False)]
    systems = [(s, fit_symbols(vectors, s.labels, s.means))
               for s in candidate_systems(vectors, max_symbols)]
    # one spread for every dimension and every system (module docstring)
    scales = np.full(vectors.shape[1], float(np.sqrt(vectors.var(axis=0).mean())))
    scales = np.maximum(scales, 1e-6 * (1.0 + float(np.abs(vectors).max())))
    # per segment, its least squared distance to any symbol of any system: a factor common
    # to every system, which keeps the rows from underflowing in many dimensions
    least = np.min([sym.squared_distances(vectors, scales).min(axis=1)
                    for _, sym in systems], axis=0)
    offsets = [least[a:b] for a, b in zip(starts, starts[1:], strict=False)]
    candidates = []
    for system, symbols in systems:
        demos = _learner_demos(symbols, parts, names, scales, offsets)
        nodes: list[Scored] = []
        result = induce(demos, settings, visit=nodes.append)
        points = np.array([(n.model, n.data) for n in nodes])
        candidates.append(Candidate(system, symbols, result, points))
        if progress is not None:
            progress(system.kappa)
    all_points = np.concatenate([c.points for c in candidates])
    owners = [c.kappa for c in candidates for _ in c.points]
    tally = votes(all_points, owners, [c.kappa for c in candidates])
    return Discovery(candidates, tally, pareto_front(all_points))
