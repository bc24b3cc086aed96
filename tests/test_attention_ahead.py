"""The ``ahead`` policy (stare.attention.ahead) and its chain's counting
(stare.evaluation.ahead_training, ``stare experiment attention-forecast``)."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest

from stare.attention.ahead import HORIZON, AheadPolicy, forecast_table
from stare.attention.policies import Candidate, MmiaPolicy, make_policy

TERMS = ("open", "unload", "close")
DISC = ("unload",)
# open lasts (stays with 0.8), then unloading (stays with 0.8), then closing (stays).
CHAIN = ((0.8, 0.2, 0.0), (0.0, 0.8, 0.2), (0.0, 0.0, 1.0))
GRAMMARS = Path(__file__).resolve().parents[1] / "pipelines" / "virat" / "grammars-durations"


def cand(track_id, h, mi, nxt):
    return Candidate(track_id, h, max(0.0, h - mi), mi, 0.1, next_symbol=nxt,
                     terminals=TERMS)


def test_the_forecast_is_the_chain_pushed_ahead():
    table = forecast_table(CHAIN, TERMS, DISC, horizon=3)
    assert table["unload"][:3] == pytest.approx((1.0, 0.8, 0.64))
    assert table["open"][:3] == pytest.approx((0.0, 0.2, 0.2 * 0.8 + 0.8 * 0.2))
    assert table["close"] == pytest.approx((0.0,) * 4)
    with pytest.raises(ValueError, match="rows summing to 1"):
        forecast_table(((0.5, 0.2, 0.0),) * 3, TERMS, DISC)


def test_weight_zero_ranks_as_mmia():
    rng = np.random.default_rng(0)
    ahead, mmia = AheadPolicy(0.0, CHAIN, TERMS, DISC), MmiaPolicy()
    for step in range(30):
        cs = []
        for i in range(6):
            h, f = rng.uniform(0, 1, 2)
            cs.append(cand(i, h, h * f, tuple(rng.dirichlet(np.ones(3)))))
        assert ahead.select(cs, 2, step=step).chosen_ids == mmia.select(cs, 2,
                                                                         step=step).chosen_ids


def test_a_look_whose_window_is_still_ahead_is_put_off():
    policy = AheadPolicy(1.0, CHAIN, TERMS, DISC)
    opening = cand(1, 1.0, 0.3, (0.8, 0.2, 0.0))    # unloading may start: larger MI now
    unloading = cand(2, 1.0, 0.25, (0.0, 0.9, 0.1))  # unloading now, for a few more steps
    assert MmiaPolicy().select([opening, unloading], 1).chosen_ids == (1,)
    choice = policy.select([opening, unloading], 1)
    assert choice.chosen_ids == (2,)
    # The opener's score is its MI less w H (forecast - now); two live tracks, budget 1:
    # it would come round again in 2 steps.
    later = 0.8 * forecast_table(CHAIN, TERMS, DISC)["open"][2] + 0.2 * 0.64
    assert choice.scores[0].score == pytest.approx(0.3 - (later - 0.2))
    assert choice.scores[1].score == pytest.approx(0.25)  # a window closing: MMIA's score
    known = cand(1, 0.0, 0.0, (0.8, 0.2, 0.0))       # nothing to resolve: no deferral term
    assert policy.select([known], 1).scores[0].score == 0.0


def test_the_horizon_is_a_round_robin_cycle():
    policy = AheadPolicy(1.0, CHAIN, TERMS, DISC)
    cs = [cand(i, 1.0, 0.1, (0.5, 0.5, 0.0)) for i in range(6)]
    policy.select(cs, 2, new_track_ids=[10])
    assert policy.horizon() == 4  # 7 live tracks, 2 looks a step
    policy.select(cs, 1, new_track_ids=range(10, 40))
    assert policy.horizon() == HORIZON


def _constants(source: str) -> dict:
    out = {}
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign) and len(node.targets) == 1:
            out[node.targets[0].id] = ast.literal_eval(node.value)
    return out


def test_the_registered_policy_uses_the_generated_chain():
    from stare.attention import ahead_model

    policy = make_policy("ahead")
    assert isinstance(policy, AheadPolicy)
    assert policy.terminals == ahead_model.TERMINALS
    assert policy.discriminative == ahead_model.DISCRIMINATIVE == ("load", "unload")


def test_the_counting_command_writes_a_chain_the_policy_takes(tmp_path, capsys):
    from stare.cli.main import main
    from stare.evaluation.ahead_training import count_transitions
    from stare.loop.inputs import load_clips

    out = tmp_path / "chain.py"
    assert main(["experiment", "attention-forecast", "--train-clips", "1", "--seconds", "20",
                 "--grammars", str(GRAMMARS), "--out", str(tmp_path), "--write",
                 str(out)]) == 0
    assert "transitions; P(discriminative" in capsys.readouterr().out
    names = _constants(out.read_text())
    policy = AheadPolicy(1.0, names["TRANSITIONS"], names["TERMINALS"],
                         names["DISCRIMINATIVE"])
    assert policy.terminals == names["TERMINALS"]
    clips = load_clips([str(tmp_path / "attention-forecast" / "train")])
    counts = count_transitions(clips, names["TERMINALS"])
    # A person stays in an action for several steps: the diagonal dominates the counts.
    assert np.trace(counts) > 0.5 * counts.sum() > 0


def test_training_commands_refuse_a_missing_grammar_path(tmp_path, capsys):
    """A bad ``--grammars`` is an error naming the path (status 2), not a traceback."""
    from stare.cli.main import main

    for command in ("attention-forecast", "attention-scorer"):
        missing = tmp_path / "none.scfg"
        assert main(["experiment", command, "--grammars", str(missing), "--out",
                     str(tmp_path)]) == 2
        assert str(missing) in capsys.readouterr().err
