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

__all__ = ["spectral_moments", "bandwidth", "vanmarcke_cdf", "MaxLaw", "max_law", "gaussian_maxima", "calibrated_law",
           "monte_carlo_rate"]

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
    theta : float
        Factor on the rate of independent excursions (1: Vanmarcke's law as published;
        :func:`calibrated_law` fits it for spectra with several modes).
    """

    sigma: float
    nu0: float
    q: float
    duration_s: float
    theta: float = 1.0

    @property
    def nu0T(self) -> float:
        """Expected zero up-crossings in the run."""
        return self.nu0 * self.duration_s

    def cdf(self, x):
        """``P(max <= x)``, x [unit] (float or ndarray)."""
        return vanmarcke_cdf(np.asarray(x, dtype=float) / self.sigma, self.theta * self.nu0T, self.q)

    def quantile(self, p):
        """The ``p`` quantile of the largest value [unit], ``p`` in (0, 1) (float or ndarray).

        Root of the monotone :meth:`cdf` (Brent, to 1e-12 in ``r``).
        """
        p = np.asarray(p, dtype=float)
        if np.any(~((p > 0) & (p < 1))):
            raise ModelInputError("p", p.tolist(), "probabilities strictly between 0 and 1")
        n, q = self.theta * self.nu0T, self.q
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


def gaussian_maxima(f, psd, duration_s: float, fs: float, n_records: int, rng, *, batch: int = 50) -> np.ndarray:
    """Largest samples of seeded Gaussian records with a given PSD (exact Monte Carlo), and of ``-x``.

    Each record is the first ``duration_s`` of a periodic Gaussian process (period 1 s longer): circular
    complex normal FFT coefficients with ``E|X_k|^2`` matching ``S(f_k) df``, ``S`` linearly interpolated on
    the FFT grid (zero outside ``f``).

    Parameters
    ----------
    f : ndarray, shape (nf,)
        [Hz].
    psd : ndarray, shape (nf,)
        One-sided PSD [unit^2/Hz].
    duration_s : float
        Record length [s].
    fs : float
        Sample rate [Hz].
    n_records : int
        Records.
    rng : numpy.random.Generator
        Seeded generator.
    batch : int
        Records per inverse FFT.

    Returns
    -------
    ndarray, shape (2 n_records,)
        ``max x`` of every record, then ``-min x`` [unit] (the same law by symmetry).
    """
    import scipy.fft as sfft

    n = int(round(duration_s * fs))
    N = sfft.next_fast_len(n + int(fs))
    fg = np.arange(N // 2 + 1) * fs / N
    S = np.interp(fg, np.asarray(f, float), np.asarray(psd, float), left=0.0, right=0.0)
    S[0] = 0.0
    sd = np.sqrt(S * fs / N) / 2 * N  # Re(X e^{i theta}) has variance E|X|^2 / 2; irfft's 2/N on each line
    hi, lo = np.zeros(n_records), np.zeros(n_records)
    for i in range(0, n_records, batch):
        r = min(batch, n_records - i)
        X = (rng.standard_normal((r, fg.size)) + 1j * rng.standard_normal((r, fg.size))) * sd
        x = sfft.irfft(X, n=N, axis=1)[:, :n]
        hi[i:i + r], lo[i:i + r] = x.max(axis=1), -x.min(axis=1)
    return np.concatenate([hi, lo])


#: records and block length of the Monte Carlo behind :func:`calibrated_law`, and its fitted quantile levels
CALIBRATION_RECORDS = 2000
CALIBRATION_BLOCK_S = 10.0
FIT_LEVELS = np.array([0.05, 0.1, 0.25, 0.5, 0.75, 0.9, 0.95])


def monte_carlo_rate(f, psd, fs: float, loss: float = 0.005) -> float:
    """The lowest rate ``fs / 2^k`` whose sampled record keeps ``m2`` within ``loss`` of the ``fs`` record's.

    The largest sample of a record sampled at ``fs_mc`` falls short of the ``fs`` record's by about the
    relative loss of ``sqrt(m2)`` (the peak's curvature between samples), so a Monte Carlo of the maximum
    may run there (a car-body floor spectrum: ``fs / 8`` of 2 kHz).

    Parameters
    ----------
    f, psd : ndarray, shape (nf,)
        [Hz], [unit^2/Hz].
    fs : float
        Sample rate of the judged record [Hz].
    loss : float
        Largest relative loss of ``m2``.
    """
    m2 = spectral_moments(f, psd, 1 / fs)[2]
    r = float(fs)
    while r / 2 > 2 * float(np.max(np.asarray(f)[np.asarray(psd) > 0], initial=0.0)) \
            and spectral_moments(f, psd, 2 / r)[2] >= (1 - loss) * m2:
        r /= 2
    return r


def calibrated_law(f, psd, duration_s: float, fs: float, *, n_records: int = CALIBRATION_RECORDS,
                   block_s: float = CALIBRATION_BLOCK_S, seed: int = 0, fs_mc: float | None = None) -> MaxLaw:
    """Vanmarcke's law with its rate and scale fitted to exact Monte Carlo (spectra with several modes).

    Vanmarcke's clumping term sees one envelope. A spectrum with a slow mode carrying the variance and a
    fast one carrying the crossings (the car-body floor: bounce/pitch near 1 Hz and the bogie's modes,
    q ~ 0.77) crosses a high level in clumps riding on the slow swell, which no bandwidth parameter shows:
    the published law (like Poisson's) puts the maximum too high, and covers 98.2 % at a nominal 99 %
    (measured on 1200 maxima of Gaussian records of the baseline floor spectrum at 250 km/h, 60 s, 2 kHz).
    Here the law keeps its shape (a Gumbel in ``r^2 / 2`` with Vanmarcke's start and clumping terms) and
    two parameters are fitted by least squares to the 5-95 % quantiles of ``2 n_records`` maxima of seeded
    Gaussian records of ``min(duration_s, block_s)`` (:func:`gaussian_maxima`): the rate factor
    ``theta`` (which, fitted on blocks, scales with the run length) and a scale on ``sigma``. Measured on
    the calibration channels (``tests/freqsolver/test_extremes.py``, ``docs/verify.md``, 1000 Gaussian records
    per channel): pooled coverage 90.0-90.6 % and 98.9-99.0 % at 90 and 99 % (per channel 98.5-99.3 % at
    99 %) where the published law gives 84.0-85.6 % and 96.4-97.1 % (its two-mode channels 94.0-98.1 % at
    99 %); with 300 records instead of 2000 the fit's own noise moved the coverage by up to 2 %. Cost: ``n_records`` records of
    ``block_s`` (2000 x 10 s at 2 kHz: 4e7 samples, ~2 s), which is why ``verify`` itself uses the published
    law. Deterministic for a given ``seed``.

    Parameters
    ----------
    f : ndarray, shape (nf,)
        [Hz].
    psd : ndarray, shape (nf,)
        One-sided PSD [unit^2/Hz].
    duration_s : float
        Run length [s].
    fs : float
        Sample rate of the judged record [Hz] (the Monte Carlo samples at it; the moments are the sampled
        record's).
    n_records : int
        Monte Carlo records.
    block_s : float
        Longest Monte Carlo record [s].
    seed : int
        Seed of ``numpy.random.default_rng``.
    fs_mc : float, optional
        Sample rate of the Monte Carlo [Hz] (default ``fs``; :func:`monte_carlo_rate` finds a cheaper one).

    Returns
    -------
    MaxLaw
    """
    from scipy.optimize import least_squares

    fs_mc = float(fs) if fs_mc is None else float(fs_mc)
    base = max_law(f, psd, duration_s, dt=1 / fs_mc)
    Tb = min(float(duration_s), float(block_s))
    mx = gaussian_maxima(f, psd, Tb, fs_mc, n_records, np.random.default_rng(seed)) / base.sigma
    r_emp = np.quantile(mx, FIT_LEVELS)
    n_b = base.nu0 * Tb

    def resid(v):  # v = (ln theta, ln scale): the law's quantile levels at the empirical quantiles
        return vanmarcke_cdf(r_emp / math.exp(v[1]), math.exp(v[0]) * n_b, base.q) - FIT_LEVELS

    fit = least_squares(resid, x0=[0.0, 0.0], bounds=([math.log(1e-4), -1.0], [math.log(1e2), 1.0]), xtol=1e-12)
    if not fit.success:  # keep the published law
        return base
    th, sc = (math.exp(v) for v in fit.x)
    return MaxLaw(base.sigma * sc, base.nu0, base.q, base.duration_s, th)
