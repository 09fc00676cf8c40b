"""Welch wrapper: scaling (sine A^2/2, one-sided doubling, Parseval, DC/Nyquist), discard, cross-spectra,
coherence, settings, equivalent degrees of freedom (against Monte Carlo), window transform.

Every statistical test is seeded (deterministic); its tolerance is derived next to the number.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal as ss
import scipy.stats as st

from freqsolver.errors import ModelInputError
from tests.tolerances import assert_rel
from verify.bands import band_dof
from verify.welch import (SpectralEstimate, WelchSettings, coherence, cross_spectrum, enbw_bins, equivalent_dof,
                          n_segments, settings_for, welch, welch_covariance, window_response)

EPS = np.finfo(float).eps


# --------------------------------------------------------------------------- settings
def test_settings_validate_names_the_field():
    good = WelchSettings(fs=100.0, nperseg=256, noverlap=128)
    assert good.validate() is good and good.step == 128 and good.df == 100 / 256 and good.nf == 129
    bad = [dict(fs=0.0), dict(fs=float("nan")), dict(nperseg=2), dict(nperseg=256.0), dict(noverlap=256),
           dict(noverlap=-1), dict(window="no-such-window"), dict(detrend="quadratic"), dict(discard_s=-1.0)]
    for kw in bad:
        args = dict(fs=100.0, nperseg=256, noverlap=128) | kw
        with pytest.raises(ValueError) as exc:
            WelchSettings(**args)
        assert isinstance(exc.value, ModelInputError) and exc.value.field == next(iter(kw))


def test_settings_for_resolution_power_of_two_and_cap():
    # 4 bins below 1 Hz at 2 kHz: N >= 8000 -> 8192 (df = 0.244 Hz <= 0.25 Hz)
    s = settings_for(2000.0, 1.0)
    assert (s.nperseg, s.noverlap, s.window, s.detrend) == (8192, 4096, "hann", False)
    assert s.df <= 1.0 / 4
    # a 60 s log fits 28 segments: no cap
    s60 = settings_for(2000.0, 1.0, n_samples=120_000)
    assert s60.nperseg == 8192 and n_segments(s60, 120_000) == 28
    # a 10 s log: the resolution would leave 3 segments; the cap keeps >= 8 (N = 4096: K = 8, df = 0.49 Hz)
    s10 = settings_for(2000.0, 1.0, n_samples=20_000)
    assert s10.nperseg == 4096 and n_segments(s10, 20_000) >= 8 and s10.df > 0.25
    with pytest.raises(ModelInputError):
        settings_for(2000.0, 1.0, n_samples=20_000, strict=True)
    # the discard is subtracted before the cap: 40 s after discarding 5 s of a 45 s record
    sd = settings_for(2000.0, 0.5, n_samples=90_000, discard_s=5.0)
    assert sd.n_discard == 10_000 and n_segments(sd, 80_000) >= 8 and sd.nperseg == 16384


# --------------------------------------------------------------------------- scaling
def test_sine_peak_integrates_to_half_amplitude_squared():
    """A sine of amplitude A: sum psd df over the peak = A^2/2. By Parseval the windowed DFT's energy
    over all bins is (A^2/4) N sum w^2 for *any* frequency, so the sum is exact up to the part of the
    window spectrum beyond the summed bins: on a bin (integer cycles per segment) Hann puts it all in
    3 bins (round-off); off a bin, +-20 bins miss the Hann sidelobes beyond 20 bins, |W|^2 ~ d^-6, < 1e-7."""
    fs, N = 1000.0, 1024
    s = WelchSettings(fs=fs, nperseg=N, noverlap=N // 2)
    t = np.arange(64 * N) / fs
    A = 3.0
    for r, tol, half in ((100.0, 1e-12, 1), (100.37, 1e-7, 20)):
        est = welch(A * np.sin(2 * np.pi * r * fs / N * t + 0.3), s)
        j = np.arange(est.f.size)
        peak = np.abs(j - r) <= half
        assert_rel(np.sum(est.psd[peak]) * s.df, A**2 / 2, tol, f"peak at bin {r}")
        assert_rel(np.sum(est.psd) * s.df, A**2 / 2, 1e-12, "all bins")


def test_white_noise_one_sided_level_and_dc_nyquist():
    """White noise of variance sigma^2: interior bins average 2 sigma^2/fs (one-sided doubling); the DC and
    Nyquist bins are not doubled: sigma^2/fs. R = 64 records, N = 256 (K = 511, nu = 968): the mean of the
    R x 123 interior ratios has sd sqrt(2/nu x sum_q kappa(q)/kappa(0) / (R x 123)) = 7e-4 (kappa sums to
    2.0 kappa(0) for 50 % Hann), so 0.5 % is 7 sd; a DC or Nyquist ratio (nu/2 dof) averaged over R records
    has sd sqrt(4/nu/R) = 0.8 %: 6 % is 7 sd (and a doubled DC bin would be off by 100 %)."""
    fs, sigma, N = 50.0, 0.7, 256
    s = WelchSettings(fs=fs, nperseg=N, noverlap=N // 2)
    x = sigma * np.random.default_rng(2).standard_normal((64, 1 << 16))
    est = welch(x, s)
    level = 2 * sigma**2 / fs
    assert est.psd.shape == (64, N // 2 + 1) and est.f[-1] == fs / 2
    inner = est.psd[:, 3:-3] / level
    assert abs(inner.mean() - 1) < 5e-3, inner.mean()
    assert abs(est.psd[:, 0].mean() / (level / 2) - 1) < 0.06
    assert abs(est.psd[:, -1].mean() / (level / 2) - 1) < 0.06
    assert np.array_equal(est.dof_bins[[0, -1]], [est.dof / 2, est.dof / 2])


def test_parseval_variance_of_detrended_signal():
    """sum psd df = the window-weighted mean square of the detrended segments. For a stationary signal
    that is the variance up to the weighting's scatter: a filtered-noise record of 2^20 samples with a
    correlation time of ~10 samples has a relative sd of the weighted mean square ~ sqrt(2 x 10 / 2^20)
    = 0.4 %, so 1 % (the issue's figure) is 2.3 sd: the fixed seed was checked (-0.05 %). An offset of
    5 sigma is removed by detrend='constant' (and a constant alone integrates to c^2 exactly:
    DC not doubled, Hann's bin 1 doubled: (N/2)^2 + 2 (N/4)^2 = N sum w^2)."""
    fs, N = 200.0, 512
    s = WelchSettings(fs=fs, nperseg=N, noverlap=N // 2, detrend="constant")
    b, a = ss.butter(2, [5.0, 30.0], btype="band", fs=fs)
    x = ss.lfilter(b, a, np.random.default_rng(3).standard_normal(1 << 20))
    x = x + 5 * x.std()
    est = welch(x, s)
    assert_rel(np.sum(est.psd) * s.df, np.var(x), 0.01, "Parseval (detrended)")
    for c in (np.full(64 * N, 2.5), 2.5 * (-1.0) ** np.arange(64 * N)):  # DC and Nyquist
        e = welch(c, WelchSettings(fs=fs, nperseg=N, noverlap=N // 2))
        assert_rel(np.sum(e.psd) * s.df, 6.25, 1e-12, "constant / Nyquist tone")


def test_discard_removes_leading_samples():
    fs = 100.0
    x = np.random.default_rng(4).standard_normal(10_000)
    x[:150] += 50.0  # a start-up transient
    s = WelchSettings(fs=fs, nperseg=512, noverlap=256, discard_s=1.5)
    e = welch(x, s)
    ref = welch(x[150:], WelchSettings(fs=fs, nperseg=512, noverlap=256))
    assert e.n_samples == 9850 and e.n_segments == n_segments(s, 9850) == 37
    assert np.array_equal(e.psd, ref.psd)
    with pytest.raises(ModelInputError):
        welch(x[:600], s)  # 450 samples left: not one segment


def test_cross_spectrum_of_itself_is_psd_and_delay_phase():
    """S_xx from cross_spectrum == welch (same core); for y = x delayed by D samples S_xy = S_xx e^{-i w D}
    (the conj(X) Y convention) up to the window's edge effect ~D/N per bin."""
    fs, N, D = 100.0, 512, 3
    s = WelchSettings(fs=fs, nperseg=N, noverlap=N // 2)
    x = np.random.default_rng(5).standard_normal(50_000)
    c = cross_spectrum(x, x, s)
    w = welch(x, s)
    assert np.iscomplexobj(c.psd) and np.max(np.abs(c.psd.imag)) == 0.0
    assert_rel(c.psd.real, w.psd, 1e-13, "S_xx")
    y = np.concatenate([np.zeros(D), x[:-D]])
    cxy = cross_spectrum(x, y, s)
    k = slice(5, 60)
    phase_err = np.angle(cxy.psd[k] * np.exp(2j * np.pi * cxy.f[k] * D / fs))
    assert np.max(np.abs(phase_err)) < 0.05
    with pytest.raises(ModelInputError):
        c.ci()


def test_coherence_of_filtered_signal_is_one():
    """y = FIR(x), noise-free: coherence 1 except for the filter's run-in at each segment edge, a
    fraction ~(taps/N)^2 of the windowed energy: 1 - 1e-4 for 5 taps and N = 1024. Independent noise:
    almost all bins below the 99.9 % zero-coherence threshold."""
    fs, N = 100.0, 1024
    s = WelchSettings(fs=fs, nperseg=N, noverlap=N // 2)
    rng = np.random.default_rng(6)
    x = rng.standard_normal(100_000)
    y = ss.lfilter([1.0, -0.5, 0.25, 0.1, 0.05], [1.0], x)
    C = coherence(x, y, s)
    assert np.min(C.coherence[1:-1]) > 1 - 1e-4
    Cn = coherence(x, rng.standard_normal(x.size), s)
    thr = Cn.threshold(0.999)
    assert 0 < thr < 0.05 and np.mean(Cn.coherence[1:-1] > thr) < 0.01


# --------------------------------------------------------------------------- degrees of freedom
def test_equivalent_dof_no_overlap_exact_and_hann_50():
    s0 = WelchSettings(fs=1.0, nperseg=256, noverlap=0)
    assert equivalent_dof(s0, 256 * 40) == 80.0
    assert equivalent_dof(s0, 256 * 40 + 255) == 80.0  # trailing partial segment unused
    s = WelchSettings(fs=1.0, nperseg=256, noverlap=128)
    K = n_segments(s, 128 * 101)
    assert K == 100
    # rho_1 = 1/6 for Hann at 50 % (Harris 1978): nu = 2K / (1 + 2 (1 - 1/K) / 36)
    assert_rel(equivalent_dof(s, 128 * 101), 2 * K / (1 + 2 * (1 - 1 / K) / 36), 1e-12, "Hann 50 %")
    kap = welch_covariance(s, 128 * 101, 3)
    assert_rel(kap[0], 2 / equivalent_dof(s, 128 * 101), 1e-12, "kappa(0) = 2/nu")
    assert enbw_bins("hann", 256) == pytest.approx(1.5, rel=1e-12)
    assert enbw_bins("boxcar", 256) == pytest.approx(1.0, rel=1e-12)


def test_equivalent_dof_matches_monte_carlo_variance():
    """White noise, Hann 256, 50 %, K = 127: Var(S_hat)/S^2 = 2/nu per bin. R = 1500 records; the standard
    error of mean((S_hat/S - 1)^2) is taken from the spread of the per-record means (records are
    independent; bins within a record are not), ~0.4 %. The estimate must be within 5 SE of 2/nu and the
    no-overlap-correction value 2/(2K) must be rejected (it is 5.5 % away).

    Band sums of 16 bins: their dof is band_dof = 1994 (the covariance kappa summed over the band);
    the ENBW shortcut nu_bin x 16 / 1.5 = 2568 must be rejected (29 % too many dof)."""
    fs, N, n, R = 100.0, 256, 1 << 14, 1500
    s = WelchSettings(fs=fs, nperseg=N, noverlap=N // 2)
    nu, K = equivalent_dof(s, n), n_segments(s, n)
    r = welch(np.random.default_rng(11).standard_normal((R, n)), s).psd[:, 3:-3] / (2 / fs)
    per = np.mean((r - 1) ** 2, axis=1)
    v, se = per.mean(), per.std(ddof=1) / math.sqrt(R)
    assert se < 0.005 * 2 / nu
    assert abs(v / (2 / nu) - 1) < 5 * se / (2 / nu), (v * nu / 2, se * nu / 2)
    assert abs(v / (2 / (2 * K)) - 1) > 5 * se / (2 / (2 * K))
    nb = 16
    B = r[:, : (r.shape[1] // nb) * nb].reshape(R, -1, nb).mean(axis=-1)
    perb = np.mean((B - 1) ** 2, axis=1)
    vb, seb = perb.mean(), perb.std(ddof=1) / math.sqrt(R)
    nub = band_dof(s, n, np.ones(nb))
    assert abs(vb * nub / 2 - 1) < 5 * seb * nub / 2, (vb * nub / 2, seb * nub / 2)
    enbw_rule = nu * nb / enbw_bins("hann", N)
    assert abs(vb * enbw_rule / 2 - 1) > 5 * seb * enbw_rule / 2
    assert band_dof(s, n, [1.0]) == pytest.approx(nu, rel=1e-12)


def test_ci_coverage_per_bin():
    """The chi-square interval of SpectralEstimate.ci covers the true white-noise level in 90 % of bins.
    64 records x 123 interior bins, N = 256 (nu = 241); adjacent bins are correlated (kappa(1)/kappa(0) =
    0.46), so the effective count is ~7872/2: sd of the coverage ~ sqrt(0.09/3900) = 0.5 %: 3 % is 6 sd."""
    fs = 10.0
    s = WelchSettings(fs=fs, nperseg=256, noverlap=128)
    est = welch(np.random.default_rng(8).standard_normal((64, 1 << 14)), s)
    lo, hi = est.ci(0.90)
    S = 2 / fs
    cov = np.mean((lo[:, 3:-3] <= S) & (S <= hi[:, 3:-3]))
    assert abs(cov - 0.90) < 0.03, cov
    assert lo.shape == est.psd.shape and np.all(lo < est.psd) and np.all(est.psd < hi)


# --------------------------------------------------------------------------- window transform
@pytest.mark.parametrize("window", ["hann", "hamming", "blackman", "boxcar", ("tukey", 0.3)])
def test_window_response_equals_direct_dtft(window):
    N = 64
    w = ss.get_window(window, N, fftbins=True)
    d = np.concatenate([np.linspace(-9.5, 9.5, 77), [0.0, 1.0, -2.0, 1e-13]])
    direct = np.exp(-2j * np.pi * np.outer(d, np.arange(N)) / N) @ w
    got = window_response(window, N, d)
    assert np.max(np.abs(got - direct)) < 1e-12 * np.sum(w)


def test_estimate_is_read_only():
    s = WelchSettings(fs=10.0, nperseg=64, noverlap=32)
    e = welch(np.random.default_rng(9).standard_normal(1000), s)
    assert isinstance(e, SpectralEstimate) and e.n_segments == n_segments(s, 1000)
    with pytest.raises(ValueError):
        e.psd[0] = 1.0
    with pytest.raises(ModelInputError):
        welch(np.ones(1000) + 1j, s)
    assert st.chi2.ppf(0.5, e.dof) > 0  # dof usable by scipy
