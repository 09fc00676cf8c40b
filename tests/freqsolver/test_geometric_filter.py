"""Geometric filtering by the wheel spacings (paper Section 3.3).

Car body bounce vanishes where the two bogie inputs cancel, f = (2i-1) v/(2 lc);
car body pitch at f = j v/lc; bogie bounce at (2i-1) v/(2 lt); bogie pitch at
j v/lt. The valleys are the zeros of the input combination, so the PSD minima
sit at these frequencies up to the small asymmetry of the wheels' positions in
their bays (measured: < 0.04 %). The issue's acceptance figure is 0.5 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver import solve

VALLEY_RTOL = 5e-3


def _valleys(lc, lt, v):
    return {
        "carbody.bounce.acc": [(2 * i - 1) * v / (2 * lc) for i in (1, 2, 3)],
        "carbody.pitch.acc": [j * v / lc for j in (1, 2, 3)],
        "bogie1.bounce.acc": [(2 * i - 1) * v / (2 * lt) for i in (1, 2)],
        "bogie1.pitch.acc": [j * v / lt for j in (1, 2)],
        "bogie2.bounce.acc": [(2 * i - 1) * v / (2 * lt) for i in (1, 2)],
        "bogie2.pitch.acc": [j * v / lt for j in (1, 2)],
    }


@pytest.mark.parametrize("speed_kmh", [100.0, 250.0, 300.0])
def test_valleys_at_predicted_frequencies(baseline, speed_kmh):
    v = speed_kmh / 3.6
    veh = baseline.vehicle
    checked = 0
    for name, freqs in _valleys(veh.lc, veh.lt, v).items():
        for fp in freqs:
            if fp > 90.0:
                continue
            f = np.linspace(0.9 * fp, 1.1 * fp, 801)  # grid step 0.025 % of fp
            p = solve(baseline, speed_kmh=speed_kmh, f=f).psd(name)
            i = int(np.argmin(p))
            assert 0 < i < f.size - 1, f"{name}: no interior minimum near {fp:.3f} Hz"
            assert abs(f[i] - fp) <= VALLEY_RTOL * fp, f"{name}: valley at {f[i]:.4f} Hz, predicted {fp:.4f} Hz"
            # a real valley, not a shoulder: orders of magnitude below its surroundings
            assert p[i] < 1e-3 * np.median(p), (name, fp, p[i] / np.median(p))
            checked += 1
    assert checked >= 14


def test_rear_bogie_lags_front_bogie(baseline):
    """Wheel j sees r(t - x_j/v): at low frequency the rear bogie follows the front
    one delayed by lc/v. A reversed sign convention would make it lead."""
    v = 250 / 3.6
    f = np.array([0.02, 0.05])
    res = solve(baseline, speed_kmh=250, f=f)
    ratio = res.transfer("bogie2.bounce") / res.transfer("bogie1.bounce")
    expected = np.exp(-1j * 2 * np.pi * f * baseline.vehicle.lc / v)
    assert np.all(np.abs(ratio - expected) < 1e-3), (ratio, expected)
