"""Golden regression: the baseline PSDs must not drift.

``tests/data/golden_baseline.npz`` was written by ``scripts/make_golden.py``
(the baseline at 250 km/h, 400 log-spaced frequencies 0.2-100 Hz, both
couplings, twelve channels, plus the resolved parameter TOML).

Tolerance rtol = 1e-9: the solver is deterministic double-precision
arithmetic with no iteration, random numbers or adaptive steps, so a
refactoring that only reorders operations moves the PSDs by round-off.
Measured: ~1e-14 for reordered matrix products; up to 2.5e-10 after the PEM
elimination was rewritten, at car-body acceleration near 26 Hz where the PSD
is 2e-9 of its peak. A difference beyond 1e-9 means the physics or the
parameters changed. If that was deliberate, regenerate the file with
``python scripts/make_golden.py`` and commit it with the change.
"""

from __future__ import annotations

import difflib
from pathlib import Path

import numpy as np
import pytest

from freqsolver import solve

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "golden_baseline.npz"
RTOL = 1e-9
# the ``baseline`` fixture (the packaged system) comes from tests/conftest.py
REGENERATE = "if the change is deliberate, regenerate with `python scripts/make_golden.py` and commit the new file"


@pytest.fixture(scope="module")
def golden():
    assert GOLDEN.exists(), f"{GOLDEN} is missing; create it with `python scripts/make_golden.py`"
    with np.load(GOLDEN, allow_pickle=False) as d:
        return {k: d[k] for k in d.files}


def test_parameters_unchanged(golden, baseline):
    stored = str(golden["params_toml"])
    current = baseline.to_toml()
    if stored != current:
        diff = "".join(difflib.unified_diff(stored.splitlines(True), current.splitlines(True),
                                            "golden params_toml", "load_system().to_toml()"))
        pytest.fail(f"the baseline parameters differ from those of the golden data; {REGENERATE}\n{diff}")


def test_frequency_grid(golden):
    # the stored grid is the one the script documents; the PSD test solves on the stored grid
    np.testing.assert_array_equal(golden["f"], np.geomspace(0.2, 100.0, 400))
    assert golden["f"].size == 400


@pytest.mark.parametrize("coupling", ["coupled", "independent"])
def test_psds_match_golden(golden, baseline, coupling):
    assert coupling in [str(c) for c in golden["couplings"]]
    res = solve(baseline, speed_kmh=float(golden["speed_kmh"]), f=golden["f"], coupling=coupling)
    channels = [str(c) for c in golden["channels"]]
    assert len(channels) == 12
    bad = []
    for ch in channels:
        want = golden[f"{coupling}|{ch}"]
        got = res.psd(ch)
        assert got.shape == want.shape
        assert np.all(want > 0), f"golden {coupling}|{ch} has non-positive PSD values"
        rel = np.abs(got - want) / np.abs(want)
        if not rel.max() <= RTOL:
            i = int(np.argmax(rel))
            bad.append(f"  {ch}: max rel. diff {rel.max():.3e} at f = {golden['f'][i]:.4g} Hz "
                       f"(got {got[i]:.6e}, golden {want[i]:.6e} {res.psd_unit(ch)})")
    if bad:
        pytest.fail(f"{coupling} PSDs differ from the golden data beyond rtol = {RTOL:g}:\n" + "\n".join(bad)
                    + f"\n{REGENERATE}")
