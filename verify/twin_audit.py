"""The twin's check of the idealisation audit: measured changes with intervals beside the predicted ones.

:func:`freqsolver.audit.audit` predicts, from the frequency solvers alone, what each idealisation of
the paper costs. Three of them the twin can run both ways (issue 17):

========================  ===============================================  ==================================
idealisation              reference twin run                               idealised twin run
========================  ===============================================  ==================================
``euler_bernoulli_rail``  fixed mode, Timoshenko rail elements             fixed mode, Hermite (Euler-Bernoulli)
``linear_contact``        fixed mode, Hertz with loss of contact           fixed mode, the linear spring ``kh``
``stationary_frame``      moving mode (the vehicle travels over sleepers)  fixed mode (the paper's frame)
========================  ===============================================  ==================================

Every pair is driven by the same irregularity (same seed, same synthesis), so most of the sampling
variability cancels in the ratio of band powers: the measured change

    dB = 10 log10(P_idealised / P_reference)

of a pair of fixed runs is estimated from the same Welch segments of the two logs and its interval
comes from a delete-a-block jackknife over those segments (:func:`paired_band_change`). The moving and
fixed logs see the same profile but through different records (the moving log's static-load lines
are fitted and removed first): that pair is the ``moving_vs_fixed`` table of
:func:`verify.pipeline.compare_logs`, inverted. The predicted change of each pair is computed on the
twin's own models (:func:`verify.pipeline._fe_system`: the twin's Hermite rail, the exact Timoshenko
span for Timoshenko elements), at the Welch bins each band covers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import signal as ss
from scipy import stats

from freqsolver.audit import AUDIT_CHANNELS
from freqsolver.errors import ModelInputError

__all__ = ["AGREE_REL", "AGREE_ABS_DB", "TWIN_CHECKS", "attach_audit", "frame_rows", "paired_band_change", "TwinAudit",
           "check_pairs"]

#: Idealisations the twin checks -> (reference run, idealised run): mode, rail model, contact law.
TWIN_CHECKS = {
    "euler_bernoulli_rail": ({"mode": "fixed", "rail": "timoshenko", "contact": "linear"},
                             {"mode": "fixed", "rail": "exact", "contact": "linear"}),
    "linear_contact": ({"mode": "fixed", "rail": "system", "contact": "hertz"},
                       {"mode": "fixed", "rail": "system", "contact": "linear"}),
    "stationary_frame": ({"mode": "moving", "rail": "system", "contact": "linear"},
                         {"mode": "fixed", "rail": "system", "contact": "linear"}),
}


#: A band's measured change *agrees* with the predicted one when the prediction lies in the interval
#: widened by ``AGREE_REL |predicted| + AGREE_ABS_DB``. Paired runs resolve changes of 0.001 dB, far finer
#: than the twin reproduces the solver in absolute terms (its band verdicts allow tens of per cent), so
#: "inside the interval" alone would fail bands over differences nobody uses: the audit's question is the
#: size of an effect, and 10 % of an effect (or 0.01 dB, 0.23 % of band power) is below what changes a
#: decision. Both figures are reported: ``inside`` (statistical) and ``agrees`` (within this tolerance).
AGREE_REL = 0.10
AGREE_ABS_DB = 0.01


def check_pairs(checks) -> tuple[str, ...]:
    """Validate a selection of :data:`TWIN_CHECKS` (order kept, duplicates dropped).

    Parameters
    ----------
    checks : iterable of str
        Keys of :data:`TWIN_CHECKS`.

    Returns
    -------
    tuple of str

    Raises
    ------
    ModelInputError
        An unknown check or none.
    """
    names = tuple(dict.fromkeys(checks))
    if not names:
        raise ModelInputError("checks", checks, f"one or more of {', '.join(TWIN_CHECKS)}")
    for c in names:
        if c not in TWIN_CHECKS:
            raise ModelInputError("checks", c, f"one of {', '.join(TWIN_CHECKS)}")
    return names


def paired_band_change(x_ref, x_ide, settings, bands, confidence: float = 0.99):
    """Band-power change between two records of the same input, with a jackknife interval.

    The two records are cut into the same Welch segments (``settings``); per band ``b`` the change is
    ``d = 10 log10(sum_k I_k / sum_k R_k)`` with ``R_k``, ``I_k`` the segment band powers of the
    reference and idealised records. Its interval is ``d +- t_nu s_J`` with ``s_J`` the
    delete-a-block jackknife standard error over ``B`` blocks of consecutive segments, each block as
    long as the segments overlap (2 segments at 50 % overlap), so that blocks are nearly independent,
    and ``nu`` the Satterthwaite degrees of freedom of ``s_J^2`` for block values of excess kurtosis
    ``kappa`` (:func:`_jackknife_dof`): ``nu = 2 / (2 / (B - 1) + kappa / B)``, ``B - 1`` for Gaussian
    blocks. A change the input does not share (e.g. a different input) widens the interval; a ratio
    constant over the band's bins gives a zero-width interval at the exact value.

    Parameters
    ----------
    x_ref, x_ide : array_like, shape (n,)
        Samples of the reference and idealised records at ``settings.fs`` (the same length; the
        shorter sets it).
    settings : verify.welch.WelchSettings
        Segmenting, window, discard.
    bands : sequence of verify.bands.Band
    confidence : float
        Two-sided confidence of the interval, in (0, 1).

    Returns
    -------
    db, lo, hi : ndarray, shape (nb,)
        Change and interval [dB] (NaN where fewer than 3 blocks or a zero power).
    n_blocks : int
    spans : ndarray, shape (nb, 2)
        Realised band edges of the Welch bins [Hz].
    """
    from .bands import band_bins
    from .welch import _prepare, n_segments

    if not 0 < confidence < 1:
        raise ModelInputError("confidence", confidence, "a level in (0, 1)")
    a = _prepare(x_ref, settings, "x_ref")
    b = _prepare(x_ide, settings, "x_ide")
    n = min(a.shape[-1], b.shape[-1])
    a, b = a[..., :n], b[..., :n]
    kw = dict(fs=float(settings.fs), window=settings.window_array(), nperseg=settings.nperseg,
              noverlap=settings.noverlap, detrend=settings.detrend, scaling="density", mode="psd", axis=-1)
    _, _, Sa = ss.spectrogram(a, **kw)  # (nf, K): the segments whose mean is verify.welch.welch's estimate
    _, _, Sb = ss.spectrogram(b, **kw)
    K = Sa.shape[-1]
    assert K == n_segments(settings, n)
    block = max(1, math.ceil(settings.nperseg / settings.step))
    groups = np.array_split(np.arange(K), K // block) if K // block >= 1 else [np.arange(K)]
    B = len(groups)
    nb = len(bands)
    db, lo, hi = np.full(nb, np.nan), np.full(nb, np.nan), np.full(nb, np.nan)
    spans = np.zeros((nb, 2))
    for i, band in enumerate(bands):
        j0, j1, f_lo, f_hi = band_bins(settings, band)
        spans[i] = f_lo, f_hi
        ra = Sa[j0:j1 + 1].sum(axis=0)
        rb = Sb[j0:j1 + 1].sum(axis=0)
        if not (ra.sum() > 0 and rb.sum() > 0):
            continue
        d = 10 * np.log10(rb.sum() / ra.sum())
        db[i] = d
        if B < 3:
            continue
        ga = np.array([ra[g].sum() for g in groups])
        gb = np.array([rb[g].sum() for g in groups])
        loo = 10 * np.log10((gb.sum() - gb) / (ga.sum() - ga))  # delete-a-block estimates
        se = math.sqrt((B - 1) / B * float(np.sum((loo - loo.mean()) ** 2)))
        tq = stats.t.ppf(0.5 + confidence / 2, _jackknife_dof(rb / rb.sum() - ra / ra.sum(), B, block))
        lo[i], hi[i] = d - tq * se, d + tq * se
    return db, lo, hi, B, spans


def _jackknife_dof(u, n_blocks: int, block: int) -> float:
    """Satterthwaite degrees of freedom of the delete-a-block jackknife variance.

    A band's segment powers are quadratic forms of the input, so its block values have a positive
    excess kurtosis ``kappa`` and ``s_J^2`` scatters more than ``chi^2_{B-1} / (B - 1)``: for
    independent blocks ``Var(s^2) / sigma^4 = 2 / (B - 1) + kappa / B`` (sample variance of ``B`` values),
    hence ``nu = 2 / (2 / (B - 1) + kappa / B)``. Measured on paired synthetic records (docs/audit.md):
    ``t_{B-1}`` covers 98.6 % at a nominal 99 % with 8 blocks (segment kurtosis ~1); ``t_nu`` 98.85 %.

    Parameters
    ----------
    u : ndarray, shape (K,)
        The change's linearisation per segment, ``I_k / sum I - R_k / sum R`` (its kurtosis is that of
        the segments' contributions; any common factor cancels).
    n_blocks : int
        ``B`` (>= 2).
    block : int
        Segments per block: ``kappa = kappa_segment / block`` (a sum of nearly independent segments).

    Returns
    -------
    float
        ``nu`` in ``[2 / (2 / (B - 1) + kappa / B), B - 1]``; ``B - 1`` where the segments do not vary
        (the kurtosis is then undefined and the interval has zero width anyway).
    """
    n = u.size
    c = u - u.mean()
    m2 = float(np.mean(c**2))
    if n < 4 or not m2 > 0:
        return float(n_blocks - 1)
    g2 = float(np.mean(c**4)) / m2**2 - 3.0
    k_seg = ((n + 1) * g2 + 6) * (n - 1) / ((n - 2) * (n - 3))  # the sample excess kurtosis G2 (less biased)
    kappa = max(0.0, k_seg) / block  # clipped at 0: a platykurtic estimate from K values is noise here
    return 2.0 / (2.0 / (n_blocks - 1) + kappa / n_blocks)


@dataclass(frozen=True)
class TwinAudit:
    """Measured and predicted changes of the idealisations the twin checks, from :func:`twin_audit`.

    Attributes
    ----------
    speed_kmh : float
        Speed [km/h].
    rows : list of dict
        One per check, channel and band: ``idealisation``, ``channel``, ``fc_hz``, ``f1_hz``, ``f2_hz``
        (the Welch bins' span), ``predicted_db`` (the twin pair's models), ``measured_db``, ``ci_lo_db``,
        ``ci_hi_db``, ``inside`` (the prediction inside the interval), ``agrees`` (inside the interval
        widened by :data:`AGREE_REL` and :data:`AGREE_ABS_DB`), ``audit_db`` (the fullest-model
        entry of :func:`freqsolver.audit.audit`, NaN where it has no such channel).
    confidence : float
    logs : dict
        Run name -> log path.
    seconds : float
        Wall time [s] (simulation and analysis).
    notes : dict
        Check -> how its interval was made.
    """

    speed_kmh: float
    rows: list
    confidence: float
    logs: dict = field(default_factory=dict)
    seconds: float = 0.0
    notes: dict = field(default_factory=dict)

    def summary(self) -> list[dict]:
        """Per check and channel: the band of largest predicted change, its measurement, and how many
        bands hold their prediction inside the interval.

        Returns
        -------
        list of dict
            ``idealisation``, ``channel``, ``fc_hz``, ``predicted_db``, ``measured_db``, ``ci_lo_db``,
            ``ci_hi_db``, ``inside``, ``agrees``, ``n_inside``, ``n_agree``, ``n_bands``.
        """
        out = []
        keys = dict.fromkeys((r["idealisation"], r["channel"]) for r in self.rows)
        for ide, ch in keys:
            rs = [r for r in self.rows if r["idealisation"] == ide and r["channel"] == ch
                  and np.isfinite(r["predicted_db"]) and np.isfinite(r["measured_db"])]
            if not rs:
                continue
            top = max(rs, key=lambda r: abs(r["predicted_db"]))
            judged = [r for r in rs if np.isfinite(r["ci_lo_db"])]
            out.append({"idealisation": ide, "channel": ch, "fc_hz": top["fc_hz"],
                        "predicted_db": top["predicted_db"], "measured_db": top["measured_db"],
                        "ci_lo_db": top["ci_lo_db"], "ci_hi_db": top["ci_hi_db"], "inside": top["inside"],
                        "agrees": top["agrees"], "n_inside": sum(bool(r["inside"]) for r in judged),
                        "n_agree": sum(bool(r["agrees"]) for r in judged), "n_bands": len(judged)})
        return out

    def to_csv(self, path: str | Path | None = None) -> str:
        """The rows as CSV with ``#`` provenance lines.

        Parameters
        ----------
        path : str or Path, optional
            Also write it there (atomically).

        Returns
        -------
        str
        """
        cols = ["idealisation", "channel", "fc_hz", "f1_hz", "f2_hz", "predicted_db", "measured_db",
                "ci_lo_db", "ci_hi_db", "inside", "agrees", "audit_db"]
        lines = [f"# verify audit: the twin's measured change 10 log10(P_idealised / P_reference) [dB] at "
                 f"{self.speed_kmh:g} km/h, {self.confidence:.3g} intervals; agrees: the prediction inside the "
                 f"interval widened by {AGREE_REL:g} |predicted| + {AGREE_ABS_DB:g} dB",
                 *(f"# {k}: {v}" for k, v in self.notes.items()), ",".join(cols)]
        for r in self.rows:
            lines.append(",".join(repr(float(r[c])) if isinstance(r[c], float) else str(r[c]) for c in cols))
        text = "\n".join(lines) + "\n"
        if path is not None:
            from freqsolver.io import atomic_write_text

            atomic_write_text(path, text)
        return text

    def to_dict(self) -> dict:
        """JSON-serialisable form (NaN as None)."""
        def clean(x):
            if isinstance(x, float):
                return None if x != x else x
            if isinstance(x, (np.floating, np.bool_)):
                return clean(x.item())
            return x

        return {"speed_kmh": self.speed_kmh, "confidence": self.confidence, "seconds": self.seconds,
                "logs": {k: str(v) for k, v in self.logs.items()}, "notes": dict(self.notes),
                "rows": [{k: clean(v) for k, v in r.items()} for r in self.rows],
                "summary": [{k: clean(v) for k, v in r.items()} for r in self.summary()]}

    def text(self) -> str:
        """Printable: per check and channel, the largest predicted change against the measured one."""
        lines = [f"the twin's check of the audit at {self.speed_kmh:g} km/h ({self.confidence:.0%} intervals; "
                 "dB = 10 log10(P_idealised / P_reference); per channel the band of largest predicted change; "
                 f"agrees: within the interval widened by {AGREE_REL:.0%} of the prediction + {AGREE_ABS_DB:g} dB):"]
        last = None
        for s in self.summary():
            if s["idealisation"] != last:
                last = s["idealisation"]
                lines.append(f"  {last}: {self.notes.get(last, '')}")
            ci = (f"[{s['ci_lo_db']:+.3f}, {s['ci_hi_db']:+.3f}]" if np.isfinite(s["ci_lo_db"]) else "[no interval]")
            lines.append(f"    {s['channel']:22s} {s['fc_hz']:6.3g} Hz  predicted {s['predicted_db']:+.3f}  measured "
                         f"{s['measured_db']:+.3f} {ci}  agrees in {s['n_agree']} of {s['n_bands']} bands "
                         f"(inside the interval in {s['n_inside']})")
        return "\n".join(lines)


def frame_rows(moving_vs_fixed: dict, channels=AUDIT_CHANNELS) -> list[dict]:
    """The ``stationary_frame`` rows from the ``moving_vs_fixed`` table of :func:`verify.pipeline.compare_logs`.

    Its ratio, interval and prediction are moving over fixed -- normalised by each record's logged input
    where the table has it (:mod:`verify.shared_input`), else raw; the audit's change is fixed (the
    idealised, stationary frame) over moving, so every figure is inverted (``-10 log10``, the interval's
    ends swapped).

    Parameters
    ----------
    moving_vs_fixed : dict
        Channel -> ``{"bands": [{"fc", "ratio_moving_over_fixed", "ci_lo", "ci_hi", "predicted"}, ...]}``.
    channels : sequence of str

    Returns
    -------
    list of dict
        Rows as :attr:`TwinAudit.rows` (no band edges: NaN).
    """
    rows = []
    for ch in channels:
        for r in (moving_vs_fixed.get(ch) or {}).get("bands", []):
            # the ratio normalised by each record's logged input (verify.shared_input) where there is one:
            # a stretch of profile both records saw is then no departure; else the raw ratio
            n = r.get("normalised") or {}
            ratio, lo_r, hi_r = ((n["ratio"], n["ci_lo"], n["ci_hi"]) if n else
                                 (r["ratio_moving_over_fixed"], r["ci_lo"], r["ci_hi"]))
            p = n.get("predicted", r.get("predicted", 0.0)) if n else r.get("predicted", 0.0)
            pred = -10 * math.log10(p) if p and p > 0 else math.nan
            m, lo, hi = (-10 * math.log10(x) for x in (ratio, hi_r, lo_r))
            rows.append(_row("stationary_frame", ch, r["fc"], math.nan, math.nan, pred, m, lo, hi))
    return rows


def _row(c, ch, fc, f1, f2, pred, m, lo, hi) -> dict:
    ok = np.isfinite(lo) and np.isfinite(hi) and np.isfinite(pred)
    tol = AGREE_REL * abs(pred) + AGREE_ABS_DB if ok else 0.0
    return {"idealisation": c, "channel": ch, "fc_hz": float(fc), "f1_hz": float(f1), "f2_hz": float(f2),
            "predicted_db": float(pred), "measured_db": float(m), "ci_lo_db": float(lo), "ci_hi_db": float(hi),
            "inside": bool(ok and lo <= pred <= hi), "agrees": bool(ok and lo - tol <= pred <= hi + tol),
            "audit_db": math.nan}


def attach_audit(rows: list, au, speed_kmh: float) -> None:
    """Fill each row's ``audit_db`` with the solver audit's fullest-model entry (same idealisation, channel,
    nearest speed and band centre within 5 %; NaN otherwise).

    Parameters
    ----------
    rows : list of dict
        :attr:`TwinAudit.rows`, changed in place.
    au : freqsolver.audit.Audit
    speed_kmh : float
    """
    iv = int(np.argmin(np.abs(np.asarray(au.speeds_kmh) - speed_kmh)))
    fcs = au.bands[:, 0]
    for r in rows:
        if r["idealisation"] in au.idealisations and r["channel"] in au.channels:
            k = int(np.argmin(np.abs(np.log(fcs / r["fc_hz"]))))
            if abs(math.log(fcs[k] / r["fc_hz"])) < 0.05:
                r["audit_db"] = float(au.db[au.idealisations.index(r["idealisation"]), iv,
                                            au.channels.index(r["channel"]), k])
