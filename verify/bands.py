"""Frequency bands and band powers of Welch estimates and analytic PSDs (pure numerics).

Bands
-----
:func:`third_octave_bands` gives base-10 one-third-octave bands (IEC 61260-1):
exact mid-band frequencies ``fc = 1000 * 10^(n/10)`` Hz and edges
``fc * 10^(-1/20)``, ``fc * 10^(+1/20)``; :attr:`Band.nominal` is the rounded
label (1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8 x 10^k). :func:`user_bands` makes
bands from explicit edges.

Band power of an estimate
-------------------------
The *realised* band of a Welch estimate is the set of bins whose centres lie
in ``[f1, f2)`` (:func:`band_bins`); it spans ``[f_first - df/2, f_last + df/2]``
and its power is ``sum psd * df`` over those bins. Analytic band powers that
are compared with it should be integrated over that realised span
(:mod:`verify.compare` does), not over ``[f1, f2]``: for a band of ``nb`` bins
the two differ by up to ``1/nb`` of the band.

Degrees of freedom of a band power
----------------------------------
Adjacent bins are correlated through the window (and overlapping segments).
For a Gaussian signal the band sum is, to a very good approximation, a
scaled chi-square with the Satterthwaite dof

    nu_band = 2 (sum_j S_j)^2 / sum_{j, j'} S_j S_j' kappa(j - j')

where ``kappa`` is the white-noise covariance of Welch bins
(:func:`verify.welch.welch_covariance`, exact for a spectrum smooth over the
window's bandwidth). For a flat spectrum and many bins with Hann windows at
50 % overlap, ``nu_band -> nu_bin nb / 2.0`` (``kappa`` sums to 2.11/K against
``kappa(0)`` = 1.056/K). The common shortcut ``nu_bin nb / ENBW`` (ENBW = 1.5 bins for
Hann) overstates the dof by a third there and makes intervals ~15 % too
narrow in standard deviation. This is measured in ``tests/verify/test_welch.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from freqsolver.errors import ModelInputError
from freqsolver.spectral import nominal_frequency  # re-exported: its home is freqsolver.spectral
from freqsolver.spectral import third_octave as _third_octave

from .welch import SpectralEstimate, WelchSettings, welch_covariance

__all__ = [
    "Band",
    "nominal_frequency",
    "third_octave_bands",
    "user_bands",
    "band_bins",
    "band_dof",
    "band_power_estimate",
    "band_power_analytic",
    "integrate_loglog",
    "interp_loglog",
    "as_band",
]


@dataclass(frozen=True)
class Band:
    """A frequency band ``[f1, f2)``.

    Attributes
    ----------
    fc : float
        Centre frequency [Hz] (exact IEC mid-band frequency for 1/3-octave
        bands; the geometric mean ``sqrt(f1 f2)`` for user bands).
    f1 : float
        Lower edge [Hz], > 0.
    f2 : float
        Upper edge [Hz], > f1.
    """

    fc: float
    f1: float
    f2: float

    def __post_init__(self):
        vals = (self.fc, self.f1, self.f2)
        if not all(isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(float(v)) for v in vals):
            raise ModelInputError("band", vals, "finite numbers (fc, f1, f2) in Hz")
        if not (0 < self.f1 < self.f2):
            raise ModelInputError("band", (self.f1, self.f2), "edges with 0 < f1 < f2 [Hz]")
        if not (self.f1 <= self.fc <= self.f2):
            raise ModelInputError("band", vals, "a centre between the edges")

    @property
    def width(self) -> float:
        """Bandwidth ``f2 - f1`` [Hz]."""
        return self.f2 - self.f1

    @property
    def nominal(self) -> float:
        """IEC nominal label of the centre (1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8 x 10^k) [Hz].

        For a non-1/3-octave band: the centre rounded to 3 significant figures.
        """
        return nominal_frequency(self.fc)

    @property
    def label(self) -> str:
        """Short text label, e.g. ``"6.3 Hz"``."""
        return f"{self.nominal:g} Hz"


def third_octave_bands(f_lo: float, f_hi: float, *, rule: str = "edges") -> list[Band]:
    """Base-10 one-third-octave bands (IEC 61260-1) within a frequency range, as :class:`Band` objects.

    ``fc = 1000 * 10^(n/10)`` Hz, edges ``fc 10^(-1/20)`` and ``fc 10^(1/20)``: the bands of
    :func:`freqsolver.spectral.third_octave` (the one definition), bit for bit.

    Parameters
    ----------
    f_lo, f_hi : float
        Range [Hz], ``0 < f_lo < f_hi``.
    rule : {"edges", "centres"}
        ``"edges"`` (default): the bands whose *both edges* lie in
        ``[f_lo, f_hi]`` (relative tolerance 1e-9), so every band is fully
        inside the range; e.g. 1–80 Hz gives the bands 1.25 ... 63 Hz
        (1.12–70.8 Hz). ``"centres"``: the bands whose centre lies in the range
        (1–80 Hz gives 1 ... 80 Hz, 0.89–89.1 Hz).

    Returns
    -------
    list of Band
        Increasing ``fc``.
    """
    lo, hi = _range(f_lo, f_hi)
    return [Band(fc=float(fc), f1=float(f1), f2=float(f2)) for fc, f1, f2 in _third_octave(lo, hi, rule=rule)]


def user_bands(edges) -> list[Band]:
    """Bands from explicit edges.

    Parameters
    ----------
    edges : sequence of (f1, f2)
        Band edges [Hz], each ``0 < f1 < f2`` (bands may overlap or leave gaps).

    Returns
    -------
    list of Band
        In the order given; ``fc = sqrt(f1 f2)``.
    """
    out = []
    try:
        pairs = [(float(a), float(b)) for a, b in edges]
    except (TypeError, ValueError):
        raise ModelInputError("bands", edges, "a sequence of (f1, f2) pairs in Hz") from None
    for f1, f2 in pairs:
        if not (math.isfinite(f1) and math.isfinite(f2) and 0 < f1 < f2):
            raise ModelInputError("bands", (f1, f2), "edges with 0 < f1 < f2 [Hz]")
        out.append(Band(fc=math.sqrt(f1 * f2), f1=f1, f2=f2))
    return out


def _range(f_lo, f_hi):
    try:
        lo, hi = float(f_lo), float(f_hi)
    except (TypeError, ValueError):
        raise ModelInputError("f_range", (f_lo, f_hi), "two frequencies in Hz") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi):
        raise ModelInputError("f_range", (f_lo, f_hi), "finite, 0 < f_lo < f_hi [Hz]")
    return lo, hi


def as_band(band) -> Band:
    """A :class:`Band` from a Band or an ``(f1, f2)`` pair.

    Parameters
    ----------
    band : Band or tuple of float
        The band.

    Returns
    -------
    Band
    """
    if isinstance(band, Band):
        return band
    return user_bands([band])[0]


# --------------------------------------------------------------------------- estimates
def band_bins(settings: WelchSettings, band) -> tuple[int, int, float, float]:
    """The bins of a Welch grid that make up a band, and the span they cover.

    Bins whose centres ``j df`` lie in ``[f1, f2)``; only interior bins
    (``1 <= j < nperseg/2``) are allowed.

    Parameters
    ----------
    settings : WelchSettings
        The estimate's settings (bin spacing ``df = fs / nperseg``).
    band : Band or tuple of float
        The band.

    Returns
    -------
    j_lo, j_hi : int
        First and last bin index (inclusive).
    f_lo, f_hi : float
        Realised span ``[j_lo df - df/2, j_hi df + df/2]`` [Hz].

    Raises
    ------
    ModelInputError
        If the band holds no bin (choose a longer ``nperseg``) or reaches DC or Nyquist.
    """
    b = as_band(band)
    df = settings.df
    j_lo = math.ceil(b.f1 / df * (1 - 1e-12))
    j_hi = math.ceil(b.f2 / df * (1 - 1e-12)) - 1
    if j_hi < j_lo:
        raise ModelInputError("band", (b.f1, b.f2),
                              f"at least one Welch bin (df = {df:.4g} Hz holds none): use a longer nperseg")
    if j_lo < 1 or 2 * j_hi >= settings.nperseg:
        raise ModelInputError("band", (b.f1, b.f2), f"interior bins only, between DC and the Nyquist "
                                                    f"frequency {settings.fs / 2:g} Hz")
    return j_lo, j_hi, (j_lo - 0.5) * df, (j_hi + 0.5) * df


def band_dof(settings: WelchSettings, n_samples: int, weights) -> float:
    """Satterthwaite dof of a Welch band sum (module docstring).

    ``nu = 2 (sum S_j)^2 / sum_{j,j'} S_j S_j' kappa(j - j')``.

    Parameters
    ----------
    settings : WelchSettings
        The estimate's settings.
    n_samples : int
        Samples analysed, after the discard.
    weights : array_like, shape (nb,)
        Spectrum at the band's consecutive interior bins (the estimate or the
        expected PSD), >= 0; a constant gives the flat-spectrum value.

    Returns
    -------
    float
        ``nu_band``; one bin gives :func:`verify.welch.equivalent_dof`.
    """
    S = np.asarray(weights, dtype=float)
    if S.ndim != 1 or S.size == 0 or not np.all(np.isfinite(S)) or np.any(S < 0) or not np.sum(S) > 0:
        raise ModelInputError("weights", f"shape {S.shape}", "a non-empty 1-D array of finite values >= 0, not all 0")
    kap = welch_covariance(settings, n_samples, S.size)
    # quadratic form with the symmetric Toeplitz matrix kappa(|j - j'|)
    q = kap[0] * np.dot(S, S)
    for lag in range(1, S.size):
        if kap[lag] == 0.0:
            continue
        q += 2 * kap[lag] * np.dot(S[:-lag], S[lag:])
    return float(2 * np.sum(S) ** 2 / q)


def band_power_estimate(est: SpectralEstimate, band) -> tuple[float, float]:
    """Band power of a Welch estimate and its equivalent dof.

    Power ``sum psd_j df`` over the bins whose centres lie in ``[f1, f2)``
    (:func:`band_bins`); dof :func:`band_dof` weighted by the estimate itself
    (Satterthwaite: ``2 (sum S)^2 / S^T kappa S``; the noise in the weights
    lowers it by ~``2/nu_bin``, i.e. slightly conservative). This needs
    nothing but the estimate and is right for Gaussian signals whose spectrum
    is smooth over the window's bandwidth (+-2 bins for Hann); it overstates
    the dof of a band holding a peak only ~2 bins wide (by 20 % in the tests)
    and is far too conservative for random-phase synthesis.
    :func:`verify.compare.compare_channel` therefore uses the exact moments
    under the analytic spectrum instead.

    Parameters
    ----------
    est : SpectralEstimate
        A real (auto-spectrum) estimate of a single signal (``psd`` 1-D).
    band : Band or tuple of float
        The band [Hz].

    Returns
    -------
    power : float
        Band power [unit^2].
    dof : float
        Equivalent dof of the band power: the interval
        ``[nu P / chi2_{nu,1-a/2}, nu P / chi2_{nu,a/2}]`` covers the true band
        power of a Gaussian signal.

    Raises
    ------
    ModelInputError
        A band with no bin (the caller must choose a longer ``nperseg``), a complex or batched estimate.
    """
    if np.iscomplexobj(est.psd) or est.psd.ndim != 1:
        raise ModelInputError("est", f"psd of shape {est.psd.shape}", "a real 1-D auto-spectrum")
    j0, j1, _, _ = band_bins(est.settings, band)
    S = est.psd[j0:j1 + 1]
    power = float(np.sum(S) * est.df)
    w = S if np.sum(S) > 0 else np.ones_like(S)
    return power, band_dof(est.settings, est.n_samples, w)


# --------------------------------------------------------------------------- analytic
def integrate_loglog(f, psd, f1: float, f2: float) -> float:
    """Integral of a sampled PSD over ``[f1, f2]`` with piecewise power-law interpolation.

    Between samples ``S = S_i (f / f_i)^p`` with ``p = ln(S_{i+1}/S_i) / ln(f_{i+1}/f_i)``,
    integrated exactly (``S_i f_i ((f_{i+1}/f_i)^{p+1} - 1) / (p+1)``); intervals
    with a zero end fall back to the trapezoid. The edges are interpolated the
    same way. Exact for spectra that are power laws between samples; otherwise
    the error per interval is second order in the log-spacing times the
    log-log curvature (for a 1-DOF resonance sampled at 1/50 of its half-power
    bandwidth, < 1e-4 of the band).

    Parameters
    ----------
    f : array_like, shape (m,)
        Strictly increasing frequencies [Hz], > 0.
    psd : array_like, shape (m,)
        One-sided PSD at ``f`` [unit^2/Hz], >= 0.
    f1, f2 : float
        Integration limits [Hz], ``f[0] <= f1 < f2 <= f[-1]``.

    Returns
    -------
    float
        ``int_{f1}^{f2} S df`` [unit^2].
    """
    fa = np.asarray(f, dtype=float)
    Sa = np.asarray(psd, dtype=float)
    if fa.ndim != 1 or Sa.shape != fa.shape or fa.size < 2:
        raise ModelInputError("f", f"shapes {fa.shape}, {Sa.shape}", "matching 1-D arrays of >= 2 samples")
    if not (np.all(np.isfinite(fa)) and np.all(np.isfinite(Sa)) and fa[0] > 0 and np.all(np.diff(fa) > 0)):
        raise ModelInputError("f", "grid", "finite, strictly increasing frequencies > 0 and finite PSD values")
    if np.any(Sa < 0):
        raise ModelInputError("psd", "negative values", "a PSD >= 0")
    if not (fa[0] * (1 - 1e-12) <= f1 < f2 <= fa[-1] * (1 + 1e-12)):
        raise ModelInputError("band", (f1, f2), f"within the analytic grid [{fa[0]:g}, {fa[-1]:g}] Hz")
    f1 = max(f1, fa[0])
    f2 = min(f2, fa[-1])
    inner = (fa > f1) & (fa < f2)
    s1, s2 = interp_loglog(fa, Sa, np.array([f1, f2]))
    x = np.concatenate(([f1], fa[inner], [f2]))
    y = np.concatenate(([s1], Sa[inner], [s2]))
    return float(np.sum(_powerlaw_segments(x, y)))


def _powerlaw_segments(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    x0, x1, y0, y1 = x[:-1], x[1:], y[:-1], y[1:]
    trap = 0.5 * (y0 + y1) * (x1 - x0)
    pos = (y0 > 0) & (y1 > 0)
    out = trap.copy()
    if np.any(pos):
        r = x1[pos] / x0[pos]
        lr = np.log(r)
        p = np.log(y1[pos] / y0[pos]) / lr
        a = (p + 1) * lr
        # (r^{p+1} - 1) / (p + 1) = lr * expm1(a) / a, stable near p = -1
        fac = np.where(np.abs(a) > 1e-12, np.expm1(a) / np.where(a == 0, 1.0, a), 1.0 + a / 2) * lr
        out[pos] = y0[pos] * x0[pos] * fac
    return out


def interp_loglog(f, psd, fq) -> np.ndarray:
    """Log-log interpolation of a sampled PSD (linear where a neighbour is 0).

    Parameters
    ----------
    f : array_like, shape (m,)
        Strictly increasing frequencies [Hz], > 0.
    psd : array_like, shape (m,)
        PSD at ``f``, >= 0.
    fq : array_like, any shape
        Query frequencies [Hz], within ``[f[0], f[-1]]`` (outside: the end values' log-log
        extrapolation is *not* done; the caller must stay inside).

    Returns
    -------
    ndarray, shape of ``fq``
    """
    fa = np.asarray(f, dtype=float)
    Sa = np.asarray(psd, dtype=float)
    q = np.asarray(fq, dtype=float)
    i = np.clip(np.searchsorted(fa, q, side="right") - 1, 0, fa.size - 2)
    x0, x1, y0, y1 = fa[i], fa[i + 1], Sa[i], Sa[i + 1]
    t_lin = (q - x0) / (x1 - x0)
    lin = y0 + (y1 - y0) * t_lin
    pos = (y0 > 0) & (y1 > 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.log(q / x0) / np.log(x1 / x0)
        lg = np.exp(np.log(np.where(pos, y0, 1.0)) * (1 - t) + np.log(np.where(pos, y1, 1.0)) * t)
    return np.where(pos, lg, lin)


def band_power_analytic(f, psd, band) -> float:
    """Band power of an analytic PSD sampled on a (fine) grid.

    :func:`integrate_loglog` over ``[f1, f2]`` of the band (for comparison with a
    Welch estimate pass the *realised* span of :func:`band_bins` as the band).
    Compared with the frequency solver's trapezoid, the power-law
    interpolation is exact on the ``f^-n`` flanks of a spectrum and needs no
    fine grid there.

    Parameters
    ----------
    f : array_like, shape (m,)
        Frequencies [Hz], strictly increasing, > 0, covering the band.
    psd : array_like, shape (m,)
        One-sided PSD [unit^2/Hz].
    band : Band or tuple of float
        ``[f1, f2]`` [Hz].

    Returns
    -------
    float
        Band power [unit^2].
    """
    b = band if isinstance(band, Band) else None
    if b is None:
        f1, f2 = (float(v) for v in band)
    else:
        f1, f2 = b.f1, b.f2
    return integrate_loglog(f, psd, f1, f2)
