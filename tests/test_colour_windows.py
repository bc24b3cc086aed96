"""The thesis's colour windows (stare.experiments.colour_windows) and `stare experiment`."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from stare.cli.main import main
from stare.experiments.colour_windows import (
    STEPS,
    WINDOWS,
    colour_confusion,
    colour_grammars,
    likelihoods,
    make_scene,
    run_policy,
)


def test_nearest_corner_confusion_matches_sampling():
    rng = np.random.default_rng(0)
    x = np.eye(3)[0] + rng.normal(0.0, 0.3, (200_000, 3))
    nearest = np.argmax(x, axis=1)
    c = colour_confusion(0.3)
    assert c.sum(axis=0) == pytest.approx(np.ones(3))
    assert c[0, 0] == pytest.approx(np.mean(nearest == 0), abs=3e-3)
    assert likelihoods(np.eye(3)[2], 0.3) == pytest.approx(
        [np.exp(-1 / 0.09), np.exp(-1 / 0.09), 1.0])
    assert stats.norm.cdf(0) == 0.5  # scipy is what the closed form integrates


def test_concurrent_events_mea_misses_window_2_mmia_gets_both():
    """Fig. 6.2 on seed 0. Once window 1 has shown its blue, only G1 explains it: its
    expected entropy is ~0, the least a window can have, so MEA looks at it at every later
    step and never sees window 2's red come back (steps 9-11), which leaves window 2's two
    grammars level; MMIA looks where the MI is, which a window already known has none of."""
    scene = make_scene(0, "concurrent")
    grammars = colour_grammars()
    blue = WINDOWS["rgb"][0].index("b")
    red_again = range(WINDOWS["rg"][0].index("r", 3), WINDOWS["rg"][0].index("g", 9))
    mea = run_policy(scene, "mea", grammars)
    assert mea.predictable_from is not None and mea.predictable_from >= blue
    assert mea.looks_while_predictable == STEPS - 1 - mea.predictable_from
    assert not mea.looked[1, list(red_again)].any()
    assert mea.recognised(scene.truth) == [True, False]
    mmia = run_policy(scene, "mmia", grammars)
    assert mmia.looked[1, list(red_again)].any()
    assert mmia.recognised(scene.truth) == [True, True]
    assert mmia.looks_while_predictable < mea.looks_while_predictable
    # Whenever MMIA looked at a window, no other window promised more information.
    for t in range(STEPS):
        w = int(np.flatnonzero(mmia.looked[:, t])[0])
        assert mmia.mi[w, t] >= mmia.mi[:, t].max() - 1e-12
    every = run_policy(scene, "all", grammars)
    assert every.looks == [STEPS, STEPS]


def test_experiment_command_prints_counts_and_writes_the_plot(tmp_path, capsys):
    out = tmp_path / "cw"
    status = main(["experiment", "colour-windows", "--seeds", "1", "--scene", "concurrent",
                   "--policies", "mea,mmia", "--out", str(out)])
    assert status == 0
    text = capsys.readouterr().out
    assert "scene concurrent" in text and "looks 1 predictable" in text
    report = json.loads((out / "report.json").read_text())
    summary = report["scenes"]["concurrent"]["summary"]
    assert summary["mea"]["recognised"] == {"rgb": 1, "rg": 0}
    assert (out / "colour-windows.png").stat().st_size > 10_000
    assert main(["experiment", "colour-windows", "--policies", "nope"]) == 2
    assert "unknown policy 'nope'" in capsys.readouterr().err
