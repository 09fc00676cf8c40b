"""Hertz wheel-rail contact with loss of contact: the law, Gaussian moments, statistical linearisation, safety.

Pure numerics, no I/O; the derivations and the evidence are in ``docs/contact.md``.

The law
    On the total compression ``delta = delta0 + x`` [m], ``x = z_rail + r - z_wheel``
    (compression positive, docs/conventions.md section 3), the contact force is
    ``F = G^(-3/2) max(delta, 0)^(3/2)`` [N]: it never pulls. The static load ``P0``
    gives ``delta0 = G P0^(2/3)`` and the tangent stiffness there is the paper's
    ``kh = 3 P0^(1/3) / (2 G) = 1.5 P0 / delta0``.

Gaussian moments
    ``M(nu, m) = E[(m + Z)_+^nu]``, ``Z ~ N(0, 1)``, is
    ``Gamma(nu + 1) exp(-m^2/4) D_(-nu-1)(-m) / sqrt(2 pi)`` (parabolic-cylinder function,
    ``scipy.special.pbdv``). ``pbdv`` is accurate to ~1e-15 for ``|m| <= 4`` and loses up to
    ~1e-9 between 4.5 and 8 (measured against quadrature), so outside ``|m| <= 4`` two other
    exact forms are used: for ``m > 4`` Kummer's transformation of the ``1F1`` representation
    (two positive terms, no cancellation, no overflow), and for ``m < -4`` the Laplace
    integral ``phi(m) a^(-nu-1) int t^nu e^(-t) exp(-t^2 / 2a^2) dt``, ``a = -m``, by a
    40-node generalised Gauss-Laguerre rule (error ~ ``c^n n!`` with ``c = 1/2a^2``, < 1e-15).

Statistical linearisation (two closures)
    - On the compression: ``x ~ N(0, sigma_x^2)`` and ``E[F] = P0`` give the mean compression
      ``m sigma_x`` from ``r^(3/2) M(3/2, m) = 1``, ``r = sigma_x / delta0``; then
      ``k_eq / kh = sqrt(r) M(1/2, m)`` and ``P(delta < 0) = Phi(-m)``.
    - On the force: ``F ~ N(P0, sigma_F^2)`` and the law inverted, ``dF/ddelta = (3/2) F^(1/3) / G``,
      give ``k_eq / kh = E[(F/P0)_+^(1/3)] = s^(1/3) M(1/3, 1/s)``, ``s = sigma_F / P0``;
      separation ``Phi(-1/s)``.
    :func:`equivalent_stiffness` iterates either with a response to the fixed point.

Running safety (:func:`predict_safety`)
    From the spectral moments of the dynamic contact force ``f = F - P0`` (``m0`` [N^2],
    ``m2 = int f^2 S df`` [N^2 Hz^2]): separation probability, Rice rate of separation,
    mean flight, the unloading curve ``P(dQ/Q < -x)``, the upper tail ``P(F > c P0)``, the
    expected largest force in a run and a re-contact impact estimate from a flight model
    (:func:`flight_landing` on the Slepian force of :func:`slepian_force`, then :func:`hertz_impact`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Callable, NamedTuple

import numpy as np
from scipy import optimize, special, stats

from .comfort import davenport_peak_factor, rice_rate
from .errors import ModelInputError

__all__ = [
    "hertz_constant", "hertz_force", "static_compression", "linear_stiffness",
    "gaussian_moment", "ClosurePoint", "compression_closure", "force_closure", "closure_point",
    "CLOSURES", "ContactInfo", "equivalent_stiffness",
    "hertz_impact", "impact_duration", "IMPACT_DURATION_FACTOR",
    "Oscillator", "Landing", "flight_landing", "slepian_force", "track_oscillator",
    "SafetyPrediction", "predict_safety",
]

#: closures of :func:`equivalent_stiffness`; the first is the default (provisional, docs/contact.md)
CLOSURES = ("force", "compression")

#: ``2 int_0^1 (1 - u^(5/2))^(-1/2) du``: Hertz impact duration ``t_c = 2.9433 delta_m / v0``
IMPACT_DURATION_FACTOR = 2.0 * math.sqrt(math.pi) * math.gamma(1.4) / math.gamma(0.9)

_SQ2PI = math.sqrt(2.0 * math.pi)
_LAGUERRE: dict = {}  # nu -> (nodes, weights), generalised Gauss-Laguerre (40 nodes)


# ---------------------------------------------------------------------------
# The law


def hertz_constant(G: float) -> float:
    """Hertz coefficient ``k = G^(-3/2)`` of ``F = k delta^(3/2)`` [N/m^(3/2)].

    Parameters
    ----------
    G : float
        Hertz contact constant [m/N^(2/3)], > 0.

    Returns
    -------
    float
    """
    return float(G) ** -1.5


def hertz_force(delta, G: float):
    """Hertz force with separation ``F = G^(-3/2) max(delta, 0)^(3/2)`` [N].

    Parameters
    ----------
    delta : float or ndarray
        Total compression [m] (positive: in contact).
    G : float
        Hertz contact constant [m/N^(2/3)].

    Returns
    -------
    float or ndarray
        [N], >= 0, shape of ``delta``.
    """
    return hertz_constant(G) * np.maximum(np.asarray(delta, dtype=float), 0.0) ** 1.5


def static_compression(P0: float, G: float) -> float:
    """Static compression ``delta0 = G P0^(2/3)`` [m] under the static load ``P0`` [N].

    Parameters
    ----------
    P0 : float
        Static wheel load [N].
    G : float
        [m/N^(2/3)].

    Returns
    -------
    float
    """
    return float(G) * float(P0) ** (2.0 / 3.0)


def linear_stiffness(P0: float, G: float) -> float:
    """Tangent stiffness at the static load ``kh = 3 P0^(1/3) / (2 G) = 1.5 P0 / delta0`` [N/m].

    Parameters
    ----------
    P0 : float
        [N].
    G : float
        [m/N^(2/3)].

    Returns
    -------
    float
    """
    return 3.0 * float(P0) ** (1.0 / 3.0) / (2.0 * float(G))


# ---------------------------------------------------------------------------
# Gaussian moments


def _moment_pbdv(nu, m):
    return special.gamma(nu + 1) * np.exp(-m * m / 4) * special.pbdv(-nu - 1, -m)[0] / _SQ2PI


def _moment_kummer(nu, m):
    # e^(-x) 1F1(a; b; x) = 1F1(b - a; b; -x), x = m^2/2: both terms > 0 for m > 0
    x = m * m / 2
    a = special.hyp1f1(-nu / 2, 0.5, -x) / special.gamma(1 + nu / 2)
    b = math.sqrt(2.0) * m * special.hyp1f1((1 - nu) / 2, 1.5, -x) / special.gamma((nu + 1) / 2)
    return special.gamma(nu + 1) * 2 ** (-(nu + 1) / 2) / math.sqrt(2.0) * (a + b)


def _moment_laguerre(nu, m):
    if nu not in _LAGUERRE:
        _LAGUERRE[nu] = special.roots_genlaguerre(40, nu)
    t, w = _LAGUERRE[nu]
    a = -m
    s = np.exp(-t[None, :] ** 2 / (2 * a[:, None] ** 2)) @ w
    return np.exp(-m * m / 2) / _SQ2PI * a ** (-nu - 1) * s


def gaussian_moment(nu: float, m):
    """``M(nu, m) = E[(m + Z)_+^nu]`` for ``Z ~ N(0, 1)`` (dimensionless).

    ``Gamma(nu + 1) exp(-m^2/4) D_(-nu-1)(-m) / sqrt(2 pi)`` for ``|m| <= 4``; stable exact
    forms beyond (module docstring). Checked against quadrature in tests/freqsolver/test_contact.py.

    Parameters
    ----------
    nu : float
        Order, > -1.
    m : float or ndarray
        Mean of the shifted Gaussian, in units of its standard deviation.

    Returns
    -------
    float or ndarray
        Shape of ``m``; > 0 (underflows to 0 below m ~ -38).
    """
    if not nu > -1:
        raise ModelInputError("nu", nu, "an order > -1")
    m_arr = np.asarray(m, dtype=float)
    flat = np.atleast_1d(m_arr).ravel()
    out = np.empty_like(flat)
    mid, hi, lo = np.abs(flat) <= 4.0, flat > 4.0, flat < -4.0
    if mid.any():
        out[mid] = _moment_pbdv(nu, flat[mid])
    if hi.any():
        out[hi] = _moment_kummer(nu, flat[hi])
    if lo.any():
        out[lo] = _moment_laguerre(nu, flat[lo])
    out = out.reshape(m_arr.shape)
    return float(out) if out.ndim == 0 else out


# ---------------------------------------------------------------------------
# Closures


class ClosurePoint(NamedTuple):
    """One statistical-linearisation state of a contact.

    Attributes
    ----------
    k_ratio : float
        ``k_eq / kh`` [-].
    p_separation : float
        Probability of no contact under the closure's Gaussian assumption [-].
    m : float
        Mean of the Gaussian variable over its standard deviation: the mean
        compression over ``sigma_x`` (compression closure) or ``P0 / sigma_F`` (force closure).
    """

    k_ratio: float
    p_separation: float
    m: float


def compression_closure(r: float) -> ClosurePoint:
    """Closure on the compression: Gaussian ``x`` with ``r = sigma_x / delta0``.

    Solves ``r^(3/2) M(3/2, m) = 1`` (``E[F] = P0``) for ``m``; ``k_eq/kh = sqrt(r) M(1/2, m)``,
    ``P(delta < 0) = Phi(-m)``.

    Parameters
    ----------
    r : float
        Standard deviation of the compression over the static compression [-], >= 0.

    Returns
    -------
    ClosurePoint

    Raises
    ------
    ModelInputError
        ``r`` negative or not finite, or so large that the mean compression would lie
        below -37 sigma (no representable solution).
    """
    if not (r >= 0 and math.isfinite(r)):
        raise ModelInputError("r", r, "a finite sigma_x / delta0 >= 0")
    if r == 0:
        return ClosurePoint(1.0, 0.0, math.inf)
    lr = 1.5 * math.log(r)
    g = lambda m: lr + math.log(gaussian_moment(1.5, m))
    hi = 1.0 / r + 1.0  # Jensen: M(3/2, m) >= m^(3/2), so g(m) > 0 for m > 1/r
    lo = min(0.0, hi - 2.0)
    while g(lo) > 0:
        lo -= 2.0
        if lo < -37.0:
            raise ModelInputError("r", r, "sigma_x / delta0 small enough that E[F] = P0 has a mean compression "
                                  "above -37 sigma_x")
    m = optimize.brentq(g, lo, hi, xtol=1e-15 * max(1.0, abs(hi)), rtol=4 * np.finfo(float).eps, maxiter=200)
    return ClosurePoint(float(math.sqrt(r) * gaussian_moment(0.5, m)), float(stats.norm.cdf(-m)), float(m))


def force_closure(s: float) -> ClosurePoint:
    """Closure on the force: ``F ~ N(P0, sigma_F^2)`` with ``s = sigma_F / P0``.

    ``k_eq / kh = E[(F/P0)_+^(1/3)] = s^(1/3) M(1/3, 1/s)`` (``= 1 - s^2/9 + O(s^4)``);
    separation ``Phi(-1/s)``.

    Parameters
    ----------
    s : float
        Standard deviation of the force over the static load [-], >= 0.

    Returns
    -------
    ClosurePoint
    """
    if not (s >= 0 and math.isfinite(s)):
        raise ModelInputError("s", s, "a finite sigma_F / P0 >= 0")
    if s == 0:
        return ClosurePoint(1.0, 0.0, math.inf)
    return ClosurePoint(float(s ** (1 / 3) * gaussian_moment(1 / 3, 1 / s)), float(stats.norm.cdf(-1 / s)), 1 / s)


def closure_point(closure: str, sigma_force: float, k: float, P0: float, delta0: float) -> ClosurePoint:
    """The closure's state for a contact whose linear(ised) force has standard deviation ``sigma_force``.

    Parameters
    ----------
    closure : {"force", "compression"}
    sigma_force : float
        Standard deviation of the dynamic contact force [N].
    k : float
        Contact stiffness that produced it [N/m] (the compression is ``f / k``).
    P0 : float
        Static load [N].
    delta0 : float
        Static compression [m].

    Returns
    -------
    ClosurePoint
    """
    if closure == "force":
        return force_closure(sigma_force / P0)
    if closure == "compression":
        return compression_closure(sigma_force / k / delta0)
    raise ModelInputError("closure", closure, "one of " + ", ".join(repr(c) for c in CLOSURES))


@dataclass(frozen=True)
class ContactInfo:
    """How the contact of a solve was modelled (``RandomResponse.contact``).

    Attributes
    ----------
    law : {"linear", "equivalent"}
    closure : str or None
        ``"force"`` or ``"compression"`` for ``law="equivalent"``.
    kh : float
        Tangent Hertz stiffness at the static load [N/m].
    k : tuple of float
        Contact stiffness used per wheel [N/m] (``kh`` for the linear law).
    P0 : float
        Static wheel load [N].
    delta0 : float
        Static compression ``1.5 P0 / kh`` [m] (``G P0^(2/3)`` unless ``contact.kh`` is set).
    iterations : int
        Response evaluations of the fixed point (0: linear, or given stiffness).
    rtol : float
        Relative tolerance on ``k_eq`` the iteration met.
    residual : float
        Last relative change ``max_j |k_(n+1) - k_n| / k_n``.
    sigma_force : tuple of float
        Standard deviation of the dynamic force per wheel at ``k`` [N].
    p_separation : tuple of float
        The closure's separation probability per wheel.
    m : tuple of float
        The closure's ``m`` per wheel (:class:`ClosurePoint`).
    history : tuple of tuple of float
        ``k / kh`` per wheel at every evaluation (first: the start).
    """

    law: str
    closure: str | None
    kh: float
    k: tuple
    P0: float
    delta0: float
    iterations: int = 0
    rtol: float = 0.0
    residual: float = 0.0
    sigma_force: tuple = ()
    p_separation: tuple = ()
    m: tuple = ()
    history: tuple = ()

    @property
    def k_ratio(self) -> np.ndarray:
        """``k / kh`` per wheel, shape (nw,)."""
        return np.asarray(self.k) / self.kh

    def to_dict(self) -> dict:
        """JSON-serialisable form."""
        d = {k: getattr(self, k) for k in ("law", "closure", "kh", "P0", "delta0", "iterations", "rtol", "residual")}
        d.update(k=list(self.k), k_ratio=self.k_ratio.tolist(), sigma_force=list(self.sigma_force),
                 p_separation=list(self.p_separation), m=list(self.m), history=[list(h) for h in self.history])
        return d


def equivalent_stiffness(force_std: Callable[[np.ndarray], np.ndarray], kh: float, P0: float, delta0: float,
                         closure: str = "force", *, k0=None, rtol: float = 1e-6, max_iter: int = 50,
                         relaxation: float = 1.0, nw: int = 4) -> ContactInfo:
    """Fixed point ``k_j = kh psi(sigma_j(k))`` of the equivalent contact stiffness per wheel.

    On the baseline the map is monotone (a stiffer contact carries a larger force and a
    smaller compression, and both closures return a larger ``k``), so the iteration from
    ``kh`` descends to the largest fixed point, the one connected to the linear contact, and
    the fixed point moves continuously with the irregularity level (docs/contact.md); it stops when
    ``max_j |k_(n+1) - k_n| / k_n <= rtol`` and returns ``k_n``, the stiffness of the last
    evaluated response.

    Parameters
    ----------
    force_std : callable
        ``force_std(k) -> sigma``: standard deviation [N] of each wheel's dynamic contact
        force, shape (nw,), for contact stiffnesses ``k`` [N/m], shape (nw,).
    kh : float
        Tangent stiffness at the static load [N/m].
    P0 : float
        Static load [N].
    delta0 : float
        Static compression [m].
    closure : {"force", "compression"}
    k0 : array_like, shape (nw,), optional
        Start [N/m]; default ``kh`` for every wheel.
    rtol : float
        Relative tolerance on ``k`` (> 0).
    max_iter : int
        Largest number of updates.
    relaxation : float
        ``k <- k + relaxation (T(k) - k)``, in (0, 1].
    nw : int
        Number of wheels (when ``k0`` is not given).

    Returns
    -------
    ContactInfo

    Raises
    ------
    ModelInputError
        ``contact`` when the fixed point is not reached within ``max_iter`` updates, or the
        compression closure's mean compression turns negative (``P(delta < 0) > 1/2``: the
        wheel is off the rail most of the time, and a linearisation about a closed contact
        means nothing); ``closure``,
        ``rtol``, ``max_iter``, ``relaxation`` for bad settings.
    """
    if closure not in CLOSURES:
        raise ModelInputError("closure", closure, "one of " + ", ".join(repr(c) for c in CLOSURES))
    if not (rtol > 0 and math.isfinite(rtol)):
        raise ModelInputError("rtol", rtol, "a finite relative tolerance > 0")
    if not (isinstance(max_iter, (int, np.integer)) and max_iter >= 1):
        raise ModelInputError("max_iter", max_iter, "a whole number >= 1")
    if not (0 < relaxation <= 1):
        raise ModelInputError("relaxation", relaxation, "a factor in (0, 1]")
    k = np.full(nw, float(kh)) if k0 is None else np.array(k0, dtype=float).ravel()
    if not (np.all(np.isfinite(k)) and np.all(k > 0)):
        raise ModelInputError("contact_stiffness", k.tolist(), "finite stiffnesses > 0 N/m, one per wheel")
    history = [tuple(k / kh)]
    for it in range(1, max_iter + 1):
        sig = np.asarray(force_std(k), dtype=float)
        pts = [closure_point(closure, s, kj, P0, delta0) for s, kj in zip(sig, k)]
        if closure == "compression" and min(p.m for p in pts) < 0:
            j = int(np.argmin([p.m for p in pts]))
            raise ModelInputError(
                "contact", "equivalent",
                f"the compression closure leaves its range at this level: at iteration {it} wheel {j + 1} has "
                f"sigma_x / delta0 = {sig[j] / k[j] / delta0:.3g}, a mean compression below zero and "
                f"P(delta < 0) = {pts[j].p_separation:.3g} > 0.5 (the wheel off the rail most of the time); allowed: a "
                f"response with a positive mean compression (use closure='force', or contact='linear')")
        target = kh * np.array([p.k_ratio for p in pts])
        res = float(np.max(np.abs(target - k) / k))
        if res <= rtol:
            return ContactInfo("equivalent", closure, float(kh), tuple(float(x) for x in k), float(P0),
                               float(delta0), it, float(rtol), res, tuple(float(s) for s in sig),
                               tuple(p.p_separation for p in pts), tuple(p.m for p in pts), tuple(history))
        k = k + relaxation * (target - k)
        history.append(tuple(k / kh))
    raise ModelInputError("contact", "equivalent",
                          f"the {closure} closure did not converge to rtol = {rtol:g} in {max_iter} updates "
                          f"(last relative change {res:.3g}, k/kh = {np.round(k / kh, 6).tolist()}); allowed: a "
                          f"level where the fixed point exists (try relaxation < 1, or contact='linear')")


# ---------------------------------------------------------------------------
# Impact


def hertz_impact(mass: float, v0: float, G: float, preload: float = 0.0) -> tuple[float, float]:
    """Peak force and compression of a mass landing at ``v0`` on the Hertz spring ``F = G^(-3/2) delta^(3/2)``.

    Undamped, on a rigid base, starting at ``delta = 0``; a constant ``preload`` [N] pushes the
    mass on (the wheel's static load acting through the landing). Energy:
    ``m v0^2 / 2 + preload delta_m = (2/5) k delta_m^(5/2)``, ``k = G^(-3/2)``; without preload
    ``delta_m = (5 m v0^2 / (4 k))^(2/5)``; with ``v0 = 0`` the peak is ``2.5 preload``.

    Parameters
    ----------
    mass : float
        Effective mass [kg], > 0.
    v0 : float
        Approach speed [m/s], >= 0.
    G : float
        [m/N^(2/3)].
    preload : float
        Constant force on the mass towards the contact [N]; negative (pulling away) only with ``v0 > 0``.

    Returns
    -------
    F_max : float
        [N].
    delta_m : float
        Largest compression [m].
    """
    if not (mass > 0 and v0 >= 0 and (preload >= 0 or v0 > 0)):
        raise ModelInputError("impact", (mass, v0, preload), "mass > 0 kg, v0 >= 0 m/s, preload >= 0 N "
                              "(a negative preload only with v0 > 0)")
    k = hertz_constant(G)
    E = 0.5 * mass * v0 * v0
    if preload == 0:
        dm = (5.0 * E / (2.0 * k)) ** 0.4
    elif preload < 0:  # a net force pulling the bodies apart through the landing: h(0) = -E < 0
        h = lambda d: 0.4 * k * d**2.5 - preload * d - E
        d_hi = (5.0 * E / (2.0 * k)) ** 0.4
        dm = optimize.brentq(h, 0.0, d_hi, xtol=1e-18, rtol=4 * np.finfo(float).eps)
    else:
        h = lambda d: 0.4 * k * d**2.5 - preload * d - E  # < 0 at 0 (E > 0) or for small d (E = 0)
        d_lo = (2.5 * preload / k) ** (2 / 3)  # root of h for E = 0, a lower bound
        d_hi = d_lo + (5.0 * E / (2.0 * k)) ** 0.4 + 1e-300
        while h(d_hi) < 0:
            d_hi *= 2
        dm = d_lo if E == 0 else optimize.brentq(h, d_lo, d_hi, xtol=1e-18, rtol=4 * np.finfo(float).eps)
    return float(k * dm**1.5), float(dm)


def impact_duration(mass: float, v0: float, G: float) -> float:
    """Contact duration of the Hertz impact without preload ``t_c = 2.9433 delta_m / v0 = 3.2181 (m^2/(k^2 v0))^(1/5)`` [s].

    Parameters
    ----------
    mass : float
        [kg].
    v0 : float
        Approach speed [m/s], > 0.
    G : float
        [m/N^(2/3)].

    Returns
    -------
    float
    """
    return IMPACT_DURATION_FACTOR * hertz_impact(mass, v0, G)[1] / v0


# ---------------------------------------------------------------------------
# Flight and re-contact (docs/contact.md section 5)


class Oscillator(NamedTuple):
    """A body of the flight kernel: mass ``m`` [kg] on a spring ``k`` [N/m] and damper ``c`` [N s/m] to ground.

    ``k = c = 0`` is a free mass. The wheel on its primary suspension to a bogie held still,
    and the track at the wheel, are each one.

    Attributes
    ----------
    m : float
        Mass [kg], > 0.
    k : float
        Stiffness to ground [N/m], >= 0.
    c : float
        Damping to ground [N s/m], >= 0.
    """

    m: float
    k: float = 0.0
    c: float = 0.0

    def impulse(self, t):
        """Displacement and velocity per unit impulse from rest.

        Parameters
        ----------
        t : array_like
            Times after the impulse [s], >= 0.

        Returns
        -------
        h : ndarray
            [m/(N s)].
        dh : ndarray
            ``h'(t)`` [m/(N s^2)].
        """
        t = np.asarray(t, float)
        m, k, c = self
        if k == 0 and c == 0:
            return t / m, np.full_like(t, 1.0 / m)
        a = c / (2 * m)
        w2 = k / m - a * a
        if w2 > 0:
            wd = math.sqrt(w2)
            e = np.exp(-a * t)
            return e * np.sin(wd * t) / (m * wd), e * (wd * np.cos(wd * t) - a * np.sin(wd * t)) / (m * wd)
        r1, r2 = np.roots([m, c, k]).real  # overdamped (critical damping within rounding: r1 != r2)
        if r1 == r2:
            r1, r2 = r1 * (1 + 1e-9), r2 * (1 - 1e-9)
        e1, e2 = np.exp(r1 * t), np.exp(r2 * t)
        return (e1 - e2) / (m * (r1 - r2)), (r1 * e1 - r2 * e2) / (m * (r1 - r2))


class Landing(NamedTuple):
    """One flight and its re-contact (:func:`flight_landing`).

    Attributes
    ----------
    flight_s : float
        Time from separation to re-contact [s] (nan: no landing within the history).
    landing_speed : float
        Approach speed of the compression at re-contact [m/s].
    preload : float
        Net force pressing the bodies together through the impact, ``Q`` [N].
    peak : float
        Hertz impact peak of the two-body mass at ``landing_speed`` under ``preload`` [N].
    mass : float
        Two-body effective mass ``1 / sum(1/m_i)`` [kg].
    """

    flight_s: float
    landing_speed: float
    preload: float
    peak: float
    mass: float


def _conv(h, g, dt):
    """Trapezoidal ``int_0^t h(t - tau) g(tau) dtau`` on a uniform grid from 0.

    By FFT (``scipy.signal.fftconvolve``): ``np.convolve``'s direct sum is O(n^2) and took 11 s per call
    on the 25 000-sample flights of the tests (0.04 s by FFT; the two agree to ~1e-13 of max |y|).
    """
    from scipy.signal import fftconvolve

    y = fftconvolve(h, g)[: g.size] * dt
    return y - 0.5 * dt * (h[0] * g + h * g[0])


def flight_landing(t, force, kernel, kh: float, G: float) -> Landing:
    """Flight after a separation and the re-contact impact, from the linear model's force history.

    The bodies are linear, so with the same irregularity the Hertz relative displacement
    ``y_N`` and the linear one ``y_L`` differ by the response of the separated bodies to the
    force they do not carry: ``y_N = y_L + A * (F_L - F_N)`` (``*``: convolution,
    ``A = sum h_i`` the impulse responses of the kernel's bodies, each pushed by the pair).
    With ``F_N = F_L`` up to the separation (``F_L = 0`` at ``t = 0``) and ``F_N = 0`` in the flight,
    ``eps = A * F_L``; the contact closes when ``kh eps + F_L = 0`` (``y_N = -delta0``), at
    the approach speed ``v = dF_L/dt / kh + d eps/dt``. Through the impact the bodies move as
    the two-body mass ``mu`` pressed by ``Q = F_L + mu F_L''/kh - mu sum_i (c_i eps_i' + k_i eps_i)/m_i``
    (the force the linear model would carry, less the springs' and dampers' share of the flight's
    deviation), so the peak is :func:`hertz_impact` ``(mu, v, G, Q)``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Uniform times from the separation, ``t[0] = 0`` [s].
    force : ndarray, shape (n,) or (2, n)
        The linear model's total contact force ``F_L = P0 + f`` [N] at ``t``, ``force[0] = 0``
        (falling); or a pair ``(F_L, dF_L/dt)`` [N, N/s] (default: finite differences).
    kernel : sequence of Oscillator
        The separated bodies (e.g. the wheel on its primary suspension, the track at the wheel).
    kh : float
        Linear contact stiffness [N/m].
    G : float
        Hertz constant [m/N^(2/3)].

    Returns
    -------
    Landing
    """
    t = np.asarray(t, float)
    F = np.asarray(force, float)
    Fd = F[1] if F.ndim == 2 else np.gradient(F[()], t)
    F = F[0] if F.ndim == 2 else F
    dt = t[1] - t[0]
    mu = 1.0 / sum(1.0 / o.m for o in kernel)
    eps = np.zeros_like(t)
    parts = []
    for o in kernel:
        h, hd = o.impulse(t)
        e, ed = _conv(h, F, dt), _conv(hd, F, dt)
        eps += e
        parts.append((o, e, ed))
    phi = kh * eps + F
    i = np.nonzero((phi[1:-1] < 0) & (phi[2:] >= 0))[0]
    if not i.size:
        return Landing(math.nan, math.nan, math.nan, math.nan, mu)
    j = int(i[0]) + 1
    x = phi[j] / (phi[j] - phi[j + 1])
    at = lambda a: float(a[j] + x * (a[j + 1] - a[j]))
    Fdd = np.gradient(Fd, t)
    v = at(Fd) / kh
    Q = at(F) + mu * at(Fdd) / kh
    for o, e, ed in parts:
        v += at(ed)
        Q -= mu * (o.c * at(ed) + o.k * at(e)) / o.m
    peak = hertz_impact(mu, max(v, 0.0), G, Q)[0] if (v > 0 or Q >= 0) else 0.0
    return Landing(float(t[j] + x * dt), float(v), float(Q), float(peak), float(mu))


def slepian_force(f, S, P0: float, slope, t):
    """Conditional mean of the linear total force after a separation (Slepian model) [N].

    For a stationary Gaussian dynamic force with one-sided PSD ``S`` and covariance
    ``R(t) = int S cos(2 pi f t) df``, given a down-crossing of ``f = -P0`` at ``t = 0`` with
    slope ``-slope``: ``E[F_L(t)] = P0 (1 - R(t)/R(0)) + slope R'(t) / (-R''(0))`` (``f(0)`` and
    ``f'(0)`` are independent; Lindgren's Slepian process without its residual). Rice: at the
    crossings the slope is Rayleigh with scale ``sqrt(-R''(0)) = 2 pi sqrt(m2)``.

    Parameters
    ----------
    f, S : ndarray, shape (nf,)
        Frequencies [Hz] and the dynamic force PSD [N^2/Hz].
    P0 : float
        Static load [N].
    slope : float
        Falling slope of the force at the separation [N/s], > 0.
    t : ndarray
        Times after the separation [s].

    Returns
    -------
    F : ndarray
        ``E[F_L(t)]`` [N].
    dF : ndarray
        Its time derivative [N/s].
    """
    (a0, a1), (b0, b1) = _slepian_parts(f, S, t)
    return P0 * a0 + slope * a1, P0 * b0 + slope * b1


def _trig_sums(t, w, U):
    """``C[i, k] = sum_f U[i, f] cos(w_f t_k)`` and ``S[i, k]`` with ``sin``, for t on a uniform grid from 0.

    ``t_k = (B a + b) dt`` is split so that ``cos(w t_k) = cos(w B a dt) cos(w b dt) - sin sin`` (and
    sin likewise): the sums become matrix products of four small tables, (na + B) nf sines and cosines
    instead of 2 nt nf (2001 x 8000 on `verify run`'s grid: 0.45 -> 0.03 s per wheel, measured; the
    products of correctly rounded factors differ from the direct tables by a few ulp). Other grids:
    the direct tables.

    Parameters
    ----------
    t : ndarray, shape (nt,)
        Times [s].
    w : ndarray, shape (nf,)
        Angular frequencies [rad/s].
    U : ndarray, shape (nu, nf)
        Weights.

    Returns
    -------
    C, S : ndarray, shape (nu, nt)
    """
    nt = t.size
    dt = t[1] - t[0] if nt > 1 else 0.0
    uniform = nt > 2 and t[0] == 0.0 and np.allclose(t, np.arange(nt) * dt, rtol=1e-13, atol=0.0)
    if not uniform:
        wt = np.outer(t, w)
        return U @ np.cos(wt).T, U @ np.sin(wt).T
    B = int(math.ceil(math.sqrt(nt)))
    na = -(-nt // B)
    arg_a = np.outer(np.arange(na) * (B * dt), w)  # (na, nf)
    arg_b = np.outer(np.arange(B) * dt, w)  # (B, nf)
    ca, sa, cb, sb = np.cos(arg_a), np.sin(arg_a), np.cos(arg_b), np.sin(arg_b)
    nu = U.shape[0]
    Uc = (U[:, None, :] * ca[None, :, :]).reshape(nu * na, -1)  # (nu na, nf)
    Us = (U[:, None, :] * sa[None, :, :]).reshape(nu * na, -1)
    C = (Uc @ cb.T - Us @ sb.T).reshape(nu, na * B)[:, :nt]
    S = (Us @ cb.T + Uc @ sb.T).reshape(nu, na * B)[:, :nt]
    return C, S


_SLEPIAN_CACHE: "dict[bytes, tuple]" = {}
_SLEPIAN_CACHE_SIZE = 16


def _slepian_parts(f, S, t):
    """``((1 - R/R0, R'/(-R''0)), (their derivatives))``: the Slepian force is linear in ``P0`` and the slope.

    The covariance and its derivatives are the trapezoidal rule in f, as products of the
    (nt, nf) cosine and sine tables with the rule's weights times ``S``, ``w S``, ``w^2 S``
    (:func:`_trig_sums`; the three trapezoids over (nt, nf) temporaries took 0.55 s per wheel on
    `verify run`'s 8000-line grid, measured). The same history is asked for by
    every seed of a campaign case and both safety laws: the last results are kept, keyed by the
    arrays' bytes, read-only.
    """
    import hashlib

    f, S, t = (np.ascontiguousarray(a, float) for a in (f, S, t))
    key = hashlib.blake2b(b"".join(a.tobytes() for a in (f, S, t)) + repr((f.size, S.size, t.size)).encode(),
                          digest_size=20).digest()
    hit = _SLEPIAN_CACHE.get(key)
    if hit is not None:
        return hit
    w = 2 * np.pi * f
    q = np.zeros_like(f)  # trapezoid weights in f
    if f.size > 1:
        df = np.diff(f)
        q[:-1] += 0.5 * df
        q[1:] += 0.5 * df
    lam0, lam2 = np.trapezoid(S, f), np.trapezoid(w * w * S, f)
    U = np.stack([q * S, q * (w * w * S), q * (w * S)])  # weights of R, -R'', -R'
    C, Sn = _trig_sums(t, w, U)
    R, R2, R1 = C[0], -C[1], -Sn[2]
    out = ((1 - R / lam0, R1 / lam2), (-R1 / lam0, R2 / lam2))
    for pair in out:  # shared through the cache: read-only
        for a in pair:
            a.setflags(write=False)
    if len(_SLEPIAN_CACHE) >= _SLEPIAN_CACHE_SIZE:
        _SLEPIAN_CACHE.pop(next(iter(_SLEPIAN_CACHE)))
    _SLEPIAN_CACHE[key] = out
    return out


def track_oscillator(track, f=None) -> Oscillator:
    """A one-mass track at the wheel: least squares of ``1/R = k - m w^2 + i c w`` on the periodic track's point receptance.

    Fitted over 2-400 Hz (the band of flights of a few ms) at a wheel 0.3 m past a sleeper;
    the periodic track's resonances make it a rough fit (docs/contact.md section 5).

    Parameters
    ----------
    track : freqsolver.params.TrackParams
    f : ndarray, optional
        Fit frequencies [Hz]; default 300 log-spaced over 2-400 Hz.

    Returns
    -------
    Oscillator
    """
    from .periodic import PeriodicTrack

    f = np.geomspace(2.0, 400.0, 300) if f is None else np.asarray(f, float)
    w = 2 * np.pi * f
    K = 1.0 / PeriodicTrack(track, w).response(np.array([0.3]), coupling="independent").R[0, 0]
    k, m = np.linalg.lstsq(np.column_stack([np.ones_like(w), -w * w]), K.real, rcond=None)[0]
    c = float(np.linalg.lstsq(w[:, None], K.imag, rcond=None)[0][0])
    return Oscillator(float(m), float(k), c)


def _landings(f, S, P0, kernel, kh, G, slopes, nu0):
    """:func:`flight_landing` on the Slepian force for each slope; the history spans 1.5 / nu0."""
    t = np.linspace(0.0, 1.5 / nu0, 2001)
    (a0, a1), (b0, b1) = _slepian_parts(f, S, t)
    return [flight_landing(t, np.stack([P0 * a0 + s * a1, P0 * b0 + s * b1]), kernel, kh, G) for s in slopes]


# ---------------------------------------------------------------------------
# Running safety predictions


@dataclass(frozen=True, eq=False)
class SafetyPrediction:
    """Predicted running-safety figures of the contact forces of one response (immutable).

    Per-wheel arrays have shape (nw,), curves (nw, n). ``law`` names the contact model the
    response came from, ``distribution`` the Gaussian variable the figures assume
    (``"force"``: the dynamic force; ``"compression"``: the compression of the compression closure).

    Attributes
    ----------
    law : str
        ``"linear"`` or ``"equivalent"``.
    distribution : {"force", "compression"}
    wheels : tuple of int
    P0 : float
        Static wheel load [N].
    duration_s : float
        Run length of the expected largest values [s].
    sigma : ndarray
        Standard deviation of the dynamic force [N].
    nu0 : ndarray
        Rice zero up-crossing rate of the dynamic force ``sqrt(m2/m0)`` [1/s].
    p_separation : ndarray
        Probability of no contact [-].
    separation_rate : ndarray
        Rice rate of separations [1/s].
    mean_flight_s : ndarray
        ``p_separation / separation_rate`` [s].
    x : ndarray, shape (n,)
        Unloading levels ``dQ/Q`` [-].
    p_unloading : ndarray, shape (nw, n)
        ``P(dQ/Q < -x)`` [-].
    c : ndarray, shape (nc,)
        Force levels over ``P0`` [-].
    p_upper : ndarray, shape (nw, nc)
        ``P(F > c P0)`` for the total force [-].
    max_force_expected : ndarray
        Expected largest total force in ``duration_s`` (Davenport) [N].
    flight_s : ndarray
        Flight of a typical separation (the Rayleigh mean slope at the crossing) [s];
        nan without a flight kernel.
    landing_speed : ndarray
        Its approach speed at re-contact [m/s].
    impact_preload : ndarray
        Its net force pressing the bodies together through the impact [N].
    impact_peak : ndarray
        Its Hertz re-contact peak [N].
    impact_peak_max : ndarray
        Peak of the largest flight in ``duration_s``: the slope at the median of the largest
        of ``max(n, 1)`` Rayleigh slopes, ``n`` the expected number of separations [N].
    impact_mass : float
        Two-body effective mass of the impact [kg].
    k : ndarray
        Contact stiffness of the response [N/m].
    """

    law: str
    distribution: str
    wheels: tuple
    P0: float
    duration_s: float
    sigma: np.ndarray
    nu0: np.ndarray
    p_separation: np.ndarray
    separation_rate: np.ndarray
    mean_flight_s: np.ndarray
    x: np.ndarray = field(repr=False)
    p_unloading: np.ndarray = field(repr=False)
    c: np.ndarray = field(repr=False)
    p_upper: np.ndarray = field(repr=False)
    max_force_expected: np.ndarray = field(repr=False)
    flight_s: np.ndarray = field(repr=False)
    landing_speed: np.ndarray = field(repr=False)
    impact_preload: np.ndarray = field(repr=False)
    impact_peak: np.ndarray = field(repr=False)
    impact_peak_max: np.ndarray = field(repr=False)
    impact_mass: float = 0.0
    k: np.ndarray = field(default=None, repr=False)

    _ARRAYS = ("sigma", "nu0", "p_separation", "separation_rate", "mean_flight_s", "x", "p_unloading", "c",
               "p_upper", "max_force_expected", "flight_s", "landing_speed", "impact_preload", "impact_peak",
               "impact_peak_max", "k")
    #: (attribute, unit, note) of the per-wheel rows of :meth:`table`
    _ROWS = (("sigma", "N", "standard deviation of the dynamic force"),
             ("nu0", "1/s", "Rice zero up-crossing rate of the dynamic force"),
             ("p_separation", "-", "probability of no contact"),
             ("separation_rate", "1/s", "Rice rate of separations"),
             ("mean_flight_s", "s", "mean flight, p_separation / separation_rate"),
             ("max_force_expected", "N", "expected largest total force in the run (Davenport)"),
             ("flight_s", "s", "flight of a typical separation (flight model, Slepian force)"),
             ("landing_speed", "m/s", "its approach speed at re-contact"),
             ("impact_preload", "N", "its net force through the impact"),
             ("impact_peak", "N", "its Hertz re-contact peak (two-body mass)"),
             ("impact_peak_max", "N", "re-contact peak of the largest flight in the run"))

    def __post_init__(self):
        for name in self._ARRAYS:
            arr = np.array(getattr(self, name), dtype=float, copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    COLUMNS = ("law", "quantity", "location", "value", "unit", "note")

    def rows(self) -> list[dict]:
        """Per-wheel figures as row dicts (``law``, ``quantity``, ``location``, ``value``, ``unit``, ``note``)."""
        law = self.law if self.law == "linear" else f"{self.law}/{self.distribution}"
        out = []
        for i, j in enumerate(self.wheels):
            for name, unit, note in self._ROWS:
                out.append({"law": law, "quantity": name, "location": f"wheel{j}",
                            "value": float(getattr(self, name)[i]), "unit": unit, "note": note})
            for c, p in zip(self.c, self.p_upper[i]):
                out.append({"law": law, "quantity": f"p_force_above_{c:g}P0", "location": f"wheel{j}",
                            "value": float(p), "unit": "-", "note": f"P(F > {c:g} P0)"})
        return out

    def table(self) -> tuple[list[str], list[list]]:
        """Column names and rows (lists in :attr:`COLUMNS` order).

        Returns
        -------
        columns : list of str
        rows : list of list
        """
        return list(self.COLUMNS), [[r[c] for c in self.COLUMNS] for r in self.rows()]

    def value(self, quantity: str, wheel: int) -> float:
        """One per-wheel figure, e.g. ``value("p_separation", 1)``.

        Parameters
        ----------
        quantity : str
            A row name of :meth:`rows` (e.g. ``"impact_peak_max"``).
        wheel : int
            Wheel label.

        Returns
        -------
        float
        """
        for r in self.rows():
            if r["quantity"] == quantity and r["location"] == f"wheel{wheel}":
                return r["value"]
        raise KeyError((quantity, wheel))

    def to_dict(self) -> dict:
        """JSON-serialisable form (curves included)."""
        d = {"law": self.law, "distribution": self.distribution, "wheels": list(self.wheels), "P0": self.P0,
             "duration_s": self.duration_s, "impact_mass": self.impact_mass}
        d.update({n: getattr(self, n).tolist() for n in self._ARRAYS})
        return d

    def to_json(self) -> str:
        """:meth:`to_dict` as JSON text."""
        return json.dumps(self.to_dict(), indent=1)


def predict_safety(m0, m2, P0: float, k, G: float, *, distribution: str = "force",
                   delta0: float | None = None, mean_m=None, duration_s: float = 300.0, x=None, c=None,
                   wheels=None, law: str = "linear", force_psd=None, kernel=None) -> SafetyPrediction:
    """Running-safety figures from the spectral moments of the (linear or equivalent) dynamic contact force.

    ``distribution="force"``: the dynamic force ``f`` is Gaussian, ``N(0, m0)``; separation is
    ``f < -P0``. ``distribution="compression"``: the compression ``delta = delta0 + x`` is
    Gaussian with ``x = f / k`` and mean ``mean_m sigma_x`` (the compression closure), and the
    force is the Hertz law of it. Rates use Rice's formula (:func:`freqsolver.comfort.rice_rate`),
    exact for a stationary Gaussian process; the largest value Davenport's mean peak factor
    (:func:`freqsolver.comfort.davenport_peak_factor`, Poisson crossings).

    The impact estimate (given ``force_psd`` and ``kernel``): a separation is a down-crossing
    of ``F = 0`` by the linear force, whose slope is Rayleigh (Rice); the force after it is the
    Slepian conditional mean (:func:`slepian_force`); the flight, the landing speed and the
    preload at re-contact follow from the separated bodies (:func:`flight_landing`), and the
    peak is the Hertz impact of their two-body mass. ``impact_peak`` is for the mean slope,
    ``impact_peak_max`` for the largest flight expected in ``duration_s``. Validity:
    ``docs/contact.md`` section 5.

    Parameters
    ----------
    m0 : array_like, shape (nw,)
        Variance of the dynamic force [N^2].
    m2 : array_like, shape (nw,)
        ``int f^2 S df``, ``f`` in Hz [N^2 Hz^2].
    P0 : float
        Static wheel load [N].
    k : float or array_like, shape (nw,)
        Contact stiffness of the response [N/m] (``kh`` or ``k_eq``).
    G : float
        Hertz constant [m/N^(2/3)].
    distribution : {"force", "compression"}
    delta0 : float, optional
        Static compression [m]; needed for ``"compression"``.
    mean_m : array_like, shape (nw,), optional
        Mean compression over ``sigma_x`` (compression closure); default from
        :func:`compression_closure`.
    duration_s : float
        Run length T [s].
    x : array_like, optional
        Unloading levels ``dQ/Q`` in [0, 1]; default 0..1 in steps of 0.05.
    c : array_like, optional
        Upper-tail levels ``F / P0``; default (1.5, 2, 2.5, 3).
    wheels : sequence of int, optional
        Labels; default 1..nw.
    law : str
        Label of the contact model of the response.
    force_psd : (f, S), optional
        Frequencies [Hz], shape (nf,), and the dynamic force PSDs [N^2/Hz], shape (nw, nf):
        the covariance of the Slepian force. Without it (or ``kernel``) the impact figures are nan.
    kernel : sequence of Oscillator, optional
        The separated bodies of the flight (:func:`flight_landing`).

    Returns
    -------
    SafetyPrediction
    """
    m0, m2 = np.atleast_1d(np.asarray(m0, float)), np.atleast_1d(np.asarray(m2, float))
    nw = m0.size
    k = np.broadcast_to(np.asarray(k, float), (nw,)).copy()
    if not (np.all(m0 > 0) and np.all(m2 > 0) and np.all(np.isfinite(m0)) and np.all(np.isfinite(m2))):
        raise ModelInputError("m0, m2", (m0.tolist(), m2.tolist()), "finite spectral moments > 0")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ModelInputError("duration_s", duration_s, "a finite run length > 0 s")
    if distribution not in ("force", "compression"):
        raise ModelInputError("distribution", distribution, "'force' or 'compression'")
    x = np.round(np.arange(0, 21) * 0.05, 12) if x is None else np.asarray(x, float)
    c = np.array([1.5, 2.0, 2.5, 3.0]) if c is None else np.asarray(c, float)
    if np.any((x < 0) | (x > 1)):
        raise ModelInputError("x", x.tolist(), "unloading levels dQ/Q in [0, 1]")
    sig = np.sqrt(m0)
    nu0 = np.sqrt(m2 / m0)
    kH = hertz_constant(G)
    if distribution == "force":
        p_sep = stats.norm.cdf(-P0 / sig)
        rate = np.array([float(rice_rate(a, b, -P0)) for a, b in zip(m0, m2)])
        p_unl = stats.norm.cdf(-x[None, :] * P0 / sig[:, None])
        p_up = stats.norm.sf((c[None, :] - 1) * P0 / sig[:, None])
        pk = np.array([davenport_peak_factor(n * duration_s)[0] for n in nu0])
        fmax = P0 + pk * sig
    else:
        if delta0 is None:
            raise ModelInputError("delta0", delta0, "the static compression [m] (compression distribution)")
        sx = sig / k
        m = (np.array([compression_closure(s / delta0).m for s in sx]) if mean_m is None
             else np.broadcast_to(np.asarray(mean_m, float), (nw,)))
        # delta ~ N(m sx, sx^2): the compression's crossing rate of 0 has the force's nu0 (x = f / k)
        p_sep = stats.norm.cdf(-m)
        rate = nu0 * np.exp(-m**2 / 2)
        lim = delta0 * (1 - x[None, :]) ** (2 / 3)  # F < (1 - x) P0  <=>  delta < delta0 (1 - x)^(2/3)
        p_unl = stats.norm.cdf(lim / sx[:, None] - m[:, None])
        p_up = stats.norm.sf(delta0 * c[None, :] ** (2 / 3) / sx[:, None] - m[:, None])
        pk = np.array([davenport_peak_factor(n * duration_s)[0] for n in nu0])
        fmax = kH * np.maximum(sx * (m + pk), 0) ** 1.5
    with np.errstate(divide="ignore", invalid="ignore"):
        flight = np.where(rate > 0, p_sep / rate, 0.0)
    n_imp = np.full((4, nw), np.nan)  # flight, landing speed, preload, peak (typical); peak of the largest
    peak_max = np.full(nw, np.nan)
    mu = math.nan
    if force_psd is not None and kernel is not None:
        fq, S = np.asarray(force_psd[0], float), np.atleast_2d(np.asarray(force_psd[1], float))
        kernel = [Oscillator(*o) for o in kernel]
        for i in range(nw):
            sd = 2 * math.pi * math.sqrt(m2[i])  # Rayleigh scale of the slope at a crossing [N/s]
            n = max(rate[i] * duration_s, 1.0)
            s_max = sd * math.sqrt(-2 * math.log(1 - 2 ** (-1 / n)))  # median of the largest of n slopes
            typ, big = _landings(fq, S[i], P0, kernel, float(k[i]), G, (math.sqrt(math.pi / 2) * sd, s_max), nu0[i])
            n_imp[:, i] = typ.flight_s, typ.landing_speed, typ.preload, typ.peak
            peak_max[i], mu = big.peak, typ.mass
    return SafetyPrediction(law=law, distribution=distribution, wheels=tuple(wheels or range(1, nw + 1)),
                            P0=float(P0), duration_s=float(duration_s), sigma=sig, nu0=nu0, p_separation=p_sep,
                            separation_rate=rate, mean_flight_s=flight, x=x, p_unloading=p_unl, c=c, p_upper=p_up,
                            max_force_expected=fmax, flight_s=n_imp[0], landing_speed=n_imp[1],
                            impact_preload=n_imp[2], impact_peak=n_imp[3], impact_peak_max=peak_max,
                            impact_mass=float(mu), k=k)
