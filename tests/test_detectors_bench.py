"""``stare bench detector``: the plumbing of the benchmark (not its speed)."""

import json

from stare.cli.main import main


def test_quick_run_writes_figures_for_both_shipped_models(tmp_path, capsys):
    out = tmp_path / "bench.json"
    assert main(["bench", "detector", "--quick", "--json", str(out)]) == 0
    text = capsys.readouterr().out
    assert "stare bench detector:" in text and "calls/s" in text
    report = json.loads(out.read_text())
    assert [r["model"] for r in report["results"]] == ["svm", "hmm"]
    for r in report["results"]:
        assert r["calls"] > 0 and 0 < r["median_ms"] <= r["p90_ms"]
        assert r["decode_ms"] + r["features_ms"] <= r["median_ms"] * 2


def test_loop_options_are_refused(capsys):
    assert main(["bench", "detector", "--tracks", "10"]) == 2
    assert "not options of detector" in capsys.readouterr().err
