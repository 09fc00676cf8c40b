"""The moving frame with the Timoshenko rail (issue 17, item 1): kernel, lattice sum, limits.

Independent references: the direct lattice sum; the Euler-Bernoulli moving
frame (limit kGA -> inf, rhoI -> 0); the stationary Timoshenko periodic track
(transfer matrices, freqsolver.periodic) at v -> 0; a direct QUADPACK Fourier
integral of the continuously supported Timoshenko beam (written here from the
2x2 Fourier system of the beam equations, not from the kernel's formula).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate

from freqsolver import load_system
from freqsolver.moving import KappaQuadrature, MovingTrack, TimoshenkoKernel, _tail_power, critical_speed, lattice_sum
from freqsolver.params import replace_params
from freqsolver.periodic import PeriodicTrack
from freqsolver.support import support_response

V250 = 250 / 3.6


@pytest.fixture(scope="module")
def tim():
    return load_system(overrides={"track.rail_model": "timoshenko"})


def test_lattice_sum_partial_fractions_match_direct_sum(tim):
    """Closed form (partial fractions, cot/coth-type sums) against the direct sum over 40001
    terms plus its kappa^-2 remainder 2/(kGA z^2 (M + 1/2)) (error O(M^-3) of it: 1e-14 here)."""
    r, l = tim.track.rail, tim.track.l
    tk = TimoshenkoKernel(r.EI, r.m, r.rhoI, r.kGA, l)
    rng = np.random.default_rng(7)
    k = rng.uniform(-40, 40, 200)
    w = rng.uniform(-9000, 9000, 200)
    w[:40] = rng.uniform(-2, 2, 40)  # the small-q branch (the regularised direct sum inside)
    n = np.arange(-20000, 20001)
    z = 2 * np.pi / l
    ref = np.array([np.sum(1 / tk.D(kk + z * n, ww)) / l for kk, ww in zip(k, w)])
    ref += 2 / (r.kGA * z * z * 20000.5) / l
    # round-off amplified near the poles by 1/|cos(ql) - cos(kl)| (as for Euler-Bernoulli: < 1e-8)
    assert np.max(np.abs(tk.lattice_sum(k, w) - ref) / np.abs(ref)) < 1e-8
    # the kernel's Euler-Bernoulli limit is the Euler-Bernoulli lattice sum
    tkE = TimoshenkoKernel(r.EI, r.m, 0.0, 1e40, l)
    gE = lattice_sum(k, w, r.EI, r.m, l)
    assert np.max(np.abs(tkE.lattice_sum(k, w) - gE) / np.abs(gE)) < 1e-8


def test_kernel_large_kappa_and_tail_coefficients(tim):
    """1/D ~ 1/((kGA - m v^2) kappa^2): the Laurent coefficients reproduce 1/D at |kappa| = 2000 to
    their first neglected term (e_4 kappa^-6, relative ~ 1e-11); the tail integrals equal QAWF."""
    r, l = tim.track.rail, tim.track.l
    tk = TimoshenkoKernel(r.EI, r.m, r.rhoI, r.kGA, l)
    w = np.array([10.0, 600.0])
    e = tk.tail_coefficients(w, V250)
    assert e[0] == pytest.approx(1 / (r.kGA - r.m * V250**2), rel=1e-14)
    for K in (2000.0, -2000.0):
        exact = 1 / tk.D(K, w - K * V250)
        approx = sum(e[j] * K ** -(j + 2) for j in range(4))
        assert np.max(np.abs(approx / exact - 1)) < 1e-10
    for b in (0.0, 2.5, -17.5):
        for q in (2, 3):
            re = integrate.quad(lambda k: k**-q, 30.0, np.inf, weight="cos", wvar=b, epsabs=1e-17)[0] if b else 1 / ((q - 1) * 30.0 ** (q - 1))
            im = integrate.quad(lambda k: k**-q, 30.0, np.inf, weight="sin", wvar=b, epsabs=1e-17)[0] if b else 0.0
            assert abs(_tail_power(30.0, b, q) - (re + 1j * im)) <= 1e-9 * abs(re + 1j * im)


def test_euler_bernoulli_limit_moving_receptances(tim):
    """rho -> 0 (kGA -> inf, rhoI -> 0): the Timoshenko kernel's receptances at 250 km/h, N = 1, equal
    the Euler-Bernoulli ones (same grid) to 1e-10 of the largest (measured 2.3e-12: the lattice sums
    agree to round-off amplified near the poles; the subtracted kernels and Laurent tails agree in the
    limit, the kappa^-2, -3 terms vanish)."""
    base = load_system().track
    trE = dataclasses.replace(base, rail_model="timoshenko", rail=dataclasses.replace(base.rail, rho=1e-30))
    grid = 2 * np.pi * np.geomspace(1, 200, 12)
    X = np.array([0.3, -2.2, -17.2, -19.7])
    q = KappaQuadrature(per_zone=216, zones=3)
    A0 = MovingTrack(base, V250, q).receptances(grid, X, 1)
    A1 = MovingTrack(trE, V250, q).receptances(grid, X, 1)
    assert np.max(np.abs(A1 - A0)) < 1e-10 * np.max(np.abs(A0))


@pytest.mark.parametrize("a,b", [(0.0, 0.0), (0.3, 0.0), (0.3, -2.5), (0.1, 2.5)])
def test_v0_harmonic_sum_is_stationary_timoshenko_receptance(tim, a, b):
    """sum_m alpha_m at v = 0 equals the stationary Timoshenko receptance (freqsolver.periodic) to 1e-5.

    With shear the support reactions' kink makes alpha_m fall as m^-2 (m^-4 for
    Euler-Bernoulli): measured m^2 |alpha_m| constant to 0.2 % over m = 8..12 over a sleeper.
    So the sum over |m| <= 12 is completed by the tail alpha_{+-M} M^2 sum_{m>M} e^{+-i theta (m-M)}/m^2
    (theta = 2 pi (a + b)/l, the phase of alpha_m); its own error is O(M^-1) of a tail of
    1e-3, i.e. ~1e-5 at most. Measured: 2.7e-6, 1.9e-8, 1.9e-7, 1.1e-6.
    """
    grid = 2 * np.pi * np.geomspace(1, 200, 6)
    l, M = tim.track.l, 12
    X = np.array([a, a + b]) if b else np.array([a])
    R = PeriodicTrack(tim.track, grid).response(X).R
    al = MovingTrack(tim.track, 0.0).alpha(grid, a, b, m_max=M, per_zone=216)
    th = 2 * np.pi * (a + b) / l
    m = np.arange(M + 1, 200000)
    tail = 0
    for sgn in (1, -1):
        tail = tail + al[M + sgn * M] * M**2 * np.sum(np.exp(1j * sgn * th * (m - M)) / m**2)
    err = np.abs(al.sum(axis=0) + tail - R[-1, 0]) / np.abs(R[0, 0])
    assert np.max(err) < 1e-5, np.max(err)
    assert np.max(np.abs(al.sum(axis=0) - R[-1, 0]) / np.abs(R[0, 0])) > 10 * np.max(err) or b != 0.0


def _timoshenko_winkler_direct(track, omega: float, v: float, b: float) -> complex:
    """(1/2 pi) int exp(i kappa b) w(kappa) dkappa for the beam on a continuous foundation k_s(w')/l,
    w from the 2x2 Fourier system [[S k^2 - m w'^2 + k_f, i k S], [-i k S, EI k^2 + S - rhoI w'^2]] (w, psi) = (1, 0),
    w' = omega - kappa v; QUADPACK on [-400, 400] in pieces, QAWF beyond (the integrand falls as 1/(S k^2))."""
    r, l = track.rail, track.l
    EI, m, rI, S = r.EI, r.m, r.rhoI, r.kGA

    def wk(k):
        wp = omega - k * v
        kf = complex(support_response(track.support, np.array([wp]))[0][0]) / l
        a11, a12 = S * k * k - m * wp * wp + kf, 1j * k * S
        a22 = EI * k * k + S - rI * wp * wp
        return a22 / (a11 * a22 - a12 * (-a12))

    def part(fn):
        edges = np.concatenate([[-400.0], np.linspace(-12, 12, 25), [400.0]])
        tot = sum(integrate.quad(fn, lo, hi, limit=200, epsabs=0, epsrel=1e-10)[0] for lo, hi in zip(edges[:-1], edges[1:]))
        return tot

    re = part(lambda k: (np.exp(1j * k * b) * wk(k)).real)
    im = part(lambda k: (np.exp(1j * k * b) * wk(k)).imag)
    # beyond |k| = 400 (where w ~ 1/(S k^2), ~1e-3 of the result): k > 400 and k < -400 as
    # int_400^inf exp(+-i b k) w(+-k) dk, by QAWF for b != 0; scaled by SC so that QUADPACK's
    # absolute tolerance means 1e-14 of w's tail integral
    SC = S * 400.0
    for sgn in (1.0, -1.0):
        wr = lambda k, sg=sgn: (SC * wk(sg * k)).real  # noqa: E731
        wi = lambda k, sg=sgn: (SC * wk(sg * k)).imag  # noqa: E731
        if b == 0.0:
            re += integrate.quad(wr, 400.0, np.inf, epsabs=1e-14, epsrel=1e-12, limit=200)[0] / SC
            im += integrate.quad(wi, 400.0, np.inf, epsabs=1e-14, epsrel=1e-12, limit=200)[0] / SC
        else:
            bb = sgn * b  # exp(i b (sgn k)) = cos(bb k) + i sin(bb k)
            C_r = integrate.quad(wr, 400.0, np.inf, weight="cos", wvar=abs(bb), epsabs=1e-14, limlst=100)[0]
            C_i = integrate.quad(wi, 400.0, np.inf, weight="cos", wvar=abs(bb), epsabs=1e-14, limlst=100)[0]
            S_r = math.copysign(1, bb) * integrate.quad(wr, 400.0, np.inf, weight="sin", wvar=abs(bb), epsabs=1e-14, limlst=100)[0]
            S_i = math.copysign(1, bb) * integrate.quad(wi, 400.0, np.inf, weight="sin", wvar=abs(bb), epsabs=1e-14, limlst=100)[0]
            re += (C_r - S_i) / SC
            im += (C_i + S_r) / SC
    return (re + 1j * im) / (2 * np.pi)


@pytest.mark.parametrize("frac", [0.1, 0.35])
def test_winkler_limit_timoshenko(tim, frac):
    """Supports l/8 and l/16 apart with k_s/8 and k_s/16 (the same foundation k_s/l) at 0.1 and 0.35 v_cr,
    2 and 40 Hz, b = 0, -2.5, +2.5 m, against the direct Fourier integral of the continuous beam.

    With shear the support reactions' kinks alias as spacing^2 (Euler-Bernoulli: faster), so
    the discrete tracks differ from the continuous one by 3.7e-5 / 9.1e-6 (0.1 v_cr) and
    8.3e-5 / 2.1e-5 (0.35 v_cr) of the largest receptance: a ratio of 4.0. Their Richardson
    extrapolation (4 a_16 - a_8)/3 agrees with the direct integral to 3.5e-8 and 8.8e-8;
    asserted: ratio 3.6-4.4 and 1e-6 (the quadrature tolerance 1e-7 with margin).
    """
    tr = tim.track
    v = frac * critical_speed(tr)
    omega = 2 * np.pi * np.array([2.0, 40.0])
    bs = (0.0, -2.5, 2.5)
    got = {}
    for div in (8, 16):
        sd = replace_params(tr.support, **{k: getattr(tr.support, k) / div for k in ("kp", "cp", "ms", "ks", "cs", "mb", "kb", "cb")})
        fine = replace_params(tr, support=sd, l=tr.l / div)
        mt = MovingTrack(fine, v, KappaQuadrature(tol=1e-7))
        mt.receptances(omega, np.array([0.0]), 0)  # resolves the automatic grid
        got[div] = np.array([mt.alpha(omega, 0.0, b, m_max=0, per_zone=mt.per_zone)[0] for b in bs])
    ref = np.array([[_timoshenko_winkler_direct(fine, w, v, b) for w in omega] for b in bs])
    sc = np.max(np.abs(ref))
    e8, e16 = np.abs(got[8] - ref).max() / sc, np.abs(got[16] - ref).max() / sc
    assert 3.6 < e8 / e16 < 4.4, (e8, e16)
    assert np.abs((4 * got[16] - got[8]) / 3 - ref).max() / sc < 1e-6
