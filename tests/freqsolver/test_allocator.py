"""Allocator tuning changes speed only, never a number."""

from __future__ import annotations

import subprocess
import sys

import pytest

CODE = """
import numpy as np, sys
from freqsolver import load_system, solve, tune_allocator
s = load_system()
a = solve(s, speed_kmh=250).psd("contact1.force")
ok = tune_allocator()
b = solve(s, speed_kmh=250).psd("contact1.force")
print(ok, np.array_equal(a, b), tune_allocator())
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt only")
def test_tuning_is_idempotent_and_bit_neutral():
    out = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, check=True, timeout=120)
    assert out.stdout.split() == ["True", "True", "True"], out.stdout + out.stderr
