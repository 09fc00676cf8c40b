"""The moving frame (freqsolver.moving): each step against an independent answer.

- the lattice sum's closed form against the direct sum;
- the series support stiffness against the matrix condensation;
- the analytic kappa^-4 tail against scipy's Fourier quadrature (QAWF);
- v -> 0: the harmonic sum of the moving receptances equals the stationary
  receptance of freqsolver.periodic (a different method: transfer matrices
  and semi-infinite stiffness), the harmonic balance equals the stationary
  solve, and its time average equals the position average;
- the Winkler limit (supports 8x closer, 8x softer) against a direct
  numerical Fourier integral of the continuous beam on a viscoelastic
  foundation, toward the critical speed;
- convergence in N and in the quadrature; the automatic quadrature against Gauss-Legendre panels;
  front-rear asymmetry; bad input.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import integrate

from freqsolver import ModelInputError, load_system, solve
from freqsolver.moving import (KappaQuadrature, MovingTrack, _tail_kappa4, critical_speed, lattice_sum,
                               solve_moving)
from freqsolver.params import replace_params
from freqsolver.periodic import PeriodicTrack
from freqsolver.solver import wheel_positions
from freqsolver.support import support_response, support_stiffness
from tests.tolerances import assert_rel

V250 = 250 / 3.6


@pytest.fixture(scope="module")
def sysb():
    return load_system()


def test_lattice_sum_closed_form_matches_direct_sum(sysb):
    r = sysb.track.rail
    EI, m, l = r.EI, r.m, sysb.track.l
    rng = np.random.default_rng(7)
    k = rng.uniform(-40, 40, 300)
    w = rng.uniform(-4000, 4000, 300)
    w[:40] = rng.uniform(-2, 2, 40)  # the small-beta branch (direct sum inside)
    n = np.arange(-4000, 4001)
    ref = np.array([np.sum(1.0 / (EI * (kk + 2 * np.pi * n / l) ** 4 - m * ww**2)) / l for kk, ww in zip(k, w)])
    tail = 2 / (EI * (2 * np.pi / l) ** 4) / (3 * 4000.5**3) / l  # the direct sum's own remainder
    g = lattice_sum(k, w, EI, m, l)
    # closed form: round-off amplified by 1/|cos(beta l) - cos(kappa l)| near the poles (< 1e-8 at
    # these random points); the direct sum is exact to its remainder
    err = np.abs(g - ref - tail) / np.abs(ref)
    assert np.max(err) < 1e-8, np.max(err)


def test_support_stiffness_equals_matrix_condensation(sysb):
    w = np.linspace(-6000, 6000, 2001)
    a = support_response(sysb.track.support, w)[0]
    b = support_stiffness(sysb.track.support, w)
    assert_rel(b, a, 1e-13, "series vs condensed support stiffness")


@pytest.mark.parametrize("b", [0.0, 2.5, -17.5, 20.0])
def test_kappa4_tail_against_qawf(b):
    K = 20.0
    re = integrate.quad(lambda k: k**-4, K, np.inf, weight="cos", wvar=b, epsabs=1e-17)[0] if b else 1 / (3 * K**3)
    im = integrate.quad(lambda k: k**-4, K, np.inf, weight="sin", wvar=b, epsabs=1e-17)[0] if b else 0.0
    t = _tail_kappa4(K, b)
    # the closed form's recursion amplifies round-off by ~(|b| K)^3 / 6 (1e-10 at |b| K = 50, checked
    # against 40-digit mpmath); the tail itself is ~1e-4 of a receptance, so this is 1e-14 of the result
    assert abs(t - (re + 1j * im)) <= 1e-9 * abs(re + 1j * im)


@pytest.fixture(scope="module")
def grid():
    return 2 * np.pi * np.geomspace(1, 200, 18)


@pytest.mark.parametrize("case", ["over_sleeper", "mid_span", "trailing_2.5", "leading_2.5", "trailing_17.5",
                                  "trailing_20"])
def test_v0_harmonic_sum_is_stationary_receptance(sysb, grid, case):
    """sum_m alpha_m(omega; a, b) at v = 0 is the stationary receptance from a at a + b (1e-5, issue)."""
    a, b = {"over_sleeper": (0.0, 0.0), "mid_span": (0.3, 0.0), "trailing_2.5": (0.3, -2.5),
            "leading_2.5": (0.1, 2.5), "trailing_17.5": (0.3, -17.5), "trailing_20": (0.3, -20.0)}[case]
    X = np.array([a, a + b]) if b else np.array([a])
    R = PeriodicTrack(sysb.track, grid).response(X).R
    ref = R[-1, 0]
    al = MovingTrack(sysb.track, 0.0).alpha(grid, a, b, m_max=10, per_zone=216)
    # alpha_m falls as m^-4: |m| <= 10 leaves ~1e-7; the kappa cut-off (13 zones) ~1e-6 over a sleeper
    err = np.abs(al.sum(axis=0) - ref) / np.abs(R[0, 0])
    assert np.max(err) < 1e-5, np.max(err)


def test_v0_harmonic_balance_is_stationary_solve_and_its_average_the_position_average(sysb):
    f = np.geomspace(2, 90, 10)
    N = 6
    mv = solve_moving(sysb, V250, f, n_harmonics=N, track_speed=0.0)
    st = solve(sysb, speed=V250, f=f)
    # sum_p Y_p -> the stationary transfer function at the start position (force: ~1e-6 at N = 6)
    for ch in ["contact1.force", "contact3.force", "carbody.bounce.disp", "bogie2.pitch.disp", "rail4.disp",
               "wheelset2.bounce.disp"]:
        assert_rel(mv.harmonics(ch).sum(axis=0), st.transfer(ch), 2e-5, ch)
    # time average = stationary PSD averaged over the wheels' position in the bay (24 positions)
    l = sysb.track.l
    offs = (np.arange(24) + 0.5) * l / 24
    for ch in ["contact1.force", "contact4.force", "carbody.bounce.acc", "rail2.acc"]:
        avg = np.mean([solve(sysb.with_overrides({"layout.wheel1_offset": float(o)}), speed=V250, f=f).psd(ch)
                       for o in offs], axis=0)
        # the 24-point average of a smooth periodic function of position is exact to its 24th harmonic
        assert_rel(mv.psd(ch), avg, 1e-5, ch)
        # and it is not the mid-span value: they differ by up to ~1 % (the stationary assumption's position)
    mid = st.psd("contact1.force")
    avg = np.mean([solve(sysb.with_overrides({"layout.wheel1_offset": float(o)}), speed=V250, f=f).psd("contact1.force")
                   for o in offs], axis=0)
    assert np.max(np.abs(avg / mid - 1)) > 1e-3


def _winkler_direct(track, omega: float, v: float, b: float) -> complex:
    """(1/2 pi) int exp(i kappa b) / (EI kappa^4 - m w'^2 + k_s(w')/l) dkappa, w' = omega - kappa v, by QUADPACK."""
    EI, m, l = track.rail.EI, track.rail.m, track.l

    def den(k):
        wp = omega - k * v
        return EI * k**4 - m * wp**2 + complex(support_response(track.support, np.array([wp]))[0][0]) / l

    def part(fn):
        pts = np.linspace(-12, 12, 25)
        tot = 0.0
        edges = np.concatenate([[-400.0], pts, [400.0]])
        for lo, hi in zip(edges[:-1], edges[1:]):
            tot += integrate.quad(fn, lo, hi, limit=200, epsabs=0, epsrel=1e-9)[0]
        return tot

    re = part(lambda k: (np.exp(1j * k * b) / den(k)).real)
    im = part(lambda k: (np.exp(1j * k * b) / den(k)).imag)
    tail = 2 / (3 * EI * 400.0**3)  # beyond |kappa| = 400: 1/(EI kappa^4), negligible (~1e-15)
    return (re + 1j * im + (tail if b == 0 else 0)) / (2 * np.pi)


@pytest.mark.parametrize("frac", [0.1, 0.35, 0.6])
def test_winkler_limit_toward_critical_speed(sysb, frac):
    tr = sysb.track
    s8 = replace_params(tr.support, **{k: getattr(tr.support, k) / 8 for k in ("kp", "cp", "ms", "ks", "cs", "mb", "kb", "cb")})
    fine = replace_params(tr, support=s8, l=tr.l / 8)
    vcr = critical_speed(tr)
    assert critical_speed(fine) == pytest.approx(vcr, rel=1e-12)
    v = frac * vcr
    mt = MovingTrack(fine, v, KappaQuadrature(tol=1e-7))
    omega = 2 * np.pi * np.array([2.0, 40.0])
    for b in (-2.5, 2.5):  # behind and ahead of the load (b = 0: the closed-form test below)
        got = mt.alpha(omega, 0.0, b, m_max=0, per_zone=mt_per_zone(mt, omega))[0]
        ref = np.array([_winkler_direct(fine, w, v, b) for w in omega])
        # the discrete supports l/8 = 7.5 cm apart read the foundation as continuous to ~1e-5 (issue note: 7e-6)
        assert np.max(np.abs(got - ref)) < 3e-5 * np.max(np.abs(ref)), (b, got, ref)


@pytest.mark.parametrize("frac", [0.1, 0.35, 0.6])
def test_growth_toward_critical_speed_closed_form(sysb, frac):
    """Massless, nearly undamped supports 7.5 cm apart: the beam on an elastic foundation, whose
    deflection under a slow (0.01 Hz) moving load is the closed form P / (8 EI beta^3 sqrt(1 - (v/v_cr)^2))."""
    tr = sysb.track
    sp = replace_params(tr.support, kp=tr.support.static_stiffness / 8, cp=1.0, ms=0.0, ks=1e14, cs=0.0, mb=0.0,
                        kb=1e14, cb=0.0)
    fine = replace_params(tr, support=sp, l=tr.l / 8)
    EI, kf = tr.rail.EI, sp.static_stiffness / fine.l
    beta = (kf / (4 * EI)) ** 0.25
    vcr = critical_speed(fine)
    mt = MovingTrack(fine, frac * vcr, KappaQuadrature(tol=1e-7))
    w = 2 * np.pi * np.array([0.01])
    got = mt.alpha(w, 0.0, 0.0, 0, per_zone=mt_per_zone(mt, w))[0, 0]
    ref = 1 / (8 * EI * beta**3 * math.sqrt(1 - frac**2))
    # discrete supports (1e-5); the damping (1 N s/m per seat: its loss factor at omega' = kappa v is
    # < 1e-4, a second-order effect on |w|) and 0.01 Hz are below 1e-6
    assert abs(got - ref) < 3e-5 * ref, (got, ref)


def mt_per_zone(mt, omega):
    """Resolve the auto quadrature of a track for a grid (what receptances() would use)."""
    mt.receptances(omega, np.array([0.0]), 0)
    return mt.per_zone


def test_quadrature_is_error_controlled(sysb):
    f = np.geomspace(1, 150, 40)
    w = 2 * np.pi * f
    X = wheel_positions(sysb)
    mt = MovingTrack(sysb.track, V250)
    A = mt.receptances(w, X, 1)
    assert mt.quadrature_error < 1e-6
    fine = MovingTrack(sysb.track, V250, KappaQuadrature(per_zone=3 * mt.per_zone, zones=4)).receptances(w, X, 1)
    scale = np.max(np.abs(fine[4:8, 4:8]), axis=(0, 1))
    assert np.max(np.abs(A - fine) / scale) < 1e-6


def test_convergence_in_harmonics_and_front_rear_asymmetry(sysb):
    f = np.geomspace(5, 100, 30)
    res = [solve(sysb, speed=V250, f=f, frame="moving", n_harmonics=N) for N in (0, 1, 2)]
    for ch in ("contact1.force", "carbody.bounce.acc"):
        d01 = np.max(np.abs(res[1].psd(ch) / res[0].psd(ch) - 1))
        d12 = np.max(np.abs(res[2].psd(ch) / res[1].psd(ch) - 1))
        assert d12 < d01 < 1e-3  # the sleeper-passing coupling is weak on this track and converges
    auto = solve(sysb, speed=V250, f=f, frame="moving")
    assert auto.n_harmonics == 0 and auto.harmonic_changes[0] < 1e-3
    # the trailing wheel rides in the leading wheel's wake: 2.5 m behind a 50 Hz load the rail moves
    # several times more than 2.5 m ahead; at rest the two are equal (reciprocity, symmetry)
    w = 2 * np.pi * np.array([50.0])
    mv, st = MovingTrack(sysb.track, V250), MovingTrack(sysb.track, 0.0)
    behind, ahead = (abs(mv.alpha(w, 0.3, b, 0)[0, 0]) for b in (-2.5, 2.5))
    assert behind / ahead > 3
    behind0, ahead0 = (abs(st.alpha(w, 0.3, b, 0)[0, 0]) for b in (-2.5, 2.5))
    assert abs(behind0 / ahead0 - 1) < 1e-6


def test_moving_result_interface(sysb):
    f = np.geomspace(1, 150, 200)  # the first line, f_s = 115.7 Hz, inside
    r = solve(sysb, speed_kmh=250, f=f, frame="moving", n_harmonics=1)
    assert r.frame == "moving" and solve(sysb, speed_kmh=250, f=f).frame == "stationary"
    assert r.f_s == pytest.approx(V250 / sysb.track.l)
    # acceleration = (2 pi f)^4 displacement for the time-averaged PSD (every harmonic lands on f)
    assert_rel(r.psd("rail1.acc"), (2 * np.pi * f) ** 4 * r.psd("rail1.disp"), 1e-12, "acc vs disp")
    assert_rel(np.real(r.csd("contact1.force", "contact1.force")), r.psd("contact1.force"), 1e-12, "csd diag")
    C = r.csd_matrix(["contact1.force", "contact2.force"])
    assert_rel(C[1, 0], np.conj(C[0, 1]), 1e-12, "hermitian")
    with pytest.raises(ModelInputError, match="moving wheel"):
        r.psd("sleeper1.acc")
    assert "sleeper1.disp" not in r.channels and "rail1.acc" in r.channels
    fl, A = r.lines("contact1.force")
    assert fl[0] == pytest.approx(r.f_s)
    # the static load P0 = 61.3 kN passing sleepers: a force line of a few hundred N (reference: 398 N)
    assert 300 < abs(A[0]) < 500
    assert r.rms("contact1.force", lines=True) > r.rms("contact1.force")


@pytest.mark.parametrize("kmh", [2000, 5000])
def test_speed_near_critical_is_rejected_with_the_critical_speed(sysb, kmh):
    with pytest.raises(ModelInputError) as e:
        solve(sysb, speed_kmh=kmh, frame="moving")
    vcr = critical_speed(sysb.track) * 3.6  # 2745 km/h
    assert f"{vcr:.0f} km/h" in str(e.value) and "critical" in str(e.value)


def test_bad_frame_and_harmonics(sysb):
    with pytest.raises(ModelInputError, match="frame"):
        solve(sysb, speed_kmh=250, frame="rolling")
    with pytest.raises(ModelInputError, match="n_harmonics"):
        solve(sysb, speed_kmh=250, frame="moving", n_harmonics=-1)
    with pytest.raises(ModelInputError, match="per_zone"):
        KappaQuadrature(per_zone=3)


def test_exact_rail_stands_for_the_twins_hermite_rail(sysb):
    """The moving frame uses the exact rail for both rail models; that is justified by the stationary
    band powers of the exact rail against the twin's Hermite elements: < 0.3 % with 2 per bay (the
    timesim default), < 5e-4 with 4 (measured 0.22 % and 3e-4), against band intervals of several %."""
    f = np.geomspace(0.85, 100.0, 800)
    fc = 10 ** (np.arange(0, 20) / 10)  # third-octave centres 1 ... 79.4 Hz
    edges = [(c * 10 ** -0.05, c * 10 ** 0.05) for c in fc]
    exact = solve(sysb, speed_kmh=250, f=f)
    for ne, tol in ((2, 3e-3), (4, 5e-4)):
        fe = solve(sysb.with_overrides({"track.rail_model": "fe", "track.fe_elements_per_bay": ne}), speed_kmh=250, f=f)
        for name in ("contact1.force", "contact4.force", "rail1.acc", "wheelset1.bounce.acc", "carbody.bounce.acc"):
            r = np.array([fe.variance(name, b) / exact.variance(name, b) for b in edges])
            assert np.max(np.abs(r - 1)) < tol, (ne, name, np.max(np.abs(r - 1)))


def test_track_cache_serves_the_same_solution(sysb):
    """A second solve with the same TrackCache reuses the track's quadrature: identical spectra and lines,
    and the quadrature record (grid, error) of the first."""
    from freqsolver.solver import TrackCache

    f = np.geomspace(1.0, 100.0, 120)
    cache = TrackCache()
    a = solve(sysb, speed_kmh=200, f=f, frame="moving", track_cache=cache)
    b = solve(sysb, speed_kmh=200, f=f, frame="moving", track_cache=cache)
    c = solve(sysb, speed_kmh=200, f=f, frame="moving")
    for name in ("contact1.force", "contact4.force", "rail1.acc", "carbody.bounce.acc"):
        np.testing.assert_array_equal(b.psd(name), a.psd(name))
        np.testing.assert_array_equal(c.psd(name), a.psd(name))
        np.testing.assert_array_equal(b.lines(name)[1], a.lines(name)[1])
    assert b.quadrature == a.quadrature and a.quadrature["per_zone"] is not None


def _periodic_direct(track, omega: float, v: float, bs, K: float = 60.0, width: float = 0.25) -> np.ndarray:
    """alpha_0(omega; 0, b) = (1/2 pi) int exp(i kappa b) U_0 dkappa of the periodic track for each b in ``bs``.

    U_0 = (Q - k_s/l)/(D Q), Q = D (1 + k_s g), D = EI kappa^4 - m w'^2, w' = omega - kappa v (the
    kernel of freqsolver.moving written out; the quadrature is what is independent): on |kappa| < K
    16-point Gauss-Legendre on panels ``width`` wide, with extra panel edges at the free-beam roots
    D = 0 (the integrand's peaks are >= 0.1 rad/m wide); beyond K it is exp(i kappa b)/(EI kappa^4)
    to 1e-5 of itself (m v^2/(EI K^2)), by scipy's Fourier quadrature (QAWF).
    """
    EI, m, l = track.rail.EI, track.rail.m, track.l
    c = math.sqrt(m / EI)
    roots = []
    for sgn in (1, -1):  # kappa^2 = +-c (omega - kappa v)
        roots += [r.real for r in np.roots([1.0, sgn * c * v, -sgn * c * omega]) if abs(r.imag) < 1e-12]
    edges = np.unique(np.concatenate([np.arange(-K, K + 1e-9, width), [r for r in roots if abs(r) < K]]))
    x, wq = np.polynomial.legendre.leggauss(16)
    half = 0.5 * np.diff(edges)
    k = ((0.5 * (edges[1:] + edges[:-1]))[:, None] + half[:, None] * x[None, :]).ravel()
    wk = (half[:, None] * wq[None, :]).ravel()
    wp = omega - k * v
    ks = support_stiffness(track.support, wp)
    D = EI * k**4 - m * wp**2
    Q = D * (1.0 + ks * lattice_sum(k, wp, EI, m, l))
    U = (Q - ks / l) / (D * Q)
    out = []
    for b in bs:
        tot = np.sum(wk * np.exp(1j * k * b) * U)
        if b == 0.0:
            tail = 2.0 / (3.0 * EI * K**3)
        else:  # the sine parts of +-kappa cancel: int_{|kappa|>K} e^{i kappa b} f = 2 int_K^inf cos(kappa b) f
            # (the default epsabs, 1.5e-8, exceeds the whole tail: ~1.5e-6 / EI here)
            tail = 2.0 / EI * integrate.quad(lambda u: u**-4, K, np.inf, weight="cos", wvar=abs(b), epsabs=1e-19)[0]
        out.append((tot + tail) / (2 * np.pi))
    return np.array(out)


def test_auto_quadrature_against_adaptive_reference(sysb):
    """The automatic rule (per-frequency grids, the subtracted kernel, frequency interpolation) against
    an independent quadrature (16-point Gauss-Legendre panels, QUADPACK's QAWF for the tail) on
    3 frequencies x 3 offsets of a 1000-frequency request at 250 km/h.

    2 Hz is read from the frequency interpolation, 30 Hz from a 96-node-per-zone grid, 72 Hz from the
    finest (216), where the integrand's peak is sharpest (0.1 rad/m). Each part is checked to
    tol = 3e-8 of the point receptance (the nested grid, the spline's midpoints), so 2 tol bounds
    their sum; the reference's own error is <= 3e-11 (checked below). Measured, largest over the
    offsets: 1.2e-9 / 1.1e-9 / 4.6e-9 (the previous rule, one 216-node grid for all frequencies and a
    cut kappa^-4 tail: 3.0e-8 / 2.4e-8 / 5.3e-8)."""
    f = np.geomspace(0.2, 100.0, 1000)
    picks = [int(np.argmin(np.abs(f - fx))) for fx in (2.0, 30.0, 72.0)]
    bs = (0.0, 2.5, -17.5)
    mt = MovingTrack(sysb.track, V250)
    A = mt.receptances(2 * np.pi * f, np.array([0.0, -2.5, 17.5]), 0)  # b_jk = X_j - X_k: 0, 2.5, -17.5
    assert [int(mt.per_zone_f[i]) for i in picks] == [0, 96, 216]  # the three paths
    tol = mt.quad.tol
    for i in picks:
        w = 2 * np.pi * f[i]
        ref = _periodic_direct(sysb.track, w, V250, bs)
        # the reference against itself on panels half as wide: its own error (measured <= 3e-11: round-off
        # of the kernel written out next to its free-beam roots), far below tol
        assert np.max(np.abs(_periodic_direct(sysb.track, w, V250, bs, width=0.125) - ref)) < 1e-9 * abs(ref[0])
        scale = abs(A[0, 0, i])
        for (j, k), b, r in zip(((0, 0), (0, 1), (0, 2)), bs, ref):
            err = abs(A[j, k, i] - r) / scale
            assert err < 2 * tol, (f[i], b, err, A[j, k, i], r)
