"""The in-process evaluator and ``stare eval``: determinism, metrics, what holds on small runs.

Kept small (one short synthetic clip, one or two seeds) so the file runs in seconds; the
full comparison is a `stare eval` run (numbers in the evaluator's report, not here).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from stare.cli.main import SUBCOMMANDS, main
from stare.evaluation.annotations import evaluate
from stare.evaluation.inputs import EvaluationError
from stare.evaluation.scores import TrackResult, format_table, score_tracks
from stare.loop.inputs import InputError
from stare.loop.simdetector import detector_confusion
from stare.synth.annotations import make_annotation_set

ROOT = Path(__file__).resolve().parents[1]
GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"
VIRAT_SAMPLE = ROOT.parent / "shared" / "data" / "virat" / "VIRAT_S_000004"


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """One 20-second clip with 6 people at once."""
    out = tmp_path_factory.mktemp("tiny")
    make_annotation_set(out, 1, people_at_once=6, seconds=20, seed=2)
    return out


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    """One 60-second clip with 6 people at once (about 35 tracks)."""
    out = tmp_path_factory.mktemp("small")
    make_annotation_set(out, 1, people_at_once=6, seconds=60, seed=3)
    return out


def test_same_seed_same_report(tiny):
    kwargs = dict(policies=["mmia", "random", "round-robin"], seeds=[0], progress=False)
    a = evaluate(tiny, GRAMMARS, **kwargs)
    b = evaluate(tiny, GRAMMARS, **kwargs)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    c = evaluate(tiny, GRAMMARS, policies=["random"], seeds=[1], progress=False)
    assert c["policies"]["random"]["per_seed"][0]["tracks"] != (
        a["policies"]["random"]["per_seed"][0]["tracks"])


def test_small_synthetic_run(small):
    """What holds robustly on one short clip: `all` separates the activities, mmia beats
    mea while observing at most 1/6 of the track-steps. (Within 0.03 of `all` does not hold
    with budget 1 at this noise level: see the evaluator's report in the handoff notes.)"""
    report = evaluate(small, GRAMMARS, policies=["mmia", "mea", "all"], seeds=[0, 1],
                      progress=False)
    clip = report["clips"][0]
    assert clip["people_at_once_min"] >= 6
    p = report["policies"]
    n_at_once = clip["people_at_once_min"]
    for name in ("mmia", "mea"):
        assert p[name]["mean"]["observed_fraction"] <= 1 / n_at_once
        for seed in p[name]["per_seed"]:
            assert seed["detector_calls"] == clip["n_steps"]  # budget 1, one per step
    assert p["all"]["mean"]["observed_fraction"] == 1.0
    assert p["all"]["mean"]["macro"] >= 0.97
    assert p["mmia"]["mean"]["macro"] > p["mea"]["mean"]["macro"]
    assert p["mmia"]["mean"]["macro"] > 0.8
    assert p["all"]["mean"]["mean_steps_to_confident"] < p["mmia"]["mean"][
        "mean_steps_to_confident"]
    assert set(p["mmia"]["mean"]["auc"]) == {"collection", "delivery", "other"}
    table = format_table(report)
    assert table.splitlines()[0].split()[:2] == ["policy", "auc:collection"]
    assert "mmia" in table and "people at once 6-" in table


def test_min_mi_observes_less(tiny):
    report = evaluate(tiny, GRAMMARS, policies=["mmia"], seeds=[0], min_mi=0.1,
                      progress=False)
    entry = report["policies"]["mmia"]["mean"]
    assert entry["observed_fraction"] < 1 / 6
    assert report["settings"]["min_mi"] == 0.1


def test_phase_weight_changes_mmia_only(tiny, tmp_path, capsys):
    plain = evaluate(tiny, GRAMMARS, policies=["mmia", "random"], seeds=[0], progress=False)
    weighted = evaluate(tiny, GRAMMARS, policies=["mmia", "random"], seeds=[0],
                        phase_weight=1.0, progress=False)
    assert weighted["settings"]["phase_weight"] == 1.0
    assert plain["settings"]["phase_weight"] == 0.0
    observed = [[t["n_observed"] for t in r["policies"]["mmia"]["per_seed"][0]["tracks"]]
                for r in (plain, weighted)]
    assert observed[0] != observed[1]  # another allocation of the same budget
    assert sum(observed[0]) == sum(observed[1])
    assert plain["policies"]["random"] == weighted["policies"]["random"]
    with pytest.raises(EvaluationError):
        evaluate(tiny, GRAMMARS, policies=["mmia"], seeds=[0], phase_weight=-1, progress=False)
    assert main(["eval", "--annotations", str(tiny), "--grammars", str(GRAMMARS),
                 "--policies", "mmia", "--seeds", "1", "--out", str(tmp_path / "o"),
                 "--phase-weight", "0.1", "--via-zenoh", "--no-progress"]) == 2
    assert "--phase-weight" in capsys.readouterr().err


def test_report_observation_changes_the_beliefs_not_the_baselines_allocation(tiny):
    soft = evaluate(tiny, GRAMMARS, policies=["round-robin", "all"], seeds=[0], progress=False)
    report = evaluate(tiny, GRAMMARS, policies=["round-robin", "all"], seeds=[0],
                      observation="report", progress=False)
    assert (soft["settings"]["observation"], report["settings"]["observation"]) == (
        "soft", "report")
    for policy in ("round-robin", "all"):
        a, b = (r["policies"][policy]["per_seed"][0]["tracks"] for r in (soft, report))
        assert [t["n_observed"] for t in a] == [t["n_observed"] for t in b]
        assert [t["final_posterior"] for t in a] != [t["final_posterior"] for t in b]
    # A report is sharper evidence than the detector's raw scores: with every track
    # watched, the true activity ends more probable on average.
    def mean_true(r):
        tracks = r["policies"]["all"]["per_seed"][0]["tracks"]
        return sum(t["final_posterior"][t["activity"]] for t in tracks) / len(tracks)
    assert mean_true(report) > mean_true(soft)
    with pytest.raises(EvaluationError, match="observation 'report' needs a detector confusion"):
        evaluate(tiny, GRAMMARS, policies=["mmia"], seeds=[0], observation="report",
                 confusion="identity", progress=False)
    with pytest.raises(EvaluationError, match="observation must be one of soft, report"):
        evaluate(tiny, GRAMMARS, policies=["mmia"], seeds=[0], observation="hard",
                 progress=False)


@pytest.mark.skipif(not VIRAT_SAMPLE.with_name(VIRAT_SAMPLE.name + ".viratdata.objects.txt")
                    .exists(), reason="the shared VIRAT sample (../shared/data/virat/"
                    "VIRAT_S_000004.*) is not on this machine")
def test_virat_sample():
    # A beam keeps this fast (the exact parse of its 452-step track takes ~30 s per policy).
    report = evaluate([VIRAT_SAMPLE], GRAMMARS, policies=["all", "mmia"], seeds=[0],
                      prune=1e-6, max_states=32, progress=False)
    clip = report["clips"][0]
    assert (clip["n_tracks"], clip["people_at_once_max"]) == (4, 2)
    assert clip["activities"] == {"delivery": 1, "other": 3}
    for name in ("all", "mmia"):
        m = report["policies"][name]["mean"]
        assert m["n_tracks"] == 4
        assert m["auc"]["collection"] is None  # nobody collects: left out of macro
        assert m["macro"] == pytest.approx((m["auc"]["delivery"] + m["auc"]["other"]) / 2)
    assert report["policies"]["all"]["mean"]["observed_fraction"] == 1.0
    mmia = report["policies"]["mmia"]["per_seed"][0]
    busy_steps = 804  # steps with at least one person; budget 1 observes one of them
    assert mmia["detector_calls"] == busy_steps
    assert mmia["observed_fraction"] == pytest.approx(busy_steps / clip["track_steps"])


def _track(activity, best, post, n_steps, to_confident, confident):
    return TrackResult("c", 0, activity, post, best, n_steps, n_steps, to_confident, confident)


def test_scores_count_never_confident_tracks_as_their_length():
    tracks = [
        _track("a", "a", {"a": 0.95, "b": 0.05}, 10, 3, True),
        _track("b", "a", {"a": 0.6, "b": 0.4}, 8, 8, False),  # never confident: its length
        _track("b", "b", {"a": 0.2, "b": 0.8}, 4, 4, False),
    ]
    s = score_tracks(tracks, ["a", "b"], {"detector_calls": 11, "track_steps": 22})
    assert s["mean_steps_to_confident"] == pytest.approx(5.0)
    assert s["never_confident"] == 2
    assert s["accuracy"] == pytest.approx(2 / 3)
    assert s["observed_fraction"] == 0.5
    assert s["auc"] == {"a": 1.0, "b": 1.0} and s["macro"] == 1.0


def test_detector_confusion_columns_sum_to_one():
    c = detector_confusion(("a", "b", "c"), 0.2)
    assert c.sum(axis=0).tolist() == pytest.approx([1, 1, 1])
    assert c[0, 0] == 0.8 and c[1, 0] == pytest.approx(0.1)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"policies": ["best"]}, "unknown policy 'best'"),
        ({"policies": []}, "no policies"),
        ({"budget": 0}, "budget must be a positive integer"),
        ({"seeds": 0}, "seeds must be a positive integer"),
        ({"seeds": [1, 1]}, "distinct"),
        ({"min_mi": -1.0}, "min_mi must be a number >= 0"),
        ({"detector": {"noise": 1}}, "unknown detector setting 'noise'"),
        ({"confusion": "magic"}, "confusion must be"),
    ],
)
def test_evaluate_argument_errors(tiny, kwargs, message):
    with pytest.raises(EvaluationError, match=message):
        evaluate(tiny, GRAMMARS, **{"progress": False, **kwargs})


def test_evaluate_input_errors(tmp_path, tiny):
    with pytest.raises(InputError, match="no .scfg grammar files"):
        evaluate(tiny, tmp_path, progress=False)
    with pytest.raises(InputError, match="no VIRAT clips"):
        evaluate(tmp_path, GRAMMARS, progress=False)


def test_cli_eval_writes_report_and_roc(tiny, tmp_path, capsys):
    assert "eval" in SUBCOMMANDS
    out = tmp_path / "out"
    status = main(["eval", "--annotations", str(tiny), "--grammars", str(GRAMMARS),
                   "--policies", "mmia,all", "--seeds", "1", "--out", str(out),
                   "--no-progress"])
    captured = capsys.readouterr()
    assert status == 0, captured.err
    text = (out / "report.json").read_text()
    report = json.loads(text)
    assert text == json.dumps(report, sort_keys=True, indent=1) + "\n"
    assert report["settings"]["policies"] == ["mmia", "all"]
    assert report["settings"]["budget"] == 1 and report["settings"]["seeds"] == [0]
    assert (out / "roc.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "policy" in captured.out and "wrote" in captured.out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--policies", "mmia,best"], "unknown policy 'best'"),
        (["--substitution-rate", "2"], "--substitution-rate must be in [0, 1]"),
    ],
)
def test_cli_eval_bad_input(tiny, tmp_path, capsys, args, message):
    status = main(["eval", "--annotations", str(tiny), "--grammars", str(GRAMMARS),
                   "--out", str(tmp_path / "o"), "--no-progress", *args])
    assert status == 2
    err = capsys.readouterr().err
    assert err.startswith("stare eval: error: ") and message in err


def test_cli_eval_missing_annotations(tmp_path, capsys):
    status = main(["eval", "--annotations", str(tmp_path / "nowhere"), "--grammars",
                   str(GRAMMARS), "--out", str(tmp_path / "o"), "--no-progress"])
    assert status == 2
    assert "stare eval: error:" in capsys.readouterr().err


def test_cli_first_seed_adds_seeds_to_an_earlier_run(tiny, tmp_path, capsys):
    """``--seeds 1 --first-seed 1`` is seed 1 of a two-seed run, number for number."""
    out = tmp_path / "later"
    assert main(["eval", "--annotations", str(tiny), "--grammars", str(GRAMMARS),
                 "--policies", "random", "--seeds", "1", "--first-seed", "1", "--out",
                 str(out), "--no-progress"]) == 0
    capsys.readouterr()
    later = json.loads((out / "report.json").read_text())
    assert later["settings"]["seeds"] == [1]
    both = evaluate(tiny, GRAMMARS, policies=["random"], seeds=2, progress=False)
    got, expected = (r["policies"]["random"]["per_seed"] for r in (later, both))
    assert json.dumps(got[0], sort_keys=True) == json.dumps(expected[1], sort_keys=True)
