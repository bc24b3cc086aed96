"""``stare eval --via-zenoh`` (stare.services.evaluation): the evaluation through the service
processes and a router on 127.0.0.1 gives the in-process evaluator's report, number for
number (floats within 1e-9), on a tiny synthetic clip with two policies and one seed."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from zenoh_fixtures import ROOT

from stare.evaluation.annotations import evaluate
from stare.evaluation.inputs import EvaluationError
from stare.services.evaluation import evaluate_via_zenoh

GRAMMARS = ROOT / "pipelines" / "virat" / "grammars"
POLICIES = ["mmia", "random"]


@pytest.fixture(scope="module")
def clip_dir(tmp_path_factory) -> Path:
    from stare.synth.annotations import make_annotation_set

    out = tmp_path_factory.mktemp("clip")
    make_annotation_set(out, 1, people_at_once=3, seconds=10.0, seed=0)
    return out


def assert_same(a, b, where: str = "report") -> None:
    """Equal structure and values; floats within 1e-9."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and sorted(a) == sorted(b), where
        for key in a:
            assert_same(a[key], b[key], f"{where}.{key}")
    elif isinstance(a, list | tuple):
        assert isinstance(b, list | tuple) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool) and isinstance(b, int | float):
        assert math.isclose(a, b, rel_tol=0, abs_tol=1e-9), f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def test_the_same_report_through_the_services(clip_dir):
    options = {"budget": 1, "seeds": [3], "detector": {"substitution_rate": 0.25}}
    expected = evaluate(clip_dir, GRAMMARS, POLICIES, progress=False, **options)
    got = evaluate_via_zenoh(clip_dir, GRAMMARS, POLICIES, progress=False, **options)
    assert_same(expected, got)
    for policy in POLICIES:  # the run is not trivial: tracks, observations, posteriors
        seed = got["policies"][policy]["per_seed"][0]
        assert seed["n_tracks"] == 5 and 0 < seed["detector_calls"] < seed["track_steps"]
    mmia = got["policies"]["mmia"]["per_seed"][0]["tracks"]
    rand = got["policies"]["random"]["per_seed"][0]["tracks"]
    assert [t["final_posterior"] for t in mmia] != [t["final_posterior"] for t in rand]


def test_the_attention_service_knows_every_registered_policy():
    from stare.attention.policies import KNOWN_POLICIES
    from stare.services.attention import POLICIES as SERVICE_POLICIES

    assert SERVICE_POLICIES == tuple(KNOWN_POLICIES)


def test_stare_eval_via_zenoh_writes_the_same_report(clip_dir, tmp_path):
    """The stateful policies, mmia-thesis (the parser service's --information thesis),
    mmia-wait (new tracks after the scored ones), hazard (the belief's predicted next
    report, read from the messages, and per-track counters) and ahead (that report pushed
    ahead through its chain, over the live tracks' cycle), hazard-revisit (both counters)."""
    from stare.cli.main import main

    common = ["eval", "--annotations", str(clip_dir), "--grammars", str(GRAMMARS),
              "--policies", "round-robin,revisit,mmia-thesis,mmia-wait,hazard,ahead,hazard-revisit",
              "--seeds", "1",
              "--no-progress", "--observation", "report"]  # the parser service's --observation
    assert main([*common, "--out", str(tmp_path / "in")]) == 0
    assert main([*common, "--out", str(tmp_path / "zenoh"), "--via-zenoh"]) == 0
    assert_same(json.loads((tmp_path / "in" / "report.json").read_text()),
                json.loads((tmp_path / "zenoh" / "report.json").read_text()))
    assert json.loads((tmp_path / "zenoh" / "report.json").read_text())["settings"][
        "observation"] == "report"


def test_what_the_services_cannot_do_is_an_evaluation_error(clip_dir):
    with pytest.raises(EvaluationError, match="priors"):
        evaluate_via_zenoh(clip_dir, GRAMMARS, ["mmia"], seeds=1, priors={"delivery": 1.0})
    with pytest.raises(EvaluationError, match="confusion"):
        evaluate_via_zenoh(clip_dir, GRAMMARS, ["mmia"], seeds=1, confusion=[[1.0]])
    with pytest.raises(EvaluationError, match="unknown policy"):
        evaluate_via_zenoh(clip_dir, GRAMMARS, ["nope"], seeds=1)
