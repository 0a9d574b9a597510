"""Shared fixtures: the model and its symbolic mirror are built once per session."""

from __future__ import annotations

import numpy as np
import pytest

from biped_slide.convergence import PostureSymbols, sliding_equation, standing_equation
from biped_slide.model import BipedModel
from biped_slide.symbolic import SymbolicModel


@pytest.fixture(scope="session")
def model() -> BipedModel:
    return BipedModel()


@pytest.fixture(scope="session")
def symbolic(model: BipedModel) -> SymbolicModel:
    return SymbolicModel(model)


@pytest.fixture(scope="session")
def symbols(symbolic: SymbolicModel) -> PostureSymbols:
    return PostureSymbols(symbolic)


@pytest.fixture(scope="session")
def sliding(symbols: PostureSymbols):
    return sliding_equation(symbols)


@pytest.fixture(scope="session")
def standing(symbols: PostureSymbols):
    return standing_equation(symbols)


def random_states(seed: int, n: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Seeded random (q, v): base in [-2, 2] m, posture in [-1.5, 1.5] rad, v in [-3, 3]."""
    rng = np.random.default_rng(seed)
    return [
        (np.concatenate([rng.uniform(-2, 2, 2), rng.uniform(-1.5, 1.5, 3)]), rng.uniform(-3, 3, 5)) for _ in range(n)
    ]
