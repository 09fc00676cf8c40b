"""Irregularity spectra: closed-form variances, the Omega -> f conversion, tables."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.integrate as si

from freqsolver import ModelInputError
from freqsolver.spectra import GermanSpectrum, TabulatedSpectrum, german_high, german_low, temporal_psd
from tests.tolerances import assert_rel

QUAD_RTOL = 1e-9  # adaptive quadrature of a smooth rational function, epsrel 1e-12


def test_german_variance_closed_form():
    sp = german_low()
    expected = math.pi * sp.A_v * sp.Omega_c / (2 * sp.Omega_r * (sp.Omega_r + sp.Omega_c))
    assert_rel(sp.variance(), expected, 1e-14, "variance formula")
    num = si.quad(sp, 0, np.inf, epsrel=1e-12, epsabs=0, limit=200)[0]
    assert_rel(num, expected, QUAD_RTOL, "quadrature")


@pytest.mark.parametrize("speed_kmh", [100.0, 250.0, 300.0])
def test_temporal_psd_integrates_to_spatial_variance(speed_kmh):
    """int_f1^f2 S_r(f) df == int_{2 pi f1/v}^{2 pi f2/v} S_v dOmega (one-sided both)."""
    sp = german_high()
    v = speed_kmh / 3.6
    for band in ((0.2, 100.0), (1.0, 10.0)):
        num = si.quad(lambda f: temporal_psd(sp, np.array([f]), v)[0], *band, epsrel=1e-12, epsabs=0, limit=200)[0]
        exact = sp.variance((2 * np.pi * band[0] / v, 2 * np.pi * band[1] / v))
        assert_rel(num, exact, QUAD_RTOL, f"band {band}")
    total = sum(si.quad(lambda f: temporal_psd(sp, np.array([f]), v)[0], a, b, epsrel=1e-12, epsabs=0, limit=400)[0]
                for a, b in ((0, 1), (1, 100), (100, np.inf)))
    assert_rel(total, sp.variance(), QUAD_RTOL, "0..inf")


def test_baseline_rms_over_paper_band():
    """Conventions note: 0.2-100 Hz at 250 km/h is wavelengths 0.69-347 m, RMS about 4.0 mm."""
    sp = german_low()
    v = 250 / 3.6
    rms = math.sqrt(sp.variance((2 * np.pi * 0.2 / v, 2 * np.pi * 100 / v)))
    assert 3.9e-3 < rms < 4.1e-3


def test_tabulated_spectrum_reproduces_analytic(tmp_path):
    sp = german_low()
    W = np.geomspace(0.01, 20.0, 4000)
    p = tmp_path / "measured.csv"
    p.write_text("# a measured profile PSD\nOmega_rad_per_m,S_m2_per_rad_per_m\n"
                 + "\n".join(f"{float(w)!r},{float(s)!r}" for w, s in zip(W, sp(W))))
    tab = TabulatedSpectrum.from_csv(p)
    Wt = np.geomspace(0.02, 10.0, 77)
    # log-log linear interpolation of a smooth spectrum: error ~ (dlnW)^2 |d2 lnS/dlnW2| / 8 < 1e-6
    assert_rel(tab(Wt), sp(Wt), 1e-5, "interpolation")
    assert_rel(tab.variance((0.02, 10.0)), sp.variance((0.02, 10.0)), 1e-5, "variance")
    # cycles/m header: S_n = 2 pi S_Omega at n = Omega / 2 pi
    q = tmp_path / "cycles.csv"
    q.write_text("n_cycles_per_m,S_m2_per_cycle_per_m\n" + "\n".join(f"{float(w) / 2 / np.pi!r},{2 * np.pi * float(s)!r}" for w, s in zip(W, sp(W))))
    assert_rel(TabulatedSpectrum.from_csv(q)(Wt), sp(Wt), 1e-5, "cycles/m")


def test_tabulated_spectrum_refuses_to_extrapolate():
    tab = TabulatedSpectrum(np.array([0.1, 1.0]), np.array([1e-6, 1e-8]))
    with pytest.raises(ModelInputError, match="covers Omega"):
        tab(np.array([5.0]))
    with pytest.raises(ModelInputError):
        TabulatedSpectrum(np.array([1.0, 0.5]), np.array([1.0, 1.0]))


def test_power_law_segment_variance_is_exact():
    # S = W^-2 between 1 and 4: integral = 1 - 1/4
    tab = TabulatedSpectrum(np.array([1.0, 2.0, 4.0]), np.array([1.0, 0.25, 1 / 16]))
    assert_rel(tab.variance(), 0.75, 1e-13, "power law")
