"""The vehicle *moving* on the infinite periodic track: moving-load receptances and harmonic balance.

The stationary solver (:mod:`freqsolver.solver`, the paper's method) keeps the
wheels at fixed track positions. Here they travel at speed ``v`` over the
discrete supports. Derivation in ``docs/moving-frame.md``; in short:

Moving harmonic load
    A unit load ``exp(i omega t)`` at ``x = v t + a`` (supports at ``x = n l``)
    is, by Fourier transform over wavenumber ``kappa``, a sum of travelling
    loads ``exp(i kappa x)`` at frequency ``omega' = omega - kappa v``. The
    steady response of the periodic track to one of them is a Bloch wave
    ``exp(i kappa x) sum_m U_m exp(i 2 pi m x / l)`` with (Poisson summation
    over the supports, exact Euler-Bernoulli rail, support dynamic stiffness
    ``k_s(omega')``)::

        D(k) = EI k^4 - m omega'^2,   kappa_m = kappa + 2 pi m / l,
        g    = (1/l) sum_m 1 / D(kappa_m)          (closed form: lattice_sum)
        U_m  = delta_m0 / D(kappa) - (k_s / l) / (D(kappa) D(kappa_m) (1 + k_s g)).

    The rail deflection at the moving point ``x = v t + a + b`` is then
    ``exp(i omega t) sum_m alpha_m exp(i m omega_s t)``, ``omega_s = 2 pi v / l``,
    ``alpha_m(omega; a, b) = exp(i 2 pi m (a + b) / l) (1/2 pi) int dkappa exp(i kappa b) U_m``.

Harmonic balance
    Contact forces ``f_j(t) = exp(i omega t) sum_n F_jn exp(i n omega_s t)``,
    ``|n| <= N``: the vehicle answers each harmonic at its own frequency
    ``omega + n omega_s``, the track couples harmonic ``n`` of wheel ``k`` to
    harmonic ``p`` of wheel ``j`` through ``alpha_{p-n}(omega + n omega_s; a_k, a_j - a_k)``,
    and the linear contact closes the loop; the coupled system is the
    pseudo-excitation solve of :func:`freqsolver.pem.pem_solve` on the
    harmonic-stacked vehicle.

Because the lattice sum ``g`` is ``2 pi / l``-periodic in ``kappa`` and
``omega + n omega_s - (kappa + 2 pi n / l) v = omega - kappa v``, one
evaluation of the track kernel on a ``kappa`` grid aligned with ``2 pi / l``
serves every harmonic shift.

The rail is the exact (continuous) Euler-Bernoulli beam for ``track.rail_model``
``"exact"`` and ``"fe"``, and the Timoshenko beam (:class:`TimoshenkoKernel`:
its kernel ``D = N(kappa^2)/d(kappa^2)``, a partial-fraction lattice sum, a
``kappa^-2 .. kappa^-5`` analytic tail) for ``"timoshenko"``. Euler-Bernoulli
against the time-domain twin's Hermite elements
(``timesim`` default 2 per bay, ``track.fe_elements_per_bay`` = 4 in the data)
the stationary third-octave band powers of force and rail acceleration differ
by less than 0.3 % (2 per bay) and 5e-4 (4 per bay) on the baseline
(``tests/freqsolver/test_moving.py``), far below any band interval.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import special

from .errors import ModelInputError
from .params import System, TrackParams
from .pem import pem_solve
from .support import support_stiffness
from .vehicle import vehicle_model

__all__ = [
    "KappaQuadrature", "lattice_sum", "critical_speed", "check_moving_speed", "MAX_SPEED_FRACTION",
    "MovingTrack", "harmonic_balance", "static_lines", "choose_harmonics", "TimoshenkoKernel",
]

#: highest speed the moving frame accepts, as a fraction of the critical speed
#: (:func:`critical_speed`); the kappa quadrature is proven to its tolerance up to
#: here (tests/freqsolver/test_moving.py), and the resonance sharpens beyond it.
MAX_SPEED_FRACTION = 0.6


@dataclass(frozen=True)
class KappaQuadrature:
    """Error-controlled midpoint rule over wavenumber, aligned with the zone width ``2 pi / l``.

    Attributes
    ----------
    per_zone : int or "auto"
        Nodes per zone of width ``2 pi / l``. ``"auto"`` (default): a grid per
        frequency, the smallest of 64, 96, 144, 216, 324, ... (steps 0.164 rad/m
        down by 2/3 at l = 0.6 m) whose receptances differ from those of three
        times as many nodes (a nested grid) by less than ``tol``, probed on up
        to 32 of the requested frequencies (:data:`_N_PROBES`); every other
        frequency takes the finer grid of the two probes around it in ``|omega|``.
        The largest is reported as :attr:`MovingTrack.per_zone`, each one as
        :attr:`MovingTrack.per_zone_f`.
    zones : int or "auto"
        Zones on each side of ``kappa = 0`` (the grid covers ``|kappa| < zones 2 pi / l``);
        ``"auto"``: N + 2 for N harmonics (harmonic p draws on wavenumbers near
        ``-2 pi p / l``; the cut changes the receptances by < 1e-8 at 100-400 km/h, measured
        against 6 zones); N + 4 for the Timoshenko rail. Euler-Bernoulli point terms: the kernel
        ``1/(EI (kappa^4 + c^4))`` is subtracted on the grid and integrated in closed form, and the
        remainder's ``kappa^-6 .. kappa^-8`` Laurent terms beyond the grid analytically
        (Timoshenko: its ``kappa^-2 .. kappa^-8`` terms); the support parts fall as
        ``kappa^-8`` or faster (Timoshenko: ``kappa^-4``).
    tol : float
        Target error of the receptances relative to the largest point
        receptance at each frequency. Default 3e-8: what the previous single-grid
        rule (target 1e-6) reached in fact, by its overshoot and window end error.
    interpolate : bool
        With ``per_zone="auto"`` and at least 256 frequencies, read the
        frequencies of the coarsest grid from a spline in frequency where its
        checks pass (:meth:`MovingTrack._interpolated`).

    Notes
    -----
    The rule converges geometrically for this smooth, damped integrand (its
    error is the aliasing of the response at distance ``2 pi / h`` along the
    track), so the difference to the 3x finer nested grid is the error of the
    coarse one; the largest over the probes (and the interpolation checks) is
    reported as :attr:`MovingTrack.quadrature_error`. Baseline, 250 km/h: 64
    nodes per zone (h = 0.164 rad/m: the bogies' 20 m offsets alias below
    it) up to ~25 Hz, 216 near 72 Hz, where the Doppler-shifted track waves
    are least damped; 0.2-21.7 Hz interpolated.
    """

    per_zone: object = "auto"
    zones: object = "auto"
    tol: float = 3e-8
    interpolate: bool = True

    def __post_init__(self):
        if not (self.per_zone == "auto" or (isinstance(self.per_zone, (int, np.integer)) and self.per_zone >= 8)):
            raise ModelInputError("quadrature.per_zone", self.per_zone, "must be 'auto' or a whole number >= 8")
        if not (self.zones == "auto" or (isinstance(self.zones, (int, np.integer)) and self.zones >= 1)):
            raise ModelInputError("quadrature.zones", self.zones, "must be 'auto' or a whole number >= 1")
        if not (isinstance(self.tol, (int, float)) and 1e-12 <= self.tol <= 1e-2):
            raise ModelInputError("quadrature.tol", self.tol, "must be a number in [1e-12, 1e-2]")
        if not isinstance(self.interpolate, bool):
            raise ModelInputError("quadrature.interpolate", self.interpolate, "must be true or false")


#: candidate wavenumber steps [rad/m] for ``per_zone="auto"``, each checked against a 3x finer
#: nested grid: 0.164 (64 nodes per zone at l = 0.6 m) down by 2/3 per step (coarser ones failed
#: 3e-8 at every frequency of the baseline: 48 nodes per zone gave 1e-4, the bogies' offsets aliasing). The step, not the
#: count per zone, is what the integrand needs: its peaks are ~1 rad/m wide whatever l is.
_STEPS = tuple(2 * math.pi / (0.6 * 144) * (2 / 3) ** k for k in range(-2, 10))

#: frequency interpolation of the receptances (:meth:`MovingTrack._interpolated`): the variable is
#: ``asinh(omega / _INTERP_WC)``, its node spacing ``_INTERP_DT``; tried for requests of at least
#: ``_INTERP_MIN`` frequencies. Baseline, 250 km/h: the demodulated integrals interpolate to 5e-10 over
#: 0.2-20 Hz with 96 nodes over 0.2-100 Hz (spacing 0.038), to 4e-4 above 20 Hz (measured).
_INTERP_WC = 2 * math.pi * 5.0
_INTERP_DT = 0.04
_INTERP_MIN = 256

#: frequencies of the output grid on which ``n_harmonics="auto"`` compares N and N + 1. 32, not 64:
#: the baseline's N = 0 -> 1 change at 50-500 km/h (3.5e-6 .. 1.0e-5, rtol 1e-3) moved by < 11 % and
#: the choice not at all, for half the pilots' cost (measured)
N_PILOT = 32

#: frequencies (of the requested grid, spread evenly in its |omega| order) on which ``per_zone="auto"``
#: probes the step; every other frequency takes the finer grid of the two probes around it
_N_PROBES = 32


def _nodes(l: float, per_zone: int, zones: int) -> tuple[np.ndarray, float]:
    """Midpoint nodes [rad/m], shape (2 zones per_zone,), and the step h [rad/m]."""
    z = 2 * math.pi / l
    h = z / per_zone
    n = 2 * zones * per_zone
    return -zones * z + (np.arange(n) + 0.5) * h, h


def lattice_sum(kappa, omega_p, EI: float, m: float, l: float) -> np.ndarray:
    """Lattice sum ``g = (1/l) sum_n 1 / (EI kappa_n^4 - m omega'^2)``, ``kappa_n = kappa + 2 pi n / l`` [m/N].

    Closed form with ``beta^4 = m omega'^2 / EI``::

        g = [sin(beta l)/(cos(beta l) - cos(kappa l)) - sinh(beta l)/(cosh(beta l) - cos(kappa l))] / (4 EI beta^3)

    with the differences of cosines written as products (no cancellation near
    the free-beam roots ``kappa_n = +-beta``). For ``beta l < 0.05`` the two
    terms cancel to ``(beta l)^4``, so the sum is taken directly there (41
    terms and the analytic remainder of the ``kappa_n^-4`` tail).

    Parameters
    ----------
    kappa : array_like
        Wavenumber [rad/m].
    omega_p : array_like
        Frequency [rad/s] (any sign), broadcast with ``kappa``.
    EI : float
        Rail bending stiffness [N m^2].
    m : float
        Rail mass per length [kg/m].
    l : float
        Support spacing [m].

    Returns
    -------
    ndarray
        ``g`` [m/N] (real: the rail is undamped), broadcast shape.
    """
    kappa = np.asarray(kappa, float)
    omega_p = np.asarray(omega_p, float)
    shape = np.broadcast_shapes(kappa.shape, omega_p.shape)
    if omega_p.shape != shape:  # every omega'-array below then has the full shape (in-place operations)
        omega_p = np.broadcast_to(omega_p, shape)
    # half angles: beta l / 2 from omega' alone, kappa l / 2 from kappa alone (broadcast, computed once each)
    hb = np.sqrt(np.abs(omega_p)) * (0.5 * l * (m / EI) ** 0.25)
    hk = 0.5 * l * kappa
    sk = np.sin(hk)
    # sin and cos of beta l / 2 from t = tan(beta l / 4): numpy's float64 tan is vectorised, its sin and cos
    # are not here (numpy 2.4, AVX-512: 3 against 15-19 ns per value, measured), and they are the
    # largest cost of the moving-frame quadrature; the results agree to a few ulp
    th = np.tan(hb * 0.5)
    t2 = th * th
    q = t2 + 1.0
    sb = th * 2.0
    sb /= q  # sin(beta l / 2)
    sbcb = 1.0 - t2
    sbcb *= sb
    sbcb /= q  # sin(beta l / 2) cos(beta l / 2)
    shb = np.sinh(hb)
    # cos(beta l) - cos(kappa l) = -2 (sin^2(beta l/2) - sin^2(kappa l/2)); near its zeros the relative error
    # of this difference is immaterial: those nodes are recomputed by _near_roots
    # in-place forms of c1 = -2 (sb - sk) (sb + sk), c2 = 2 (shb^2 + sk^2) = cosh(beta l) - cos(kappa l) and
    # out = (sb cb / c1 - shb sqrt(1 + shb^2) / c2) / (2 EI beta^3)
    c1 = sb - sk
    c1 *= sb + sk
    c1 *= -2.0
    sh2 = shb * shb
    c2 = sh2 + sk * sk
    c2 *= 2.0
    beta = hb * 2.0
    beta /= l
    beta3 = beta * beta
    beta3 *= beta  # not beta ** 3, as costly as a sine here
    beta3 *= 2.0 * EI
    with np.errstate(divide="ignore", invalid="ignore"):
        out = sbcb
        out /= c1
        t = sh2
        t += 1.0
        np.sqrt(t, out=t)
        t *= shb
        t /= c2
        out -= t
        out /= beta3
    if out.shape != shape:
        out = np.broadcast_to(out, shape).copy()
    small = hb < 0.025  # hb has the full shape
    if np.any(small):
        kappa_b, omega_b = np.broadcast_arrays(kappa, omega_p)
        z = 2 * math.pi / l
        k, w2 = kappa_b[small], m * omega_b[small] ** 2
        k = k - z * np.round(k / z)  # g is 2 pi / l periodic: sum around the reduced wavenumber
        M = 20
        # the terms n = -M..M as rows, summed down the rows: the same order as a loop over n (bitwise)
        nz = (np.arange(-M, M + 1) * z)[:, None]
        t = k[None, :] + nz
        np.square(t, out=t)
        np.square(t, out=t)  # kappa_n^4 as two squares (numpy's ** 4 calls pow)
        t *= EI
        t -= w2[None, :]
        np.divide(1.0, t, out=t)
        acc = np.add.reduce(t, axis=0)
        # remainder sum_{|n|>M} 1/(EI kappa_n^4) ~ 2/(EI z^4) sum_{n>M} n^-4 (kappa/z and beta shifts: O(M^-5))
        tail = 2.0 / (EI * z**4) * (1.0 / (3 * (M + 0.5) ** 3))
        out[small] = (acc + tail) / l
    return out


def _tail_kappa4(K: float, b: float) -> complex:
    """``int_K^inf exp(i b kappa) kappa^-4 dkappa`` for K > 0 (the Euler-Bernoulli point term's tail before the
    subtracted kernel; kept, tested against QAWF, as the n = 4 reference of :func:`_tail_power`).

    ``|b|^3 J_4(|b| K)`` with ``J_n(x) = int_x^inf exp(i u) u^-n du``: for
    ``x < 60`` from ``J_1 = -Ci(x) + i (pi/2 - Si(x))`` by the upward recursion
    ``J_n = (exp(i x) x^(1-n) + i J_(n-1)) / (n - 1)`` (round-off amplified by
    ~x^3/6 <= 4e4), beyond by the asymptotic series
    ``J_n = i exp(i x) x^-n sum_k (-i)^k (n)_k x^-k`` (its smallest term < 1e-20).
    """
    if b == 0.0:
        return 1.0 / (3.0 * K**3)
    x = abs(b) * K
    e = complex(math.cos(x), math.sin(x))
    if x < 60.0:
        si, ci = special.sici(x)
        J = -ci + 1j * (math.pi / 2 - si)
        for n in (2, 3, 4):
            J = (e * x ** (1 - n) + 1j * J) / (n - 1)
    else:
        term, acc, k = 1.0 + 0j, 0j, 0
        while abs(term) > 1e-18 and k < int(x):
            acc += term
            term *= -1j * (4 + k) / x
            k += 1
        J = 1j * e * x**-4 * acc
    J *= abs(b) ** 3
    return J if b > 0 else J.conjugate()


#: wavenumber [rad/m] of the subtracted kernel ``T = 1/(EI (kappa^4 + c^4))`` (see :func:`_sub_kernel_ft`):
#: its response ``exp(-c |x|/sqrt 2)`` decays faster than the track's slowest (the 1.2 /m quasi-static bowl
#: of the baseline), so subtracting it adds no aliasing; its tail beyond the grid, ``c^4/(EI kappa^8)``, is
#: integrated analytically.
_SUB_C = 3.0


def _sub_kernel_ft(b: float, EI: float, c: float = _SUB_C) -> float:
    """``(1/2 pi) int exp(i kappa b) / (EI (kappa^4 + c^4)) dkappa`` over the whole line [m/N].

    Closed form ``exp(-a) (cos a + sin a) / (2 sqrt 2 EI c^3)``, ``a = c |b| / sqrt 2`` (residues at
    ``c exp(i pi/4)``, ``c exp(3 i pi/4)``). Subtracting ``T`` from the point term on the grid
    leaves a remainder of order ``kappa^-6`` at the grid's edges: the midpoint rule's
    Euler-Maclaurin end error ``h^2 f'/24``, with ``f = exp(i kappa b)/(EI kappa^4)`` cut there,
    went with it (it was 1.7e-7 of the point receptance at b = 20 m, h = 0.18 rad/m).
    """
    a = c * abs(b) / math.sqrt(2.0)
    return math.exp(-a) * (math.cos(a) + math.sin(a)) / (2.0 * math.sqrt(2.0) * EI * c**3)


def _tail_power(K: float, b: float, n: int) -> complex:
    """``int_K^inf exp(i b kappa) kappa^-n dkappa`` for K > 0 and n >= 2.

    As :func:`_tail_kappa4` (which it equals for n = 4 up to round-off):
    ``|b|^(n-1) J_n(|b| K)`` by the upward recursion from ``J_1`` below
    ``x = 60``, by the asymptotic series beyond.
    """
    if b == 0.0:
        return 1.0 / ((n - 1) * K ** (n - 1))
    x = abs(b) * K
    e = complex(math.cos(x), math.sin(x))
    if x < 60.0:
        si, ci = special.sici(x)
        J = -ci + 1j * (math.pi / 2 - si)
        for k in range(2, n + 1):
            J = (e * x ** (1 - k) + 1j * J) / (k - 1)
    else:
        term, acc, k = 1.0 + 0j, 0j, 0
        while abs(term) > 1e-18 and k < int(x):
            acc += term
            term *= -1j * (n + k) / x
            k += 1
        J = 1j * e * x**-n * acc
    J *= abs(b) ** (n - 1)
    return J if b > 0 else J.conjugate()


@functools.lru_cache(maxsize=4096)
def _tail_high(K: float, b: float, n: int) -> complex:
    """``int_K^inf exp(i b kappa) kappa^-n dkappa`` for K > 0 and 6 <= n <= 8 (the far-field remainder's tail).

    Not by :func:`_tail_power`'s upward recursion: for n = 8 it amplifies round-off by
    ~x^7/7! (at x = |b| K = 52 the result was wrong in sign). Asymptotic series
    ``i exp(i x) x^-n sum_k (-i)^k (n)_k x^-k`` to its smallest term for ``x >= 40`` (that term
    is < 3e-9 of the sum), scipy's Fourier quadrature (QAWF) below. These tails are at most
    ~1e-7 of the point receptance (baseline, 2 zones), so either error is immaterial.
    """
    K, b = float(K), float(b)
    if b == 0.0:
        return 1.0 / ((n - 1) * K ** (n - 1))
    x = abs(b) * K
    if x >= 40.0:
        term, acc, k = 1.0 + 0j, 0j, 0
        while True:
            acc += term
            nxt = term * (-1j) * (n + k) / x
            k += 1
            if abs(nxt) >= abs(term) or abs(nxt) < 1e-17 * abs(acc):
                break
            term = nxt
        J = 1j * complex(math.cos(x), math.sin(x)) * x**-n * acc * abs(b) ** (n - 1)
    else:
        from scipy import integrate

        re = integrate.quad(lambda u: u**-n, K, np.inf, weight="cos", wvar=abs(b))[0]
        im = integrate.quad(lambda u: u**-n, K, np.inf, weight="sin", wvar=abs(b))[0]
        J = complex(re, im)
    return J if b > 0 else J.conjugate()


@functools.lru_cache(maxsize=4096)
def _tail_power_cached(K: float, b: float, n: int) -> complex:
    """:func:`_tail_power`, memoised."""
    return _tail_power(float(K), float(b), int(n))


class TimoshenkoKernel:
    """Wavenumber kernel of the Timoshenko rail: ``D(kappa, omega')`` with ``w = exp(i kappa x)/D`` under ``exp(i kappa x)``.

    From ``Q' = -m omega'^2 w - p``, ``M' = -Q - rhoI omega'^2 psi``,
    ``Q = kGA (w' - psi)``, ``M = EI psi'`` (docs/timoshenko.md)::

        D = N(u) / d(u),  u = kappa^2,
        N = EI u^2 - u (R + m omega'^2 EI/S) - m omega'^2 (1 - R/S),   d = 1 + (EI u - R)/S,

    ``S = kGA``, ``R = rhoI omega'^2``; ``S -> inf``, ``rhoI -> 0`` give
    ``EI kappa^4 - m omega'^2``. For large ``kappa``, ``1/D ~ 1/(S kappa^2)``.

    Parameters
    ----------
    EI, m, rhoI, kGA : float
        Rail constants [N m^2, kg/m, kg m, N].
    l : float
        Support spacing [m].
    """

    def __init__(self, EI: float, m: float, rhoI: float, kGA: float, l: float):
        self.EI, self.m, self.rhoI, self.S, self.l = EI, m, rhoI, kGA, l

    def parts(self, kappa, wp):
        """``N``, ``d`` and the scale ``|EI u^2| + |u| (R + m w'^2 EI/S) + m w'^2`` of N's terms (broadcast)."""
        u = kappa * kappa
        w2 = wp * wp
        R = self.rhoI * w2
        b = R + self.m * w2 * (self.EI / self.S)
        c = self.m * w2 * (1.0 - R / self.S)
        N = self.EI * u * u - u * b - c
        d = 1.0 + (self.EI * u - R) / self.S
        return N, d, self.EI * u * u + u * np.abs(b) + np.abs(c)

    def D(self, kappa, wp):
        """``D(kappa, omega')`` [N/m^2] (broadcast)."""
        N, d, _ = self.parts(kappa, wp)
        return N / d

    def _regular_sum(self, k, w, M: int = 30, skip_zero: bool = False):
        """``sum_n 1/D(k + n z)`` over all n (or all n != 0): the terms |n| <= M minus the regulariser
        ``1/(S (kappa_n^2 + c^2))``, c = 1/l, whose full sum is closed, plus the ``kappa^-4`` remainder
        of the difference (``C4 = ((S - R)/EI + u1 + u2 + c^2)/S``, error O(M^-5))."""
        l, S, EI = self.l, self.S, self.EI
        z = 2 * math.pi / l
        c = 1.0 / l
        ns = np.array([n for n in range(-M, M + 1) if not (skip_zero and n == 0)], float)
        kn = k[None, :] + (ns * z)[:, None]
        terms = 1.0 / self.D(kn, w[None, :]) - 1.0 / (S * (kn * kn + c * c))
        acc = np.add.reduce(terms, axis=0)
        # closed form of the regulariser's lattice sum: sum_n 1/(kappa_n^2 + c^2) = l sinh(cl) / (2c (cosh(cl) - cos(kl)))
        hk = 0.5 * l * k
        reg = l * math.sinh(c * l) / (2 * c * 2 * (math.sinh(0.5 * c * l) ** 2 + np.sin(hk) ** 2))
        if skip_zero:
            reg = reg - 1.0 / (k * k + c * c)
        w2 = w * w
        R = self.rhoI * w2
        su = (R + self.m * w2 * EI / S) / EI
        C4 = ((S - R) / EI + su + c * c) / S
        rem = 2.0 * C4 / z**4 * (1.0 / (3 * (M + 0.5) ** 3))
        return acc + reg / S + rem

    def lattice_sum(self, kappa, omega_p) -> np.ndarray:
        """``g = (1/l) sum_n 1/D(kappa_n, omega')`` [m/N] by partial fractions over the roots of N.

        With ``u1, u2`` the roots of ``N(u)`` (``u1 > 0 > u2`` below the shear
        cut-off ``omega'^2 = S/rhoI``, both positive above), ``1/D = A1/(u - u1) + A2/(u - u2)``,
        ``A_j = +-(EI u_j + S - R)/(S EI (u1 - u2))``, and
        ``sum_n 1/(kappa_n^2 - q^2) = l sin(ql)/(2q (cos(ql) - cos(kappa l)))``
        (and its sinh/cosh form for ``u2 = -p^2``), the differences of cosines
        written as products as in :func:`lattice_sum`. For ``q l < 0.05`` the two
        terms cancel, and the sum is taken directly (:meth:`_regular_sum`).

        Parameters
        ----------
        kappa, omega_p : array_like
            Wavenumber [rad/m] and frequency [rad/s], broadcast.

        Returns
        -------
        ndarray
            ``g`` [m/N] (real), broadcast shape.
        """
        kappa = np.asarray(kappa, float)
        omega_p = np.asarray(omega_p, float)
        shape = np.broadcast_shapes(kappa.shape, omega_p.shape)
        kap, wp = np.broadcast_to(kappa, shape), np.broadcast_to(omega_p, shape)
        EI, S, l = self.EI, self.S, self.l
        w2 = wp * wp
        R = self.rhoI * w2
        su = (R + self.m * w2 * EI / S) / EI  # u1 + u2
        pu = -self.m * w2 * (1.0 - R / S) / EI  # u1 u2 < 0
        with np.errstate(divide="ignore", invalid="ignore"):
            # roots without cancellation: u1 the larger in modulus, u2 = pu/u1 (below the shear cut-off
            # R < S: u1 > 0 > u2; above it both > 0)
            u1 = 0.5 * su + np.sqrt(0.25 * su * su - pu)
            u2 = pu / u1
            A1 = (EI * u1 / S + 1.0 - R / S) / (EI * (u1 - u2))
            A2 = -(EI * u2 / S + 1.0 - R / S) / (EI * (u1 - u2))
            hk = 0.5 * l * kap
            sk, ck = np.sin(hk), np.cos(hk)
            out = A1 * self._T(u1, sk, ck) + A2 * self._T(u2, sk, ck)
        hq = 0.5 * l * np.sqrt(np.abs(u1))
        small = (hq < 0.025) | (0.25 * l * l * np.abs(u2) < 0.025**2)
        if np.any(small):
            z = 2 * math.pi / l
            k = kap[small]
            k = k - z * np.round(k / z)
            out = np.array(out, copy=True)
            out[small] = self._regular_sum(k, wp[small]) / l
        return out

    def _T(self, u, sk, ck):
        """``(1/l) sum_n 1/(kappa_n^2 - u)``: ``sin(ql)/(2q (cos ql - cos kl))`` for ``u = q^2 >= 0``,
        ``sinh(pl)/(2p (cosh pl - cos kl))`` for ``u = -p^2``, differences of cosines as products."""
        l = self.l
        pos = u >= 0
        h = 0.5 * l * np.sqrt(np.abs(u))
        out = np.empty(np.broadcast_shapes(u.shape, sk.shape))
        uq, sq_, cq_ = np.broadcast_arrays(u, sk, ck)
        hh = np.broadcast_to(h, out.shape)
        pp = np.broadcast_to(pos, out.shape)
        if np.any(pp):
            x, s_, c_ = hh[pp], sq_[pp], cq_[pp]
            sb, cb = np.sin(x), np.cos(x)
            c1 = -2.0 * ((sb * c_) ** 2 - (cb * s_) ** 2)  # cos(ql) - cos(kl)
            out[pp] = sb * cb / (2.0 * x / l * c1)
        if not np.all(pp):
            ng = ~pp
            x, s_ = hh[ng], sq_[ng]
            shb = np.sinh(x)
            c2 = 2.0 * (shb * shb + s_ * s_)  # cosh(pl) - cos(kl)
            out[ng] = shb * np.sqrt(1.0 + shb * shb) / (2.0 * x / l * c2)
        return out

    def near_roots(self, D, kap, wp, ks, Q, used, ratio: float = 0.05):
        """:func:`_near_roots` for this kernel: at nodes next to a root of ``N(kappa_s)``, ``g_rest`` summed
        directly over the other terms, and ``D_s P = D_s (1 + k_s g_rest) + k_s/l``."""
        out = {}
        z = 2 * math.pi / self.l
        for s in used:
            N, _, scale = self.parts(kap[:, None] + s * z, wp)
            flag = np.abs(N) < ratio * scale
            if not np.any(flag):
                continue
            idx = np.nonzero(flag)
            ks_ = np.broadcast_to(kap[:, None], N.shape)[idx] + s * z
            gr = self._regular_sum(ks_, wp[idx], skip_zero=True) / self.l
            Qs = D[s][idx] * (1.0 + ks[idx] * gr) + ks[idx] / self.l
            out[s] = (idx, gr, Qs)
        return out

    def tail_coefficients(self, omega, v: float, n_terms: int = 4) -> np.ndarray:
        """Laurent coefficients of ``1/D(kappa, omega - kappa v) = sum_j e_j kappa^-(j+2)`` at large kappa.

        ``N`` and ``d`` are polynomials in kappa once ``omega' = omega - kappa v``;
        with ``t = 1/kappa``, ``1/D = t^2 d~(t)/N~(t)`` (``N~ = t^4 N``,
        ``d~ = t^2 d``), divided as power series. ``e_0 = 1/(kGA - m v^2)``.

        Parameters
        ----------
        omega : ndarray, shape (nf,)
            [rad/s].
        v : float
            [m/s].
        n_terms : int

        Returns
        -------
        ndarray, shape (n_terms, nf)
        """
        EI, m, rI, S = self.EI, self.m, self.rhoI, self.S
        w = np.asarray(omega, float)
        one = np.ones_like(w)
        # omega'^2 = w^2 - 2 w v kappa + v^2 kappa^2 and omega'^4 as coefficient lists in kappa
        P = [w * w, -2 * w * v, v * v * one]
        P4 = [sum(P[i] * P[j - i] for i in range(max(0, j - 2), min(j, 2) + 1)) for j in range(5)]
        Nc = [np.zeros_like(w) for _ in range(5)]
        Nc[4] = Nc[4] + EI
        a = rI + m * EI / S
        for j in range(3):
            Nc[j + 2] = Nc[j + 2] - a * P[j]
            Nc[j] = Nc[j] - m * P[j]
        for j in range(5):
            Nc[j] = Nc[j] + (m * rI / S) * P4[j]
        dc = [one - (rI / S) * P[0], -(rI / S) * P[1], (EI / S) * one - (rI / S) * P[2]]
        Nt = [Nc[4 - j] for j in range(5)]
        dt = [dc[2 - j] for j in range(3)]
        e = []
        for j in range(n_terms):
            acc = dt[j].copy() if j < 3 else np.zeros_like(w)
            for i in range(1, min(j, 4) + 1):
                acc = acc - Nt[i] * e[j - i]
            e.append(acc / Nt[0])
        return np.array(e)


def critical_speed(track: TrackParams) -> float:
    """Critical speed [m/s] of the track as a beam on an elastic foundation.

    ``v_cr = (4 k_f EI / m^2)^(1/4)`` with the foundation modulus ``k_f`` the
    static support stiffness (pad, ballast, subgrade in series) per spacing:
    the speed at which a constant moving load's response grows without bound
    on the undamped continuous track (Fryba). Baseline: 762.4 m/s (2745 km/h).

    Parameters
    ----------
    track : TrackParams

    Returns
    -------
    float
        [m/s]
    """
    kf = track.support.static_stiffness / track.l
    return (4.0 * kf * track.rail.EI / track.rail.m**2) ** 0.25


def check_moving_speed(track: TrackParams, speed: float, field: str = "speed_kmh", fraction: float = MAX_SPEED_FRACTION) -> None:
    """Reject a speed at or beyond ``fraction`` of the critical speed, naming the critical speed.

    Parameters
    ----------
    track : TrackParams
    speed : float
        [m/s].
    field : str
        Name of the input field in the message.
    fraction : float
        Accepted fraction of :func:`critical_speed`.

    Raises
    ------
    ModelInputError
    """
    vcr = critical_speed(track)
    if speed >= fraction * vcr:
        raise ModelInputError(field, round(speed * 3.6, 3),
                              f"must be below {fraction:g} x the track's critical speed "
                              f"{vcr * 3.6:.0f} km/h ({vcr:.0f} m/s, beam on elastic foundation) for a moving vehicle, "
                              f"i.e. < {fraction * vcr * 3.6:.0f} km/h")


def _near_roots(D, kn, mw2, kap, wp, ks, EI, m, l, Q, ratio: float = 0.05):
    """Cancellation-free pieces at the nodes next to a free-beam root ``D(kappa_s) = 0``.

    There ``D_s g -> 1/l``, and ``D_s`` itself is a difference of nearly equal
    numbers (``EI kappa_s^4 - m omega'^2``), so ``D_s P - k_s/l`` loses
    ``(EI kappa^4 / |D_s|)^2`` of precision (0.4 % of U_0 was seen one node
    from a root). With ``g = 1/(l D_s) + g_rest`` and ``g_rest`` summed
    directly over the other terms, ``D_s P = D_s (1 + k_s g_rest) + k_s/l`` and
    ``U_0 = (1 + k_s g_rest) / (D_s P)`` are exact in floating point.

    Returns
    -------
    dict
        Shift s -> (index into the (nk, nc) grid, g_rest, D_s P) at its flagged nodes.
    """
    out = {}
    z = 2 * math.pi / l
    M = 30
    nz = (np.array([n for n in range(-M, M + 1) if n], float) * z)[:, None]
    for s, Ds in D.items():
        lim = kn[s][:, None] + mw2
        lim *= ratio
        flag = np.abs(Ds) < lim
        if not np.any(flag):
            continue
        idx = np.nonzero(flag)
        ks_ = kap[idx[0]] + s * z
        w2 = mw2[idx]
        # the terms n != 0 as rows, summed down the rows (the order of a loop over n); kappa_n^4 as two
        # squares: numpy's ** 4 calls pow, 3/4 of this function's time at ~0.3 % of the nodes flagged (measured)
        t = ks_[None, :] + nz
        np.square(t, out=t)
        np.square(t, out=t)
        t *= EI
        t -= w2[None, :]
        np.divide(1.0, t, out=t)
        gr = np.add.reduce(t, axis=0)
        gr = (gr + 2.0 / (EI * z**4) / (3 * (M + 0.5) ** 3)) / l
        Qs = Ds[idx] * (1.0 + ks[idx] * gr) + ks[idx] / l
        out[s] = (idx, gr, Qs)
    return out


class MovingTrack:
    """Moving-load receptances of the infinite periodic track at one track-passing speed.

    Parameters
    ----------
    track : TrackParams
    speed : float
        Speed of the loads along the track [m/s], >= 0 (0: stationary loads).
    quadrature : KappaQuadrature, optional

    Notes
    -----
    Everything here depends only on the track, the speed and the wheel
    positions, not on the vehicle: a study that varies the vehicle reuses it.
    """

    def __init__(self, track: TrackParams, speed: float, quadrature: KappaQuadrature | None = None):
        self.track = track
        self.v = float(speed)
        self.quad = quadrature or KappaQuadrature()
        self.l = track.l
        self.EI = track.rail.EI
        self.m = track.rail.m
        r = track.rail
        # the Timoshenko rail's kernel; None: the Euler-Bernoulli forms below (for "exact" and "fe")
        self.kernel = (TimoshenkoKernel(r.EI, r.m, r.rhoI, r.kGA, self.l) if track.rail_model == "timoshenko" else None)
        self.omega_s = 2 * math.pi * self.v / self.l
        self.per_zone = None  # resolved by the last receptances() call
        self.zones = None
        self.quadrature_error = None  # estimated relative error of the last receptances() call
        self.per_zone_f = None  # nodes per zone of each frequency of the last call (0: interpolated)

    def coefficients(self, omega, pairs, b_values, chunk: int = 64, per_zone: int = 216, zones: int = 3) -> np.ndarray:
        """Integrals ``I[(n, p), b] = (1/2 pi) int dkappa exp(i kappa b) U_{p-n}(kappa + 2 pi n/l, omega - kappa v)``.

        Midpoint rule on the grid, plus the analytic ``1/(EI kappa^4)`` tail of
        the point term (``p = n``) beyond it.

        Parameters
        ----------
        omega : ndarray, shape (nf,)
            Base frequencies [rad/s] (any sign).
        pairs : sequence of (int, int), length npair
            Harmonic index pairs ``(n, p)``: load harmonic n, read harmonic p.
        b_values : array_like, shape (nb,)
            Offsets along the track from the load to the read point [m].
        chunk : int
            Frequencies per vectorised block (memory ~ npair * nkappa * chunk complex).
        per_zone, zones : int
            The grid (see :class:`KappaQuadrature`).

        Returns
        -------
        ndarray, shape (npair, nb, nf), complex
            [m/N]; the phase ``exp(i 2 pi n b / l)`` of the shifted wavenumber is
            not included (see :meth:`receptances`).
        """
        return self._integrals(omega, pairs, b_values, chunk, per_zone, zones)[0]

    def _integrals(self, omega, pairs, b_values, chunk: int, per_zone: int, zones: int, nested: bool = False):
        """:meth:`coefficients`; with ``nested``, also those of the grid of ``per_zone / 3`` nodes, read
        off the same evaluation (its midpoints are every third node of this one, weighted 3x)."""
        if nested and per_zone % 3:
            raise ValueError("nested needs per_zone divisible by 3")
        omega = np.atleast_1d(np.asarray(omega, float))
        b = np.asarray(b_values, float)
        pairs = [(int(n), int(p)) for n, p in pairs]
        npair, nb, nf = len(pairs), b.size, omega.size
        z = 2 * math.pi / self.l
        kap, h = _nodes(self.l, per_zone, zones)
        # real weights: exp(i kappa b) = cos(kappa |b|) + i sign(b) sin(kappa |b|), so b and -b share the
        # products with cos and sin rows, and the reduction is a real product on the (re, im) view of U
        ab, brow = np.unique(np.abs(b), return_inverse=True)
        srow = np.cumsum(ab > 0) - 1 + ab.size  # row of sin(kappa |b|) (unused for b = 0)
        W = np.concatenate([np.cos(np.outer(ab, kap)), np.sin(np.outer(ab[ab > 0], kap))]) * (h / (2 * math.pi))
        sgn = np.sign(b)
        used = sorted({s for pr in pairs for s in pr})
        # the grid part of U_{(n,p)}, -(k_s/l) / (D_n P D_p), is symmetric in (n, p), and so are its
        # root-corrected forms: (p, n) copies (n, p) (only the point terms p = n get a tail below)
        upairs = sorted({(min(pr), max(pr)) for pr in pairs})
        uidx = np.array([upairs.index((min(pr), max(pr))) for pr in pairs])
        nup = len(upairs)
        loads = sorted({n for n, _ in upairs})
        # kappa_s^4 as two squares: numpy's x ** 4 calls pow (1.4 ms of a 6 ms one-frequency call, measured)
        k4 = {s: np.square(np.square(kap + s * z)) for s in used}
        kn = {s: k4[s] * self.EI for s in used}  # EI kappa_s^4, (nk,)
        out = np.zeros((npair, nb, nf), dtype=complex)
        outs = [(out, W, slice(None))]
        if nested:
            coarse = np.zeros((npair, nb, nf), dtype=complex)
            outs.append((coarse, 3.0 * W[:, 1::3], slice(1, None, 3)))
        sp = self.track.support
        # Euler-Bernoulli point terms: T(kappa_n) = 1/(EI (kappa_n^4 + c^4)) subtracted on the grid
        c2 = _SUB_C**2
        if self.kernel is None:
            sub = {n: 1.0 / (self.EI * (k4[n] + c2 * c2)) for n in loads}
        else:
            # Timoshenko: T = e0/(kappa^2 + c^2) + a0/(kappa^4 + c^4) matches 1/D's kappa^-2 and kappa^-4 terms
            # (e0 = 1/(kGA - m v^2); a0 at omega = 0: it varies by 0.3 % to 100 Hz); the remainder starts at
            # kappa^-3, ~2000x below the cut kappa^-2 term whose end error needed 730 nodes per zone for 3e-8
            e00 = self.kernel.tail_coefficients(np.zeros(1), self.v, n_terms=3)[:, 0]
            tim_T = (e00[0], e00[2] + e00[0] * c2)
            sub = {n: tim_T[0] / (np.square(kap + n * z) + c2) + tim_T[1] / (k4[n] + c2 * c2) for n in loads}
        kv = kap[:, None] * self.v
        nk = kap.size
        # numpy, not numba: a fused numba kernel of these same forms (numba 0.68.1) measured 0.236 s against
        # 0.267 s CPU here (N = 0, 2000 frequencies) and 2.06 s against 2.34 s (N = 1), plus 6 s of compilation;
        # the time is in the libm sines, cosines and sinh of the lattice sum and the complex divisions, which
        # both call alike
        for i0 in range(0, nf, chunk):
            w = omega[i0:i0 + chunk]
            nc = w.size
            wp = w[None, :] - kv  # (nk, nc): omega'
            ks = support_stiffness(sp, wp)
            tk = self.kernel
            g = lattice_sum(kap[:, None], wp, self.EI, self.m, self.l) if tk is None else tk.lattice_sum(kap[:, None], wp)
            onep = ks * g
            onep += 1.0
            mw2 = wp * wp
            mw2 *= self.m
            if tk is None:
                D = {s: kn[s][:, None] - mw2 for s in used}
            else:
                D = {s: tk.D(kap[:, None] + s * z, wp) for s in used}
            Q = {s: D[s] * onep for s in loads}  # D(kappa_s) P: finite where D(kappa_s) -> 0
            ksl = ks / self.l
            if tk is None:
                fix = _near_roots(D, kn, mw2, kap, wp, ks, self.EI, self.m, self.l, Q)
            else:
                fix = tk.near_roots(D, kap, wp, ks, Q, used)
            kq = {n: -ksl / Q[n] for n in {n for n, p in upairs if p != n}}
            U = np.empty((nk, nup, nc), dtype=complex)  # kappa first: one product below; every entry written
            for a, (n, p) in enumerate(upairs):
                # U_0 = (D P - k_s/l) / (D . D P) and U_m = -(k_s/l) / (D P . D_m): finite at the free-beam roots
                # (k_s/l)/(D P) once per load harmonic, then over the real D_m: no cancellation in this form
                Ua = (Q[n] - ksl) / (D[n] * Q[n]) if p == n else kq[n] / D[p]
                for s_, (idx, gr, Qs) in fix.items():  # nodes next to a root of D(kappa_s): cancellation-free forms
                    if n == s_ and p == n:
                        Ua[idx] = (1.0 + ks[idx] * gr) / Qs
                    elif p == s_ and n != s_:
                        Ua[idx] = -ksl[idx] / (D[n][idx] * Qs)
                    elif n == s_:
                        Ua[idx] = -ksl[idx] / (Qs * D[p][idx])
                if p == n and sub is not None:
                    Ua -= sub[n][:, None]  # the whole-line integral of T is added below
                U[:, a] = Ua
            # (nr, nk) x (nk, 2 nup nc) by einsum, not BLAS: a threaded zgemm/dgemm of these small blocks
            # took 0.5-3 s instead of ~5 ms per solve when the machine was loaded (OpenBLAS threads spinning)
            Uf = U.view(float).reshape(nk, -1)
            for res, Wq, rows in outs:
                R = np.einsum("rk,km->rm", Wq, Uf[rows]).view(complex).reshape(-1, nup, nc)
                for ib in range(nb):
                    blk = R[brow[ib]]
                    if sgn[ib] > 0:
                        blk = blk + 1j * R[srow[brow[ib]]]
                    elif sgn[ib] < 0:
                        blk = blk - 1j * R[srow[brow[ib]]]
                    res[:, ib, i0:i0 + nc] = blk[uidx]
        K_lo, K_hi = -zones * z, zones * z  # the window exactly (not from the nodes: the tails are cached on it)
        for a, (n, p) in enumerate(pairs):
            if p != n:
                continue  # the cross terms fall as kappa^-8: no tail worth adding
            lo, hi = K_lo + n * z, K_hi + n * z  # window of true wavenumbers
            if not lo < 0 < hi:
                raise ModelInputError("quadrature.zones", zones,
                                      f"must exceed the largest harmonic shift {abs(n)}")
            if self.kernel is not None:
                # Timoshenko: 1/D = sum_j e_j kappa^-(j+2), e_j of the true omega' = (omega + n omega_s) - kappa v
                # (kappa^-2 from the shear term); int_{-inf}^{lo} kappa^-q = (-1)^q int_{|lo|}^inf e^{-i b u} u^-q
                # to kappa^-8 as the Euler-Bernoulli tail (kappa^-6..-8 by _tail_high: the recursion is unstable there)
                # less T's expansion e0 sum_k (-c^2)^k kappa^(-2-2k) + a0 sum_k (-c^4)^k kappa^(-4-4k)
                e = self.kernel.tail_coefficients(omega + n * z * self.v, self.v, n_terms=7)
                e0, a0 = tim_T
                for j in range(0, 7, 2):
                    e[j] -= e0 * (-c2) ** (j // 2)
                for j in range(2, 7, 4):
                    e[j] -= a0 * (-c2 * c2) ** ((j - 2) // 4)

                def J(K, bq, q):
                    return _tail_power_cached(K, bq, q) if q < 6 else _tail_high(K, bq, q)

                for ib, bb in enumerate(b):
                    t = sum(e[j] * (J(hi, bb, j + 2) + (-1) ** j * J(-lo, -bb, j + 2)) for j in range(e.shape[0]))
                    # T over the whole line: (1/2 pi) int e^{i kappa b}/(kappa^2 + c^2) = exp(-c |b|)/(2 c)
                    tw = e0 * math.exp(-_SUB_C * abs(bb)) / (2 * _SUB_C) + _sub_kernel_ft(bb, 1.0 / a0)
                    for res, _, _ in outs:
                        res[a, ib, :] += (t / (2 * math.pi) + tw) * np.exp(-1j * n * z * bb)
                continue
            # beyond the window, U - T = sum_q e_q kappa^-q, q = 6, 7, 8 (the Laurent series of 1/D, D = EI kappa^4
            # - m (w_n - kappa v)^2 at the true kappa, w_n = omega + n omega_s, less T's c^4/(EI kappa^8)), plus the
            # support part ~ (k_s/l)/(EI^2 kappa^8 P), neglected: ~2e-9 at 2 zones (it is ~3e-7 at 1 zone, baseline).
            # With e_6..e_8 the 2-zone window's cut fell from 4.6e-8 to <1e-8 at 400 km/h (measured against 6 zones)
            EI, mm, vv = self.EI, self.m, self.v
            wn = omega + n * z * vv
            ecoef = {6: np.full_like(wn, mm * vv**2 / EI**2), 7: -2 * mm * wn * vv / EI**2,
                     8: (mm * wn**2 / EI + (mm * vv**2 / EI) ** 2 + _SUB_C**4) / EI}
            for ib, bb in enumerate(b):
                # int_{-inf}^{lo} kappa^-q e^{i kappa b} = (-1)^q int_{|lo|}^inf u^-q e^{-i b u}
                t = sum(e * (_tail_high(hi, bb, q) + (-1) ** q * _tail_high(-lo, -bb, q)) for q, e in ecoef.items())
                # in true kappa the integrand is exp(i kappa b) (...); the grid carries exp(i kappa~ b)
                t = t / (2 * math.pi) + _sub_kernel_ft(bb, EI)
                for res, _, _ in outs:  # the same window for the nested grid
                    res[a, ib, :] += t * np.exp(-1j * n * z * bb)
        return [res for res, _, _ in outs]

    def alpha(self, omega, a: float, b: float, m_max: int, chunk: int = 64, per_zone: int = 216,
              zones: int | None = None) -> np.ndarray:
        """Moving-load receptances ``alpha_m(omega; a, b)``, m = -m_max..m_max.

        Rail deflection at ``x = v t + a + b`` is
        ``exp(i omega t) sum_m alpha_m exp(i m omega_s t)`` for a unit load
        ``exp(i omega t)`` at ``x = v t + a`` (both along the load's direction).

        Parameters
        ----------
        omega : ndarray, shape (nf,)
            [rad/s].
        a : float
            Load position past a sleeper at t = 0 [m].
        b : float
            Read point relative to the load [m] (positive ahead, in +x).
        m_max : int
        chunk : int
        per_zone : int
        zones : int, optional
            Default ``m_max + 3``: harmonic m draws on wavenumbers near ``-2 pi m / l``.

        Returns
        -------
        ndarray, shape (2 m_max + 1, nf), complex
            [m/N].
        """
        ms = range(-m_max, m_max + 1)
        I = self.coefficients(omega, [(0, m) for m in ms], [b], chunk=chunk, per_zone=per_zone,
                              zones=m_max + 3 if zones is None else zones)[:, 0]
        z = 2 * math.pi / self.l
        return np.stack([np.exp(1j * z * m * (a + b)) * I[i] for i, m in enumerate(ms)])

    def _interpolated(self, omega, pairs, bvals, chunk: int, P: int, zones: int, nh: int):
        """Integrals at ``omega`` (> 0, rad/s) by interpolation in frequency where it is proven to ``tol``.

        The integrals times ``exp(-i omega b / v)`` (the phase of the quasi-static peak at ``kappa = omega/v``,
        which the cross terms at ``b`` = 15-20 m otherwise carry through ~20 rad over 0.2-20 Hz) are
        interpolated by a quintic spline in ``t = asinh(omega / omega_c)`` (log-like above ``omega_c``,
        linear below) on nodes ``_INTERP_DT`` apart, computed on the P grid. The spline of these nodes is
        checked against direct values at every interval's midpoint; an interval is accepted when the
        check passes there and at the two intervals on either side, and its frequencies are read from the
        spline of nodes and midpoints together (half the step: ~64x below the checked error for a quintic).

        Returns
        -------
        val : ndarray, shape (npair, nb, n_ok), complex
            The integrals at the accepted frequencies.
        ok : ndarray of bool, shape (nf,)
            Accepted frequencies.
        err : float
            Largest checked error (relative to the point receptance) of the accepted intervals.
        """
        from scipy.interpolate import make_interp_spline

        t = np.arcsinh(omega / _INTERP_WC)
        n = int(math.ceil((t.max() - t.min()) / _INTERP_DT))
        none = (np.zeros((len(pairs), bvals.size, 0), dtype=complex), np.zeros(omega.size, bool), 0.0)
        if n < 6 or 2 * n + 1 > omega.size / 3:  # too few nodes for the spline, or no saving
            return none
        tn = np.linspace(t.min(), t.max(), n + 1)
        tm = 0.5 * (tn[1:] + tn[:-1])
        both = np.concatenate([tn, tm])
        wb = _INTERP_WC * np.sinh(both)
        demod = np.exp(-1j * np.outer(bvals, wb) / self.v) if self.v > 0 else np.ones((bvals.size, wb.size))
        Ib = self.coefficients(wb, pairs, bvals, chunk=chunk, per_zone=P, zones=zones)
        ref = np.max(np.abs(Ib[[a * nh + a for a in range(nh)]]), axis=(0, 1))[n + 1:]  # point terms at the midpoints
        Jb = Ib * demod[None]
        Jn, Jm = Jb[:, :, :n + 1], Jb[:, :, n + 1:]
        coarse = make_interp_spline(tn, Jn.reshape(-1, n + 1).T, k=5)(tm).T.reshape(Jm.shape)
        e = np.max(np.abs(coarse - Jm), axis=(0, 1)) / ref  # (n,)
        good = e < self.quad.tol
        acc = good.copy()
        for d in (1, 2):  # the spline's error spreads to neighbours: demand the checks around too
            acc[d:] &= good[:-d]
            acc[:-d] &= good[d:]
        if not np.any(acc):
            return none
        idx = np.clip(np.searchsorted(tn, t, side="right") - 1, 0, n - 1)  # interval of each frequency
        ok = acc[idx]
        ta = np.concatenate([tn, tm])
        o = np.argsort(ta)
        fine = make_interp_spline(ta[o], Jb.reshape(-1, 2 * n + 1)[:, o].T, k=5)(t[ok]).T.reshape(Jb.shape[:2] + (-1,))
        ph = np.exp(1j * np.outer(bvals, omega[ok]) / self.v) if self.v > 0 else np.ones((bvals.size, int(ok.sum())))
        return fine * ph[None], ok, float(np.max(e[acc]))

    def receptances(self, omega, X, n_harmonics: int = 0, coupling: str = "coupled", chunk: int = 64) -> np.ndarray:
        """Harmonic receptance matrix between moving wheels.

        ``A[(j, p), (k, n)] = alpha_{p-n}(omega + n omega_s; X_k, X_j - X_k)``:
        rail deflection (along the load) at harmonic ``p`` under wheel ``j`` per
        unit force at harmonic ``n`` on wheel ``k``.

        Parameters
        ----------
        omega : ndarray, shape (nf,)
            Base frequencies [rad/s] (any sign).
        X : array_like, shape (nw,)
            Wheel positions along the track at t = 0 [m] (sleeper n at ``n l``).
        n_harmonics : int
            N: harmonics -N..N.
        coupling : {"coupled", "independent"}
            ``"independent"``: each wheel on its own track (no cross terms).
        chunk : int
            Frequencies per vectorised block.

        Returns
        -------
        ndarray, shape (nh * nw, nh * nw, nf), complex
            Index ``h * nw + j`` with ``h = p + N`` [m/N].
        """
        X = np.asarray(X, float)
        omega = np.atleast_1d(np.asarray(omega, float))
        nw = X.size
        N = int(n_harmonics)
        sh = range(-N, N + 1)
        nh = len(sh)
        Bm = X[:, None] - X[None, :]  # b_jk = X_j - X_k
        bvals, inv = np.unique(np.round(Bm, 12), return_inverse=True)
        inv = inv.reshape(nw, nw)
        pairs = [(n, p) for n in sh for p in sh]
        z = 2 * math.pi / self.l
        # Timoshenko: the support parts of U fall only as kappa^-4 (1/D ~ 1/(kGA kappa^2); Euler-Bernoulli:
        # kappa^-8) and have no analytic tail; two more zones keep their cut-off below 1e-6 (measured
        # 2.5e-7-5.4e-7 at 100-300 km/h, N = 1, against 10 zones; N + 2 zones gave 1.7e-6-3.2e-6)
        zones = (N + (4 if self.kernel is not None else 2)) if self.quad.zones == "auto" else int(self.quad.zones)

        def integrals(om, P):
            return self.coefficients(om, pairs, bvals, chunk=chunk, per_zone=P, zones=zones)

        def rel_err(Ia, Ib):
            ref = np.max(np.abs(Ib[[a * nh + a for a in range(nh)]]), axis=(0, 1))  # point terms per frequency
            return float(np.max(np.abs(Ia - Ib) / ref))

        if self.quad.per_zone == "auto":
            # a grid per frequency: the step the integrand needs varies 3x over 0.2-100 Hz (its peaks sharpen
            # where the Doppler-shifted track waves propagate: at 250 km/h 64 nodes per zone reach 1e-8 below
            # 20 Hz, 216 are needed near 72 Hz). Probed at _N_PROBES of the frequencies, all of them climbing the
            # candidate steps together (the coarse ones cost little); each other frequency takes the finer of
            # the grids of the two probes around it in |omega|
            nf = omega.size
            I = np.zeros((len(pairs), bvals.size, nf), dtype=complex)
            order = np.argsort(np.abs(omega), kind="stable")
            # probes cost 3x a frequency per candidate step: for short requests (the N choice's) one in 8
            npr = min(_N_PROBES, max(8, nf // 8), nf)
            pos = np.unique(np.linspace(0, nf - 1, npr).round().astype(int))  # in sorted order
            cands = [int(math.ceil(z / hstep)) for hstep in _STEPS]
            level = np.full(pos.size, -1)
            perr = np.zeros(pos.size)
            for k, Pk in enumerate(cands):
                todo = np.nonzero(level < 0)[0]
                if todo.size == 0:
                    break
                # the Pk grid's midpoints are every third of the 3 Pk grid's: one evaluation gives both
                fine, coarse = self._integrals(omega[order[pos[todo]]], pairs, bvals, chunk, 3 * Pk, zones, nested=True)
                ref = np.max(np.abs(fine[[a * nh + a for a in range(nh)]]), axis=(0, 1))  # point terms
                e = np.max(np.abs(coarse - fine) / ref, axis=(0, 1))
                ok = e < self.quad.tol
                level[todo[ok]], perr[todo[ok]] = k, e[ok]
                I[:, :, order[pos[todo[ok]]]] = coarse[:, :, ok]  # the probe's own value on its grid
            if np.any(level < 0):
                raise ModelInputError("quadrature.tol", self.quad.tol,
                                      f"not reached by the wavenumber quadrature (error {np.max(e):.1e} with step "
                                      f"{z / Pk:.2e} rad/m at {self.v * 3.6:.0f} km/h); raise tol or lower the speed")
            # sorted position i lies between probes pos[r - 1] <= i <= pos[r]
            r = np.searchsorted(pos, np.arange(nf))
            kf = np.maximum(level[np.maximum(r - 1, 0)], level[np.minimum(r, pos.size - 1)])
            kf[pos] = -1  # done
            ierr = 0.0
            if self.quad.interpolate and nf >= _INTERP_MIN:
                # the frequencies on the coarsest grid are where the integrand is smoothest (no sharp wave peaks):
                # there the receptances are smooth in frequency too, tried by interpolation
                low = kf == kf[kf >= 0].min() if np.any(kf >= 0) else np.zeros(nf, bool)
                low &= omega[order] > 0
                if np.any(low):
                    sel = order[low]
                    val, ok, ierr = self._interpolated(omega[sel], pairs, bvals, chunk, cands[kf[low][0]], zones, nh)
                    I[:, :, sel[ok]] = val
                    kf[np.nonzero(low)[0][ok]] = -1
            grid = np.zeros(nf, dtype=int)  # nodes per zone of each frequency, 0: interpolated
            grid[order[pos]] = [cands[k] for k in level]
            for k in np.unique(kf[kf >= 0]):
                sel = order[kf == k]
                I[:, :, sel] = integrals(omega[sel], cands[k])
                grid[sel] = cands[k]
            self.per_zone_f = grid
            self.per_zone, self.zones = cands[int(level.max())], zones
            self.quadrature_error = float(max(perr.max(), ierr))
            I = I.reshape(nh, nh, bvals.size, -1)
        else:
            P = int(self.quad.per_zone)
            self.per_zone, self.zones, self.quadrature_error = P, zones, None
            self.per_zone_f = np.full(omega.size, P)
            I = integrals(omega, P).reshape(nh, nh, bvals.size, -1)
        z = 2 * math.pi / self.l
        nf = omega.size
        A = np.zeros((nh * nw, nh * nw, nf), dtype=complex)
        for a, n in enumerate(sh):
            for c, p in enumerate(sh):
                for j in range(nw):
                    for k in range(nw):
                        if coupling == "independent" and j != k:
                            continue
                        ph = np.exp(1j * z * ((p - n) * X[j] + n * Bm[j, k]))
                        A[c * nw + j, a * nw + k] = ph * I[a, c, inv[j, k]]
        return A


class _CachedTrack(MovingTrack):
    """A :class:`MovingTrack` whose receptances are memoised in a :class:`~freqsolver.solver.TrackCache`.

    They depend on the track, the track-passing speed, the wheel positions, the
    grid, N and the coupling only, not on the vehicle: a second vehicle (or a
    second call) on the same track reuses every wavenumber quadrature of a solve,
    together with the quadrature grid and error that were found for it.
    """

    def __init__(self, track: TrackParams, speed: float, quadrature: KappaQuadrature, cache):
        super().__init__(track, speed, quadrature)
        self._cache = cache

    def receptances(self, omega, X, n_harmonics: int = 0, coupling: str = "coupled", chunk: int = 64) -> np.ndarray:
        omega = np.atleast_1d(np.asarray(omega, float))
        X = np.asarray(X, float)
        key = ("moving", self.track, self.v, self.quad, omega.tobytes(), X.tobytes(), int(n_harmonics), coupling)

        def compute():
            A = MovingTrack.receptances(self, omega, X, n_harmonics, coupling, chunk)
            A.flags.writeable = False  # shared between solves
            self.per_zone_f.flags.writeable = False
            return A, self.per_zone, self.zones, self.quadrature_error, self.per_zone_f

        A, self.per_zone, self.zones, self.quadrature_error, self.per_zone_f = self._cache.memo(key, compute)
        return A


@dataclass(frozen=True, eq=False)
class HarmonicSolution:
    """Harmonic transfer functions of the moving vehicle at a set of base frequencies.

    Attributes
    ----------
    omega : ndarray, shape (nf,)
        Base (input) frequencies [rad/s].
    omega_s : float
        Sleeper-passing angular frequency ``2 pi v / l`` [rad/s].
    n_harmonics : int
        N: the harmonics are ``p = -N..N``.
    q : ndarray, shape (10, nh, nf)
        Vehicle coordinates per unit input [m/m, rad/m].
    force : ndarray, shape (nw, nh, nf)
        Contact forces [N/m], compression positive.
    rail : ndarray, shape (nw, nh, nf)
        Rail deflection (up) under each moving wheel [m/m].
    irregularity : ndarray, shape (nw, nh, nf)
        Profile input at each wheel (harmonic 0 only) [m/m].
    """

    omega: np.ndarray
    omega_s: float
    n_harmonics: int
    q: np.ndarray
    force: np.ndarray
    rail: np.ndarray
    irregularity: np.ndarray = field(repr=False)


def _contact_compliance(system: System, n: int, nw: int, contact_stiffness) -> np.ndarray:
    """``I / k`` over ``n`` stacked blocks of ``nw`` wheels, shape (n nw, n nw, 1) [m/N] (k: ``kh`` or per wheel)."""
    if contact_stiffness is None:
        return np.eye(n * nw)[:, :, None] / system.kh
    k = np.tile(np.asarray(contact_stiffness, float), n)  # row a nw + j is wheel j
    return np.eye(n * nw)[:, :, None] / k[:, None, None]


def harmonic_balance(system: System, mtrack: MovingTrack, omega, irregularity_speed: float, X,
                     n_harmonics: int = 0, coupling: str = "coupled", A=None,
                     contact_stiffness=None) -> HarmonicSolution:
    """Solve the coupled moving vehicle for a unit-amplitude irregularity at base frequencies ``omega``.

    Wheel j sees ``r_j = exp(i omega (t - x_j / v))`` (the pseudo-excitation of
    the stationary solver); the response of every channel is
    ``exp(i omega t) sum_p Y_p exp(i p omega_s t)``.

    Parameters
    ----------
    system : System
    mtrack : MovingTrack
        Track receptances at the track-passing speed.
    omega : ndarray, shape (nf,)
        Base frequencies [rad/s] (any sign).
    irregularity_speed : float
        Speed [m/s] that sets the wheel delays ``x_j / v`` (equal to the
        track-passing speed except in the v -> 0 checks).
    X : array_like, shape (nw,)
        Wheel positions along the track at t = 0 [m].
    n_harmonics : int
        N.
    coupling : {"coupled", "independent"}
    A : ndarray, optional
        Precomputed :meth:`MovingTrack.receptances` for these inputs.
    contact_stiffness : array_like, shape (nw,), optional
        Contact stiffness per wheel [N/m]; default ``kh`` (the compliance ``I/k``
        is the same in every harmonic: the equivalent stiffness is time-invariant).

    Returns
    -------
    HarmonicSolution
    """
    omega = np.atleast_1d(np.asarray(omega, float))
    N = int(n_harmonics)
    sh = list(range(-N, N + 1))
    nh, nf = len(sh), omega.size
    veh = vehicle_model(system.vehicle)
    nv, wd = veh.n, list(veh.wheel_dofs)
    nw = len(wd)
    if A is None:
        A = mtrack.receptances(omega, X, N, coupling)
    Dv = np.zeros((nh * nv, nh * nv, nf), dtype=complex)
    wheel = []
    for a, s in enumerate(sh):
        Dv[a * nv:(a + 1) * nv, a * nv:(a + 1) * nv] = veh.dynamic_stiffness(omega + s * mtrack.omega_s)
        wheel += [a * nv + d for d in wd]
    C = A + _contact_compliance(system, nh, nw, contact_stiffness)
    x = np.asarray(veh.wheel_x)
    r = np.zeros((nh * nw, 1, nf), dtype=complex)
    r0 = np.exp(-1j * omega[None, :] * x[:, None] / irregularity_speed)  # (nw, nf)
    r[N * nw:(N + 1) * nw, 0] = r0
    q, fc = pem_solve(Dv, wheel, C, r)
    q, fc = q[:, 0], fc[:, 0]
    rail = -np.einsum("abf,bf->af", A, fc)
    irr = np.zeros((nw, nh, nf), dtype=complex)
    irr[:, N] = r0
    return HarmonicSolution(omega=omega, omega_s=mtrack.omega_s, n_harmonics=N,
                            q=q.reshape(nh, nv, nf).transpose(1, 0, 2),
                            force=fc.reshape(nh, nw, nf).transpose(1, 0, 2),
                            rail=rail.reshape(nh, nw, nf).transpose(1, 0, 2), irregularity=irr)


def static_lines(system: System, mtrack: MovingTrack, X, n_lines: int, n_margin: int = 2,
                 coupling: str = "coupled", contact_stiffness=None) -> HarmonicSolution:
    """Periodic response to the static wheel loads passing the sleepers (deterministic lines).

    The mean contact force of each wheel is its static load ``P0_j`` (the
    vehicle is statically determinate, and the time-averaged acceleration of
    every body is zero), so harmonic 0 is known and harmonics ``p != 0`` solve
    the harmonic balance at base frequency 0 driven by the moving static
    deflection ``-sum_k alpha_p(0; X_k, X_j - X_k) P0_k``.

    Parameters
    ----------
    system : System
    mtrack : MovingTrack
        Must have a positive speed.
    X : array_like, shape (nw,)
        Wheel positions at t = 0 [m].
    n_lines : int
        Highest line order wanted, ``p f_s``.
    n_margin : int
        Extra harmonics kept for the coupling beyond ``n_lines``.
    coupling : {"coupled", "independent"}
    contact_stiffness : array_like, shape (nw,), optional
        Contact stiffness per wheel [N/m]; default ``kh``.

    Returns
    -------
    HarmonicSolution
        At ``omega = [0]``, harmonics ``-P..P`` (``P = n_lines + n_margin``);
        harmonic 0 holds zero (the static mean is not a line). Values are the
        complex amplitudes ``Y_p`` of ``y(t) = sum_p Y_p exp(i p omega_s t)`` [m, rad, N].
    """
    P = int(n_lines) + int(n_margin)
    sh = list(range(-P, P + 1))
    nh = len(sh)
    veh = vehicle_model(system.vehicle)
    nv, wd = veh.n, list(veh.wheel_dofs)
    nw = len(wd)
    omega = np.zeros(1)
    A = mtrack.receptances(omega, X, P, coupling)  # (nh nw, nh nw, 1)
    P0 = veh.static_wheel_loads(system.contact.g)
    keep = [a for a, s in enumerate(sh) if s != 0]
    rows = [a * nw + j for a in keep for j in range(nw)]
    zero = [P * nw + k for k in range(nw)]
    Dv = np.zeros((len(keep) * nv, len(keep) * nv, 1), dtype=complex)
    wheel = []
    for i, a in enumerate(keep):
        Dv[i * nv:(i + 1) * nv, i * nv:(i + 1) * nv] = veh.dynamic_stiffness(np.array([sh[a] * mtrack.omega_s]))
        wheel += [i * nv + d for d in wd]
    Ass = A[np.ix_(rows, rows)]
    A0 = A[np.ix_(rows, zero)][:, :, 0] @ P0  # moving static deflection, down positive
    C = Ass + _contact_compliance(system, len(keep), nw, contact_stiffness)
    q, fc = pem_solve(Dv, wheel, C, (-A0)[:, None, None].astype(complex))
    q, fc = q[:, 0, 0], fc[:, 0, 0]
    rail = -(Ass[:, :, 0] @ fc) - A0
    Q = np.zeros((nv, nh, 1), dtype=complex)
    F = np.zeros((nw, nh, 1), dtype=complex)
    W = np.zeros((nw, nh, 1), dtype=complex)
    for i, a in enumerate(keep):
        Q[:, a, 0] = q[i * nv:(i + 1) * nv]
        F[:, a, 0] = fc[i * nw:(i + 1) * nw]
        W[:, a, 0] = rail[i * nw:(i + 1) * nw]
    return HarmonicSolution(omega=omega, omega_s=mtrack.omega_s, n_harmonics=P, q=Q, force=F, rail=W,
                            irregularity=np.zeros((nw, nh, 1), dtype=complex))


def choose_harmonics(evaluate, rtol: float = 1e-3, n_max: int = 6) -> tuple[int, list[float]]:
    """Smallest N whose time-averaged spectra change by less than ``rtol`` when N grows by one.

    Parameters
    ----------
    evaluate : callable
        ``evaluate(N) -> ndarray (nchannels, nf)`` of time-averaged PSDs on a
        (coarse) grid.
    rtol : float
        Accepted relative change, ``sum |S_(N+1) - S_N| / sum S_(N+1)`` per channel, max over channels.
    n_max : int
        Largest N tried.

    Returns
    -------
    N : int
    changes : list of float
        The measured change for N = 0, 1, ... up to the chosen one.
    """
    prev = evaluate(0)
    changes = []
    for N in range(0, n_max):
        nxt = evaluate(N + 1)
        den = np.maximum(np.sum(np.abs(nxt), axis=-1), 1e-300)
        ch = float(np.max(np.sum(np.abs(nxt - prev), axis=-1) / den))
        changes.append(ch)
        if ch < rtol:
            return N, changes
        prev = nxt
    return n_max, changes


def _input_grid(f: np.ndarray, f_s: float, N: int):
    """Input frequencies ``|f - p f_s|`` [Hz] feeding output f through harmonic p, and the sign of ``f - p f_s``."""
    nu = f[None, :] - np.arange(-N, N + 1)[:, None] * f_s  # (nh, nf)
    return np.abs(nu), np.where(nu < 0, -1, 1)


def time_averaged(hs: HarmonicSolution, sign: np.ndarray, N: int) -> dict[str, np.ndarray]:
    """Harmonic p of every base output at input ``f - p f_s``, from solutions at ``|f - p f_s|``.

    A real system has ``Y_p(-nu) = conj(Y_{-p}(nu))``, so an input at negative
    frequency is read from harmonic -p of the solution at ``|nu|``.

    Parameters
    ----------
    hs : HarmonicSolution
        Solved at the concatenated grid ``|f - p f_s|``, p = -N..N (row-major), shape (..., nh, nh * nf).
    sign : ndarray, shape (nh, nf)
        Sign of ``f - p f_s``.
    N : int

    Returns
    -------
    dict of str to ndarray, shape (n, nh, nf)
        ``"q"``, ``"force"``, ``"rail"``, ``"irregularity"``.
    """
    nh, nf = sign.shape
    out = {}
    for name in ("q", "force", "rail", "irregularity"):
        Y = getattr(hs, name).reshape(getattr(hs, name).shape[0], nh, nh, nf)  # (n, harmonic, p-grid, nf)
        Z = np.zeros((Y.shape[0], nh, nf), dtype=complex)
        for a in range(nh):  # a: p + N
            pos = sign[a] > 0
            Z[:, a, pos] = Y[:, a, a, pos]
            Z[:, a, ~pos] = np.conj(Y[:, 2 * N - a, a, ~pos])
        out[name] = Z
    return out


def _base_rows(hs_parts: dict, nbase_index: dict, nw: int) -> np.ndarray:
    """Stack vehicle, rail, irregularity and force parts into the base-channel layout, NaN for sleeper/ballast."""
    from .channels import FORCE_CHANNELS, MOTION_BASES
    from .vehicle import DOF_NAMES

    q = hs_parts["q"]
    shape = (len(MOTION_BASES) + len(FORCE_CHANNELS),) + q.shape[1:]
    out = np.full(shape, np.nan + 0j, dtype=complex)
    for i, nm in enumerate(DOF_NAMES):
        out[nbase_index[nm]] = q[i]
    for j in range(nw):
        out[nbase_index[f"rail{j + 1}"]] = hs_parts["rail"][j]
        out[nbase_index[f"irregularity{j + 1}"]] = hs_parts["irregularity"][j]
        out[nbase_index[f"contact{j + 1}.force"]] = hs_parts["force"][j]
    return out


def solve_moving(system: System, speed: float, f: np.ndarray, *, coupling: str = "coupled", spectrum=None,
                 n_harmonics="auto", rtol: float = 1e-3, quadrature: KappaQuadrature | None = None,
                 track_speed: float | None = None, track_cache=None, contact_stiffness=None):
    """Random response of the vehicle moving at ``speed`` over the periodic track (harmonic balance).

    Called by :func:`freqsolver.solve` with ``frame="moving"``; see there.

    Parameters
    ----------
    system : System
    speed : float
        Vehicle speed [m/s]: sets the irregularity's temporal spectrum and delays.
    f : ndarray, shape (nf,)
        Output frequencies [Hz] (validated by the caller).
    coupling : {"coupled", "independent"}
    spectrum : callable, optional
        ``S_v(Omega)`` [m^2/(rad/m)].
    n_harmonics : int or "auto"
        N, or chosen as the smallest N whose spectra change by less than ``rtol``
        from N to N + 1 (on a subset of the grid: :data:`N_PILOT` points spread evenly by index).
    rtol : float
        Tolerance of the automatic choice.
    quadrature : KappaQuadrature, optional
    track_speed : float, optional
        Speed of the wheels along the track [m/s] if not ``speed`` (0 gives the
        stationary vehicle with harmonic bookkeeping: the v -> 0 checks).
    track_cache : TrackCache, optional
        Reuse the moving-load receptances across solves with the same track,
        track speed, wheel positions and grid (e.g. vehicle studies).
    contact_stiffness : array_like, shape (nw,), optional
        Contact stiffness per wheel [N/m] (the random part and the lines); default ``kh``.

    Returns
    -------
    MovingResponse
    """
    from .moving_result import MovingResponse
    from .channels import BASE_INDEX as _INDEX
    from .spectra import spectrum_from_params, temporal_psd

    vt = speed if track_speed is None else float(track_speed)
    if vt > 0:
        check_moving_speed(system.track, vt)
    if coupling not in ("coupled", "independent"):
        raise ModelInputError("coupling", coupling, "must be 'coupled' or 'independent'")
    spec = spectrum if spectrum is not None else spectrum_from_params(system.irregularity)
    X = system.wheel_positions()
    quad = quadrature or KappaQuadrature()

    def track(q):
        return MovingTrack(system.track, vt, q) if track_cache is None else _CachedTrack(system.track, vt, q, track_cache)

    mt = track(quad)
    # the N choice compares spectra at rtol: its quadrature needs only rtol/1000 (1e-6 at the default; the
    # measured N = 0 -> 1 change of the baseline, 4.1e-6, moved by 1.3e-8 against the 3e-8 grid)
    mt_pilot = track(replace(quad, tol=max(quad.tol, 1e-3 * rtol))) if n_harmonics == "auto" else mt
    f_s = vt / system.track.l
    nw = len(X)

    def solve_at(fo, N, mt=mt):
        nu, sign = _input_grid(fo, f_s, N)
        om = 2 * np.pi * nu.ravel()
        hs = harmonic_balance(system, mt, om, speed, X, N, coupling, contact_stiffness=contact_stiffness)
        parts = time_averaged(hs, sign, N)
        S = temporal_psd(spec, np.maximum(nu, 1e-300), speed).reshape(nu.shape)
        # harmonic transfer at input fo itself: the p = 0 block of the grid (nu = fo)
        nf = fo.size
        own = {k: getattr(hs, k).reshape(getattr(hs, k).shape[0], 2 * N + 1, 2 * N + 1, nf)[:, :, N]
               for k in ("q", "force", "rail", "irregularity")}
        return parts, own, S

    if n_harmonics == "auto":
        sub = f[np.unique(np.linspace(0, f.size - 1, min(N_PILOT, f.size)).round().astype(int))]

        def evaluate(N):
            parts, _, S = solve_at(sub, N, mt_pilot)
            Ys = _base_rows(parts, _INDEX, nw)
            keep = ~np.isnan(Ys[:, 0, 0])
            return np.sum(np.abs(Ys[keep]) ** 2 * S[None], axis=1)

        if vt == 0:
            N, changes = 0, []
        else:
            N, changes = choose_harmonics(evaluate, rtol=rtol)
    else:
        if not (isinstance(n_harmonics, (int, np.integer)) and 0 <= n_harmonics <= 12):
            raise ModelInputError("n_harmonics", n_harmonics, "must be 'auto' or a whole number 0..12")
        N, changes = int(n_harmonics), []
    parts, own, S = solve_at(f, N)
    quad_info = {"per_zone": mt.per_zone, "zones": mt.zones, "error": mt.quadrature_error, "tol": quad.tol}
    Ys = _base_rows(parts, _INDEX, nw)
    Y = _base_rows(own, _INDEX, nw)
    if vt > 0:
        n_lines = max(1, int(math.floor(f[-1] / f_s)))
        ls = static_lines(system, mt, X, n_lines, n_margin=max(N, 1), coupling=coupling,
                          contact_stiffness=contact_stiffness)
        P = ls.n_harmonics
        amp = _base_rows({k: getattr(ls, k)[:, P + 1:P + 1 + n_lines, 0] for k in ("q", "force", "rail", "irregularity")},
                         _INDEX, nw)
        orders = np.arange(1, n_lines + 1)
    else:
        amp = np.zeros((Y.shape[0], 0), dtype=complex)
        orders = np.zeros(0, dtype=int)
    from .periodic import wheel_layout

    return MovingResponse(f=f, speed=speed, coupling=coupling, system=system, S_r=S[N], H=Y[:, N],
                          track_offsets=tuple(float(x) for x in wheel_layout(X, system.track.l)[1]),
                          n_harmonics=N, f_s=f_s, Y=Y, Y_shift=Ys, S_shift=S,
                          line_orders=orders, line_amplitudes=amp, harmonic_changes=tuple(changes),
                          quadrature=quad_info)
