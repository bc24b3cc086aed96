"""``stare parse``: activity beliefs over one observation file.

::

    stare parse G1.scfg [G2.scfg ...] --obs OBS.csv [--prior NAME=P ...]
                [--confusion C.csv] [--prune X] [--max-states N] [--group-prune X]
                [--merge-origins] [--json]

Every grammar (named after its file stem) gets an incremental parser; the
observation rows (see `stare.parsing.observations`) are fed to an
`stare.belief.ActivityBelief` one by one, and for each step the posterior
over grammars, its entropy H, the expected entropy E[H'] after the next
observation, the mutual information MI and the most likely next report are
printed, then the final block that treats all observations as one whole
sentence (sentence log-likelihoods, their posterior, the best grammar and
each grammar's Viterbi symbols).

``--json`` prints one JSON object instead::

    {"terminals": [...], "grammars": [...],
     "steps": [{"t": 1, "observed": true, "prefix_log_likelihood": {G: x},
                "posterior": {G: p}, "entropy_bits": h,
                "continuing_entropy_bits": hc, "expected_entropy_bits": e,
                "mutual_information_bits": m, "next_symbol": {a: p},
                "end_probability": {G: p}, "all_impossible": false}, ...],
     "final": {"sentence_log_likelihood": {G: x}, "posterior": {G: p},
               "all_impossible": false, "best": G,
               "viterbi": {G: {"log_probability": x, "symbols": [...]}}}}

Log-likelihoods are natural logs, entropies in bits, ``t`` counts from 1.
JSON has no infinity, so a log-likelihood of -inf (an impossible prefix,
sentence or parse) is written as ``null``; a grammar with no Viterbi parse
has ``"symbols": []``. MI = continuing_entropy_bits - expected_entropy_bits
(see `stare.belief.activity` for why the entropy given that the string continues is
the right baseline).

Bad input (grammar files, the observation file, ``--prior``, the confusion
file, the beam options) prints one ``stare parse: error: ...`` line on
stderr, nothing on stdout, and exits with status 2. Grammar warnings go to
stderr.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import warnings

from stare.belief import ActivityBelief, BeliefError, BeliefState
from stare.grammar.model import GrammarError
from stare.parsing.observations import ObservationError, read_confusion, read_observations

PROG = "stare parse"


class UsageError(ValueError):
    """A bad command-line value that argparse cannot check by itself."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("grammars", nargs="+", metavar="GRAMMAR.scfg",
                        help="activity grammar files; each is named after its file stem")
    parser.add_argument("--obs", required=True, metavar="OBS.csv",
                        help="observation file: a header of terminal names, then one row of "
                             "likelihoods per step (an all-empty row is a missing observation)")
    parser.add_argument("--prior", action="append", default=[], metavar="NAME=P",
                        help="prior probability of a grammar; give one for every grammar or "
                             "none (uniform). Repeatable")
    parser.add_argument("--confusion", metavar="C.csv",
                        help="detector confusion matrix: header = the terminals, row r column q "
                             "= P(report r | true q), columns summing to 1")
    parser.add_argument("--prune", type=float, default=1e-12, metavar="X",
                        help="parser beam: drop states below X times the best (default 1e-12; "
                             "0 parses exactly)")
    parser.add_argument("--max-states", type=int, default=None, metavar="N",
                        help="keep at most N states per parser column")
    parser.add_argument("--group-prune", type=float, default=0.0, metavar="X",
                        help="parser beam: also drop states below X times the best of their own "
                             "dotted rule (default 0: off; docs/parser.md)")
    parser.add_argument("--merge-origins", action="store_true",
                        help="merge the origins of a dotted rule whose futures are proportional "
                             "(exact; pays on long inputs of thousands of steps, slower on "
                             "short ones; default off; docs/parser.md)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object instead of the table")


def run(args: argparse.Namespace) -> int:
    """Parse an observation file with activity grammars and print beliefs per step."""
    try:
        report = _compute(args)
    except (GrammarError, ObservationError, BeliefError, UsageError) as error:
        message = " ".join(str(error).split())
        print(f"{PROG}: error: {message}", file=sys.stderr)
        return 2
    text = json.dumps(_to_json(report), allow_nan=False) if args.json else _table(report)
    sys.stdout.write(text + "\n")
    return 0


# ------------------------------------------------------------- computation


def _load_grammars(paths):
    from stare.grammar.reader import load_grammar

    grammars = []
    for path in paths:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            grammars.append(load_grammar(path))
        for w in caught:
            text = " ".join(str(w.message).split())
            print(f"{PROG}: warning: {text}", file=sys.stderr)
    return grammars


def _priors(items: list[str]) -> dict[str, float] | None:
    if not items:
        return None
    priors: dict[str, float] = {}
    for item in items:
        name, sep, value = item.partition("=")
        name, value = name.strip(), value.strip()
        if not sep or not name or not value:
            raise UsageError(f"--prior {item!r}: expected NAME=P, e.g. --prior delivery=0.5")
        if name in priors:
            raise UsageError(f"--prior {item!r}: the prior of {name!r} is given twice")
        try:
            priors[name] = float(value)
        except ValueError:
            raise UsageError(f"--prior {item!r}: {value!r} is not a number") from None
    return priors


def _compute(args: argparse.Namespace) -> dict:
    grammars = _load_grammars(args.grammars)
    obs = read_observations(args.obs, grammars=grammars)
    priors = _priors(args.prior)
    confusion = read_confusion(args.confusion, obs.terminals) if args.confusion else None
    belief = ActivityBelief(grammars, obs.terminals, priors=priors, confusion=confusion,
                            prune=args.prune, max_states=args.max_states,
                            group_prune=args.group_prune, merge_origins=args.merge_origins)
    steps = [belief.step(lik) for lik in obs.steps()]
    return {"terminals": obs.terminals, "grammars": belief.grammar_names,
            "steps": steps, "final": belief.final()}


# ------------------------------------------------------------------ output


def _num(x: float) -> float | None:
    """A JSON-safe float: -inf (and any other non-finite value) becomes null."""
    x = float(x)
    return x if math.isfinite(x) else None


def _step_json(s: BeliefState) -> dict:
    return {
        "t": s.t,
        "observed": s.observed,
        "prefix_log_likelihood": {g: _num(x) for g, x in s.prefix_log_likelihood.items()},
        "posterior": {g: _num(p) for g, p in s.posterior_by_name.items()},
        "entropy_bits": _num(s.entropy_bits),
        "continuing_entropy_bits": _num(s.continuing_entropy_bits),
        "expected_entropy_bits": _num(s.expected_entropy_bits),
        "mutual_information_bits": _num(s.mutual_information_bits),
        "next_symbol": {a: _num(p) for a, p in s.next_symbol_by_name.items()},
        "end_probability": {g: _num(p) for g, p in s.end_probability.items()},
        "all_impossible": s.all_impossible,
    }


def _to_json(report: dict) -> dict:
    final = report["final"]
    return {
        "terminals": list(report["terminals"]),
        "grammars": list(report["grammars"]),
        "steps": [_step_json(s) for s in report["steps"]],
        "final": {
            "sentence_log_likelihood": {g: _num(x)
                                        for g, x in final["sentence_log_likelihood"].items()},
            "posterior": {g: _num(p) for g, p in final["posterior"].items()},
            "all_impossible": final["all_impossible"],
            "best": final["best"],
            "viterbi": {g: {"log_probability": _num(v["log_probability"]),
                            "symbols": list(v["symbols"])}
                        for g, v in final["viterbi"].items()},
        },
    }


def _fmt(x: float, width: int, digits: int = 3) -> str:
    return f"{x:>{width}.{digits}f}" if math.isfinite(x) else f"{'-inf':>{width}}"


def _runs(symbols) -> str:
    """Run-length form of a symbol sequence: 'getout x3, open, wander x2'."""
    out: list[str] = []
    for sym in symbols:
        if out and out[-1][0] == sym:
            out[-1][1] += 1
        else:
            out.append([sym, 1])
    return ", ".join(s if n == 1 else f"{s} x{n}" for s, n in out) or "(no parse)"


def _table(report: dict) -> str:
    names = report["grammars"]
    widths = [max(len(n), 6) for n in names]
    head = (f"{'t':>5}  {'obs':<4}  "
            + "  ".join(f"{n:>{w}}" for n, w in zip(names, widths, strict=True))
            + f"  {'H':>6}  {'E[H_]':>6}  {'MI':>6}  next")
    head = head.replace("E[H_]", "E[H']")
    lines = ["posterior P(activity | observations so far); H, E[H'] and MI in bits", head]
    impossible = False
    for s in report["steps"]:
        post = "  ".join(_fmt(s.posterior_by_name[n], w) for n, w in zip(names, widths,
                                                                          strict=True))
        nxt = s.most_likely_next
        nxt = f"{nxt} ({s.next_symbol.max():.2f})" if nxt is not None else "-"
        if s.all_impossible:
            nxt += "  [all grammars impossible: prior shown]"
            impossible = True
        lines.append(
            f"{s.t:>5}  {'yes' if s.observed else 'miss':<4}  {post}  "
            f"{_fmt(s.entropy_bits, 6)}  {_fmt(s.expected_entropy_bits, 6)}  "
            f"{_fmt(s.mutual_information_bits, 6)}  {nxt}")
    final = report["final"]
    gw = max(max(len(n) for n in names), 7)
    lines += ["", "final: all observations as one whole sentence",
              f"  {'grammar':<{gw}}  {'log P(sentence)':>15}  {'posterior':>9}  "
              f"{'log P(Viterbi)':>14}  Viterbi symbols"]
    for n in names:
        v = final["viterbi"][n]
        lines.append(
            f"  {n:<{gw}}  {_fmt(final['sentence_log_likelihood'][n], 15)}  "
            f"{_fmt(final['posterior'][n], 9)}  {_fmt(v['log_probability'], 14)}  "
            f"{_runs(v['symbols'])}")
    best = final["best"]
    note = " (every grammar is impossible: by prior)" if final["all_impossible"] else ""
    lines.append(f"best: {best}{note}")
    lines.append("MI = H(activity | observations, the person goes on) - E[H'], which equals "
                 "H - E[H'] when the grammars are equally likely to end "
                 "(see stare.belief.activity)")
    if impossible:
        lines.append("note: at some steps no grammar can explain the observations so far")
    return "\n".join(lines)
