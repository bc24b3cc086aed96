"""Action durations learnt from annotated clips, written into a grammar's action blocks.

The shipped grammars give every action a geometric length: a right-linear block
``X -> x X [a] | SKIP X [b] | x [c] | SKIP [d]`` ends after each step with the same
probability, so a one-step unloading is the likeliest length of all. Real (and
generated) actions last a few seconds, never a single step, and that shape is what
tells the attention controller *when* an action is about to start or end: after
seeing someone open a trunk, the unloading that follows is due in a few steps, not
at any moment.

`fit_durations` counts, per terminal, the lengths (in steps) of the runs of each
annotated person's per-step true symbols (`stare.virat.Clip.symbols`). A run that
touches the clip's first or last step, or a gap in the person's visible steps, is cut
by the recording rather than ended by the person (censored) and is left out.
`DurationModel` smooths the counts of lengths 1..K (``smoothing`` pseudo-counts per
length, so no length within K becomes impossible) and puts the rest of the mass on a
geometric tail beyond K whose mean is the mean excess of the longer runs (K when there
were none), so arbitrarily long runs stay possible: the VIRAT sample has a 375-step
wander.

`with_durations` rewrites a grammar: every geometric block over one terminal (and
optionally SKIP) whose terminal has a model becomes a chain ``X, X_2, ..., X_K, X_T``
keeping the block's leaf mix (the share of SKIP), where position d ends with the
model's hazard P(D = d | D >= d) and ``X_T`` is a geometric block again (parsed in
closed form, `stare.grammar.blocks`). The rest of the grammar is untouched. Lengths are in
steps, so a model only fits pipelines with the ``step_frames`` it was learnt with.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from stare.grammar.compiled import find_geometric_blocks
from stare.grammar.model import SKIP, Grammar, Rule

__all__ = ["DurationError", "DurationModel", "fit_durations", "run_lengths",
           "with_durations"]


class DurationError(ValueError):
    """Bad arguments or too little data for a duration model."""


def run_lengths(clips: Iterable, step_frames: int = 15) -> dict[str, list[int]]:
    """Per terminal, the lengths in steps of every uncensored run of a person's true
    per-step symbols over ``clips`` (`stare.virat.Clip` objects)."""
    out: dict[str, list[int]] = {}
    for clip in clips:
        last_step = (clip.n_frames - 1) // step_frames
        for track_id in sorted(clip.person_tracks()):
            symbols = clip.symbols(track_id, step_frames)
            runs: list[list] = []  # [symbol, first step, last step, censored]
            for step in sorted(symbols):
                symbol = symbols[step]
                if runs and runs[-1][0] == symbol and runs[-1][2] == step - 1:
                    runs[-1][2] = step
                    continue
                gap = bool(runs) and runs[-1][2] != step - 1
                if gap:
                    runs[-1][3] = True
                runs.append([symbol, step, step, gap])
            for symbol, first, last, censored in runs:
                if censored or first == 0 or last >= last_step:
                    continue
                out.setdefault(symbol, []).append(last - first + 1)
    return out


@dataclass(frozen=True)
class DurationModel:
    """P(D = d) for d = 1..K from counts, and a geometric tail for d > K.

    ``pmf[d - 1]`` = P(D = d) for d <= K; ``tail`` = P(D > K); ``tail_mean`` = E[D - K |
    D > K] (>= 1). ``runs`` is the number of runs it was learnt from.

    A heavy tail: with ``long_weight`` > 0 the excess D - K is a mixture of two
    geometric lengths, mean ``tail_mean`` with weight 1 - ``long_weight`` and mean
    ``long_mean`` with weight ``long_weight``. Its hazard falls with the time already
    spent, as real loitering's does: after a minute of it, another minute is likely,
    while most wanders still end within seconds. One geometric tail has to choose
    between the two and gets both wrong.
    """

    pmf: tuple[float, ...]
    tail: float
    tail_mean: float
    runs: int
    long_mean: float = 0.0
    long_weight: float = 0.0

    @classmethod
    def fit(cls, lengths: Sequence[int], max_steps: int = 6, smoothing: float = 0.5,
            tail_components: int = 1) -> DurationModel:
        """Learn from run ``lengths`` (positive ints); ``max_steps`` = K, ``smoothing``
        pseudo-counts per length 1..K and for the tail. ``tail_components`` 2 fits the
        excess lengths with a mixture of two geometric lengths (EM) when the data
        support it (BIC), else one."""
        if tail_components not in (1, 2):
            raise DurationError(f"tail_components must be 1 or 2, got {tail_components!r}")
        if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
            raise DurationError(f"max_steps must be an integer >= 1, got {max_steps!r}")
        if not (isinstance(smoothing, int | float) and math.isfinite(smoothing)
                and smoothing > 0):
            raise DurationError(f"smoothing must be a number > 0, got {smoothing!r}")
        lengths = list(lengths)
        if any(isinstance(n, bool) or not isinstance(n, int) or n < 1 for n in lengths):
            raise DurationError("run lengths must be integers >= 1")
        counts = [0] * max_steps
        excess = []
        for n in lengths:
            if n <= max_steps:
                counts[n - 1] += 1
            else:
                excess.append(n - max_steps)
        total = len(lengths) + smoothing * (max_steps + 1)
        pmf = tuple((c + smoothing) / total for c in counts)
        tail = (len(excess) + smoothing) / total
        tail_mean = max(1.0, math.fsum(excess) / len(excess)) if excess else float(max_steps)
        if tail_components == 2:
            mixture = _two_geometrics(excess)
            if mixture is not None:
                short, long, weight = mixture
                return cls(pmf, tail, short, len(lengths), long, weight)
        return cls(pmf, tail, tail_mean, len(lengths))

    @property
    def max_steps(self) -> int:
        return len(self.pmf)

    def mean(self) -> float:
        """E[D] in steps."""
        head = math.fsum(d * p for d, p in enumerate(self.pmf, start=1))
        excess = (1 - self.long_weight) * self.tail_mean + self.long_weight * self.long_mean
        return head + self.tail * (self.max_steps + excess)

    def stop_probabilities(self) -> list[float]:
        """P(D = d | D >= d) for d = 1..K, then the tail's constant 1 / tail_mean."""
        out, alive = [], 1.0
        for p in self.pmf:
            out.append(min(1.0, p / alive) if alive > 0 else 1.0)
            alive -= p
        out.append(1.0 / self.tail_mean)
        return out


def _geometric_log_likelihood(excess: Sequence[int], mean: float) -> list[float]:
    stop = 1.0 / mean
    return [math.log(stop) + (e - 1) * math.log1p(-stop) if stop < 1 else
            (0.0 if e == 1 else -math.inf) for e in excess]


def _two_geometrics(excess: Sequence[int], rounds: int = 200):
    """``(short mean, long mean, long weight)`` of a two-geometric mixture fitted to
    ``excess`` (lengths >= 1) by EM, or None when one geometric is as good by BIC (two
    more parameters) or there are too few lengths to tell."""
    if len(excess) < 6:
        return None
    ranked = sorted(excess)
    half = len(ranked) // 2
    means = [max(1.0, math.fsum(ranked[:half]) / half),
             max(1.0, math.fsum(ranked[half:]) / (len(ranked) - half))]
    weights = [0.5, 0.5]
    for _ in range(rounds):
        logs = [[math.log(w) + ll for ll in _geometric_log_likelihood(excess, m)]
                for w, m in zip(weights, means, strict=True)]
        resp = []
        for a, b in zip(*logs, strict=True):
            top = max(a, b)
            ea, eb = math.exp(a - top), math.exp(b - top)
            resp.append(eb / (ea + eb))
        total_long = math.fsum(resp)
        if total_long < 1e-9 or total_long > len(excess) - 1e-9:
            return None
        weights = [1 - total_long / len(excess), total_long / len(excess)]
        means = [max(1.0, math.fsum((1 - r) * e for r, e in zip(resp, excess, strict=True))
                     / (len(excess) - total_long)),
                 max(1.0, math.fsum(r * e for r, e in zip(resp, excess, strict=True))
                     / total_long)]
    one = math.fsum(_geometric_log_likelihood(excess, math.fsum(excess) / len(excess)))
    mixed = 0.0
    for e in excess:
        parts = [math.log(w) + _geometric_log_likelihood([e], m)[0]
                 for w, m in zip(weights, means, strict=True)]
        top = max(parts)
        mixed += top + math.log(math.fsum(math.exp(x - top) for x in parts))
    if mixed - one <= math.log(len(excess)):  # BIC: 2 more parameters, 0.5 log n each
        return None
    short, long = sorted(range(2), key=lambda j: means[j])
    return means[short], means[long], weights[long]


def fit_durations(clips: Iterable, step_frames: int = 15, *, max_steps: int = 6,
                  smoothing: float = 0.5, min_runs: int = 5,
                  tail_components: int = 1) -> dict[str, DurationModel]:
    """A `DurationModel` per terminal with at least ``min_runs`` uncensored runs."""
    found = run_lengths(clips, step_frames)
    return {symbol: DurationModel.fit(lengths, max_steps, smoothing, tail_components)
            for symbol, lengths in sorted(found.items()) if len(lengths) >= min_runs}


def _chain_names(name: str, model: DurationModel) -> list[str]:
    names = [name] + [f"{name}_{d}" for d in range(2, model.max_steps + 1)] + [f"{name}_T"]
    if model.long_weight > 0:
        names += [f"{name}_TS", f"{name}_TL"]
    return names


def _chain(name: str, mix: Sequence[tuple[str, float]], model: DurationModel) -> list[Rule]:
    stops = model.stop_probabilities()
    names = _chain_names(name, model)
    tail = names[model.max_steps]
    rules = []
    blocks = list(zip(names[:model.max_steps + 1], stops, strict=True))
    if model.long_weight > 0:
        # The tail picks its component once, on entry; each is a geometric block.
        short, long = names[-2:]
        rules += [Rule(tail, (short,), 1.0 - model.long_weight),
                  Rule(tail, (long,), model.long_weight)]
        blocks = blocks[:-1] + [(short, 1.0 / model.tail_mean), (long, 1.0 / model.long_mean)]
    for d, (here, stop) in enumerate(blocks):
        following = here if d >= model.max_steps else names[d + 1]
        for leaf, weight in mix:
            if stop < 1.0:
                rules.append(Rule(here, (leaf, following), weight * (1.0 - stop)))
            if stop > 0.0:
                rules.append(Rule(here, (leaf,), weight * stop))
    # Printed with repr (every digit), so the tail's leaf mix stays proportional to
    # 1e-16 and `find_geometric_blocks` still sees a geometric block there.
    out = []
    for here in names:
        group = [r for r in rules if r.lhs == here]
        total = math.fsum(r.prob for r in group)
        out += [Rule(r.lhs, r.rhs, r.prob / total) for r in group]
    return out


def with_durations(grammar: Grammar, models: Mapping[str, DurationModel]) -> tuple[Grammar,
                                                                                   list[str]]:
    """``grammar`` with its single-terminal geometric blocks replaced by duration chains
    (see the module docstring); also the names of the blocks replaced."""
    blocks = find_geometric_blocks(grammar)
    replaced: dict[str, list[Rule]] = {}
    taken = set(grammar.nonterminals)
    for name, (_, leaves) in blocks.items():
        terminals = [leaf for leaf, _ in leaves if leaf != SKIP]
        if len(terminals) != 1 or terminals[0] not in models:
            continue
        model = models[terminals[0]]
        new = _chain_names(name, model)[1:]
        clash = [n for n in new if n in taken]
        if clash:
            raise DurationError(
                f"grammar {grammar.name!r} already has a nonterminal {clash[0]}: rename it "
                f"so that block {name} can be given a duration chain")
        total = math.fsum(w for _, w in leaves)
        mix = [(leaf, w / total) for leaf, w in leaves]
        replaced[name] = _chain(name, mix, model)
        taken.update(new)
    rules: list[Rule] = []
    for rule in grammar.rules:  # a chain takes the place of its block's first rule
        if rule.lhs not in replaced:
            rules.append(Rule(rule.lhs, rule.rhs, rule.prob))
        elif not any(r.lhs == rule.lhs for r in rules):
            rules += replaced[rule.lhs]
    return (Grammar(grammar.name, tuple(rules), grammar.source, grammar.start),
            sorted(replaced))


def grammar_text(grammar: Grammar, header: Sequence[str] = ()) -> str:
    """The grammar as `.scfg` text, one alternative per line, after ``# `` header lines."""
    lines = [f"# {h}" if h else "#" for h in header]
    if lines:
        lines.append("")
    previous = None
    for rule in grammar.rules:
        if previous is not None and rule.lhs != previous:
            lines.append("")
        lines.append(f"{rule.lhs} -> {' '.join(rule.rhs)} [{rule.prob!r}]")
        previous = rule.lhs
    return "\n".join(lines) + "\n"
