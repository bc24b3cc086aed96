"""`stare induce`: demonstrations in, a .scfg that the reader and `stare parse` take out."""

import numpy as np

from stare.cli.main import main
from stare.grammar.reader import load_grammar
from stare.parsing.observations import format_observations, simulate_observations


def _demos(tmp_path, ns=(1, 2, 3, 2)):
    rng = np.random.default_rng(1)
    for i, n in enumerate(ns):
        obs = simulate_observations(list("a" * n + "b" + "c" * n), ("a", "b", "c", "d"), rng)
        (tmp_path / f"d{i}.csv").write_text(format_observations(obs))
    return tmp_path


def test_induce_writes_a_grammar_that_parses(tmp_path, capsys):
    (tmp_path / "demos").mkdir()
    demos = _demos(tmp_path / "demos")
    out = tmp_path / "abc.scfg"
    assert main(["induce", str(demos), "--out", str(out), "--no-progress"]) == 0
    text = out.read_text()
    assert "-log P(M) =" in text and "-log P(D|M) =" in text
    grammar = load_grammar(out)
    assert {r.rhs for r in grammar.rules} == {("a", "S", "c"), ("a", "b", "c")}
    capsys.readouterr()
    assert main(["parse", str(out), "--obs", str(demos / "d2.csv")]) == 0
    assert "a x3, b, c x3" in capsys.readouterr().out


def test_base_method_and_virat_clips(tmp_path, capsys):
    out = tmp_path / "virat.scfg"
    assert main(["induce", "--virat", "recordings/synthetic", "--collapse-runs",
                 "--activity", "delivery", "--method", "base", "--out", str(out)]) == 0
    text = out.read_text()
    assert "(base method, whole-sequence settings) from 6 demonstration(s)" in text
    assert "max_length 4, substitutes 8" in text and "data term whole-sequence" in text
    load_grammar(out)
    assert main(["induce", "--virat", "recordings/synthetic", "--collapse-runs",
                 "--activity", "delivery", "--settings", "thesis", "--substitutes",
                 "6", "--out", str(out)]) == 0
    text = out.read_text()
    assert "(proposed method, thesis settings)" in text
    assert "max_length 5, substitutes 6" in text and "data term scaled" in text
    assert main(["induce", "--virat", "recordings/synthetic", "--collapse-runs",
                 "--action-blocks", "--activity", "delivery", "--out", str(out)]) == 0
    blocked = load_grammar(out)
    assert "UNLOAD" in blocked.nonterminals and "SKIP" in {
        s for r in blocked.rules_for("UNLOAD") for s in r.rhs}
    assert main(["induce", "--virat", "recordings/synthetic", "--action-blocks",
                 "--out", str(out)]) == 2
    assert "--action-blocks needs --collapse-runs" in capsys.readouterr().err


def test_bad_input_names_the_file_and_line(tmp_path, capsys):
    _demos(tmp_path)
    bad = tmp_path / "d1.csv"
    lines = bad.read_text().splitlines()
    lines[2] = "0.5,x,0.1,0.1"
    bad.write_text("\n".join(lines) + "\n")
    assert main(["induce", str(tmp_path), "--out", str(tmp_path / "g.scfg")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:3: column 'b'" in err and "not a number" in err
    assert main(["induce", "--out", str(tmp_path / "g.scfg")]) == 2
    assert "either observation files" in capsys.readouterr().err
    assert main(["induce", str(tmp_path / "none"), "--out", str(tmp_path / "g.scfg")]) == 2
    assert "cannot read the file" in capsys.readouterr().err
    assert not (tmp_path / "g.scfg").exists()
