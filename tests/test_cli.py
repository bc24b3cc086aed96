"""``stare parse``: JSON and table output, and clean failures on bad input."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stare.belief import ActivityBelief
from stare.cli.main import SUBCOMMANDS, main
from stare.grammar.reader import load_grammar
from stare.parsing.observations import read_confusion, read_observations

ROOT = Path(__file__).resolve().parents[1]
VIRAT = ROOT / "pipelines" / "virat" / "grammars"
EXAMPLE = ROOT / "recordings" / "example-delivery.csv"

AB = """S -> A B [0.7] | A [0.3]
A -> A A [0.3] | a [0.6] | SKIP [0.1]
B -> B B [0.4] | b [0.5] | c [0.1]
"""
BA = """S -> B A [0.6] | B [0.4]
A -> A A [0.3] | a [0.6] | SKIP [0.1]
B -> B B [0.4] | b [0.5] | SKIP [0.1]
"""
# Only a's: impossible as soon as a row gives 'a' likelihood 0.
STRICT = "S -> a S [0.5] | a [0.5]\n"
OBS = """# test observations
a,b,c
0.9,0.2,0.1
0.7,0.3,0.2
,,
0.0,0.8,0.3
0.1,0.9,0.4
"""
CONFUSION = """a,b,c
0.7,0.2,0.1
0.2,0.6,0.3
0.1,0.2,0.6
"""


@pytest.fixture
def files(tmp_path):
    def write(name, text):
        path = tmp_path / name
        path.write_text(text)
        return str(path)

    return {
        "ab": write("ab.scfg", AB), "ba": write("ba.scfg", BA),
        "strict": write("strict.scfg", STRICT), "obs": write("obs.csv", OBS),
        "confusion": write("confusion.csv", CONFUSION), "write": write, "dir": tmp_path,
    }


def run(capsys, *argv):
    code = main(["parse", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def test_registry_and_help(capsys):
    assert "parse" in SUBCOMMANDS
    add_arguments, run_parse = SUBCOMMANDS["parse"]
    assert callable(add_arguments) and callable(run_parse)
    assert main(["parse", "--help"]) == 0
    assert "--obs" in capsys.readouterr().out
    assert main([]) == 2  # no subcommand
    assert main(["nope"]) == 2
    capsys.readouterr()


def test_json_matches_activity_belief(capsys, files):
    pytest.importorskip("stare.parsing.viterbi.search")
    code, out, err = run(capsys, files["ab"], files["ba"], files["strict"], "--obs", files["obs"],
                         "--json", "--prior", "ab=0.5", "--prior", "ba=0.3",
                         "--prior", "strict=0.2")
    assert code == 0, err
    assert err == ""
    data = json.loads(out)
    assert set(data) == {"terminals", "grammars", "steps", "final"}
    assert data["terminals"] == ["a", "b", "c"]
    assert data["grammars"] == ["ab", "ba", "strict"]

    grammars = [load_grammar(files[n]) for n in ("ab", "ba", "strict")]
    obs = read_observations(files["obs"])
    belief = ActivityBelief(grammars, obs.terminals,
                            priors={"ab": 0.5, "ba": 0.3, "strict": 0.2})
    assert [s["t"] for s in data["steps"]] == [1, 2, 3, 4, 5]
    for row, step in zip(obs.steps(), data["steps"], strict=True):
        s = belief.step(row)
        assert step["observed"] is s.observed
        assert step["posterior"] == pytest.approx(s.posterior_by_name, abs=1e-15)
        for g, x in s.prefix_log_likelihood.items():
            assert step["prefix_log_likelihood"][g] == (x if math.isfinite(x) else None)
        for key in ("entropy_bits", "continuing_entropy_bits", "expected_entropy_bits",
                    "mutual_information_bits"):
            assert step[key] == pytest.approx(getattr(s, key), abs=1e-15)
        assert step["next_symbol"] == pytest.approx(s.next_symbol_by_name, abs=1e-15)
        assert step["end_probability"] == pytest.approx(s.end_probability, abs=1e-15)
        assert step["all_impossible"] is False
    assert data["steps"][2]["observed"] is False
    # 'strict' became impossible at t = 4: -inf is written as null.
    assert data["steps"][3]["prefix_log_likelihood"]["strict"] is None
    assert data["steps"][3]["posterior"]["strict"] == 0.0

    final = belief.final()
    f = data["final"]
    assert set(f) == {"sentence_log_likelihood", "posterior", "all_impossible", "best",
                      "viterbi"}
    assert f["sentence_log_likelihood"]["strict"] is None
    assert f["sentence_log_likelihood"]["ab"] == pytest.approx(
        final["sentence_log_likelihood"]["ab"])
    assert f["posterior"] == pytest.approx(final["posterior"])
    assert f["best"] == final["best"]
    assert f["viterbi"]["strict"] == {"log_probability": None, "symbols": []}
    for g in ("ab", "ba"):
        assert f["viterbi"][g]["log_probability"] == pytest.approx(
            final["viterbi"][g]["log_probability"])
        assert f["viterbi"][g]["symbols"] == list(final["viterbi"][g]["symbols"])
        assert len(f["viterbi"][g]["symbols"]) == 5


def test_json_with_confusion_and_beam(capsys, files):
    pytest.importorskip("stare.parsing.viterbi.search")
    code, out, err = run(capsys, files["ab"], files["ba"], "--obs", files["obs"], "--json",
                         "--confusion", files["confusion"], "--prune", "0", "--max-states", "50",
                         "--group-prune", "1e-3", "--merge-origins")
    assert code == 0, err
    data = json.loads(out)
    obs = read_observations(files["obs"])
    belief = ActivityBelief([load_grammar(files["ab"]), load_grammar(files["ba"])],
                            obs.terminals, confusion=read_confusion(files["confusion"],
                                                                    obs.terminals),
                            prune=0.0, max_states=50, group_prune=1e-3,
                            merge_origins=True)
    assert all(p.merge_origins for p in belief.parsers)
    for row, step in zip(obs.steps(), data["steps"], strict=True):
        s = belief.step(row)
        assert step["mutual_information_bits"] == pytest.approx(s.mutual_information_bits)
        assert step["next_symbol"] == pytest.approx(s.next_symbol_by_name)


def test_table(capsys, files):
    pytest.importorskip("stare.parsing.viterbi.search")
    code, out, err = run(capsys, files["ab"], files["ba"], files["strict"], "--obs", files["obs"])
    assert code == 0, err
    lines = out.splitlines()
    header = next(line for line in lines if line.lstrip().startswith("t "))
    for word in ("obs", "ab", "ba", "strict", "H", "E[H']", "MI", "next"):
        assert word in header.split()
    rows = [line for line in lines if line[:5].strip().isdigit()]
    assert len(rows) == 5
    assert rows[2].split()[1] == "miss"
    best = json_best(capsys, files)
    assert f"best: {best}" in out
    assert "final" in out and "-inf" in out  # the impossible grammar's sentence likelihood


def json_best(capsys, files):
    main(["parse", files["ab"], files["ba"], files["strict"], "--obs", files["obs"], "--json"])
    return json.loads(capsys.readouterr().out)["final"]["best"]


def test_grammar_warnings_go_to_stderr(capsys, files):
    pytest.importorskip("stare.parsing.viterbi.search")
    unreachable = files["write"]("extra.scfg", AB + "Z -> a [1.0]\n")
    code, out, err = run(capsys, unreachable, files["ba"], "--obs", files["obs"], "--json")
    assert code == 0
    json.loads(out)
    assert "stare parse: warning:" in err and "Z" in err


def _bad(files, case):
    write = files["write"]
    obs, ab, ba = files["obs"], files["ab"], files["ba"]
    sub = files["dir"] / "other"
    sub.mkdir(exist_ok=True)
    (sub / "ab.scfg").write_text(BA)
    return {
        "missing grammar file": [str(files["dir"] / "nope.scfg"), "--obs", obs],
        "grammar syntax": [write("broken.scfg", "S -> a [0.5\n"), "--obs", obs],
        "grammar sums": [write("sums.scfg", "S -> a [0.5]\n"), "--obs", obs],
        "duplicate grammar name": [ab, str(sub / "ab.scfg"), "--obs", obs],
        "missing obs file": [ab, "--obs", str(files["dir"] / "nope.csv")],
        "obs not a number": [ab, "--obs", write("o1.csv", "a,b,c\n0.1,x,0.3\n")],
        "obs negative": [ab, "--obs", write("o2.csv", "a,b,c\n0.1,-2,0.3\n")],
        "obs columns": [ab, "--obs", write("o3.csv", "a,b,c\n0.1,0.3\n")],
        "obs partly empty": [ab, "--obs", write("o4.csv", "a,b,c\n0.1,,0.3\n")],
        "obs no rows": [ab, "--obs", write("o5.csv", "a,b,c\n")],
        "obs lacks a terminal": [ab, "--obs", write("o6.csv", "a,b\n0.1,0.3\n")],
        "obs bad header": [ab, "--obs", write("o7.csv", "a,b,b\n0.1,0.3,1\n")],
        "prior without =": [ab, ba, "--obs", obs, "--prior", "ab"],
        "prior not a number": [ab, ba, "--obs", obs, "--prior", "ab=x", "--prior", "ba=0.5"],
        "prior unknown grammar": [ab, ba, "--obs", obs, "--prior", "ab=0.5", "--prior", "zz=0.5"],
        "prior missing grammar": [ab, ba, "--obs", obs, "--prior", "ab=1"],
        "prior sum": [ab, ba, "--obs", obs, "--prior", "ab=0.5", "--prior", "ba=0.6"],
        "prior twice": [ab, ba, "--obs", obs, "--prior", "ab=0.5", "--prior", "ab=0.5"],
        "prior zero": [ab, ba, "--obs", obs, "--prior", "ab=0", "--prior", "ba=1"],
        "confusion sums": [ab, "--obs", obs, "--confusion",
                           write("c1.csv", "a,b,c\n1,0,0\n0,1,0\n0,0,0.5\n")],
        "confusion not square": [ab, "--obs", obs, "--confusion",
                                 write("c2.csv", "a,b,c\n1,0,0\n0,1,0\n")],
        "confusion header": [ab, "--obs", obs, "--confusion",
                             write("c3.csv", "a,b\n1,0\n0,1\n")],
        "confusion missing file": [ab, "--obs", obs, "--confusion", str(sub / "none.csv")],
        "prune out of range": [ab, "--obs", obs, "--prune", "2"],
        "prune nan": [ab, "--obs", obs, "--prune", "nan"],
        "max states": [ab, "--obs", obs, "--max-states", "0"],
        "group prune": [ab, "--obs", obs, "--group-prune", "1"],
    }[case]


BAD_CASES = [
    "missing grammar file", "grammar syntax", "grammar sums", "duplicate grammar name",
    "missing obs file", "obs not a number", "obs negative", "obs columns", "obs partly empty",
    "obs no rows", "obs lacks a terminal", "obs bad header", "prior without =",
    "prior not a number", "prior unknown grammar", "prior missing grammar", "prior sum",
    "prior twice", "prior zero", "confusion sums", "confusion not square", "confusion header",
    "confusion missing file", "prune out of range", "prune nan", "max states",
    "group prune",
]


@pytest.mark.parametrize("case", BAD_CASES)
def test_bad_input_exits_2_with_one_line(capsys, files, case):
    for extra in ([], ["--json"]):
        code, out, err = run(capsys, *_bad(files, case), *extra)
        assert code == 2
        assert out == ""
        lines = err.splitlines()
        assert len(lines) == 1, err
        assert lines[0].startswith("stare parse: error: ")
        assert "Traceback" not in err


def test_bad_input_messages_say_where(capsys, files):
    _, _, err = run(capsys, *_bad(files, "obs not a number"))
    assert "o1.csv:2: column 'b': 'x' is not a number" in err
    _, _, err = run(capsys, *_bad(files, "obs lacks a terminal"))
    assert "terminal 'c' of grammar 'ab'" in err
    _, _, err = run(capsys, *_bad(files, "prior unknown grammar"))
    assert "'zz'" in err
    _, _, err = run(capsys, *_bad(files, "confusion sums"))
    assert "c1.csv:1: column 'c'" in err


def test_usage_errors_exit_2(capsys, files):
    assert main(["parse", files["ab"]]) == 2  # no --obs
    assert main(["parse", "--obs", files["obs"]]) == 2  # no grammar
    assert main(["parse", files["ab"], "--obs", files["obs"], "--max-states", "x"]) == 2
    out, err = capsys.readouterr()
    assert out == "" and "--obs" in err


def test_python_dash_m(files):
    pytest.importorskip("stare.parsing.viterbi.search")
    done = subprocess.run([sys.executable, "-m", "stare", "parse", files["ab"], files["ba"],
                           "--obs", files["obs"], "--json"],
                          capture_output=True, text=True, timeout=120, check=False)
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["grammars"] == ["ab", "ba"]


def test_shipped_example_is_a_delivery():
    names = ("delivery", "collection", "other")
    paths = [VIRAT / f"{n}.scfg" for n in names]
    if not all(p.exists() for p in paths):
        pytest.skip("the VIRAT grammars are not there yet")
    pytest.importorskip("stare.parsing.viterbi.search")
    exe = Path(sys.executable).with_name("stare")
    if not exe.exists():
        pytest.skip("the stare console script is not installed next to this Python")
    done = subprocess.run([str(exe), "parse", *map(str, paths), "--obs", str(EXAMPLE), "--json"],
                          capture_output=True, text=True, timeout=300, check=False, cwd=ROOT)
    assert done.returncode == 0, done.stderr
    data = json.loads(done.stdout)
    assert data["grammars"] == list(names)
    assert len(data["steps"]) == 40
    assert data["final"]["best"] == "delivery"
    assert data["final"]["posterior"]["delivery"] > 0.9
    assert data["steps"][-1]["posterior"]["delivery"] > 0.9
    # The unload steps are where the activities separate.
    mi = np.array([s["mutual_information_bits"] for s in data["steps"]])
    assert (mi >= 0).all() and mi[:20].max() > mi[-5:].max()
    assert "unload" in data["final"]["viterbi"]["delivery"]["symbols"]


def test_replay_help_lists_the_replay_settings_without_a_file(capsys):
    from stare.cli.main import main as stare_main

    assert stare_main(["replay", "--help"]) == 0
    out = capsys.readouterr().out
    assert "--lockstep" in out and "--speed" in out and "--wait-for" in out
