"""``stare bench loop``: a smoke test of the benchmark's plumbing (not of its speed).

One --quick run with 3 people at once (10 steps) through a real router and the four
services on loopback, once with one parser shard and once with two; only the structure
of the figures is checked.
"""

from __future__ import annotations

import io
import json

import pytest

from stare.cli.bench import load_suite
from stare.cli.main import main

CASE_KEYS = {
    "tracks", "shards", "planned_steps", "steps", "decisions", "beliefs", "steps_per_s",
    "latency_ms_p50", "latency_ms_p99", "latency_ms_max", "latency_samples", "truncated",
    "source_status", "parser_cpu_s", "parser_cpu_ms_per_step", "cpu_s", "step_timeouts",
    "seconds",
}


@pytest.fixture(scope="module")
def bench():
    return load_suite("loop")


def test_quick_structure(bench, tmp_path):
    out, progress = io.StringIO(), io.StringIO()
    path = tmp_path / "loop.json"
    report = bench.run(quick=True, tracks=[3], shards=[1, 2], json_path=path, budget=120.0,
                       out=out, progress=progress)
    assert report["suite"] == "loop" and report["quick"]
    assert report["machine"]["cpus"] >= 1
    assert [c["shards"] for c in report["cases"]] == [1, 2]
    for case in report["cases"]:
        assert set(case) == CASE_KEYS
        assert case["tracks"] == 3 and case["planned_steps"] == 10
        assert 1 <= case["steps"] <= 10 and case["beliefs"] >= case["steps"]
        if case["steps"] > 2:
            assert case["steps_per_s"] > 0
            assert 0 < case["latency_ms_p50"] <= case["latency_ms_p99"]
            assert case["latency_ms_p99"] <= case["latency_ms_max"]
    # Two shards: both parser processes did work (each owns some of the 3 tracks).
    assert set(report["cases"][1]["cpu_s"]) >= {"parser", "parser1"}
    case = report["cases"][0]
    assert json.loads(path.read_text(encoding="utf-8"))["cases"][0]["tracks"] == 3
    table = out.getvalue()
    assert "steps/s" in table and "p99 ms" in table and "parser CPU" in table
    assert "machine:" in table
    costs = report["decision_cost"][0]  # each policy's decision alone, against mmia's
    assert costs["tracks"] == 3 and costs["ratio_to_mmia"]["mmia"] == 1.0
    assert costs["median_us"]["revisit"] > 0 and "revisit µs (x mmia)" in table
    assert "3 tracks, 2 parser shard(s)" in progress.getvalue()


def test_percentile(bench):
    assert bench.percentile([], 50) is None
    assert bench.percentile([3.0, 1.0, 2.0], 50) == 2.0
    assert bench.percentile([0.0, 10.0], 99) == pytest.approx(9.9)


def test_cli_rejects_bad_options(capsys):
    assert main(["bench", "loop", "--tracks", "0"]) == 2
    assert main(["bench", "loop", "--tracks", "10,,20"]) == 2
    assert main(["bench", "loop", "--shards", "0"]) == 2
    assert main(["bench", "loop", "--case", "room"]) == 2
    assert "options of the parser benchmark" in capsys.readouterr().err
    assert main(["bench", "parser", "--steps", "5"]) == 2
    assert "options of the loop benchmark" in capsys.readouterr().err
