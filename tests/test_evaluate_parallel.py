"""Evaluation runs across processes (`stare.evaluation.parallel`): the same report as serial.

Tiny inputs (two short clips, the shipped grammars with a small beam), so each test takes
seconds; the runs' speed is the benchmark's business, not a test's.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stare.cli.main import main
from stare.evaluation.annotations import evaluate, run_clip
from stare.evaluation.parallel import check_jobs, describe, run_units
from stare.synth.annotations import make_annotation_set

ROOT = Path(__file__).resolve().parents[1]
GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"


@pytest.fixture(scope="module")
def two_clips(tmp_path_factory):
    out = tmp_path_factory.mktemp("two")
    make_annotation_set(out, 2, people_at_once=3, seconds=8, seed=4)
    return out


def test_processes_give_the_serial_report(two_clips):
    kwargs = dict(policies=("mmia", "random", "round-robin"), seeds=2, max_states=8,
                  observation="report", progress=False)
    serial = evaluate(two_clips, GRAMMARS, jobs=1, **kwargs)
    parallel = evaluate(two_clips, GRAMMARS, jobs=3, **kwargs)
    assert json.dumps(parallel, sort_keys=True) == json.dumps(serial, sort_keys=True)
    # Not a vacuous equality: the runs differ from one another.
    per_seed = serial["policies"]["random"]["per_seed"]
    assert per_seed[0]["tracks"] != per_seed[1]["tracks"]


def test_results_come_back_in_the_order_of_the_units(two_clips):
    from stare.loop.inputs import load_clips, load_grammars

    clips, compiled = load_clips(two_clips), load_grammars(GRAMMARS)
    units = [("random", 1, 1), ("random", 0, 0), ("random", 1, 0)]
    options = dict(max_states=8)
    alone = [run_units(run_clip, [u], clips, compiled, options)[0] for u in units]
    together = run_units(run_clip, units, clips, compiled, options, jobs=2, sizes=[5, 50])

    def untimed(results):  # the decisions' wall-clock time is the one thing that varies
        return [(tracks, {k: v for k, v in counts.items() if k != "decide_ns"})
                for tracks, counts in results]

    assert untimed(together) == untimed(alone)
    assert all(counts["decisions"] == counts["steps"] for _, counts in together)


def test_the_cli_says_the_work_the_processes_and_the_decision_cost(two_clips, tmp_path, capsys):
    code = main(["eval", "--annotations", str(two_clips), "--grammars", str(GRAMMARS),
                 "--policies", "random", "--seeds", "2", "--max-states", "8", "--jobs", "2",
                 "--out", str(tmp_path / "out")])
    assert code == 0
    captured = capsys.readouterr()
    assert "stare eval: 4 run(s)" in captured.err and "on 2 processes" in captured.err
    assert "decision cost, CPU µs per step (not in report.json): random " in captured.out


def test_bad_jobs_are_refused(two_clips, tmp_path, capsys):
    with pytest.raises(ValueError, match="jobs must be a positive number"):
        check_jobs(0)
    assert check_jobs(None) >= 1
    assert describe(1, 10, 4) == "stare eval: 1 run(s), 10 steps in all, on 1 process"
    code = main(["eval", "--annotations", str(two_clips), "--grammars", str(GRAMMARS),
                 "--jobs", "2", "--via-zenoh", "--out", str(tmp_path / "o")])
    assert code == 2
    assert "--jobs is an option of the in-process" in capsys.readouterr().err
