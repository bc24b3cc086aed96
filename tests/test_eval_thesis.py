"""The thesis's VIRAT protocol in `stare eval` (section 6.3): the Viterbi score per
observation, the two thesis grammars, mmia-thesis."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace

import pytest

from stare.cli.main import main
from stare.evaluation.annotations import evaluate
from stare.evaluation.scores import final_scores
from stare.synth.annotations import make_annotation_set

ROOT = Path(__file__).resolve().parents[1]
THESIS = ROOT / "pipelines" / "virat" / "grammars-thesis"


def ended(logv, n_observed, names=("delivery", "collection")):
    return SimpleNamespace(grammars=list(names), viterbi_log_probability=list(logv),
                           n_observed=n_observed, final_posterior=[0.5, 0.5], best=names[0])


def test_thesis_score_is_a_softmax_of_the_viterbi_log_likelihood_per_observation():
    scores, best = final_scores(ended([-10.0, -20.0], 5), "thesis")
    # Per observation -2 and -4: the first gets 1 / (1 + e^-2).
    assert scores["delivery"] == pytest.approx(1.0 / (1.0 + math.exp(-2.0)))
    assert best == "delivery"
    scores, best = final_scores(ended([None, -3.0], 0), "thesis")  # no parse: score 0
    assert scores == {"delivery": 0.0, "collection": 1.0} and best == "collection"
    assert final_scores(ended([None, None], 3), "thesis")[0] == {"delivery": 0.5,
                                                                 "collection": 0.5}
    assert final_scores(ended([-1.0, -2.0], 3), "sentence")[0] == {"delivery": 0.5,
                                                                   "collection": 0.5}


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    out = tmp_path_factory.mktemp("tiny")
    make_annotation_set(out, 1, people_at_once=2, seconds=8, seed=2)
    return out


def test_thesis_protocol_scores_only_the_two_activities(tiny):
    files = [THESIS / "delivery.scfg", THESIS / "collection.scfg"]
    report = evaluate(tiny, files, ["mmia-thesis", "all"], seeds=[0], progress=False,
                      max_states=16, score="thesis")
    assert report["settings"]["score"] == "thesis"
    for entry in report["policies"].values():
        tracks = entry["per_seed"][0]["tracks"]
        assert tracks and {t["activity"] for t in tracks} <= {"delivery", "collection"}
        for t in tracks:
            assert sum(t["final_posterior"].values()) == pytest.approx(1.0)
    plain = evaluate(tiny, files, ["all"], seeds=[0], progress=False, max_states=16)
    assert "score" not in plain["settings"]
    assert len(plain["policies"]["all"]["per_seed"][0]["tracks"]) >= len(
        report["policies"]["all"]["per_seed"][0]["tracks"])


def test_cli_options_and_their_errors(tiny, tmp_path, capsys):
    out = tmp_path / "ev"
    args = ["eval", "--annotations", str(tiny), "--grammars", str(THESIS), "--seeds", "1",
            "--no-progress", "--max-states", "16", "--out", str(out)]
    assert main([*args, "--activities", "delivery,collection", "--score", "thesis",
                 "--policies", "all"]) == 0
    report = json.loads((out / "report.json").read_text())
    assert report["settings"]["grammars"] == ["delivery", "collection"]
    assert (out / "roc.png").is_file()
    capsys.readouterr()
    assert main([*args, "--activities", "delivery,nope"]) == 2
    assert "no grammar" in capsys.readouterr().err
    assert main([*args, "--score", "thesis", "--via-zenoh"]) == 2
    assert "runs in process" in capsys.readouterr().err
