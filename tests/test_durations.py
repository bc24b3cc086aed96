"""Learnt action durations: run counting, the model, the rewritten grammars, the CLI."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stare.belief import ActivityBelief
from stare.grammar.compiled import CompiledGrammar, find_geometric_blocks
from stare.grammar.durations import (
    DurationError,
    DurationModel,
    fit_durations,
    grammar_text,
    run_lengths,
    with_durations,
)
from stare.grammar.reader import load_grammar, parse_grammar
from stare.synth.annotations import make_annotation_set
from stare.virat import load_clip

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "pipelines" / "virat" / "grammars"
LEARNT = ROOT / "pipelines" / "virat" / "grammars-durations"


def test_model_counts_smooths_and_keeps_a_geometric_tail():
    model = DurationModel.fit([3, 3, 4, 20, 30], max_steps=4, smoothing=0.5)
    total = 5 + 0.5 * 5
    assert model.pmf == pytest.approx([0.5 / total, 0.5 / total, 2.5 / total, 1.5 / total])
    assert model.tail == pytest.approx(2.5 / total)
    assert model.tail_mean == pytest.approx((16 + 26) / 2)
    assert math.fsum(model.pmf) + model.tail == pytest.approx(1.0)
    stops = model.stop_probabilities()
    alive = 1.0
    for d, p in enumerate(model.pmf):  # hazards rebuild the pmf
        assert stops[d] * alive == pytest.approx(p)
        alive *= 1 - stops[d]
    assert alive == pytest.approx(model.tail) and stops[-1] == pytest.approx(1 / 21)
    assert model.mean() == pytest.approx(
        sum((d + 1) * p for d, p in enumerate(model.pmf)) + model.tail * (4 + 21))
    for bad in ({"max_steps": 0}, {"smoothing": 0.0}, {"smoothing": float("nan")}):
        with pytest.raises(DurationError):
            DurationModel.fit([3], **bad)
    with pytest.raises(DurationError, match="integers >= 1"):
        DurationModel.fit([0, 2])


def test_chain_gives_the_learnt_length_distribution():
    # A one-terminal grammar S -> A, A a geometric block with SKIP: after the rewrite the
    # probability that a run of 'a' is exactly d long (then the string ends) is P(D = d).
    grammar = parse_grammar("S -> A [1]\nA -> a A [0.72] | SKIP A [0.08] | a [0.18] | "
                            "SKIP [0.02]\n", "g")
    model = DurationModel.fit([2, 3, 3, 7], max_steps=4)
    rewritten, blocks = with_durations(grammar, {"a": model})
    assert blocks == ["A"]
    text = grammar_text(rewritten, ["test"])
    again = parse_grammar(text, "g")  # the written text reads back
    assert {r.lhs for r in again.rules} == {"S", "A", "A_2", "A_3", "A_4", "A_T"}
    assert "A_T" in find_geometric_blocks(again)  # the tail is parsed in closed form
    compiled = CompiledGrammar(again, ("a",))
    for d in range(1, 8):
        belief = ActivityBelief([compiled], ("a",))
        for _ in range(d):
            belief.step([1.0])
        got = math.exp(belief.final(viterbi=False)["sentence_log_likelihood"]["g"])
        want = model.pmf[d - 1] if d <= 4 else model.tail * (1 / model.tail_mean) * (
            1 - 1 / model.tail_mean) ** (d - 5)
        assert got == pytest.approx(want, rel=1e-9), d


def test_run_lengths_leave_out_censored_runs(tmp_path):
    made = make_annotation_set(tmp_path, 1, people_at_once=4, seconds=60, seed=3)
    clip = load_clip(made[0].prefix)
    found = run_lengths([clip], 15)
    last = (clip.n_frames - 1) // 15
    expected: dict[str, list[int]] = {}
    for track_id in clip.person_tracks():
        steps = clip.symbols(track_id, 15)
        order = sorted(steps)
        start = order[0]
        for a, b in zip(order, [*order[1:], None], strict=True):
            if b is None or steps[b] != steps[a] or b != a + 1:
                if start != 0 and a < last:
                    expected.setdefault(steps[a], []).append(a - start + 1)
                start = b
    assert {k: sorted(v) for k, v in found.items()} == {k: sorted(v) for k, v in
                                                        expected.items()}
    assert set(found) >= {"wander", "getout", "getin"}
    models = fit_durations([clip], 15, min_runs=1)
    assert set(models) == set(found)
    assert fit_durations([clip], 15, min_runs=10_000) == {}


def test_with_durations_refuses_a_name_clash():
    grammar = parse_grammar("S -> A A_2 [1]\nA -> a A [0.5] | a [0.5]\nA_2 -> a [1]\n", "g")
    with pytest.raises(DurationError, match="already has a nonterminal A_2"):
        with_durations(grammar, {"a": DurationModel.fit([2, 3], max_steps=3)})


def test_learnt_grammars_keep_the_structure_and_read_back():
    for path in sorted(SHIPPED.glob("*.scfg")):
        plain, learnt = load_grammar(path), load_grammar(LEARNT / path.name)
        blocks = find_geometric_blocks(plain)
        untouched = [r for r in plain.rules if r.lhs not in blocks]
        assert [(r.lhs, r.rhs, r.prob) for r in learnt.rules if r.lhs in
                {u.lhs for u in untouched}] == [(r.lhs, r.rhs, r.prob) for r in untouched]
        assert all(f"{b}_T" in learnt.nonterminals for b in blocks)


def test_make_grammars_output_is_current(tmp_path):
    """The shipped grammars-durations are what `make grammars` writes (rerun it)."""
    train = tmp_path / "train"
    run = [sys.executable, "-m", "stare"]
    subprocess.run([*run, "synth", "--annotations-only", "--out", str(train), "--clips", "4",
                    "--seconds", "300", "--seed", "5", "--loiter", "0.2"], cwd=ROOT,
                   check=True, capture_output=True)
    out = tmp_path / "g"
    done = subprocess.run([*run, "fit-durations", "--annotations", str(train), "--grammars",
                           "pipelines/virat/grammars", "--out", str(out),
                           "--tail-components", "2"], cwd=ROOT, capture_output=True,
                          text=True)
    assert done.returncode == 0, done.stderr
    assert "unload" in done.stdout and "wrote" in done.stdout
    for path in sorted(LEARNT.glob("*.scfg")):
        assert (out / path.name).read_text() == path.read_text(), (
            f"{path} is stale: run `make grammars`")


@pytest.mark.parametrize(("args", "message"), [
    (["--grammars", "nowhere"], "no .scfg grammar files in nowhere"),
    (["--annotations", "nowhere"], "nowhere"),
    (["--min-runs", "100000"], "no terminal has 100000 uncensored runs"),
])
def test_cli_bad_input(tmp_path, capsys, args, message):
    from stare.cli.main import main

    make_annotation_set(tmp_path / "a", 1, people_at_once=3, seconds=30, seed=1)
    base = {"--annotations": str(tmp_path / "a"), "--grammars": str(SHIPPED),
            "--out": str(tmp_path / "o")}
    for flag, value in zip(args[::2], args[1::2], strict=True):
        base[flag] = value
    argv = ["fit-durations"] + [x for kv in base.items() for x in kv]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("stare fit-durations: error: ") and message in err
    assert not (tmp_path / "o").exists()


def test_learnt_grammars_parse_a_noisy_delivery():
    # A delivery with typical lengths is recognised by the learnt grammars.
    alphabet = ("load", "unload", "open", "close", "getin", "getout", "wander")
    compiled = [CompiledGrammar(load_grammar(p), alphabet) for p in sorted(LEARNT.glob("*"))]
    belief = ActivityBelief(compiled, alphabet)
    for symbol, n in (("getout", 6), ("open", 5), ("unload", 6), ("close", 6), ("getin", 7)):
        for _ in range(n):
            lik = np.full(len(alphabet), 0.15)
            lik[alphabet.index(symbol)] = 0.85
            belief.step(lik)
    assert belief.final(viterbi=False)["best"] == "delivery"


def test_synth_annotations_only_is_the_annotation_generator(tmp_path):
    from stare.cli.main import main

    assert main(["synth", "--annotations-only", "--out", str(tmp_path / "cli"), "--clips", "2",
                 "--seconds", "30", "--seed", "4", "--people", "3", "--walkers", "1"]) == 0
    made = make_annotation_set(tmp_path / "api", 2, people_at_once=4, seconds=30, seed=4)
    for clip in made:
        for kind in ("objects", "events", "mapping"):
            name = f"{clip.name}.viratdata.{kind}.txt"
            assert (tmp_path / "cli" / name).read_bytes() == (tmp_path / "api" / name).read_bytes()
    assert not list((tmp_path / "cli").glob("*.mp4"))


def test_heavy_tail_is_a_two_geometric_mixture_when_the_runs_need_one():
    # Wanders that mostly end within seconds, and a few loiters of a hundred steps.
    rng = np.random.default_rng(3)
    short = (5 + rng.geometric(1 / 4, 60)).tolist()
    long = (5 + rng.geometric(1 / 120, 30)).tolist()
    model = DurationModel.fit(short + long, max_steps=4, tail_components=2)
    assert 2 < model.tail_mean < 8 and 70 < model.long_mean < 200
    assert 0.2 < model.long_weight < 0.5
    plain = DurationModel.fit(short, max_steps=4, tail_components=2)  # no loiters: one tail
    assert plain.long_weight == 0.0
    with pytest.raises(DurationError, match="tail_components must be 1 or 2"):
        DurationModel.fit(short, tail_components=3)
    # The chain gives exactly that mixture, with both components parsed in closed form.
    grammar = parse_grammar("S -> A [1]\nA -> a A [0.72] | SKIP A [0.08] | a [0.18] | "
                            "SKIP [0.02]\n", "g")
    again = parse_grammar(grammar_text(with_durations(grammar, {"a": model})[0]), "g")
    assert {"A_TS", "A_TL"} <= set(find_geometric_blocks(again))
    compiled = CompiledGrammar(again, ("a",))
    for d in (3, 6, 40):
        belief = ActivityBelief([compiled], ("a",))
        for _ in range(d):
            belief.step([1.0])
        got = math.exp(belief.final(viterbi=False)["sentence_log_likelihood"]["g"])
        if d <= 4:
            want = model.pmf[d - 1]
        else:
            want = model.tail * sum(
                w / m * (1 - 1 / m) ** (d - 5)
                for w, m in ((1 - model.long_weight, model.tail_mean),
                             (model.long_weight, model.long_mean)))
        assert got == pytest.approx(want, rel=1e-9), d
