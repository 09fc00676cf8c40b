"""The largest value of a stationary Gaussian process over a run: Vanmarcke's first-passage law.

For a zero-mean stationary Gaussian process ``x(t)`` with one-sided PSD ``S(f)`` [unit^2/Hz]
and spectral moments ``m_k = int f^k S df`` (``f`` in Hz), Vanmarcke (1975, J. Appl. Mech.
42:215-220) gives the probability that ``x`` stays below ``x_b = r sigma`` over ``[0, T]``
(one-sided barrier)::

    P(max <= r sigma) = (1 - exp(-r^2/2)) exp(-nu0 T (1 - exp(-sqrt(pi/2) q_e r)) / (exp(r^2/2) - 1))

with ``sigma^2 = m0``, Rice's zero up-crossing rate ``nu0 = sqrt(m2/m0)`` [1/s], the bandwidth
``q = sqrt(1 - m1^2 / (m0 m2))`` (0: a pure tone, ~1: white) and ``q_e = q^1.2`` (Vanmarcke's
empirical correction, as in Der Kiureghian 1980). The factor ``1 - exp(-r^2/2)`` is the
probability of starting below the barrier (the envelope's Rayleigh law); the fraction
``(1 - exp(-sqrt(pi/2) q_e r))`` counts the up-crossings that start a new clump: a narrow-band
process crosses in clumps (one envelope excursion, several cycles), so its crossings are not
independent and the Poisson law ``exp(-nu0 T exp(-r^2/2))`` (Davenport, the form of
:func:`freqsolver.comfort.max_cdf`) puts the maximum too high and its range too wide at the
low end. For ``q -> 1`` and large ``r`` Vanmarcke's law tends to Poisson's.

A sampled record's largest sample is below the continuous maximum. The law of the maximum of
the samples is taken as that of the continuous process whose derivative has the variance of the
first difference ``(x[i+1] - x[i]) / dt``: ``m2 -> int f^2 sinc^2(f dt) S df`` (and ``m1`` with
one ``sinc``), which is the Rice rate of the linearly interpolated samples (``dt -> 0``: the
continuous moments). Measured in ``tests/freqsolver/test_extremes.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from .errors import ModelInputError

__all__ = ["spectral_moments", "bandwidth", "vanmarcke_cdf", "MaxLaw", "max_law"]

#: Vanmarcke's exponent of the bandwidth in the clumping term (q_e = q^1.2)
Q_EXPONENT = 1.2


def spectral_moments(f, psd, dt: float | None = None) -> tuple[float, float, float]:
    """``m0, m1, m2 = int f^k S(f) df`` (trapezoid), optionally those of a sampled record.

    Parameters
    ----------
    f : ndarray, shape (nf,)
        Increasing frequencies [Hz].
    psd : ndarray, shape (nf,)
        One-sided PSD [unit^2/Hz].
    dt : float, optional
        Sample interval [s]: ``m1`` and ``m2`` of the linearly interpolated samples (weights
        ``sinc(f dt)`` and ``sinc^2(f dt)``, numpy's normalised sinc).

    Returns
    -------
    m0, m1, m2 : float
        [unit^2], [unit^2 Hz], [unit^2 Hz^2].
    """
    f = np.asarray(f, dtype=float)
    S = np.asarray(psd, dtype=float)
    if f.ndim != 1 or f.shape != S.shape or f.size < 2:
        raise ModelInputError("f/psd", (f.shape, S.shape), "two 1-D arrays of the same length >= 2")
    w = np.ones_like(f) if dt is None else np.sinc(f * float(dt))
    return (float(np.trapezoid(S, f)), float(np.trapezoid(f * w * S, f)), float(np.trapezoid(f**2 * w**2 * S, f)))


def bandwidth(m0: float, m1: float, m2: float) -> float:
    """Vanmarcke's bandwidth ``q = sqrt(1 - m1^2 / (m0 m2))`` (0 <= q < 1).

    Parameters
    ----------
    m0, m1, m2 : float
        Spectral moments (:func:`spectral_moments`).
    """
    return math.sqrt(max(0.0, 1.0 - m1 * m1 / (m0 * m2)))


def vanmarcke_cdf(r, nu0T: float, q: float, exponent: float = Q_EXPONENT):
    """``P(max <= r sigma)`` over a run holding ``nu0T`` expected zero up-crossings.

    Parameters
    ----------
    r : float or ndarray
        Barrier over the standard deviation [-].
    nu0T : float
        Expected zero up-crossings in the run, ``nu0 T`` (> 0).
    q : float
        Bandwidth (:func:`bandwidth`).
    exponent : float
        ``q_e = q^exponent``.

    Returns
    -------
    float or ndarray
        0 for ``r <= 0``.
    """
    r = np.asarray(r, dtype=float)
    rp = np.maximum(r, 1e-100)  # r^2 / 2 stays a normal float
    qe = q**exponent
    with np.errstate(over="ignore"):
        clump = -np.expm1(-math.sqrt(2 * math.pi) * qe * rp) / np.expm1(rp * rp / 2)
        out = -np.expm1(-rp * rp / 2) * np.exp(-nu0T * clump)
    return np.where(r > 0, out, 0.0)


@dataclass(frozen=True)
class MaxLaw:
    """Vanmarcke's law of the largest value of a zero-mean stationary Gaussian process over a run.

    Attributes
    ----------
    sigma : float
        Standard deviation [unit].
    nu0 : float
        Zero up-crossing rate [1/s].
    q : float
        Bandwidth [-].
    duration_s : float
        Run length T [s].
    """

    sigma: float
    nu0: float
    q: float
    duration_s: float

    @property
    def nu0T(self) -> float:
        """Expected zero up-crossings in the run."""
        return self.nu0 * self.duration_s

    def cdf(self, x):
        """``P(max <= x)``, x [unit] (float or ndarray)."""
        return vanmarcke_cdf(np.asarray(x, dtype=float) / self.sigma, self.nu0T, self.q)

    def quantile(self, p):
        """The ``p`` quantile of the largest value [unit], ``p`` in (0, 1) (float or ndarray).

        Root of the monotone :meth:`cdf` (Brent, to 1e-12 in ``r``).
        """
        p = np.asarray(p, dtype=float)
        if np.any(~((p > 0) & (p < 1))):
            raise ModelInputError("p", p.tolist(), "probabilities strictly between 0 and 1")
        n, q = self.nu0T, self.q
        hi = math.sqrt(2 * math.log(max(n, 1.0) + 1.0)) + 10.0  # far above any quantile with p < 1 - 1e-20

        def one(pp):
            return brentq(lambda r: float(vanmarcke_cdf(r, n, q)) - pp, 1e-9, hi, xtol=1e-12)

        out = np.array([one(float(v)) for v in p.ravel()]).reshape(p.shape) * self.sigma
        return float(out) if out.ndim == 0 else out


def max_law(f, psd, duration_s: float, dt: float | None = None) -> MaxLaw:
    """The law of the largest value over ``duration_s`` for a one-sided PSD.

    Parameters
    ----------
    f : ndarray, shape (nf,)
        [Hz].
    psd : ndarray, shape (nf,)
        One-sided PSD [unit^2/Hz].
    duration_s : float
        Run length [s].
    dt : float, optional
        Sample interval of the record whose largest sample is judged [s] (:func:`spectral_moments`).

    Returns
    -------
    MaxLaw
    """
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ModelInputError("duration_s", duration_s, "a finite run length > 0 s")
    m0, m1, m2 = spectral_moments(f, psd, dt)
    if not (m0 > 0 and m2 > 0):
        raise ModelInputError("psd", (m0, m2), "a spectrum with positive power (m0, m2 > 0)")
    return MaxLaw(math.sqrt(m0), math.sqrt(m2 / m0), bandwidth(m0, m1, m2), float(duration_s))
