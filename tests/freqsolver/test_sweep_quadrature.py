"""The sweep's band RMS against the converged band integral (Gauss-Legendre nodes per band)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from freqsolver.params import System
from freqsolver.solver import solve
from freqsolver.spectral import band_integral, band_nodes_per_band, band_quadrature, third_octave
from freqsolver.sweep import _sample_system, evaluate_chunk, load_sweep


def test_quadrature_integrates_polynomials_and_a_cosine_exactly():
    """Gauss-Legendre with m nodes is exact for degree 2m - 1; a cos^2 filter with its valleys every
    1.5 Hz (100 km/h over 17.5 m is 1.59 Hz) integrates in every band of 1-80 Hz to 1e-8 with 300 nodes."""
    bands = third_octave(1.0, 80.0)
    counts = band_nodes_per_band(bands, 300)
    assert counts.sum() == 300 and counts.min() >= 4 and np.all(np.diff(counts) >= 0)
    f, W = band_quadrature(bands, counts)
    assert f.size == 300 and np.all(np.diff(f) > 0) and f[0] > bands[0, 1] and f[-1] < bands[-1, 2]
    f1, f2 = bands[:, 1], bands[:, 2]
    np.testing.assert_allclose(W @ f ** 7, (f2 ** 8 - f1 ** 8) / 8, rtol=1e-12)  # degree 7 <= 2*4 - 1
    p = 1.5  # [Hz] period of cos^2(pi f / p)
    exact = (f2 - f1) / 2 + p / (4 * np.pi) * (np.sin(2 * np.pi * f2 / p) - np.sin(2 * np.pi * f1 / p))
    np.testing.assert_allclose(W @ np.cos(np.pi * f / p) ** 2, exact, rtol=1e-8)


def test_smoke_sweep_band_rms_within_1_percent_of_the_converged_integral():
    """At the 16 corners of the smoke sweep's parameter box, every band's RMS from the sweep's 300
    nodes is within 1 % of the converged integral (120 Gauss-Legendre nodes per band, itself
    within 1e-4 of 60 per band). The former global log grid of 300 frequencies fails this test:
    it is more than 1 % off in some band (the car body's geometric-filter valleys)."""
    sw = load_sweep("smoke.toml")
    m = sw.model
    assert len(m["f"]) == 300  # the same number of solved frequencies as the former grid
    bands = np.asarray(m["bands"])
    box = [(sw.X[:, j].min(), sw.X[:, j].max()) for j in range(len(sw.names))]
    corners = np.array(list(itertools.product(*box)))
    new = evaluate_chunk(m, sw.names, corners)  # (16, n_channels, n_bands)

    base = System.from_toml(m["system_toml"], source="test")
    f_ref, W_ref = band_quadrature(bands, [120] * len(bands))
    f_chk, W_chk = band_quadrature(bands, [60] * len(bands))
    f_old = np.geomspace(0.5, 100.0, 300)
    old_err = 0.0
    for i, row in enumerate(corners):
        system, v = _sample_system(base, sw.names, row, m["speed_kmh"])
        ref = np.sqrt(np.stack([solve(system, speed_kmh=v, f=f_ref).psd(c) for c in m["channels"]]) @ W_ref.T)
        chk = np.sqrt(np.stack([solve(system, speed_kmh=v, f=f_chk).psd(c) for c in m["channels"]]) @ W_chk.T)
        np.testing.assert_allclose(chk, ref, rtol=1e-4)  # the reference is converged
        np.testing.assert_allclose(new[i], ref, rtol=1e-2)
        p_old = np.stack([solve(system, speed_kmh=v, f=f_old).psd(c) for c in m["channels"]])
        old = np.sqrt(np.stack([band_integral(f_old, p_old, (b1, b2)) for _fc, b1, b2 in bands], axis=-1))
        old_err = max(old_err, float(np.max(np.abs(old / ref - 1))))
    assert old_err > 1e-2, old_err  # the old grid would fail the 1 % check


def test_too_few_nodes_is_a_clear_error():
    from freqsolver.errors import ModelInputError

    with pytest.raises(ModelInputError, match="at least 4 nodes per band"):
        band_nodes_per_band(third_octave(1.0, 80.0), 79)
