"""Coverage of every other figure that carries an interval, measured on the synthetic logs of :mod:`verify.calibrate`.

The records are those of the band calibration (the project's synthesis through the known transfer functions of
:data:`verify.calibrate.CHANNELS`, 256 Hz); each figure is computed from a record the way ``verify`` computes it
and judged against the interval ``verify`` gives it from the analytic spectrum:

- ``rms``: the record RMS against the scaled chi-square of :func:`verify.indices.compare_indices` (the exact
  mean and variance of the record mean square, :func:`freqsolver.comfort.window_ms_moments`). The safety
  figures ``force_rms`` and ``dq_q_rms`` (= force_rms / P0) are this figure of the force channels.
- ``wb_rms``: the same after the EN 12299 Wb weighting in the time domain (``scipy.signal``, bilinear, the
  filter transient dropped), against ``|Wb|^2 S``: the comfort figures (ISO Wk, Sperling's Wz = a monotone
  function of the B-weighted RMS) are this figure with another filter. ``|Wb|^2`` is the digital filter's
  response here: at 256 Hz the bilinear map warps it (0.84 of the analog power at 40 Hz), while verify's
  logs are at 2 kHz (0.997 at 40 Hz, 0.967 at 100 Hz) and verify uses the analog response.
- ``cc_p95``: the 95th percentile of the non-overlapping 5 s Wb RMS values (EN 12299 Cc, and N_MV,z = 6 x it),
  order statistic with the beta law mapped through the window's scaled chi-square. Not judged with fewer
  than two windows (10 s records: one window after the 3.9 s transient).
- ``maximum``, ``minimum``: the largest sample and minus the smallest against Vanmarcke's law
  (:mod:`freqsolver.extremes`, the moments of the sampled record), as verify judges them.
- ``maximum_mc``: the largest sample against :func:`freqsolver.extremes.calibrated_law` (Vanmarcke's shape,
  rate and scale fitted to 2000 seeded Gaussian records of the analytic spectrum; too slow for verify's
  post-processing budget, shown here as the correction that holds for spectra with several modes).
- ``nu0_count``, ``nu1s_count``: zero and +1 sigma up-crossing counts against Poisson with Rice's mean, the
  rate of the sampled record (``m2`` of :func:`freqsolver.extremes.spectral_moments` with ``dt``: at 256 Hz
  the identity channel's crossings up to 120 Hz are partly missed between samples; at 2 kHz verify's
  continuous ``m2`` is the same to < 1 % for content below 100 Hz).
- ``line_amp``: a line of known amplitude (non-centrality 16 against the background, uniform random phase, at
  :data:`LINE_HZ`) added to the record, fitted by :func:`verify.moving_frame.fit_lines` (Hann-weighted least
  squares) and judged by :func:`verify.moving_frame.line_interval` against the analytic background.
- ``line_amp_inputs``: the same line fitted jointly with the logged input (the identity channel of the same
  synthesis) by :func:`verify.moving_frame.fit_line_with_inputs`, judged against its ``S_eff`` and ``dof``
  (the probe lines' estimate of the error at the line; the oscillator channels only: the identity channel
  *is* the input).

Band RMS is the band power's figure under a square root at both ends of the same interval: its coverage is the
band power's (:func:`verify.calibrate.coverage`), row for row.

Every channel draws its own records (trials of one figure are independent across records; the figures of one
record are not independent of each other, which the per-figure binomial intervals do not need).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal, stats

from freqsolver.comfort import COMFORT_WINDOW_S, cc_quantile, rice_rate, window_ms_moments
from freqsolver.extremes import calibrated_law, max_law, spectral_moments

from . import calibrate as _cal
from .indices import MIN_NU0T, settle_time, weighting_sos
from .moving_frame import LINE_WINDOW, fit_line_with_inputs, fit_lines, line_interval, window_enbw

__all__ = ["FIGURES", "LINE_HZ", "LINE_NC", "FigureCell", "figure_coverage", "pool", "format_figure_table"]

#: figure kinds measured here (band power and band RMS: :func:`verify.calibrate.coverage`)
FIGURES = ("rms", "wb_rms", "cc_p95", "maximum", "minimum", "maximum_mc", "nu0_count", "nu1s_count", "line_amp",
           "line_amp_inputs")
#: frequency of the added line [Hz] (between synthesis lines, away from the oscillators' resonances)
LINE_HZ = 12.34
#: the added line's non-centrality |A|^2 / h against the fit's background (h = S enbw / T)
LINE_NC = 16.0


@dataclass(frozen=True)
class FigureCell:
    """Measured coverage of one figure in one (method, length, level, channel) cell.

    Attributes
    ----------
    figure : str
        One of :data:`FIGURES`.
    method : str
    duration_s : float
        Record length [s].
    confidence : float
        Nominal level.
    channel : str
        A key of :data:`verify.calibrate.CHANNELS`, or ``"all"`` (:func:`pool`).
    n : int
        Records judged.
    covered : int
        Records whose figure lies inside its interval.
    note : str
        Why a figure was not judged (``n == 0``), else empty.
    """

    figure: str
    method: str
    duration_s: float
    confidence: float
    channel: str
    n: int
    covered: int
    note: str = ""

    @property
    def rate(self) -> float:
        """Measured coverage (nan without trials)."""
        return self.covered / self.n if self.n else math.nan

    def interval(self, level: float = 0.95) -> tuple[float, float]:
        """Clopper-Pearson interval of the true coverage (nan, nan without trials)."""
        return _cal.clopper_pearson(self.covered, self.n, level) if self.n else (math.nan, math.nan)

    @property
    def consistent(self) -> bool | None:
        """Whether the nominal level lies in the 95 % interval (None: not judged)."""
        if not self.n:
            return None
        lo, hi = self.interval()
        return lo <= self.confidence <= hi


def _padded(ch: str, dfl: float, band) -> tuple[np.ndarray, np.ndarray]:
    """The synthesis lines' PSD on a grid whose trapezoid is the line sum (a zero line beyond each end)."""
    k0, k1 = int(math.ceil(band[0] / dfl * (1 - 1e-12))), int(math.floor(band[1] / dfl * (1 + 1e-12)))
    f = np.arange(k0 - 1, k1 + 2) * dfl
    S = _cal.analytic_psd(ch, f)
    S[0] = S[-1] = 0.0
    return f, S


class _Analytic:
    """Per (channel, length) analytic intervals at every level: computed once, records only compare."""

    def __init__(self, ch, T, fs, dfl, band, confidences, n_rec):
        f, S = _padded(ch, dfl, band)
        self.f, self.S = f, S
        a = [(1 - c) / 2 for c in confidences]
        self.rms = [cc_quantile([x, 1 - x], *window_ms_moments(f, S, n_rec / fs)) for x in a]
        self.n_settle = int(math.ceil(settle_time("Wb") * fs))
        n_w = n_rec - self.n_settle
        # the digital filter's own response: at 256 Hz the bilinear map warps Wb (|H|^2 0.84 of the analog at
        # 40 Hz); verify's logs are at 2 kHz, where the two agree (see the module docstring)
        Sw = np.abs(signal.sosfreqz(weighting_sos("Wb", fs), worN=f, fs=fs)[1]) ** 2 * S
        self.wb = [cc_quantile([x, 1 - x], *window_ms_moments(f, Sw, n_w / fs)) for x in a]
        self.m = int(round(COMFORT_WINDOW_S * fs))
        self.n_win = n_w // self.m
        mean, var = window_ms_moments(f, Sw, COMFORT_WINDOW_S)
        self.cc = []
        if self.n_win >= 2:
            k = max(1, int(math.ceil(0.95 * self.n_win)))
            self.k = k
            for x in a:
                blo, bhi = stats.beta.ppf([x, 1 - x], k, self.n_win - k + 1)
                self.cc.append(cc_quantile([blo, bhi], mean, var))
        law = max_law(f, S, n_rec / fs, dt=1 / fs)
        self.nu0T = law.nu0T
        self.mx = [law.quantile([x, 1 - x]) for x in a]
        mc = calibrated_law(f, S, n_rec / fs, fs, seed=11)
        self.mx_mc = [mc.quantile([x, 1 - x]) for x in a]
        m0, _, m2 = spectral_moments(f, S, dt=1 / fs)  # Rice's rate of the sampled record (as the maxima)
        self.sigma = math.sqrt(m0)
        T = n_rec / fs
        self.cnt = {lev: [stats.poisson.ppf([x, 1 - x], float(rice_rate(m0, m2, lev * self.sigma)) * T) for x in a]
                    for lev in (0.0, 1.0)}
        self.enbw = window_enbw(LINE_WINDOW, n_rec)
        self.S_line = float(_cal.analytic_psd(ch, LINE_HZ))
        self.amp = math.sqrt(LINE_NC * self.S_line * self.enbw / T)
        self.line = [line_interval(self.amp, self.S_line, T, c, self.enbw) for c in confidences]


def figure_coverage(method: str, duration_s: float, n_records: int, *, seed: int = 0,
                    confidences=(0.90, 0.99, 0.999), fs: float = _cal.FS, f_range=_cal.F_RANGE,
                    channels=tuple(_cal.CHANNELS), batch: int = 100, figures=FIGURES,
                    max_fits: int = 200) -> list[FigureCell]:
    """Coverage of each figure's interval on synthetic logs.

    Parameters
    ----------
    method : {"random_phase", "gaussian"}
        Synthesis method.
    duration_s : float
        Record length [s].
    n_records : int
        Records per channel.
    seed : int
        Seed (with the method and length spawned into it; a stream apart from the band calibration's).
    confidences : sequence of float
        Nominal levels.
    fs : float
        Sampling rate [Hz].
    f_range : tuple of float
        Compared range [Hz] (the synthesis band is it widened by :data:`verify.calibrate.MARGIN`).
    channels : sequence of str
        Channels.
    batch : int
        Records synthesised at a time.
    figures : sequence of str
        Subset of :data:`FIGURES`.
    max_fits : int
        The line figures are judged on the first ``max_fits`` records of each channel only (a fit with the
        inputs costs ~60 ms a record; the other figures ~1 ms).

    Returns
    -------
    list of FigureCell
        One per (figure, level, channel); a figure that cannot be judged has ``n == 0`` and a note.
    """
    n_rec, _ = _cal._geometry(duration_s, fs)
    ss = np.random.SeedSequence([int(seed), {"random_phase": 1, "gaussian": 2}[method],
                                 int(round(duration_s * 1000)), 7])
    rng = np.random.default_rng(ss)
    hits = {(fig, c, ch): [0, 0] for fig in figures for c in confidences for ch in channels}
    notes: dict = {}
    t = np.arange(n_rec) / fs
    for ch in channels:
        ana = None
        done = 0
        while done < n_records:
            R = min(batch, n_records - done)
            want = ("identity", ch) if ch != "identity" else ("identity",)
            recs, dfl, band = _cal.synthetic_logs(method, duration_s, R, rng, fs=fs, f_range=f_range, channels=want)
            x = recs[ch]
            if ana is None:
                ana = _Analytic(ch, duration_s, fs, dfl, band, confidences, n_rec)
            phase = rng.uniform(0, 2 * np.pi, R)
            figs = figures if done < max_fits else [g for g in figures if not g.startswith("line_amp")]
            nf = max(0, min(R, max_fits - done))
            vals = _values(x, recs["identity"] if ch != "identity" else None, ana, fs, t, phase, figs, nf)
            for fig, v in vals.items():
                if v is None:
                    continue
                for i, c in enumerate(confidences):
                    if fig == "line_amp_inputs":  # the interval rests on each fit's own S_eff
                        lim = np.array([line_interval(ana.amp, se, n_rec / fs, c, ana.enbw, nu) for se, nu in v[:, 1:]])
                        ok = (v[:, 0] >= lim[:, 0]) & (v[:, 0] <= lim[:, 1])
                    else:
                        lo, hi = _limits(fig, ana, i)
                        ok = (v >= lo) & (v <= hi)
                    hits[(fig, c, ch)][0] += int(ok.sum())
                    hits[(fig, c, ch)][1] += int(ok.size)
            done += R
        if "cc_p95" in figures and ana.n_win < 2:
            notes[("cc_p95", ch)] = f"not judged: {ana.n_win} window(s) of 5 s after the {settle_time('Wb'):.1f} s transient"
        if "line_amp_inputs" in figures and ch == "identity":
            notes[("line_amp_inputs", ch)] = "not judged: the identity channel is the input"
        if ana.nu0T < MIN_NU0T:
            for fig in ("maximum", "minimum"):
                notes[(fig, ch)] = f"not judged by verify: nu0 T = {ana.nu0T:.3g} < {MIN_NU0T:g}"
    return [FigureCell(fig, method, float(duration_s), float(c), ch, n, k, notes.get((fig, ch), ""))
            for (fig, c, ch), (k, n) in hits.items()]


def _values(x, u, ana, fs, t, phase, figures, n_fits) -> dict:
    """Each figure of every record of a batch (the line figures of the first ``n_fits``; None: not judged)."""
    out: dict = {}
    if "rms" in figures:
        out["rms"] = np.sqrt(np.mean(x**2, axis=1))
    if {"wb_rms", "cc_p95"} & set(figures):
        y = signal.sosfilt(weighting_sos("Wb", fs), x, axis=1)[:, ana.n_settle:]
        out["wb_rms"] = np.sqrt(np.mean(y**2, axis=1))
        if ana.n_win >= 2:
            w = np.sqrt(np.mean(y[:, :ana.n_win * ana.m].reshape(y.shape[0], ana.n_win, ana.m) ** 2, axis=2))
            out["cc_p95"] = np.sort(w, axis=1)[:, ana.k - 1]
        else:
            out["cc_p95"] = None
    if {"maximum", "minimum", "maximum_mc"} & set(figures):
        out["maximum"], out["minimum"] = x.max(axis=1), -x.min(axis=1)
        out["maximum_mc"] = out["maximum"]
    for lev, name in ((0.0, "nu0_count"), (1.0, "nu1s_count")):
        if name in figures:
            z = lev * ana.sigma
            out[name] = np.sum((x[:, :-1] < z) & (x[:, 1:] >= z), axis=1)
    if "line_amp" in figures or "line_amp_inputs" in figures:
        lines = ana.amp * np.cos(2 * np.pi * LINE_HZ * t[None, :] + phase[:n_fits, None])
        xl = x[:n_fits] + lines
        out["line_amp"] = np.array([abs(fit_lines(r, fs, np.array([LINE_HZ]), LINE_WINDOW)[0][0]) for r in xl])
        if u is not None and "line_amp_inputs" in figures:
            fits = [fit_line_with_inputs(r, fs, LINE_HZ, [ui], window=LINE_WINDOW) for r, ui in zip(xl, u)]
            out["line_amp_inputs"] = np.array([[abs(fi.amplitude), fi.S_eff, fi.dof] for fi in fits])
        else:
            out["line_amp_inputs"] = None
    return {k: v for k, v in out.items() if k in figures}


def _limits(fig, ana, i):
    """Interval of figure ``fig`` at the ``i``-th level (arrays where it depends on the record)."""
    if fig == "rms":
        return ana.rms[i]
    if fig == "wb_rms":
        return ana.wb[i]
    if fig == "cc_p95":
        return ana.cc[i]
    if fig in ("maximum", "minimum"):
        return ana.mx[i]
    if fig == "maximum_mc":
        return ana.mx_mc[i]
    if fig == "nu0_count":
        return ana.cnt[0.0][i]
    if fig == "nu1s_count":
        return ana.cnt[1.0][i]
    if fig == "line_amp":
        return ana.line[i]
    raise AssertionError(fig)


def pool(cells) -> list[FigureCell]:
    """Cells summed over channels (``channel="all"``), per (figure, method, length, level).

    Parameters
    ----------
    cells : sequence of FigureCell
    """
    acc: dict = {}
    for c in cells:
        key = (c.figure, c.method, c.duration_s, c.confidence)
        k, n, notes = acc.get(key, (0, 0, []))
        acc[key] = (k + c.covered, n + c.n, notes + ([f"{c.channel}: {c.note}"] if c.note else []))
    return [FigureCell(f, m, d, conf, "all", n, k, "; ".join(notes)) for (f, m, d, conf), (k, n, notes) in acc.items()]


def format_figure_table(cells) -> str:
    """Plain-text table: figure, method, length, level, N, coverage, 95 % Clopper-Pearson interval, verdict.

    Parameters
    ----------
    cells : sequence of FigureCell
        Typically :func:`pool` of :func:`figure_coverage`.
    """
    order = {f: i for i, f in enumerate(FIGURES)}
    lines = [f"{'figure':<16} {'channel':<8} {'method':<13} {'T [s]':>5} {'nominal':>8} {'N':>6} {'covered':>8} "
             f"{'95 % interval':>19}  verdict"]
    for c in sorted(cells, key=lambda c: (order.get(c.figure, 99), c.channel, c.method, c.duration_s, c.confidence)):
        head = f"{c.figure:<16} {c.channel:<8} {c.method:<13} {c.duration_s:>5g} {100 * c.confidence:>7.1f}% {c.n:>6d}"
        if not c.n:
            lines.append(f"{head} {'-':>8} {'-':>19}  {c.note}")
            continue
        lo, hi = c.interval()
        verdict = "ok" if c.consistent else ("OVER" if lo > c.confidence else "UNDER")
        lines.append(f"{head} {100 * c.rate:>7.2f}% [{100 * lo:>7.2f}, {100 * hi:>7.2f}]%  {verdict}"
                     + (f"  ({c.note})" if c.note else ""))
    return "\n".join(lines)
