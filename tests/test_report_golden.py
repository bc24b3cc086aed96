"""`stare eval` on the shipped synthetic clip gives the report it gave before the
restructuring of the library (tests/data/report-SYNTH_7_000-seed0.json, written by the
tree before the move with the command below), number for number.

Regenerate only for a change that is meant to alter results, and say so in its commit:

    stare eval --annotations recordings/synthetic/SYNTH_7_000 \\
        --grammars pipelines/virat/grammars-durations --seeds 1 --max-states 64 \\
        --observation report --out OUT --no-progress
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from stare.cli.main import main

ROOT = Path(__file__).resolve().parents[1]
GOLDEN = ROOT / "tests" / "data" / "report-SYNTH_7_000-seed0.json"


def _differences(want, got, where="$"):
    """Paths where ``got`` differs from ``want`` (floats within 1e-12 relative are equal)."""
    if isinstance(want, dict) and isinstance(got, dict):
        out = [f"{where}: keys {sorted(set(want) ^ set(got))}"] if set(want) != set(got) else []
        for key in sorted(set(want) & set(got)):
            out += _differences(want[key], got[key], f"{where}.{key}")
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(want) != len(got):
            return [f"{where}: {len(want)} items, got {len(got)}"]
        return [d for i, (a, b) in enumerate(zip(want, got, strict=True))
                for d in _differences(a, b, f"{where}[{i}]")]
    if isinstance(want, float) and isinstance(got, float):
        same = math.isclose(want, got, rel_tol=1e-12, abs_tol=1e-15)
        return [] if same else [f"{where}: {want!r}, got {got!r}"]
    return [] if want == got and type(want) is type(got) else [f"{where}: {want!r}, got {got!r}"]


def test_the_shipped_clip_gives_the_report_of_before_the_move(tmp_path, capsys):
    out = tmp_path / "eval"
    status = main(["eval", "--annotations", str(ROOT / "recordings/synthetic/SYNTH_7_000"),
                   "--grammars", str(ROOT / "pipelines/virat/grammars-durations"),
                   "--seeds", "1", "--max-states", "64", "--observation", "report",
                   "--out", str(out), "--no-progress"])
    assert status == 0, capsys.readouterr().err
    want = json.loads(GOLDEN.read_text())
    got = json.loads((out / "report.json").read_text())
    differences = _differences(want, got)
    assert not differences, "\n".join(differences[:20])


def test_the_comparison_sees_a_change():
    want = json.loads(GOLDEN.read_text())
    got = json.loads(GOLDEN.read_text())
    got["policies"]["mmia"]["per_seed"][0]["tracks"][0]["final_posterior"]["other"] += 1e-9
    before = want["policies"]["mmia"]["per_seed"][0]["tracks"][0]["final_posterior"]["other"]
    after = got["policies"]["mmia"]["per_seed"][0]["tracks"][0]["final_posterior"]["other"]
    assert _differences(want, got) == [
        f"$.policies.mmia.per_seed[0].tracks[0].final_posterior.other: {before!r}, got {after!r}"]
