"""The random-phase band power's fourth cumulant and its Johnson SU quantiles (verify.tails).

Independent checks: the cumulant formulas against a dense trace computation and against seeded Monte Carlo
over the phases of the same quadratic form; the SU moments against scipy.stats.johnsonsu; the band quantiles
against the empirical quantiles of synthetic logs (verify.calibrate's synthesis: the project's random-phase
irregularity through known transfer functions). Every draw is seeded.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats as st

from verify import calibrate as cal
from verify import compare as C
from verify import tails as T
from verify.bands import band_bins, third_octave_bands
from verify.welch import n_segments, settings_for, welch


def test_cumulants_against_dense_traces_and_monte_carlo():
    """A random 12 x 5 factor B: (k2, k3, k4) equal tr A^2, 2 tr A^3 and 6 tr A^4 - 12 sum (A^2)_kk^2 +
    3 sum |A_kl|^4 computed densely (1e-10), with the banded pairs argument too; and the sample cumulants of
    200000 seeded phase draws of w^H A w agree within 5 of their standard errors (k-statistics; the standard
    error of k4 estimated from the same draws by 20 batches). The two-line form 2|c| cos(theta) has
    kappa_4 = -6 |c|^4 exactly."""
    rng = np.random.default_rng(0)
    B = rng.standard_normal((12, 5)) + 1j * rng.standard_normal((12, 5))
    Af = B @ B.conj().T
    A = Af - np.diag(np.diag(Af))
    A2 = A @ A
    dense = (np.real(np.trace(A2)), 2 * np.real(np.trace(A2 @ A)),
             6 * np.real(np.trace(A2 @ A2)) - 12 * np.sum(np.real(np.diag(A2)) ** 2) + 3 * np.sum(np.abs(A) ** 4))
    np.testing.assert_allclose(T.cumulants(B), dense, rtol=1e-10)
    pairs = np.zeros((12, 11))
    for d in range(1, 12):
        pairs[:12 - d, d - 1] = np.abs(np.diagonal(Af, d)) ** 2
    np.testing.assert_allclose(T.cumulants(B, pairs), dense, rtol=1e-10)
    w = np.exp(2j * np.pi * rng.uniform(size=(200000, 12)))
    Q = np.real(np.einsum("rk,kl,rl->r", w.conj(), A, w))
    for order, ref in zip((2, 3, 4), dense):
        batches = [st.kstat(q, order) for q in Q.reshape(20, -1)]
        se = np.std(batches, ddof=1) / math.sqrt(20)
        assert abs(st.kstat(Q, order) - ref) < 5 * se, (order, st.kstat(Q, order), ref, se)
    c = 0.7 + 0.2j
    assert T.cumulants(np.array([[c, 0], [0, 1.0]]) @ np.array([[1.0, 0], [0, 0]]))[2] == pytest.approx(0.0)
    B2 = np.array([[1.0, 0.0], [0.3, 0.4j]])
    A2x = B2 @ B2.conj().T
    assert T.cumulants(B2)[2] == pytest.approx(-6 * abs(A2x[0, 1]) ** 4, rel=1e-12)


@pytest.mark.parametrize("a,b", [(-0.5, 2.0), (1.0, 3.0), (0.3, 1.2)])
def test_johnson_su_against_scipy(a, b):
    """The closed-form SU skewness/kurtosis equal scipy.stats.johnsonsu's (1e-10), and the fitted curve's
    standardised quantiles for those moments are scipy's (1e-8): the moment fit recovers (a, b)."""
    w, Om = math.exp(1 / b**2), a / b
    sk, ku = T._su_shape(w, Om)
    ref = st.johnsonsu.stats(a, b, moments="mvsk")
    assert abs(sk - float(ref[2])) < 1e-10 and abs(ku - float(ref[3])) < 1e-10
    p = np.array([0.0005, 0.005, 0.5, 0.995, 0.9995])
    z = T.johnson_su_z(p, sk, ku)
    zr = (st.johnsonsu.ppf(p, a, b) - float(ref[0])) / math.sqrt(float(ref[1]))
    np.testing.assert_allclose(z, zr, atol=1e-8)
    assert T.johnson_su_z(p, -1.24, 1.72) is None  # below the lognormal line (SB): left to the Pearson III


def test_few_bin_quantiles_against_synthetic_logs():
    """Random phase, 10 s, the identity channel: 4000 seeded records. In each band of <= 5 bins that
    few_bin_z refines, the exact k2 and k3 equal verify.compare's V_rp and kappa_3 (1e-5: its kernels drop the Hann leakage
    beyond LEAK_BINS, < 2e-6), and pooled over
    those bands the fraction outside the 99 % limits lies in the binomial acceptance region of 0.01 (tail 1e-4;
    bands of one record share only edge lines), while the Pearson III's alone is above that region's centre
    (the kurtosis it misses)."""
    duration, R = 10.0, 4000
    n, per = cal._geometry(duration, cal.FS)
    s = settings_for(cal.FS, 1.0, n_samples=n)
    K = n_segments(s, n)
    rec, dfl, lb = cal.synthetic_logs("random_phase", duration, R, np.random.default_rng(21), channels=("identity",))
    fa = C.analysis_frequencies(s, cal.F_RANGE, line_spacing_hz=dfl, line_band_hz=lb)
    Sa = cal.analytic_psd("identity", fa)
    bands = [b for b in third_octave_bands(*cal.F_RANGE) if cal._has_bin(s, b)]
    spans = [band_bins(s, b) for b in bands]
    P = welch(rec["identity"], s).psd

    def lines_of(j0, j1):
        f = C._line_kernel(s, K, j0, j1, dfl, *lb).f
        return f, C._analytic_at(fa, Sa, f) * dfl, None

    z = T.few_bin_z(s, K, spans, 0.01, lines_of, lambda g, q: C._pearson3_z(np.array([g]), q)[0])
    assert len(z) >= 5
    out_new = out_p3 = n_tr = 0
    for i, (zl, zh) in z.items():
        j0, j1 = spans[i][0], spans[i][1]
        m = C.band_moments(s, n, bands[i], fa, Sa, method="random_phase", line_spacing_hz=dfl, line_band_hz=lb)
        f, u, _ = lines_of(j0, j1)
        k2, k3, k4 = T.cumulants(T.band_factor(s, K, j0, j1, f, u))
        assert abs(k2 / m.var - 1) < 1e-5
        assert abs(k3 / C._kappa3(s, K, j0, j1, dfl, *lb, u)[1] - 1) < 1e-5
        x = (P[:, j0:j1 + 1].sum(axis=1) * s.df - m.mean) / math.sqrt(m.var)
        g = k3 / k2**1.5
        pl, ph = (float(C._pearson3_z(np.array([g]), q)[0]) for q in (0.005, 0.995))
        out_new += int(np.sum((x < zl) | (x > zh)))
        out_p3 += int(np.sum((x < pl) | (x > ph)))
        n_tr += R
    lo, hi = st.binom.ppf(5e-5, n_tr, 0.01), st.binom.isf(5e-5, n_tr, 0.01)
    assert lo <= out_new <= hi, (out_new / n_tr, lo / n_tr, hi / n_tr)
    assert out_p3 > 0.01 * n_tr, out_p3 / n_tr
