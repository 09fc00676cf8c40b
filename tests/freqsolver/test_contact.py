"""Hertz contact with separation: moments, closures, impact, the equivalent-stiffness solve, safety predictions.

Every reference here is independent of the code under test: adaptive quadrature
(scipy.integrate.quad, QAWS with the algebraic end weight for the (m + Z)_+^nu
singularity), series expansions derived in the comments, direct integration of the
impact ODE (solve_ivp), and linear solves at a given stiffness.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from scipy import integrate, stats

from freqsolver import ModelInputError, load_system, solve
from freqsolver.comfort import comfort
from freqsolver.contact import (
    IMPACT_DURATION_FACTOR, Oscillator, compression_closure, equivalent_stiffness, flight_landing, force_closure,
    gaussian_moment, hertz_force, hertz_impact, impact_duration, linear_stiffness, predict_safety,
    slepian_force, static_compression,
)

PHI = lambda z: math.exp(-z * z / 2) / math.sqrt(2 * math.pi)


def quad_moment(nu, m):
    """E[(m + Z)_+^nu] by QAWS: int_{-m}^{b} phi(z) (z + m)^nu dz, the singular factor as the weight.

    Returns the value and quad's own error estimate. The upper limit b = max(-m, 0) + 40 drops
    a tail below phi(40) ~ 1e-348 (nothing in double precision).
    """
    if m > 38:  # no singular end in reach: plain quad of (1 + z/m)^nu phi(z) over |z| < 38
        v, e = integrate.quad(lambda z: (1 + z / m) ** nu * PHI(z), -38, 38, epsabs=0, epsrel=1e-13, limit=500)
        return m**nu * v, m**nu * e
    return integrate.quad(PHI, -m, max(-m, 0) + 40, weight="alg", wvar=(nu, 0), epsabs=0, epsrel=1e-13, limit=500)


# ---------------------------------------------------------------------------
# The law


def test_law_static_point_and_tangent():
    G, P0 = 5.135e-8, 61312.5
    d0 = static_compression(P0, G)
    assert hertz_force(d0, G) == pytest.approx(P0, rel=1e-14)
    h = 1e-6 * d0  # central difference: error (h^2/6) F''' / F' ~ 1e-13 relative
    slope = (hertz_force(d0 + h, G) - hertz_force(d0 - h, G)) / (2 * h)
    assert slope == pytest.approx(linear_stiffness(P0, G), rel=1e-8)
    assert linear_stiffness(P0, G) == pytest.approx(1.5 * P0 / d0, rel=1e-14)
    assert hertz_force(-1e-6, G) == 0.0  # never pulls
    assert linear_stiffness(P0, G) == pytest.approx(load_system().kh, rel=1e-14)


# ---------------------------------------------------------------------------
# Moments


@pytest.mark.parametrize("nu", [0.5, 1.5])
def test_moment_closed_form_against_quadrature(nu):
    # the pbdv range the closures use: quad's own estimate is < 1e-13 relative, so 1e-12 is the
    # agreement of two methods, not of one with itself
    for m in np.linspace(-1, 4, 26):
        ref, err = quad_moment(nu, m)
        assert err < 1e-13 * ref
        assert gaussian_moment(nu, m) == pytest.approx(ref, rel=1e-12), m


@pytest.mark.parametrize("nu", [1 / 3, 0.5, 1.5])
def test_moment_stable_forms_beyond_pbdv(nu):
    # pbdv alone is off by up to 1e-9 for 4.5 < |m| < 8; the Kummer (m > 4) and Gauss-Laguerre (m < -4)
    # forms must hold 1e-12 there and out to the tails, and be continuous at the switch |m| = 4
    ms = np.concatenate([np.linspace(-12, -3.5, 18), np.linspace(3.5, 12, 18), [20, 37, 50, 200, 1e4]])
    got = gaussian_moment(nu, ms)
    for m, g in zip(ms, got):
        ref, err = quad_moment(nu, m)
        assert err < 1e-13 * ref
        assert g == pytest.approx(ref, rel=1e-12), m
    for edge in (-4.0, 4.0):
        a, b = gaussian_moment(nu, np.nextafter(edge, -np.inf)), gaussian_moment(nu, np.nextafter(edge, np.inf))
        assert b == pytest.approx(a, rel=1e-13)


def test_moment_limits():
    # m -> +inf: E[(m + Z)^nu] = m^nu (1 + nu(nu-1)/(2 m^2) + ...); m -> -inf: Gamma(nu+1) phi(m) / |m|^(nu+1)
    m = 1e3
    assert gaussian_moment(1.5, m) == pytest.approx(m**1.5 * (1 + 1.5 * 0.5 / (2 * m * m)), rel=1e-11)
    m = -30.0
    assert gaussian_moment(0.5, m) == pytest.approx(math.gamma(1.5) * PHI(m) / 30**1.5, rel=5e-3)  # next term 1.5*2.5/900
    assert np.all(np.diff(gaussian_moment(0.5, np.linspace(-10, 10, 201))) > 0)  # dM/dm = nu M(nu-1) > 0
    with pytest.raises(ModelInputError):
        gaussian_moment(-1.0, 0.0)


# ---------------------------------------------------------------------------
# Closures


def test_compression_closure_reproduces_the_note():
    # docs: shared/notes/contact.md table, printed to 4 decimals (k) and 2 significant digits (P):
    # |k - printed| <= 5e-5 and |P - printed| <= half a unit of the 2nd digit
    table = {0.2: (0.9896, 3.7e-7), 0.3: (0.9751, 5.7e-4), 0.4: (0.9512, 8.4e-3), 0.5: (0.9185, 3.2e-2)}
    for r, (k, p) in table.items():
        pt = compression_closure(r)
        assert abs(pt.k_ratio - k) <= 5e-5
        assert abs(pt.p_separation - p) <= 0.05 * 10 ** math.floor(math.log10(p))


def test_compression_closure_solves_its_equation_by_quadrature():
    # E[F] = P0 and k_eq = E[dF/ddelta], evaluated by quad at the returned m (independent of pbdv)
    for r in (0.05, 0.3, 0.8, 1.5):
        pt = compression_closure(r)
        assert r**1.5 * quad_moment(1.5, pt.m)[0] == pytest.approx(1.0, rel=1e-12)
        assert math.sqrt(r) * quad_moment(0.5, pt.m)[0] == pytest.approx(pt.k_ratio, rel=1e-12)
        assert pt.p_separation == pytest.approx(stats.norm.cdf(-pt.m), rel=1e-14)


def test_compression_closure_small_sigma_slope():
    # Small r: E[F] = P0 gives dbar/delta0 = (1 + 3 r^2/8 + ...)^(-2/3) = 1 - r^2/4, and
    # E[(1 + x/dbar)^(1/2)] = 1 - r^2/8, so k_eq/kh = sqrt(1 - r^2/4)(1 - r^2/8) = 1 - r^2/4 + O(r^4).
    # Check the limit and that the remainder is O(r^4): halving r quarters it (ratio 4 within 10 %).
    dev = {}
    for r in (0.01, 0.02, 0.04):
        pt = compression_closure(r)
        dev[r] = (1 - pt.k_ratio) / r**2 - 0.25
    assert abs(dev[0.01]) < 1e-4
    assert 3.6 < dev[0.02] / dev[0.01] < 4.4 and 3.6 < dev[0.04] / dev[0.02] < 4.4
    assert compression_closure(0.0).k_ratio == 1.0
    assert compression_closure(1e-6).k_ratio == pytest.approx(1.0, abs=1e-12)


def test_force_closure_series_and_quadrature():
    # E[(1 + sZ)^(1/3)] = sum_k C(1/3, 2k) (2k-1)!! s^(2k) = 1 - s^2/9 - (10/81) s^4 - 0.35208 s^6 - 1.663 s^8 ...
    # (exact up to terms ~ phi(1/s)); so ((1 - k)/s^2 - 1/9)/s^2 = 10/81 + 0.35208 s^2 + O(s^4), |O| < 2 s^4
    for s in (0.01, 0.03, 0.1):
        pt = force_closure(s)
        q = ((1 - pt.k_ratio) / s**2 - 1 / 9) / s**2
        assert abs(q - 10 / 81 - 0.35208 * s**2) < 2 * s**4 + 2e-15 / s**4  # last: the moment's ~1e-15 accuracy in 1 - k
    for s in (0.2, 0.5, 1.0, 3.0):  # against quad of (1 + s z)^(1/3) phi(z) over z > -1/s
        ref = integrate.quad(lambda z: (1 + s * z) ** (1 / 3) * PHI(z), -1 / s, 40, epsabs=0, epsrel=1e-13,
                             limit=500, points=[0.0])[0]
        assert force_closure(s).k_ratio == pytest.approx(ref, rel=1e-10)  # quad near the cusp: ~1e-11
        assert force_closure(s).p_separation == pytest.approx(stats.norm.cdf(-1 / s), rel=1e-14)
    assert force_closure(0.0).k_ratio == 1.0


# ---------------------------------------------------------------------------
# Fixed point (scalar model with a known answer)


def test_fixed_point_on_a_one_wheel_model():
    # sigma_F = k a / (1 + k b): a contact spring k in series with a compliance b, driven by a
    # displacement of RMS a. The fixed point k = kh psi(sigma_F(k) / P0) is found independently by brentq.
    from scipy.optimize import brentq

    kh, P0, a, b = 1.15e9, 6.13e4, 2.0e-5, 2.0e-9
    sig = lambda k: k * a / (1 + k * b)
    info = equivalent_stiffness(lambda k: sig(k), kh, P0, 1.5 * P0 / kh, "force", rtol=1e-12, nw=1)
    k_ref = brentq(lambda k: kh * force_closure(sig(k) / P0).k_ratio - k, 0.5 * kh, kh, xtol=1e-3)
    assert info.k[0] == pytest.approx(k_ref, rel=1e-11)
    assert info.iterations >= 2 and info.residual <= 1e-12
    assert json.loads(json.dumps(info.to_dict()))["k_ratio"][0] == pytest.approx(k_ref / kh, rel=1e-11)
    with pytest.raises(ModelInputError) as e:  # one update cannot meet 1e-12
        equivalent_stiffness(lambda k: sig(k), kh, P0, 1.5 * P0 / kh, "force", rtol=1e-12, max_iter=1, nw=1)
    assert e.value.field == "contact"


# ---------------------------------------------------------------------------
# Impact


@pytest.mark.parametrize("m, v0", [(600.0, 0.1), (600.0, 1.0), (1200.0, 0.3)])
def test_hertz_impact_against_integration(m, v0):
    # m x'' = -k x^(3/2), x(0) = 0, x'(0) = v0 (no damping, no gravity), integrated with an event at the
    # return to x = 0; rtol 1e-11 gives the peak and the duration to ~1e-9
    G = 5.135e-8
    k = G**-1.5

    def rhs(t, y):
        return [y[1], -k * max(y[0], 0.0) ** 1.5 / m]

    leave = lambda t, y: y[0]
    leave.terminal, leave.direction = True, -1
    top = lambda t, y: y[1]
    t_guess = 3.2181 * (m * m / (k * k * v0)) ** 0.2
    sol = integrate.solve_ivp(rhs, (0, 3 * t_guess), [0.0, v0], method="DOP853", rtol=1e-11, atol=1e-18,
                              events=[leave, top], first_step=t_guess * 1e-6)
    t_c = sol.t_events[0][0]
    x_max = sol.y_events[1][0][0]
    F, dm = hertz_impact(m, v0, G)
    assert dm == pytest.approx(x_max, rel=1e-8)
    assert F == pytest.approx(k * x_max**1.5, rel=1e-8)
    assert impact_duration(m, v0, G) == pytest.approx(t_c, rel=1e-8)
    assert t_c == pytest.approx(3.2181 * (m * m / (k * k * v0)) ** 0.2, rel=2e-5)  # 5 printed digits
    assert IMPACT_DURATION_FACTOR == pytest.approx(2.9433, abs=5e-5)
    assert sol.y_events[0][0][1] == pytest.approx(-v0, rel=1e-8)  # rebound speed v0


def test_hertz_impact_with_preload_against_integration():
    # m x'' = P - k x^(3/2): the preload keeps pushing; the first maximum of x gives the peak
    G, m, P = 5.135e-8, 600.0, 61312.5
    k = G**-1.5
    for v0 in (0.0, 0.05, 0.5):
        top = lambda t, y: y[1]
        top.terminal, top.direction = True, -1
        sol = integrate.solve_ivp(lambda t, y: [y[1], (P - k * max(y[0], 0.0) ** 1.5) / m], (0, 0.05),
                                  [0.0, v0], method="DOP853", rtol=1e-11, atol=1e-18, events=[top], first_step=1e-9)
        x_max = sol.y_events[0][0][0]
        F, dm = hertz_impact(m, v0, G, preload=P)
        assert dm == pytest.approx(x_max, rel=1e-7)
        assert F == pytest.approx(k * x_max**1.5, rel=1e-7)
    assert hertz_impact(m, 0.0, G, preload=P)[0] == pytest.approx(2.5 * P, rel=1e-12)  # suddenly applied load


# ---------------------------------------------------------------------------
# The solve


@pytest.fixture(scope="module")
def baseline():
    return load_system()


@pytest.fixture(scope="module")
def lin(baseline):
    return solve(baseline, speed_kmh=250)


def test_linear_unchanged_and_given_stiffness(baseline, lin):
    assert lin.contact.law == "linear" and lin.contact.iterations == 0
    explicit = solve(baseline, speed_kmh=250, contact="linear", contact_stiffness=[baseline.kh] * 4)
    assert np.array_equal(explicit.H, lin.H)  # 1/kh per wheel: the same division, the same bits
    soft = solve(baseline, speed_kmh=250, contact_stiffness=0.5 * baseline.kh)
    assert not np.allclose(soft.psd("contact1.force"), lin.psd("contact1.force"), rtol=1e-3)


@pytest.mark.parametrize("closure", ["force", "compression"])
def test_equivalent_baseline(baseline, lin, closure):
    res = solve(baseline, speed_kmh=250, contact="equivalent", closure=closure)
    info = res.contact
    assert info.law == "equivalent" and info.closure == closure
    assert 1 <= info.iterations <= 6 and info.residual <= 1e-6
    rho = info.k_ratio
    # sigma_F / P0 ~ 0.095 here: k_eq/kh = 1 - s^2/9 ~ 0.999 (force); 1 - r^2/4 with r = s/1.5 (compression)
    assert np.all((rho > 0.998) & (rho < 1.0))
    # The fixed point satisfies its own equation: sigma from the returned response, through the closure
    P0, kh = baseline.static_wheel_load, baseline.kh
    d0 = 1.5 * P0 / kh
    for j in range(4):
        s = res.rms(f"contact{j + 1}.force")
        pt = force_closure(s / P0) if closure == "force" else compression_closure(s / info.k[j] / d0)
        assert abs(pt.k_ratio - rho[j]) <= 1e-6 * rho[j]
    # The same response as a linear solve at k_eq (bit for bit: the same code path)
    again = solve(baseline, speed_kmh=250, contact_stiffness=info.k)
    assert np.array_equal(again.H, res.H)
    # Spectra within a derived bound of the linear ones: to first order dS/S = (d ln S / d ln k) ln(k_eq/kh);
    # the sensitivity is measured by a linear solve at k = kh (1 - 1e-3); 1.2 x the first-order bound
    # covers the second-order term (|ln rho| ~ 1e-3) and the sensitivity's own finite-difference error.
    eps = 1e-3
    pert = solve(baseline, speed_kmh=250, contact_stiffness=kh * (1 - eps))
    for j in range(4):
        name = f"contact{j + 1}.force"
        sens = np.max(np.abs(pert.psd(name) / lin.psd(name) - 1)) / eps
        dev = np.max(np.abs(res.psd(name) / lin.psd(name) - 1))
        assert dev <= 1.2 * sens * abs(math.log(rho[j])) + 1e-12
        assert dev > 0  # it does change


def test_compression_closure_fails_at_large_level(baseline):
    big = baseline.with_overrides({"irregularity.A_v": baseline.irregularity.A_v * 300})
    f = np.geomspace(0.2, 100, 400)
    with pytest.raises(ModelInputError) as e:
        solve(big, speed_kmh=250, f=f, contact="equivalent", closure="compression")
    assert e.value.field == "contact" and "P(delta < 0)" in str(e.value)
    ok = solve(big, speed_kmh=250, f=f, contact="equivalent", closure="force")  # the force closure holds
    assert np.all(ok.contact.k_ratio > 0.8)


def test_contact_options_refused(baseline):
    for kw, field in [({"contact": "hertz"}, "contact"), ({"contact": "equivalent", "closure": "x"}, "closure"),
                      ({"contact_stiffness": [-1.0, 1, 1, 1]}, "contact_stiffness"),
                      ({"contact_stiffness": [1e9] * 3}, "contact_stiffness")]:
        with pytest.raises(ModelInputError) as e:
            solve(baseline, speed_kmh=250, **kw)
        assert e.value.field == field
    with pytest.raises(ModelInputError) as e:
        solve(baseline, speed_kmh=250, contact="equivalent", contact_max_iter=1, contact_rtol=1e-14)
    assert e.value.field == "contact"


@pytest.mark.parametrize("value", ["0", "-4e-7"])
def test_spectrum_scale_must_be_positive(baseline, value, tmp_path):
    with pytest.raises(ModelInputError) as e:
        baseline.with_overrides({"irregularity.A_v": float(value)})
    assert e.value.field == "irregularity.A_v"
    run = subprocess.run([sys.executable, "-m", "freqsolver", "psd", "--set", f"irregularity.A_v={value}",
                          "--n", "10", "--out", str(tmp_path / "x.csv")], capture_output=True, text=True, timeout=120)
    assert run.returncode == 2 and "irregularity.A_v" in run.stderr


def test_moving_frame_equivalent(baseline):
    f = np.geomspace(1.0, 80.0, 60)
    res = solve(baseline, speed_kmh=250, f=f, frame="moving", n_harmonics=1, contact="equivalent")
    info = res.contact
    assert res.frame == "moving" and info.law == "equivalent" and info.residual <= 1e-6
    assert np.all((info.k_ratio > 0.998) & (info.k_ratio < 1.0))
    for j in range(4):  # fixed point on the moving frame's time-averaged force variance
        s = res.rms(f"contact{j + 1}.force")
        assert abs(force_closure(s / baseline.static_wheel_load).k_ratio - info.k_ratio[j]) <= 1e-6
    again = solve(baseline, speed_kmh=250, f=f, frame="moving", n_harmonics=1, contact_stiffness=info.k)
    assert np.array_equal(again.psd("contact2.force"), res.psd("contact2.force"))
    assert np.array_equal(again.lines("contact2.force")[1], res.lines("contact2.force")[1])


# ---------------------------------------------------------------------------
# Safety predictions


def test_safety_linear_matches_comfort_and_closed_forms(baseline, lin):
    s = lin.safety()
    c = comfort(lin)
    P0 = baseline.static_wheel_load
    for j in (1, 2, 3, 4):
        assert s.value("p_separation", j) == pytest.approx(c.value("p_contact_loss", f"wheel{j}"), rel=1e-12)
        assert s.value("separation_rate", j) == pytest.approx(c.value("unloading_rate", f"wheel{j}"), rel=1e-12)
        assert s.value("max_force_expected", j) == pytest.approx(P0 + c.value("force_max_expected", f"wheel{j}"),
                                                                rel=1e-12)
    sig = s.sigma[0]
    assert s.p_unloading[0, -1] == pytest.approx(s.p_separation[0], rel=1e-12)  # dQ/Q < -1 is F < 0
    assert s.p_unloading[0, 0] == pytest.approx(0.5, rel=1e-15)
    assert s.p_upper[0, 1] == pytest.approx(stats.norm.sf(P0 / sig), rel=1e-12)  # F > 2 P0
    assert np.all(np.diff(s.p_unloading, axis=1) < 0)
    # the flight model on the baseline: a typical flight of ~1 ms lands gently (P_sep ~ 1e-26 here)
    assert np.all((s.flight_s > 0) & (s.flight_s < 3e-3)) and np.all(s.landing_speed > 0)
    assert np.all(s.impact_peak_max >= 0) and 0 < s.impact_mass < baseline.vehicle.share * baseline.vehicle.mw
    assert not s.sigma.flags.writeable
    d = json.loads(s.to_json())
    assert d["law"] == "linear" and len(d["p_unloading"]) == 4
    cols, rows = s.table()
    assert cols[0] == "law" and len(rows) == 4 * (11 + 4)
    with pytest.raises(ModelInputError):
        lin.safety(law="equivalent")


def test_safety_compression_distribution_by_quadrature(baseline):
    # the compression closure's force is F = k delta^(3/2) of delta ~ N(m sx, sx^2): P(F > c P0) and
    # P(F < (1 - x) P0) by quad of the Gaussian density over the corresponding delta ranges
    big = baseline.with_overrides({"irregularity.A_v": baseline.irregularity.A_v * 40})
    res = solve(big, speed_kmh=250, contact="equivalent", closure="compression")
    s = res.safety()
    assert s.law == "equivalent" and s.distribution == "compression"
    info = res.contact
    P0, G = big.static_wheel_load, big.contact.G
    d0 = info.delta0
    sx = res.rms("contact1.force") / info.k[0]
    mu = info.m[0] * sx
    dens = lambda d: PHI((d - mu) / sx) / sx
    Finv = lambda F: G * F ** (2 / 3)
    p_up = integrate.quad(dens, Finv(2 * P0), mu + 40 * sx, epsabs=0, epsrel=1e-12)[0]
    assert s.p_upper[0, 1] == pytest.approx(p_up, rel=1e-8)
    p_unl = integrate.quad(dens, mu - 40 * sx, Finv(0.5 * P0), epsabs=0, epsrel=1e-12)[0]
    assert s.p_unloading[0, 10] == pytest.approx(p_unl, rel=1e-8)  # x = 0.5
    assert s.p_separation[0] == pytest.approx(info.p_separation[0], rel=1e-12)
    assert d0 == pytest.approx(static_compression(P0, G), rel=1e-12)


# ---------------------------------------------------------------------------
# Flight and re-contact: the reduced model, integrated here with solve_ivp

MW, KP, CP = 600.0, 1.0e6, 25e3        # wheel on the primary suspension to a fixed bogie
MR, KR, CR = 200.0, 60e6, 60e3          # lumped track
P0R, D0R = 61.3e3, 80e-6                # static load, static compression
GR = D0R / P0R ** (2 / 3)
KHR = 1.5 * P0R / D0R
DIP_T = 0.02                            # centre of the dip [s]


def _reduced_run(a, w, law, t1=0.045):
    """Wheel + lumped track over a Gaussian dip r = -a exp(-((t - 20 ms)/w)^2) [m], from rest at the static state.

    Smooth (r'' continuous), so the contact resonance (~440 Hz) is not struck. Returns the
    1 us samples of t, the state, (r, r'), the compression excess x = z_r + r - z_w and the force.
    """
    kH = GR ** -1.5

    def r(t):
        u = (t - DIP_T) / w
        e = math.exp(-u * u)
        return -a * e, 2 * a * u / w * e

    def force(y, t):
        x = y[2] + r(t)[0] - y[0]
        return P0R + KHR * x if law == "linear" else kH * max(D0R + x, 0.0) ** 1.5

    def rhs(t, y):
        F = force(y, t)
        return [y[1], (F - P0R - KP * y[0] - CP * y[1]) / MW, y[3], (P0R - F - KR * y[2] - CR * y[3]) / MR]

    # max_step 5 us: >= 40 steps per Hertz impact (~0.3 ms here) and an error far below the tolerances
    sol = integrate.solve_ivp(rhs, (0, t1), [0, 0, 0, 0], method="DOP853", rtol=1e-10, atol=1e-13,
                              max_step=5e-6, dense_output=True)
    t = np.arange(0, t1, 1e-6)
    Y = sol.sol(t)
    rr = np.array([r(ti) for ti in t]).T
    x = Y[2] + rr[0] - Y[0]
    F = P0R + KHR * x if law == "linear" else kH * np.maximum(D0R + x, 0.0) ** 1.5
    return t, Y, rr, x, F


@pytest.mark.parametrize("a, w", [(3e-3, 3e-3), (2e-3, 2e-3)])
def test_flight_and_recontact_against_the_reduced_model(a, w):
    """One deep dip: the Hertz model flies once, lands hard (8-11 P0). flight_landing, fed the linear run's
    force from its zero down-crossing, must give the Hertz run's flight, landing speed and impact peak.

    The model's one approximation: the Hertz force equals the linear force until the separation.
    It does not quite: the Hertz law reaches F = 0 at x = -delta0, the linear one at -2 delta0/3, so
    the Hertz run separates later than the linear force crosses zero, by dt_s (the surface must
    drop delta0/3 = 27 um more at the still small opening speed; measured below, ~0.3 ms). That
    moves the start only: the flight measured from the Hertz separation is shorter than the
    prediction by up to dt_s, |T_pred - T| <= dt_s + 2 samples, while the landing instant, set by
    the whole flight's free motion, is not moved to first order: held to dt_s / 4. The landing
    speed and the peak (F ~ v^(6/5) at these speeds) are held to the fraction dt_s / T of the
    flight (<= 10 % here).
    """
    t, Y, rr, x, FL = _reduced_run(a, w, "linear")
    th, Yh, rh, xh, FN = _reduced_run(a, w, "hertz")
    d = D0R + xh
    sep = np.nonzero((d[:-1] > 0) & (d[1:] <= 0))[0][0]
    land = np.nonzero((d[:-1] < 0) & (d[1:] >= 0))[0][0]
    T = th[land] - th[sep]
    v = (d[land + 1] - d[land - 1]) / 2e-6
    after = FN[land:]
    peak = after[np.nonzero(np.diff(after) < 0)[0][0]]  # the first maximum after the landing: the impact
    j = np.nonzero((FL[:-1] > 0) & (FL[1:] <= 0))[0][0]
    dFL = KHR * (Y[3, j:] + rr[1, j:] - Y[1, j:])
    got = flight_landing(t[j:] - t[j], np.stack([FL[j:], dFL]), [Oscillator(MW, KP, CP), Oscillator(MR, KR, CR)],
                         KHR, GR)
    dt_s = th[sep] - t[j]
    assert 0 < dt_s < 0.1 * T  # the premise: the Hertz run separates a little after the linear crossing
    assert abs(got.flight_s - T) <= dt_s + 2e-6
    assert abs(t[j] + got.flight_s - th[land]) <= 0.25 * dt_s
    assert got.landing_speed == pytest.approx(v, rel=dt_s / T)
    assert got.peak == pytest.approx(peak, rel=dt_s / T)
    assert peak > 5 * P0R and got.mass == pytest.approx(MW * MR / (MW + MR), rel=1e-12)


def test_slepian_force_starts_at_the_crossing_with_its_slope():
    # E[F(t) | F(0) = 0, F'(0) = -s]: F(0) = 0 and F'(0) = -s exactly; for small t the parabola
    # -s t + P0 (lam2/lam0) t^2 / 2 (Rice's excursion), the next term O(t^3)
    f = np.linspace(0.5, 100, 4000)
    S = 1e7 / (1 + (f / 30) ** 4)
    w = 2 * np.pi * f
    lam0, lam2 = np.trapezoid(S, f), np.trapezoid(w * w * S, f)
    t = np.array([0.0, 1e-5, 2e-5])
    F, dF = slepian_force(f, S, 6e4, 1e6, t)
    assert F[0] == pytest.approx(0.0, abs=1e-9) and dF[0] == pytest.approx(-1e6, rel=1e-12)
    par = -1e6 * t + 0.5 * 6e4 * lam2 / lam0 * t**2
    assert F[1:] == pytest.approx(par[1:], rel=1e-3)


@pytest.mark.parametrize("nt", [2001, 7, 3])
def test_slepian_history_by_split_angles_equals_the_direct_sums(nt):
    """The Slepian history's cosine/sine sums on a uniform time grid (``_trig_sums`` by the angle
    split ``t = (B a + b) dt``) equal the direct tables (numpy's cos/sin of ``w t``, summed with the
    same weights) to round-off: the arguments reach w t ~ 6e3 rad here, whose cosine is only known to
    ~1e-12 (the argument's ulp), so 1e-11 of the weights' absolute sum; a non-uniform grid takes the
    direct path. The parts come from a cache keyed by the inputs' bytes: a second call returns the same
    read-only arrays, and another grid another result."""
    from freqsolver.contact import _slepian_parts, _trig_sums

    rng = np.random.default_rng(3)
    f = np.sort(rng.uniform(0.1, 1000.0, 900))
    w = 2 * np.pi * f
    U = rng.normal(size=(3, f.size))
    t = np.linspace(0.0, 1.0, nt)
    C, Sn = _trig_sums(t, w, U)
    wt = np.outer(t, w)
    scale = np.abs(U).sum(1)[:, None]
    assert np.all(np.abs(C - U @ np.cos(wt).T) <= 1e-11 * scale)
    assert np.all(np.abs(Sn - U @ np.sin(wt).T) <= 1e-11 * scale)
    t2 = t ** 2  # not uniform: the direct tables
    C2, S2 = _trig_sums(t2, w, U)
    assert np.array_equal(C2, U @ np.cos(np.outer(t2, w)).T) and np.array_equal(S2, U @ np.sin(np.outer(t2, w)).T)
    S = 1e7 / (1 + (f / 30) ** 4)
    a = _slepian_parts(f, S, t)
    b = _slepian_parts(f.copy(), S.copy(), t.copy())
    assert all(x is y for pa, pb in zip(a, b) for x, y in zip(pa, pb))
    assert not a[0][0].flags.writeable
    c = _slepian_parts(f, S, t * 1.5)
    assert not np.array_equal(c[0][0], a[0][0])


def test_contact_names_exported_from_the_package():
    import freqsolver
    from freqsolver import contact

    for name in contact.__all__:
        assert name in freqsolver.__all__ and getattr(freqsolver, name) is getattr(contact, name), name
