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

Figures are drawn for :func:`figure_channels` (the key channels of
``KEY_CHANNELS`` plus any channel that failed in ``fixed`` mode); the
tables list every channel in the summary. Matplotlib is imported only when
a figure is drawn (:mod:`verify.plots`).

>>> path = build_report("out/")            # doctest: +SKIP
>>> images = psd_images("out/")            # {"fixed/carbody.bounce.acc": b"\\x89PNG...", ...}  # doctest: +SKIP
"""

from __future__ import annotations

import base64
import html
import json
import math
import time
import tomllib
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from freqsolver import channels as vocab
from freqsolver.io import atomic_write_text

__all__ = [
    "build_report", "psd_images", "figure_channels", "mvf_channels", "valley_frequencies", "load_summary",
    "KEY_CHANNELS", "FORMAT", "REPORT_NAME",
]

from .summary import FORMAT  # noqa: E402 - the one home of the format string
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
_IMAGE_TYPES = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg", ".svg": "image/svg+xml",
                ".gif": "image/gif", ".webp": "image/webp"}
_psd_cache: dict[tuple, dict[str, bytes]] = {}


# --------------------------------------------------------------------------- loading

def load_summary(results_dir: str | Path) -> dict:
    """Read and check ``DIR/summary.json``.

    Parameters
    ----------
    results_dir : str or Path
        The results folder.

    Returns
    -------
    dict
        The parsed summary.

    Raises
    ------
    FileNotFoundError
        When the folder has no ``summary.json``.
    ValueError
        When its ``format`` is not ``railvib-verify/1``.
    """
    p = Path(results_dir) / "summary.json"
    if not p.is_file():
        raise FileNotFoundError(f"{p}: no summary.json in the results folder (run `verify run` or `verify compare`)")
    with open(p, encoding="utf-8") as fh:
        summary = json.load(fh)
    fmt = summary.get("format") if isinstance(summary, dict) else None
    if fmt != FORMAT:
        raise ValueError(f"{p}: format {fmt!r} is not {FORMAT!r}")
    return summary


def _modes(summary: Mapping) -> list[str]:
    modes = list(summary.get("modes") or {})
    return sorted(modes, key=lambda m: (_MODE_ORDER.index(m) if m in _MODE_ORDER else len(_MODE_ORDER), m))


def _order_key(ch: str) -> tuple[int, str]:
    try:
        return vocab.ALL_CHANNELS.index(ch), ch
    except ValueError:
        return len(vocab.ALL_CHANNELS), ch


def _all_channels(summary: Mapping) -> list[str]:
    names: set[str] = set()
    for m in _modes(summary):
        names.update((summary["modes"][m].get("channels") or {}).keys())
    return sorted(names, key=_order_key)


def figure_channels(summary: Mapping) -> list[str]:
    """The channels that get figures in the report (all channels get table rows).

    All channels when the summary has at most 12; otherwise the channels of
    :data:`KEY_CHANNELS` that it has, plus up to six channels that failed in
    ``fixed`` mode, in vocabulary order.

    Parameters
    ----------
    summary : mapping
        Parsed ``summary.json``.

    Returns
    -------
    list of str
    """
    names = _all_channels(summary)
    if len(names) <= _ALL_CHANNELS_FIGURES:
        return names
    chosen = [c for c in names if c in KEY_CHANNELS]
    fixed = (summary.get("modes") or {}).get("fixed") or {}
    failed = [c for c in names
              if c not in chosen and not (fixed.get("channels") or {}).get(c, {}).get("passed", True)]
    return sorted(chosen + failed[:_MAX_EXTRA_FAILED], key=_order_key)


def _geometry(summary: Mapping) -> tuple[float | None, float | None]:
    """(lc, lt) [m] from the run's resolved system TOML, or None where absent."""
    try:
        geo = tomllib.loads(summary.get("system_toml") or "")["vehicle"]["geometry"]
        return float(geo["lc"]), float(geo["lt"])
    except (tomllib.TOMLDecodeError, KeyError, TypeError, ValueError):
        return None, None


def _rail_model(summary: Mapping) -> str | None:
    """The rail model of the run in words, from its resolved system TOML (None where absent)."""
    try:
        tr = tomllib.loads(summary.get("system_toml") or "")["track"]
    except (tomllib.TOMLDecodeError, KeyError, TypeError):
        return None
    model = tr.get("rail_model", "exact")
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
    with v the speed in m/s.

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
    v = float(speed_kmh) / 3.6
    n = int(f_max * length / v) + 2
    if motion == "bounce":
        freqs = [(2 * i - 1) * v / (2 * length) for i in range(1, n + 1)]
        label = f"valleys (2i−1)v/(2{sym})"
    elif motion == "pitch":
        freqs = [j * v / length for j in range(1, n + 1)]
        label = f"valleys j·v/{sym}"
    else:
        return None
    return {label: [x for x in freqs if x <= f_max]}


# --------------------------------------------------------------------------- figures

def _file_key(results_dir: Path) -> tuple:
    parts = [str(results_dir.resolve())]
    for name in ("summary.json", "spectra.npz"):
        try:
            st = (results_dir / name).stat()
            parts.append((st.st_mtime_ns, st.st_size))
        except FileNotFoundError:
            parts.append(None)
    return tuple(parts)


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


def _render_psds(summary: Mapping, npz, names: Sequence[str], pool: _FigurePool | None = None) -> dict[str, bytes]:
    from . import plots
    pool = pool or _FigurePool()
    out: dict[str, bytes] = {}
    speed = summary.get("speed_kmh")
    lc, lt = _geometry(summary)
    f_ana = _get(npz, "analytic_f")
    for ch in names:
        ana = _get(npz, f"analytic/{ch}")
        for m in _modes(summary):
            ms = summary["modes"][m]
            if ch not in (ms.get("channels") or {}):
                continue
            arrays = [_get(npz, f"{m}/{ch}/{k}") for k in ("f", "psd", "ci_lo", "ci_hi")]
            if f_ana is None or ana is None or any(a is None for a in arrays):
                continue
            f_range = ms.get("f_range_hz") or None
            valleys = valley_frequencies(ch, speed, lc, lt, f_max=(f_range[1] if f_range else 100.0))
            kind = ("psd",) + plots.axis_scales(ch)
            _fig, ax = pool.get(kind)
            ana_mv = _get(npz, f"analytic_moving/{ch}") if m == "moving" else None
            plots.psd_comparison(f_ana, ana, *arrays, channel=ch, mode=m, valleys=valleys, ax=ax,
                                 f_range=f_range, confidence=ms.get("confidence"), psd_moving=ana_mv)
            out[f"{m}/{ch}"] = pool.png(kind)
    return out


def psd_images(results_dir: str | Path, channels: Iterable[str] | None = None) -> dict[str, bytes]:
    """PNG images of the PSD comparison, ``"mode/channel"`` -> PNG bytes (the report's own figures).

    The result is cached per folder and file state, so calling this after
    :func:`build_report` (e.g. from the Rerun writer) draws nothing again.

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
    return _psd_images(Path(results_dir), channels)


def _psd_images(results_dir: Path, channels, pool: _FigurePool | None = None,
                summary: Mapping | None = None) -> dict[str, bytes]:
    given = None if channels is None else tuple(channels)
    key = _file_key(results_dir) + (given,)
    hit = _psd_cache.get(key)
    if hit is None:
        summary = load_summary(results_dir) if summary is None else summary
        names = figure_channels(summary) if given is None else given
        with _spectra(results_dir) as npz:
            hit = _render_psds(summary, npz, names, pool)
        while len(_psd_cache) >= 4:
            _psd_cache.pop(next(iter(_psd_cache)))
        _psd_cache[key] = hit
    return dict(hit)


def _band_ratio_png(summary: Mapping, ch: str, pool: _FigurePool) -> bytes | None:
    from . import plots
    fig = ax = None
    for m in _modes(summary):
        bands = ((summary["modes"][m].get("channels") or {}).get(ch) or {}).get("bands")
        if not bands:
            continue
        if fig is None:
            fig, ax = pool.get("ratio")
        plots.band_ratio_plot(bands, channel=ch, mode=m, ax=ax, annotate=(m == "fixed"))
    return pool.png("ratio") if fig is not None else None


def _departure(d: Mapping) -> float:
    dep = (d or {}).get("max_departure_db")
    return abs(dep) if _finite(dep) else 0.0


def _significant(d: Mapping) -> int:
    return sum(bool(b.get("significant")) for b in (d or {}).get("bands") or ())


def mvf_channels(summary: Mapping, names: Sequence[str], n: int = 6) -> list[str]:
    """Channels drawn in the moving-vs-fixed figure: the ``n`` largest significant departures,
    topped up with figure channels (in their order).

    Parameters
    ----------
    summary : mapping
        Parsed ``summary.json``.
    names : sequence of str
        The report's figure channels (see :func:`figure_channels`).
    n : int
        Number of channels.

    Returns
    -------
    list of str
    """
    mvf = summary.get("moving_vs_fixed") or {}
    have = [c for c in mvf if (mvf[c] or {}).get("bands")]
    sig = sorted((c for c in have if _significant(mvf[c])), key=lambda c: (-_departure(mvf[c]), _order_key(c)))
    chosen = sig[:n]
    chosen += [c for c in names if c in have and c not in chosen][:max(n - len(chosen), 0)]
    return chosen


def _mvf_png(summary: Mapping, names: Sequence[str]) -> bytes | None:
    from . import plots
    mvf = summary.get("moving_vs_fixed") or {}
    data = {ch: mvf[ch]["bands"] for ch in mvf_channels(summary, names)}
    if not data:
        return None
    fig, ax = plots.new_figure(size=(9.6, 3.6))
    plots.moving_vs_fixed_plot(data, ax=ax)
    return plots.figure_png(fig)


def _stationary_error_png(summary: Mapping) -> bytes | None:
    from . import plots
    err = ((summary.get("modes") or {}).get("moving") or {}).get("stationary_error")
    if not err:
        return None
    mvf = summary.get("moving_vs_fixed") or {}
    measured = {ch: mvf[ch].get("max_departure_db") for ch in err["channels"] if ch in mvf and _significant(mvf[ch])}
    fig, ax = plots.new_figure(size=(9.6, 3.6))
    plots.stationary_error_plot(err, measured=measured or None, speed_kmh=summary.get("speed_kmh"), ax=ax)
    return plots.figure_png(fig)


def _stationary_error_section(summary: Mapping, png: bytes | None) -> str:
    err = ((summary.get("modes") or {}).get("moving") or {}).get("stationary_error")
    if not err:
        return ""
    head = "".join(f"<th>{_e(c)}</th>" for c in err["channels"])
    body = "".join(
        f'<tr><td>{_g(v, 4)}</td><td>{n}</td>'
        + "".join(f'<td>{_f(err["max_db"][c][i], 2)} dB at {_g(err["at_hz"][c][i], 3)} Hz</td>' for c in err["channels"])
        + "</tr>" for i, (v, n) in enumerate(zip(err["speeds_kmh"], err["n_harmonics"])))
    fig = f'<figure class="wide">{_img(png, "stationary assumption error against speed")}</figure>' if png else ""
    return ('<section id="stationary-error"><h2>Stationary assumption against speed</h2>'
            '<p class="note">What the paper\'s method (the vehicle standing, the irregularity moving under it) gets '
            'wrong for the moving vehicle: the largest ratio of moving-frame to stationary band power over the '
            'third-octave bands of the comparison, per channel and speed, from the frequency solvers alone '
            '(freqsolver.moving, docs/moving-frame.md). N: harmonics of the sleeper-passing frequency the moving '
            'frame needed (0: the moving-load/Doppler effect alone).</p>'
            f'{fig}<div class="scroll"><table class="grid"><thead><tr><th>km/h</th><th>N</th>{head}</tr></thead>'
            f'<tbody>{body}</tbody></table></div></section>')


def _power_footer() -> str:
    """"What a pass here means": the headline of the measured detection power (``verify power``), read from the
    packaged ``data/power_table.json`` that docs/verify.md quotes too; says so when the table is absent."""
    from .power_table import headline_text, load_power_table

    t = load_power_table()
    if t is None:
        return ('<section id="power"><h2>What a pass here means</h2><p class="note">The detection power of this '
                'harness has not been measured on this installation (no data/power_table.json): run '
                '<code>verify power --out power --publish</code> (docs/verify.md).</p></section>')
    seeds = ", ".join(f"{n} {m}" for m, n in t.get("seeds", {}).items())
    return ('<section id="power"><h2>What a pass here means</h2><p class="note">How often <code>verify</code> '
            'fails a run whose analytic reference carries a known error (the twin run at the true model, '
            f'{_g(t.get("speed_kmh"), 4)} km/h, {_e(t.get("method"))} synthesis, {_e(seeds)} seeds; docs/verify.md, '
            f'"What a pass means: detection power"). {_e(headline_text(t))} A pass rules out only the errors '
            f'caught at the run\'s record length. Measured by <code>{_e(t.get("command"))}</code>.</p></section>')


def _audit_section(summary: Mapping) -> str:
    """"What each idealisation costs": the ``freqsolver audit`` table at the run's speed, or why it is absent."""
    au = summary.get("audit")
    if not au:
        return ""
    intro = ('<p class="note">Each idealisation of the paper applied one at a time to the fullest model '
             '(wheels coupled through the track, moving frame, Timoshenko rail, statistically linearised Hertz '
             'contact at the irregularity level): the change of band power 10 log10(P<sub>idealised</sub> / '
             'P<sub>reference</sub>) of largest magnitude over the third-octave bands, per channel (accelerations '
             'and contact forces), from the '
             'frequency solvers alone (freqsolver.audit, docs/audit.md). The finite-element rail (2 Hermite '
             'elements per bay, the twin\'s) is set against the exact Euler-Bernoulli rail in the stationary frame (the moving frame has no element rail); sleeper and ballast '
             'channels against the fullest stationary model.</p>')
    if au.get("skipped"):
        return ('<section id="audit"><h2>What each idealisation costs</h2>' + intro
                + f'<p class="note"><strong>Not computed in this run:</strong> {_e(au["skipped"])} '
                f'Run <code>{_e(au.get("command", "freqsolver audit"))}</code>.</p></section>')
    chans, names = au["channels"], au["idealisations"]
    fc = au["fc_hz"]
    rows = []
    for iv, v in enumerate(au["speeds_kmh"]):
        for ii, nm in enumerate(names):
            cells = []
            for ic, _ in enumerate(chans):
                vals = au["db"][ii][iv][ic]
                ok = [(abs(x), x, fc[k]) for k, x in enumerate(vals) if x is not None and _finite(x)]
                if not ok:
                    cells.append("<td>—</td>")
                    continue
                _, x, f = max(ok)
                cells.append(f"<td>{_db(x)}<br><small>{_g(f, 3)} Hz</small></td>")
            rows.append(f"<tr><td>{_g(v, 4)}</td><th>{_e(nm)}</th>{''.join(cells)}</tr>")
    head = "".join(f"<th>{_e(_short_channel(c))}</th>" for c in chans)
    cost = f' Cost: {_g(au.get("seconds"), 3)} s for {_g(au.get("n_solves"))} solves.' if _finite(au.get("seconds")) else ""
    return ('<section id="audit"><h2>What each idealisation costs</h2>' + intro
            + f'<p class="note">{cost}</p><div class="scroll"><table class="grid"><thead><tr><th>km/h</th>'
            f'<th>idealisation</th>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table></div>'
            f'{_audit_twin_table(au)}</section>')


def _db(x) -> str:
    """A change in dB: two decimals, or two significant figures when it is below 0.01 dB (no "-0.00")."""
    return f"{x:+.2f} dB" if abs(x) >= 0.01 or x == 0 else f"{x:+.1e} dB"


def _short_channel(c: str) -> str:
    """``carbody.bounce.acc`` -> ``carbody bounce``; ``contact1.force`` -> ``contact1 force`` (the unit is in the note)."""
    return c.replace(".acc", "").replace(".", " ")


def _audit_twin_table(au: Mapping) -> str:
    """The twin's check of the stationary-frame entry: this run's fixed log against its moving log."""
    twin = au.get("twin")
    if not twin:
        return ('<p class="note">The twin checks three of these entries (Euler-Bernoulli rail, linear contact, '
                'stationary frame) when it is run both ways: <code>verify audit --out DIR</code> '
                '(docs/audit.md). This run has one mode, so none is checked here.</p>')
    from .twin_audit import AGREE_ABS_DB, AGREE_REL, TwinAudit

    rows = [{k: (math.nan if v is None else v) for k, v in r.items()} for r in twin]
    summ = TwinAudit(speed_kmh=float(au["speeds_kmh"][0]), rows=rows, confidence=float("nan")).summary()
    body = "".join(
        f'<tr><th>{_e(r["channel"])}</th><td>{_g(r["fc_hz"], 3)} Hz</td><td>{_db(r["predicted_db"])}</td>'
        f'<td>{_db(r["measured_db"])}</td><td>[{_f(r["ci_lo_db"], 2)}, {_f(r["ci_hi_db"], 2)}] dB</td>'
        f'<td>{r["n_agree"]} of {r["n_bands"]}</td></tr>' for r in summ)
    return ('<h3>The twin\'s check: stationary frame</h3><p class="note">This run\'s fixed log (the paper\'s '
            'stationary frame) against its moving log, the same irregularity profile: per channel the band of largest '
            'predicted change, the change measured with the interval of the moving-vs-fixed table, and in how many '
            f'bands the prediction lies inside the interval widened by {AGREE_REL:.0%} of it + {AGREE_ABS_DB:g} dB. '
            'The rail-model and contact entries: <code>verify audit --out DIR</code>.</p>'
            '<div class="scroll"><table class="grid"><thead><tr><th>channel</th><th>band</th><th>predicted dB</th>'
            f'<th>measured dB</th><th>interval</th><th>agree</th></tr></thead><tbody>{body}</tbody></table></div>')


# --------------------------------------------------------------------------- HTML helpers

def _e(x: Any) -> str:
    return html.escape(str(x), quote=True)


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _qty(x, unit: str, digits: int = 3) -> str:
    """``_g(x) unit``, or a bare em dash when ``x`` is missing (not "— s")."""
    return f"{_g(x, digits)} {unit}" if _finite(x) else _g(x, digits)


def _g(x, digits: int = 3) -> str:
    """Number with ``digits`` significant figures, or an em dash."""
    if not _finite(x):
        return "—" if x is None else _e(x)
    if x == 0:
        return "0"
    if 1e-3 <= abs(x) < 1e5:
        text = f"{x:.{digits}g}"
        return f"{x:.0f}" if "e" in text else text
    return f"{x:.{max(digits - 1, 0)}e}"


def _f(x, nd: int = 2) -> str:
    return f"{x:.{nd}f}" if _finite(x) else ("—" if x is None else _e(x))


def _img(png: bytes, alt: str, mime: str = "image/png") -> str:
    data = base64.b64encode(png).decode("ascii")
    return f'<img src="data:{mime};base64,{data}" alt="{_e(alt)}" loading="eager">'


def _unit(ch: str) -> str:
    try:
        from_vocab = vocab.unit(ch)
    except ValueError:
        return ""
    return from_vocab.replace("^2", "²")


def _badge(ok: bool | None, yes: str = "PASS", no: str = "FAIL") -> str:
    if ok is None:
        return '<span class="badge na">n/a</span>'
    return f'<span class="badge {"pass" if ok else "fail"}">{yes if ok else no}</span>'


def _anchor(ch: str) -> str:
    return "ch-" + ch.replace(".", "-")


def _failed_bands(bands: Sequence[Mapping]) -> str:
    bad = [b for b in bands or () if not b.get("passed", True)]
    if not bad:
        return ""
    parts = [f'{_g(b.get("fc"))} Hz (×{_f(b.get("ratio"))} [{_f(b.get("ci_lo"))}, {_f(b.get("ci_hi"))}])'
             for b in bad[:_MAX_LISTED_BANDS]]
    if len(bad) > _MAX_LISTED_BANDS:
        parts.append(f"+{len(bad) - _MAX_LISTED_BANDS} more")
    return "; ".join(parts)


def _band_counts(c: Mapping) -> tuple[int | None, int | None]:
    bands = c.get("bands")
    if bands:
        return sum(bool(b.get("passed")) for b in bands), len(bands)
    n = c.get("n_bands")
    rate = c.get("pass_rate")
    if _finite(n) and _finite(rate):
        return round(rate * n), int(n)
    return None, None


def _kv_table(rows: Iterable[tuple[str, str]], cls: str = "kv") -> str:
    body = "".join(f"<tr><th>{_e(k)}</th><td>{v}</td></tr>" for k, v in rows)
    return f'<table class="{cls}"><tbody>{body}</tbody></table>'


# --------------------------------------------------------------------------- sections

def _mode_passed(summary: Mapping, mode: str) -> bool | None:
    ms = (summary.get("modes") or {}).get(mode)
    if ms is None:
        return None
    p = ms.get("passed")
    ex = (summary.get("exit") or {}).get(f"{mode}_passed")
    if ex is not None:
        p = bool(p) and bool(ex) if p is not None else bool(ex)
    return None if p is None else bool(p)


def _failed_channels(summary: Mapping, mode: str) -> list[str]:
    chans = ((summary.get("modes") or {}).get(mode) or {}).get("channels") or {}
    return sorted((c for c, v in chans.items() if not v.get("passed", True)), key=_order_key)


#: Per mode: the reference its verdict is made against, and where a failing channel lies outside.
_VERDICT_TEXT = {"fixed": ("the frequency solver", "the analytic interval"),
                 "moving": ("the moving-frame solver (freqsolver.moving: the vehicle moving over the discrete "
                            "supports)", "the moving-frame interval")}


def _verdict_banner(summary: Mapping, mode: str) -> str:
    """The pass/fail banner of one mode's validation."""
    ref, where = _VERDICT_TEXT[mode]
    if _mode_passed(summary, mode):
        n = len(((summary.get("modes") or {}).get(mode) or {}).get("channels") or {})
        return (f'<div class="banner pass" id="{mode}-verdict"><strong>{mode.capitalize()}-mode validation passed'
                f'</strong> — all {n} channels agree with {ref} within the intervals.</div>')
    bad = _failed_channels(summary, mode)
    links = ", ".join(f'<a href="#row-{mode}-{_anchor(c)}">{_e(c)}</a>' for c in bad[:20])
    more = f" and {len(bad) - 20} more" if len(bad) > 20 else ""
    return (f'<div class="banner fail" id="{mode}-verdict"><strong>{mode.upper()}-MODE VALIDATION FAILED</strong>'
            f' — {len(bad)} channel{"s" if len(bad) != 1 else ""} outside {where}'
            f'{": " + links + more if bad else ""}. <code>verify run</code> exits non-zero.</div>')


def _banner(summary: Mapping) -> str:
    out = []
    if _mode_passed(summary, "fixed") is None:
        out.append('<div class="banner info" id="fixed-verdict">No fixed-mode result in this folder.</div>')
    else:
        out.append(_verdict_banner(summary, "fixed"))
    mov = (summary.get("modes") or {}).get("moving")
    if mov is not None and "moving frame" not in str(mov.get("analytic", "")):
        # a summary from before the moving-frame solver: moving logs were compared with the stationary spectra
        chans = mov.get("channels") or {}
        npass = sum(bool(v.get("passed")) for v in chans.values())
        out.append(f'<div class="banner info">Moving mode: {npass} of {len(chans)} channels inside the intervals '
                   '(informational: measures the stationary assumption\'s error; see '
                   '<a href="#moving-vs-fixed">moving vs fixed</a>).</div>')
    elif mov is not None:
        out.append(_verdict_banner(summary, "moving"))
    for m in _modes(summary):
        if summary["modes"][m].get("partial"):
            out.append(f'<div class="banner warn"><strong>Partial log</strong> — the {_e(m)}-mode MCAP '
                       f'({_e(summary["modes"][m].get("mcap", "?"))}) was recovered from an interrupted run; '
                       'its statistics use only the samples it holds.</div>')
    return "\n".join(out)


def _run_section(summary: Mapping, build_s: float | None) -> str:
    modes = _modes(summary)
    timings = summary.get("timings_s") or {}
    rows = [
        ("created", _e(summary.get("created", "—"))),
        ("speed", f'{_g(summary.get("speed_kmh"), 4)} km/h'
                  + (f' ({_g(summary["speed_kmh"] / 3.6, 4)} m/s)' if _finite(summary.get("speed_kmh")) else "")),
        ("seed", _e(summary.get("seed", "—"))),
        ("irregularity synthesis", _e(summary.get("synthesis", "—"))),
    ]
    laws = {m: ((summary["modes"][m] or {}).get("contact") or {}).get("law") for m in modes}
    laws = {m: v for m, v in laws.items() if v}
    if laws:
        P0 = next((((summary["modes"][m] or {}).get("contact") or {}).get("safety") or {}).get("P0") for m in laws)
        text = ", ".join(f"{m}: {'Hertz with loss of contact' if v == 'hertz' else 'linear spring (the paper)'}"
                         for m, v in laws.items())
        rows.append(("wheel-rail contact", f"{_e(text)}" + (f"; static wheel load P0 = {_g(P0, 4)} N" if P0 else "")))
    rail = _rail_model(summary)
    if rail:
        rows.append(("rail", _e(rail)))
    lc, lt = _geometry(summary)
    if lc is not None:
        rows.append(("vehicle geometry", f"lc = {_g(lc)} m (bogie pivots), lt = {_g(lt)} m (wheelbase)"))
    # durations, Welch settings and the frequency/time speed ratio: one column per mode
    t_freq = timings.get("freqsolver")

    def ratio(m):
        wall = timings.get(f"timesim_{m}", summary["modes"][m].get("wall_s"))
        if _finite(wall) and _finite(t_freq) and t_freq > 0:
            return f"{_g(wall / t_freq)}×"
        return "—"

    def welch(m, key):
        return (summary["modes"][m].get("welch") or {}).get(key)

    def rng(m):
        fr = summary["modes"][m].get("f_range_hz") or [None, None]
        return f"{_g(fr[0])}–{_g(fr[-1])} Hz"

    specs = [
        ("MCAP log", lambda m: _e(summary["modes"][m].get("mcap", "—"))
         + (' <b class="bad">(partial, recovered)</b>' if summary["modes"][m].get("partial") else "")),
        ("analysed duration", lambda m: _qty(summary["modes"][m].get("duration_s"), "s")),
        ("simulated time", lambda m: _qty(summary["modes"][m].get("simulated_s"), "s")),
        ("sampling rate", lambda m: _qty(summary["modes"][m].get("fs_hz"), "Hz", 4)),
        ("simulation wall time", lambda m: _qty(summary["modes"][m].get("wall_s"), "s")),
        ("wall s per simulated s", lambda m: _g(summary["modes"][m].get("seconds_per_simulated_second"))),
        ("time / frequency solver wall time", ratio),
        ("Welch window, segment, overlap",
         lambda m: f'{_e(welch(m, "window") or "—")}, {_e(welch(m, "nperseg") or "—")}, '
                   f'{_e(welch(m, "noverlap") or "—")} samples'),
        # scipy's detrend=False read "False" in the table: say "none"
        ("detrend, transient discarded", lambda m: f'{_e(welch(m, "detrend") or "none")}, '
                                                   f'{_qty(welch(m, "discard_s"), "s")}'),
        ("segments, equivalent dof", lambda m: f'{_g(welch(m, "n_segments"))}, {_g(welch(m, "dof"), 4)}'),
        ("confidence", lambda m: (_f(100 * summary["modes"][m]["confidence"], 1) + " %")
         if _finite(summary["modes"][m].get("confidence")) else "—"),
        ("bands, comparison range", lambda m: f'{_e(summary["modes"][m].get("bands", "—"))}, {rng(m)}'),
        ("interval for synthesis", lambda m: _e(summary["modes"][m].get("method", "—"))),
    ]
    mode_table = ""
    if modes:
        head = "".join(f"<th>{_e(m)}</th>" for m in modes)
        body = "".join(f"<tr><th>{_e(label)}</th>" + "".join(f"<td>{fn(m)}</td>" for m in modes) + "</tr>"
                       for label, fn in specs)
        mode_table = f'<table class="grid modes"><thead><tr><th></th>{head}</tr></thead><tbody>{body}</tbody></table>'
    stage_names = {"freqsolver": "frequency solve", "timesim_fixed": "time simulation, fixed",
                   "timesim_moving": "time simulation, moving", "read": "MCAP read", "welch": "Welch PSDs",
                   "compare": "comparison", "transfer": "transfer check", "comfort_safety": "comfort and safety",
                   "stationary_error": "stationary assumption vs speed (solvers)",
                   "write": "outputs written", "report": "report", "rrd": "Rerun recording",
                   "rrd_background": "Rerun recording, in a worker beside the report (overlapped, not added)"}
    t_rows = [(stage_names.get(k, k), f"{_g(v)} s") for k, v in timings.items()]
    post = [k for k in ("read", "welch", "compare", "transfer", "comfort_safety", "write", "report", "rrd")
            if _finite(timings.get(k))]
    if post:
        t_rows.append((f"post-processing ({' + '.join(stage_names.get(k, k) for k in post)})",
                       f"{_g(sum(timings[k] for k in post))} s"))
    if build_s is not None:
        t_rows.append(("this report file (built by verify.report)", f"{_g(build_s)} s"))
    versions = summary.get("versions") or {}
    toml = summary.get("system_toml") or ""
    return (
        '<section id="run"><h2>Run</h2><div class="cols">'
        f'<div>{_kv_table(rows)}</div>'
        f'<div><h3>Timings</h3>{_kv_table(t_rows)}</div>'
        f'<div><h3>Versions</h3>{_kv_table((k, _e(v)) for k, v in versions.items())}</div></div>'
        f'<h3>Logs, Welch settings and speed</h3><div class="scroll">{mode_table}</div>'
        '<p class="note">Time / frequency solver wall time: the time-domain twin\'s wall time for the mode divided '
        'by the frequency solver\'s (all channels).</p>'
        '<details><summary>System parameters (resolved TOML)</summary>'
        f'<pre>{_e(toml) if toml else "(not recorded)"}</pre></details></section>')


def _verdict_table(summary: Mapping, mode: str, figs: set[str]) -> str:
    ms = summary["modes"][mode]
    chans = ms.get("channels") or {}
    passed = _mode_passed(summary, mode)
    nfail = len(_failed_channels(summary, mode))
    rows = []
    for ch in sorted(chans, key=_order_key):
        c = chans[ch] or {}
        ok = c.get("passed")
        k, n = _band_counts(c)
        unit = _unit(ch)
        ci = c.get("rms_ratio_ci") or [None, None]
        name = f'<a href="#{_anchor(ch)}">{_e(ch)}</a>' if ch in figs else _e(ch)
        rate = c.get("pass_rate")
        rows.append(
            f'<tr id="row-{_e(mode)}-{_anchor(ch)}" class="{"pass" if ok else "fail"}" data-channel="{_e(ch)}" '
            f'data-mode="{_e(mode)}" data-passed="{"true" if ok else "false"}">'
            f'<td class="ch">{name}</td>'
            f'<td>{_f(100 * rate, 0) + " %" if _finite(rate) else "—"}</td>'
            f'<td>{f"{k}/{n}" if n is not None else "—"}</td>'
            f'<td>{_g(c.get("rms_est"))} {unit}</td><td>{_g(c.get("rms_ana"))} {unit}</td>'
            f'<td>{_f(c.get("rms_ratio"), 3)} [{_f(ci[0], 3)}, {_f(ci[-1], 3)}]</td>'
            f'<td>{_f(c.get("lsd_db"), 2)}</td>'
            f'<td class="bad">{_failed_bands(c.get("bands") or ())}</td>'
            f'<td>{_badge(None if ok is None else bool(ok))}</td></tr>')
    head = (f'<h3 id="verdicts-{_e(mode)}">{_e(mode)} mode {_badge(passed)} '
            f'<span class="sub">{len(chans) - nfail} of {len(chans)} channels pass</span></h3>'
            f'<p class="note">{_e(_MODE_NOTE.get(mode, ""))}</p>')
    table = (
        f'<table class="grid verdicts" data-mode="{_e(mode)}"><thead><tr><th>channel</th><th>band pass rate</th>'
        '<th>bands passed</th><th>RMS time</th><th>RMS analytic</th><th>RMS ratio [interval]</th>'
        '<th>LSD [dB]</th><th>failed bands: fc (ratio [interval])</th><th>verdict</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table>')
    return head + f'<div class="scroll{" tall" if len(rows) > 24 else ""}">{table}</div>'


def _verdicts_section(summary: Mapping, figs: set[str]) -> str:
    modes = _modes(summary)
    if not modes:
        return '<section id="verdicts"><h2>Verdicts</h2><p>No mode results in this folder.</p></section>'
    ms0 = summary["modes"][modes[0]]
    conf = ms0.get("confidence")
    intro = ('<p class="note">A band passes when the analytic band power lies inside the Welch estimate\'s '
             f'{_f(100 * conf, 0) + " %" if _finite(conf) else ""} interval (ratio time/analytic with its '
             'interval, from the equivalent degrees of freedom). RMS over the comparison range; LSD is the '
             'log-spectral distance between estimate and analytic PSD.</p>')
    return ('<section id="verdicts"><h2>Pass/fail per channel</h2>' + intro
            + "".join(_verdict_table(summary, m, figs) for m in modes) + "</section>")


def _mvf_section(summary: Mapping, mvf_png: bytes | None) -> str:
    mvf = summary.get("moving_vs_fixed") or {}
    if not mvf:
        return ""
    rows, statements = [], []
    ranked = sorted((c for c in mvf if _significant(mvf[c])), key=lambda c: (-_departure(mvf[c]), _order_key(c)))
    for ch in ranked:
        if (mvf[ch] or {}).get("statement"):
            statements.append(f"<li><b>{_e(ch)}</b>: {_e(mvf[ch]['statement'])}</li>")
    for ch in sorted(mvf, key=lambda c: (-_departure(mvf[c]) if _significant(mvf[c]) else 0.0, _order_key(c))):
        d = mvf[ch] or {}
        bands = d.get("bands") or []
        nsig = sum(bool(b.get("significant")) for b in bands)
        nraw = sum(bool(b.get("significant_raw", b.get("significant"))) for b in bands)
        dep, rdep = d.get("max_departure_db"), d.get("max_departure_raw_db")
        rows.append(
            f'<tr class="{"sig" if nsig else ""}" data-channel="{_e(ch)}"><td class="ch">{_e(ch)}</td>'
            f'<td>{_signed(dep)}</td><td>{_g(d.get("at_hz"))}</td><td>{nsig}/{len(bands)}</td>'
            f'<td>{_signed(rdep) if rdep is not None else "—"}</td><td>{nraw}/{len(bands)}</td>'
            f'<td class="left">{_e(d.get("statement", ""))}</td></tr>')
    fig = f'<figure class="wide">{_img(mvf_png, "moving vs fixed band power ratio")}</figure>' if mvf_png else ""
    if ranked:
        more = (f'<p class="note">{len(statements) - 10} more in the table below.</p>'
                if len(statements) > 10 else "")
        lst = (f'<p>{len(ranked)} of {len(mvf)} channels differ significantly in at least one band'
               f'{"; the largest departures:" if statements else "."}</p>'
               f'<ul class="statements">{"".join(statements[:10])}</ul>{more}')
    else:
        lst = '<p>No channel differs significantly between the moving and the fixed vehicle.</p>'
    norm = any((mvf[c] or {}).get("normalised") for c in mvf)
    assumes = next((mvf[c]["assumes"] for c in mvf if (mvf[c] or {}).get("assumes")), "")
    note = ('Each run\'s band power of a channel over that of its own logged input (the irregularity at the '
            'wheel that drives it, bin by bin, each relative to the stationary analytic on its own Welch bins), '
            'moving over fixed, per band, with its interval; a band is significant when the interval excludes 1 '
            '(0 dB). Both runs saw the same synthesised profile, the shorter one only part of it: the raw ratio '
            'of band powers (also shown) moves with that stretch of input, the normalised one does not. This is '
            'the measured error of treating the discretely supported track as stationary.'
            + (f' The interval assumes: {_e(assumes)}.' if assumes else '')) if norm else (
            'Band power of the moving-vehicle run over that of the fixed-vehicle run, per band, with '
            'its interval; a band is significant when the interval excludes 1 (0 dB). This is the measured error '
            'of treating the discretely supported track as stationary.')
    what = "input-normalised" if norm else "band power"
    return (
        '<section id="moving-vs-fixed"><h2>Moving vs fixed</h2>'
        f'<p class="note">{note}</p>'
        f'{lst}{fig}{_mvf_band_table(mvf, ranked[:6]) if norm else ""}'
        '<h3>All channels, largest significant departure first</h3>'
        f'<div class="scroll{" tall" if len(rows) > 24 else ""}">'
        f'<table class="grid mvf"><thead><tr><th>channel</th><th>largest departure [dB] ({what})</th>'
        '<th>at [Hz]</th><th>significant bands</th><th>raw: largest departure [dB]</th>'
        '<th>raw: significant bands</th><th>statement</th></tr></thead>'
        f'<tbody>{"".join(rows)}</tbody></table></div></section>')


def _signed(x) -> str:
    """A dB figure with its sign, two decimals, or an em dash."""
    return (("+" if _finite(x) and x > 0 else "") + _f(x, 2)) if x is not None else "—"


def _mvf_band_table(mvf: Mapping, channels: Sequence[str]) -> str:
    """Per band, for the channels with the largest departures: the input-normalised moving/fixed ratio with
    its interval and the moving frame's prediction of it, beside the raw band-power ratio."""
    if not channels:
        return ""
    fcs = sorted({round(b["fc"], 6) for c in channels for b in mvf[c].get("bands") or []})

    def cell(b):
        if b is None:
            return "<td>—</td>"
        n = b.get("normalised")
        if not n:
            return f'<td>{_f(b.get("ratio_moving_over_fixed"), 3)}</td>'
        pred = n.get("predicted")
        return (f'<td class="{"sig" if b.get("significant") else ""}">{_f(n["ratio"], 3)} '
                f'[{_f(n["ci_lo"], 3)}, {_f(n["ci_hi"], 3)}]'
                + (f'<br><span class="sub">pred {_f(pred, 3)} · raw {_f(b.get("ratio_moving_over_fixed"), 3)}'
                   f'</span>' if pred is not None else "") + '</td>')

    by = {c: {round(b["fc"], 6): b for b in mvf[c].get("bands") or []} for c in channels}
    body = "".join(f'<tr><td>{_g(fc)}</td>{"".join(cell(by[c].get(fc)) for c in channels)}</tr>' for fc in fcs)
    head = "".join(f"<th>{_e(c)}</th>" for c in channels)
    return ('<h3>Per band: moving / fixed, each over its input [interval], the moving frame\'s prediction and '
            'the raw band-power ratio</h3><div class="scroll"><table class="grid mvf-bands"><thead><tr>'
            f'<th>band [Hz]</th>{head}</tr></thead><tbody>{body}</tbody></table></div>')


def _channel_card(summary: Mapping, ch: str, psd: Mapping[str, bytes], ratio_png: bytes | None) -> str:
    modes = _modes(summary)
    imgs = [f'<figure>{_img(psd[f"{m}/{ch}"], f"PSD {ch} {m}")}</figure>' for m in modes if f"{m}/{ch}" in psd]
    missing = [m for m in modes if f"{m}/{ch}" not in psd and ch in (summary["modes"][m].get("channels") or {})]
    if ratio_png:
        imgs.append(f'<figure>{_img(ratio_png, f"band ratio {ch}")}</figure>')
    rows = []
    for m in modes:
        c = (summary["modes"][m].get("channels") or {}).get(ch)
        if c is None:
            continue
        ci = c.get("rms_ratio_ci") or [None, None]
        k, n = _band_counts(c)
        rows.append(f'<tr class="{"pass" if c.get("passed") else "fail"}"><th>{_e(m)}</th>'
                    f'<td>{f"{k}/{n}" if n is not None else "—"}</td>'
                    f'<td>{_f(c.get("rms_ratio"), 3)} [{_f(ci[0], 3)}, {_f(ci[-1], 3)}]</td>'
                    f'<td>{_f(c.get("lsd_db"), 2)}</td><td>{_badge(c.get("passed"))}</td></tr>')
    stmt = ((summary.get("moving_vs_fixed") or {}).get(ch) or {}).get("statement")
    facts = ('<div class="facts"><table class="grid"><thead><tr><th>mode</th><th>bands passed</th>'
             '<th>RMS ratio [interval]</th><th>LSD [dB]</th><th>verdict</th></tr></thead>'
             f'<tbody>{"".join(rows)}</tbody></table>'
             + (f'<p><b>moving vs fixed:</b> {_e(stmt)}</p>' if stmt else "")
             + (f'<p class="note">No spectra saved for {", ".join(map(_e, missing))}.</p>' if missing else "")
             + '</div>')
    # two columns: PSD fixed | PSD moving, then band ratio | the channel's numbers
    cells = imgs + [facts]
    if len(cells) % 2:
        cells.append("<div></div>")
    failed = any(not ((summary["modes"][m].get("channels") or {}).get(ch) or {}).get("passed", True)
                 for m in modes if m == "fixed")
    return (f'<article class="card{" failed" if failed else ""}" id="{_anchor(ch)}"><h3>{_e(ch)} '
            f'<span class="sub">{_e(_psd_unit(ch))}</span></h3><div class="figs">{"".join(cells)}</div></article>')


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


def _spectra_section(summary: Mapping, names: Sequence[str], psd: Mapping[str, bytes],
                     ratios: Mapping[str, bytes | None]) -> str:
    if not names:
        return ""
    lc, lt = _geometry(summary)
    groups: dict[str, list[str]] = {}
    for ch in names:
        groups.setdefault(_group(ch), []).append(ch)
    parts = []
    for g, chs in groups.items():
        parts.append(f'<h3 class="group">{_e(g)}</h3>' + "".join(_channel_card(summary, c, psd, ratios.get(c))
                                                             for c in chs))
    total = len(_all_channels(summary))
    vnote = (f" Dashed vertical lines: geometric-filter valleys of the car body (lc = {_g(lc)} m) and bogies "
             f"(lt = {_g(lt)} m) at {_g(summary.get('speed_kmh'), 4)} km/h.") if lc is not None else ""
    return ('<section id="spectra"><h2>Spectra and band ratios</h2>'
            f'<p class="note">Figures for {len(names)} of {total} channels (key channels and any channel that failed '
            'in fixed mode); every channel is in the tables above. Black: analytic PSD (freqsolver); blue: Welch '
            f'estimate (timesim) with its shaded interval.{vnote} Band ratios: circles fixed, squares moving, '
            'red = failed band.</p>' + "".join(parts) + "</section>")


def _paper_section(summary: Mapping, results_dir: Path) -> str:
    paper = summary.get("paper")
    if not paper:
        return ""
    rows = []
    for c in paper.get("claims") or []:
        holds = c.get("holds")
        rows.append(f'<tr class="{"pass" if holds else "fail"}" data-claim="{_e(c.get("id", ""))}">'
                    f'<td class="left">{_e(c.get("id", ""))}</td><td class="left">{_e(c.get("claim", ""))}</td>'
                    f'<td class="left">{_e(c.get("metric", ""))}</td><td>{_e(c.get("value", ""))}</td>'
                    f'<td>{_badge(None if holds is None else bool(holds), "holds", "does not hold")}</td></tr>')
    figs, missing = [], []
    root = results_dir.resolve()
    for name in paper.get("figures") or []:
        p = (results_dir / str(name)).resolve()
        mime = _IMAGE_TYPES.get(p.suffix.lower())
        if root not in p.parents or mime is None or not p.is_file():
            missing.append(str(name))
            continue
        figs.append(f'<figure>{_img(p.read_bytes(), str(name), mime)}<figcaption>{_e(name)}</figcaption></figure>')
    nh = sum(bool(c.get("holds")) for c in paper.get("claims") or [])
    table = ('<table class="grid claims"><thead><tr><th>id</th><th>claim (Xu et al. 2016, Section 5)</th>'
             f'<th>metric</th><th>value</th><th>holds?</th></tr></thead><tbody>{"".join(rows)}</tbody></table>')
    moving = paper.get("frame") == "moving"
    changes = ""
    if paper.get("changes"):
        ch = [r for r in paper["changes"] if r["status"] in ("holds -> fails", "fails -> holds")]
        n_nd = sum(r["status"] == "not defined" for r in paper["changes"])
        body = "".join(f'<tr><td class="left">{_e(r["id"])}</td><td>{_e(r["status"])}</td>'
                       f'<td class="left">{_e(r["stationary_value"])}</td><td class="left">{_e(r["moving_value"])}</td></tr>'
                       for r in ch)
        changes = (f'<h3>Claims that change when the vehicle moves</h3><p class="note">{len(ch)} of '
                   f'{len(paper["changes"])} claims change between the stationary vehicle (the paper\'s method) and '
                   f'the moving vehicle (moving frame); {n_nd} are not defined in the moving frame (sleeper and '
                   'ballast have no channel under a moving wheel).</p><div class="scroll"><table class="grid claims">'
                   '<thead><tr><th>id</th><th>change</th><th>stationary value</th><th>moving value</th></tr></thead>'
                   f'<tbody>{body}</tbody></table></div>')
    return ('<section id="paper"><h2>Paper claims' + (" — moving vehicle" if moving else "") + '</h2>' + changes
            + f'<p class="note">{nh} of {len(rows)} claims hold{" on the moving vehicle" if moving else ""}.</p>'
            f'<div class="scroll">{table}</div>'
            + (f'<div class="figs">{"".join(figs)}</div>' if figs else "")
            + (f'<p class="note">Figures listed but not found in the results folder: {_e(", ".join(missing))}</p>'
               if missing else "") + "</section>")


_CSS = """
:root{--fail:#c0162b;--pass:#1e7a3c;--ink:#1d232b;--mute:#5b6570;--line:#dfe3e8}
*{box-sizing:border-box}
body{margin:0;background:#f4f5f7;color:var(--ink);
  font:14px/1.45 "DejaVu Sans",system-ui,-apple-system,"Segoe UI",Roboto,Arial,sans-serif}
header{background:#1d2a3a;color:#fff;padding:14px 24px}
header h1{margin:0;font-size:21px;font-weight:600}
header p{margin:2px 0 0;color:#c9d3df;font-size:13px}
nav{background:#fff;border-bottom:1px solid var(--line);padding:6px 24px;font-size:13px;position:sticky;top:0;z-index:2}
nav a{margin-right:14px;color:#1f5fa8;text-decoration:none;white-space:nowrap;display:inline-block}
nav .chs{display:block;font-size:12px;margin-top:2px}
nav .chs a{margin-right:10px;font-family:"DejaVu Sans Mono",monospace}
main{max-width:1240px;margin:0 auto;padding:12px 20px 40px}
section{background:#fff;border:1px solid var(--line);border-radius:6px;padding:8px 18px 14px;margin:14px 0}
h2{font-size:18px;margin:8px 0 8px;border-bottom:1px solid var(--line);padding-bottom:4px}
h3{font-size:15px;margin:14px 0 6px}
h3.group{text-transform:capitalize;color:var(--mute);border-bottom:1px dashed var(--line);margin-top:20px}
.sub{font-weight:400;color:var(--mute);font-size:13px;margin-left:6px}
.note{color:var(--mute);font-size:12.5px;margin:4px 0 8px}
.banner{border-radius:6px;padding:10px 14px;margin:12px 0 0;font-size:14px}
.banner.fail{background:#fde8ea;border:2px solid var(--fail);color:#7d0d1b;font-size:16px}
.banner.fail strong{font-size:18px;letter-spacing:.02em}
.banner.pass{background:#e6f4ea;border:1px solid #8cc79f;color:#14532a}
.banner.info{background:#eef3f9;border:1px solid #c4d3e6}
.banner.warn{background:#fff6df;border:1px solid #e6c35c}
.badge{display:inline-block;padding:0 7px;border-radius:3px;font-size:12px;font-weight:700;color:#fff;
  vertical-align:1px}
.badge.pass{background:var(--pass)}.badge.fail{background:var(--fail)}.badge.na{background:#8a939c}
table{border-collapse:collapse;font-size:12.5px}
th,td{padding:3px 8px;border-bottom:1px solid var(--line);text-align:right;vertical-align:top;white-space:nowrap}
td.left,td.bad{white-space:normal}
.tall{max-height:560px;overflow:auto;border:1px solid var(--line);border-radius:4px}
table.modes th{text-align:left;font-weight:400;color:var(--mute)}
table.modes thead th{font-weight:600;color:var(--ink);text-align:center}
table.modes td{text-align:left}
b.bad{color:var(--fail)}
thead th{background:#f0f2f5;text-align:center;font-weight:600;position:sticky;top:0}
table.kv th{text-align:left;color:var(--mute);font-weight:400;padding-left:0}
table.kv td{text-align:left}
td.ch,td.left{text-align:left}
td.ch{font-family:"DejaVu Sans Mono",monospace;font-size:12px;white-space:nowrap}
td.bad{color:var(--fail);text-align:left;font-size:12px;min-width:180px}
tr.fail td{background:#fdeef0}
tr.fail td.ch{font-weight:700}
tr.sig td{background:#fff8e6}
.scroll{overflow-x:auto}
.cols{display:flex;flex-wrap:wrap;gap:8px 40px}
details{margin:8px 0}
summary{cursor:pointer;color:#1f5fa8}
pre{background:#f6f8fa;border:1px solid var(--line);padding:8px;font-size:12px;max-height:420px;overflow:auto}
.card{border-top:1px solid var(--line);padding:4px 0 8px}
.card.failed h3{color:var(--fail)}
.figs{display:grid;grid-template-columns:repeat(2,minmax(0,1fr));gap:8px 12px;align-items:start}
figure{margin:0}
figure img{display:block;max-width:100%;height:auto;border:1px solid var(--line);background:#fff}
figure.wide img{max-width:100%}
figcaption{font-size:12px;color:var(--mute)}
.facts p{margin:6px 0;font-size:13px}
ul.statements{margin:4px 0 10px;padding-left:20px}
footer{color:var(--mute);font-size:12px;text-align:center;padding:10px}
code.key{color:var(--mute);font-size:11px;margin-left:4px}
"""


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


def _figure_name(q: str) -> str:
    name = _FIGURE_NAMES.get(q)
    return f'{_e(name)} <code class="key">{_e(q)}</code>' if name else f"<code>{_e(q)}</code>"


def _comfort_section(summary: Mapping) -> str:
    """Comfort and safety: analytic, logged, interval and verdict per figure (verify.indices)."""
    parts = []
    for mode in _modes(summary):
        cs = summary["modes"][mode].get("comfort_safety")
        if not cs:
            continue
        body = "".join(
            f'<tr><td class="left">{_figure_name(r["quantity"])}</td><td>{_e(str(r["location"]).replace("_", " "))}</td>'
            f'<td class="num">{_g(r["analytic"], 4)}</td>'
            f'<td class="num">{_g(r["logged"], 4)}</td><td class="num">[{_g(r["ci_lo"], 4)}, {_g(r["ci_hi"], 4)}]</td>'
            f'<td>{_e(str(r["unit"]).replace("^2", "²"))}</td><td class="num">{_g(r.get("p_value"), 2)}</td><td>{_badge(r["passed"], "ok")}</td>'
            f'<td class="note">{_e(r["interval"])}</td></tr>' for r in cs["rows"])
        removed = cs.get("lines_removed_hz") or []
        lines_txt = (f'; sleeper-passing lines at {", ".join(_g(x, 4) for x in removed[:4])}{" …" if len(removed) > 4 else ""}'
                     ' Hz fitted and subtracted from the log first (rows <code>*_with_lines</code> and '
                     '<code>force_line_amp</code> judge them)' if removed else "")
        parts.append(
            f'<h3>{_e(mode)} mode {_badge(cs["passed"])}</h3>'
            f'<p class="note">Analytic side: {_e(cs.get("analytic", "stationary (freqsolver.solve)"))}{lines_txt}. '
            f'{cs["n_failed"]} of {cs["n_judged"]} figures outside their {_f(100 * cs["confidence"], 0)} % '
            f'intervals over {_g(cs["duration_s"], 4)} s; family-wise verdict: smallest p {_g(cs["min_p"], 2)} against '
            f'{_g(cs["p_threshold"], 2)} (Bonferroni over {cs["n_family"]} figures).</p>'
            '<div class="scroll tall"><table class="grid comfort"><thead><tr><th>figure</th><th>where</th>'
            '<th>analytic</th><th>logged</th><th>interval</th><th>unit</th><th>p</th><th>verdict</th>'
            f'<th>interval from</th></tr></thead><tbody>{body}</tbody></table></div>')
    if not parts:
        return ""
    intro = ('<p class="note">Ride comfort at the car-body floor (over each bogie and mid-car: ISO 2631-1 Wk and '
             'EN 12299 Wb weighted RMS, Sperling Wz, the 5 s comfort Cc percentiles and the vertical mean comfort '
             'N<sub>MV,z</sub>) and running safety per wheel (dQ/Q, Rice crossing rates, largest values, contact loss), '
             'each computed from the spectra (freqsolver.comfort) and from the log (time-domain weighting filters, '
             'counted crossings, run maxima). The interval is where the logged value falls with the stated '
             'probability if the analytic model is right (docs/comfort.md).</p>')
    return '<section id="comfort"><h2>Comfort and safety</h2>' + intro + "".join(parts) + "</section>"


def _safety_png(wheel: Mapping, title: str) -> bytes:
    from . import plots

    fig, axes = plots.new_figure(1, 3, size=(13.5, 3.7))
    plots.running_safety_plot(wheel, axes=axes, title=title)
    return plots.figure_png(fig)


def _running_safety_section(summary: Mapping) -> str:
    """Running safety per contact model: measured figures with intervals, each model's prediction and
    verdict (verify.contact), the curves on log axes, and a Hertz log's spectra against the equivalent
    linearisation."""
    parts = []
    for mode in _modes(summary):
        con = (summary["modes"][mode] or {}).get("contact")
        if not con:
            continue
        law = con.get("law", "linear")
        saf = con.get("safety") or {}
        models = ["linear"] + (["equivalent"] if con.get("equivalent") else [])
        head = "".join(f"<th>{_e(m)}</th><th>verdict</th>" for m in models)
        eq = con.get("equivalent")
        spectra = ""
        if eq:
            lin_ok = [n for n, c in summary["modes"][mode]["channels"].items() if c["passed"]]
            eq_ok = [n for n, c in (eq.get("channels") or {}).items() if c["passed"]]
            n_all = len(summary["modes"][mode]["channels"])
            only_eq = sorted(set(eq_ok) - set(lin_ok))
            neither = sorted(set(summary["modes"][mode]["channels"]) - set(eq_ok) - set(lin_ok))
            spectra = (f'<p>Spectra of the Hertz twin: {len(lin_ok)} of {n_all} channels pass against the linear '
                       f'contact, {len(eq_ok)} against the equivalent linearisation ({_e(eq["closure"])} closure, '
                       f'k<sub>eq</sub>/k<sub>h</sub> {", ".join(_f(k, 4) for k in eq["k_ratio"])}, '
                       f'{eq["iterations"]} iterations). '
                       + (f'Only the equivalent passes: {_e(", ".join(only_eq))}. ' if only_eq else "")
                       + (f'Neither passes: {_e(", ".join(neither))}.' if neither else "") + "</p>")
        cards = []
        for j, w in (saf.get("wheels") or {}).items():
            rows = "".join(
                f'<tr><td class="left">{_e(r["figure"])}</td><td class="num">{_g(r["measured"], 3)}</td>'
                f'<td class="num">[{_g(r["lo"], 3)}, {_g(r["hi"], 3)}]</td><td class="note">{_e(r["method"])}, '
                f'{r["events"]} events</td>'
                + "".join(f'<td class="num">{_g(r.get(m), 3)}</td><td>{_badge(r.get(m + "_verdict") == "inside", "inside", _e(r.get(m + "_verdict", "?")))}</td>'
                          for m in models) + "</tr>" for r in w["figures"])
            lg = w["largest"]
            largest = (f'largest F/P0 measured {_g(lg["measured_f_over_p0"], 3)}; linear model: expected largest '
                       f'{_g(lg["linear_expected_f_over_p0"], 3)} (ratio {_g(lg["ratio_to_linear"], 3)}); re-contact '
                       f'impact estimate of the largest flight {_g(lg["linear_impact_f_over_p0"], 3)} (a flight '
                       f'model checked on single flights of a reduced model only, docs/contact.md)')
            png = _safety_png(w, f"{mode}, wheel {j}: ")
            cards.append(f'<h4>wheel {_e(j)}</h4><p class="note">{largest}.</p>'
                         f'<figure class="wide">{_img(png, f"running safety, wheel {j}")}</figure>'
                         '<div class="scroll"><table class="grid"><thead><tr><th>figure</th><th>measured</th>'
                         f'<th>interval</th><th>from</th>{head}</tr></thead><tbody>{rows}</tbody></table></div>')
        parts.append(f'<h3>{_e(mode)} mode, {_e(law)} contact</h3>{spectra}' + "".join(cards))
    if not parts:
        return ""
    conf = next(float((summary["modes"][m] or {})["contact"]["safety"].get("confidence", 0.99))
                for m in _modes(summary) if (summary["modes"][m] or {}).get("contact"))
    intro = ('<p class="note">Measured from each wheel\'s logged contact force (verify.safety): time in separation '
             '(total force &le; 0), separations and their rate, the unloading exceedance P(dQ/Q &le; &minus;x), '
             'the upper force tail P(F &gt; c P0), the histogram and the largest force, with '
             f'{_f(100 * conf, 0)} % '
             'intervals that account for the correlation of samples (effective sample size, or Poisson on the '
             'clusters of events when there are fewer than 10). Each contact model\'s prediction '
             '(freqsolver.contact: the Gaussian force of the linear model, the equivalent linearisation) is '
             '<em>inside</em>, <em>below</em> or <em>above</em> the measured interval (docs/contact.md).</p>')
    return '<section id="running-safety"><h2>Running safety and contact</h2>' + intro + "".join(parts) + "</section>"


def _html(summary: Mapping, results_dir: Path, names: Sequence[str], psd: Mapping[str, bytes],
          ratios: Mapping[str, bytes | None], mvf_png: bytes | None, build_s: float,
          err_png: bytes | None = None) -> str:
    figs = set(names)
    title = f'railvib validation — {_g(summary.get("speed_kmh"), 4)} km/h, seed {summary.get("seed", "?")}'
    nav = ['<a href="#run">Run</a>', '<a href="#verdicts">Pass/fail</a>']
    if summary.get("moving_vs_fixed"):
        nav.append('<a href="#moving-vs-fixed">Moving vs fixed</a>')
    if ((summary.get("modes") or {}).get("moving") or {}).get("stationary_error"):
        nav.append('<a href="#stationary-error">Stationary assumption</a>')
    if summary.get("audit"):
        nav.append('<a href="#audit">Idealisations</a>')
    if any((summary["modes"][m] or {}).get("comfort_safety") for m in _modes(summary)):
        nav.append('<a href="#comfort">Comfort and safety</a>')
    if any((summary["modes"][m] or {}).get("contact") for m in _modes(summary)):
        nav.append('<a href="#running-safety">Running safety</a>')
    if names:
        nav.append('<a href="#spectra">Spectra</a>')
    if summary.get("paper"):
        nav.append('<a href="#paper">Paper claims</a>')
    if names:
        nav.append('<span class="chs">' + "".join(f'<a href="#{_anchor(c)}">{_e(c)}</a>' for c in names[:16])
                   + "</span>")
    passed = {m: bool((summary["modes"].get(m) or {}).get("passed")) for m in _modes(summary)}
    failed = [m for m, ok in passed.items() if not ok]
    state = (f'{" and ".join(failed).upper()} {"MODE" if len(failed) == 1 else "MODES"} FAILED' if failed else
             "both modes passed" if len(passed) == 2 else f"{next(iter(passed))} mode passed" if passed else "no mode")
    subtitle = f'{state} · created {_e(summary.get("created", "?"))}'

    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f'<title>{_e(title)}</title><style>{_CSS}</style></head><body>'
        f'<header><h1>{_e(title)}</h1><p>{subtitle}</p></header>'
        f'<nav>{"".join(nav)}</nav><main>'
        f'{_banner(summary)}'
        f'{_run_section(summary, build_s)}'
        f'{_verdicts_section(summary, figs)}'
        f'{_mvf_section(summary, mvf_png)}'
        f'{_stationary_error_section(summary, err_png)}'
        f'{_audit_section(summary)}'
        f'{_comfort_section(summary)}'
        f'{_running_safety_section(summary)}'
        f'{_spectra_section(summary, names, psd, ratios)}'
        f'{_paper_section(summary, results_dir)}'
        f'{_power_footer()}'
        f'</main><footer>{_e(FORMAT)} · built by verify.report in {build_s:.2f} s from '
        f'{_e(results_dir.name or str(results_dir))}/summary.json and spectra.npz</footer></body></html>\n')


def build_report(results_dir: str | Path, *, channels: Iterable[str] | None = None) -> Path:
    """Write ``DIR/report.html`` (atomically) from ``DIR/summary.json`` and ``DIR/spectra.npz``.

    Parameters
    ----------
    results_dir : str or Path
        The results folder; see the module docstring for its layout.
    channels : iterable of str, optional
        Channels that get figures; default :func:`figure_channels`. The
        tables always list every channel.

    Returns
    -------
    Path
        The report file.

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
    psd = _psd_images(results_dir, channels if channels is None else names, pool, summary)
    ratios = {ch: _band_ratio_png(summary, ch, pool) for ch in names}
    mvf_png = _mvf_png(summary, names)
    err_png = _stationary_error_png(summary)
    text = _html(summary, results_dir, names, psd, ratios, mvf_png, time.perf_counter() - t0, err_png)
    return atomic_write_text(results_dir / REPORT_NAME, text)
