"""The ``hazard`` policy (stare.attention.hazard) and its model's training
(stare.evaluation.hazard_training)."""

from __future__ import annotations

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from stare.attention.hazard import FEATURES, HazardPolicy, features
from stare.attention.policies import Candidate, MmiaPolicy, make_policy

TERMS = ("load", "unload", "wander")
GRAMMARS = Path(__file__).resolve().parents[1] / "pipelines" / "virat" / "grammars-durations"


def cand(track_id, h, mi, p_disc=0.0):
    rest = 1.0 - p_disc
    return Candidate(track_id, h, max(0.0, h - mi), mi, 0.1,
                     next_symbol=(p_disc / 2, p_disc / 2, rest), terminals=TERMS)


def test_weight_zero_ranks_as_mmia():
    rng = np.random.default_rng(0)
    hazard, mmia = HazardPolicy(0.0), MmiaPolicy()
    for step in range(30):
        cs = [cand(i, h, h * f, p) for i, (h, f, p) in
              enumerate(rng.uniform(0, 1, size=(6, 3)))]
        a = hazard.select(cs, 2, step=step)
        b = mmia.select(cs, 2, step=step)
        assert a.chosen_ids == b.chosen_ids


def test_a_likely_discriminative_action_wins_only_while_the_activity_is_uncertain():
    # A model that is sure of the discriminative action exactly when the belief predicts it.
    coef = np.zeros(len(FEATURES))
    coef[FEATURES.index("bias")] = -10.0
    coef[FEATURES.index("p_disc")] = 20.0
    policy = HazardPolicy(1.0, coefficients=coef, discriminative=("load", "unload"))
    due = cand(1, 1.0, 0.2, p_disc=0.9)     # uncertain, unloading due, small MI now
    other = cand(2, 1.0, 0.4, p_disc=0.0)   # larger MI, nothing discriminative due
    assert policy.select([due, other], 1, step=0).chosen_ids == (1,)
    known = cand(1, 0.0, 0.0, p_disc=0.9)   # the activity is known: nothing to gain
    assert policy.select([known, other], 1, step=1).chosen_ids == (2,)


def test_counters_follow_looks_and_forget_gone_tracks():
    policy = HazardPolicy(0.0)
    policy.record = []
    policy.select([cand(1, 1.0, 0.5), cand(2, 1.0, 0.1)], 1, step=0)
    policy.select([cand(1, 1.0, 0.1), cand(2, 1.0, 0.5)], 1, step=3)
    assert policy.looks == {1: 1, 2: 1} and policy.last_looked == {1: 0, 2: 3}
    age = FEATURES.index("log_age")
    rows = {(s, t): r for s, t, r in policy.record}
    assert rows[(3, 1)][age] == pytest.approx(math.log1p(3))
    assert rows[(0, 1)][FEATURES.index("log_looks")] == 0.0
    policy.select([cand(2, 1.0, 0.5)], 1, step=4)
    assert 1 not in policy.looks and 1 not in policy.first_seen


def test_features_read_the_discriminative_mass():
    c = cand(0, 0.5, 0.2, p_disc=0.4)
    row = features(c, age=2, alive=5, looks=1, disc_index=(0, 1))
    assert len(row) == len(FEATURES)
    assert row[FEATURES.index("p_disc")] == pytest.approx(0.4)
    assert row[FEATURES.index("p_disc_x_h")] == pytest.approx(0.2)


def test_a_bad_model_is_refused():
    with pytest.raises(ValueError, match="finite coefficients"):
        HazardPolicy(1.0, coefficients=[1.0, 2.0], discriminative=("load",))


def test_the_registered_policy_uses_the_trained_model():
    from stare.attention import hazard_model

    policy = make_policy("hazard")
    assert isinstance(policy, HazardPolicy)
    assert tuple(policy.coefficients) == tuple(hazard_model.COEFFICIENTS)
    assert policy.discriminative == hazard_model.DISCRIMINATIVE == ("load", "unload")


def _constants(source: str) -> dict:
    """The module's top-level constants, read as literals (the module is data: nothing in
    it may need running, and tests/test_no_pickle.py refuses exec)."""
    out = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            out[node.targets[0].id] = ast.literal_eval(node.value)
    return out


def test_discriminative_terminals_and_the_model_module():
    from stare.evaluation.hazard_training import discriminative_terminals, module_text
    from stare.loop.inputs import load_grammars

    compiled = load_grammars(str(GRAMMARS))
    assert discriminative_terminals(compiled) == ("load", "unload")
    coef = [0.5 * i for i in range(len(FEATURES))]
    namespace = _constants(module_text(coef, ("load", "unload"), "A test."))
    assert namespace["COEFFICIENTS"] == tuple(coef)
    assert namespace["DISCRIMINATIVE"] == ("load", "unload")


def test_the_training_command_writes_a_model_the_policy_takes(tmp_path, capsys):
    from stare.cli.main import main

    out = tmp_path / "model.py"
    assert main(["experiment", "attention-scorer", "--train-clips", "2", "--seconds", "12",
                 "--rounds", "2", "--grammars", str(GRAMMARS), "--out", str(tmp_path),
                 "--write", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "round 2 (hazard w=0.3 behaviour)" in printed and "held-out clips' AUC" in printed
    namespace = _constants(out.read_text())
    policy = HazardPolicy(1.0, coefficients=namespace["COEFFICIENTS"],
                          discriminative=namespace["DISCRIMINATIVE"])
    assert np.isfinite(policy.coefficients).all() and policy.coefficients.any()


def test_the_policy_scores_the_features_of_each_track():
    """The score is MI + w H P, P the logistic model of the recorded `features` row."""
    coef = np.linspace(-1.0, 1.0, len(FEATURES))
    policy = HazardPolicy(0.7, coefficients=coef, discriminative=("load", "unload"))
    policy.record = []
    rng = np.random.default_rng(1)
    for step in range(4):
        cs = [cand(i, h, h * f, p) for i, (h, f, p) in enumerate(rng.uniform(0, 1, (5, 3)))]
        choice = policy.select(cs, 1, step=step)
        rows = {t: r for s, t, r in policy.record if s == step}
        assert sorted(rows) == [0, 1, 2, 3, 4]
        for track_id, row in rows.items():
            c = cs[track_id]
            p = 1.0 / (1.0 + math.exp(-float(np.dot(row, coef))))
            got = next(s for s in choice.scores if s.track_id == track_id).score
            assert got == pytest.approx(c.mutual_information_bits + 0.7 * c.entropy_bits * p,
                                        rel=1e-12)
            assert row[FEATURES.index("log_alive")] == pytest.approx(math.log1p(step))
    assert rows[0][FEATURES.index("d_mi")] == pytest.approx(
        cs[0].mutual_information_bits - policy_mi_before(policy.record, 0, 2))


def policy_mi_before(record, track_id, step):
    return next(r[FEATURES.index("mi")] for s, t, r in record if s == step and t == track_id)
