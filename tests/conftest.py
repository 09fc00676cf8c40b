"""Shared fixtures. Named tolerances live in tests/tolerances.py."""

from __future__ import annotations

import pytest

from freqsolver import load_system


@pytest.fixture(scope="session")
def baseline():
    """The packaged baseline system."""
    return load_system()
