"""Ride comfort and running-safety figures from a time history, against the analytic ones.

Each figure of :func:`freqsolver.comfort.comfort` is computed again from the logged signals
and compared with the analytic value through an acceptance interval for the logged value,
derived from the record length under the hypothesis "the log is a stationary Gaussian
process with the analytic spectrum":

- **RMS figures** (unweighted, ISO 2631-1 Wk, EN 12299 Wb, Sperling's sigma_B and so Wz,
  dQ/Q): the record mean square has the exact mean ``m0`` and the exact variance
  ``(2/T) int (1-|tau|/T) R^2 dtau`` (:func:`freqsolver.comfort.window_ms_moments` over the
  record); the interval is that of a scaled chi-square with these moments (Satterthwaite).
  The weighting filters run in the time domain (``scipy.signal``, the analog filter of each
  section mapped by the bilinear transform); the first seconds, until the slowest filter
  pole has decayed to 1e-3, are dropped. For random-phase synthesis (deterministic line
  amplitudes) the record variance is smaller than the Gaussian one, so the interval is
  conservative there.
- **Cc percentiles and N_MV,z**: empirical quantiles of the non-overlapping 5 s Wb RMS values.
  For ``n`` independent windows the ``k``-th order statistic has ``F(X_(k)) ~ Beta(k, n-k+1)``,
  mapped through the analytic (chi-square) distribution ``F``.
- **Level crossings** (Rice): the count of up-crossings of a level is taken as Poisson with mean
  ``nu+ T``; the interval is its central quantile range (conservative for narrow-band signals
  at low levels, whose crossings are more regular than Poisson).
- **Largest values** (Vanmarcke, :mod:`freqsolver.extremes`): the first-passage law with the
  clumping correction for the bandwidth ``q`` and the moments of the sampled record; the interval is
  its central quantile range. It holds for one mode (narrow or broad band); a spectrum with two modes,
  the variance in a slow one and the crossings in a fast one, still under-covers: the car-body floor
  at 250 km/h (q = 0.77) 98.2-98.5 % at 99 %, as under Poisson's law (docs/verify.md, "Measured
  coverage"). :func:`freqsolver.extremes.calibrated_law` holds there but costs ~2 s per channel.

- **Moving logs**: judged against the moving frame (:func:`analytic_for_log`); the deterministic
  sleeper-passing lines ``p f_s`` are fitted and subtracted from every channel first, so the
  Gaussian statistics above apply to the random part, and the lines get rows of their own.
- **Largest values when nu0 T < MIN_NU0T**: reported, not judged.

A figure passes when the logged value lies in its interval. The record passes family-wise
(Bonferroni over the rows with their own statistic), whatever the dependence between rows.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import signal, stats

from freqsolver.comfort import (COMFORT_WINDOW_S, cc_quantile, floor_points, floor_psd, rice_rate, sperling_wz,
                                weighting, weighting_sections, window_ms_moments)
from freqsolver.extremes import max_law

__all__ = ["weighting_sos", "settle_time", "apply_weighting", "upcrossings", "window_rms", "compare_indices",
           "indices_text", "analytic_for_log"]

#: Shortest weighted record judged [s] (after the filter transient is dropped).
MIN_WEIGHTED_S = 2.0
#: Sleeper-passing lines p f_s below this fraction of the sample rate are fitted and removed (moving logs).
LINE_FIT_FRACTION = 0.45
#: Fewest expected zero up-crossings nu0 T for which the largest value is judged: the
#: Poisson law of the maximum is asymptotic (at nu0 T = 10 its mean is 2 % off, measured in
#: tests/freqsolver/test_comfort.py), and below -ln(alpha/2) its lower quantile is the atom at 0.
MIN_NU0T = 10.0


def weighting_sos(name: str, fs: float) -> np.ndarray:
    """Digital second-order sections of a weighting at sample rate ``fs`` (bilinear transform).

    Each analog section is mapped separately (``scipy.signal.bilinear_zpk``): mapping the
    whole 8th-order polynomial loses digits to its 1e17 coefficient range.

    Parameters
    ----------
    name : {"Wk", "Wd", "Wb", "sperling"}
    fs : float
        Sample rate [Hz].

    Returns
    -------
    ndarray, shape (n_sections, 6)
    """
    z_all, p_all, k_all = [], [], 1.0
    for num, den in weighting_sections(name):
        z, p, k = signal.tf2zpk(num, den)
        z, p, k = signal.bilinear_zpk(z, p, k, fs)
        z_all.append(z)
        p_all.append(p)
        k_all *= k
    return signal.zpk2sos(np.concatenate(z_all), np.concatenate(p_all), k_all)


def settle_time(name: str, decay: float = 1e-3) -> float:
    """Time for the slowest pole of a weighting to decay by ``decay`` [s].

    Parameters
    ----------
    name : str
    decay : float

    Returns
    -------
    float
    """
    sigma = min(float(np.min(np.abs(np.real(np.roots(den))))) for _, den in weighting_sections(name))
    return math.log(1 / decay) / sigma


def apply_weighting(x, name: str, fs: float) -> np.ndarray:
    """Weighted signal with the filter transient dropped, shape (n - n_settle,).

    Parameters
    ----------
    x : ndarray, shape (n,)
    name : str
    fs : float
        [Hz].

    Returns
    -------
    ndarray
    """
    y = signal.sosfilt(weighting_sos(name, fs), np.asarray(x, dtype=float))
    return y[int(math.ceil(settle_time(name) * fs)):]


def upcrossings(x, level: float) -> int:
    """Number of up-crossings of ``level`` (``x[i] < level <= x[i+1]``).

    Parameters
    ----------
    x : ndarray, shape (n,)
    level : float

    Returns
    -------
    int
    """
    x = np.asarray(x)
    return int(np.count_nonzero((x[:-1] < level) & (x[1:] >= level)))


def window_rms(y, fs: float, window_s: float = COMFORT_WINDOW_S) -> np.ndarray:
    """RMS of consecutive non-overlapping windows, shape (n_windows,).

    Parameters
    ----------
    y : ndarray, shape (n,)
    fs : float
        [Hz].
    window_s : float
        [s].

    Returns
    -------
    ndarray
    """
    m = int(round(window_s * fs))
    n = y.size // m
    return np.sqrt(np.mean(y[: n * m].reshape(n, m) ** 2, axis=1))


def _p2(cdf_lo: float, sf_hi: float) -> float:
    """Two-sided p-value from the probabilities of the two tails (capped at 1)."""
    return float(min(1.0, 2 * min(cdf_lo, sf_hi)))


def _rms_row(group, quantity, loc, m0, var, y, alpha, unit, *, transform=None):
    """Record RMS of ``y`` against a spectrum whose record mean square has the exact mean ``m0`` and
    variance ``var`` (:func:`freqsolver.comfort.window_ms_moments` over ``y``): scaled chi-square."""
    nu = 2 * m0**2 / var
    ms = float(np.mean(y**2))
    lo, hi = (float(v) for v in cc_quantile([alpha / 2, 1 - alpha / 2], m0, var))  # the same scaled chi-square
    ana, got = math.sqrt(m0), math.sqrt(ms)
    p = _p2(stats.chi2.cdf(ms * nu / m0, nu), stats.chi2.sf(ms * nu / m0, nu))
    if transform is not None:
        ana, got, lo, hi = (transform(v) for v in (ana, got, lo, hi))
    return _row(group, quantity, loc, ana, got, lo, hi, unit, f"chi-square, {nu:.0f} dof (record)", p)


def _row(group, quantity, location, ana, logged, lo, hi, unit, how, p=None, family=True):
    judged = bool(np.isfinite(lo) and np.isfinite(hi))
    ok = bool(lo <= logged <= hi) if judged else None
    return {"group": group, "quantity": quantity, "location": location, "analytic": float(ana), "logged": float(logged),
            "ci_lo": float(lo) if judged else None, "ci_hi": float(hi) if judged else None,  # None: valid JSON
            "unit": unit, "interval": how, "passed": ok,
            "p_value": None if p is None else float(p), "in_family": bool(family and p is not None)}


def compare_indices(log, res, *, confidence: float = 0.99, window_s: float = COMFORT_WINDOW_S,
                    points: dict | None = None, wheels=(1, 2, 3, 4)) -> dict:
    """Comfort and safety figures of a log against the analytic spectra.

    Each row has an interval for the logged value at ``confidence`` and a two-sided p-value.
    The record's verdict is family-wise (Bonferroni over the ``m`` rows with their own
    statistic; valid however the rows depend on each other, e.g. the four wheels of one run):
    it fails when some p-value is below ``(1 - confidence) / m``, so a correct model fails
    with probability at most ``1 - confidence``.

    Parameters
    ----------
    log : SignalLog
        With ``carbody.bounce.acc``, ``carbody.pitch.acc`` and ``contact<j>.force``.
    res : RandomResponse or MovingResponse
        Analytic response (``f``, ``psd``, ``csd``, ``system``) on a grid covering the log's
        synthesis band, and nothing outside it (the log holds no power there). A moving-frame
        result (one with ``lines``, :func:`analytic_for_log` of a ``moving`` log) makes every
        channel lose its sleeper-passing lines ``p f_s < 0.45 fs`` (least-squares fit) before
        the figures, which then judge the random part against the time-averaged spectra; rows
        ``force_rms_with_lines`` (raw record), ``dq_q_rms_with_lines`` and ``force_line_amp``
        (the largest predicted line) judge the lines.
    confidence : float
        Coverage of each interval, and 1 - the family-wise false-alarm rate.
    window_s : float
        Cc window [s].
    points : dict of str to float, optional
        Floor points (default :func:`freqsolver.comfort.floor_points`).
    wheels : sequence of int

    Returns
    -------
    dict
        ``rows`` (each: group, quantity, location, analytic, logged, ci_lo, ci_hi, unit,
        interval, passed, p_value, in_family; ci_lo, ci_hi and passed are None for a figure
        reported but not judged), ``analytic`` (which solution), ``lines_removed_hz``,
        ``n_failed`` (rows outside their interval),
        ``n_judged``, ``n_family``, ``min_p``, ``p_threshold``, ``passed``, ``duration_s``,
        ``confidence``, ``fs_hz``.
    """
    alpha = 1 - confidence
    f = np.asarray(res.f, dtype=float)
    sig0 = log.signal("carbody.bounce.acc")
    fs = 1e9 / sig0.dt_ns
    lines_rec: dict = {}
    z = _line_free(log, res, "carbody.bounce.acc", fs, lines_rec)
    b = _line_free(log, res, "carbody.pitch.acc", fs, lines_rec)
    T = z.size / fs
    pts = floor_points(res.system) if points is None else dict(points)
    rows = []
    w2 = {k: np.abs(weighting(k, f)) ** 2 for k in ("Wk", "Wb", "sperling")}  # the same at every floor point
    for loc, x in pts.items():
        a = z + x * b
        S = floor_psd(res, x)
        m0, var = window_ms_moments(f, S, a.size / fs)  # m0 serves the crossings below as well
        rows.append(_rms_row("comfort", "acc_rms", loc, m0, var, a, alpha, "m/s^2"))
        for wname, q in (("Wk", "iso2631_wk_rms"), ("Wb", "en12299_wb_rms"), ("sperling", "sperling_wz")):
            y = apply_weighting(a, wname, fs)
            if y.size < fs * MIN_WEIGHTED_S:  # too short once the filter transient is dropped
                continue
            Sw = w2[wname] * S
            sp = wname == "sperling"
            rows.append(_rms_row("comfort", q, loc, *window_ms_moments(f, Sw, y.size / fs), y, alpha,
                                 "-" if sp else "m/s^2", transform=sperling_wz if sp else None))
            if wname != "Wb":
                continue
            cc = np.sort(window_rms(y, fs, window_s))
            n = cc.size
            if n < 2:  # no order statistic to judge
                continue
            mean, var = window_ms_moments(f, Sw, window_s)
            nu = 2 * mean**2 / var
            Finv = lambda p: float(cc_quantile(p, mean, var))  # noqa: E731
            for qq, name, scale in ((0.5, "cc_p50", 1.0), (0.95, "cc_p95", 1.0), (0.95, "nmv_z", 6.0)):
                k = max(1, int(math.ceil(qq * n)))
                emp = float(cc[k - 1])
                blo, bhi = stats.beta.ppf([alpha / 2, 1 - alpha / 2], k, n - k + 1)
                U = stats.chi2.cdf(emp**2 * nu / mean, nu)
                rows.append(_row("comfort", name, loc, scale * Finv(qq), scale * emp, scale * Finv(blo),
                                 scale * Finv(bhi), "m/s^2" if scale == 1 else "-",
                                 f"order statistic {k} of {n} windows (beta)",
                                 _p2(stats.beta.cdf(U, k, n - k + 1), stats.beta.sf(U, k, n - k + 1)),
                                 family=name != "nmv_z"))  # N_MV,z = 6 x cc_p95: the same statistic
        m2 = float(np.trapezoid(f**2 * S, f))
        _crossings(rows, "comfort", "acc", loc, a, m0, m2, T, alpha, "m/s^2", levels=(0.0, 1.0),
                   law=max_law(f, S, T, dt=1 / fs))
    P0 = res.system.static_wheel_load
    for j in wheels:
        name = f"contact{j}.force"
        fj = _line_free(log, res, name, fs, lines_rec)
        S = res.psd(name)
        loc = f"wheel{j}"
        m0, var = window_ms_moments(f, S, fj.size / fs)  # shared by force_rms, the line rows and the crossings
        r = _rms_row("safety", "force_rms", loc, m0, var, fj, alpha, "N")
        rows.append(r)
        rows.append(_row("safety", "dq_q_rms", loc, r["analytic"] / P0, r["logged"] / P0, r["ci_lo"] / P0,
                         r["ci_hi"] / P0, "-", r["interval"], r["p_value"], family=False))  # = force_rms / P0
        if name in lines_rec:
            _line_rows(rows, loc, lines_rec[name], f, S, m0, var, P0, alpha)
        m2 = float(np.trapezoid(f**2 * S, f))
        _crossings(rows, "safety", "force", loc, fj, m0, m2, T, alpha, "N", levels=(0.0, 1.0, 2.0),
                   law=max_law(f, S, T, dt=1 / fs))
        # contact loss: episodes of f < -P0 are down-crossings of -P0 (up-crossings of P0 by -f), Poisson
        mu = float(rice_rate(m0, m2, P0)) * T
        lo_c, hi_c = stats.poisson.ppf([alpha / 2, 1 - alpha / 2], mu)
        cnt = upcrossings(-fj, P0)
        rows.append(_row("safety", "contact_loss_count", loc, mu, cnt, lo_c, hi_c, "-",
                         "Poisson count of f < -P0 episodes",
                         _p2(stats.poisson.cdf(cnt, mu), stats.poisson.sf(cnt - 1, mu))))
        frac = float(np.mean(fj < -P0))
        p_ana = float(stats.norm.cdf(-P0 / math.sqrt(m0)))
        tau_bar = p_ana / float(rice_rate(m0, m2, P0)) if mu > 0 else 0.0  # Rice: mean length of an excursion
        rows.append(_row("safety", "p_contact_loss", loc, p_ana, frac, 0.0, hi_c * tau_bar / T, "-",
                         "Poisson episode count x mean excursion length"))
    fam = [r for r in rows if r["in_family"]]
    min_p = min(r["p_value"] for r in fam)
    thr = alpha / len(fam)
    moving = hasattr(res, "lines")
    return {"rows": rows, "analytic": "moving frame (freqsolver.moving)" if moving else "stationary (freqsolver.solve)",
            "lines_removed_hz": sorted({float(x) for rec in lines_rec.values() for x in rec["f_hz"]}),
            "n_failed": sum(1 for r in rows if r["passed"] is False),
            "n_judged": sum(1 for r in rows if r["passed"] is not None), "n_family": len(fam), "min_p": float(min_p),
            "p_threshold": float(thr), "passed": bool(min_p >= thr), "duration_s": T, "confidence": confidence,
            "fs_hz": fs}


def _line_free(log, res, name: str, fs: float, rec: dict) -> np.ndarray:
    """A logged channel, without the sleeper-passing lines when ``res`` is a moving-frame result.

    Every line ``p f_s`` below ``LINE_FIT_FRACTION fs`` is fitted jointly by Hann-weighted least
    squares, as the band comparison does (:func:`verify.moving_frame.fit_lines`: a plain fit leaks
    the car body's 1-2 Hz motion into the lines), and subtracted, predicted or not (the twin also
    holds the small higher orders the solver leaves out); ``rec[name]`` keeps the fit.
    """
    x = np.asarray(log.signal(name).values, dtype=float)
    if not hasattr(res, "lines") or not res.f_s > 0:
        return x
    from .moving_frame import LINE_WINDOW, fit_lines, window_enbw

    f_s = float(res.f_s)
    fl = np.arange(1, int(LINE_FIT_FRACTION * fs / f_s) + 1) * f_s
    A_est, resid = fit_lines(x, fs, fl, LINE_WINDOW)  # the band comparison's weighted fit (no leakage)
    f_pred, A_pred = res.lines(name)
    A_p = np.zeros(fl.size, complex)
    for fp, a in zip(f_pred, A_pred):
        k = int(round(fp / f_s)) - 1
        if 0 <= k < fl.size:
            A_p[k] = a
    rec[name] = {"f_hz": fl, "amp_pred": A_p, "amp_est": A_est, "ms_raw": float(np.mean(x**2)), "T": x.size / fs,
                 "enbw": window_enbw(LINE_WINDOW, x.size)}
    return resid


def _line_rows(rows, loc, rec, f, S, m0, var, P0, alpha):
    """Rows of the sleeper-passing lines of one wheel's force: the RMS with the lines (the figure an
    engineer signs off, against ``sqrt(m0 + sum |A|^2 / 2)``) and the first line's amplitude; ``m0``,
    ``var``: the random part's record moments (as :func:`_rms_row`)."""
    T = rec["T"]
    A2 = np.abs(rec["amp_pred"]) ** 2
    ms_l = float(np.sum(A2) / 2)
    # record mean square = random part + 2 mean(r s) + lines: the lines add their predicted mean square,
    # the cross term (zero mean) adds the variance sum |A|^2 S(f_l) / T (S one-sided; nil outside the
    # synthesis band); the sum is again matched to a scaled chi-square (Satterthwaite)
    var = var + float(np.sum(A2 * np.interp(rec["f_hz"], f, S, left=0.0, right=0.0)) / T)
    nu = 2 * m0**2 / var
    lo, hi = (math.sqrt(m0 * stats.chi2.ppf(q, nu) / nu + ms_l) for q in (alpha / 2, 1 - alpha / 2))
    u = max(rec["ms_raw"] - ms_l, 0.0) * nu / m0
    p = _p2(stats.chi2.cdf(u, nu), stats.chi2.sf(u, nu))
    ana, got = math.sqrt(m0 + ms_l), math.sqrt(rec["ms_raw"])
    rows.append(_row("safety", "force_rms_with_lines", loc, ana, got, lo, hi, "N",
                     f"chi-square, {nu:.0f} dof, + the predicted lines' mean square", p))
    rows.append(_row("safety", "dq_q_rms_with_lines", loc, ana / P0, got / P0, lo / P0, hi / P0, "-",
                     "force_rms_with_lines / P0", p, family=False))
    k = int(np.argmax(np.abs(rec["amp_pred"])))
    a_pred, a_est, f_l = abs(rec["amp_pred"][k]), abs(rec["amp_est"][k]), float(rec["f_hz"][k])
    if f[0] <= f_l <= f[-1]:  # a random background to judge the fitted amplitude against
        from .moving_frame import line_interval, line_pvalue

        S_bg = float(np.interp(f_l, f, S))
        llo, lhi = line_interval(a_pred, S_bg, T, 1 - alpha, rec["enbw"])
        pl = line_pvalue(a_est, a_pred, S_bg, T, rec["enbw"])
        how = f"line at {f_l:.4g} Hz, non-central chi-square (random background)"
    else:  # the analytic random part holds no power there: nothing in the record length to judge by
        llo, lhi, pl = math.nan, math.nan, None
        how = f"line at {f_l:.4g} Hz, outside the synthesis band: reported, not judged"
    rows.append(_row("safety", "force_line_amp", loc, a_pred, a_est, llo, lhi, "N", how, pl))


def _crossings(rows, group, what, loc, x, m0, m2, T, alpha, unit, levels, law):
    """Rows of the up-crossing counts (Poisson, Rice's rate) and of the largest values (``law``:
    :class:`freqsolver.extremes.MaxLaw` of the sampled record, Vanmarcke's clumping-corrected law)."""
    sigma = math.sqrt(m0)
    for k in levels:
        mu = float(rice_rate(m0, m2, k * sigma)) * T
        lo, hi = stats.poisson.ppf([alpha / 2, 1 - alpha / 2], mu)
        cnt = upcrossings(x, k * sigma)
        name = f"{what}_nu0" if k == 0 else f"{what}_nu_{k:g}sigma"
        rows.append(_row(group, name, loc, mu / T, cnt / T, lo / T, hi / T, "1/s", "Poisson count",
                         _p2(stats.poisson.cdf(cnt, mu), stats.poisson.sf(cnt - 1, mu))))
    nT = law.nu0T
    lo, med, hi = law.quantile([alpha / 2, 0.5, 1 - alpha / 2])
    judged = nT >= MIN_NU0T
    for name, v, how in ((f"{what}_max", float(np.max(x)), "median and range of the largest value"),
                         (f"{what}_min_neg", float(-np.min(x)), "the same for -x (forces: the largest unloading)")):
        U = float(law.cdf(v))
        if judged:
            rows.append(_row(group, name, loc, med, v, lo, hi, unit, how + f" (Vanmarcke, q = {law.q:.2f})",
                             _p2(U, 1 - U)))
        else:  # the asymptotic law does not hold for so few crossings: report, do not judge
            rows.append(_row(group, name, loc, med, v, math.nan, math.nan, unit,
                             f"not judged: nu0 T = {nT:.3g} < {MIN_NU0T:g} expected zero up-crossings"))


def indices_text(cmp: dict) -> str:
    """Plain-text table of :func:`compare_indices` output.

    Parameters
    ----------
    cmp : dict

    Returns
    -------
    str
    """
    lines = [f"{'quantity':<22s} {'location':<12s} {'analytic':>11s} {'logged':>11s} {'interval':>25s}  verdict"]
    for r in cmp["rows"]:
        v = {True: "ok", False: "FAIL", None: "-"}[r["passed"]]
        ci = "-" if r["ci_lo"] is None else f"[{r['ci_lo']:>10.4g}, {r['ci_hi']:>10.4g}]"
        lines.append(f"{r['quantity']:<22s} {r['location']:<12s} {r['analytic']:>11.4g} {r['logged']:>11.4g} "
                     f"{ci:>25s}  {v}")
    lines.append(f"{cmp['n_failed']} of {cmp['n_judged']} outside their {cmp['confidence']:.0%} intervals; "
                 f"family-wise: smallest p {cmp['min_p']:.3g} vs {cmp['p_threshold']:.3g} "
                 f"(Bonferroni over {cmp['n_family']}): {'PASS' if cmp['passed'] else 'FAIL'}")
    return "\n".join(lines)


def analytic_for_log(log, n: int | None = None):
    """The analytic response for a log: its system, its speed, on a log grid spanning exactly its
    synthesis band; the moving frame for a ``moving`` log.

    ``fixed`` (and imported) logs get the stationary solution on the time model's rail (``fe``,
    the same elements per bay). ``moving`` logs get :func:`freqsolver.solve` with
    ``frame="moving"`` (the exact rail; 2 Hermite elements per bay change band powers by
    < 0.22 %, :mod:`verify.moving_frame`): its time-averaged spectra are the random part of the
    log, and its ``lines`` the sleeper-passing lines, which :func:`compare_indices` fits and
    subtracts from the log (docs/comfort.md).

    Parameters
    ----------
    log : SignalLog
    n : int, optional
        Grid size; default 3000 (stationary) or 1000 (moving: 1.5-2 ms per frequency; 1000
        and 3000 points give indices within 1e-5).

    Returns
    -------
    RandomResponse or MovingResponse
    """
    from freqsolver import solve

    from .analytic import fe_system as _fe_system, system_from_log

    md = log.metadata
    v = float(md["speed_mps"])
    W1, W2 = (float(w) for w in md["synthesis_band_rad_per_m"].split(","))
    ne = int(md["elements_per_bay"])
    moving = md.get("mode") == "moving"
    n = (1000 if moving else 3000) if n is None else int(n)
    system = _fe_system(system_from_log(log), ne)
    f = np.geomspace(v * W1 / (2 * np.pi), v * W2 / (2 * np.pi), n)
    return solve(system, speed=v, f=f, frame="moving" if moving else "stationary")
