"""verify.moving_frame: the line fit, its interval, and the stationary-assumption error.

A known model, synthesised, estimated, compared with named tolerances: sinusoids at known
frequencies in seeded white noise of known PSD; the band ratios against an independent
reference computation of the moving-frame method.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from freqsolver import load_system
from verify.bands import third_octave_bands
from verify.moving_frame import fit_lines, line_interval, stationary_error, window_enbw

FS = 1000.0


def test_fit_lines_recovers_exact_sinusoids():
    t = np.arange(4000) / FS
    freqs = np.array([46.296, 92.593])
    A = np.array([3.0 * np.exp(0.7j), 0.5 * np.exp(-2.1j)])
    # a static offset and a drift 1e4 x the weaker line, as a car body's displacement carries
    x = sum((a * np.exp(2j * np.pi * f * t)).real for a, f in zip(A, freqs)) + 5e3 + 300.0 * t
    A_est, resid = fit_lines(x, FS, freqs)
    np.testing.assert_allclose(A_est, A, rtol=0, atol=1e-9)  # least squares: exact to round-off (x ~ 6e3)
    np.testing.assert_allclose(resid, 5e3 + 300.0 * t, rtol=0, atol=1e-9)  # only the lines are removed


def test_line_interval_coverage_in_white_noise():
    """|A_est| of a line in white noise of one-sided PSD S over T falls in line_interval with the stated
    probability: 400 seeded records, coverage within the binomial 99.9 % range of 0.95."""
    rng = np.random.default_rng(12)
    T, S, amp, f0, conf = 2.0, 1e-3, 0.03, 46.3, 0.95
    n = int(T * FS)
    t = np.arange(n) / FS
    sigma = np.sqrt(S * FS / 2)  # white noise of one-sided PSD S: variance S fs/2
    lo, hi = line_interval(amp, S, T, conf, window_enbw("hann", n))
    inside = 0
    trials = 400
    for _ in range(trials):
        x = amp * np.cos(2 * np.pi * f0 * t + 0.3) + rng.normal(0, sigma, n)
        A_est, _ = fit_lines(x, FS, np.array([f0]))
        inside += lo <= abs(A_est[0]) <= hi
    k_lo, k_hi = stats.binom.ppf([0.0005, 0.9995], trials, conf)
    assert k_lo <= inside <= k_hi, (inside, k_lo, k_hi)


def test_hann_weighted_fit_keeps_low_frequency_leakage_out_of_the_line():
    """A 1 Hz motion 2e5 x stronger than a 46.3 Hz line (a car body's displacement): plain least squares
    (rectangular window, sidelobes ~1/(pi T df)) misreads the line by tens of percent; the Hann-weighted
    fit reads it to 1e-4 (sidelobes ~(T df)^-3)."""
    t = np.arange(int(20.3 * FS)) / FS  # not a whole number of periods of either
    line = 5e-9 * np.cos(2 * np.pi * 46.3 * t + 1.0)
    x = line + 1e-3 * np.sin(2 * np.pi * 1.07 * t + 0.4)
    A_box, _ = fit_lines(x, FS, np.array([46.3]), window="boxcar")
    A_hann, _ = fit_lines(x, FS, np.array([46.3]))
    assert abs(abs(A_box[0]) / 5e-9 - 1) > 0.1
    assert abs(A_hann[0] - 5e-9 * np.exp(1j)) < 1e-4 * 5e-9
    assert window_enbw("hann", 10_000) == pytest.approx(1.5, rel=1e-3) and window_enbw("boxcar", 10) == 1.0


def test_line_interval_without_a_line_is_rayleigh():
    lo, hi = line_interval(0.0, 2e-3, 10.0, 0.9)
    h = 2 * 2e-3 / 10.0 / 2
    np.testing.assert_allclose([lo, hi], np.sqrt(stats.chi2.ppf([0.05, 0.95], 2) * h), rtol=1e-12)


@pytest.fixture(scope="module")
def error_table():
    bands = third_octave_bands(30.0, 80.0, rule="centres")  # 31.6 ... 79.4 Hz
    return bands, stationary_error(load_system(), (10.0, 250.0), bands, channels=("contact1.force", "carbody.bounce.acc"))


def test_stationary_error_vanishes_at_low_speed(error_table):
    """At 10 km/h the track's waves are barely convected; what remains is the bay average of the
    moving wheel against the stationary start position (<= 1.2 % in the force: 0.05 dB)."""
    _, err = error_table
    for ch in err["channels"]:
        assert err["max_db"][ch][0] < 0.1, (ch, err["max_db"][ch][0])


def test_stationary_error_at_250_kmh_matches_the_reference_computation(error_table):
    """contact1.force moving/stationary band power at 31.6-79.4 Hz from an independent implementation of
    the method (shared/notes/moving-frame.md: 1.091, 0.548, 0.936, 1.400, 0.809; the twin measured
    1.09, 0.52-0.55, 0.87-0.95, 1.40, 0.81). Tolerance 0.03: the reference's quadrature (h = 0.05 rad/m,
    kappa <= 60) and its mid-span start against ours (wheel 1 at the layout's offset)."""
    bands, err = error_table
    assert [round(b.fc, 1) for b in bands] == [31.6, 39.8, 50.1, 63.1, 79.4]
    np.testing.assert_allclose(err["ratio"]["contact1.force"][1], [1.091, 0.548, 0.936, 1.400, 0.809], atol=0.03)
    assert err["speeds_kmh"] == [10.0, 250.0]


@pytest.mark.parametrize("dof", [4.0, 8.0, 30.0])
def test_line_interval_with_estimated_background_matches_f_and_student_t(dof):
    """With the background estimated on ``dof`` degrees of freedom, line_interval's mixture is exact at both
    ends: no line, |A_est|^2 / h = 2 F(2, dof); a strong line (nc = 1e6), |A_est| = A + sqrt(h) t_dof to
    first order in sqrt(h) / A (second-order term ~ t^2 sqrt(h) / (2 A) < 0.3 % of sqrt(h))."""
    S, T, conf, enbw = 2e-3, 10.0, 0.99, 1.5
    h = S * enbw / T
    lo, hi = line_interval(0.0, S, T, conf, enbw, dof)
    f_lo, f_hi = stats.f.ppf([0.005, 0.995], 2, dof)
    assert lo**2 / h == pytest.approx(2 * f_lo, rel=1e-3) and hi**2 / h == pytest.approx(2 * f_hi, rel=1e-3)
    amp = math.sqrt(1e6 * h)
    lo, hi = line_interval(amp, S, T, conf, enbw, dof)
    t = stats.t.ppf(0.995, dof)
    assert (hi - amp) / math.sqrt(h) == pytest.approx(t, abs=1e-2 * t)
    assert (amp - lo) / math.sqrt(h) == pytest.approx(t, abs=1e-2 * t)


@pytest.mark.parametrize("nc", [5e4, 2e5, 4.5e6])
def test_mixed_ncx2_normal_limit_of_a_strong_line_matches_the_exact_series(nc, monkeypatch):
    """Above _RICE_NORMAL_NC the mixture's nodes use the Rice law's normal limit (cdf error <= 0.06 / nc,
    measured): the amplitude quantiles agree with the exact non-central chi-square series to 1e-7 relative
    (the cdf error 0.06 / 1e5 moves a quantile of sqrt(q) ~ nu by < 1e-6 sigma, sigma / nu < 3e-3)."""
    from verify import moving_frame as mf

    fast = mf._mixed_ncx2_ppf([0.0005, 0.005, 0.995, 0.9995], nc, 7.8)
    monkeypatch.setattr(mf, "_RICE_NORMAL_NC", math.inf)
    exact = mf._mixed_ncx2_ppf([0.0005, 0.005, 0.995, 0.9995], nc, 7.8)
    assert np.sqrt(fast) == pytest.approx(np.sqrt(exact), rel=1e-7)
