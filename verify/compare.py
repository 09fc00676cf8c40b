"""Band-by-band comparison of Welch estimates with analytic PSDs, with intervals right for the synthesis.

The test
--------
For each band the *realised* band of the estimate (bins with centres in
``[f1, f2)``, spanning ``[f_lo, f_hi]``, :func:`verify.bands.band_bins`) gives
the estimated power ``P = sum psd df`` and the analytic power
``P_ana = int_{f_lo}^{f_hi} S_ana df`` (:func:`verify.bands.integrate_loglog`).
Under the hypothesis H0 "the log's true spectrum is ``S_ana``" the estimator's
mean ``mu`` and variance ``V`` are computed (below), and ``P / mu`` is
approximated by ``chi^2_nu / nu`` with ``nu = 2 mu^2 / V`` (a scaled chi-square
matched in mean and variance: Satterthwaite; for random-phase logs a Pearson III
on the mean, variance and exact third cumulant instead, 'Coverage' below, with
the chi-square quantiles below replaced by its). The band passes when the ratio
``P / P_ana`` lies in the acceptance region
``b [chi2_{nu,a/2} / nu, chi2_{nu,1-a/2} / nu]``, ``b = mu / P_ana``,
``a = 1 - confidence``. Inverted, that is the interval reported for the true-to-analytic ratio,

    ci = (P / P_ana) / b * [nu / chi2_{nu,1-a/2}, nu / chi2_{nu,a/2}],

and the band passes when ``ci`` contains 1, i.e. when the analytic band power
lies inside the estimate's interval. ``b`` is the estimator's own expectation
under H0 relative to the exact integral: leakage through the window. It is
within 1e-3 of 1 for smooth spectra and a few per cent in bands next to a
sharp resonance or a deep notch (5 % beside a 5 %-damped peak two bins wide
in the tests); it is reported as ``expected_ratio`` and folded into the
interval rather than counted as a disagreement.

Moments under H0 for the two synthesis methods
----------------------------------------------
A logged response of the time twin is a sum of lines at ``f_k = k df_L``
(``df_L = v dOmega / 2 pi``, the metadata's ``line_spacing_hz``) with line
variances ``u_k = S(f_k) df_L`` and independent phases. Segment ``s`` (start
``tau_s = s step / fs``) has at bin ``j`` the DFT
``X_sj = sum_k a_k e^{i w_k tau_s} W(j - f_k/df)`` (``a_k`` the complex half
amplitude, ``E|a_k|^2 = u_k / 2``; ``W`` the window's DTFT,
:func:`verify.welch.window_response`; the negative-frequency images, which
matter only within a few bins of DC, are left out). The band power is the
quadratic form ``P = sum_{k,l} a_k conj(a_l) M_kl`` with

    M_kl = c D(f_k - f_l) G_kl,  c = 2 / (N sum w^2 K),
    D(df) = sum_{s=0}^{K-1} e^{2 pi i df tau_s}   (|D|^2 = sin^2(K x/2) / sin^2(x/2), x = 2 pi df step/fs),
    G_kl = sum_{j in band} W(j - r_k) conj(W(j - r_l)),  r_k = f_k / df.

``mu = sum_k u_k B(f_k)`` with the band kernel ``B(f) = sum_{j in band} |W(j - f/df)|^2 / (N sum w^2)``
(1 inside the band, falling to 0 over ~2 bins at its edges) for both methods. The variances:

* **random phase** (``a_k = sqrt(u_k/2) e^{i phi_k}``, ``phi_k`` uniform):
  ``E[a_k a_l* a_m* a_n]`` is non-zero only for ``{k, n} = {l, m}``, and ``|a_k|^4``
  is deterministic, so
  ``V_rp = sum_{k != l} (u_k u_l / 4) |M_kl|^2``;
* **Gaussian** (circular complex normal ``a_k``, ``E|a_k|^4 = 2 (E|a_k|^2)^2``):
  ``V_g = V_rp + sum_k (u_k B(f_k))^2``.

So random phase has the Gaussian variance less the sum of the squared line
contributions to the mean. When the record spans about one period of the
synthesis (``T ~ 1/df_L``, as in the time twin's logs) the two terms nearly
cancel and ``V_rp`` is ~0.1 ``V_g`` (the ~0.09 measured for single bins in
``tests/timesim/test_irregularity.py``); when the record is much shorter than
the period, neighbouring lines are unresolved and ``V_rp -> V_g``. Because the
result is a small difference it is computed exactly, line by line: ``G_kl``
vanishes unless two lines share a bin within ``LEAK_BINS`` bins of the band, so
only ``|k - l| <= (2 LEAK_BINS + 2) df / df_L`` is summed (lines more than
``LEAK_BINS`` bins away from every band bin are left out: for Hann
``|W|^2`` there is below 1.5e-6 of its peak and holds 1.8e-6 of its energy).
Cost: ~``n_lines x 2 LEAK_BINS df/df_L`` per band, built once per (settings,
band, line spacing) and cached (0.2 s for the 18 bands and the range of a
60 s, 2 kHz log); each channel then costs ~1 ms per band (the whole
comparison of 82 such channels, Welch included, takes ~1 s).

* **Gaussian without line spacing** (``line_spacing_hz=None``: a continuous
  spectrum) uses the Gaussian formula on quadrature lines finer than the
  reciprocal of the analysed span (:func:`continuum_spacing`). This is exact
  for the continuous process, including peaks narrower than the window's
  bandwidth and correlation beyond the segment overlap. The locally-white
  shortcut ``df^2 sum_{j,j'} S_j S_j' kappa(j - j')`` (:func:`verify.bands.band_dof`)
  is 20 % low in variance for a band holding a resonance two bins wide.

Long records
------------
The banded kernel costs ~``n_lines x 2 LEAK_BINS df/df_L`` and ``df/df_L`` grows
with the record (about ``K/2`` lines per bin when the record is one synthesis
period), so beyond ``EXACT_BUDGET`` entries (a 60 s, 2 kHz log needs 1e6; a
~140 s log reaches 6e6) the moments come from the lag form of the same sums:
``V_g = c^2 [K v_0 + 2 sum_{m>=1} (K - m) v_m]``, ``v_m = sum_{j,j'} |C_m(j,j')|^2``,
``C_m(j,j') = (1/2) int S W(j - f/df) conj(W(j' - f/df)) e^{2 pi i f m step/fs} df``
(segment lag ``m``), by quadrature on nodes ``fs/(P step)`` apart, which makes
the phase periodic in the node index so that all lags come from one FFT of
length ``P`` of the folded sums (lags alias-free to ~``P/2``; ``P`` doubles
until the correlation has decayed there). Random phase then takes
``V_rp = V_g - sum_k (u_k B(f_k))^2`` over the actual lines. This leaves out
only the correlation across the synthesis period (a record within one period
of the lines sees it only in its last few lags): 1e-4 of ``V_g`` and
1.5e-3 of ``V_rp`` against the banded kernel in the tests.

Coverage
--------
*Gaussian logs* keep the chi-square matched to (mu, V) (Satterthwaite). The
band power is exactly ``Q = sum_j g_j |z_j|^2``, ``g_j`` the eigenvalues of
``A_f`` below, ``z_j`` iid CN(0, 1); against Imhof's exact quantiles of that
form (``tests/verify/test_calibrate.py``, 1-37-bin bands of 10 and 20 s
records) the matched limits lie 0.004-0.49 sd below the exact quantiles at
90-99.9 % (the exact form is more skewed than the chi-square: 0.81 against
0.66 in the 3.15 Hz band of a 5 %-damped 3 Hz resonance, 20 s), so the lower
tail holds less and the upper more than ``alpha/2`` (at 99 %: 0.33-0.91 and
1.06-1.37 ``alpha/2``), while the two-sided mass outside stays 0.85-1.06 ``alpha``.

*Random-phase logs* (``tail="pearson3"``, the default) use three cumulants:
``mu``, ``V_rp`` and the exact third cumulant ``kappa_3 = 2 tr(A^3)``, ``A``
the band form ``A_f = Lam^(1/2) M Lam^(1/2)`` (``Lam = diag(u/2)``) without
its diagonal (``|a_k|^2`` is deterministic), from
``tr(A_f^3) = tr(H^3) = sum_{m1+m2+m3=0} (K - span) tr(C(m1) C(m2) C(m3))``,
``H`` the block-Toeplitz (segment, bin) matrix with blocks ``C(m)`` (segment
lag ``m``), one lag triple per class of up to six with the same real trace
(cyclic shifts, ``C(-m) = C(m)^H``), and the diagonal terms of ``A_f``
removed line by line. The band power's skew is negative: -0.34 .. -0.47 in
bands of <= 5 bins of smooth spectra, -0.57 beside and -1.1 in the band of a
5 %-damped resonance (20 s records); the matched chi-square's is positive. The
quantiles are those of the Pearson III (shifted, scaled chi-square) with
that skew. ``kappa_3`` is exact (1e-3 of a dense trace) in bands whose cost
``K L nb^2 + (2K - 1)^2 nb^3`` is within ``KAPPA3_BUDGET`` (at 60 s, 2 kHz:
the bands up to 16 bins; 4-5 ms per channel); wider bands take ``skew sqrt(nu)``
of the channel's widest exact band. ``tail="chi2"`` gives the two-moment
chi-square it replaced.

Measured coverage (``verify calibrate``, ``verify/calibrate.py``: synthetic
logs of the project's synthesis through three transfer functions, 1000
records x 3 channels per cell, seed 0; 95 % Clopper-Pearson intervals in
``docs/verify.md``): Gaussian 89.63-90.38 % at 90 %, 98.93-99.12 % at 99 %,
99.88-99.93 % at 99.9 %, every (group, length) cell's interval holding its
nominal level. Random phase: 89.33-90.27 % at 90 % and 98.78-99.05 % at 99 %
in bands of more than 5 bins (consistent but for 98.83 % in 6-20 bins at
20 s); in bands of <= 5 bins still short at 99 %: 98.64-98.87 % (the
chi-square gave 97.94 % at 20 s and 98.67 % at 60 s), and at 99.9 % 99.79-99.80 %
(20, 60 s). Both tails hold too much there (20 s: 125 below, 150 above of
21000 trials, 105 each expected): the measured excess kurtosis is 0.24-0.68
against the Pearson III's 1.5 skew^2 = 0.17-0.33 (identity channel, 20 s,
8000 records), so a fourth cumulant is missing, and the measured variance
exceeds ``V_rp`` by up to 5 % in some of these bands (sd of that estimate
1.8 %; not resolved). ``interval="montecarlo"``
is an independent alternative: the quantiles of the estimator over ``n_mc``
synthetic random-phase or Gaussian logs with the same lines, settings and
bands. It carries the true shape, costs ~5 ms per replicate for a 60 s,
2 kHz log, and needs ``n_mc >= 20 / (1 - confidence)``.

The analytic PSD
----------------
``(f_ana, psd_ana)`` is interpolated log-log; it must cover every realised
band, and should cover ``LEAK_BINS + 1`` bins beyond the compared range
(:func:`analysis_frequencies` gives a suitable grid): outside its range the
spectrum is taken as zero (for random phase also outside ``line_band_hz``,
the synthesis band, when given).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass
from typing import Mapping

import numpy as np
import scipy.fft as sfft
import scipy.stats as st
from scipy import sparse
from numpy.lib.stride_tricks import sliding_window_view

from freqsolver.errors import ModelInputError

from . import tails as _tails
from .bands import Band, _powerlaw_segments, as_band, band_bins, integrate_loglog, interp_loglog, third_octave_bands
from .welch import SpectralEstimate, WelchSettings, n_segments, settings_for, welch, window_response

__all__ = [
    "METHODS",
    "LEAK_BINS",
    "EXACT_BUDGET",
    "BandComparison",
    "ChannelComparison",
    "Comparison",
    "BandMoments",
    "band_moments",
    "continuum_spacing",
    "analysis_frequencies",
    "compare_channel",
    "compare_log",
    "min_pass_rate_for",
    "format_band_table",
]

METHODS = ("gaussian", "random_phase")
INTERVALS = ("exact", "montecarlo")
TAILS = ("pearson3", "chi2")
# bins either side of a band whose lines/leakage are included in the moments (Hann |W|^2 < 2e-6 of its peak beyond)
LEAK_BINS = 6
# largest banded line kernel (lines x partners) built; beyond it the lag method is used (module docstring)
EXACT_BUDGET = 6e6
# lag period of the quadrature of the lag method (lags alias-free up to ~P/2), and its cap
_LAG_PERIOD = 64
_LAG_PERIOD_MAX = 1024
# largest cost K L nb^2 + (2K-1)^2 nb^3 of an exact random-phase third cumulant per band and channel
# (L lines, K segments, nb bins); wider bands take their skew from the channel's widest exact band
KAPPA3_BUDGET = 4e6
# largest m n k of one BLAS product in the third cumulant: OpenBLAS keeps such calls on one thread (measured: a
# complex 19 x 250 by 250 x 19 product already wakes its pool, and on two loaded cores a product that waits for
# the second thread took 200 ms instead of 0.2 ms)
_SERIAL_MNK = 32768
# |skew| below which the band power is taken as normal (the Pearson III's dof 8/skew^2 exceeds 8e10)
_SKEW_NORMAL = 1e-5
# memory held by the cached kernels of each kind [bytes]
_CACHE_BYTES = 400 * 2**20
# analytic grid points per bin when no line spacing is given (analysis_frequencies)
_SUB = 16


# --------------------------------------------------------------------------- results
@dataclass(frozen=True)
class BandComparison:
    """One band of a channel's comparison.

    Attributes
    ----------
    band : Band
        The nominal band.
    power_est : float
        Estimated band power ``sum psd df`` over the realised band [unit^2].
    power_ana : float
        Analytic band power over the realised span ``[f_lo, f_hi]`` [unit^2].
    ratio : float
        ``power_est / power_ana``.
    ci_lo, ci_hi : float
        Interval of the true-to-analytic power ratio at the chosen confidence
        (module docstring); the band passes when it contains 1.
    passed : bool
        ``ci_lo <= 1 <= ci_hi``.
    dof : float
        Equivalent dof ``nu = 2 mu^2 / V`` of the band power for the method.
    f_lo, f_hi : float
        Realised span of the band's bins [Hz].
    n_bins : int
        Number of Welch bins in the band.
    expected_ratio : float
        ``b = mu / power_ana``: the estimator's expectation under H0 relative
        to the analytic integral (leakage), already folded into the interval.
    """

    band: Band
    power_est: float
    power_ana: float
    ratio: float
    ci_lo: float
    ci_hi: float
    passed: bool
    dof: float
    f_lo: float = float("nan")
    f_hi: float = float("nan")
    n_bins: int = 0
    expected_ratio: float = 1.0


@dataclass(frozen=True)
class ChannelComparison:
    """A channel's comparison: per-band results and overall figures.

    Attributes
    ----------
    channel : str
        Channel name.
    bands : tuple of BandComparison
        Per-band results, in the order of the bands given.
    pass_rate : float
        Fraction of bands that pass.
    rms_est, rms_ana : float
        RMS over the compared range (realised bins of ``f_range``) of the
        estimate and of the analytic PSD [unit].
    rms_ratio : float
        ``rms_est / rms_ana``.
    rms_ratio_ci : tuple of float
        Interval of the true-to-analytic RMS ratio (square root of the power
        ratio interval of the whole range, same method and confidence).
    log_spectral_distance_db : float
        RMS over the range's bins of ``10 log10(psd / S_ana(f_j))`` [dB]
        (bins where either is 0 are left out).
    passed : bool
        ``pass_rate >= min_pass_rate`` (bands only; the RMS interval is
        reported in ``rms_passed``).
    method : str
        Synthesis method the intervals are for.
    confidence : float
        Confidence level of the intervals.
    f_range : tuple of float
        Realised span of the RMS / log-spectral-distance range [Hz].
    min_pass_rate : float
        Pass-rate threshold used.
    rms_passed : bool
        Whether ``rms_ratio_ci`` contains 1.
    skipped_bands : tuple of Band
        Bands left out because they hold no Welch bin (``unresolved="skip"``).
    """

    channel: str
    bands: tuple
    pass_rate: float
    rms_est: float
    rms_ana: float
    rms_ratio: float
    rms_ratio_ci: tuple
    log_spectral_distance_db: float
    passed: bool
    method: str = "gaussian"
    confidence: float = 0.99
    f_range: tuple = (float("nan"), float("nan"))
    min_pass_rate: float = 1.0
    rms_passed: bool = True
    skipped_bands: tuple = ()

    @property
    def failed_bands(self) -> tuple:
        """The :class:`BandComparison` entries that did not pass."""
        return tuple(b for b in self.bands if not b.passed)

    def table(self) -> str:
        """Plain-text table of every band (fc, span, ratio, interval, dof, verdict).

        Returns
        -------
        str
        """
        return format_band_table(self.bands, header=f"{self.channel or 'channel'} ({self.method}, "
                                                    f"{100 * self.confidence:.8g} %)")


@dataclass(frozen=True)
class Comparison:
    """A whole log's comparison.

    Attributes
    ----------
    mode : str
        Label of the run (``"fixed"`` or ``"moving"``; free text).
    channels : Mapping of str to ChannelComparison
        Per-channel results, in the order of the signals.
    confidence : float
        Confidence level.
    method : str
        Synthesis method the intervals are for.
    f_range : tuple of float
        Compared range asked for [Hz].
    passed : bool
        Every channel passed.
    settings : WelchSettings or None
        Welch settings used.
    """

    mode: str
    channels: Mapping
    confidence: float
    method: str
    f_range: tuple
    passed: bool
    settings: WelchSettings | None = None

    @property
    def pass_rate(self) -> float:
        """Fraction of all (channel, band) pairs that pass."""
        n = sum(len(c.bands) for c in self.channels.values())
        k = sum(sum(b.passed for b in c.bands) for c in self.channels.values())
        return k / n if n else float("nan")


def format_band_table(bands, header: str = "") -> str:
    """Plain-text table of band comparisons.

    Parameters
    ----------
    bands : sequence of BandComparison
        Rows.
    header : str
        First line (omitted if empty).

    Returns
    -------
    str
    """
    lines = [header] if header else []
    lines.append(f"{'band':>9} {'span [Hz]':>17} {'bins':>5} {'ratio':>8} {'interval':>19} {'dof':>9}  verdict")
    for b in bands:
        lines.append(f"{b.band.label:>9} {b.f_lo:>8.3f}-{b.f_hi:<8.3f} {b.n_bins:>5d} {b.ratio:>8.4f} "
                     f"[{b.ci_lo:>7.4f}, {b.ci_hi:>7.4f}] {b.dof:>9.4g}  {'pass' if b.passed else 'FAIL'}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- kernels
def _bytes_lru(max_bytes: int):
    """Memoise a function of hashable arguments, evicting the least recently used results beyond max_bytes."""
    def deco(fn):
        store: OrderedDict = OrderedDict()
        held = [0]

        def size(res):
            items = res if isinstance(res, tuple) else tuple(vars(res).values())
            return sum(a.nbytes for a in items if isinstance(a, np.ndarray))

        def wrapper(*args):
            hit = store.get(args)
            if hit is not None:
                store.move_to_end(args)
                return hit[0]
            res = fn(*args)
            nb = size(res)
            store[args] = (res, nb)
            held[0] += nb
            while held[0] > max_bytes and len(store) > 1:
                _, (_, old) = store.popitem(last=False)
                held[0] -= old
            return res

        def cache_clear():
            store.clear()
            held[0] = 0

        wrapper.cache_clear = cache_clear
        wrapper.__wrapped__ = fn
        wrapper.__doc__ = fn.__doc__
        return wrapper
    return deco


@dataclass(frozen=True, eq=False)
class _LineKernel:
    f: np.ndarray       # (L,) line frequencies [Hz]
    mean_w: np.ndarray  # (L,) band kernel B(f_k)
    Q: np.ndarray       # (L, Lb+1): Q[k, 0] = B_k^2, Q[k, d] = (c^2/4) |D_d|^2 |G_{k,k+d}|^2


@_bytes_lru(_CACHE_BYTES)
def _line_kernel(settings: WelchSettings, K: int, j_lo: int, j_hi: int, df_lines: float,
                 f_min: float, f_max: float) -> _LineKernel:
    """Band kernel and banded |M_kl|^2 of the lines within LEAK_BINS (+1) bins of bins j_lo..j_hi."""
    N, fs, step = settings.nperseg, float(settings.fs), settings.step
    df = fs / N
    J = LEAK_BINS
    w = settings.window_array()
    E = N * float(np.sum(w**2))
    lo = max(f_min, (j_lo - J - 1) * df, df_lines)
    hi = min(f_max, (j_hi + J + 1) * df, fs / 2)
    k0 = max(1, math.ceil(lo / df_lines * (1 - 1e-12)))
    k1 = math.floor(hi / df_lines * (1 + 1e-12))
    if k1 < k0:
        z = np.zeros(0)
        return _LineKernel(z, z, np.zeros((0, 1)))
    f = np.arange(k0, k1 + 1) * df_lines
    r = f / df
    L = f.size
    # W(j - r_k) for the 2J + 2 bins around each line that lie in the band: a sparse (lines x bins) matrix
    nslot = 2 * J + 2
    jj = np.ceil(r - J - 1).astype(np.int64)[:, None] + np.arange(nslot)[None, :]
    ok = (jj >= j_lo) & (jj <= j_hi)
    vals = window_response(settings.window, N, (jj - r[:, None])[ok])
    rows = np.broadcast_to(np.arange(L)[:, None], jj.shape)[ok]
    Wm = sparse.csr_matrix((vals, (rows, jj[ok] - j_lo)), shape=(L, j_hi - j_lo + 1))
    G = (Wm @ Wm.conj().T).tocoo()  # G_kl = sum_j W_jk conj(W_jl), banded: |r_k - r_l| <= nslot
    d = G.col - G.row
    mean_w = np.zeros(L)
    on = d == 0
    mean_w[G.row[on]] = np.real(G.data[on]) / E
    Lb = min(L - 1, int(math.floor(nslot * df / df_lines)) + 1)
    Q = np.zeros((L, Lb + 1))
    Q[:, 0] = mean_w**2
    sel = d >= 1
    dd = d[sel]
    x = 2 * np.pi * dd * df_lines * step / fs
    sx = np.sin(x / 2)
    near = np.abs(sx) < 1e-9
    D2 = np.where(near, float(K) ** 2, (np.sin(K * x / 2) / np.where(near, 1.0, sx)) ** 2)
    Q[G.row[sel], dd] = D2 / (E * K) ** 2 * np.abs(G.data[sel]) ** 2  # (c^2/4) |D|^2 |G|^2, c = 2/(E K)
    for arr in (f, mean_w, Q):
        arr.setflags(write=False)
    return _LineKernel(f, mean_w, Q)


@dataclass(frozen=True)
class BandMoments:
    """Mean and variance of a Welch band power under H0 (module docstring).

    Attributes
    ----------
    mean : float
        ``mu = E P`` [unit^2].
    var : float
        ``V = Var P`` [unit^4] for the method.
    dof : float
        ``2 mu^2 / V``.
    """

    mean: float
    var: float
    dof: float


def _analytic_at(f_ana, psd_ana, fq: np.ndarray) -> np.ndarray:
    inside = (fq >= f_ana[0] * (1 - 1e-12)) & (fq <= f_ana[-1] * (1 + 1e-12))
    out = np.zeros(fq.shape)
    if np.any(inside):
        out[inside] = interp_loglog(f_ana, psd_ana, np.clip(fq[inside], f_ana[0], f_ana[-1]))
    return out


def band_moments(settings: WelchSettings, n_samples: int, band, f_ana, psd_ana, *, method: str = "gaussian",
                 line_spacing_hz: float | None = None, line_band_hz=None) -> BandMoments:
    """Mean and variance of a Welch estimate's band power if the true spectrum were ``psd_ana``.

    Parameters
    ----------
    settings : WelchSettings
        The estimate's settings.
    n_samples : int
        Samples analysed (after the discard).
    band : Band or tuple of float
        The band (its realised bins are used).
    f_ana : ndarray, shape (m,)
        Analytic grid [Hz], increasing, > 0.
    psd_ana : ndarray, shape (m,)
        Analytic one-sided PSD [unit^2/Hz], >= 0.
    method : {"gaussian", "random_phase"}
        Synthesis method of the signal.
    line_spacing_hz : float or None
        Spacing of the synthesis lines ``df_L`` [Hz] (required for random phase;
        for Gaussian, None uses the continuous-spectrum formula).
    line_band_hz : tuple of float or None
        Frequency band of the synthesis lines [Hz] (lines outside are zero), or None.

    Returns
    -------
    BandMoments
    """
    _check_method(method)
    fa, Sa = _check_analytic(f_ana, psd_ana)
    K = n_segments(settings, n_samples)
    if K < 1:
        raise ModelInputError("n_samples", n_samples, f"at least one segment of {settings.nperseg} samples")
    j0, j1, _, _ = band_bins(settings, band)
    return _moments(settings, int(n_samples), K, j0, j1, fa, Sa, method, line_spacing_hz, line_band_hz)


class _LineValues:
    """``u_k = S(k df_L) df_L`` of one analytic PSD, evaluated once for all bands of a channel.

    :func:`_analytic_at` is pointwise and ``k df_L`` is the same float in every
    band's kernel, so slicing one evaluation gives the per-band values bit for bit;
    evaluating per band cost ~0.35 s of the 82-channel comparison of a 60 s log.
    """

    def __init__(self, fa, Sa, dfl: float):
        self.fa, self.Sa, self.dfl = fa, Sa, dfl
        self.k0, self.u = 0, np.zeros(0)

    def at(self, f: np.ndarray) -> np.ndarray:
        """``u`` at lines ``f = k df_L``, ``k = k0, k0 + 1, ...`` (shape of ``f``)."""
        if f.size == 0:
            return np.zeros(0)
        k0 = int(round(f[0] / self.dfl))
        k1 = k0 + f.size - 1
        if k0 < self.k0 or k1 >= self.k0 + self.u.size:
            lo = k0 if self.u.size == 0 else min(k0, self.k0)
            hi = k1 if self.u.size == 0 else max(k1, self.k0 + self.u.size - 1)
            self.k0 = lo
            self.u = _analytic_at(self.fa, self.Sa, np.arange(lo, hi + 1) * self.dfl) * self.dfl
        return self.u[k0 - self.k0:k1 - self.k0 + 1]

    def prepare(self, k_lo: int, k_hi: int) -> None:
        """Evaluate the lines ``k_lo..k_hi`` at once (the union of a channel's bands)."""
        k_lo = max(1, k_lo)
        if k_hi >= k_lo:
            self.at(np.arange(k_lo, k_hi + 1) * self.dfl)


def _moments(settings, n_samples, K, j0, j1, fa, Sa, method, line_spacing_hz, line_band_hz,
             lines: _LineValues | None = None) -> BandMoments:
    fmin, fmax = _line_band(line_band_hz, fa)
    if line_spacing_hz is None:
        if method == "random_phase":
            raise ModelInputError("line_spacing_hz", None, "the synthesis line spacing (the log's 'line_spacing_hz' "
                                                           "metadata) for method='random_phase'")
        dfl = continuum_spacing(settings, K)
    else:
        dfl = _positive("line_spacing_hz", line_spacing_hz)
    if _line_kernel_size(settings, j0, j1, dfl) > EXACT_BUDGET:
        return _lag_moments(settings, K, j0, j1, fa, Sa, method, None if line_spacing_hz is None else dfl,
                            fmin, fmax)
    kern = _line_kernel(settings, K, j0, j1, dfl, fmin, fmax)
    u = lines.at(kern.f) if lines is not None and lines.dfl == dfl else _analytic_at(fa, Sa, kern.f) * dfl
    mu = float(np.dot(u, kern.mean_w))
    Lb = kern.Q.shape[1] - 1
    U = sliding_window_view(np.concatenate([u, np.zeros(Lb)]), Lb + 1)  # U[k, d] = u_{k+d}
    var = 2 * float(np.einsum("kd,kd->k", kern.Q[:, 1:], U[:, 1:]) @ u) if Lb else 0.0
    if method == "gaussian":
        var += float(np.dot(u**2, kern.Q[:, 0]))
    dof = 2 * mu**2 / var if var > 0 else math.inf
    return BandMoments(mean=mu, var=var, dof=dof)


def _line_kernel_size(settings, j0, j1, dfl) -> float:
    """Entries of the banded line kernel (lines x partners) for bins j0..j1 at line spacing dfl."""
    lpb = settings.df / dfl
    return (j1 - j0 + 2 * LEAK_BINS + 3) * lpb * ((2 * LEAK_BINS + 2) * lpb + 2)


def _cubic_cost(settings, K, j0, j1, dfl) -> float:
    """Cost of the exact third cumulant of bins j0..j1 (lag form): K L nb^2 + (2K - 1)^2 nb^3."""
    nb = j1 - j0 + 1
    L = (nb + 2 * LEAK_BINS + 3) * settings.df / dfl
    return K * L * nb**2 + (2 * K - 1) ** 2 * nb**3


@dataclass(frozen=True, eq=False)
class _CubicKernel:
    Wh: np.ndarray      # (nb, L) conj(W_kj), the window values of the lines of _line_kernel in the band's bins
    W: np.ndarray       # (L, nb) W_kj
    ph: np.ndarray      # (K, L) c e^{i w_k m step / fs}, segment lag m = 0 .. K-1
    i1: np.ndarray      # (R,) indices m + K - 1 of one lag triple (m1, m2, m3 = -m1-m2) per symmetry class ...
    i2: np.ndarray
    i3c: np.ndarray     # ... the index of -m3 = m1 + m2 ...
    n: np.ndarray       # (R,) ... and the number of segment triples with the lags of that class


@_bytes_lru(_CACHE_BYTES // 2)
def _cubic_kernel(settings: WelchSettings, K: int, j_lo: int, j_hi: int, df_lines: float,
                  f_min: float, f_max: float) -> _CubicKernel:
    """Lag-form pieces of tr(H^3), H the (segment, bin) Gram matrix of the band's lines (module docstring).

    ``Re tr(C(m1) C(m2) C(m3))``, ``m1 + m2 + m3 = 0``, and the count ``K - span`` of
    segment triples with those lags are unchanged by a cyclic shift of the lags and by
    ``(m1, m2, m3) -> (-m3, -m2, -m1)`` (``C(-m) = C(m)^H``), so one triple of each
    such class of up to six is kept, its count multiplied by the class's size.
    """
    N, fs, step = settings.nperseg, float(settings.fs), settings.step
    J = LEAK_BINS
    E = N * float(np.sum(settings.window_array() ** 2))
    f = _line_kernel(settings, K, j_lo, j_hi, df_lines, f_min, f_max).f
    r = f / settings.df
    jj = np.arange(j_lo, j_hi + 1)
    lo = np.ceil(r - J - 1)[:, None]  # the support of _line_kernel: the 2J + 2 bins around each line
    W = np.where((jj[None, :] >= lo) & (jj[None, :] < lo + 2 * J + 2),
                 window_response(settings.window, N, jj[None, :] - r[:, None]), 0.0).astype(complex)
    ph = (2 / (E * K)) * np.exp(2j * np.pi * np.outer(np.arange(K) * step / fs, f))
    m1, m2 = np.meshgrid(np.arange(1 - K, K), np.arange(1 - K, K), indexing="ij")
    m1, m2 = m1.ravel(), m2.ravel()
    m3 = -(m1 + m2)
    span = np.maximum(np.maximum(0, m1), m1 + m2) - np.minimum(np.minimum(0, m1), m1 + m2)
    ok = (np.abs(m3) < K) & (span < K)
    t = np.stack([m1[ok], m2[ok], m3[ok]], axis=1) + (K - 1)          # (P, 3) indices m + K - 1
    base = 2 * K - 1
    code = lambda a: (a[:, 0] * base + a[:, 1]) * base + a[:, 2]    # noqa: E731
    rev = 2 * (K - 1) - t[:, ::-1]                                    # (-m3, -m2, -m1)
    images = [np.roll(x, s_, axis=1) for x in (t, rev) for s_ in range(3)]
    key = np.min(np.stack([code(x) for x in images]), axis=0)
    rep, first, count = np.unique(key, return_index=True, return_counts=True)
    tr_ = t[first]
    nrep = ((K - span[ok][first]) * count).astype(float)
    out = (np.ascontiguousarray(np.conj(W).T), W, ph, tr_[:, 0].copy(), tr_[:, 1].copy(),
           (2 * (K - 1) - tr_[:, 2]).copy(), nrep)
    for arr in out:
        arr.setflags(write=False)
    return _CubicKernel(*out)


def _serial_matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` for stacks of small matrices, the inner dimension cut so that every BLAS call stays serial.

    Each slice ``(m, k) @ (k, n)`` is done in chunks of ``k`` with ``m n k_c <= _SERIAL_MNK`` (summed
    in chunk order), so the product never wakes BLAS's thread pool (:data:`_SERIAL_MNK`).
    """
    m, k, n = a.shape[-2], a.shape[-1], b.shape[-1]
    kc = max(1, _SERIAL_MNK // max(1, m * n))
    if k <= kc:
        return np.matmul(a, b)
    out = np.matmul(a[..., :, :kc], b[..., :kc, :])
    for c in range(kc, k, kc):
        out += np.matmul(a[..., :, c:c + kc], b[..., c:c + kc, :])
    return out


def _kappa3(settings, K, j0, j1, dfl, fmin, fmax, u: np.ndarray) -> tuple[float, float]:
    """Exact third cumulants of a band power, (Gaussian ``2 tr(A_f^3)``, random phase ``2 tr(A^3)``) [unit^6].

    ``A_f = Lam^(1/2) M Lam^(1/2)``, ``Lam = diag(u/2)``, ``A`` is ``A_f`` without its diagonal;
    ``tr(A_f^3) = tr(H^3)`` with the block-Toeplitz ``H_{ss'} = C(s' - s)``,
    ``C(m) = c sum_k lam_k e^{i w_k m step/fs} conj(W_kj) W_kj'`` (module docstring).
    Every product is a stack of small matrices (``nb x L`` by ``L x nb``, ``nb x nb`` by ``nb x nb``)
    cut so that each BLAS call is serial (:func:`_serial_matmul`): no thread pool woken on a loaded machine.
    """
    ck = _cubic_kernel(settings, K, j0, j1, dfl, fmin, fmax)
    lk = _line_kernel(settings, K, j0, j1, dfl, fmin, fmax)
    lam = u / 2
    Cp = _serial_matmul(ck.Wh[None, :, :] * (ck.ph * lam[None, :])[:, None, :], ck.W)   # C(m), m = 0 .. K-1
    C = np.concatenate([np.conj(np.transpose(Cp[:0:-1], (0, 2, 1))), Cp])  # C(-m) = C(m)^H; index m + K - 1
    X = _serial_matmul(C[ck.i1], C[ck.i2])
    # Re tr(X C(m3)) = Re sum_ij X_ij conj(C(-m3))_ij (C(m)^T = conj(C(-m))): a real dot product per triple
    Z = C[ck.i3c]
    t3 = float(np.dot(ck.n, np.einsum("pq,pq->p", X.view(float).reshape(X.shape[0], -1),
                                      Z.view(float).reshape(Z.shape[0], -1), optimize=False)))
    d = u * lk.mean_w                                                     # A_kk = u_k B_k
    Lb = lk.Q.shape[1] - 1
    # sum_k d_k (A_f^2)_kk = sum_kl d_k u_k u_l Q_kl, Q symmetric with the band Q[k, |l - k|]
    ds2 = float(np.dot(d * u, u * lk.Q[:, 0]))
    if Lb:
        U = sliding_window_view(np.concatenate([u, np.zeros(Lb)]), Lb + 1)[:, 1:]   # u_{k+d}
        Dd = sliding_window_view(np.concatenate([d, np.zeros(Lb)]), Lb + 1)[:, 1:]  # d_{k+d}
        ds2 += float(np.einsum("kd,kd,k->", lk.Q[:, 1:], U * (Dd + d[:, None]), u, optimize=False))
    return 2 * t3, 2 * (t3 - 3 * ds2 + 2 * float(np.sum(d**3)))


def _skews(settings, n, K, spans, fa, Sa, dfl, line_band_hz, moms, lines) -> np.ndarray:
    """Skewness of each span's random-phase band power.

    Exact (``kappa_3 / V^1.5``) where the dense cost is within :data:`KAPPA3_BUDGET`
    and the banded line kernel applies; a wider span takes ``skew sqrt(nu)`` of the
    channel's widest exact span (``skew sqrt(nu)`` is constant for a chi-square and
    grows by 5 % from 6 to 15 bins on smooth spectra: module docstring); with no
    exact span, the matched chi-square's ``+sqrt(8/nu)``.
    """
    fmin, fmax = _line_band(line_band_hz, fa)
    g = np.full(len(spans), np.nan)
    ref, ref_bins = None, -1
    for i, (sp, m) in enumerate(zip(spans, moms)):
        j0, j1 = sp[0], sp[1]
        if not (m.var > 0) or _line_kernel_size(settings, j0, j1, dfl) > EXACT_BUDGET \
                or _cubic_cost(settings, K, j0, j1, dfl) > KAPPA3_BUDGET:
            continue
        f = _line_kernel(settings, K, j0, j1, dfl, fmin, fmax).f
        u = lines.at(f) if lines.dfl == dfl else _analytic_at(fa, Sa, f) * dfl
        g[i] = _kappa3(settings, K, j0, j1, dfl, fmin, fmax, u)[1] / m.var**1.5
        if j1 - j0 + 1 > ref_bins:
            ref, ref_bins = g[i] * math.sqrt(m.dof), j1 - j0 + 1
    for i, m in enumerate(moms):
        if np.isnan(g[i]):
            g[i] = (ref if ref is not None else math.sqrt(8.0)) / math.sqrt(m.dof) if m.var > 0 else 0.0
    return g


def _pearson3_z(skew: np.ndarray, p: float) -> np.ndarray:
    """``p`` quantile of the standardised Pearson III (shifted, scaled chi-square) of the given skew."""
    g = np.asarray(skew, dtype=float)
    out = np.full(g.shape, st.norm.ppf(p))
    big = np.abs(g) >= _SKEW_NORMAL
    if np.any(big):
        nu = 8 / g[big] ** 2
        pp = np.where(g[big] > 0, p, 1 - p)
        out[big] = np.sign(g[big]) * (st.chi2.ppf(pp, nu) - nu) / np.sqrt(2 * nu)
    return out


@_bytes_lru(_CACHE_BYTES // 2)
def _lag_geometry(settings: WelchSettings, j_lo: int, j_hi: int, P: int, f_min: float, f_max: float):
    """Quadrature nodes f_i = i fs/(P step) around bins j_lo..j_hi, their window values and fold indices."""
    N, fs, step = settings.nperseg, float(settings.fs), settings.step
    df = fs / N
    J = LEAK_BINS
    ns = 2 * J + 2
    h = fs / (P * step)
    lo = max(f_min, (j_lo - J - 1) * df, h)
    hi = min(f_max, (j_hi + J + 1) * df, fs / 2)
    i = np.arange(math.ceil(lo / h * (1 - 1e-12)), math.floor(hi / h * (1 + 1e-12)) + 1)
    f = i * h
    r = f / df
    jj = np.ceil(r - J - 1).astype(np.int64)[:, None] + np.arange(ns)[None, :]
    ok = (jj >= j_lo) & (jj <= j_hi)
    W = np.where(ok, window_response(settings.window, N, jj - r[:, None]), 0.0)
    nb = j_hi - j_lo + 1
    ja = np.clip(jj - j_lo, 0, nb - 1)
    # flat fold index of the pair (j, j') = (slot a, slot b) of node i:
    # ((j - j_lo) (2 ns - 1) + (b - a + ns - 1)) P + (i mod P)
    a = np.arange(ns)
    dj = (a[None, :] - a[:, None]) + ns - 1
    idx = ((ja[:, :, None] * (2 * ns - 1) + dj[None, :, :]) * P + (i % P)[:, None, None])
    E = N * float(np.sum(settings.window_array() ** 2))
    B = np.sum(np.abs(W) ** 2, axis=1) / E
    for arr in (f, W, idx, B):
        arr.setflags(write=False)
    return f, h, W, idx.ravel(), B, nb * (2 * ns - 1)


def _band_kernel_at(settings, j_lo, j_hi, fq):
    """B(f) = sum_{j in band} |W(j - f/df)|^2 / (N sum w^2) at frequencies fq (within LEAK_BINS + 1 bins)."""
    N = settings.nperseg
    J = LEAK_BINS
    r = fq / settings.df
    jj = np.ceil(r - J - 1).astype(np.int64)[:, None] + np.arange(2 * J + 2)[None, :]
    ok = (jj >= j_lo) & (jj <= j_hi)
    W2 = np.where(ok, np.abs(window_response(settings.window, N, jj - r[:, None])) ** 2, 0.0)
    return np.sum(W2, axis=1) / (N * float(np.sum(settings.window_array() ** 2)))


def _lag_moments(settings, K, j0, j1, fa, Sa, method, dfl, fmin, fmax) -> BandMoments:
    """Moments for records too long for the banded line kernel (module docstring, 'long records')."""
    N, step = settings.nperseg, settings.step
    E = N * float(np.sum(settings.window_array() ** 2))
    c = 2 / (E * K)
    P = _LAG_PERIOD
    while True:
        f, h, W, idx, B, npairs = _lag_geometry(settings, j0, j1, P, fmin, fmax)
        lam = _analytic_at(fa, Sa, f) * h / 2
        g = (lam[:, None, None] * W[:, :, None] * np.conj(W[:, None, :])).ravel()
        F = (np.bincount(idx, weights=g.real, minlength=npairs * P)
             + 1j * np.bincount(idx, weights=g.imag, minlength=npairs * P)).reshape(npairs, P)
        v = np.sum(np.abs(np.fft.fft(F, axis=1)) ** 2, axis=0)  # sum_{j,j'} |C_m(j, j')|^2, m = 0 .. P-1 (mod P)
        M = min(K - 1, P // 2 - math.ceil(N / step) - 1)
        m = np.arange(1, M + 1)
        total = K * v[0] + 2 * float(np.sum((K - m) * v[1:M + 1]))
        if M == K - 1 or (K - M) * v[M] <= 1e-7 * total or P >= _LAG_PERIOD_MAX:
            break
        P *= 2
    var_g = c**2 * total
    if dfl is None:  # continuous Gaussian spectrum
        mu = float(np.sum(lam * 2 * B))
        var = var_g
    else:
        k = np.arange(max(1, math.ceil(max(fmin, f[0]) / dfl)), math.floor(min(fmax, f[-1]) / dfl) + 1)
        fl = k * dfl
        e = _analytic_at(fa, Sa, fl) * dfl * _band_kernel_at(settings, j0, j1, fl)
        mu = float(np.sum(e))
        var = var_g if method == "gaussian" else var_g - float(np.dot(e, e))
    dof = 2 * mu**2 / var if var > 0 else math.inf
    return BandMoments(mean=mu, var=var, dof=dof)


# --------------------------------------------------------------------------- helpers
def continuum_spacing(settings: WelchSettings, K: int) -> float:
    """Spacing of the quadrature lines that stand for a continuous Gaussian spectrum [Hz].

    ``fs / (1.25 ((K - 1) step + N))``: finer than the reciprocal of the analysed
    span. The Gaussian variance of a line sum does not depend on the spacing
    once it is below that (``|D|^2`` is a trigonometric polynomial of degree
    ``K - 1`` in ``step df_L / fs`` and its Riemann sums are then exact): a
    Gaussian line sum at this spacing has the moments of the continuous process.

    Parameters
    ----------
    settings : WelchSettings
        The estimate's settings.
    K : int
        Number of segments.

    Returns
    -------
    float
    """
    span = (int(K) - 1) * settings.step + settings.nperseg
    return float(settings.fs) / (1.25 * span)


def _check_method(method):
    if method not in METHODS:
        raise ModelInputError("method", method, "'gaussian' or 'random_phase' (the synthesis of the log)")
    return method


def _positive(field, value) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)) \
            or not (math.isfinite(float(value)) and float(value) > 0):
        raise ModelInputError(field, value, "a finite number > 0")
    return float(value)


def _check_analytic(f_ana, psd_ana):
    fa = np.asarray(f_ana, dtype=float)
    Sa = np.asarray(psd_ana, dtype=float)
    if fa.ndim != 1 or Sa.shape != fa.shape or fa.size < 2:
        raise ModelInputError("psd_ana", f"shapes {fa.shape}, {Sa.shape}", "f_ana and psd_ana 1-D, same length >= 2")
    if not (np.all(np.isfinite(fa)) and fa[0] > 0 and np.all(np.diff(fa) > 0)):
        raise ModelInputError("f_ana", "grid", "finite, strictly increasing frequencies > 0 [Hz]")
    if not np.all(np.isfinite(Sa)) or np.any(Sa < 0):
        raise ModelInputError("psd_ana", "values", "finite values >= 0")
    return fa, Sa


def _line_band(line_band_hz, fa):
    lo, hi = float(fa[0]), float(fa[-1])
    if line_band_hz is not None:
        try:
            a, b = (float(v) for v in line_band_hz)
        except (TypeError, ValueError):
            raise ModelInputError("line_band_hz", line_band_hz, "a pair (f_min, f_max) in Hz") from None
        if not (0 <= a < b):
            raise ModelInputError("line_band_hz", line_band_hz, "0 <= f_min < f_max [Hz]")
        lo, hi = max(lo, a), min(hi, b)
    return lo, hi


def _as_bands(bands, f_range=None) -> list[Band]:
    if isinstance(bands, str):
        if bands != "third_octave":
            raise ModelInputError("bands", bands, "'third_octave' or a sequence of Band / (f1, f2)")
        if f_range is None:
            raise ModelInputError("f_range", None, "a range for the 1/3-octave bands")
        out = third_octave_bands(*f_range)
    else:
        try:
            out = [as_band(b) for b in bands]
        except TypeError:
            raise ModelInputError("bands", bands, "'third_octave' or a sequence of Band / (f1, f2)") from None
    if not out:
        raise ModelInputError("bands", bands, "at least one band")
    return out


def _alpha(confidence) -> float:
    if not (isinstance(confidence, (int, float, np.floating)) and 0 < float(confidence) < 1):
        raise ModelInputError("confidence", confidence, "a level strictly between 0 and 1")
    return 1 - float(confidence)


def analysis_frequencies(settings: WelchSettings, f_range, *, line_spacing_hz: float | None = None,
                         line_band_hz=None) -> np.ndarray:
    """Frequencies at which :func:`compare_channel` wants the analytic PSD.

    The realised span of ``f_range`` widened by ``LEAK_BINS + 1`` bins each side
    (clipped to ``(0, fs/2]`` and to ``line_band_hz``): the synthesis lines
    ``k df_L`` in it if ``line_spacing_hz`` is given, else a grid of 16 points
    per bin, plus the realised band edges of every bin (so band integrals need
    no interpolation at their ends).

    Parameters
    ----------
    settings : WelchSettings
        The estimate's settings.
    f_range : tuple of float
        Compared range [Hz].
    line_spacing_hz : float or None
        Synthesis line spacing [Hz].
    line_band_hz : tuple of float or None
        Synthesis band [Hz].

    Returns
    -------
    ndarray, shape (m,)
        Increasing frequencies [Hz], > 0.
    """
    j0, j1, _, _ = band_bins(settings, tuple(f_range))
    df = settings.df
    lo = max((j0 - LEAK_BINS - 1) * df, df / _SUB)
    hi = min((j1 + LEAK_BINS + 1) * df, settings.fs / 2)
    if line_band_hz is not None:
        a, b = _line_band(line_band_hz, np.array([lo, hi]))
        lo, hi = max(lo, a), min(hi, b)
    edges = (np.arange(j0, j1 + 2) - 0.5) * df
    if line_spacing_hz is not None:
        dfl = _positive("line_spacing_hz", line_spacing_hz)
        k = np.arange(max(1, math.ceil(lo / dfl)), math.floor(hi / dfl) + 1)
        grid = k * dfl
    else:
        grid = np.arange(math.ceil(lo / df * _SUB), math.floor(hi / df * _SUB) + 1) * (df / _SUB)
    g = np.unique(np.concatenate([grid, edges, [lo, hi]]))
    g = g[(g > 0) & (g >= lo * (1 - 1e-12)) & (g <= hi * (1 + 1e-12))]
    # drop near-duplicates (a line on a bin edge)
    keep = np.concatenate([[True], np.diff(g) > 1e-9 * g[1:]])
    return g[keep]


def min_pass_rate_for(n_bands: int, confidence: float = 0.99, false_alarm: float = 1e-3) -> float:
    """Smallest pass-rate threshold a correct channel misses with probability <= ``false_alarm``.

    With ``n_bands`` independent band tests at ``confidence``, the number of
    false failures is Binomial(n, 1 - confidence); the threshold is
    ``1 - m / n`` with ``m`` its ``1 - false_alarm`` quantile. (Bands of one
    channel are nearly independent — they share only a few edge lines — and
    requiring every band of every channel to pass at 99 % fails a correct
    82-channel, 18-band log almost surely: ``1 - 0.99^1476``.)

    Parameters
    ----------
    n_bands : int
        Number of bands tested, >= 1.
    confidence : float
        Per-band confidence.
    false_alarm : float
        Accepted probability that a correct channel fails, in (0, 1).

    Returns
    -------
    float
        Threshold for ``min_pass_rate``.
    """
    a = _alpha(confidence)
    if not (0 < false_alarm < 1):
        raise ModelInputError("false_alarm", false_alarm, "a probability in (0, 1)")
    if isinstance(n_bands, bool) or not isinstance(n_bands, (int, np.integer)) or n_bands < 1:
        raise ModelInputError("n_bands", n_bands, "an integer >= 1")
    m = int(st.binom.ppf(1 - false_alarm, int(n_bands), a))
    return 1 - m / int(n_bands)


def _digest(a: np.ndarray) -> str:
    return hashlib.blake2b(np.ascontiguousarray(a, dtype=float).tobytes(), digest_size=16).hexdigest()


_STATS_CACHE: OrderedDict = OrderedDict()
_STATS_CACHE_SIZE = 256


def _span_power(fa, Sa, f1: float, f2: float) -> float:
    """:func:`integrate_loglog` over ``[f1, f2]`` on the few grid points around the span (same value, bit for bit).

    The slice keeps the point at or below ``f1`` and the one past the point at or
    below ``f2``, so the edge interpolation brackets and the inner points are those
    of the whole grid; what is saved is re-validating and masking the whole
    analytic grid for each of a channel's ~20 spans (0.3 s of a 60 s log's comparison).
    """
    i0 = max(int(np.searchsorted(fa, f1, side="right")) - 1, 0)
    i1 = min(int(np.searchsorted(fa, f2, side="right")) + 1, fa.size)
    return integrate_loglog(fa[i0:i1], Sa[i0:i1], f1, f2)


def _span_powers(fa, Sa, spans) -> np.ndarray:
    """:func:`_span_power` of every span (``sp[2], sp[3]`` the limits), in one vectorised pass.

    The same element-wise arithmetic on the concatenated segments of all spans
    and one ``np.sum`` per span's slice, so each value equals
    :func:`integrate_loglog` bit for bit; one pass instead of ~20 calls of ~30
    small numpy operations each per channel (about 0.2 s of a 60 s log's comparison).
    The grid points around the spans are validated as ``integrate_loglog`` does.
    """
    fa = np.asarray(fa, dtype=float)
    Sa = np.asarray(Sa, dtype=float)
    f1 = np.array([float(sp[2]) for sp in spans])
    f2 = np.array([float(sp[3]) for sp in spans])
    if fa.ndim != 1 or Sa.shape != fa.shape or fa.size < 2 or f1.size == 0:
        return np.array([_span_power(fa, Sa, sp[2], sp[3]) for sp in spans])
    i0 = np.maximum(np.searchsorted(fa, f1, side="right") - 1, 0)
    i1 = np.minimum(np.searchsorted(fa, f2, side="right") + 1, fa.size)
    used = np.zeros(fa.size, dtype=bool)
    for a_, b_ in zip(i0.tolist(), i1.tolist()):
        used[a_:b_] = True
    fu, Su = fa[used], Sa[used]
    ok = (np.all(np.isfinite(fu)) and np.all(np.isfinite(Su)) and fu[0] > 0 and np.all(np.diff(fu) > 0)
          and not np.any(Su < 0) and np.all(np.minimum(i1 - i0, 2) == 2)
          and np.all((fa[i0] * (1 - 1e-12) <= f1) & (f1 < f2) & (f2 <= fa[i1 - 1] * (1 + 1e-12))))
    if not ok:  # let the scalar path raise its error for the first bad span
        return np.array([_span_power(fa, Sa, sp[2], sp[3]) for sp in spans])
    lo, hi = np.maximum(f1, fa[i0]), np.minimum(f2, fa[i1 - 1])
    edges = interp_loglog(fa, Sa, np.stack([lo, hi], axis=1))  # (n, 2), element-wise as per span
    a_in = np.searchsorted(fa, lo, side="right")  # inner points: lo < f < hi
    b_in = np.searchsorted(fa, hi, side="left")
    xs, ys, starts = [], [], []
    n0 = 0
    for k in range(f1.size):
        xs += [lo[k:k + 1], fa[a_in[k]:b_in[k]], hi[k:k + 1]]
        ys += [edges[k, :1], Sa[a_in[k]:b_in[k]], edges[k, 1:]]
        starts.append(n0)
        n0 += b_in[k] - a_in[k] + 2
    x, y = np.concatenate(xs), np.concatenate(ys)
    with np.errstate(all="ignore"):  # the segments joining two spans are computed and dropped
        seg = _powerlaw_segments(x, y)
    return np.array([float(np.sum(seg[st0:st0 + (b_in[k] - a_in[k] + 1)])) for k, st0 in enumerate(starts)])


def acceptance_limits(settings: WelchSettings, n_samples: int, spans, f_ana, psd_ana, *, method: str = "gaussian",
                      line_spacing_hz: float | None = None, line_band_hz=None, confidence: float = 0.99,
                      tail: str = "pearson3"):
    """Acceptance region of ``P / P_ana`` per span under H0 (what :func:`compare_channel` tests against).

    Parameters
    ----------
    settings : WelchSettings
        The estimate's settings.
    n_samples : int
        Samples analysed (after the discard).
    spans : sequence of tuple
        :func:`verify.bands.band_bins` of each band.
    f_ana, psd_ana : ndarray, shape (m,)
        Analytic PSD [Hz], [unit^2/Hz].
    method, line_spacing_hz, line_band_hz
        As :func:`compare_channel`.
    confidence : float
        Two-sided level.
    tail : {"pearson3", "chi2"}
        Shape of the band power's distribution (module docstring, 'Coverage').

    Returns
    -------
    pana, lo, hi, nu, b : ndarray, shape (len(spans),)
        Analytic span powers [unit^2], the limits of the ratio, dof, expected ratio.
    """
    fa, Sa = _check_analytic(f_ana, psd_ana)
    K = n_segments(settings, n_samples)
    return _span_stats(settings, int(n_samples), K, tuple(tuple(sp) for sp in spans), fa, Sa, _check_method(method),
                       line_spacing_hz, line_band_hz, _alpha(confidence), tail)


def _span_stats(settings, n, K, spans, fa, Sa, method, line_spacing_hz, line_band_hz, alpha, tail="pearson3"):
    """(P_ana, lower and upper acceptance limits of P/P_ana, nu, b) per span; memoised on the inputs' content."""
    if tail not in TAILS:
        raise ModelInputError("tail", tail, "'pearson3' or 'chi2'")
    key = (settings, int(n), int(K), spans, method, line_spacing_hz,
           None if line_band_hz is None else tuple(float(v) for v in line_band_hz), float(alpha),
           _digest(fa), _digest(Sa), tail)
    hit = _STATS_CACHE.get(key)
    if hit is not None:
        _STATS_CACHE.move_to_end(key)
        return hit
    pana = _span_powers(fa, Sa, spans)
    dfl = continuum_spacing(settings, K) if line_spacing_hz is None else float(line_spacing_hz)
    lines = _LineValues(fa, Sa, dfl)
    reach = (LEAK_BINS + 2) * settings.df  # the widest a band's kernel reaches past its bins
    lines.prepare(math.floor((min(sp[2] for sp in spans) - reach) / dfl),
                  math.ceil((max(sp[3] for sp in spans) + reach) / dfl))
    moms = [_moments(settings, n, K, sp[0], sp[1], fa, Sa, method, line_spacing_hz, line_band_hz, lines)
            for sp in spans]
    nu = np.array([m.dof for m in moms])
    bias = np.array([m.mean / p if p > 0 else 1.0 for m, p in zip(moms, pana)])
    fin = np.isfinite(nu)
    lo_q, hi_q = bias.copy(), bias.copy()
    if method == "random_phase" and tail == "pearson3" and np.any(fin):
        # three cumulants: mean, V_rp and the exact kappa_3 (negative skew), Pearson III quantiles
        g = _skews(settings, n, K, spans, fa, Sa, dfl, line_band_hz, moms, lines)
        cv = np.sqrt(2 / nu[fin])                       # sqrt(V) / mu
        lo_q[fin] *= np.maximum(1 + cv * _pearson3_z(g[fin], alpha / 2), 0.0)
        hi_q[fin] *= 1 + cv * _pearson3_z(g[fin], 1 - alpha / 2)
        # bands of <= 5 bins: the exact fourth cumulant too, Johnson SU quantiles (verify.tails)
        fmin, fmax = _line_band(line_band_hz, fa)

        def lines_of(j0, j1):
            lk = _line_kernel(settings, K, j0, j1, dfl, fmin, fmax)
            u = lines.at(lk.f) if lines.dfl == dfl else _analytic_at(fa, Sa, lk.f) * dfl
            un = np.concatenate([u, np.zeros(lk.Q.shape[1])])
            up = np.stack([un[1 + j:1 + j + u.size] for j in range(lk.Q.shape[1] - 1)], axis=1)
            return lk.f, u, u[:, None] * up * lk.Q[:, 1:]  # |A_{k,k+d}|^2 = u_k u_{k+d} |M|^2 / 4

        p3 = lambda g, p: _pearson3_z(np.array([g]), p)[0]  # noqa: E731
        for i, (zl, zh) in _tails.few_bin_z(settings, K, [sp for k, sp in enumerate(spans) if fin[k]], alpha,
                                            lines_of, p3).items():
            i = int(np.flatnonzero(fin)[i])
            c = math.sqrt(2 / nu[i])
            lo_q[i], hi_q[i] = bias[i] * max(1 + c * zl, 0.0), bias[i] * (1 + c * zh)
    else:
        lo_q[fin] *= st.chi2.ppf(alpha / 2, nu[fin]) / nu[fin]
        hi_q[fin] *= st.chi2.ppf(1 - alpha / 2, nu[fin]) / nu[fin]
    out = (pana, lo_q, hi_q, nu, bias)
    for arr in out:
        arr.setflags(write=False)
    _STATS_CACHE[key] = out
    if len(_STATS_CACHE) > _STATS_CACHE_SIZE:
        _STATS_CACHE.popitem(last=False)
    return out


# --------------------------------------------------------------------------- Monte Carlo alternative
def _mc_ratio_quantiles(settings, n_samples, spans, pana, f_ana, psd_ana, *, method, df_lines, line_band, rng, n_mc,
                        alpha):
    """Quantiles of P / P_ana over n_mc synthetic logs with the same lines (module docstring)."""
    fs = float(settings.fs)
    L = int(round(fs / df_lines))
    if L < n_samples:
        raise ModelInputError("line_spacing_hz", df_lines, f"a synthesis period fs/df_L = {L} samples at least the "
                                                           f"record ({n_samples}) for the Monte Carlo")
    df = settings.df
    lo = max(min(s[2] for s in spans) - (LEAK_BINS + 1) * df, line_band[0], fs / L)
    hi = min(max(s[3] for s in spans) + (LEAK_BINS + 1) * df, line_band[1], fs / 2 * (1 - 1e-12))
    m = np.arange(max(1, math.ceil(lo * L / fs)), min(math.floor(hi * L / fs), (L - 1) // 2) + 1)
    u = _analytic_at(f_ana, psd_ana, m * fs / L) * (fs / L)
    s0 = dataclasses.replace(settings, discard_s=0.0)
    out = np.empty((n_mc, len(spans)))
    blk = max(1, min(64, (1 << 24) // L))
    for a in range(0, n_mc, blk):
        b = min(n_mc, a + blk)
        X = np.zeros((b - a, L // 2 + 1), dtype=complex)
        if method == "random_phase":
            ph = rng.uniform(0, 2 * np.pi, size=(b - a, m.size))
            X[:, m] = np.sqrt(2 * u) * np.exp(1j * ph) * (L / 2)
        else:
            z = rng.standard_normal((b - a, 2, m.size))
            X[:, m] = np.sqrt(u) * (z[:, 0] - 1j * z[:, 1]) * (L / 2)
        x = sfft.irfft(X, n=L, axis=-1)[:, :n_samples]
        P = welch(x, s0).psd
        for i, (j0, j1, _, _) in enumerate(spans):
            out[a:b, i] = np.sum(P[:, j0:j1 + 1], axis=1) * df / pana[i]
    q = np.quantile(out, [alpha / 2, 1 - alpha / 2], axis=0)
    mean, var = out.mean(axis=0), out.var(axis=0, ddof=1)
    return q[0], q[1], 2 * mean**2 / var


# --------------------------------------------------------------------------- comparison
def compare_channel(est: SpectralEstimate, f_ana, psd_ana, *, bands, confidence: float = 0.99,
                    method: str = "gaussian", rng=None, line_spacing_hz: float | None = None,
                    min_pass_rate: float = 1.0, f_range=None, channel: str = "", line_band_hz=None,
                    interval: str = "exact", n_mc: int = 2000, unresolved: str = "raise") -> ChannelComparison:
    """Compare one channel's Welch estimate with its analytic PSD, band by band.

    Parameters
    ----------
    est : SpectralEstimate
        Welch estimate of the logged channel (real, 1-D ``psd``).
    f_ana : array_like, shape (m,)
        Frequencies of the analytic PSD [Hz] (e.g. :func:`analysis_frequencies`).
    psd_ana : array_like, shape (m,)
        Analytic one-sided PSD [unit^2/Hz].
    bands : sequence of Band or (f1, f2), or "third_octave"
        Bands to compare (``"third_octave"``: :func:`verify.bands.third_octave_bands` of ``f_range``).
    confidence : float
        Two-sided confidence of every interval (default 0.99).
    method : {"gaussian", "random_phase"}
        Synthesis method of the log: the intervals are for its scatter (module docstring).
    rng : numpy.random.Generator or int or None
        Random generator (or seed) for ``interval="montecarlo"``; unused otherwise.
    line_spacing_hz : float or None
        Synthesis line spacing ``df_L`` [Hz] (the log's ``line_spacing_hz``);
        required for ``random_phase``.
    min_pass_rate : float
        The channel passes when at least this fraction of bands pass (default 1.0:
        every band; see :func:`min_pass_rate_for` for a multiplicity-aware value).
    f_range : tuple of float or None
        Range of the RMS ratio and log-spectral distance [Hz]; None: from the
        lowest band edge to the highest.
    channel : str
        Channel name recorded in the result.
    line_band_hz : tuple of float or None
        Frequency band of the synthesis lines [Hz], or None.
    interval : {"exact", "montecarlo"}
        ``"exact"``: chi-square with the exact moments; ``"montecarlo"``: the
        quantiles over ``n_mc`` synthetic logs (needs ``line_spacing_hz`` and ``rng``).
    n_mc : int
        Monte-Carlo replicates (use >= 20 / (1 - confidence)).
    unresolved : {"raise", "skip"}
        A band that holds no Welch bin: raise (default; choose a longer
        ``nperseg``), or leave it out of the comparison and list it in
        ``skipped_bands``.

    Returns
    -------
    ChannelComparison
    """
    a = _check_channel_inputs(est, method, confidence, interval, min_pass_rate)
    fa, Sa = _check_analytic(f_ana, psd_ana)
    if method == "random_phase" and line_spacing_hz is None:
        raise ModelInputError("line_spacing_hz", None, "the synthesis line spacing (the log's 'line_spacing_hz' "
                                                       "metadata) for method='random_phase'")
    blist = _as_bands(bands, f_range)
    if f_range is None:
        f_range = (min(b.f1 for b in blist), max(b.f2 for b in blist))
    s, n = est.settings, est.n_samples
    if unresolved not in ("raise", "skip"):
        raise ModelInputError("unresolved", unresolved, "'raise' or 'skip'")
    blist, skipped = _resolved_bands(blist, s.df, unresolved)
    # the bands, then the whole range (for the RMS ratio and its interval)
    whole = Band(fc=math.sqrt(f_range[0] * f_range[1]), f1=float(f_range[0]), f2=float(f_range[1]))
    spans = tuple(band_bins(s, b) for b in [*blist, whole])
    pana, lo_q, hi_q, nu, bias = _span_intervals(s, n, est.n_segments, spans, fa, Sa, method=method, alpha=a,
                                                 line_spacing_hz=line_spacing_hz, line_band_hz=line_band_hz,
                                                 interval=interval, rng=rng, n_mc=n_mc)
    *bcs, rng_ = _span_results(est, spans, [*blist, whole], pana, lo_q, hi_q, nu, bias)
    bcs = tuple(bcs)
    pass_rate = sum(b.passed for b in bcs) / len(bcs)
    return ChannelComparison(
        channel=str(channel), bands=bcs, pass_rate=pass_rate, rms_est=math.sqrt(rng_.power_est),
        rms_ana=math.sqrt(rng_.power_ana), rms_ratio=math.sqrt(rng_.ratio),
        rms_ratio_ci=(math.sqrt(rng_.ci_lo), math.sqrt(rng_.ci_hi)),
        log_spectral_distance_db=_log_spectral_distance(est, spans[-1], fa, Sa), passed=bool(
            pass_rate >= float(min_pass_rate) - 1e-12), method=method, confidence=float(confidence),
        f_range=(rng_.f_lo, rng_.f_hi), min_pass_rate=float(min_pass_rate), rms_passed=bool(rng_.passed),
        skipped_bands=tuple(skipped))


# --------------------------------------------------------------------------- the seams of compare_channel

def _check_channel_inputs(est, method: str, confidence, interval: str, min_pass_rate) -> float:
    """Refuse what :func:`compare_channel` cannot judge (naming the argument); returns alpha = 1 - confidence."""
    if not isinstance(est, SpectralEstimate) or np.iscomplexobj(est.psd) or est.psd.ndim != 1:
        raise ModelInputError("est", type(est).__name__, "a SpectralEstimate of one real signal")
    _check_method(method)
    a = _alpha(confidence)
    if interval not in INTERVALS:
        raise ModelInputError("interval", interval, "'exact' or 'montecarlo'")
    if not (isinstance(min_pass_rate, (int, float, np.floating)) and 0 <= float(min_pass_rate) <= 1):
        raise ModelInputError("min_pass_rate", min_pass_rate, "a fraction in [0, 1]")
    return a


def _resolved_bands(blist: list, df: float, unresolved: str) -> tuple[list, list]:
    """The bands that hold at least one Welch bin ``j df`` in ``[f1, f2)``, and those left out
    (``unresolved="skip"``; ``"raise"`` keeps every band and lets :func:`band_bins` refuse)."""
    if unresolved != "skip":
        return blist, []
    kept, skipped = [], []
    for b in blist:
        j_lo = math.ceil(b.f1 / df * (1 - 1e-12))
        j_hi = math.ceil(b.f2 / df * (1 - 1e-12)) - 1
        (kept if j_hi >= j_lo else skipped).append(b)
    if not kept:
        raise ModelInputError("bands", [b.label for b in blist], f"at least one band holding a Welch bin "
                                                                 f"(df = {df:.4g} Hz): use a longer nperseg")
    return kept, skipped


def _span_intervals(s: WelchSettings, n: int, K: int, spans, fa, Sa, *, method: str, alpha: float,
                    line_spacing_hz, line_band_hz, interval: str, rng, n_mc: int):
    """Per span: analytic power [unit^2], the ratio quantiles ``lo_q``, ``hi_q`` of the estimate over it
    (the interval of the ratio is ``ratio / hi_q .. ratio / lo_q``), dof and expected ratio (NaN for
    ``interval="montecarlo"``). Arrays of shape ``(len(spans),)``."""
    if interval == "montecarlo":
        if line_spacing_hz is None:
            raise ModelInputError("line_spacing_hz", None, "the synthesis line spacing for interval='montecarlo'")
        if rng is None:
            raise ModelInputError("rng", None, "a numpy.random.Generator or seed for interval='montecarlo'")
        gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
        pana = _span_powers(fa, Sa, spans)
        lo_q, hi_q, nu = _mc_ratio_quantiles(s, n, spans, pana, fa, Sa, method=method,
                                             df_lines=_positive("line_spacing_hz", line_spacing_hz),
                                             line_band=_line_band(line_band_hz, fa), rng=gen, n_mc=int(n_mc),
                                             alpha=alpha)
        return pana, lo_q, hi_q, nu, np.full(len(spans), np.nan)
    return _span_stats(s, n, K, spans, fa, Sa, method, line_spacing_hz, line_band_hz, alpha)


def _span_results(est: SpectralEstimate, spans, bands, pana, lo_q, hi_q, nu, bias) -> list[BandComparison]:
    """One :class:`BandComparison` per span: estimated power over its bins, ratio, interval, verdict."""
    df = est.settings.df
    pest = np.array([float(np.sum(est.psd[sp[0]:sp[1] + 1]) * df) for sp in spans])
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(pana > 0, pest / pana, np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        ci_lo = ratio / hi_q
        ci_hi = np.where(lo_q > 0, ratio / lo_q, np.inf)
    return [BandComparison(band=bands[i], power_est=float(pest[i]), power_ana=float(pana[i]), ratio=float(ratio[i]),
                           ci_lo=float(ci_lo[i]), ci_hi=float(ci_hi[i]), passed=bool(ci_lo[i] <= 1.0 <= ci_hi[i]),
                           dof=float(nu[i]), f_lo=flo, f_hi=fhi, n_bins=j1 - j0 + 1, expected_ratio=float(bias[i]))
            for i, (j0, j1, flo, fhi) in enumerate(spans)]


def _log_spectral_distance(est: SpectralEstimate, span, fa, Sa) -> float:
    """RMS over the span's bins of ``10 log10(psd / S_ana)`` [dB], bins where either is 0 left out
    (NaN when none is left)."""
    j0, j1 = span[0], span[1]
    S_bins = _analytic_at(fa, Sa, est.f[j0:j1 + 1])
    E_bins = est.psd[j0:j1 + 1]
    ok = (S_bins > 0) & (E_bins > 0)
    return float(np.sqrt(np.mean((10 * np.log10(E_bins[ok] / S_bins[ok])) ** 2))) if np.any(ok) else math.nan


def compare_log(signals: Mapping, fs: float, analytic, *, f_range=(1.0, 80.0), confidence: float = 0.99,
                method: str = "gaussian", settings: WelchSettings | None = None, bands="third_octave",
                mode: str = "fixed", line_spacing_hz: float | None = None, line_band_hz=None,
                min_pass_rate: float = 1.0, discard_s: float = 0.0, interval: str = "exact", rng=None,
                n_mc: int = 2000, unresolved: str = "raise") -> Comparison:
    """Compare every channel of a log with its analytic PSD.

    Parameters
    ----------
    signals : Mapping of str to ndarray
        Channel name -> samples, shape (n,), at ``fs`` (all channels the same length).
    fs : float
        Sampling rate [Hz].
    analytic : callable or Mapping
        ``analytic(channel, f) -> psd`` (evaluated at :func:`analysis_frequencies`),
        or a mapping channel -> ``(f, psd)`` pair or channel -> callable ``f -> psd``.
    f_range : tuple of float
        Compared range [Hz] (bands, RMS, log-spectral distance).
    confidence : float
        Confidence of every interval.
    method : {"gaussian", "random_phase"}
        Synthesis method of the log.
    settings : WelchSettings or None
        Welch settings; None: :func:`verify.welch.settings_for` ``(fs, f_range[0], n_samples=n, discard_s=discard_s)``.
    bands : "third_octave" or sequence of Band / (f1, f2)
        Bands.
    mode : str
        Label stored in the result (``"fixed"`` / ``"moving"``).
    line_spacing_hz : float or None
        Synthesis line spacing [Hz] (required for random phase).
    line_band_hz : tuple of float or None
        Synthesis band [Hz].
    min_pass_rate : float
        Per-channel pass-rate threshold.
    discard_s : float
        Leading transient to discard when ``settings`` is None [s].
    interval : {"exact", "montecarlo"}
        Interval model (:func:`compare_channel`).
    rng : numpy.random.Generator or int or None
        For ``interval="montecarlo"``.
    n_mc : int
        Monte-Carlo replicates.
    unresolved : {"raise", "skip"}
        Bands holding no Welch bin (:func:`compare_channel`).

    Returns
    -------
    Comparison
    """
    if not isinstance(signals, Mapping) or not signals:
        raise ModelInputError("signals", type(signals).__name__, "a non-empty mapping channel -> samples")
    lengths = {np.shape(x)[-1] if np.ndim(x) else 0 for x in signals.values()}
    if len(lengths) != 1:
        raise ModelInputError("signals", sorted(lengths), "channels of one common length")
    n = lengths.pop()
    if settings is None:
        settings = settings_for(fs, float(f_range[0]), n_samples=int(n), discard_s=discard_s)
    elif abs(float(settings.fs) - float(fs)) > 1e-9 * float(fs):
        raise ModelInputError("settings.fs", settings.fs, f"the log's sampling rate {fs}")
    blist = _as_bands(bands, f_range)
    fq = analysis_frequencies(settings, f_range, line_spacing_hz=line_spacing_hz, line_band_hz=line_band_hz)
    gen = rng if (rng is None or isinstance(rng, np.random.Generator)) else np.random.default_rng(rng)
    out = {}
    for ch, x in signals.items():
        est = welch(np.asarray(x, dtype=float), settings)
        fa, Sa = _analytic_for(analytic, ch, fq)
        out[ch] = compare_channel(est, fa, Sa, bands=blist, confidence=confidence, method=method, rng=gen,
                                  line_spacing_hz=line_spacing_hz, min_pass_rate=min_pass_rate, f_range=f_range,
                                  channel=ch, line_band_hz=line_band_hz, interval=interval, n_mc=n_mc,
                                  unresolved=unresolved)
    return Comparison(mode=str(mode), channels=out, confidence=float(confidence), method=method,
                      f_range=(float(f_range[0]), float(f_range[1])), passed=all(c.passed for c in out.values()),
                      settings=settings)


def _analytic_for(analytic, ch, fq):
    if isinstance(analytic, Mapping):
        if ch not in analytic:
            raise ModelInputError("analytic", ch, "an analytic PSD for every channel")
        item = analytic[ch]
        if callable(item):
            return fq, np.asarray(item(fq), dtype=float)
        try:
            f, S = item
        except (TypeError, ValueError):
            raise ModelInputError(f"analytic[{ch!r}]", type(item).__name__, "an (f, psd) pair or a callable") from None
        return np.asarray(f, dtype=float), np.asarray(S, dtype=float)
    if callable(analytic):
        return fq, np.asarray(analytic(ch, fq), dtype=float)
    raise ModelInputError("analytic", type(analytic).__name__, "a callable (channel, f) -> psd or a mapping")
