"""The validation report: one self-contained ``report.html`` built from a saved results folder.

Input (the contract with the pipeline), a folder ``DIR`` holding

- ``summary.json`` (format ``railvib-verify/1``): run metadata, per mode the
  Welch settings and per channel the band and overall verdicts, the
  ``moving``-vs-``fixed`` comparison and, when ``verify paper`` ran, the
  paper's claims;
- ``spectra.npz``: ``analytic_f``, ``analytic/<channel>`` (stationary),
  ``analytic_moving/<channel>`` (moving frame, the reference of a ``moving``
  log) and, per mode and channel, ``<mode>/<channel>/f``, ``/psd``, ``/ci_lo``, ``/ci_hi``;
- optionally the paper figures that ``summary["paper"]["figures"]`` names
  (paths relative to ``DIR``).

Output: ``DIR/report.html``, written atomically. It is one file with no
external resource: the figures are embedded as base64 PNG ``data:`` URIs,
the CSS is inline, and it needs no JavaScript (the system parameters sit
in a ``<details>`` element).

The page is the Jinja2 template ``verify/templates/report.html`` (its
sections are the macros of ``report_sections.html``, the shell and the
stylesheet shared with ``campaign.html``; :mod:`verify.templates`). This
module reads the results and hands the template plain data: one small
function per section returns dicts, lists, numbers and PNG bytes, never
markup; the template escapes what it prints.

Figures are drawn for :func:`figure_channels` (the key channels of
``KEY_CHANNELS`` plus any channel that failed in ``fixed`` mode); the
tables list every channel in the summary. Matplotlib is imported only when
a figure is drawn (:mod:`verify.plots`).

>>> report = render_report("out/")         # doctest: +SKIP
>>> report.path, report.psd_images         # the file, {"fixed/carbody.bounce.acc": b"\\x89PNG...", ...}  # doctest: +SKIP
"""

from __future__ import annotations

import math
import time
import functools
from dataclasses import dataclass
from pathlib import Path
from types import MappingProxyType
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from freqsolver import channels as vocab
from freqsolver import spectral
from freqsolver.errors import ModelInputError
from freqsolver.io import atomic_write_text
from freqsolver.params import System

from . import templates
from .templates import finite as _finite
from .templates import fmt_f, fmt_g, fmt_qty

__all__ = [
    "build_report", "render_report", "Report", "psd_images", "figure_channels", "mvf_channels", "valley_frequencies", "load_summary",
    "KEY_CHANNELS", "FORMAT", "REPORT_NAME",
]

from .summary import ABSENT, FORMAT, ChannelResult, ModeResult, Summary, read_summary  # noqa: E402 - the one reader
REPORT_NAME = "report.html"
KEY_CHANNELS: tuple[str, ...] = (
    "carbody.bounce.acc", "carbody.pitch.acc", "bogie1.bounce.acc", "bogie1.pitch.acc",
    "wheelset1.bounce.acc", "contact1.force", "rail1.acc", "sleeper1.acc", "ballast1.acc",
)
_ALL_CHANNELS_FIGURES = 12      # a summary with at most this many channels gets figures for all of them
_MAX_EXTRA_FAILED = 6           # failed fixed-mode channels added to the key channels, at most
_MAX_LISTED_BANDS = 4           # failed bands named per table row
_MODE_ORDER = ("fixed", "moving")
_MODE_NOTE = {
    "fixed": "Vehicle at a fixed track position over a moving irregularity — the same physics as the "
             "frequency solver; the design target is that essentially every band 1–80 Hz passes.",
    "moving": "Vehicle moving over the discrete supports, judged against the moving-frame solution "
              "(freqsolver.moving: moving-load receptances and sleeper passing), with the same band statistics "
              "as fixed mode; the sleeper-passing lines are fitted and subtracted first. It gates the exit code "
              "like fixed mode.",
}
_LEGACY_MOVING_NOTE = ("Vehicle moving over the discrete supports, compared with the stationary spectra (a summary "
                       "written before the moving-frame solver existed): informational, it measures the stationary "
                       "assumption's error and did not gate the exit code.")
_IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml",
                ".gif": "image/gif", ".webp": "image/webp"}


# --------------------------------------------------------------------------- loading

def load_summary(results_dir: str | Path) -> Summary:
    """Read and check ``DIR/summary.json`` (:func:`verify.summary.read_summary`).

    Parameters
    ----------
    results_dir : str or Path
        The results folder.

    Returns
    -------
    Summary
        The typed summary.

    Raises
    ------
    FileNotFoundError
        When the folder has no ``summary.json``.
    verify.summary.SummaryError
        (a ValueError) When it is not a ``railvib-verify/1`` summary; the message names the file and the key.
    """
    p = Path(results_dir) / "summary.json"
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no summary.json in the results folder (run `verify run` or `verify compare`)")
    return read_summary(p)


def _typed(summary: Summary | Mapping) -> Summary:
    """The summary as the typed record (a parsed ``summary.json`` dict is read with :meth:`Summary.from_dict`)."""
    return summary if isinstance(summary, Summary) else Summary.from_dict(summary)


def _opt(value, default=None):
    """An optional key's value, ``default`` where the file has no such key (``None`` in the file stays ``None``)."""
    return default if value is ABSENT else value


def _mode_order(names: Iterable[str]) -> list[str]:
    return sorted(names, key=lambda m: (_MODE_ORDER.index(m) if m in _MODE_ORDER else len(_MODE_ORDER), m))


def _modes(s: Summary) -> list[str]:
    return _mode_order(s.modes)


def _order_key(ch: str) -> tuple[int, str]:
    try:
        return vocab.ALL_CHANNELS.index(ch), ch
    except ValueError:
        return len(vocab.ALL_CHANNELS), ch


def _all_channels(s: Summary) -> list[str]:
    names: set[str] = set()
    for m in _modes(s):
        names.update(s.modes[m].channels)
    return sorted(names, key=_order_key)


def _channel(ms: ModeResult | None, ch: str) -> ChannelResult | None:
    """A mode's record of one channel (None when the mode or the channel is absent)."""
    return None if ms is None else ms.channels.get(ch)


def figure_channels(summary: Summary | Mapping) -> list[str]:
    """The channels that get figures in the report (all channels get table rows).

    All channels when the summary has at most 12; otherwise the channels of
    :data:`KEY_CHANNELS` that it has, plus up to six channels that failed in
    ``fixed`` mode, in vocabulary order.

    Parameters
    ----------
    summary : Summary or mapping
        The summary (a parsed ``summary.json`` is read as one).

    Returns
    -------
    list of str
    """
    s = _typed(summary)
    names = _all_channels(s)
    if len(names) <= _ALL_CHANNELS_FIGURES:
        return names
    chosen = [c for c in names if c in KEY_CHANNELS]
    fixed = s.modes.get("fixed")
    failed = [c for c in names if c not in chosen and not getattr(_channel(fixed, c), "passed", True)]
    return sorted(chosen + failed[:_MAX_EXTRA_FAILED], key=_order_key)


@functools.lru_cache(maxsize=4)
def _system(text: str | None) -> System | None:
    """The run's system from its resolved TOML (:meth:`System.from_toml`, the one parser), None where absent or invalid."""
    try:
        return System.from_toml(text, "summary.json (system_toml)")
    except ModelInputError:
        return None


def _geometry(s: Summary) -> tuple[float | None, float | None]:
    """(lc, lt) [m] from the run's resolved system, or None where absent."""
    system = _system(s.system_toml)
    return (None, None) if system is None else (float(system.vehicle.lc), float(system.vehicle.lt))


def _rail_model(s: Summary) -> str | None:
    """The rail model of the run in words, from its resolved system (None where absent)."""
    system = _system(s.system_toml)
    if system is None:
        return None
    model = system.track.rail_model
    if model == "timoshenko":
        return ("Timoshenko beam (shear and rotary inertia; the twin's interdependent-interpolation elements, "
                "the solvers' exact span)")
    if model in ("exact", "fe"):
        return "Euler-Bernoulli beam (the twin's Hermite elements, and the solvers on the same elements)"
    return str(model)


def valley_frequencies(channel: str, speed_kmh: float, lc: float | None, lt: float | None,
                       f_max: float = 100.0) -> dict[str, list[float]] | None:
    """Geometric-filter valley frequencies [Hz] for a car-body or bogie channel, else None.

    Car-body bounce: (2i−1) v / (2 lc); car-body pitch: j v / lc; bogie
    bounce: (2i−1) v / (2 lt); bogie pitch: j v / lt (docs/conventions.md §10),
    with v the speed in m/s (:func:`freqsolver.spectral.valley_frequencies`).

    Parameters
    ----------
    channel : str
        Channel name (any quantity suffix).
    speed_kmh : float
        Running speed [km/h].
    lc, lt : float or None
        Bogie-pivot spacing and wheelbase [m]; None gives no valleys.
    f_max : float
        Highest valley returned [Hz].

    Returns
    -------
    dict of str to list of float, or None
        One labelled family of valley frequencies up to ``f_max``.
    """
    try:
        base, _q = vocab.parse(channel)
    except ValueError:
        return None
    body, _, motion = base.partition(".")
    if body == "carbody":
        length, sym = lc, "lc"
    elif body.startswith("bogie"):
        length, sym = lt, "lt"
    else:
        return None
    if length is None or not speed_kmh or speed_kmh <= 0 or length <= 0:
        return None
    if motion == "bounce":
        label = f"valleys (2i−1)v/(2{sym})"
    elif motion == "pitch":
        label = f"valleys j·v/{sym}"
    else:
        return None
    return {label: spectral.valley_frequencies(length, float(speed_kmh) / 3.6, motion, f_max=f_max).tolist()}


# --------------------------------------------------------------------------- figures

def _spectra(results_dir: Path):
    p = results_dir / "spectra.npz"
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no spectra.npz in the results folder")
    return np.load(p, allow_pickle=False)


def _get(npz, key: str):
    return npz[key] if key in npz.files else None


class _FigurePool:
    """One reusable figure per kind of plot (drawing on a reset axes is several times cheaper)."""

    def __init__(self):
        self._figs: dict[Any, tuple[Any, Any]] = {}

    def get(self, kind):
        from . import plots
        if kind in self._figs:
            fig, ax, _r = self._figs[kind]
            plots.reset_axes(ax)
        else:
            fig, ax = plots.new_figure()
            self._figs[kind] = (fig, ax, plots.PngRenderer())
        return fig, ax

    def png(self, kind) -> bytes:
        fig, _ax, renderer = self._figs[kind]
        return renderer.png(fig)


def _render_psds(s: Summary, npz, names: Sequence[str], pool: _FigurePool | None = None) -> dict[str, bytes]:
    from . import plots
    pool = pool or _FigurePool()
    out: dict[str, bytes] = {}
    speed = s.speed_kmh
    lc, lt = _geometry(s)
    f_ana = _get(npz, "analytic_f")
    for ch in names:
        ana = _get(npz, f"analytic/{ch}")
        for m in _modes(s):
            ms = s.modes[m]
            if ch not in ms.channels:
                continue
            arrays = [_get(npz, f"{m}/{ch}/{k}") for k in ("f", "psd", "ci_lo", "ci_hi")]
            if f_ana is None or ana is None or any(a is None for a in arrays):
                continue
            f_range = list(ms.f_range_hz) or None
            valleys = valley_frequencies(ch, speed, lc, lt, f_max=(f_range[1] if f_range else 100.0))
            kind = ("psd",) + plots.axis_scales(ch)
            _fig, ax = pool.get(kind)
            ana_mv = _get(npz, f"analytic_moving/{ch}") if m == "moving" else None
            plots.psd_comparison(f_ana, ana, *arrays, channel=ch, mode=m, valleys=valleys, ax=ax,
                                 f_range=f_range, confidence=ms.confidence, psd_moving=ana_mv)
            out[f"{m}/{ch}"] = pool.png(kind)
    return out


def psd_images(results_dir: str | Path, channels: Iterable[str] | None = None) -> dict[str, bytes]:
    """PNG images of the PSD comparison, ``"mode/channel"`` -> PNG bytes (the report's own figures).

    Draws them; after :func:`render_report` use its ``Report.psd_images``
    instead, which are these, already drawn.

    Parameters
    ----------
    results_dir : str or Path
        The results folder (``summary.json`` and ``spectra.npz``).
    channels : iterable of str, optional
        Channels to draw; default :func:`figure_channels` of the summary.
        Channels without spectra are left out.

    Returns
    -------
    dict of str to bytes
    """
    results_dir = Path(results_dir)
    summary = load_summary(results_dir)
    names = figure_channels(summary) if channels is None else tuple(channels)
    with _spectra(results_dir) as npz:
        return _render_psds(summary, npz, names)


def _band_ratio_png(s: Summary, ch: str, pool: _FigurePool) -> bytes | None:
    from . import plots
    fig = ax = None
    for m in _modes(s):
        c = _channel(s.modes[m], ch)
        if c is None or not c.bands:
            continue
        if fig is None:
            fig, ax = pool.get("ratio")
        plots.band_ratio_plot([b.to_dict() for b in c.bands], channel=ch, mode=m, ax=ax, annotate=(m == "fixed"))
    return pool.png("ratio") if fig is not None else None


def _departure(d: Mapping) -> float:
    dep = (d or {}).get("max_departure_db")
    return abs(dep) if _finite(dep) else 0.0


def _significant(d: Mapping) -> int:
    return sum(bool(b.get("significant")) for b in (d or {}).get("bands") or ())


def mvf_channels(summary: Summary | Mapping, names: Sequence[str], n: int = 6) -> list[str]:
    """Channels drawn in the moving-vs-fixed figure: the ``n`` largest significant departures,
    topped up with figure channels (in their order).

    Parameters
    ----------
    summary : Summary or mapping
        The summary (a parsed ``summary.json`` is read as one).
    names : sequence of str
        The report's figure channels (see :func:`figure_channels`).
    n : int
        Number of channels.

    Returns
    -------
    list of str
    """
    mvf = _typed(summary).moving_vs_fixed or {}
    have = [c for c in mvf if (mvf[c] or {}).get("bands")]
    sig = sorted((c for c in have if _significant(mvf[c])), key=lambda c: (-_departure(mvf[c]), _order_key(c)))
    chosen = sig[:n]
    chosen += [c for c in names if c in have and c not in chosen][:max(n - len(chosen), 0)]
    return chosen


def _mvf_png(s: Summary, names: Sequence[str]) -> bytes | None:
    from . import plots
    mvf = s.moving_vs_fixed or {}
    data = {ch: mvf[ch]["bands"] for ch in mvf_channels(s, names)}
    if not data:
        return None
    fig, ax = plots.new_figure(size=(9.6, 3.6))
    plots.moving_vs_fixed_plot(data, ax=ax)
    return plots.figure_png(fig)


def _moving_stationary_error(s: Summary) -> dict | None:
    """The moving mode's ``stationary_error`` section (None without one)."""
    mov = s.modes.get("moving")
    return _opt(mov.stationary_error) if mov is not None else None


def _stationary_error_png(s: Summary) -> bytes | None:
    from . import plots
    err = _moving_stationary_error(s)
    if not err:
        return None
    mvf = s.moving_vs_fixed or {}
    measured = {ch: mvf[ch].get("max_departure_db") for ch in err["channels"] if ch in mvf and _significant(mvf[ch])}
    fig, ax = plots.new_figure(size=(9.6, 3.6))
    plots.stationary_error_plot(err, measured=measured or None, speed_kmh=s.speed_kmh, ax=ax)
    return plots.figure_png(fig)


# --------------------------------------------------------------------------- page context
#
# Each function below returns plain data for one section of report.html (None or an empty list: the
# section is left out); the markup is the template's (verify/templates/report_sections.html).

def _unit(ch: str) -> str:
    try:
        from_vocab = vocab.unit(ch)
    except ValueError:
        return ""
    return from_vocab.replace("^2", "²")


def _anchor(ch: str) -> str:
    return "ch-" + ch.replace(".", "-")


def _short_channel(c: str) -> str:
    """``carbody.bounce.acc`` -> ``carbody bounce``; ``contact1.force`` -> ``contact1 force`` (the unit is in the note)."""
    return c.replace(".acc", "").replace(".", " ")


def _band_counts(c: ChannelResult) -> tuple[int | None, int | None]:
    if c.bands:
        return sum(bool(b.passed) for b in c.bands), len(c.bands)
    n = c.n_bands
    rate = c.pass_rate
    if _finite(n) and _finite(rate):
        return round(rate * n), int(n)
    return None, None


def _bands_text(c: ChannelResult) -> str:
    k, n = _band_counts(c)
    return f"{k}/{n}" if n is not None else "—"


def _mode_passed(s: Summary, mode: str) -> bool | None:
    ms = s.modes.get(mode)
    if ms is None:
        return None
    p = ms.passed
    key = f"{mode}_passed"
    ex = _opt(getattr(s.exit, key, ABSENT), s.exit.extra.get(key))
    if ex is not None:
        p = bool(p) and bool(ex) if p is not None else bool(ex)
    return None if p is None else bool(p)


def _failed_channels(s: Summary, mode: str) -> list[str]:
    ms = s.modes.get(mode)
    chans = ms.channels if ms is not None else {}
    return sorted((c for c, v in chans.items() if not v.passed), key=_order_key)


def _informational(s: Summary, mode: str) -> bool:
    """A mode reported but not judged: the moving mode of a summary from before the moving-frame solver,
    whose logs were compared with the stationary spectra (its banner says so)."""
    ms = s.modes.get(mode)
    return mode == "moving" and ms is not None and "moving frame" not in str(_opt(ms.analytic, ""))


#: Per mode: the reference its verdict is made against, and where a failing channel lies outside.
_VERDICT_TEXT = {"fixed": ("the frequency solver", "the analytic interval"),
                 "moving": ("the moving-frame solver (freqsolver.moving: the vehicle moving over the discrete "
                            "supports)", "the moving-frame interval")}


def _verdict_banner(s: Summary, mode: str) -> dict:
    """The pass/fail banner of one mode's validation."""
    ref, where = _VERDICT_TEXT[mode]
    if _mode_passed(s, mode):
        return {"kind": "pass", "mode": mode, "n": len(s.modes[mode].channels), "ref": ref}
    bad = _failed_channels(s, mode)
    return {"kind": "fail", "mode": mode, "n_bad": len(bad), "where": where,
            "bad": [(_anchor(c), c) for c in bad[:20]], "more": max(len(bad) - 20, 0)}


def _banners(s: Summary) -> list[dict]:
    out = []
    if _mode_passed(s, "fixed") is None:
        out.append({"kind": "none"})
    else:
        out.append(_verdict_banner(s, "fixed"))
    mov = s.modes.get("moving")
    if _informational(s, "moving"):
        out.append({"kind": "legacy_moving", "npass": sum(bool(v.passed) for v in mov.channels.values()),
                    "n": len(mov.channels)})
    elif mov is not None:
        out.append(_verdict_banner(s, "moving"))
    for m in _modes(s):
        if s.modes[m].partial:
            out.append({"kind": "partial", "mode": m, "mcap": _opt(s.modes[m].mcap, "?")})
    return out


_STAGE_NAMES = {"freqsolver": "frequency solve", "timesim_fixed": "time simulation, fixed",
                "timesim_moving": "time simulation, moving", "read": "MCAP read", "welch": "Welch PSDs",
                "compare": "comparison", "transfer": "transfer check", "comfort_safety": "comfort and safety",
                "stationary_error": "stationary assumption vs speed (solvers)",
                "write": "outputs written", "report": "report", "rrd": "Rerun recording",
                "rrd_background": "Rerun recording, in a worker beside the report (overlapped, not added)"}


def _run(s: Summary, build_s: float | None) -> dict:
    """The run's settings, timings, versions, a column per mode, and its resolved system TOML."""
    modes = _modes(s)
    timings = s.timings_s or {}
    speed = s.speed_kmh
    rows = [
        ("created", str(_opt(s.created, "—"))),
        ("speed", f"{fmt_g(speed, 4)} km/h" + (f" ({fmt_g(speed / 3.6, 4)} m/s)" if _finite(speed) else "")),
        ("seed", str(s.seed)),
        ("irregularity synthesis", str(s.synthesis)),
    ]
    laws = {m: (s.modes[m].contact or {}).get("law") for m in modes}
    laws = {m: v for m, v in laws.items() if v}
    if laws:
        P0 = next(((s.modes[m].contact or {}).get("safety") or {}).get("P0") for m in laws)
        text = ", ".join(f"{m}: {'Hertz with loss of contact' if v == 'hertz' else 'linear spring (the paper)'}"
                         for m, v in laws.items())
        rows.append(("wheel-rail contact", text + (f"; static wheel load P0 = {fmt_g(P0, 4)} N" if P0 else "")))
    rail = _rail_model(s)
    if rail:
        rows.append(("rail", rail))
    lc, lt = _geometry(s)
    if lc is not None:
        rows.append(("vehicle geometry", f"lc = {fmt_g(lc)} m (bogie pivots), lt = {fmt_g(lt)} m (wheelbase)"))
    # durations, Welch settings and the frequency/time speed ratio: one column per mode
    t_freq = timings.get("freqsolver")

    def ms(m) -> ModeResult:
        return s.modes[m]

    def ratio(m):
        wall = timings.get(f"timesim_{m}", _opt(ms(m).wall_s))
        if _finite(wall) and _finite(t_freq) and t_freq > 0:
            return f"{fmt_g(wall / t_freq)}×"
        return "—"

    def welch(m, key):
        w = ms(m).welch
        return getattr(w, key) if w else None

    def rng(m):
        fr = ms(m).f_range_hz or [None, None]
        return f"{fmt_g(fr[0])}–{fmt_g(fr[-1])} Hz"

    specs = [
        ("MCAP log", lambda m: {"text": str(_opt(ms(m).mcap, "—")), "partial": bool(ms(m).partial)}),
        ("analysed duration", lambda m: fmt_qty(ms(m).duration_s, "s")),
        ("simulated time", lambda m: fmt_qty(_opt(ms(m).simulated_s), "s")),
        ("sampling rate", lambda m: fmt_qty(_opt(ms(m).fs_hz), "Hz", 4)),
        ("simulation wall time", lambda m: fmt_qty(_opt(ms(m).wall_s), "s")),
        ("wall s per simulated s", lambda m: fmt_g(_opt(ms(m).seconds_per_simulated_second))),
        ("time / frequency solver wall time", ratio),
        ("Welch window, segment, overlap",
         lambda m: f'{welch(m, "window") or "—"}, {welch(m, "nperseg") or "—"}, {welch(m, "noverlap") or "—"} samples'),
        # scipy's detrend=False read "False" in the table: say "none"
        ("detrend, transient discarded", lambda m: f'{welch(m, "detrend") or "none"}, {fmt_qty(welch(m, "discard_s"), "s")}'),
        ("segments, equivalent dof", lambda m: f'{fmt_g(welch(m, "n_segments"))}, {fmt_g(welch(m, "dof"), 4)}'),
        ("confidence", lambda m: (fmt_f(100 * ms(m).confidence, 1) + " %") if _finite(ms(m).confidence) else "—"),
        ("bands, comparison range", lambda m: f'{_opt(ms(m).bands, "—")}, {rng(m)}'),
        ("interval for synthesis", lambda m: str(ms(m).method)),
    ]
    t_rows = [(_STAGE_NAMES.get(k, k), f"{fmt_g(v)} s") for k, v in timings.items()]
    post = [k for k in ("read", "welch", "compare", "transfer", "comfort_safety", "write", "report", "rrd")
            if _finite(timings.get(k))]
    if post:
        t_rows.append((f"post-processing ({' + '.join(_STAGE_NAMES.get(k, k) for k in post)})",
                       f"{fmt_g(sum(timings[k] for k in post))} s"))
    if build_s is not None:
        t_rows.append(("this report file (built by verify.report)", f"{fmt_g(build_s)} s"))
    return {"rows": rows, "timings": t_rows, "versions": [(k, str(v)) for k, v in (s.versions or {}).items()],
            "modes": modes, "mode_rows": [(label, [fn(m) for m in modes]) for label, fn in specs] if modes else [],
            "toml": s.system_toml or ""}


def _failed_bands(bands) -> tuple[list[dict], int]:
    """The first failed bands of a channel (``fc``, ``ratio``, ``ci_lo``, ``ci_hi``) and how many more failed."""
    bad = [b for b in bands or () if not b.passed]
    shown = [{"fc": b.fc, "ratio": b.ratio, "ci_lo": b.ci_lo, "ci_hi": b.ci_hi} for b in bad[:_MAX_LISTED_BANDS]]
    return shown, max(len(bad) - _MAX_LISTED_BANDS, 0)


def _verdict_table(s: Summary, mode: str, figs: set[str]) -> dict:
    chans = s.modes[mode].channels
    rows = []
    for ch in sorted(chans, key=_order_key):
        c = chans[ch]
        failed, more = _failed_bands(c.bands)
        rows.append({"ch": ch, "anchor": _anchor(ch), "linked": ch in figs, "ok": bool(c.passed),
                     "rate": c.pass_rate, "bands": _bands_text(c), "unit": _unit(ch),
                     "rms_est": c.rms_est, "rms_ana": c.rms_ana, "ratio": c.rms_ratio,
                     "ci": c.rms_ratio_ci or [None, None], "lsd": c.lsd_db,
                     "failed_bands": failed, "more_bands": more})
    nfail = len(_failed_channels(s, mode))
    info = _informational(s, mode)  # as its banner says: no mode verdict (n/a), a note that says why
    return {"mode": mode, "passed": None if info else _mode_passed(s, mode), "n": len(chans),
            "n_pass": len(chans) - nfail, "note": _LEGACY_MOVING_NOTE if info else _MODE_NOTE.get(mode, ""),
            "rows": rows}


def _verdicts(s: Summary, figs: set[str]) -> dict:
    modes = _modes(s)
    conf = s.modes[modes[0]].confidence if modes else None
    return {"modes": [_verdict_table(s, m, figs) for m in modes],
            "confidence": fmt_f(100 * conf, 0) + " %" if _finite(conf) else ""}


def _mvf(s: Summary, mvf_png: bytes | None) -> dict | None:
    mvf = s.moving_vs_fixed or {}
    if not mvf:
        return None
    ranked = sorted((c for c in mvf if _significant(mvf[c])), key=lambda c: (-_departure(mvf[c]), _order_key(c)))
    statements = [(ch, mvf[ch]["statement"]) for ch in ranked if (mvf[ch] or {}).get("statement")]
    rows = []
    for ch in sorted(mvf, key=lambda c: (-_departure(mvf[c]) if _significant(mvf[c]) else 0.0, _order_key(c))):
        d = mvf[ch] or {}
        bands = d.get("bands") or []
        rows.append({"ch": ch, "dep": d.get("max_departure_db"), "rdep": d.get("max_departure_raw_db"),
                     "at_hz": d.get("at_hz"), "n": len(bands), "nsig": sum(bool(b.get("significant")) for b in bands),
                     "nraw": sum(bool(b.get("significant_raw", b.get("significant"))) for b in bands),
                     "statement": d.get("statement", "")})
    norm = any((mvf[c] or {}).get("normalised") for c in mvf)
    return {"normalised": norm, "assumes": next((mvf[c]["assumes"] for c in mvf if (mvf[c] or {}).get("assumes")), ""),
            "n": len(mvf), "n_ranked": len(ranked), "statements": statements, "png": mvf_png, "rows": rows,
            "band_table": _mvf_band_table(mvf, ranked[:6]) if norm else None}


def _mvf_band_table(mvf: Mapping, channels: Sequence[str]) -> dict | None:
    """Per band, for the channels with the largest departures: the input-normalised moving/fixed ratio with
    its interval and the moving frame's prediction of it, beside the raw band-power ratio."""
    if not channels:
        return None
    fcs = sorted({round(b["fc"], 6) for c in channels for b in mvf[c].get("bands") or []})

    def cell(b):
        if b is None:
            return None
        n = b.get("normalised") or {}
        return {"normalised": bool(n), "raw": b.get("ratio_moving_over_fixed"), "significant": b.get("significant"),
                "ratio": n.get("ratio"), "ci_lo": n.get("ci_lo"), "ci_hi": n.get("ci_hi"),
                "predicted": n.get("predicted")}

    by = {c: {round(b["fc"], 6): b for b in mvf[c].get("bands") or []} for c in channels}
    return {"channels": list(channels), "rows": [(fc, [cell(by[c].get(fc)) for c in channels]) for fc in fcs]}


def _stationary_error(s: Summary, png: bytes | None) -> dict | None:
    err = _moving_stationary_error(s)
    if not err:
        return None
    rows = [(v, n, [(err["max_db"][c][i], err["at_hz"][c][i]) for c in err["channels"]])
            for i, (v, n) in enumerate(zip(err["speeds_kmh"], err["n_harmonics"]))]
    return {"channels": list(err["channels"]), "rows": rows, "png": png}


def _power() -> dict | None:
    """"What a pass here means": the headline of the measured detection power (``verify power``), read from the
    packaged ``data/power_table.json`` that docs/verify.md quotes too; None when the table is absent."""
    from .power_table import headline_text, load_power_table

    t = load_power_table()
    if t is None:
        return None
    return {"speed_kmh": t.get("speed_kmh"), "method": str(t.get("method")), "command": str(t.get("command")),
            "seeds": ", ".join(f"{n} {m}" for m, n in t.get("seeds", {}).items()), "headline": headline_text(t)}


def _audit(au: Mapping | None) -> dict | None:
    """"What each idealisation costs": the ``freqsolver audit`` table (the summary's ``audit`` section) at the
    run's speed, or why it is absent."""
    if not au:
        return None
    if au.get("skipped"):
        return {"skipped": au["skipped"], "command": au.get("command", "freqsolver audit")}
    chans, names, fc = au["channels"], au["idealisations"], au["fc_hz"]
    rows = []
    for iv, v in enumerate(au["speeds_kmh"]):
        for ii, nm in enumerate(names):
            cells = []
            for ic, _ in enumerate(chans):
                ok = [(abs(x), x, fc[k]) for k, x in enumerate(au["db"][ii][iv][ic]) if x is not None and _finite(x)]
                cells.append(max(ok)[1:] if ok else None)  # (dB, Hz) of the largest change
            rows.append((v, nm, cells))
    return {"skipped": None, "heads": [_short_channel(c) for c in chans], "rows": rows,
            "cost": _finite(au.get("seconds")), "seconds": au.get("seconds"), "n_solves": au.get("n_solves"),
            **_audit_twin(au)}


def _audit_twin(au: Mapping) -> dict:
    """The twin's check of the stationary-frame entry: this run's fixed log against its moving log."""
    twin = au.get("twin")
    if not twin:
        return {"twin": None}
    from .twin_audit import AGREE_ABS_DB, AGREE_REL, TwinAudit

    rows = [{k: (math.nan if v is None else v) for k, v in r.items()} for r in twin]
    summ = TwinAudit(speed_kmh=float(au["speeds_kmh"][0]), rows=rows, confidence=float("nan")).summary()
    return {"twin": summ, "agree_rel": f"{AGREE_REL:.0%}", "agree_abs": f"{AGREE_ABS_DB:g}"}


#: Readable names of the comfort and safety figures (verify.indices / freqsolver.comfort row keys).
_FIGURE_NAMES = {
    "acc_rms": "vertical acceleration RMS", "iso2631_wk_rms": "ISO 2631-1 weighted RMS a_w (Wk)",
    "en12299_wb_rms": "EN 12299 weighted RMS (Wb)", "cc_p50": "comfort Cc, 5 s, median",
    "cc_p95": "comfort Cc, 5 s, 95th percentile", "nmv_z": "mean comfort N_MV (vertical term)",
    "sperling_wz": "Sperling ride index Wz", "acc_nu0": "zero up-crossings per s",
    "acc_nu_1sigma": "up-crossings of +1 sigma per s", "acc_max": "largest value in the run",
    "acc_min_neg": "largest negative value in the run", "acc_max_expected": "expected largest value (Davenport)",
    "force_rms": "dynamic force RMS", "dq_q_rms": "ΔQ/Q RMS", "dq_q_3sigma": "ΔQ/Q, 3 sigma",
    "force_nu0": "zero up-crossings per s", "force_nu_1sigma": "up-crossings of +1 sigma per s",
    "force_nu_2sigma": "up-crossings of +2 sigma per s", "force_max": "largest dynamic force in the run",
    "force_min_neg": "largest unloading in the run", "force_max_expected": "expected largest force (Davenport)",
    "dq_q_max_expected": "expected largest ΔQ/Q", "contact_loss_count": "contact losses in the run",
    "p_contact_loss": "probability of contact loss", "unloading_rate": "unloading rate",
    "force_rms_with_lines": "force RMS with the sleeper-passing lines",
    "dq_q_rms_with_lines": "ΔQ/Q RMS with the sleeper-passing lines", "force_line_amp": "sleeper-passing line amplitude",
}


def _comfort(sections: Mapping[str, Mapping | None]) -> list[dict]:
    """Comfort and safety: analytic, logged, interval and verdict per figure (verify.indices), per mode
    (``sections``: mode -> its ``comfort_safety`` section)."""
    out = []
    for mode in _mode_order(sections):
        cs = sections[mode]
        if not cs:
            continue
        rows = [{"quantity": r["quantity"], "name": _FIGURE_NAMES.get(r["quantity"]),
                 "location": str(r["location"]).replace("_", " "), "analytic": r["analytic"], "logged": r["logged"],
                 "ci_lo": r["ci_lo"], "ci_hi": r["ci_hi"], "unit": str(r["unit"]).replace("^2", "²"),
                 "p_value": r.get("p_value"), "passed": r["passed"], "interval": r["interval"]} for r in cs["rows"]]
        out.append({"mode": mode, "passed": cs["passed"], "analytic": cs.get("analytic", "stationary (freqsolver.solve)"),
                    "removed": list(cs.get("lines_removed_hz") or []), "rows": rows,
                    **{k: cs[k] for k in ("n_failed", "n_judged", "confidence", "duration_s", "min_p", "p_threshold",
                                          "n_family")}})
    return out


def _safety(s: Summary) -> dict | None:
    """Running safety per contact model: measured figures with intervals, each model's prediction and
    verdict (verify.contact), the curves on log axes, and a Hertz log's spectra against the equivalent
    linearisation."""
    from . import plots

    figs = plots.SafetyFigures()  # one figure redrawn per wheel: the same PNG bytes, a third of the time
    modes = []
    for mode in _modes(s):
        con = _opt(s.modes[mode].contact)
        if not con:
            continue
        saf = con.get("safety") or {}
        models = ["linear"] + (["equivalent"] if con.get("equivalent") else [])
        eq = con.get("equivalent")
        spectra = None
        if eq:
            chans = s.modes[mode].channels
            lin_ok = [n for n, c in chans.items() if c.passed]
            eq_ok = [n for n, c in (eq.get("channels") or {}).items() if c["passed"]]
            spectra = {"n_lin": len(lin_ok), "n_all": len(chans), "n_eq": len(eq_ok), "closure": eq["closure"],
                       "k_ratio": list(eq["k_ratio"]), "iterations": eq["iterations"],
                       "only_eq": sorted(set(eq_ok) - set(lin_ok)), "neither": sorted(set(chans) - set(eq_ok) - set(lin_ok))}
        cards = []
        for j, w in (saf.get("wheels") or {}).items():
            rows = [{"figure": r["figure"], "measured": r["measured"], "lo": r["lo"], "hi": r["hi"],
                     "method": r["method"], "events": r["events"],
                     "models": [(r.get(m), r.get(m + "_verdict", "?")) for m in models]} for r in w["figures"]]
            cards.append({"wheel": j, "largest": w["largest"], "rows": rows,
                          "png": figs.png(w, f"{mode}, wheel {j}: ")})
        modes.append({"mode": mode, "law": con.get("law", "linear"), "models": models, "spectra": spectra,
                      "cards": cards})
    if not modes:
        return None
    conf = next(float(s.modes[m].contact["safety"].get("confidence", 0.99)) for m in _modes(s) if s.modes[m].contact)
    return {"modes": modes, "confidence": conf}


def _psd_unit(ch: str) -> str:
    try:
        from .plots import unit_text
        return "PSD in " + unit_text(vocab.psd_unit(ch))
    except ValueError:
        return ""


def _group(ch: str) -> str:
    try:
        return vocab.group(ch)
    except ValueError:
        return "other"


def _channel_card(s: Summary, ch: str, psd: Mapping[str, bytes], ratio_png: bytes | None) -> dict:
    modes = _modes(s)
    rows = []
    for m in modes:
        c = _channel(s.modes[m], ch)
        if c is not None:
            rows.append({"mode": m, "ok": c.passed, "bands": _bands_text(c), "ratio": c.rms_ratio,
                         "ci": c.rms_ratio_ci or [None, None], "lsd": c.lsd_db})
    shown = [(m, psd[f"{m}/{ch}"]) for m in modes if f"{m}/{ch}" in psd]
    failed = any(not getattr(_channel(s.modes[m], ch), "passed", True) for m in modes if m == "fixed")
    return {"ch": ch, "anchor": _anchor(ch), "unit": _psd_unit(ch), "failed": failed, "psd": shown,
            "ratio_png": ratio_png, "rows": rows,
            "statement": ((s.moving_vs_fixed or {}).get(ch) or {}).get("statement"),
            "missing": [m for m in modes if f"{m}/{ch}" not in psd and ch in s.modes[m].channels],
            # two columns: PSD fixed | PSD moving, then band ratio | the channel's numbers
            "pad": (len(shown) + bool(ratio_png) + 1) % 2 == 1}


def _spectra_context(s: Summary, names: Sequence[str], psd: Mapping[str, bytes],
                     ratios: Mapping[str, bytes | None]) -> dict | None:
    if not names:
        return None
    lc, lt = _geometry(s)
    groups: dict[str, list[dict]] = {}
    for ch in names:
        groups.setdefault(_group(ch), []).append(_channel_card(s, ch, psd, ratios.get(ch)))
    return {"groups": list(groups.items()), "n_figs": len(names), "n_total": len(_all_channels(s)),
            "lc": lc, "lt": lt, "speed_kmh": s.speed_kmh}


def _paper(s: Summary, results_dir: Path) -> dict | None:
    paper = s.paper
    if not paper:
        return None
    claims = [{"id": c.get("id", ""), "claim": c.get("claim", ""), "metric": c.get("metric", ""),
               "value": c.get("value", ""), "holds": None if c.get("holds") is None else bool(c["holds"])}
              for c in paper.get("claims") or []]
    figs, missing = [], []
    root = results_dir.resolve()
    for name in paper.get("figures") or []:
        p = (results_dir / str(name)).resolve()
        mime = _IMAGE_TYPES.get(p.suffix.lower())
        if root not in p.parents or mime is None or not p.is_file():
            missing.append(str(name))
            continue
        figs.append((p.read_bytes(), str(name), mime))
    changes = n_nd = None
    if paper.get("changes"):
        changes = [r for r in paper["changes"] if r["status"] in ("holds -> fails", "fails -> holds")]
        n_nd = sum(r["status"] == "not defined" for r in paper["changes"])
    return {"moving": paper.get("frame") == "moving", "claims": claims, "n_hold": sum(bool(c["holds"]) for c in claims),
            "figures": figs, "missing": missing, "changes": changes, "n_changes": len(paper.get("changes") or []),
            "n_not_defined": n_nd}


def _state(s: Summary) -> str:
    """The header's verdict: every judged mode's, in words, as the banners below say it per mode (an
    informational mode, :func:`_informational`, neither fails nor passes here)."""
    passed = {m: bool(s.modes[m].passed) for m in _modes(s) if not _informational(s, m)}
    failed = [m for m, ok in passed.items() if not ok]
    if failed:
        return f'{" and ".join(failed).upper()} {"MODE" if len(failed) == 1 else "MODES"} FAILED'
    if passed:
        return "both modes passed" if len(passed) == 2 else f"{next(iter(passed))} mode passed"
    info = [m for m in _modes(s) if _informational(s, m)]
    return f'{" and ".join(info)} mode informational' if info else "no mode"


def _nav(s: Summary, names: Sequence[str]) -> list[tuple[str, str]]:
    modes = s.modes
    wanted = [("run", "Run", True), ("verdicts", "Pass/fail", True),
              ("moving-vs-fixed", "Moving vs fixed", s.moving_vs_fixed),
              ("stationary-error", "Stationary assumption", _moving_stationary_error(s)),
              ("audit", "Idealisations", s.audit),
              ("comfort", "Comfort and safety", any(modes[m].comfort_safety for m in _modes(s))),
              ("running-safety", "Running safety", any(modes[m].contact for m in _modes(s))),
              ("spectra", "Spectra", names), ("paper", "Paper claims", s.paper)]
    return [(a, label) for a, label, on in wanted if on]


def _context(s: Summary, results_dir: Path, names: Sequence[str], psd: Mapping[str, bytes],
             ratios: Mapping[str, bytes | None], mvf_png: bytes | None, build_s: float,
             err_png: bytes | None = None) -> dict:
    """Everything report.html shows, as plain data."""
    return {
        "title": f'railvib validation — {fmt_g(s.speed_kmh, 4)} km/h, seed {s.seed}',
        "state": _state(s), "created": _opt(s.created, "?"),
        "nav": _nav(s, names), "nav_channels": [(_anchor(c), c) for c in names[:16]],
        "banners": _banners(s), "run": _run(s, build_s), "verdicts": _verdicts(s, set(names)),
        "mvf": _mvf(s, mvf_png), "stationary_error": _stationary_error(s, err_png),
        "audit": _audit(_opt(s.audit)), "comfort": _comfort({m: s.modes[m].comfort_safety for m in s.modes}),
        "safety": _safety(s), "spectra": _spectra_context(s, names, psd, ratios), "paper": _paper(s, results_dir),
        "power": _power(), "format": FORMAT, "build_s": build_s, "source": results_dir.name or str(results_dir),
    }


def _section(name: str, data) -> str:
    """One section of the page on its own (the macro ``name`` of report_sections.html), as HTML."""
    return str(getattr(templates.environment().get_template("report_sections.html").module, name)(data)).strip()


def _comfort_section(summary: Summary | Mapping) -> str:
    """The comfort-and-safety section of :func:`_comfort`'s data, as HTML ("" when the summary has none).

    ``summary`` is a :class:`Summary` or any mapping with ``modes.<mode>.comfort_safety`` (a test's piece)."""
    if isinstance(summary, Summary):
        return _section("comfort", _comfort({m: summary.modes[m].comfort_safety for m in summary.modes}))
    return _section("comfort", _comfort({m: (v or {}).get("comfort_safety") for m, v in (summary.get("modes") or {}).items()}))


def _audit_section(summary: Summary | Mapping) -> str:
    """The idealisations section of :func:`_audit`'s data, as HTML ("" when the summary has none).

    ``summary`` is a :class:`Summary` or any mapping with an ``audit`` key (a test's piece)."""
    return _section("audit", _audit(_opt(summary.audit) if isinstance(summary, Summary) else summary.get("audit")))


def _audit_twin_table(au: Mapping) -> str:
    """The twin's check of the stationary-frame entry, as HTML."""
    return _section("audit_twin", _audit_twin(au))


def _power_footer() -> str:
    """"What a pass here means" (:func:`_power`), as HTML."""
    return _section("power", _power())


@dataclass(frozen=True)
class Report:
    """A written report and the figures drawn for it, to hand on (e.g. to the Rerun recording).

    Attributes
    ----------
    path : Path
        The report file, ``DIR/report.html``.
    psd_images : mapping of str to bytes
        The PSD comparison figures as PNG, ``"mode/channel"`` -> bytes (what :func:`psd_images` draws).
    """

    path: Path
    psd_images: Mapping[str, bytes]


def render_report(results_dir: str | Path, *, channels: Iterable[str] | None = None) -> Report:
    """Write ``DIR/report.html`` (atomically) and return it with its PSD figures.

    Parameters
    ----------
    results_dir : str or Path
        The results folder; see the module docstring for its layout.
    channels : iterable of str, optional
        Channels that get figures; default :func:`figure_channels`. The
        tables always list every channel.

    Returns
    -------
    Report
        The file and the PSD images drawn for it (pass ``.psd_images`` on
        to the recording rather than drawing them again).

    Raises
    ------
    FileNotFoundError
        When ``summary.json`` or ``spectra.npz`` is missing.
    ValueError
        When the summary's format is not ``railvib-verify/1``.
    """
    t0 = time.perf_counter()
    results_dir = Path(results_dir)
    summary = load_summary(results_dir)
    names = list(figure_channels(summary) if channels is None else channels)
    pool = _FigurePool()
    with _spectra(results_dir) as npz:
        psd = _render_psds(summary, npz, names, pool)
    ratios = {ch: _band_ratio_png(summary, ch, pool) for ch in names}
    mvf_png = _mvf_png(summary, names)
    err_png = _stationary_error_png(summary)
    context = _context(summary, results_dir, names, psd, ratios, mvf_png, 0.0, err_png)
    # the build time is part of the page: measured last, once everything else is drawn
    build_s = time.perf_counter() - t0
    context["build_s"] = build_s
    context["run"] = _run(summary, build_s)
    text = templates.render("report.html", **context)
    return Report(path=atomic_write_text(results_dir / REPORT_NAME, text), psd_images=MappingProxyType(psd))


def build_report(results_dir: str | Path, *, channels: Iterable[str] | None = None) -> Path:
    """Write ``DIR/report.html`` (atomically) from ``DIR/summary.json`` and ``DIR/spectra.npz``.

    :func:`render_report`, returning the path only.

    Parameters
    ----------
    results_dir : str or Path
        The results folder; see the module docstring for its layout.
    channels : iterable of str, optional
        Channels that get figures; default :func:`figure_channels`.

    Returns
    -------
    Path
        The report file.
    """
    return render_report(results_dir, channels=channels).path
