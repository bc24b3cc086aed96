"""The parser service's ``--confusion-file``: a trained detector's measured matrix."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from stare.loop.simdetector import detector_confusion
from stare.parsing.observations import read_confusion
from stare.services.parser import ParserConfig, ParserShell
from stare.virat import TERMINALS

ROOT = Path(__file__).resolve().parents[1]
GRAMMARS = str(ROOT / "pipelines" / "virat" / "grammars")
MODEL_CONFUSION = ROOT / "models" / "svm-synthetic" / "confusion.csv"


def test_the_confusion_file_replaces_the_simulated_detectors_model():
    shell = ParserShell(None, ParserConfig(grammars=GRAMMARS,
                                           confusion_file=str(MODEL_CONFUSION)))
    expected = read_confusion(MODEL_CONFUSION, shell.alphabet)
    np.testing.assert_array_equal(shell.confusion, expected)
    assert not np.allclose(shell.confusion, detector_confusion(shell.alphabet, 0.2))
    np.testing.assert_allclose(shell.confusion.sum(axis=0), 1.0, atol=1e-6)
    assert set(shell.alphabet) == set(TERMINALS)


def test_a_bad_confusion_file_names_the_file(tmp_path):
    bad = tmp_path / "confusion.csv"
    bad.write_text("load,unload\n0.5,0.5\n", encoding="utf-8")
    with pytest.raises(ValueError, match="confusion.csv"):
        ParserShell(None, ParserConfig(grammars=GRAMMARS, confusion_file=str(bad)))
