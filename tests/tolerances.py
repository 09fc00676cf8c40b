"""Named tolerances and comparison helpers (each says where its number comes from)."""

from __future__ import annotations

import numpy as np

# Double-precision round-off after a few hundred operations on well-scaled
# (non-dimensional) 2x2/4x4 blocks: ~1e-13 observed, 1e-10 leaves margin for
# the condition number of the cell transfer matrix (<= ~1e3 after scaling).
ROUNDOFF = 1e-10

# The acceptance figure for "semi-infinite == long finite track":
# 0.1 %. The truncation error of the finite model, |mu|^(N/2) with N/2 >= 150
# bays from the load to either end, is below 1e-15 at the test frequencies.
FINITE_TRACK_RTOL = 1e-3


def assert_rel(actual, expected, rtol, what=""):
    """Assert ``|actual - expected| <= rtol * |expected|`` elementwise (max-norm for arrays),
    with a message that states the measured relative error."""
    actual = np.asarray(actual)
    expected = np.asarray(expected)
    scale = np.max(np.abs(expected))
    err = np.max(np.abs(actual - expected)) / scale if scale > 0 else np.max(np.abs(actual))
    assert err <= rtol, f"{what}: relative error {err:.3e} > {rtol:.1e}"
    return err
