"""Bands, band powers, and the comparison's intervals: coverage over many seeds for Gaussian and random-phase
synthesis, exact moments against Monte Carlo, the pytest helper and whole-log comparison.

The synthetic logs are what the time twin logs look like: a sum of lines at ``k df_L`` (a profile period a
little longer than the record, ``L = 1.08 n`` samples) with the line variances ``S(f_k) df_L`` of a known
response PSD (a 1-DOF oscillator, 10 Hz, 5 % damping), with uniform random phases (``random_phase``) or
normal cosine and sine amplitudes (``gaussian``), made by one inverse FFT per record. Every statistical test
is seeded (deterministic); its tolerance is derived next to the number.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.fft as sfft
import scipy.stats as st

from freqsolver.errors import ModelInputError
from tests.tolerances import assert_rel
from verify.bands import (Band, band_bins, band_dof, band_power_analytic, band_power_estimate, integrate_loglog,
                          interp_loglog, third_octave_bands, user_bands)
from verify import compare
from verify.compare import analysis_frequencies, band_moments, compare_channel, compare_log, min_pass_rate_for
from verify.testing import assert_psd_agrees
from verify.welch import SpectralEstimate, WelchSettings, equivalent_dof, n_segments, settings_for, welch

FS = 128.0
N_REC = 8192                      # 64 s
L_PER = int(round(1.08 * N_REC))  # synthesis period [samples]: the record is 93 % of it
DF_L = FS / L_PER                 # line spacing [Hz]
F_RANGE = (2.0, 40.0)
SETTINGS = settings_for(FS, F_RANGE[0], n_samples=N_REC)  # Hann 256, 50 %: df = 0.5 Hz, K = 63


def psd_1dof(f, fn=10.0, zeta=0.05, level=1.0):
    r = np.asarray(f, dtype=float) / fn
    return level / ((1 - r**2) ** 2 + (2 * zeta * r) ** 2)


def synth(method: str, R: int, rng, n: int = N_REC, L: int = L_PER, S=psd_1dof, f_max: float = 50.0):
    """R records of n samples: lines m FS/L, m = 1 .. f_max L/FS, variance S(f_m) FS/L each."""
    m = np.arange(1, int(f_max * L / FS) + 1)
    u = S(m * FS / L) * (FS / L)
    X = np.zeros((R, L // 2 + 1), dtype=complex)
    if method == "random_phase":
        X[:, m] = np.sqrt(2 * u) * np.exp(1j * rng.uniform(0, 2 * np.pi, (R, m.size))) * (L / 2)
    else:
        z = rng.standard_normal((R, 2, m.size))
        X[:, m] = np.sqrt(u) * (z[:, 0] - 1j * z[:, 1]) * (L / 2)
    return sfft.irfft(X, n=L, axis=-1)[:, :n]


def rows(est: SpectralEstimate):
    """The records of a batched estimate as single estimates."""
    return [SpectralEstimate(f=est.f, psd=p, settings=est.settings, n_samples=est.n_samples,
                             n_segments=est.n_segments, dof=est.dof) for p in est.psd]


# --------------------------------------------------------------------------- bands
def test_third_octave_centres_and_edges():
    bands = third_octave_bands(1.0, 80.0, rule="centres")
    nominal = [1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8, 10, 12.5, 16, 20, 25, 31.5, 40, 50, 63, 80]
    assert [b.nominal for b in bands] == nominal
    for b, nom in zip(bands, nominal):
        assert abs(b.fc / nom - 1) < 0.01                     # exact base-10 centres vs the nominal labels
        assert_rel(b.f2 / b.f1, 10**0.1, 1e-12, "1/3 octave")
        assert_rel(math.sqrt(b.f1 * b.f2), b.fc, 1e-12, "geometric centre")
    for a, b in zip(bands, bands[1:]):
        assert_rel(a.f2, b.f1, 1e-12, "contiguous")
    inside = third_octave_bands(1.0, 80.0)  # default rule: both edges inside the range
    assert [b.nominal for b in inside] == nominal[1:-1]
    assert inside[0].f1 >= 1.0 and inside[-1].f2 <= 80.0 and bands[0].f1 < 1.0 and bands[-1].f2 > 80.0
    assert Band(fc=10.0, f1=8.9, f2=11.2).label == "10 Hz"


def test_user_bands():
    ub = user_bands([(2.0, 3.0), (10, 20)])
    assert [(b.f1, b.f2) for b in ub] == [(2.0, 3.0), (10.0, 20.0)]
    assert_rel([b.fc for b in ub], [math.sqrt(6.0), math.sqrt(200.0)], 1e-15, "fc")
    assert ub[1].width == 10.0
    for bad in ([(3.0, 2.0)], [(0.0, 1.0)], [(1.0,)], "12"):
        with pytest.raises(ModelInputError):
            user_bands(bad)


def test_band_power_of_flat_psd_and_power_laws():
    s = WelchSettings(fs=100.0, nperseg=200, noverlap=100)  # df = 0.5 Hz
    level = 3e-4
    est = SpectralEstimate(f=s.frequencies(), psd=np.full(s.nf, level), settings=s, n_samples=2000,
                           n_segments=n_segments(s, 2000), dof=equivalent_dof(s, 2000))
    j0, j1, lo, hi = band_bins(s, (10.0, 15.0))          # centres 10.0 .. 14.5 Hz: 10 bins, span 9.75-14.75
    assert (j0, j1, lo, hi) == (20, 29, 9.75, 14.75)
    p, dof = band_power_estimate(est, (10.0, 15.0))
    assert_rel(p, level * (hi - lo), 1e-14, "flat band power = level x realised width")
    assert_rel(dof, band_dof(s, 2000, np.ones(10)), 1e-12, "flat weights")
    assert band_power_estimate(est, (10.0, 10.4))[1] == pytest.approx(est.dof, rel=1e-12)  # one bin
    with pytest.raises(ModelInputError):
        band_power_estimate(est, (10.1, 10.4))          # no bin centre inside: a longer nperseg is needed
    f = np.geomspace(1.0, 100.0, 9)                      # coarse grid
    assert_rel(band_power_analytic(f, np.full(9, level), Band(fc=5.0, f1=2.0, f2=13.0)), level * 11, 1e-14, "flat")
    assert_rel(band_power_analytic(f, 7.0 * f**-4, (2.0, 13.0)), 7.0 / 3 * (2.0**-3 - 13.0**-3), 1e-12, "f^-4")
    assert_rel(integrate_loglog(f, 2.0 / f, 3.0, 30.0), 2.0 * math.log(10.0), 1e-12, "f^-1")
    assert_rel(interp_loglog(f, f**2.5, [1.7, 42.0]), np.array([1.7, 42.0]) ** 2.5, 1e-12, "log-log")


# --------------------------------------------------------------------------- coverage
@pytest.fixture(scope="module")
def logs():
    """300 Gaussian and 300 random-phase records and their Welch estimates (the same seeds' records)."""
    out = {}
    for method, seed in (("gaussian", 101), ("random_phase", 202)):
        out[method] = rows(welch(synth(method, 300, np.random.default_rng(seed)), SETTINGS))
    return out


def _coverage(ests, f_ana, S_ana, **kw):
    res = [compare_channel(e, f_ana, S_ana, bands="third_octave", f_range=F_RANGE, **kw) for e in ests]
    return np.array([[b.passed for b in r.bands] for r in res]), res


@pytest.mark.parametrize("method", ["gaussian", "random_phase"])
def test_interval_coverage_matches_confidence(logs, method):
    """Over 300 seeds x 12 bands (2.5-31.5 Hz, 1-14 bins each) the fraction of intervals that contain the
    truth equals the claimed confidence, at 90 % (power to see a wrong width) and at 99 %. Bands of one
    record share only a few edge lines: ~3600 independent trials, binomial sd sqrt(p(1-p)/3600) = 0.50 %
    (90 %) and 0.17 % (99 %); the tolerance is 5 sd (a correct interval fails with p < 1e-6). Measured
    (these seeds): Gaussian 0.898 / 0.989, random phase 0.899 / 0.986; over 3000 seeds and record/period
    ratios 1.0, 0.93, 0.5: 0.897-0.902 at 90 %, 0.989-0.990 (Gaussian) and 0.9875-0.990 (random phase)
    at 99 % (the random-phase band power has a slight negative skew, -0.1 .. -0.35, that the matched
    chi-square does not carry: 1.0-1.25 % instead of 1 % fall outside)."""
    f_ana = analysis_frequencies(SETTINGS, F_RANGE, line_spacing_hz=DF_L)
    S_ana = psd_1dof(f_ana)
    for conf in (0.90, 0.99):
        passed, res = _coverage(logs[method], f_ana, S_ana, confidence=conf, method=method, line_spacing_hz=DF_L)
        assert passed.shape == (300, 12)
        sd = math.sqrt(conf * (1 - conf) / passed.size)
        assert abs(passed.mean() - conf) < 5 * sd, (method, conf, passed.mean())
    dof = np.array([b.dof for b in res[0].bands])
    nb = np.array([b.n_bins for b in res[0].bands])
    if method == "gaussian":
        # a continuous-spectrum Gaussian interval (no line spacing) is the same to 1 %: the dof do not depend
        # on the spacing of Gaussian lines (continuum_spacing)
        f2 = analysis_frequencies(SETTINGS, F_RANGE)
        c = compare_channel(logs[method][0], f2, psd_1dof(f2), bands="third_octave", f_range=F_RANGE)
        assert_rel([b.dof for b in c.bands], dof, 0.01, "continuous vs line dof")
        # close to the locally-white band dof except where the resonance is narrower than the window's reach
        assert np.all(dof <= 1.1 * equivalent_dof(SETTINGS, N_REC) * nb)
    else:
        # random phase: 5-10x the Gaussian dof (line powers are fixed; only the window/edge mixing scatters)
        ref = compare_channel(logs[method][0], f_ana, S_ana, bands="third_octave", f_range=F_RANGE,
                              method="gaussian", line_spacing_hz=DF_L)
        ratio = dof / np.array([b.dof for b in ref.bands])
        assert np.all(ratio > 3) and np.median(ratio) > 5, ratio


def test_chi_square_interval_is_conservative_for_random_phase(logs):
    """The fallback (the Gaussian interval on a random-phase log) covers more than it claims: measured 99.9 %
    at 90 % (the test above would reject it as an interval for random phase: 10 points off)."""
    f_ana = analysis_frequencies(SETTINGS, F_RANGE)
    passed, _ = _coverage(logs["random_phase"], f_ana, psd_1dof(f_ana), confidence=0.90, method="gaussian")
    assert passed.mean() >= 0.99


@pytest.mark.parametrize("method", ["gaussian", "random_phase"])
def test_exact_moments_against_monte_carlo(logs, method):
    """band_moments' mean and variance against the 300 records: z = (P - mu)/sqrt(V) pooled over 12 bands has
    mean 0 and mean square 1. Standard errors from the data: sd(z)/sqrt(3600) ~ 0.017 and
    sd(z^2)/sqrt(3600) ~ 0.024; tolerance 5 SE. (The Gaussian variance applied to random phase would give
    a mean square ~0.15, the random-phase variance applied to Gaussian ~7.)"""
    bands = third_octave_bands(*F_RANGE)
    f_ana = analysis_frequencies(SETTINGS, F_RANGE, line_spacing_hz=DF_L)
    S_ana = psd_1dof(f_ana)
    P = np.array([[band_power_estimate(e, b)[0] for b in bands] for e in logs[method]])
    mom = [band_moments(SETTINGS, N_REC, b, f_ana, S_ana, method=method, line_spacing_hz=DF_L) for b in bands]
    z = (P - np.array([m.mean for m in mom])) / np.sqrt([m.var for m in mom])
    z2 = z**2
    assert abs(z.mean()) < 5 * z.std() / math.sqrt(z.size), z.mean()
    assert abs(z2.mean() - 1) < 5 * z2.std() / math.sqrt(z.size), z2.mean()


def test_montecarlo_interval_agrees_with_exact(logs):
    """interval='montecarlo' (quantiles of 400 synthetic random-phase logs with the same lines) against the
    exact-moment interval: the dof from the Monte Carlo scatter has a relative sd sqrt(2/400) = 7 %, so
    within 35 %; the interval ends at 90 % are quantiles of 400 draws (sd of a 5 % quantile ~0.1 sd of the
    ratio): their widths agree within 30 %."""
    f_ana = analysis_frequencies(SETTINGS, F_RANGE, line_spacing_hz=DF_L)
    S_ana = psd_1dof(f_ana)
    e = logs["random_phase"][0]
    kw = dict(bands="third_octave", f_range=F_RANGE, confidence=0.9, method="random_phase", line_spacing_hz=DF_L)
    ex = compare_channel(e, f_ana, S_ana, **kw)
    mc = compare_channel(e, f_ana, S_ana, interval="montecarlo", rng=np.random.default_rng(5), n_mc=400, **kw)
    for a, b in zip(ex.bands, mc.bands):
        assert abs(b.dof / a.dof - 1) < 0.35, (a.band, a.dof, b.dof)
        assert abs((b.ci_hi - b.ci_lo) / (a.ci_hi - a.ci_lo) - 1) < 0.3
    with pytest.raises(ModelInputError):
        compare_channel(e, f_ana, S_ana, interval="montecarlo", **kw)  # no rng


def test_expected_ratio_is_the_leakage_only():
    """For a smooth spectrum the estimator's expectation equals the analytic band power to < 1e-3
    (b = expected_ratio); next to the resonance the window's leakage makes it up to ~5 %: folded into
    the interval, not reported as a failure. An estimate equal to the analytic PSD at the bins has a
    log-spectral distance ~0 (interpolation between lines df/35 apart: < 1e-3 dB) and an RMS ratio 1
    within the midpoint rule's error: df^2/24 S''/S integrated over the resonance (half-power width 2 bins)
    is 0.4 % in power, 0.2 % in RMS (measured 1.9e-3)."""
    f_ana = analysis_frequencies(SETTINGS, F_RANGE, line_spacing_hz=DF_L)
    flat = np.full(f_ana.size, 2.0)
    est = SpectralEstimate(f=SETTINGS.frequencies(), psd=psd_1dof(SETTINGS.frequencies()), settings=SETTINGS,
                           n_samples=N_REC, n_segments=n_segments(SETTINGS, N_REC), dof=equivalent_dof(SETTINGS, N_REC))
    c = compare_channel(est, f_ana, flat, bands="third_octave", f_range=F_RANGE, method="random_phase",
                        line_spacing_hz=DF_L)
    assert max(abs(b.expected_ratio - 1) for b in c.bands) < 1e-3
    c = compare_channel(est, f_ana, psd_1dof(f_ana), bands="third_octave", f_range=F_RANGE, method="random_phase",
                        line_spacing_hz=DF_L)
    assert max(abs(b.expected_ratio - 1) for b in c.bands) < 0.06
    assert 0 <= c.log_spectral_distance_db < 1e-3  # the analytic at the bins is log-log interpolated between lines
    assert abs(c.rms_ratio - 1) < 5e-3 and c.rms_ratio_ci[0] < c.rms_ratio < c.rms_ratio_ci[1]


# --------------------------------------------------------------------------- helper and whole log
LONG = 500 * 128  # 500 s


@pytest.fixture(scope="module")
def long_log():
    """One 500 s Gaussian record (K = 499 segments: 1/3-octave band dof ~1000-6500; ~270 lines per bin, so the
    moments come from the lag method)."""
    n = LONG
    x = synth("gaussian", 1, np.random.default_rng(77), n=n, L=int(1.08 * n))[0]
    return welch(x, settings_for(FS, F_RANGE[0], n_samples=n)), FS / int(1.08 * n)


def test_assert_psd_agrees_passes_and_names_the_failing_band(long_log):
    """At confidence 1 - 1e-7 a correct estimate passes all 12 bands (each fails with p = 1e-7); an analytic
    PSD 1.5x too high over the 10 Hz band's bins gives a ratio ~0.67 where the band's interval is +-18 %
    wide (dof ~1750: 5.3 sd = 18 %): it fails, and only it."""
    est, dfl = long_log
    conf = 1 - 1e-7
    res = assert_psd_agrees(est, psd_1dof, f_range=F_RANGE, confidence=conf, line_spacing_hz=dfl)
    assert res.passed and res.pass_rate == 1.0 and len(res.bands) == 12
    res2 = assert_psd_agrees(est, (est.f[1:], psd_1dof(est.f[1:])), f_range=F_RANGE, confidence=conf)
    assert res2.passed
    _, _, lo, hi = band_bins(est.settings, (8.91, 11.22))

    def wrong(f):
        f = np.asarray(f)
        return psd_1dof(f) * np.where((f >= lo) & (f < hi), 1.5, 1.0)

    with pytest.raises(AssertionError) as exc:
        assert_psd_agrees(est, wrong, f_range=F_RANGE, confidence=conf, line_spacing_hz=dfl, channel="wheel1")
    msg = str(exc.value)
    assert "wheel1" in msg and "1 of 12 bands" in msg and "99.99999 %" in msg
    fail_rows = [ln for ln in msg.splitlines() if ln.endswith("FAIL")]
    assert len(fail_rows) == 1 and fail_rows[0].split()[:2] == ["10", "Hz"]
    assert 0.55 < float(fail_rows[0].split()[4]) < 0.8  # the ratio column
    # a caller can tolerate one band in twelve
    ok = assert_psd_agrees(est, wrong, f_range=F_RANGE, confidence=conf, line_spacing_hz=dfl, min_pass_rate=11 / 12)
    assert ok.pass_rate == pytest.approx(11 / 12)


def test_compare_log_channels_and_verdict():
    """Two channels (x and 2x): right analytic PSDs pass; a channel compared with a spectrum 4x too small
    fails every band; mappings of (f, psd) pairs work the same as the callable.

    One 64 s random-phase record (the module's N_REC, L_PER: the claims are about compare_log's channels and
    verdict, not about record length; a 500 s record made its few-bin tail kernels cost 15 s). Its RMS ratio
    over 2-40 Hz scatters with sd 0.0122 (measured over 400 seeds of this record length; 0.0043 at 500 s,
    where the tolerance was 0.02): 0.06 is 5 sd. Against the 4x-too-small spectrum the lowest interval end
    of any band is 2.63 over those 400 seeds (3.0 for this seed), far above 1: every band fails."""
    x = synth("random_phase", 1, np.random.default_rng(78))[0]
    sig = {"a": x, "b": 2 * x}
    scale = {"a": 1.0, "b": 4.0}
    dfl = DF_L
    kw = dict(f_range=F_RANGE, confidence=1 - 1e-7, method="random_phase", line_spacing_hz=dfl, mode="fixed")
    comp = compare_log(sig, FS, lambda ch, f: scale[ch] * psd_1dof(f), **kw)
    assert comp.passed and comp.mode == "fixed" and comp.method == "random_phase" and list(comp.channels) == ["a", "b"]
    assert comp.channels["b"].rms_ratio == pytest.approx(1.0, abs=0.06) and comp.pass_rate == 1.0
    assert comp.settings.nperseg == 256
    bad = compare_log(sig, FS, {"a": psd_1dof, "b": psd_1dof}, **kw)
    assert not bad.passed and bad.channels["a"].passed and bad.channels["b"].pass_rate == 0.0
    f = analysis_frequencies(comp.settings, F_RANGE, line_spacing_hz=dfl)
    pairs = compare_log(sig, FS, {ch: (f, scale[ch] * psd_1dof(f)) for ch in sig}, **kw)
    assert [b.ratio for b in pairs.channels["b"].bands] == [b.ratio for b in comp.channels["b"].bands]
    with pytest.raises(ModelInputError):
        compare_log(sig, FS, lambda ch, f: psd_1dof(f), f_range=F_RANGE, method="random_phase")  # no line spacing


@pytest.mark.parametrize("method", ["gaussian", "random_phase"])
def test_lag_method_equals_banded_kernel(monkeypatch, method):
    """The long-record (lag) form of the moments against the banded line kernel on the same 64 s records:
    it leaves out only the correlation across the synthesis period, which the record (93 % of a period)
    sees in its last lags: measured 1.4e-4 (Gaussian) and 1.3e-3 (random phase) of the variance at the
    resonance; tolerances 1e-3 and 5e-3. Means agree to 1e-6 (quadrature at 1/32 bin vs the lines)."""
    f_ana = analysis_frequencies(SETTINGS, F_RANGE, line_spacing_hz=DF_L)
    S_ana = psd_1dof(f_ana)
    bands = [*third_octave_bands(*F_RANGE), F_RANGE]
    exact = [band_moments(SETTINGS, N_REC, b, f_ana, S_ana, method=method, line_spacing_hz=DF_L) for b in bands]
    monkeypatch.setattr(compare, "EXACT_BUDGET", 0)
    lag = [band_moments(SETTINGS, N_REC, b, f_ana, S_ana, method=method, line_spacing_hz=DF_L) for b in bands]
    assert_rel([m.mean for m in lag], [m.mean for m in exact], 1e-6, "mean")
    for a, b in zip(lag, exact):
        assert abs(a.var / b.var - 1) < (1e-3 if method == "gaussian" else 5e-3), (a, b)


def test_min_pass_rate_for_multiplicity():
    """18 bands at 99 %: a correct channel has Binomial(18, 0.01) false failures; allowing m of them keeps the
    false-alarm probability below 1e-3."""
    r = min_pass_rate_for(18, 0.99, 1e-3)
    m = round((1 - r) * 18)
    assert m == 2 and st.binom.sf(m, 18, 0.01) <= 1e-3 < st.binom.sf(m - 1, 18, 0.01)
    assert min_pass_rate_for(1, 0.99, 0.5) == 1.0


def test_band_without_bins_raises_or_is_skipped():
    """A 1/3-octave band narrower than a bin (2.5 Hz band, 0.58 Hz wide, with df = 2 Hz) is an error unless
    the caller asks to skip it; the skipped bands are listed."""
    s = WelchSettings(fs=FS, nperseg=64, noverlap=32)
    est = welch(synth("gaussian", 1, np.random.default_rng(9), n=2048, L=2212)[0], s)
    f_ana = analysis_frequencies(s, (4.0, 40.0))
    with pytest.raises(ModelInputError):
        compare_channel(est, f_ana, psd_1dof(f_ana), bands="third_octave", f_range=(4.0, 40.0))
    c = compare_channel(est, f_ana, psd_1dof(f_ana), bands="third_octave", f_range=(4.0, 40.0), unresolved="skip")
    assert [b.label for b in c.skipped_bands] == ["5 Hz"] and len(c.bands) == 8  # 6.3 .. 31.5 Hz


def test_span_powers_equal_integrate_loglog_bit_for_bit():
    """The one-pass analytic band powers equal integrate_loglog span by span, bit for bit
    (the same element-wise arithmetic, one sum per span), on a baseline spectrum with
    resonances and valleys, with zeros in it, and bad spans raise integrate_loglog's error."""
    from freqsolver import load_system, solve

    res = solve(load_system(), speed_kmh=250, f=np.geomspace(0.5, 100.0, 1500))
    rng = np.random.default_rng(4)
    for ch in ("carbody.bounce.acc", "contact1.force", "rail2.vel", "irregularity3.disp"):
        S = res.psd(ch).copy()
        if ch == "rail2.vel":
            S[300:420] = 0.0  # trapezoid fall-back segments
        e = np.sort(rng.uniform(0.5, 100.0, 40))
        spans = [(0, 0, float(a), float(b)) for a, b in zip(e[::2], e[1::2])]
        spans += [(0, 0, 0.5, 100.0), (0, 0, float(res.f[7]), float(res.f[8])), (0, 0, 1.0, 80.0)]
        one = compare._span_powers(res.f, S, spans)
        ref = np.array([integrate_loglog(res.f, S, sp[2], sp[3]) for sp in spans])
        assert np.array_equal(one, ref), ch
    with pytest.raises(ModelInputError):
        compare._span_powers(res.f, res.psd("contact1.force"), [(0, 0, 0.1, 2.0)])
