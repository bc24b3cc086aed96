"""``stare bench parser``: a smoke test of the benchmark's plumbing (not of its speed)."""

from __future__ import annotations

import io
import json

import pytest

from stare.cli.bench import load_suite
from stare.cli.main import SUBCOMMANDS, main

CASE_KEYS = {
    "case", "grammar", "steps", "planned_steps", "truncated", "prune", "max_states", "repeats",
    "us_per_step", "us_per_step_runs", "us_median_step", "start_window", "us_start",
    "end_window", "us_end", "end_over_start", "states", "live_origins", "peak_mb",
    "memory_steps", "seconds",
}


@pytest.fixture(scope="module")
def bench():
    return load_suite("parser")


def test_room_quick_structure(bench):
    out, progress = io.StringIO(), io.StringIO()
    report = bench.run(quick=True, cases=["room"], out=out, progress=progress)
    assert report["suite"] == "parser" and report["quick"] and report["repeat"] == 1
    names = [r["case"] for r in report["cases"]]
    assert names and all(name.startswith("room/") for name in names)
    for r in report["cases"]:
        assert set(r) == CASE_KEYS
        assert r["steps"] == r["planned_steps"] == 201 and not r["truncated"]
        assert r["repeats"] == 1 and len(r["us_per_step_runs"]) == 1
        assert r["us_per_step"] > 0 and r["us_start"] > 0 and r["us_end"] > 0
        assert r["peak_mb"] > 0 and r["memory_steps"] == 201
        assert r["states"] >= 1
        assert 1 <= r["start_window"][0] <= r["start_window"][1] <= 201
        assert r["end_window"][1] == 201
    assert report["growth"] == []
    assert "references" not in report  # no C++ figures from another day to compare with
    table = out.getvalue()
    assert "µs/step" in table and "peak MB" in table
    assert "python -m benchmarks.cpp_reference" in table  # where the same-run ratio is
    assert all(name in table for name in names)
    assert "room/prune" in progress.getvalue()


def test_case_filter(bench):
    names = [c.name for c in bench.select_cases(bench.define_cases(quick=True), ["ss/a200"])]
    assert names == ["ss/a200/exact", "ss/a200/prune"]
    with pytest.raises(ValueError, match="no benchmark case matches"):
        bench.run(quick=True, cases=["nope"], out=io.StringIO(), progress=io.StringIO())


def test_delivery_input():
    from benchmarks import parser_cases as cases

    symbols = cases.script_symbols(cases.DELIVERY_SCRIPT, 1000)
    assert len(symbols) == 1000
    assert symbols[0] == "wander" and symbols[-1] == "getin"
    assert symbols.count("unload") == 250  # 3 / 12 of the input
    lik = cases.delivery_input(1000)
    assert lik.shape == (1000, len(cases.VIRAT_ALPHABET))
    assert lik.min() >= 0.01 and lik.max() <= 1.0


def test_cli(tmp_path, capsys):
    assert "bench" in SUBCOMMANDS
    out = tmp_path / "bench.json"
    assert main(["bench", "parser", "--quick", "--case", "room/prune", "--json", str(out)]) == 0
    assert "room/prune" in capsys.readouterr().out
    report = json.loads(out.read_text(encoding="utf-8"))
    assert [r["case"] for r in report["cases"]] == ["room/prune"]
    assert main(["bench", "parser", "--case", "nope"]) == 2
    assert "stare bench: error: no benchmark case matches" in capsys.readouterr().err
    assert main(["bench", "parser", "--repeat", "0"]) == 2
    assert main(["bench", "nope"]) == 2
    capsys.readouterr()


def test_size_case_plumbing(bench):
    """One grammar-size case in a fresh process: the figures are there and add up."""
    out = io.StringIO()
    report = bench.run(quick=True, cases=["size/unit-chain-800"], out=out,
                       progress=io.StringIO())
    assert report["cases"] == [] and [r["case"] for r in report["sizes"]] == [
        "size/unit-chain-800"]
    row = report["sizes"][0]
    assert row["nonterminals"] == 801 and row["rules"] == 1601 and row["repeats"] == 1
    parts = row["load_s"] + row["compile_s"] + row["parse_s"] + row["viterbi_s"]
    assert row["total_s"] == pytest.approx(parts)
    assert row["peak_rss_mb"] >= row["base_rss_mb"] > 0
    assert row["prefix_log_likelihood"] < 0 and row["viterbi_log_probability"] < 0
    assert isinstance(row["ok"], bool)
    assert "size/unit-chain-800" in out.getvalue() and "peak MB" in out.getvalue()
    with pytest.raises(ValueError, match="the size cases are"):
        bench.run(quick=True, cases=["size/nope"], out=io.StringIO(), progress=io.StringIO())


def test_long_case_plumbing(bench):
    """The right-recursion case in a fresh process: exact against its closed form, and
    the long and memory cases run only when named."""
    out = io.StringIO()
    report = bench.run(quick=True, cases=["long/rr-10k"], out=out, progress=io.StringIO())
    assert report["cases"] == [] and report["sizes"] == []
    (row,) = report["long"]
    assert row["case"] == "long/rr-10k" and row["steps"] == 2000
    assert row["max_rel_err"] <= 1e-9 and row["live_origins"] < 200
    assert row["ratio"] == pytest.approx(row["us_end"] / row["us_start"])
    assert "long/rr-10k: 2,000 steps" in out.getvalue()
    assert bench.parser_long.select(None) == []
    assert "memory/rr" in bench.parser_long.select(["memory"])
    with pytest.raises(ValueError, match="the long cases are"):
        bench.run(quick=True, cases=["memory/nope"], out=io.StringIO(), progress=io.StringIO())


def test_beam_case_plumbing(bench):
    """The beam table: each setting against the reference on a short input (tiny settings)."""
    from benchmarks import beam_error
    from benchmarks.parser_cases import VIRAT_ALPHABET, delivery_input, virat_grammar

    settings = [("ref", 0.0, None), ("wide", 1e-12, None), ("one", 1e-3, 1),
                ("group", 1e-12, None, 0.5)]
    grammars = {"delivery": virat_grammar("delivery"), "other": virat_grammar("other")}
    rows = beam_error.measure("beam-1k", grammars, VIRAT_ALPHABET, delivery_input(16), 60.0,
                              lambda _: None, settings=settings)
    assert [r["setting"] for r in rows] == ["ref", "wide", "one", "group"]
    assert rows[3]["peak_states"] <= rows[1]["peak_states"]
    assert rows[0]["max_posterior_error"] == 0 and rows[0]["same_best"]
    assert all(r["steps"] == 16 and r["us_end"] > 0 for r in rows)
    # A beam of one origin per dotted rule loses mass: its error shows.
    assert rows[2]["max_loglik_error"] > rows[1]["max_loglik_error"] >= 0
    lines = beam_error.format_rows(rows)
    assert any(line.startswith("beam-1k  one") for line in lines)
    with pytest.raises(ValueError, match="the beam cases are"):
        bench.run(quick=True, cases=["beam-2k"], out=io.StringIO(), progress=io.StringIO())
