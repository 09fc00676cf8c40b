"""Irregularity synthesis: reproducibility, variances, Welch PSDs, exact evaluation, wheel inputs.

Every statistical test is seeded (deterministic, not flaky); its tolerance is
derived in the test's docstring or next to the number.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.fft as sfft
import scipy.signal as ss
import scipy.stats as st

from freqsolver.errors import ModelInputError
from freqsolver.spectra import GermanSpectrum, german_low, temporal_psd
from tests.tolerances import assert_rel
from timesim.irregularity import (METHODS, Profile, default_band, inputs_for_run, profile_for_run, synthesize,
                                  synthesize_from_psd, wheel_inputs)

EPS = np.finfo(float).eps
SPEC = german_low()
X_WHEELS = (0.0, 2.5, 17.5, 20.0)


# --------------------------------------------------------------------------- helpers
def roundoff_bound(p: Profile, q: int, xmax: float) -> float:
    """Bound on the round-off of ``p.at(x, q)`` for |x - x0| <= xmax.

    Each harmonic term is at most ``|c_k| Omega_k^q``; an FFT of size n adds at
    most ~log2(n) roundings per output, and forming the position (a product and
    a difference, a few ulps of xmax) shifts x by <= 4 eps xmax, which moves the
    result by <= 4 eps xmax max|r^(q+1)| <= 4 eps xmax sum |c_k| Omega_k^(q+1).
    A factor 4 on the first term covers the Taylor sum's few extra operations.
    """
    a = np.abs(p.coef)
    W = p.Omega
    return 4 * EPS * math.log2(p.n) * np.sum(a * W**q) + 4 * EPS * xmax * np.sum(a * W ** (q + 1))


def half_line_band(n: int, dx: float, k_lo: int, k_hi: int) -> tuple[float, float]:
    """Band whose edges are the cell edges of lines k_lo..k_hi (pure midpoint rule)."""
    dW = 2 * math.pi / (n * dx)
    return ((k_lo - 0.5) * dW, (k_hi + 0.5) * dW)


def german_S2(sp: GermanSpectrum, W):
    """Analytic d^2 S / dOmega^2 of the German spectrum (partial fractions:
    S = A b^2/(b^2-a^2) [1/(W^2+a^2) - 1/(W^2+b^2)], (1/(W^2+c^2))'' = (6W^2-2c^2)/(W^2+c^2)^3)."""
    a, b = sp.Omega_r, sp.Omega_c
    W2 = np.asarray(W) ** 2
    return sp.A_v * b * b / (b * b - a * a) * ((6 * W2 - 2 * a * a) / (W2 + a * a) ** 3
                                               - (6 * W2 - 2 * b * b) / (W2 + b * b) ** 3)


def midpoint_bound(sp: GermanSpectrum, p: Profile) -> float:
    """Composite midpoint rule error bound: sum over cells of dOmega^3/24 max_cell |S''|.

    The max over a cell is taken over 9 equispaced points (S'' is smooth on a
    cell: dOmega is < 1/30 of the smallest Omega where S'' varies, Omega_r),
    with a 10 % allowance for missing the true maximum between samples.
    """
    dW = p.dOmega
    s = np.linspace(-0.5, 0.5, 9)
    cells = p.Omega[:, None] + dW * s[None, :]
    return 1.1 * dW**3 / 24 * float(np.sum(np.max(np.abs(german_S2(sp, cells)), axis=1)))


def welch_dof(nperseg: int, noverlap: int, K: int) -> float:
    """Equivalent dof of a Welch average of K Hann segments (Percival & Walden 1993, Eq. 292b;
    Welch 1967): nu = 2K / (1 + 2 sum_{m=1}^{K-1} (1 - m/K) rho_m^2),
    rho_m = sum_t h_t h_{t + m s} with h the window normalised to sum h^2 = 1, s the step.
    For Hann at 50 % overlap rho_1^2 = 0.0278 and nu ~ 1.89 K."""
    h = ss.get_window("hann", nperseg)
    h = h / np.sqrt(np.sum(h**2))
    step = nperseg - noverlap
    acc = 0.0
    for m in range(1, K):
        sh = m * step
        if sh >= nperseg:
            break
        acc += (1 - m / K) * np.sum(h[:nperseg - sh] * h[sh:]) ** 2
    return 2 * K / (1 + 2 * acc)


def welch_ratio_check(ratio, nu: float, level: float = 0.99):
    """Fraction of Welch bins whose ratio estimate/true lies in the chi-square interval."""
    lo = st.chi2.ppf((1 - level) / 2, nu) / nu
    hi = st.chi2.ppf((1 + level) / 2, nu) / nu
    return float(np.mean((ratio >= lo) & (ratio <= hi))), lo, hi


# --------------------------------------------------------------------------- reproducibility
@pytest.mark.parametrize("method", METHODS)
def test_same_seed_bit_identical_different_seed_differs(method):
    kw = dict(dx=0.1, band=(0.05, 10.0), method=method)
    a = synthesize(SPEC, 500.0, rng=11, **kw)
    b = synthesize(SPEC, 500.0, rng=np.random.default_rng(11), **kw)
    np.random.seed(12345)  # the global state must play no part
    c = synthesize(SPEC, 500.0, rng=11, **kw)
    assert np.array_equal(a.values, b.values) and np.array_equal(a.coef, b.coef)
    assert np.array_equal(a.values, c.values)
    assert a.seed == 11 and b.seed is None and a.method == method
    d = synthesize(SPEC, 500.0, rng=12, **kw)
    assert not np.array_equal(a.values, d.values)
    # the generator passed in is the one used: its state advances between calls
    g = np.random.default_rng(11)
    first = synthesize(SPEC, 500.0, rng=g, **kw)
    second = synthesize(SPEC, 500.0, rng=g, **kw)
    assert np.array_equal(first.values, a.values) and not np.array_equal(second.values, a.values)


def test_run_inputs_reproducible():
    kw = dict(x_wheels=X_WHEELS, seed=5, method="gaussian")
    a = inputs_for_run(SPEC, 50.0, 2.0, 1e-3, (0.5, 100.0), **kw)
    b = inputs_for_run(SPEC, 50.0, 2.0, 1e-3, (0.5, 100.0), **kw)
    c = inputs_for_run(SPEC, 50.0, 2.0, 1e-3, (0.5, 100.0), **{**kw, "seed": 6})
    assert np.array_equal(a.disp, b.disp) and a.disp.shape == (4, 2001)
    assert not np.array_equal(a.disp, c.disp)


def test_nested_bands_share_lines():
    """Draws are made for every interior line, so a sub-band reuses the same coefficients."""
    wide = synthesize(SPEC, 400.0, dx=0.1, band=(0.05, 10.0), method="gaussian", rng=3)
    narrow = synthesize(SPEC, 400.0, dx=0.1, band=(1.0, 5.0), method="gaussian", rng=3)
    sel = np.isin(wide.k, narrow.k)
    assert np.array_equal(wide.coef[sel], narrow.coef)


# --------------------------------------------------------------------------- variances
def test_random_phase_variance_exact_and_riemann_sum():
    """Random phase: mean(r^2) over the period == sum S dOmega (Parseval, round-off), for
    every seed; sum S dOmega == closed-form band variance within the midpoint-rule bound
    (band edges on the cell edges of the first/last line, so there is no end term)."""
    dx, n = 0.125, 81920  # 2^14 * 5: a fast FFT size, so n = length/dx exactly
    dW = 2 * math.pi / (n * dx)
    band = half_line_band(n, dx, math.ceil(0.05 / dW), math.floor(10.0 / dW))
    for seed in (1, 2, 3):
        p = synthesize(SPEC, n * dx, dx=dx, band=band, method="random_phase", rng=seed)
        assert p.n == n
        # pairwise summation of n squares: relative error <= ~log2(n) eps; x8 margin
        assert_rel(np.mean(p.values**2), p.target_variance, 8 * math.log2(n) * EPS, "Parseval")
        assert_rel(p.variance, p.target_variance, 8 * math.log2(n) * EPS, "sum A^2/2")
    exact = SPEC.variance(band)
    bound = midpoint_bound(SPEC, p)
    err = abs(p.target_variance - exact)
    assert err <= bound + 1e-13 * exact, (err, bound)
    assert bound < 1e-4 * exact  # the check is meaningful: the bound is a small fraction


def test_gaussian_mean_variance_over_seeds():
    """Gaussian: V = mean(r^2) = sum_k (a_k^2 + b_k^2)/2 with a, b ~ N(0, s_k), s_k = S_k dOmega,
    so V = sum_k s_k X_k / 2, X_k ~ chi2(2): E V = sum s_k, Var V = sum s_k^2 (Var chi2(2) = 4).
    The mean over R seeds has standard error sqrt(sum s_k^2 / R); accept 3 SE plus the
    midpoint-rule bound. Random phase over the same seeds: V has no scatter at all."""
    dx, n, R = 0.25, 800, 200  # 800 = 2^5 5^2
    dW = 2 * math.pi / (n * dx)
    band = half_line_band(n, dx, 7, 190)
    V = np.empty(R)
    Vrp = np.empty(R)
    for i in range(R):
        g = synthesize(SPEC, n * dx, dx=dx, band=band, method="gaussian", rng=1000 + i)
        V[i] = np.mean(g.values**2)
        Vrp[i] = np.mean(synthesize(SPEC, n * dx, dx=dx, band=band, method="random_phase", rng=1000 + i).values ** 2)
    s = g.S * dW
    se = math.sqrt(np.sum(s**2) / R)
    exact = SPEC.variance(band)
    assert abs(V.mean() - exact) <= 3 * se + midpoint_bound(SPEC, g), (V.mean(), exact, se)
    # the scatter itself: sample sd of V vs sqrt(sum s_k^2). V is a chi-square mixture with
    # Satterthwaite nu_eff = 2 (sum s)^2 / sum s^2 ~ 23 dof (excess kurtosis 12/nu_eff ~ 0.5), so
    # the sd from R = 200 draws has a relative sd of sqrt((2 + 0.5)/R)/2 ~ 6 %: [0.6, 1.5] is > 6 sd wide
    assert 0.6 < V.std(ddof=1) / math.sqrt(np.sum(s**2)) < 1.5
    assert np.ptp(Vrp) <= 8 * math.log2(n) * EPS * Vrp.mean()


# --------------------------------------------------------------------------- Welch PSDs
def _spatial_welch(method: str):
    dx, nper, nov, K = 0.1, 2048, 1024, 100
    band = (0.3, 10.0)
    p = synthesize(SPEC, (K + 1) * nov * dx, dx=dx, band=band, method=method, rng=7)
    x = p.values[:(K + 1) * nov]  # exactly K segments
    n, Sn = ss.welch(x, fs=1 / dx, window="hann", nperseg=nper, noverlap=nov, detrend=False,
                     return_onesided=True, scaling="density")
    W, SW = 2 * np.pi * n, Sn / (2 * np.pi)  # per cycle/m -> per rad/m
    bw = 2 * np.pi / (nper * dx)
    inside = (W >= band[0] + 4 * bw) & (W <= band[1] - 4 * bw)  # 4 bins off the band's cuts (leakage)
    return SW[inside] / SPEC(W[inside]), welch_dof(nper, nov, K)


def test_welch_gaussian_within_chi_square_band():
    """Hann, 2048-point segments, 50 % overlap, K = 100: nu = 189.6 (welch_dof). For a
    Gaussian sample each bin is S chi2(nu)/nu, so 99 % of bins are expected inside the
    99 % interval; accept >= 95 % (308 bins: 15 outside is > 6 binomial sd above the mean 3).
    The bin-to-bin scatter of the ratio must match Var chi2(nu)/nu^2 = 2/nu within
    [0.6, 1.5] (sample variance of ~150 effectively independent bins: ±12 % sd)."""
    ratio, nu = _spatial_welch("gaussian")
    assert abs(nu - 189.57) < 0.05
    frac, lo, hi = welch_ratio_check(ratio, nu)
    assert ratio.size > 300 and frac >= 0.95, (frac, lo, hi)
    assert 0.6 < np.var(ratio) / (2 / nu) < 1.5
    # bias: the mean of ~150 independent ratios is 1 within 3 sd = 3 sqrt(2/nu/150)
    assert abs(np.mean(ratio) - 1) < 3 * math.sqrt(2 / nu / 150)


def test_welch_random_phase_tighter_than_chi_square():
    """Random phase: the same >= 95 % inside the 99 % chi-square interval, and a scatter
    *smaller* than chi-square (deterministic line powers; measured about 0.09 x 2/nu)."""
    ratio, nu = _spatial_welch("random_phase")
    frac, lo, hi = welch_ratio_check(ratio, nu)
    assert frac >= 0.95, (frac, lo, hi)
    assert np.var(ratio) < 0.5 * (2 / nu)
    assert abs(np.mean(ratio) - 1) < 3 * math.sqrt(2 / nu / 150)


def test_temporal_psd_of_wheel_input():
    """r_1(t) at 250 km/h, fs = 500 Hz: Welch (Hann, 16384, 50 %, K = 30, nu = 56.9)
    matches temporal_psd(S, f, v) = S(2 pi f/v) 2 pi/v over 0.5-100 Hz (the run band;
    the synthesised band is 1/1.5 .. 1.5 times it, so 0.5 Hz is 5.5 bins above the lower cut)."""
    v, dt, nper, nov, K = 250 / 3.6, 2e-3, 16384, 8192, 30
    T = (K + 1) * nov * dt
    wi = inputs_for_run(SPEC, v, T, dt, (0.5, 100.0), x_wheels=(0.0,), seed=21, method="gaussian")
    r1 = wi.disp[0, :(K + 1) * nov]
    f, Sf = ss.welch(r1, fs=1 / dt, window="hann", nperseg=nper, noverlap=nov, detrend=False,
                     return_onesided=True, scaling="density")
    inside = (f >= 0.5) & (f <= 100.0)
    ratio = Sf[inside] / temporal_psd(SPEC, f[inside], v)
    nu = welch_dof(nper, nov, K)
    frac, lo, hi = welch_ratio_check(ratio, nu)
    assert ratio.size > 3000 and frac >= 0.95, (frac, lo, hi)
    assert abs(np.mean(ratio) - 1) < 3 * math.sqrt(2 / nu / (ratio.size / 2))


# --------------------------------------------------------------------------- exact evaluation
@pytest.fixture(scope="module")
def prof():
    # dx a power of two and x0 = 0: grid positions m dx are exact binary numbers
    return synthesize(SPEC, 1000.0, dx=0.125, band=(0.05, 20.0), method="gaussian", rng=4)


def test_values_are_the_harmonic_sum(prof):
    x = prof.x[::37]
    direct = (np.exp(1j * np.outer(x - prof.x0, prof.Omega)) @ prof.coef).real
    assert np.max(np.abs(prof.values[::37] - direct)) <= roundoff_bound(prof, 0, prof.period)


@pytest.mark.parametrize("algorithm", ["taylor", "direct"])
def test_at_grid_points_equals_grid_values(prof, algorithm):
    m = np.arange(0, prof.n, 13)
    x = prof.x0 + m * prof.dx  # exact in binary (dx = 1/8)
    got = prof.at(x, algorithm=algorithm)
    assert np.max(np.abs(got - prof.values[m])) <= roundoff_bound(prof, 0, 0.0)
    for q in (1, 2):
        assert np.max(np.abs(prof.at(x, q, algorithm=algorithm) - prof.grid_values(q)[m])) \
            <= roundoff_bound(prof, q, 0.0)


@pytest.mark.parametrize("q", [0, 1, 2])
def test_at_off_grid_equals_direct_sum(prof, q):
    """Arbitrary positions, including outside one period (periodic continuation)."""
    x = np.random.default_rng(0).uniform(prof.x0 - prof.period, prof.x0 + 2 * prof.period, 1500)
    xr = np.mod(x - prof.x0, prof.period)
    ref = (np.exp(1j * np.outer(xr, prof.Omega)) @ (prof.coef * (1j * prof.Omega) ** q)).real
    tol = roundoff_bound(prof, q, prof.period) + roundoff_bound(prof, q, 3 * prof.period)
    for algorithm in ("taylor", "direct", "auto"):
        assert np.max(np.abs(prof.at(x, q, algorithm=algorithm) - ref)) <= tol, algorithm
    assert prof.at(x.reshape(30, 50), q).shape == (30, 50)


def test_derivatives_vs_finite_differences(prof):
    """Central differences of the exact evaluation, step h. For one harmonic the difference
    operators are exact multipliers: (e^{iWh} - e^{-iWh})/(2h) = i sin(Wh)/h and
    (e^{iWh} - 2 + e^{-iWh})/h^2 = -(2 - 2 cos Wh)/h^2, so the truncation errors are at most
    sum |c| (W - sin(Wh)/h) <= sum |c| W^3 h^2/6 and sum |c| (W^2 - (2-2cos Wh)/h^2)
    <= sum |c| W^4 h^2/12; evaluation round-off e (roundoff_bound) adds 2e/(2h) and 4e/h^2."""
    x = np.random.default_rng(1).uniform(prof.x0, prof.x0 + prof.period, 2000)
    h = 2.0**-11
    a, W = np.abs(prof.coef), prof.Omega
    e = roundoff_bound(prof, 0, prof.period + 1)
    rp, r0, rm = prof.at(x + h), prof.at(x), prof.at(x - h)
    d1 = prof.at(x, 1)
    d2 = prof.at(x, 2)
    tol1 = np.sum(a * W**3) * h**2 / 6 + e / h
    tol2 = np.sum(a * W**4) * h**2 / 12 + 4 * e / h**2
    assert np.max(np.abs((rp - rm) / (2 * h) - d1)) <= tol1
    assert np.max(np.abs((rp - 2 * r0 + rm) / h**2 - d2)) <= tol2
    # the tolerances are small against the signals, so the test has teeth
    assert tol1 < 1e-3 * np.std(d1) and tol2 < 1e-3 * np.std(d2)


def test_shifted(prof):
    s = prof.shifted(3.3)
    x = np.linspace(0, 100, 777)
    assert np.max(np.abs(s.at(x) - prof.at(x - 3.3))) <= 2 * roundoff_bound(prof, 0, prof.period)


# --------------------------------------------------------------------------- wheel inputs
def test_wheel_inputs_are_delayed_copies():
    """v dt = 0.125 m and offsets 2.5, 17.5, 20 m = 20, 140, 160 steps: wheel j equals wheel 1
    shifted by x_j/(v dt) samples (round-off); with offsets off the time grid each row equals
    .at(v t - x_j) (direct sum) to round-off; velocity and acceleration are v r', v^2 r''."""
    v, dt = 62.5, 2e-3
    p = profile_for_run(SPEC, v, 20.0, dt, (0.5, 100.0), x_wheels=X_WHEELS, seed=2, method="random_phase")
    t = np.arange(10001) * dt
    r = wheel_inputs(p, v, X_WHEELS, t)
    assert r.shape == (4, t.size)
    xmax = v * t[-1] + 30
    tol = roundoff_bound(p, 0, xmax)
    for j, sh in ((1, 20), (2, 140), (3, 160)):
        assert np.max(np.abs(r[j, sh:] - r[0, :-sh])) <= 2 * tol
    xw = (0.0, 2.4321, 17.51, 19.987)
    r = wheel_inputs(p, v, xw, t)
    idx = np.random.default_rng(2).choice(t.size, 400, replace=False)
    for j in range(4):
        for q in (0, 1, 2):
            got = wheel_inputs(p, v, xw, t, order=q)[j, idx] if q else r[j, idx]
            ref = p.at(v * t[idx] - xw[j], q, algorithm="direct") * v**q
            assert np.max(np.abs(got - ref)) <= 2 * roundoff_bound(p, q, xmax) * v**q
    wi = inputs_for_run(SPEC, v, 20.0, dt, (0.5, 100.0), x_wheels=xw, seed=2, method="random_phase", rates=True)
    pw = wi.profile  # sized for these offsets: x0 = -19.987 - 1 m, so not the same sample as p
    assert np.array_equal(wi.t, t)
    assert np.max(np.abs(wi.disp - wheel_inputs(pw, v, xw, t))) <= roundoff_bound(pw, 0, xmax)
    for q, arr in ((1, wi.vel), (2, wi.acc)):
        assert np.max(np.abs(arr - wheel_inputs(pw, v, xw, t, order=q))) <= roundoff_bound(pw, q, xmax) * v**q


def test_profile_for_run_sizing():
    v, T, dt = 250 / 3.6, 10.0, 2e-4
    p = profile_for_run(SPEC, v, T, dt, (0.5, 100.0), x_wheels=X_WHEELS, seed=1)
    W1, W2 = default_band((0.5, 100.0), v)
    assert_rel(np.array([W1, W2]), np.array([2 * np.pi * 0.5 / (1.5 * v), 2 * np.pi * 150 / v]), 1e-15, "band")
    assert p.band == (W1, W2)
    assert p.dx <= math.pi / (2 * W2)
    q = v * dt / p.dx
    assert abs(q - round(q)) < 1e-9 and round(q) == 1
    assert p.x0 == -20.0 - 1.0
    assert p.period >= v * T + 20.0 + 2.0
    assert p.Omega[0] >= W1 and p.Omega[-1] <= W2 and p.Omega[0] - p.dOmega < W1 and p.Omega[-1] + p.dOmega > W2
    # coarse dt: q > 1 grid points per time step
    p2 = profile_for_run(SPEC, v, T, 3e-3, (0.5, 100.0), x_wheels=X_WHEELS, seed=1)
    q2 = v * 3e-3 / p2.dx  # v dt = 0.208 m, pi/(2 Omega_max) = 0.116 m -> q = 2
    assert abs(q2 - round(q2)) < 1e-9 and round(q2) == 2 and p2.dx <= math.pi / (2 * W2)


# --------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("kwargs, field", [
    (dict(length=-1.0), "length"),
    (dict(length=0.0), "length"),
    (dict(dx=0.0), "dx"),
    (dict(band=(0.1, 40.0)), "band"),  # above pi/dx = 31.4
    (dict(band=(5.0, 1.0)), "band"),
    (dict(band=(0.0, 1.0)), "band"),
    (dict(band=(1.0, 1.0 + 1e-6)), "band"),  # no line: dOmega = 2 pi/100 m
    (dict(method="sobol"), "method"),
    (dict(rng=None), "rng"),
])
def test_synthesize_rejects(kwargs, field):
    args = dict(length=100.0, dx=0.1, band=(0.1, 10.0), method="gaussian", rng=1) | kwargs
    with pytest.raises(ModelInputError) as exc:
        synthesize(SPEC, args.pop("length"), **args)
    assert exc.value.field == field


def test_synthesize_from_psd_rejects_and_accepts():
    n, dx = 1000, 0.1
    W = np.arange(n // 2 + 1) * 2 * np.pi / (n * dx)
    S = np.where((W > 0.1) & (W < 10), SPEC(W), 0.0)
    p = synthesize_from_psd(S, n=n, dx=dx, method="random_phase", rng=1)
    assert_rel(np.mean(p.values**2), np.sum(S) * 2 * np.pi / (n * dx), 1e-13, "variance")
    for bad, field in ((S[:-1], "S_lines"), (np.append(S, 0.0), "S_lines"), (-S, "S_lines"),
                       (np.where(W == 0, 1.0, S), "S_lines[0]"), (np.where(W == W[-1], 1.0, S), "S_lines[500]")):
        with pytest.raises(ModelInputError) as exc:
            synthesize_from_psd(bad, n=n, dx=dx, rng=1)
        assert exc.value.field == field
    # odd n: no Nyquist line, the last entry is an ordinary interior line
    S_odd = np.zeros(1001 // 2 + 1)
    S_odd[-1] = 1e-8
    assert synthesize_from_psd(S_odd, n=1001, dx=dx, rng=1).k.tolist() == [500]


def test_run_helpers_reject():
    with pytest.raises(ModelInputError) as exc:
        profile_for_run(SPEC, 69.4, 1.0, 4e-3, (0.5, 100.0), x_wheels=X_WHEELS, seed=1)  # 150 Hz > 125 Hz
    assert exc.value.field == "dt"
    with pytest.raises(ModelInputError) as exc:
        default_band((10.0, 1.0), 69.4)
    assert exc.value.field == "f_band"
    p = synthesize(SPEC, 100.0, dx=0.1, band=(0.1, 10.0), rng=1)
    with pytest.raises(ModelInputError) as exc:
        wheel_inputs(p, 50.0, X_WHEELS, np.arange(0, 3, 0.01))  # 150 m of track > 100 m period
    assert exc.value.field == "t"
