"""Figures of the validation report (the only ``verify`` module that imports matplotlib).

Every function here only *draws* arrays it is given: no statistics, no
interpolation, no file access. The numbers come from the comparison
(``summary.json`` and ``spectra.npz``, see :mod:`verify.report`).

Drawing uses matplotlib's object API with the Agg canvas
(:class:`matplotlib.figure.Figure` + ``FigureCanvasAgg``), never
``pyplot``: importing this module selects no backend and opens no window,
so it works headless and leaves a user's interactive backend alone.

- :func:`new_figure`: a figure of one or more axes, sized for the report.
- :func:`psd_comparison`: analytic PSD line, Welch estimate, its shaded
  confidence band and the geometric-filter valley markers.
- :func:`band_ratio_plot`: band power ratio time/analytic with its interval
  per 1/3-octave band; failed bands in red.
- :func:`moving_vs_fixed_plot`: the ``moving``/``fixed`` band power ratio
  in dB, significant bands filled.
- :func:`figure_png`: PNG bytes of a figure (the figure is closed).
- :func:`axis_scales`: which axes are logarithmic for a channel.

Speed (the report draws ~30 figures within its ~2 s budget): tick labels
and units are plain text (``(m/s²)²/Hz``), never mathtext; legends are
drawn as coloured key texts above the axes; a report reuses one figure
per kind of plot (:func:`reset_axes`), and :class:`PngRenderer` redraws
only the data when the frame (limits, ticks, labels) is unchanged, which
is why the PSD and band-ratio limits are snapped to a coarse grid.
"""

from __future__ import annotations

import functools
import math
import io
import re
import sys
from typing import Mapping, Sequence

import matplotlib
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.textpath import TextToPath
from matplotlib.ticker import FixedLocator, FuncFormatter, NullLocator
from matplotlib.transforms import offset_copy
import numpy as np

from freqsolver import channels as vocab

from .bands import nominal_frequency

__all__ = [
    "running_safety_plot", "SafetyFigures",
    "new_figure", "reset_axes", "PngRenderer", "psd_comparison", "band_ratio_plot", "moving_vs_fixed_plot",
    "figure_png",
    "axis_scales", "unit_text", "DPI",
]

DPI = 80  # report figures: 6.4 x 3.3 in -> 512 x 264 px
_FIGSIZE = (6.4, 3.3)
_LOG_DECADES = 6.0  # a log PSD axis shows at most this many decades below the highest value
#                    (the geometric-filter valleys go deeper; they are marked by vertical lines)
_STYLE = {
    "font.size": 9.0, "axes.titlesize": 9.5, "axes.labelsize": 9.0, "legend.fontsize": 7.5,
    "xtick.labelsize": 8.0, "ytick.labelsize": 8.0, "axes.linewidth": 0.7, "lines.linewidth": 1.0,
    "legend.framealpha": 0.85, "legend.borderpad": 0.3, "legend.handlelength": 1.6,
}
_MODE_STYLE = {  # marker, colour, x shift (so two modes on one axes do not overlap)
    "fixed": ("o", "#1f5fa8", 0.985),
    "moving": ("s", "#d07a12", 1.015),
}
_FAIL_COLOUR = "#c0162b"
_KEY_PT = 7.5
_KEY_GAP_PT = 10.0
_TEXT_TO_PATH = TextToPath()
_MODE_CHAR = {"o": "●", "s": "■", "D": "◆"}  # key symbols: filled = passed, open = failed
_OPEN_CHAR = {"o": "○", "s": "□", "D": "◇"}
_SUPERSCRIPT = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
_VALLEY_COLOURS = ("0.45", "#7a4fa0", "#2a8a6a")


def unit_text(unit: str) -> str:
    """A unit string with plain-text superscripts: ``(m/s^2)^2/Hz`` -> ``(m/s²)²/Hz``.

    Parameters
    ----------
    unit : str
        Unit as written by :func:`freqsolver.channels.psd_unit`.

    Returns
    -------
    str
    """
    return re.sub(r"\^(-?\d+)", lambda m: m.group(1).translate(_SUPERSCRIPT), unit)


def axis_scales(channel: str) -> tuple[str, str]:
    """Axis scales for a channel's PSD: ``(xscale, yscale)``.

    Track quantities (rail, sleeper, ballast) and wheel-rail forces have
    their energy at tens of Hz and are shown on a linear frequency axis with
    a log PSD axis, like the paper's force and rail panels; everything else
    (vehicle motions, the irregularity) spans decades in both and is log-log.

    Parameters
    ----------
    channel : str
        Channel name.

    Returns
    -------
    tuple of str
        ``("linear", "log")`` or ``("log", "log")``.
    """
    try:
        grp = vocab.group(channel)
    except ValueError:
        return "log", "log"
    return ("linear", "log") if grp in ("contact", "rail", "sleeper", "ballast") else ("log", "log")


def _psd_label(channel: str) -> str:
    try:
        return f"PSD [{unit_text(vocab.psd_unit(channel))}]"
    except ValueError:
        return "PSD"


def _plain(x, _pos=None) -> str:
    """Tick label without mathtext: 1, 2.5, 10, 1e-5."""
    if x == 0:
        return "0"
    ax = abs(x)
    if 1e-3 <= ax < 1e4:
        return f"{x:g}"
    return f"{x:.0e}".replace("e-0", "e-").replace("e+0", "e").replace("e+", "e")


def new_figure(nrows: int = 1, ncols: int = 1, *, size: tuple[float, float] | None = None, dpi: int = DPI):
    """A figure on an Agg canvas with ``nrows x ncols`` axes, in the report's style.

    Parameters
    ----------
    nrows, ncols : int
        Axes grid.
    size : (float, float), optional
        Figure size in inches; default 6.4 x 3.3 per axes row.
    dpi : int
        Resolution used by :func:`figure_png`.

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : Axes or ndarray of Axes
        A single Axes for a 1 x 1 grid.
    """
    if size is None:
        size = (_FIGSIZE[0], _FIGSIZE[1] * nrows)
    with matplotlib.rc_context(_STYLE):
        fig = Figure(figsize=size, dpi=dpi)
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=True)
        fig.subplots_adjust(left=0.125, right=0.975, bottom=0.15 / nrows, top=1 - 0.09 / nrows,
                            hspace=0.45, wspace=0.25)
    return fig, axes


def reset_axes(ax) -> None:
    """Remove everything a previous plot drew on ``ax``, keeping the axes and its tick objects.

    Redrawing on a reset axes is much cheaper than on a new figure (tick
    objects are matplotlib's most expensive part), which is how the report
    draws many figures of the same kind quickly.

    Parameters
    ----------
    ax : matplotlib Axes
        Axes to wipe: lines, collections, patches, texts, images, containers and legend.
    """
    for group in (ax.lines, ax.collections, ax.patches, ax.texts, ax.images):
        for artist in list(group):
            artist.remove()
    ax.containers.clear()
    if ax.get_legend() is not None:
        ax.get_legend().remove()
    ax._railvib_key = []
    ax._railvib_failed_key = False
    ax.relim()
    ax.ignore_existing_data_limits = True
    ax.set_autoscale_on(True)


def _title(ax, text: str) -> None:
    """Title at the top left, as a plain text (``set_title`` re-measures every tick label to place itself)."""
    ax.text(0.0, 1.018, text, transform=ax.transAxes, ha="left", va="bottom", fontsize=9.5,
            fontweight="bold", color="#1d232b")


@functools.lru_cache(maxsize=256)
def _text_width_pt(text: str, size: float) -> float:
    """Width of a plain text in DejaVu Sans at ``size`` points (font metrics, no drawing)."""
    w, _h, _d = _TEXT_TO_PATH.get_text_width_height_descent(text, FontProperties(size=size), ismath=False)
    return float(w)


def _add_key(ax, text: str, colour: str, last: bool = False) -> None:
    """Append one legend item, as coloured text, to the row right-aligned in the strip above the axes.

    A real ``legend`` costs a third of a figure's drawing time; these texts
    are cheap. The row reads left to right in the order items were added.
    """
    items = getattr(ax, "_railvib_key", None)
    if items is None:
        items = ax._railvib_key = []
    new = ax.text(1.0, 1.018, text, transform=ax.transAxes, ha="right", va="bottom", fontsize=_KEY_PT,
                  color=colour)
    new._railvib_last = last
    items.append(new)
    items.sort(key=lambda t: t._railvib_last)  # stable: items marked last stay at the end
    used = 0.0
    for t in reversed(items):
        t.set_transform(offset_copy(ax.transAxes, ax.figure, x=-used, units="points"))
        used += _text_width_pt(t.get_text(), _KEY_PT) + _KEY_GAP_PT


def _set_scales(ax, xscale: str, yscale: str) -> None:
    if ax.get_xscale() != xscale:
        ax.set_xscale(xscale)
    if ax.get_yscale() != yscale:
        ax.set_yscale(yscale)


def _axes(ax):
    if ax is None:
        _fig, ax = new_figure()
    return ax


def _style_log_axis(axis, lo: float, hi: float) -> None:
    """Few labelled ticks on a log axis, no minor ticks: 1-2-5 steps over up to 3 decades,
    every decade (or every other one) beyond."""
    axis.set_major_formatter(FuncFormatter(_plain))
    axis.set_minor_locator(NullLocator())
    if not (np.isfinite(lo) and np.isfinite(hi) and 0 < lo < hi):
        return
    d0, d1 = int(np.floor(np.log10(lo))), int(np.ceil(np.log10(hi)))
    if d1 - d0 <= 3:
        ticks = [m * 10.0 ** d for d in range(d0, d1 + 1) for m in (1, 2, 5)]
    else:
        step = 1 if d1 - d0 <= 6 else 2
        ticks = [10.0 ** d for d in range(d0 - d0 % step, d1 + 1, step)]
    axis.set_major_locator(FixedLocator([t for t in ticks if lo <= t * (1 + 1e-9) and t <= hi * (1 + 1e-9)]))


def _positive(a: np.ndarray) -> np.ndarray:
    a = np.asarray(a, dtype=float)
    return a[np.isfinite(a) & (a > 0)]


_MOVING_COLOUR = "#c0392b"


def psd_comparison(f_ana, psd_ana, f, psd, ci_lo, ci_hi, *, channel: str, mode: str,
                   valleys=None, ax=None, f_range: Sequence[float] | None = None,
                   confidence: float | None = None, psd_moving=None):
    """Analytic PSD, Welch estimate with its confidence band, and valley markers, on one axes.

    Parameters
    ----------
    f_ana, psd_ana : array_like
        Frequency solver grid [Hz] and its PSD (the analytic line).
    f, psd : array_like
        Welch frequencies [Hz] and estimate.
    ci_lo, ci_hi : array_like
        Per-bin confidence interval of the true PSD (shaded), same shape as ``psd``.
    channel : str
        Channel name (title, units, axis scales via :func:`axis_scales`).
    mode : str
        ``"fixed"`` or ``"moving"`` (title).
    valleys : sequence of float or mapping of str to sequence of float, optional
        Geometric-filter valley frequencies [Hz], drawn as vertical dotted
        lines; a mapping draws one labelled family per key.
    ax : matplotlib Axes, optional
        Axes to draw on; default a new :func:`new_figure`.
    f_range : (float, float), optional
        Frequency range shown [Hz]; default the Welch frequencies' positive range.
    confidence : float, optional
        Confidence level of the interval, for the legend (e.g. 0.99).
    psd_moving : array_like, optional
        Moving-frame PSD on ``f_ana`` (a ``moving`` log's reference, drawn in red); ``psd_ana``
        is then the stationary solution it replaces (grey, dashed).

    Returns
    -------
    matplotlib Axes
    """
    ax = _axes(ax)
    f_ana, psd_ana = np.asarray(f_ana, float), np.asarray(psd_ana, float)
    f, psd = np.asarray(f, float), np.asarray(psd, float)
    ci_lo, ci_hi = np.asarray(ci_lo, float), np.asarray(ci_hi, float)
    xscale, yscale = axis_scales(channel)
    if f_range is None:
        fp = f[f > 0]
        f_range = (float(fp.min()), float(fp.max())) if fp.size else (1.0, 100.0)
    lo, hi = float(f_range[0]), float(f_range[1])
    # draw only what is inside the range (plus the neighbouring bins, so lines reach the edges)
    def window(x):
        idx = np.flatnonzero((x >= lo) & (x <= hi))
        if idx.size == 0:
            return slice(0, 0)
        return slice(max(idx[0] - 1, 0), min(idx[-1] + 2, x.size))
    wa, ww = window(f_ana), window(f)
    with matplotlib.rc_context(_STYLE):
        level = f"{100 * confidence:g} % interval" if confidence else "confidence interval"
        drawn_valleys = False
        ax.fill_between(f[ww], ci_lo[ww], ci_hi[ww], color="#1f5fa8", alpha=0.22, lw=0,
                        label=f"Welch {level}")
        # above the analytic line (zorder 2.5 > 2): where the two agree the thin estimate stays visible
        ax.plot(f[ww], psd[ww], color="#1f5fa8", lw=0.8, zorder=2.5, label="Welch estimate (timesim)")
        if psd_moving is None:
            ax.plot(f_ana[wa], psd_ana[wa], color="black", lw=1.3, label="analytic (freqsolver)")
        else:
            psd_moving = np.asarray(psd_moving, float)
            ax.plot(f_ana[wa], psd_ana[wa], color="0.45", lw=1.0, ls=(0, (4, 2)), label="stationary (paper's method)")
            ax.plot(f_ana[wa], psd_moving[wa], color=_MOVING_COLOUR, lw=1.3, label="moving frame (freqsolver.moving)")
        if valleys is not None:
            families = valleys.items() if isinstance(valleys, Mapping) else [("geometric-filter valleys", valleys)]
            for k, (label, freqs) in enumerate(families):
                fv = np.asarray(list(freqs), float)
                fv = fv[(fv >= lo) & (fv <= hi)]
                if fv.size:
                    drawn_valleys = True
                    segs = np.stack([np.column_stack([fv, np.zeros_like(fv)]),
                                     np.column_stack([fv, np.ones_like(fv)])], axis=1)
                    ax.add_collection(LineCollection(segs, transform=ax.get_xaxis_transform(),
                                                     colors=_VALLEY_COLOURS[k % 3], linestyles=(0, (2, 2)),
                                                     linewidths=0.7, label=label), autolim=False)
        _set_scales(ax, xscale, yscale)
        ax.set_xlim(lo, hi)
        extra = [] if psd_moving is None else [_positive(psd_moving[wa])]
        vals = np.concatenate([_positive(psd_ana[wa]), _positive(psd[ww]), _positive(ci_hi[ww]), *extra])
        if yscale == "log" and vals.size:
            # limits on a half-decade grid, so that figures of similar data share their frame
            # (PngRenderer then redraws only the data)
            top = 10 ** (np.ceil(2 * np.log10(float(vals.max()) * 1.3)) / 2)
            floor = np.concatenate([_positive(psd_ana[wa]), _positive(ci_lo[ww])])
            low = float(floor.min()) / 1.3 if floor.size else top * 1e-6
            bottom = 10 ** (np.floor(2 * np.log10(max(low, top * 10 ** -_LOG_DECADES))) / 2)
            ax.set_ylim(bottom, top)
            _style_log_axis(ax.yaxis, bottom, top)
        if xscale == "log":
            _style_log_axis(ax.xaxis, lo, hi)
        ax.grid(True, which="major", color="0.88", lw=0.5)
        ax.set_axisbelow(True)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(_psd_label(channel))
        _title(ax, f"{channel} · {mode}")
        if psd_moving is None:
            _add_key(ax, "— analytic", "black")
        else:
            _add_key(ax, "— moving frame", _MOVING_COLOUR)
            _add_key(ax, "-- stationary", "0.45")
        _add_key(ax, f"— Welch, {level}" if psd_moving is None else "— Welch", "#1f5fa8")
        if drawn_valleys:
            _add_key(ax, "┆ valleys", _VALLEY_COLOURS[0])
    return ax


def _intervals(ax, x, y, lo, hi, *, marker: str, colour: str, ms: float, lw: float, mfc=None, label=None,
               alpha: float = 1.0, caps: bool = True) -> None:
    """Points with vertical interval bars (a light ``errorbar``: one LineCollection, no autoscaling)."""
    x, y, lo, hi = (np.asarray(v, float) for v in (x, y, lo, hi))
    segs = np.stack([np.column_stack([x, lo]), np.column_stack([x, hi])], axis=1)
    segs = segs[np.isfinite(segs).all(axis=(1, 2))]
    ax.add_collection(LineCollection(segs, colors=colour, linewidths=lw, alpha=alpha, zorder=2), autolim=False)
    if caps and segs.size:
        ax.plot(segs[:, :, 0].ravel(), segs[:, :, 1].ravel(), "_", ms=ms * 0.9, mew=lw, color=colour,
                alpha=alpha, zorder=2)
    ax.plot(x, y, marker, ms=ms, color=colour, mfc=mfc or colour, mew=1.2 if mfc else 0.5, lw=0, zorder=3,
            label=label)


def band_ratio_plot(bands: Sequence[Mapping], *, channel: str, mode: str, ax=None, annotate: bool = True):
    """Band power ratio time/analytic with its interval per band, a line at 1, failed bands in red.

    Call it twice on one axes to show both modes: each mode has its own
    marker (circles ``fixed``, squares ``moving``) and a small x shift.

    Parameters
    ----------
    bands : sequence of mapping
        The ``bands`` list of a channel in ``summary.json``: each with ``fc``,
        ``ratio``, ``ci_lo``, ``ci_hi`` and ``passed``.
    channel : str
        Channel name (title).
    mode : str
        ``"fixed"`` or ``"moving"`` (marker, legend).
    ax : matplotlib Axes, optional
        Axes to draw on; default a new :func:`new_figure`.
    annotate : bool
        Write the centre frequency above each failed band.

    Returns
    -------
    matplotlib Axes
    """
    ax = _axes(ax)
    fresh = not (ax.lines or ax.collections)  # a second call (other mode) widens the limits
    marker, colour, shift = _MODE_STYLE.get(mode, ("D", "#2a8a6a", 1.0))
    fc = np.array([b["fc"] for b in bands], float) * shift
    r = np.array([_num(b.get("ratio")) for b in bands], float)
    lo = np.array([_num(b.get("ci_lo")) for b in bands], float)
    hi = np.array([_num(b.get("ci_hi")) for b in bands], float)
    ok = np.array([bool(b.get("passed")) for b in bands], bool)
    with matplotlib.rc_context(_STYLE):
        if fresh:
            ax.axhline(1.0, color="black", lw=0.9, zorder=1)
        if ok.any():
            _intervals(ax, fc[ok], r[ok], lo[ok], hi[ok], marker=marker, colour=colour, ms=3.5, lw=0.9,
                       label=f"{mode}: passed")
        if (~ok).any():
            _intervals(ax, fc[~ok], r[~ok], lo[~ok], hi[~ok], marker=marker, colour=_FAIL_COLOUR, ms=5, lw=1.3,
                       mfc="white", label=f"{mode}: FAILED (1 outside interval)")
            # nominal band names ("12.5", not "12.5893 Hz"; the axis gives the unit); neighbouring
            # failed bands (third octaves lie ~5 mm apart) alternate between two heights so they do not overlap
            tops = np.where(np.isfinite(hi[~ok]), hi[~ok], r[~ok])
            for i, (x, y) in enumerate(zip(fc[~ok] if annotate else (), tops)):
                ax.annotate(f"{nominal_frequency(x / shift):g}", (x, y), xytext=(0, 3 + 8 * (i % 2)),
                            textcoords="offset points", ha="center", va="bottom", fontsize=7, color=_FAIL_COLOUR)
        _set_scales(ax, "log", "log")
        finite = np.concatenate([v[np.isfinite(v) & (v > 0)] for v in (lo, hi, r)] + [np.array([1.0])])
        old = (1.0, 1.0) if fresh else ax.get_ylim()
        # symmetric limits from a short list (figures then share their frame, see PngRenderer);
        # the annotations of failed bands need headroom above the highest interval
        need = max(1.0 / min(float(finite.min()), old[0]), float(finite.max()) * (1.4 if annotate else 1.1), old[1])
        span = next((v for v in (2.0, 3.0, 5.0, 10.0, 30.0, 100.0) if v >= need), need)
        ymin, ymax = 1.0 / span, span
        ax.set_ylim(ymin, ymax)
        ticks = [t for t in (0.01, 0.03, 0.1, 0.2, 0.3, 0.5, 0.7, 1.0, 1.4, 2.0, 3.0, 5.0, 10.0, 30.0, 100.0)
                 if ymin * 0.999 <= t <= ymax * 1.001]
        if len(ticks) > 9:
            ticks = [t for t in ticks if t not in (0.7, 1.4, 0.3, 3.0)]
        ax.yaxis.set_major_locator(FixedLocator(ticks))
        ax.yaxis.set_major_formatter(FuncFormatter(_plain))
        ax.yaxis.set_minor_locator(NullLocator())
        if fc.size:
            x0, x1 = float(np.min(fc)) / 1.25, float(np.max(fc)) * 1.25
            if not fresh:
                ox0, ox1 = ax.get_xlim()
                x0, x1 = min(x0, ox0), max(x1, ox1)
            ax.set_xlim(x0, x1)
            _style_log_axis(ax.xaxis, x0, x1)
        ax.grid(True, which="major", color="0.88", lw=0.5)
        ax.set_axisbelow(True)
        ax.set_xlabel("band centre frequency [Hz]")
        ax.set_ylabel("band power ratio time/analytic")
        if fresh:
            _title(ax, f"{channel} · band power ratio")
        _add_key(ax, f"{_MODE_CHAR.get(marker, '◆')} {mode}", colour)
        if (~ok).any() and not getattr(ax, "_railvib_failed_key", False):
            _add_key(ax, f"{_OPEN_CHAR.get(marker, '◇')} failed band", _FAIL_COLOUR, last=True)
            ax._railvib_failed_key = True
    return ax


def moving_vs_fixed_plot(bands_by_channel: Mapping[str, Sequence[Mapping]], *, ax=None):
    """``moving``/``fixed`` band power ratio in dB with its interval, one line per channel.

    Filled markers are bands where the difference is significant, open
    markers bands where it is not.

    Parameters
    ----------
    bands_by_channel : mapping of str to sequence of mapping
        Channel -> the ``bands`` list of ``summary["moving_vs_fixed"][channel]``:
        each with ``fc``, ``ratio_moving_over_fixed``, ``ci_lo``, ``ci_hi``
        (ratios, not dB) and ``significant``; where a band has ``normalised`` (the ratio of each
        record's gain over its logged input, :mod:`verify.shared_input`), that ratio and interval are
        drawn and the raw ratio is marked with a faint cross.
    ax : matplotlib Axes, optional
        Axes to draw on; default a new :func:`new_figure`.

    Returns
    -------
    matplotlib Axes
    """
    ax = _axes(ax)
    colours = ("#1f5fa8", "#d07a12", "#2a8a6a", "#c0162b", "#7a4fa0", "#8c564b", "#e377c2", "#555555",
               "#bcbd22", "#17becf")
    with np.errstate(divide="ignore", invalid="ignore"), matplotlib.rc_context(_STYLE):
        ax.axhline(0.0, color="black", lw=0.9, zorder=1)
        xs, ys = [], []
        for k, (ch, bands) in enumerate(bands_by_channel.items()):
            c = colours[k % len(colours)]
            fc = np.array([b["fc"] for b in bands], float) * (1 + 0.012 * (k - len(bands_by_channel) / 2))
            # the input-normalised ratio where the summary has one (verify/shared_input.py), else the raw one
            shown = [b.get("normalised") or {"ratio": b.get("ratio_moving_over_fixed"), "ci_lo": b.get("ci_lo"),
                                             "ci_hi": b.get("ci_hi")} for b in bands]
            db = 10 * np.log10(np.array([_num(s.get("ratio")) for s in shown], float))
            lo = 10 * np.log10(np.array([_num(s.get("ci_lo")) for s in shown], float))
            hi = 10 * np.log10(np.array([_num(s.get("ci_hi")) for s in shown], float))
            sig = np.array([bool(b.get("significant")) for b in bands], bool)
            if any("normalised" in b for b in bands):  # the raw band-power ratio, faint, for comparison
                rdb = 10 * np.log10(np.array([_num(b.get("ratio_moving_over_fixed")) for b in bands], float))
                ax.plot(fc, rdb, "x", color=c, ms=3.5, alpha=0.55, lw=0)
                ys.append(rdb)
            segs = np.stack([np.column_stack([fc, lo]), np.column_stack([fc, hi])], axis=1)
            segs = segs[np.isfinite(segs).all(axis=(1, 2))]
            ax.add_collection(LineCollection(segs, colors=c, linewidths=0.6, alpha=0.45), autolim=False)
            ax.plot(fc, db, "-o", color=c, lw=0.9, ms=4, label=ch)
            ax.plot(fc[~sig], db[~sig], "o", ms=4, mfc="white", color=c, lw=0)
            if all("predicted" in b for b in bands):  # the moving frame's prediction of the same ratio
                pdb = 10 * np.log10(np.array([_num((b.get("normalised") or {}).get("predicted", b["predicted"]))
                                              for b in bands], float))
                ax.plot(fc, pdb, color=c, lw=1.0, ls=(0, (4, 2)), alpha=0.9)
                ys.append(pdb)
            xs.append(fc)
            ys += [db, lo, hi]
        _set_scales(ax, "log", "linear")
        if ys:
            yv = np.concatenate(ys)
            yv = yv[np.isfinite(yv)]
            if yv.size:
                y0, y1 = max(min(float(yv.min()), -1.0), -15.0), min(max(float(yv.max()), 1.0), 15.0)
                pad = 0.06 * (y1 - y0)
                ax.set_ylim(y0 - pad, y1 + pad)
        allx = np.concatenate(xs) if xs else np.array([])
        allx = allx[np.isfinite(allx) & (allx > 0)]
        if allx.size:
            x0, x1 = float(allx.min()) / 1.25, float(allx.max()) * 1.25
            ax.set_xlim(x0, x1)
            _style_log_axis(ax.xaxis, x0, x1)
        ax.grid(True, which="major", color="0.88", lw=0.5)
        ax.set_axisbelow(True)
        ax.set_xlabel("band centre frequency [Hz]")
        ax.set_ylabel("moving / fixed band power [dB]")
        predicted = any(all("predicted" in b for b in bands) for bands in bands_by_channel.values())
        norm = any(any("normalised" in b for b in bands) for bands in bands_by_channel.values())
        # one short title line: the long key was cut at the figure's right edge
        _title(ax, ("moving / fixed, each over its input: filled = significant, x = raw" if norm else
                    "moving / fixed band power: filled = significant, open = inside the interval")
               + (", dashed = predicted" if predicted else ""))
        ax.legend(loc="best", ncols=3)
    return ax


def stationary_error_plot(err: Mapping, *, measured: Mapping[str, float] | None = None, speed_kmh=None, ax=None):
    """The error of the stationary assumption against speed: largest ``|moving / stationary|`` band power [dB].

    Parameters
    ----------
    err : mapping
        ``summary["modes"]["moving"]["stationary_error"]`` (:func:`verify.moving_frame.stationary_error`):
        ``speeds_kmh``, ``channels`` and per channel ``max_db``.
    measured : mapping of str to float, optional
        Channel -> the twin's largest significant moving/fixed departure [dB] at ``speed_kmh``
        (drawn as open markers).
    speed_kmh : float, optional
        Speed of the run [km/h] (a vertical line).
    ax : matplotlib Axes, optional

    Returns
    -------
    matplotlib Axes
    """
    ax = _axes(ax)
    colours = ("#1f5fa8", "#d07a12", "#2a8a6a", "#c0162b", "#7a4fa0", "#555555")
    v = np.asarray(err["speeds_kmh"], float)
    with matplotlib.rc_context(_STYLE):
        top = 1.0
        for k, ch in enumerate(err["channels"]):
            c = colours[k % len(colours)]
            y = np.asarray(err["max_db"][ch], float)
            ax.plot(v, y, "-o", color=c, lw=1.1, ms=4, label=ch)
            top = max(top, float(np.nanmax(y)))
            if measured and ch in measured and speed_kmh is not None and _finite_num(measured[ch]):
                ax.plot([speed_kmh], [abs(measured[ch])], "D", ms=7, mfc="white", color=c, lw=0)
                top = max(top, abs(measured[ch]))
        if speed_kmh is not None:
            ax.axvline(speed_kmh, color="0.6", lw=0.8, ls=(0, (3, 2)))
        ax.set_xlim(float(v.min()) - 10, float(v.max()) + 10)
        ax.set_ylim(0, top * 1.12)
        ax.grid(True, which="major", color="0.88", lw=0.5)
        ax.set_axisbelow(True)
        ax.set_xlabel("speed [km/h]")
        ax.set_ylabel("largest |moving / stationary| band power [dB]")
        _title(ax, "moving frame vs stationary solution" + ("; open diamonds: the twin's moving/fixed" if measured else ""))
        ax.legend(loc="upper left", ncols=2)
    return ax


def running_safety_plot(wheel: Mapping, *, axes=None, title: str = ""):
    """Running safety of one wheel: the unloading exceedance curve and the upper force tail on log
    axes (measured with its interval band, each model's prediction as a line) and the force histogram.

    Parameters
    ----------
    wheel : mapping
        ``summary["modes"][mode]["contact"]["safety"]["wheels"][j]`` (:func:`verify.contact.judge_safety`):
        ``measured`` (the log's figures) and ``predictions`` (model -> ``x``, ``p_unloading``, ``c``,
        ``p_upper``).
    axes : sequence of 3 matplotlib Axes, optional
    title : str
        Prefix of the panel titles (e.g. the mode and wheel).

    Returns
    -------
    sequence of matplotlib Axes
    """
    if axes is None:
        _fig, axes = new_figure(1, 3, size=(13.5, 3.6))
    m = wheel["measured"]
    preds = wheel.get("predictions") or {}
    styles = {"linear": ("#1f5fa8", "-"), "equivalent": ("#d07a12", (0, (4, 2)))}
    with matplotlib.rc_context(_STYLE):
        for ax, (xs, ys, lo, hi, px, py, xlabel, ylabel, name) in zip(axes[:2], (
                (m["x"], m["exceedance"], m["exceedance_lo"], m["exceedance_hi"], "x", "p_unloading",
                 "unloading x = -dQ/Q", "P(dQ/Q <= -x)", "unloading"),
                (m["c"], m["upper_tail"], m["upper_tail_lo"], m["upper_tail_hi"], "c", "p_upper",
                 "load factor c = F/P0", "P(F > c P0)", "upper force tail"))):
            x, y = np.asarray(xs, float), np.asarray([_num(v) for v in ys], float)
            lo_, hi_ = np.asarray([_num(v) for v in lo], float), np.asarray([_num(v) for v in hi], float)
            floor = 1e-7
            ax.fill_between(x, np.maximum(lo_, floor), np.maximum(hi_, floor), color="0.82", lw=0,
                            label="measured interval")
            ok = y > 0
            ax.plot(x[ok], y[ok], "o", color="black", ms=3.5, label="measured")
            for law, pr in preds.items():
                colour, ls = styles.get(law, ("#555555", "-"))
                pyv = np.asarray(pr[py], float)
                ax.plot(np.asarray(pr[px], float), np.maximum(pyv, floor * 1e-3), color=colour, ls=ls, lw=1.3,
                        label=f"{law} prediction")
            ax.set_yscale("log")
            ax.set_ylim(floor, 1.5)
            ax.grid(True, which="major", color="0.88", lw=0.5)
            ax.set_axisbelow(True)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)
            _title(ax, f"{title}{name}")
        axes[0].legend(loc="lower left", fontsize=7)
        top = _num(m.get("max_f_over_p0"))
        axes[1].set_xlim(1.0, max(3.0, 1.25 * top) if math.isfinite(top) else 10.0)  # not the empty tail up to 10
        ax = axes[2]
        counts = np.asarray(m["hist_counts"], float)
        edges = np.asarray(m["hist_edges"], float)
        dens = counts / max(counts.sum(), 1.0) / np.diff(edges)
        ax.stairs(np.maximum(dens, 1e-7), edges, color="black", lw=1.0, label="measured")
        ax.set_yscale("log")
        ax.set_ylim(max(1e-6, float(np.min(dens[dens > 0])) * 0.5) if np.any(dens > 0) else 1e-6, None)
        ax.axvline(0.0, color="#c0162b", lw=0.8, ls=(0, (3, 2)))
        ax.grid(True, which="major", color="0.88", lw=0.5)
        ax.set_axisbelow(True)
        ax.set_xlabel("F/P0 (0: contact lost)")
        ax.set_ylabel("probability density")
        _title(ax, f"{title}force histogram")
    return axes


class SafetyFigures:
    """PNGs of :func:`running_safety_plot`, one wheel after another on one reused figure.

    A fresh 1 x 3 figure per wheel spends most of its time making tick objects (the log axes' ~200 minor
    ticks); drawn again on the same axes after :func:`reset_axes` the PNG is the same, byte for byte
    (8 wheels of a ``verify run``: 6.4 s fresh, 2.3 s reused, measured on the 2-core machine at load ~5).

    Parameters
    ----------
    size : (float, float)
        Figure size [in].
    """

    def __init__(self, size: tuple[float, float] = (13.5, 3.7)):
        self._size = size
        self._fig = None
        self._axes = None

    def png(self, wheel: Mapping, title: str = "") -> bytes:
        """One wheel's figure as PNG bytes.

        Parameters
        ----------
        wheel : mapping
            One wheel's running-safety summary, as for :func:`running_safety_plot`.
        title : str
            Prefix of the panels' titles.

        Returns
        -------
        bytes
            The PNG.
        """
        if self._fig is None:
            self._fig, self._axes = new_figure(1, 3, size=self._size)
        else:
            for ax in self._axes:
                reset_axes(ax)
        running_safety_plot(wheel, axes=self._axes, title=title)
        return figure_png(self._fig, keep=True)


def _finite_num(x) -> bool:
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _num(x) -> float:
    return float("nan") if x is None else float(x)


def _encode_png(canvas) -> bytes:
    from PIL import Image
    w, h = canvas.get_width_height(physical=True)
    img = Image.frombuffer("RGBA", (w, h), canvas.buffer_rgba(), "raw", "RGBA", 0, 1).convert("RGB")
    buf = io.BytesIO()
    img.save(buf, format="PNG", compress_level=1)
    return buf.getvalue()


class PngRenderer:
    """PNG bytes of a reused figure, redrawing only the data while the frame stays the same.

    The frame is everything :func:`reset_axes` keeps: axes, spines, ticks,
    tick labels, grid and axis labels. When a figure's frame (limits,
    scales, tick positions, axis labels, size) equals the previous one, the
    saved frame image is restored and only the data artists are drawn on it
    (matplotlib's blitting), which is several times faster than a full draw.
    Use one renderer per reused figure.
    """

    def __init__(self):
        self._key = None
        self._background = None

    @staticmethod
    def _frame_key(fig) -> tuple:
        key: list = [tuple(fig.get_size_inches()), fig.dpi]
        for ax in fig.axes:
            key.append((tuple(ax.get_position().bounds), ax.get_xlim(), ax.get_ylim(), ax.get_xscale(),
                        ax.get_yscale(), tuple(ax.xaxis.get_majorticklocs()), tuple(ax.yaxis.get_majorticklocs()),
                        tuple(ax.xaxis.get_minorticklocs()), tuple(ax.yaxis.get_minorticklocs()),
                        type(ax.xaxis.get_major_formatter()).__name__, type(ax.yaxis.get_major_formatter()).__name__,
                        ax.get_xlabel(), ax.get_ylabel(), ax.get_legend() is not None))
        return tuple(key)

    def png(self, fig) -> bytes:
        """Draw ``fig`` and return it as PNG bytes (the figure stays open).

        Parameters
        ----------
        fig : matplotlib.figure.Figure
            A figure from :func:`new_figure`, drawn on after :func:`reset_axes`.

        Returns
        -------
        bytes
        """
        if not isinstance(fig.canvas, FigureCanvasAgg):
            FigureCanvasAgg(fig)
        if any(ax.get_legend() is not None for ax in fig.axes):  # legends are not blitted
            self._key = None
            return figure_png(fig, keep=True)
        dynamic = []
        for ax in fig.axes:
            mine = {id(a) for a in (*ax.lines, *ax.collections, *ax.patches, *ax.texts, *ax.images)}
            ordered = [a for a in ax.get_children() if id(a) in mine]  # drawing order of Axes.draw
            dynamic += [(ax, a) for a in sorted(ordered, key=lambda a: a.get_zorder())]
        key = self._frame_key(fig)
        for _ax, a in dynamic:
            a.set_animated(True)
        try:
            if key != self._key or self._background is None:
                fig.canvas.draw()  # everything but the animated (data) artists
                self._background = fig.canvas.copy_from_bbox(fig.bbox)
                self._key = key
            else:
                fig.canvas.restore_region(self._background)
            for ax, a in dynamic:
                ax.draw_artist(a)
        finally:
            for _ax, a in dynamic:
                a.set_animated(False)
        return _encode_png(fig.canvas)


def figure_png(fig, *, dpi: int | None = None, keep: bool = False) -> bytes:
    """PNG bytes of a figure; the figure is closed afterwards unless ``keep``.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        A figure from :func:`new_figure`, ``ax.figure``, or pyplot.
    dpi : int, optional
        Resolution; default the figure's own.
    keep : bool
        Leave the figure open, to draw on it again after :func:`reset_axes`.

    Returns
    -------
    bytes
        The PNG file content.
    """
    buf = io.BytesIO()
    try:
        if not isinstance(fig.canvas, FigureCanvasAgg):
            FigureCanvasAgg(fig)
        fig.savefig(buf, format="png", dpi=dpi or fig.dpi, facecolor="white",
                    pil_kwargs={"compress_level": 1})
    finally:
        plt = sys.modules.get("matplotlib.pyplot")
        if not keep and plt is not None:
            plt.close(fig)  # a pyplot figure; a new_figure() one is freed with its last reference
    return buf.getvalue()
