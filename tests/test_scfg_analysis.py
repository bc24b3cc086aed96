"""The grammar analysis helpers: termination probabilities and spectral radius."""

from __future__ import annotations

import numpy as np
import pytest

from stare.grammar.model import Grammar, Rule, spectral_radius, termination_probabilities

# --------------------------------------------------------- analysis helpers


def _grammar(*rules: tuple[str, str, float]) -> Grammar:
    return Grammar("g", tuple(Rule(lhs, tuple(rhs.split()), p) for lhs, rhs, p in rules))


def test_termination_probabilities():
    supercritical = _grammar(("S", "S S", 0.6), ("S", "a", 0.4))
    assert termination_probabilities(supercritical) == pytest.approx([2 / 3], abs=1e-12)
    critical = _grammar(("S", "S S", 0.5), ("S", "a", 0.5))
    assert termination_probabilities(critical).tolist() == [1.0]
    stuck = _grammar(("S", "A", 0.5), ("S", "a", 0.5), ("A", "A B", 1.0), ("B", "A", 1.0))
    assert termination_probabilities(stuck).tolist() == [0.5, 0.0, 0.0]
    undefined = _grammar(("S", "Nowhere", 0.5), ("S", "a", 0.5))
    assert termination_probabilities(undefined).tolist() == [0.5]
    assert termination_probabilities(_grammar()).size == 0


def test_termination_probabilities_of_nested_supercritical_parts():
    # A = 0.4 + 0.6 A^2 gives 2/3; S = 0.5 + 0.5 S A (as S -> S A | a) gives 0.5 / (1 - A/2).
    grammar = _grammar(("S", "S A", 0.5), ("S", "a", 0.5), ("A", "A A", 0.6), ("A", "a", 0.4))
    assert termination_probabilities(grammar) == pytest.approx([0.75, 2 / 3], abs=1e-12)


def test_spectral_radius_handles_jordan_blocks_and_empty_matrices():
    assert spectral_radius(np.zeros((0, 0))) == 0.0
    jordan = np.array([[1.0, 1.0, 0.0], [0.0, 1.0, 1.0], [0.0, 0.0, 1.0]])
    assert spectral_radius(jordan) == 1.0
    assert spectral_radius(np.array([[0.0, 2.0], [2.0, 0.0]])) == pytest.approx(2.0)

