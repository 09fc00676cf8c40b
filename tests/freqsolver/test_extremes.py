"""Vanmarcke's law of the largest value against exact Monte Carlo, and its Davenport/Rice limit.

The Monte Carlo is independent of the module: seeded Gaussian records made here by an inverse FFT of
circular complex normal coefficients with E|X_k|^2 = S(f_k) df (a stationary Gaussian process, periodic over
a period 1 s longer than the record), and the largest sample of each record.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats as st

from freqsolver.comfort import davenport_peak_factor, max_cdf, max_quantile
from freqsolver.errors import ModelInputError
from freqsolver.extremes import MaxLaw, max_law, spectral_moments, vanmarcke_cdf


def _osc3(f):
    """Narrow band: calibrate's osc3 channel (3 Hz, 5 % damping, f^-2 input above 2 Hz), 0.5-40 Hz."""
    r = f / 3.0
    H2 = np.abs((1 + 0.1j * r) / (1 - r**2 + 0.1j * r)) ** 2
    return np.where((f >= 0.5) & (f <= 40.0), H2 * 1e-6 / (1 + (f / 2.0) ** 2), 0.0)


def _flat(f):
    """Broad band: white between 2 and 40 Hz (q = 0.46)."""
    return np.where((f >= 2.0) & (f <= 40.0), 1.0, 0.0)


def _maxima(psd, T, fs, R, seed):
    n, N = int(T * fs), int((T + 1.0) * fs)
    f = np.arange(N // 2 + 1) * fs / N
    S = psd(f)
    sd = np.sqrt(S * fs / N) / 2 * N  # Re(X e^{i theta}) has variance |X|^2/2; irfft's 2/N on each line
    rng = np.random.default_rng(seed)
    out = np.empty(R)
    for i in range(0, R, 500):
        r = min(500, R - i)
        X = (rng.standard_normal((r, f.size)) + 1j * rng.standard_normal((r, f.size))) * sd
        out[i:i + r] = np.fft.irfft(X, n=N, axis=1)[:, :n].max(axis=1)
    return out, f, S


@pytest.mark.parametrize("psd,T,fs", [(_osc3, 20.0, 128.0), (_flat, 5.0, 512.0)], ids=["narrow_osc3", "broad_flat"])
def test_vanmarcke_quantiles_against_monte_carlo(psd, T, fs):
    """3000 seeded records: the empirical 5, 50 and 95 % quantiles of the largest sample against Vanmarcke's
    (moments of the sampled record). The empirical p-quantile has the standard deviation
    sqrt(p (1 - p) / R) / pdf(q_p) (pdf from the law itself, a central difference): we require 4 of them.
    The 99 % interval's covered count lies in the binomial acceptance region of 0.99 (two-sided tail 1e-4).
    For the narrow band (q = 0.22) the Poisson law (no clumping correction) must miss the median by more than
    4 sd: the correction is what makes the law right there."""
    R = 3000
    mx, f, S = _maxima(psd, T, fs, R, 11)
    law = max_law(f, S, T, dt=1 / fs)
    for p in (0.05, 0.5, 0.95):
        qv, qe = law.quantile(p), float(np.quantile(mx, p))
        h = 1e-3 * law.sigma
        pdf = float(law.cdf(qv + h) - law.cdf(qv - h)) / (2 * h)
        sd = math.sqrt(p * (1 - p) / R) / pdf
        assert abs(qv - qe) < 4 * sd, (p, qv, qe, sd)
        if psd is _osc3 and p == 0.5:
            assert abs(float(max_quantile(p, law.sigma, law.nu0T)) - qe) > 4 * sd
    lo, hi = law.quantile([0.005, 0.995])
    k = int(np.sum((mx >= lo) & (mx <= hi)))
    assert st.binom.ppf(5e-5, R, 0.99) <= k <= st.binom.isf(5e-5, R, 0.99), k
    assert (law.q < 0.3) if psd is _osc3 else (0.4 < law.q < 0.5)


def test_davenport_limit_of_a_broadband_process():
    """For a broadband process and a long run the clumping fraction 1 - exp(-sqrt(2 pi) q^1.2 r) -> 1 at the
    levels of the maximum, and Vanmarcke's law becomes Poisson's (Davenport): at q = 0.9, nu0 T = 1e5 the
    quantiles (r ~ 4.6-5.3) agree to 1e-4 relative (the clumping and start terms are exp(-sqrt(2 pi) 0.88
    4.6) = 4e-5 and exp(-r^2/2) = 2.5e-5 of ln F), and Vanmarcke's mean, integrated, equals Davenport's mean
    peak factor to its asymptotic order (its next term is O(1/(2 ln nu0T)^(3/2)) = 0.8 % of the mean here;
    we require 1 %). With q = 0.1 (narrow), the same run's median is lower than Poisson's by more than 1 %."""
    from scipy.integrate import quad

    n, q = 1e5, 0.9
    for p in (0.01, 0.5, 0.99):
        assert abs(MaxLaw(1.0, n, q, 1.0).quantile(p) / float(max_quantile(p, 1.0, n)) - 1) < 1e-4, p
    mean = quad(lambda r: 1 - float(vanmarcke_cdf(r, n, q)), 0, 12, points=[4.8], limit=200)[0]
    assert abs(mean / davenport_peak_factor(n)[0] - 1) < 0.01
    assert MaxLaw(1.0, n, 0.1, 1.0).quantile(0.5) < 0.99 * float(max_quantile(0.5, 1.0, n))


def test_sampled_moments_are_the_first_difference_variance():
    """m2 of the sampled record times (2 pi)^2 equals the variance of (x[i+1] - x[i]) / dt computed from the
    autocovariance, 2 (R(0) - R(dt)) / dt^2 with R(tau) = int S cos(2 pi f tau) df (to 1e-9), and tends to the
    continuous m2 as dt -> 0 (1 - (pi f dt)^2 / 3 ... : below 1e-5 at f dt < 2e-3)."""
    f = np.linspace(0, 60, 60001)
    S = _osc3(f)
    dt = 1 / 128
    m0, _, m2d = spectral_moments(f, S, dt)
    R0, R1 = np.trapezoid(S, f), np.trapezoid(S * np.cos(2 * np.pi * f * dt), f)
    assert abs((2 * math.pi) ** 2 * m2d / (2 * (R0 - R1) / dt**2) - 1) < 1e-9
    assert abs(spectral_moments(f, S, 1e-5)[2] / spectral_moments(f, S)[2] - 1) < 1e-5
    assert m0 == pytest.approx(R0, rel=1e-12)


def test_cdf_quantile_round_trip_and_bad_input():
    """quantile inverts cdf to 1e-9; cdf is 0 at and below 0 (no atom: the start term vanishes there); bad
    input is a ModelInputError naming the field."""
    L = MaxLaw(2.0, 3.0, 0.3, 20.0)
    p = np.array([1e-4, 0.005, 0.5, 0.995, 0.9999])
    np.testing.assert_allclose(L.cdf(L.quantile(p)), p, rtol=1e-9)
    assert float(L.cdf(0.0)) == 0.0 and float(L.cdf(-1.0)) == 0.0
    assert float(max_cdf(1e9, 1.0, 60.0)) == 1.0
    for bad in (0.0, 1.0, float("nan")):
        with pytest.raises(ModelInputError, match="p"):
            L.quantile(bad)
    with pytest.raises(ModelInputError, match="duration_s"):
        max_law(np.array([0.0, 1.0]), np.array([1.0, 1.0]), -1.0)


def _osc40(f):
    """Two modes: calibrate's osc40 channel (the f^-2 input's 1-2 Hz swell under a 40 Hz, 2 % resonance)."""
    r = f / 40.0
    H2 = np.abs((1 + 0.04j * r) / (1 - r**2 + 0.04j * r)) ** 2
    return np.where((f >= 0.667) & (f <= 120.0), H2 * 1e-6 / (1 + (f / 2.0) ** 2), 0.0)


def test_calibrated_law_covers_a_two_mode_spectrum():
    """The osc40 spectrum (q = 0.55, variance in the swell, crossings at 40 Hz), 10 s at 256 Hz: against 1500
    independent seeded records (3000 maxima: max x and -min x), the published law's 90 % interval covers
    far below the binomial acceptance region of 0.90 (measured 76 %), the Monte Carlo-fitted law's 90 % and
    99 % intervals lie inside the region of their level (tail 1e-4; the count of max and -min of one record
    are dependent, which widens the count's spread by at most sqrt 2: the region is widened so)."""
    from freqsolver.extremes import calibrated_law, gaussian_maxima

    f = np.linspace(0.5, 125, 20000)
    S = _osc40(f)
    law = calibrated_law(f, S, 10.0, 256.0, seed=1)
    V = max_law(f, S, 10.0, dt=1 / 256)
    mx = gaussian_maxima(f, S, 10.0, 256.0, 1500, np.random.default_rng(99))
    n = mx.size
    for c in (0.90, 0.99):
        a = (1 - c) / 2
        lo, hi = law.quantile([a, 1 - a])
        k = int(np.sum((mx >= lo) & (mx <= hi)))
        half = 3.9 * math.sqrt(2 * n * c * (1 - c))  # 3.9 sd: two-sided 1e-4; sqrt 2: max and min per record
        assert abs(k - n * c) <= half, (c, k / n)
    vlo, vhi = V.quantile([0.05, 0.95])
    assert np.sum((mx >= vlo) & (mx <= vhi)) < n * 0.9 - 3.9 * math.sqrt(2 * n * 0.09)
    assert 0.3 < law.theta < 0.8  # fewer independent excursions than zero crossings


def test_monte_carlo_rate_keeps_m2_and_halves_until_it_would_not():
    """The narrow osc3 spectrum (0.5-40 Hz) judged at 2048 Hz: the chosen rate keeps the sampled m2 within
    0.5 % of the 2048 Hz record's and is the lowest power-of-two fraction that does (the next halving loses
    more, or would put the spectrum's top above a quarter of the rate); a spectrum filling the band keeps fs."""
    from freqsolver.extremes import monte_carlo_rate

    f = np.linspace(0.0, 60.0, 6001)
    S = _osc3(f)
    fs = 2048.0
    r = monte_carlo_rate(f, S, fs)
    m2 = spectral_moments(f, S, 1 / fs)[2]
    assert r < fs and spectral_moments(f, S, 1 / r)[2] >= 0.995 * m2
    assert spectral_moments(f, S, 2 / r)[2] < 0.995 * m2 or r / 2 <= 2 * 40.0
    flat = np.where(f <= 60.0, 1.0, 0.0)
    assert monte_carlo_rate(f, flat, 128.0) == 128.0
