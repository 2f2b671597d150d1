"""Shared fixtures: seeded RNGs and the location of the real recordings in ../shared/data."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


def shared_data(*parts: str) -> Path:
    """Path under ../shared/data, or skip the test when the recordings are absent."""
    p = SHARED_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real recording not available: {p}")
    return p


@pytest.fixture
def seeded_rng() -> np.random.Generator:
    """A generator with a fixed seed, so every test is reproducible."""
    return np.random.default_rng(20261214)


@pytest.fixture
def set_constant(monkeypatch):
    """``set_constant(cls, NAME, value)``: a constant that replaced a config key (its
    docstring gives the measured reason), set for one test in the module that reads it, the
    module of ``cls``: the tests that show why the constant has its value run the other one.
    """
    import sys

    def setter(cls: type, name: str, value: object) -> None:
        module = sys.modules[cls.__module__]
        assert hasattr(module, name), f"{module.__name__} reads no {name}"
        monkeypatch.setattr(module, name, value)

    return setter
