"""``moving`` logs against the moving-frame spectra: the analytic side and the deterministic lines.

A ``timesim --mode moving`` log is a periodically correlated process: the
random response to the irregularity, whose time-averaged PSD is the
moving-frame solution (:mod:`freqsolver.moving`), plus deterministic lines at
``p f_s`` (``f_s = v / l``) from the static wheel loads passing the sleepers.
The band comparison is made on the random part, with the same statistics as
``fixed`` mode, so the lines are handled first:

- each line ``p f_s`` below the compared range's top band edge is fitted to
  the log by Hann-weighted least squares (a cosine and a sine at the exact
  frequency, all lines jointly, with a mean and a trend; the weights keep the
  leakage of strong low-frequency motion out of the line, see :func:`fit_lines`)
  and **subtracted** from the signal before Welch; removing the
  projection of the random part onto those frequencies costs a fraction
  ``~1/(T B)`` of a band's power (< 0.2 % for 80 s and the 46 Hz band);
- the fitted amplitude is compared with the predicted one
  (:meth:`~freqsolver.moving_result.MovingResponse.lines`): under the
  hypothesis, ``|A_est|^2 / (sigma^2/2)`` is non-central chi-square with 2
  degrees of freedom and non-centrality ``|A|^2 / (sigma^2/2)``, with
  ``sigma^2 = 2 S(f) ENBW / T`` the variance of the complex amplitude estimate
  from the random background of PSD ``S`` around the line (ENBW = 1.5, Hann);
- when the log carries its irregularity channels, the amplitude that is checked
  comes from :func:`fit_line_with_inputs` instead: the line fitted jointly with
  the inputs near its frequency, so the random background they explain (all of
  it but a part in 10^4-10^5 on the baseline) is not noise, and ``S`` is the
  fit's own error at the line, estimated from probe lines beside it (with its degrees of freedom). The per-channel fit is kept beside it (``*_single``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from freqsolver import solve
from freqsolver.params import System

#: Weights of the line fit (see :func:`fit_lines`).
LINE_WINDOW = "hann"

__all__ = ["window_enbw", "LINE_WINDOW", "LINE_INPUT_HALF_BAND", "LineFit", "fit_line_with_inputs", "probe_count", "PROBE_SPACING", "line_pvalue", "MovingAnalytic", "moving_analytic", "fit_lines", "line_interval", "stationary_error", "ERROR_SPEEDS_KMH",
           "ERROR_CHANNELS"]


def fit_lines(x: np.ndarray, fs: float, freqs: np.ndarray, window: str = "hann") -> tuple[np.ndarray, np.ndarray]:
    """Weighted least-squares sinusoids at known frequencies, and the signal without them.

    Parameters
    ----------
    x : ndarray, shape (n,)
        Signal sampled at ``fs``.
    fs : float
        [Hz].
    freqs : ndarray, shape (nl,)
        Line frequencies [Hz], 0 < f < fs/2.
    window : str
        Weights of the fit (a :func:`scipy.signal.get_window` name; ``"boxcar"``: plain least squares).

    Returns
    -------
    amplitude : ndarray, shape (nl,), complex
        ``A`` of ``Re(A exp(i 2 pi f t))``, t = k / fs from the first sample.
    residual : ndarray, shape (n,)
        ``x`` minus the fitted lines only (constant amplitude over the whole record).

    Notes
    -----
    Plain least squares is a rectangular window: its sidelobes fall only as
    ``1/(pi T df)``, so the car body's millimetre motion at 1-2 Hz leaks
    ~1e-7 m into a 46 Hz line of 5e-9 m (seen: the fitted line 40x too large and
    the line's band 290x too strong after subtraction). Hann weights make the
    leakage fall as ``(T df)^-3``; the price is the variance of the estimate,
    larger by the window's equivalent noise bandwidth (:func:`window_enbw`, 1.5).
    A mean and a linear trend are fitted jointly and left in the residual.
    """
    freqs = np.asarray(freqs, float)
    if freqs.size == 0:
        return np.zeros(0, dtype=complex), x
    t = np.arange(x.size) / fs
    ph = 2 * np.pi * np.outer(t, freqs)
    nl = freqs.size
    lines = np.concatenate([np.cos(ph), -np.sin(ph)], axis=1)  # Re(A e^{iwt}) = a cos - b sin
    tc = t - t.mean()
    G = np.concatenate([lines, np.ones((t.size, 1)), (tc / max(float(np.abs(tc).max()), 1e-300))[:, None]], axis=1)
    sw = np.sqrt(signal.get_window(window, x.size, fftbins=False))
    coef, *_ = np.linalg.lstsq(G * sw[:, None], x * sw, rcond=None)
    A = coef[:nl] + 1j * coef[nl:2 * nl]
    return A, x - lines @ coef[:2 * nl]


#: Half width of the band around a line in which the channel is regressed on the logged inputs [Hz].
LINE_INPUT_HALF_BAND = 2.0
#: Spacing of :func:`fit_line_with_inputs`' probe lines [1/T]: the Hann kernel is 0.18 of its peak at 1.5 / T
#: (the fit separates them from the line; Satterthwaite's dof carry the overlap), and closer probes see the
#: misfit's PSD nearer its value at the line (it falls away from the band centre)
PROBE_SPACING = 1.5


@dataclass(frozen=True)
class LineFit:
    """A line fitted jointly with the logged inputs (:func:`fit_line_with_inputs`).

    Attributes
    ----------
    amplitude : complex
        ``A`` of ``Re(A exp(i 2 pi f t))`` [unit].
    S_residual : float
        One-sided PSD of what the line and the inputs leave near the line [unit^2/Hz].
    S_background : float
        The same with the line removed but no input regression [unit^2/Hz].
    S_eff : float
        The background PSD that gives the estimate's variance through :func:`line_interval`
        (``E|A_est - A|^2 = 2 S_eff ENBW / T``), estimated from the probe lines [unit^2/Hz].
    n_regressors : int
        Columns of the fit (2 for the line, 4 per input, 2 per probe line).
    dof : float
        Degrees of freedom of the ``S_eff`` estimate (Satterthwaite; ~4 per probe pair): pass it to
        :func:`line_interval`.
    """

    amplitude: complex
    S_residual: float
    S_background: float
    S_eff: float
    n_regressors: int
    dof: float = math.inf


def fit_line_with_inputs(x: np.ndarray, fs: float, f0: float, inputs, *, half_band: float = LINE_INPUT_HALF_BAND,
                         window: str = LINE_WINDOW) -> LineFit:
    """One line fitted jointly with the logged inputs, so the random background they explain is not noise.

    The random part of a channel near a sleeper-passing line is the response to the irregularity, which
    the log carries (one channel per wheel). Within ``f0 +- half_band`` every transfer function is
    close to a complex gain linear in frequency, so after a zero-phase band-pass (Butterworth, 4th order)
    the channel is, to that accuracy, ``Re(A e^{i w0 t}) + sum_j Re((g_j + h_j (f - f0)) X_j) + e`` (four
    real columns per input: the band-passed input, its quadrature and both times ``f - f0``); the
    weighted least-squares fit of all of these (the same Hann weights as :func:`fit_lines`) estimates
    ``A`` against the residual ``e`` only: on the baseline at 100 km/h the background at 46.3 Hz falls by
    a factor 800-40 000 and the line interval narrows 28-185 times (``docs/verify.md``).

    The interval then uses ``S_eff`` and ``dof`` (:class:`LineFit`) in place of the analytic background.
    What the fit leaves is not a flat noise: it is the misfit of the gain model, a deterministic filter of
    the input whose PSD has the shape of a squared second Legendre polynomial across the band (largest at
    the centre and at the edges, nil at ~0.58 ``half_band`` from the centre: measured on the calibration's
    osc3 channel, 3x lower 0.5-1.5 Hz from the line than at it). A PSD measured beside the line
    (``S_residual``, kept for the report) therefore under-states the error at the line (coverage 66-82 %
    at a nominal 90 %, docs/verify.md). Instead ``K`` (:func:`probe_count`) *probe lines* at
    ``f0 +- 1.5 j / T`` (:data:`PROBE_SPACING`; within ``half_band / 8`` of the line where the record allows) are fitted jointly:
    they hold no line, so their fitted amplitudes ``a_k`` are draws of the fit's error at the line's
    frequency. ``E|A_est - A|^2 = v_0 mean(|a_k|^2 / v_k)`` with ``v`` the coefficients' variances per
    unit white residual (the weighted fit's sandwich ``M G^T W^2 G M``, ``M = (G^T W G)^-1``), and the
    estimate's degrees of freedom are Satterthwaite's from the same covariance (``~4 K``);
    :func:`line_interval` carries them (a Student-like widening).

    Parameters
    ----------
    x : ndarray, shape (n,)
        The channel.
    fs : float
        [Hz].
    f0 : float
        Line frequency [Hz], ``half_band < f0 < fs/2 - half_band``.
    inputs : sequence of ndarray, each shape (n,)
        Logged irregularities [m].
    half_band : float
        [Hz].
    window : str
        Weights of the fit (:func:`fit_lines`).

    Returns
    -------
    LineFit

    Raises
    ------
    ValueError
        An input of another length, or a band that leaves ``(0, fs/2)``.
    """
    from .welch import WelchSettings, welch

    x = np.asarray(x, dtype=float)
    if any(np.shape(u) != x.shape for u in inputs):
        raise ValueError(f"every input must have the channel's {x.size} samples")
    if not 0 < f0 - half_band < f0 + half_band < fs / 2:
        raise ValueError(f"the band {f0 - half_band:g}-{f0 + half_band:g} Hz must lie inside (0, {fs / 2:g}) Hz")
    sos = signal.butter(4, [f0 - half_band, f0 + half_band], btype="bandpass", fs=fs, output="sos")
    t = np.arange(x.size) / fs
    cols = [np.cos(2 * np.pi * f0 * t), -np.sin(2 * np.pi * f0 * t)]
    for u in inputs:
        ua = signal.hilbert(signal.sosfiltfilt(sos, np.asarray(u, dtype=float)))
        # a gain linear in frequency across the band: u and its quadrature, and both times (f - f0)
        # (the analytic signal's derivative over i 2 pi, less f0 times itself)
        du = np.gradient(ua, 1 / fs) / (2j * np.pi) - f0 * ua
        cols += [ua.real, ua.imag, du.real, du.imag]
    # probe lines at f0 +- 1.5 j / T (j = 1..K) fitted jointly: they hold no line, so their fitted amplitudes
    # are the error the fit makes at their frequencies
    n_pr = probe_count(x.size / fs, half_band)
    f_pr = f0 + np.array([-1.0, 1.0])[:, None] * PROBE_SPACING * fs / x.size * np.arange(1, n_pr + 1)[None, :]
    for fp in f_pr.ravel():
        cols += [np.cos(2 * np.pi * fp * t), -np.sin(2 * np.pi * fp * t)]
    G = np.column_stack(cols)
    y = signal.sosfiltfilt(sos, x)
    w = signal.get_window(window, x.size, fftbins=False)
    sw = np.sqrt(w)
    Gw = G * sw[:, None]
    coef, *_ = np.linalg.lstsq(Gw, y * sw, rcond=None)
    A = complex(coef[0], coef[1])
    p_in = 2 + 4 * len(inputs)
    # residual PSD over the flat part of the pass band: bins of <= half_band / 8, at least 3 segments
    nps = min(2 ** int(math.ceil(math.log2(8 * fs / half_band))), 2 ** int(math.floor(math.log2(x.size / 2))))
    st = WelchSettings(fs=fs, nperseg=nps, noverlap=nps // 2)
    er, e0 = welch(y - G[:, :p_in] @ coef[:p_in], st), welch(y - G[:, :2] @ coef[:2], st)
    m = (np.abs(er.f - f0) < 0.75 * half_band) & (np.abs(er.f - f0) > 2 * st.df)
    if not np.any(m):
        raise ValueError(f"half_band {half_band:g} Hz holds no Welch bin of {st.df:.3g} Hz beside the line")
    S_res, S_bg = float(np.mean(er.psd[m])), float(np.mean(e0.psd[m]))
    # covariance of the coefficients per unit white residual variance (the weights are not inverse
    # variances: sandwich M G^T W^2 G M with M = (G^T W G)^-1, W = diag(w))
    M = np.linalg.pinv(Gw.T @ Gw)
    C = M @ (Gw.T @ (Gw * w[:, None])) @ M
    v = np.array([C[i, i] + C[i + 1, i + 1] for i in range(0, C.shape[0], 2)])  # E|a|^2 per column pair
    v_line, v_pr = v[0], v[p_in // 2:]
    a_pr = coef[p_in::2] + 1j * coef[p_in + 1::2]
    # sigma^2 = E|A_est - A|^2 estimated as v_line mean(|a_k|^2 / v_k); its Satterthwaite dof from C
    d = np.repeat(1.0 / (v_pr * v_pr.size), 2)
    DC = d[:, None] * C[p_in:, p_in:]
    dof = float(np.trace(DC) ** 2 / np.trace(DC @ DC))
    sigma2 = float(v_line * np.mean(np.abs(a_pr) ** 2 / v_pr))
    T = x.size / fs
    return LineFit(amplitude=A, S_residual=S_res, S_background=S_bg,
                   S_eff=sigma2 * T / (2 * window_enbw(window, x.size)), n_regressors=G.shape[1], dof=dof)


def probe_count(T: float, half_band: float = LINE_INPUT_HALF_BAND) -> int:
    """Probe lines per side of :func:`fit_line_with_inputs` (``PROBE_SPACING j / T``, up to an eighth of
    ``half_band`` from the line), at least 2 and at most 8.

    Parameters
    ----------
    T : float
        Record length [s].
    half_band : float
        [Hz].
    """
    return int(min(8, max(2, math.floor(half_band / 8 * T / PROBE_SPACING))))


def window_enbw(window: str, n: int) -> float:
    """Equivalent noise bandwidth ``n sum w^2 / (sum w)^2`` of a fit window [-] (Hann: 1.5)."""
    w = signal.get_window(window, n, fftbins=False)
    return float(n * np.sum(w * w) / np.sum(w) ** 2)


def _line_law(amp_pred: float, S_bg: float, T: float, enbw: float) -> tuple[float, float]:
    """``(h, nc)``: ``|A_est|^2 / h`` is non-central chi-square, 2 dof, non-centrality ``nc``.

    ``E|A_est - A|^2 = 2 S_bg enbw / T`` for the weighted fit; ``h`` is half of it
    (the variance of each quadrature).
    """
    h = S_bg * enbw / T
    return h, amp_pred**2 / h


def line_pvalue(amp_est: float, amp_pred: float, S_bg: float, T: float, enbw: float = 1.0) -> float:
    """Two-sided p-value of a fitted line amplitude under the law of :func:`line_interval`.

    Parameters
    ----------
    amp_est, amp_pred : float
        Fitted and predicted peak amplitudes [unit].
    S_bg, T, enbw : float
        As for :func:`line_interval`.

    Returns
    -------
    float
        ``2 min(P(X <= x), P(X >= x))`` capped at 1 (one-sided upper tail when no line is predicted).
    """
    h, nc = _line_law(amp_pred, S_bg, T, enbw)
    u = amp_est**2 / h
    if nc <= 1e-12:
        return float(stats.chi2.sf(u, 2))
    return float(min(1.0, 2 * min(stats.ncx2.cdf(u, 2, nc), stats.ncx2.sf(u, 2, nc))))


def line_interval(amp_pred: float, S_bg: float, T: float, confidence: float,
                  enbw: float = 1.0, dof: float = math.inf) -> tuple[float, float]:
    """Interval of the estimated line amplitude ``|A_est|`` under the hypothesis ``|A| = amp_pred``.

    Parameters
    ----------
    amp_pred : float
        Predicted peak amplitude [unit].
    S_bg : float
        One-sided PSD of the random part at the line [unit^2/Hz].
    T : float
        Record length [s].
    confidence : float
    enbw : float
        Equivalent noise bandwidth of the fit's window (:func:`window_enbw`; 1: plain least squares).
    dof : float
        Degrees of freedom of ``S_bg`` when it is estimated from the record (:attr:`LineFit.dof`); inf: known.

    Returns
    -------
    (lo, hi) : float
        Quantiles of ``|A_est|`` [unit].

    Notes
    -----
    With a finite ``dof`` the true background is ``S_bg dof / X``, ``X`` chi-square with ``dof`` degrees of
    freedom, independent of ``A_est``; the quantiles are those of the non-central chi-square mixed over
    ``X`` (generalised Gauss-Laguerre, 48 nodes). The mixture is exact at both ends: ``F(2, dof)`` without
    a line, Student's t with ``dof`` for a strong one.
    """
    h, nc = _line_law(amp_pred, S_bg, T, enbw)
    a = (1 - confidence) / 2
    if math.isfinite(dof):
        return tuple(math.sqrt(q * h) for q in _mixed_ncx2_ppf([a, 1 - a], nc, dof))
    if nc < 1e-12:
        lo2, hi2 = stats.chi2.ppf([a, 1 - a], 2)
    else:
        lo2, hi2 = stats.ncx2.ppf([a, 1 - a], 2, nc)
    return math.sqrt(lo2 * h), math.sqrt(hi2 * h)


_RICE_NORMAL_NC = 1e5  # non-centrality above which the Rice law's normal limit replaces the exact series


def _mixed_ncx2_ppf(probs, nc: float, dof: float) -> list[float]:
    """Quantiles ``q`` of ``E_X[ncx2(2, nc X / dof)]`` scaled by ``X / dof`` (``X`` chi-square, ``dof``)."""
    from scipy import special
    from scipy.optimize import brentq
    from scipy.special import gammaln, roots_genlaguerre

    y, wq = roots_genlaguerre(48, dof / 2 - 1)  # X = 2 y, y ~ Gamma(dof / 2)
    wq = wq / math.exp(gammaln(dof / 2))
    s = 2 * y / dof  # h_true = h / s

    ncs = nc * s
    big = ncs >= _RICE_NORMAL_NC

    def cdf(q):
        if nc <= 1e-12:
            return float(np.sum(wq * stats.chi2.cdf(q * s, 2)))
        # the series of the non-central chi-square costs ~sqrt(nc) terms: a strong line (nc ~ 1e7 against a
        # quiet background) took 0.5 s per interval. There sqrt of ncx2(2, nc) is Rice(sqrt nc), whose
        # normal limit with the mean's 1/(2 nu) correction is within 0.06 / nc of the exact cdf (measured).
        p = np.zeros_like(s)
        p[~big] = special.chndtr(q * s[~big], 2, ncs[~big])
        nu = np.sqrt(ncs[big])
        p[big] = special.ndtr(np.sqrt(q * s[big]) - nu - 0.5 / nu)
        return float(np.sum(wq * p))

    out = []
    for pr in probs:
        hi = max(stats.ncx2.ppf(pr, 2, nc) if nc > 1e-12 else stats.chi2.ppf(pr, 2), 1e-12)
        while cdf(hi) < pr:
            hi *= 2
        out.append(brentq(lambda q: cdf(q) - pr, 0.0, hi, xtol=1e-14 * hi, rtol=1e-12))
    return out


@dataclass
class MovingAnalytic:
    """Moving-frame spectra for one ``moving`` log.

    Attributes
    ----------
    display : MovingResponse
        On the display grid.
    at_lines : MovingResponse
        At the synthesis lines (the interval's exact evaluation points).
    stationary : RandomResponse
        The stationary solution on the display grid (for the report).
    line_freqs : ndarray, shape (nl,)
        Sleeper-passing lines removed from the logs [Hz].
    """

    display: object
    at_lines: object
    stationary: object
    line_freqs: np.ndarray

    def remove_lines(self, name: str, x: np.ndarray, fs: float, confidence: float,
                     inputs: list | None = None) -> tuple[np.ndarray, list]:
        """Fit, check and subtract the sleeper-passing lines of one channel.

        Parameters
        ----------
        name : str
            Channel.
        x : ndarray, shape (n,)
        fs : float
            [Hz].
        confidence : float
        inputs : list of ndarray, optional
            The log's irregularity channels (each shape (n,)) [m]: each line's amplitude is then checked by
            :func:`fit_line_with_inputs` (the random background coherent with them removed), the
            per-channel fit kept as ``*_single``. The subtraction before Welch uses the per-channel fit
            either way (the band verdicts do not depend on this).

        Returns
        -------
        residual : ndarray, shape (n,)
        lines : list of dict
            Per line: ``f_hz``, ``amp_pred``, ``amp_est``, ``ci_lo``, ``ci_hi``, ``passed``, ``fit``
            (``"single"`` or ``"with inputs"``); with inputs also ``amp_est_single``, ``ci_lo_single``,
            ``ci_hi_single`` and ``background_reduction`` (background PSD at the line before over after the
            input regression).
        """
        if name.startswith("irregularity") or self.line_freqs.size == 0:
            return x, []
        fl = self.line_freqs[self.line_freqs < 0.45 * fs]
        A_est, resid = fit_lines(x, fs, fl, LINE_WINDOW)
        f_pred, A_pred = self.display.lines(name)
        T = x.size / fs
        enbw = window_enbw(LINE_WINDOW, x.size)
        out = []
        for i, f0 in enumerate(fl):
            j = int(np.argmin(np.abs(f_pred - f0)))
            S = float(np.interp(f0, self.display.f, self.display.psd(name)))
            lo, hi = line_interval(abs(A_pred[j]), S, T, confidence, enbw)
            rec = {"f_hz": float(f0), "amp_pred": float(abs(A_pred[j])), "amp_est": float(abs(A_est[i])),
                   "ci_lo": lo, "ci_hi": hi, "passed": bool(lo <= abs(A_est[i]) <= hi), "fit": "single"}
            if inputs:
                jf = fit_line_with_inputs(x, fs, float(f0), inputs, window=LINE_WINDOW)
                lo2, hi2 = line_interval(abs(A_pred[j]), jf.S_eff, T, confidence, enbw, jf.dof)
                rec.update({"amp_est_single": rec["amp_est"], "ci_lo_single": lo, "ci_hi_single": hi,
                            "amp_est": float(abs(jf.amplitude)), "ci_lo": lo2, "ci_hi": hi2,
                            "passed": bool(lo2 <= abs(jf.amplitude) <= hi2), "fit": "with inputs",
                            "background_reduction": float(jf.S_background / jf.S_residual)})
            out.append(rec)
        return resid, out


def moving_analytic(system: System, speed: float, stationary, f_lines: np.ndarray,
                    f_max: float) -> MovingAnalytic:
    """Solve the moving frame once on the display grid and the synthesis lines.

    Parameters
    ----------
    system : System
        The system of the log (the moving frame uses the exact rail whatever
        ``track.rail_model`` says: 2 Hermite elements per bay change band
        powers by < 0.22 %, measured, against band intervals of several %).
    speed : float
        [m/s].
    stationary : RandomResponse
        The stationary solution on the display grid (its ``f``, increasing [Hz]),
        which the moving frame replaces and the report shows beside it.
    f_lines : ndarray, shape (nl,)
        Synthesis lines [Hz], increasing.
    f_max : float
        Lines ``p f_s <= f_max`` are removed from the logs [Hz].

    Returns
    -------
    MovingAnalytic
    """
    f_display = stationary.f
    fu, inv = np.unique(np.concatenate([f_display, f_lines]), return_inverse=True)
    full = solve(system, speed=speed, f=fu, frame="moving")
    display = _subset(full, inv[:f_display.size])
    at_lines = _subset(full, inv[f_display.size:])
    fl = full.line_orders * full.f_s
    return MovingAnalytic(display=display, at_lines=at_lines, stationary=stationary, line_freqs=fl[fl <= f_max])


def _subset(res, idx: np.ndarray):
    """The same MovingResponse restricted to grid indices ``idx`` (increasing)."""
    import dataclasses

    return dataclasses.replace(res, f=res.f[idx], S_r=res.S_r[idx], H=res.H[:, idx], Y=res.Y[:, :, idx],
                               Y_shift=res.Y_shift[:, :, idx], S_shift=res.S_shift[:, idx])


#: Speeds of the stationary-assumption error figure [km/h] (the paper's speed study), plus the run's.
ERROR_SPEEDS_KMH = (100.0, 150.0, 200.0, 250.0, 300.0)
#: Channels of that figure: the wheel-rail forces (front and rear), the rail, the wheelset, bogie and car body.
ERROR_CHANNELS = ("contact1.force", "contact4.force", "rail1.acc", "wheelset1.bounce.acc", "bogie1.bounce.acc",
                  "carbody.bounce.acc")


def stationary_error(system: System, speeds_kmh, bands, channels=ERROR_CHANNELS, n: int = 400,
                     progress=None) -> dict:
    """The error of the stationary assumption against speed: moving-frame / stationary band power.

    Parameters
    ----------
    system : System
    speeds_kmh : sequence of float
        Speeds [km/h] (km/h here because this is the report's table).
    bands : sequence of Band
        Bands (``f1``, ``fc``, ``f2`` in Hz) over which the powers are integrated.
    channels : sequence of str
        Moving-frame channels.
    n : int
        Log-spaced frequencies spanning the bands.
    progress : callable, optional
        Called with each finished speed [km/h].

    Returns
    -------
    dict
        ``speeds_kmh`` (nv,), ``fc_hz`` (nb,), ``channels``; per channel ``ratio`` (nv, nb) of band
        powers moving / stationary, ``max_db`` (nv,) the largest ``|10 log10 ratio|`` and ``at_hz``
        (nv,) its band centre; ``n_harmonics`` (nv,) chosen by the moving frame's criterion.
    """
    f = np.geomspace(bands[0].f1, bands[-1].f2, n)
    speeds = sorted({float(s) for s in speeds_kmh})
    out = {"speeds_kmh": speeds, "fc_hz": [float(b.fc) for b in bands], "channels": list(channels),
           "n_harmonics": [], "ratio": {c: [] for c in channels}, "max_db": {c: [] for c in channels},
           "at_hz": {c: [] for c in channels}}
    for v in speeds:
        st = solve(system, speed_kmh=v, f=f)
        mv = solve(system, speed_kmh=v, f=f, frame="moving")
        out["n_harmonics"].append(int(mv.n_harmonics))
        for c in channels:
            r = [mv.variance(c, (b.f1, b.f2)) / st.variance(c, (b.f1, b.f2)) for b in bands]
            db = np.abs(10 * np.log10(r))
            k = int(np.argmax(db))
            out["ratio"][c].append([float(x) for x in r])
            out["max_db"][c].append(float(db[k]))
            out["at_hz"][c].append(float(bands[k].fc))
        if progress is not None:
            progress(v)
    return out
