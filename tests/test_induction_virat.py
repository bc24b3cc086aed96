"""VIRAT activity grammars learnt from generated clips: blocks, durations, read-back."""

import pytest

from stare.cli.main import main
from stare.grammar.compiled import find_geometric_blocks
from stare.grammar.durations import fit_durations, grammar_text
from stare.grammar.model import Grammar, Rule
from stare.grammar.reader import parse_grammar
from stare.induction.virat import block_name, learn_activity_grammars, with_action_blocks
from stare.loop.inputs import load_clips
from stare.synth.annotations import make_annotation_set


def test_action_blocks_have_the_runs_mean_length():
    g = Grammar("t", (Rule("S", ("getout", "wander"), 0.5), Rule("S", ("wander",), 0.5)))
    blocked = with_action_blocks(g, {"getout": 4.0, "wander": 10.0})
    assert {r.rhs for r in blocked.rules_for("S")} == {("GETOUT", "WANDER"), ("WANDER",)}
    blocks = find_geometric_blocks(blocked)
    # a geometric length of mean m goes on with probability 1 - 1/m; a tenth is SKIP
    assert blocks["GETOUT"][0] == pytest.approx(0.75)
    assert blocks["WANDER"][0] == pytest.approx(0.9)
    assert dict(blocks["GETOUT"][1]) == pytest.approx({"getout": 0.225, "SKIP": 0.025})
    with pytest.raises(ValueError, match="GETOUT"):
        with_action_blocks(Grammar("t", (Rule("S", ("GETOUT",), 1.0),
                                         Rule("GETOUT", ("getout",), 1.0))), {})


def test_learnt_grammars_read_back_with_durations(tmp_path):
    make_annotation_set(tmp_path, 1, seconds=30, seed=3)
    clips = load_clips([str(tmp_path)])
    learnt = learn_activity_grammars(clips, durations=fit_durations(clips, min_runs=2))
    assert set(learnt) == {"delivery", "collection", "other"}
    for label, item in learnt.items():
        back = parse_grammar(grammar_text(item.grammar), label, label)
        assert back.name == label and item.search.total <= item.search.naive.total
        # terminals appear only in their action's block (geometric or a duration chain)
        for rule in back.rules:
            for s in rule.rhs:
                if s.islower():
                    assert rule.lhs.startswith(block_name(s)), rule
    chained = [n for n in learnt["delivery"].grammar.nonterminals if n.endswith("_T")]
    assert chained, "the duration models replace the geometric blocks by chains"


def test_virat_grammars_experiment_on_tiny_sets(tmp_path, capsys):
    assert main(["experiment", "virat-grammars", "--shipped", str(tmp_path),
                 "--out", str(tmp_path)]) == 2
    assert "no .scfg grammars" in capsys.readouterr().err
    assert main(["experiment", "virat-grammars", "--train-clips", "1", "--test-clips", "1",
                 "--seconds", "10", "--train-seed", "3", "--jobs", "1",
                 "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    rows = {line.split()[0]: line.split()[1:] for line in out.splitlines()
            if line.split()[:1] in (["mmia"], ["all"])}
    assert set(rows) == {"mmia", "all"}
    assert all(0.0 <= float(x) <= 1.0 for row in rows.values() for x in row)
    learnt = sorted(p.name for p in (tmp_path / "virat-grammars" / "learnt").glob("*.scfg"))
    assert learnt == ["collection.scfg", "delivery.scfg", "other.scfg"]
    assert (tmp_path / "virat-grammars.png").stat().st_size
