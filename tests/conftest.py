"""Shared test configuration: fixed seeds so every run sees the same data."""

import random

import numpy as np
import pytest
from hypothesis import settings

settings.register_profile("stare", deadline=None, derandomize=True, max_examples=60)
settings.load_profile("stare")


@pytest.fixture(autouse=True)
def _fixed_seeds():
    random.seed(1234)
    np.random.seed(1234)  # noqa: NPY002 - also pins code that still uses the legacy global RNG
    yield


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
