"""``verify run`` and ``verify compare``: frequency solver vs Exudyn twin, end to end.

Steps (each timed): solve the frequency-domain spectra; run the twin in the
requested modes, logging to MCAP; read the logs (CRC-checked); Welch PSDs of
every logged channel; compare per band with intervals right for the
synthesis method; state the moving-vs-fixed difference; write
``summary.json`` (the typed records of :mod:`verify.summary`) and ``spectra.npz``, ``report.html`` and
``recording.rrd``.

Identical physics: the analytic spectra are computed on the time model's own
rail (Hermite elements, same number per bay): ``track.rail_model = "fe"``.

Verdict: a channel passes when at most ``k`` of its bands fail, with ``k``
the smallest count whose probability under a correct model (independent
bands, each failing with probability ``1 - confidence``) is below
:data:`CHANNEL_FALSE_ALARM`; ``fixed`` mode passes when every channel does.
"""

from __future__ import annotations

import math
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from freqsolver import solve
from freqsolver.errors import ModelInputError
from freqsolver.interrupt import Interrupted
from freqsolver.io import atomic_write_bytes, output_folder
from freqsolver.params import System, load_system

__all__ = ["VerifyConfig", "run_verification", "simulate_and_compare", "compare_logs", "allowed_failures",
           "CHANNEL_FALSE_ALARM", "FORMAT", "write_outputs", "system_from_log"]

from .summary import (FORMAT, BandResult, ChannelResult, Exit, LinesSummary, ModeResult, Summary,  # noqa: E402
                      TransferResult, WelchInfo, write_summary)
# the analytic side of a log and the verdict rule have their homes below this orchestrator (no import circle):
# re-exported here for the callers that knew them here
from .analytic import DEFAULT_NE, analytic_spectra as _analytic, fe_system as _fe_system, system_from_log  # noqa: E402,F401
from .verdict import CHANNEL_FALSE_ALARM, allowed_failures  # noqa: E402


@dataclass(frozen=True)
class VerifyConfig:
    """Settings of ``verify run``.

    Attributes
    ----------
    speed : float
        Vehicle speed [m/s].
    modes : tuple of str
        ``("fixed",)``, ``("moving",)`` or both.
    durations : dict
        Logged duration per mode [s] (defaults keep the whole run under ~3 min on 2 cores).
    seed : int
        Irregularity seed.
    method : str
        ``random_phase`` or ``gaussian``.
    fs : float
        Log rate [Hz].
    f_range : (float, float)
        Compared frequency range [Hz].
    confidence : float
        Per-band confidence of the intervals.
    ne : int
        Hermite rail elements per bay in both solvers.
    rrd : bool
        Write the Rerun recording.
    progress : bool
        Progress bars on stderr.
    resume : bool
        Reuse complete logs of the same settings in the results folder, recompute incomplete ones
        (:mod:`verify.resume`).
    force : bool
        Recompute every log, replacing what the folder holds (a recovered log is moved aside).
    contact : {"linear", "hertz"}
        Contact law of the twin (``timesim run --contact``); a Hertz log is also judged against the
        equivalent linearisation (:mod:`verify.contact`).
    """

    speed: float = 250.0 / 3.6
    modes: tuple = ("fixed", "moving")
    durations: dict = field(default_factory=lambda: {"fixed": 60.0, "moving": 20.0})
    seed: int = 1
    method: str = "random_phase"
    fs: float = 2000.0
    f_range: tuple = (1.0, 80.0)
    confidence: float = 0.99
    ne: int = DEFAULT_NE
    rrd: bool = True
    progress: bool = True
    resume: bool = False
    force: bool = False
    contact: str = "linear"


def compare_logs(logs: dict, system: System, speed: float, *, f_range=(1.0, 80.0), confidence=0.99,
                 method="random_phase", ne: int = DEFAULT_NE, rng_seed: int = 0, coupling: str = "coupled",
                 frame: str = "auto", extras: bool = True, welch_cache: dict | None = None) -> dict:
    """Compare logged signals with the analytic spectra.

    Parameters
    ----------
    logs : dict of str to SignalLog
        Mode -> log (from :func:`timesim.mcaplog.read_log`).
    system : System
        The system the logs were made with.
    speed : float
        [m/s].
    f_range : (float, float)
        Compared range [Hz].
    confidence : float
        Per-band confidence.
    method : str
        Synthesis method of the logs (decides the interval).
    ne : int
        Hermite elements per bay of the time model.
    rng_seed : int
        Seed of the Monte-Carlo used by the random-phase interval.
    coupling : {"coupled", "independent"}
        Track coupling of the analytic side (:func:`freqsolver.solve`); ``"independent"`` is a
        deliberately wrong reference (``verify power``).
    frame : {"auto", "stationary"}
        ``"auto"``: a moving log against the moving frame, a fixed one against the stationary
        spectra. ``"stationary"``: every log against the stationary spectra -- for a moving log a
        deliberately wrong reference (``verify power``); its sleeper-passing lines are still fitted
        and removed as for ``"auto"``, so only the continuous spectrum's frame is wrong.
    extras : bool
        Also the figures beside the band verdict: the transfer check, comfort and safety, the
        contact summary and moving vs fixed (``False``: bands only, ~1.5 s less per 20 s log; a
        mode's ``passed`` is the same, it rests on the bands alone).
    welch_cache : dict, optional
        Filled with, and then read for, each ``(mode, channel)``'s Welch estimate (of the line-removed
        residual for a moving log) and fitted lines: for judging the same logs against several references
        (``verify power``); the caller keeps one dict per set of logs.

    Returns
    -------
    dict
        ``modes`` (per-mode results as in ``summary.json``), ``spectra`` (arrays
        for ``spectra.npz``), ``moving_vs_fixed``, ``timings``, ``ne``.
    """
    if coupling not in ("coupled", "independent"):
        raise ModelInputError("coupling", coupling, "'coupled' or 'independent'")
    if frame not in ("auto", "stationary"):
        raise ModelInputError("frame", frame, "'auto' or 'stationary'")
    from .bands import third_octave_bands
    from .shared_input import moving_vs_fixed

    t0 = time.perf_counter()
    system_fe = _fe_system(system, ne)
    res = _analytic(system_fe, speed, 1.5 * f_range[1], coupling)
    timings = {"freqsolver": time.perf_counter() - t0, "welch": 0.0, "compare": 0.0}
    spectra: dict[str, np.ndarray] = {"analytic_f": res.f}
    modes: dict = {}
    estimates: dict = {}
    # bands whose centres lie in the range: 1-80 Hz gives the 1 Hz ... 80 Hz bands
    bands = third_octave_bands(*f_range, rule="centres")
    rng = np.random.default_rng(rng_seed)
    # both frames logged: each channel's band gain over its logged input, for the moving-vs-fixed ratio
    both = "fixed" in logs and "moving" in logs
    gains: dict = {}
    gain_inputs: dict = {}
    for mode, log in logs.items():
        lf = _log_frame(log, speed, f_range, bands)
        ref = _reference(mode, system_fe, speed, res, lf, bands, frame, coupling)
        chans: dict = {}
        estimates[mode] = {}
        welch_ests: dict = {}
        gains[mode] = {}
        input_cache: dict = {}  # per logged input: its Welch PSD and expected values, shared by its channels
        for name in log.channels:
            with _timed(timings, "welch"):
                est, lines_rec, x = _estimate(mode, name, log, lf, ref, confidence, welch_cache)
            welch_ests[name] = est
            if both:
                _record_gain(name, log, x, est, bands, res, ref, gains[mode], gain_inputs, input_cache, timings)
            with _timed(timings, "compare"):
                cmp_ = _compare(name, est, lf, ref, bands, confidence, method, rng, f_range)
            estimates[mode][name] = cmp_
            chans[name] = _channel_result(cmp_, lines_rec, confidence)
            _spectra_keys(spectra, mode, name, est, confidence, ref)
        if not extras:
            modes[mode] = ModeResult(duration_s=lf.n / lf.fs, f_range_hz=list(f_range), confidence=confidence,
                                     method=method, channel_false_alarm=CHANNEL_FALSE_ALARM,
                                     passed=all(c.passed for c in chans.values()), channels=chans,
                                     analytic=ref.label).to_dict()
            continue
        transfer, comfort_safety, contact = _mode_extras(log, system_fe, speed, res, lf, ref, welch_ests, bands,
                                                         confidence, method, rng_seed, f_range, timings)
        modes[mode] = _mode_result(log, lf, ref, chans, welch_ests, transfer, comfort_safety, contact, confidence,
                                   method, f_range).to_dict()
    # moving vs fixed, each record normalised by its own logged input (verify/shared_input.py)
    mvf = {}
    if extras:
        with _timed(timings, "shared_input"):
            mvf = moving_vs_fixed(estimates, gains, spectra, confidence, inputs=gain_inputs)
    return {"modes": modes, "spectra": spectra, "moving_vs_fixed": mvf, "timings": timings, "ne": ne}


# --------------------------------------------------------------------------- the seams of compare_logs

@contextmanager
def _timed(timings: dict, key: str):
    """Add the block's wall-clock time [s] to ``timings[key]`` (created at the block's end, as before)."""
    t = time.perf_counter()
    try:
        yield
    finally:
        timings[key] = timings.get(key, 0.0) + time.perf_counter() - t


@dataclass(frozen=True)
class _LogFrame:
    """What a log's comparison needs from its metadata: rate [Hz], samples, Welch settings, synthesis
    line spacing [Hz] and band [Hz] (None when not logged), and the analysis frequencies [Hz]."""

    fs: float
    n: int
    settings: object
    spacing: float | None
    line_band: tuple | None
    f_lines: np.ndarray


def _log_frame(log, speed: float, f_range, bands) -> _LogFrame:
    """The Welch settings and analysis frequencies of one log (from its rate, length and metadata)."""
    from .compare import analysis_frequencies
    from .welch import settings_for

    md = log.metadata
    fs = 1e9 / log.signal(log.channels[0]).dt_ns
    n = log.signal(log.channels[0]).values.size
    # >= 8 bins below the lowest frequency of interest, unless that leaves fewer than 8 segments
    settings = settings_for(fs, f_range[0], bins_below_f_low=8, n_samples=n)
    spacing = float(md["line_spacing_hz"]) if "line_spacing_hz" in md else None
    line_band = None
    if "synthesis_band_rad_per_m" in md:
        W1, W2 = (float(w) for w in md["synthesis_band_rad_per_m"].split(","))
        v_log = float(md.get("speed_mps", speed))
        line_band = (v_log * W1 / (2 * np.pi), v_log * W2 / (2 * np.pi))
    f_lines = analysis_frequencies(settings, (bands[0].f1, bands[-1].f2), line_spacing_hz=spacing,
                                   line_band_hz=line_band)
    return _LogFrame(fs=fs, n=n, settings=settings, spacing=spacing, line_band=line_band, f_lines=f_lines)


@dataclass(frozen=True)
class _Reference:
    """The analytic side of one log: ``ana`` (the report grid), ``ana_lines`` (at the analysis
    frequencies), the moving-frame solution ``mvfr`` (None for a fixed log) and whether the stationary
    spectra are the reference (``stationary``: a fixed log, or ``frame="stationary"``)."""

    ana: object
    ana_lines: object
    mvfr: object
    stationary: bool

    @property
    def label(self) -> str:
        """The summary's ``analytic`` text."""
        return "stationary (freqsolver.solve)" if self.stationary else "moving frame (freqsolver.moving)"


def _reference(mode: str, system_fe: System, speed: float, res, lf: _LogFrame, bands, frame: str,
               coupling: str) -> _Reference:
    """The analytic reference of a log: the moving vehicle's own spectra (harmonic balance, with its
    sleeper-passing lines) for a moving log, else the stationary PSD at the synthesis lines."""
    mvfr = None
    if mode == "moving":
        from .moving_frame import moving_analytic

        mvfr = moving_analytic(system_fe, speed, res, lf.f_lines, bands[-1].f2)
        ana, ana_lines = mvfr.display, mvfr.at_lines
    if mvfr is None or frame == "stationary":
        ana, ana_lines = res, solve(system_fe, speed=speed, f=lf.f_lines, coupling=coupling)
    return _Reference(ana=ana, ana_lines=ana_lines, mvfr=mvfr, stationary=mvfr is None or frame == "stationary")


def _estimate(mode: str, name: str, log, lf: _LogFrame, ref: _Reference, confidence: float,
              welch_cache: dict | None):
    """A channel's Welch estimate, its fitted lines (moving log) and the record it was made from
    (the line-removed residual for a moving log), through ``welch_cache`` when given."""
    from .welch import welch

    if welch_cache is not None and (mode, name) in welch_cache:
        return welch_cache[(mode, name)]
    x = log.signal(name).values
    lines_rec = []
    if ref.mvfr is not None:  # fit, check and subtract the static-load lines p f_s (verify/moving_frame.py)
        # the logged irregularities explain the random background at the lines (narrower intervals)
        x, lines_rec = ref.mvfr.remove_lines(name, x, lf.fs, confidence, inputs=[
            log.signal(c).values for c in log.channels if c.startswith("irregularity") and c.endswith(".disp")])
    est = welch(x, lf.settings)
    if welch_cache is not None:
        welch_cache[(mode, name)] = (est, lines_rec, x)
    return est, lines_rec, x


def _record_gain(name: str, log, x, est, bands, res, ref: _Reference, gains: dict, gain_inputs: dict,
                 input_cache: dict, timings: dict) -> None:
    """A channel's band gains over its logged input (for moving vs fixed), into ``gains[name]``."""
    from .shared_input import input_channel, record_gains

    inp = input_channel(name, log.channels)
    if inp is None:
        return
    with _timed(timings, "shared_input"):
        # weights: the analytic input PSD, the same in both frames (the same profile spectrum); each
        # record's gain relative to the stationary analytic on its own bins
        gains[name] = record_gains(x, log.signal(inp).values, est, bands, input_psd=(res.f, res.psd(inp)),
                                   reference=(res.f, res.psd(name)),
                                   frame=None if ref.mvfr is None else (ref.ana.f, ref.ana.psd(name)),
                                   cache=input_cache.setdefault(inp, {}))
        gain_inputs[name] = inp


def _compare(name: str, est, lf: _LogFrame, ref: _Reference, bands, confidence: float, method: str, rng,
             f_range):
    """The channel's band comparison against its reference at the analysis frequencies."""
    from .compare import compare_channel

    return compare_channel(est, lf.f_lines, ref.ana_lines.psd(name), bands=bands, confidence=confidence,
                           method=method, rng=rng, line_spacing_hz=lf.spacing, line_band_hz=lf.line_band,
                           unresolved="skip", f_range=f_range, channel=name)


def _channel_result(cmp_, lines_rec: list, confidence: float) -> ChannelResult:
    """A channel's entry in ``summary.json`` from its :class:`verify.compare.ChannelComparison`.

    Parameters
    ----------
    cmp_ : ChannelComparison
    lines_rec : list of dict
        Its fitted sleeper-passing lines (empty for a fixed log).
    confidence : float
        Per-band confidence (sets the allowed failures).

    Returns
    -------
    ChannelResult
    """
    n_fail = sum(1 for b in cmp_.bands if not b.passed)
    k = allowed_failures(len(cmp_.bands), confidence)
    return ChannelResult(
        pass_rate=float(cmp_.pass_rate), n_bands=len(cmp_.bands), n_failed=n_fail, allowed_failures=k,
        rms_est=float(cmp_.rms_est), rms_ana=float(cmp_.rms_ana), rms_ratio=float(cmp_.rms_ratio),
        rms_ratio_ci=[float(v) for v in cmp_.rms_ratio_ci], lsd_db=float(cmp_.log_spectral_distance_db),
        passed=n_fail <= k, lines=lines_rec,
        bands=[BandResult(fc=float(b.band.fc), f1=float(b.band.f1), f2=float(b.band.f2), ratio=float(b.ratio),
                          ci_lo=float(b.ci_lo), ci_hi=float(b.ci_hi), passed=bool(b.passed)) for b in cmp_.bands])


def _spectra_keys(spectra: dict, mode: str, name: str, est, confidence: float, ref: _Reference) -> None:
    """A channel's arrays for ``spectra.npz``: ``<mode>/<name>/{f,psd,ci_lo,ci_hi}`` (the estimate and
    its interval), ``analytic/<name>`` (stationary, on ``analytic_f``) and, for a moving log judged in
    its own frame, ``analytic_moving/<name>``."""
    lo, hi = est.ci(confidence)
    spectra[f"{mode}/{name}/f"] = est.f
    spectra[f"{mode}/{name}/psd"] = est.psd
    spectra[f"{mode}/{name}/ci_lo"] = lo
    spectra[f"{mode}/{name}/ci_hi"] = hi
    if ref.stationary:
        spectra.setdefault(f"analytic/{name}", ref.ana.psd(name))
    else:  # the moving frame, and the stationary solution it replaces (for the report)
        spectra[f"analytic_moving/{name}"] = ref.ana.psd(name)
        spectra.setdefault(f"analytic/{name}", ref.mvfr.stationary.psd(name))


def _mode_extras(log, system_fe: System, speed: float, res, lf: _LogFrame, ref: _Reference, welch_ests: dict,
                 bands, confidence: float, method: str, rng_seed: int, f_range, timings: dict):
    """The figures beside a mode's band verdict: the transfer check, comfort and safety, the contact summary."""
    mvfr = ref.mvfr
    with _timed(timings, "transfer"):
        transfer = (transfer_check(log, system_fe, f_range=f_range, frame="moving" if mvfr else "stationary")
                    if "irregularity1.disp" in log.channels else {})
    with _timed(timings, "comfort_safety"):
        comfort_safety = _comfort_safety(log, confidence)
    with _timed(timings, "contact"):
        contact = None
        if "contact1.force" in log.channels:
            from .contact import contact_summary

            # the moving frame has no equivalent linearisation here: a moving Hertz log is judged on the
            # stationary predictions of its safety figures only (its spectra against the linear moving frame)
            contact = contact_summary(log, system_fe, speed, lf.f_lines,
                                      welch_ests if mvfr is None else {}, bands=bands, confidence=confidence,
                                      # its own stream: the linear verdicts of later modes stay bit for bit
                                      method=method, rng=np.random.default_rng([rng_seed, 14]), spacing=lf.spacing,
                                      line_band=lf.line_band, f_range=f_range,
                                      duration_s=lf.n / lf.fs, res_lin_full=res, equivalent=mvfr is None)
    return transfer, comfort_safety, contact


def _mode_result(log, lf: _LogFrame, ref: _Reference, chans: dict, welch_ests: dict, transfer: dict, comfort_safety,
                 contact, confidence: float, method: str, f_range) -> ModeResult:
    """A mode's entry in ``summary.json`` (before the run facts that :func:`finish` adds)."""
    st = lf.settings
    mvfr = ref.mvfr
    last = welch_ests[log.channels[-1]]  # the Welch figures of the last channel (all share the settings)
    return ModeResult(
        mcap=Path(log.path).name, partial=bool(log.partial), fs_hz=lf.fs, duration_s=lf.n / lf.fs,
        welch=WelchInfo(window=st.window, nperseg=int(st.nperseg), noverlap=int(st.noverlap), detrend=st.detrend,
                        discard_s=float(st.discard_s), dof=float(last.dof), n_segments=int(last.n_segments)),
        confidence=confidence, bands="third_octave", f_range_hz=list(f_range), method=method,
        channel_false_alarm=CHANNEL_FALSE_ALARM, passed=all(c.passed for c in chans.values()), channels=chans,
        transfer={n: TransferResult(**v) for n, v in transfer.items()}, analytic="moving frame (freqsolver.moving)" if mvfr else "stationary (freqsolver.solve)",
        lines=_lines_summary(chans, mvfr), comfort_safety=comfort_safety, contact=contact)


def _comfort_safety(log, confidence: float) -> dict | None:
    """Comfort and running-safety figures of a log against the analytic ones (:mod:`verify.indices`);
    None when the log lacks the car-body or contact-force channels."""
    need = {"carbody.bounce.acc", "carbody.pitch.acc", "contact1.force"}
    if not need <= set(log.channels) or "synthesis_band_rad_per_m" not in log.metadata:
        return None
    from .indices import analytic_for_log, compare_indices

    wheels = tuple(j for j in (1, 2, 3, 4) if f"contact{j}.force" in log.channels)
    return compare_indices(log, analytic_for_log(log), confidence=confidence, wheels=wheels)


def _lines_summary(chans: dict, mvfr) -> LinesSummary | None:
    """Sleeper-passing lines of a moving log: frequencies removed, and how many fitted amplitudes
    fell inside their intervals (reported, not part of the band verdict)."""
    if mvfr is None:
        return None
    recs = [r for c in chans.values() for r in (c.lines or [])]
    return LinesSummary(f_hz=[float(x) for x in mvfr.line_freqs], treatment="fitted and subtracted before Welch",
                        n_checked=len(recs), n_passed=sum(r["passed"] for r in recs))


def _reference_delay(name: str, wheel_x) -> float:
    """Mean track offset [m] of the wheels that drive a channel (wheel 1 = 0): the
    reference input is shifted by it so the cross-spectrum has no delay bias."""
    x = list(wheel_x)
    base = name.split(".")[0]
    digits = "".join(ch for ch in base if ch.isdigit())
    if base.startswith("bogie"):
        i = int(digits) - 1
        return (x[2 * i] + x[2 * i + 1]) / 2
    if digits and not base.startswith("bogie"):
        return x[int(digits) - 1]
    return sum(x) / len(x)  # car body


def transfer_check(log, system_fe: System, *, f_range=(1.0, 80.0), nperseg: int = 8192, min_coherence: float = 0.9,
                   frame: str = "stationary") -> dict:
    """Transfer functions estimated from the log against the analytic ones.

    An independent, much tighter check than the PSD comparison: with the logged
    input ``irregularity1.disp`` as reference, ``H_est = S_xy / S_xx`` removes
    the scatter of the input sample itself, so what remains is the difference
    between the two solvers (and the estimator's leakage bias, small where the
    coherence is high). Bins with coherence below ``min_coherence`` (deep
    geometric-filter valleys) are left out.

    Parameters
    ----------
    log : SignalLog
    system_fe : System
        The system on the time model's rail; the analytic transfer (per metre
        of profile at wheel 1) is solved at the Welch frequencies themselves.
    f_range : (float, float)
        [Hz].
    nperseg : int
        Welch segment length.
    min_coherence : float
        Bins kept.
    frame : {"stationary", "moving"}
        Analytic side: for a moving log, harmonic 0 of the moving frame (the part
        of the response coherent with the input at the same frequency).

    Returns
    -------
    dict
        channel -> ``{"median_abs_ratio", "p95_abs_dev", "p95_phase_rad", "n_bins"}``.
    """
    from .welch import WelchSettings, cross_spectrum, welch

    sig_x = log.signal("irregularity1.disp")
    fs = 1e9 / sig_x.dt_ns
    x = sig_x.values
    v = float(log.metadata["speed_mps"])
    wheel_x = system_fe.vehicle.wheel_x
    max_shift = int(round(max(wheel_x) / v * fs)) + 1
    usable = x.size - max_shift
    if usable < 256:
        return {}
    nps = min(nperseg, 2 ** int(math.floor(math.log2(usable / 2))))  # at least ~3 half-overlapping segments
    st = WelchSettings(fs=fs, nperseg=nps, noverlap=nps // 2)
    f_all = np.fft.rfftfreq(st.nperseg, 1 / fs)
    fm = f_all[(f_all >= f_range[0]) & (f_all <= f_range[1])]
    res = solve(system_fe, speed=v, f=fm, frame=frame)
    out = {}
    sxx_of: dict = {}
    for name in log.channels:
        # velocity and acceleration are exact derivatives of the displacement in both solvers:
        # checking .disp (and the forces) covers every transfer function
        if name.startswith("irregularity") or name.endswith((".vel", ".acc")):
            continue
        y = log.signal(name).values
        n = int(round(_reference_delay(name, wheel_x) / v * fs))
        xr, yr = (x[:-n], y[n:]) if n > 0 else (x, y)
        sxy = cross_spectrum(xr, yr, st)
        if n not in sxx_of:
            sxx_of[n] = welch(xr, st)
        sxx = sxx_of[n]
        syy = welch(yr, st)
        f = sxx.f
        m = (f >= f_range[0]) & (f <= f_range[1])
        coh = np.abs(sxy.csd[m]) ** 2 / (sxx.psd[m] * syy.psd[m])
        keep = coh >= min_coherence
        if not np.any(keep):
            continue
        Ha = res.transfer(name)
        r = (sxy.csd[m] / sxx.psd[m]) / (Ha * np.exp(2j * np.pi * f[m] * n / fs))
        r = r[keep]
        out[name] = {"median_abs_ratio": float(np.median(np.abs(r))),
                     "p95_abs_dev": float(np.percentile(np.abs(np.abs(r) - 1), 95)),
                     "p95_phase_rad": float(np.percentile(np.abs(np.angle(r)), 95)), "n_bins": int(keep.sum())}
    return out


def write_outputs(out_dir: Path, summary: Summary | dict, spectra: dict | None) -> None:
    """Write ``summary.json`` (:func:`verify.summary.write_summary`) and ``spectra.npz`` atomically.

    Parameters
    ----------
    out_dir : Path
        Results folder.
    summary : Summary or dict
        The summary (schema ``railvib-verify/1``, ``docs/summary.schema.json``; a dict is written as it is).
    spectra : dict of str to ndarray, or None
        Arrays for ``spectra.npz`` (None: leave the file as it is). Stored
        uncompressed: float64 spectra barely compress (3 %) and zlib cost 1.1 s.
    """
    import io

    out_dir.mkdir(parents=True, exist_ok=True)
    write_summary(out_dir / "summary.json", summary)
    if spectra is not None:
        buf = io.BytesIO()
        np.savez(buf, **spectra)
        atomic_write_bytes(out_dir / "spectra.npz", buf.getvalue())


def _versions() -> dict:
    import platform

    import numpy
    import scipy

    from freqsolver import __version__

    out = {"railvib": __version__, "numpy": numpy.__version__, "scipy": scipy.__version__, "python": platform.python_version()}
    try:
        from timesim.exudyn_model import exudyn_version

        out["exudyn"] = exudyn_version()
    except Exception:  # noqa: BLE001 - versions are informative only
        pass
    return out


def finish(out_dir: Path, system: System, speed: float, seed, method: str, cmp: dict, runs: dict, *,
           rrd: bool, timings: dict, paper: dict | None = None, logs: dict | None = None) -> dict:
    """Write summary, spectra, report and recording for a comparison; returns the summary.

    Parameters
    ----------
    out_dir : Path
        Results folder.
    system : System
    speed : float
        [m/s].
    seed : int or None
    method : str
    cmp : dict
        From :func:`compare_logs`.
    runs : dict
        Mode -> run facts (``simulated_s``, ``wall_s``, ``seconds_per_simulated_second``).
    rrd : bool
        Write ``recording.rrd``.
    timings : dict
        Stage timings so far [s] (updated in place with report and rrd).
    paper : dict, optional
        ``verify paper`` results to include.
    logs : dict of str to SignalLog, optional
        The logs already read (saves reading them again for the recording).
    """
    from .overlap import RecordingJob

    if not rrd:
        return _finish(out_dir, system, speed, seed, method, cmp, runs, None, timings, paper)
    sources = dict(logs) if logs else {m: out_dir / cmp["modes"][m]["mcap"] for m in cmp["modes"]}
    source = sources["fixed"] if "fixed" in sources else next(iter(sources.values()))
    # started first: its worker imports rerun on the other core while this process writes and draws the report
    with RecordingJob(source, out_dir / "recording.rrd") as recording:
        return _finish(out_dir, system, speed, seed, method, cmp, runs, recording, timings, paper)


def _finish(out_dir, system, speed, seed, method, cmp, runs, recording, timings, paper) -> dict:
    modes = cmp["modes"]
    for m, facts in runs.items():
        if m in modes:
            modes[m].update(facts)
    timings.update({k: v for k, v in cmp["timings"].items()})
    mv = modes.get("moving")
    if mv and str(mv.get("analytic", "")).startswith("moving frame"):
        # the report's "stationary assumption against speed": solver-only, so here and not in compare_logs,
        # which campaigns and the regression gate call once per log
        from .bands import third_octave_bands
        from .moving_frame import ERROR_SPEEDS_KMH, stationary_error

        tt = time.perf_counter()
        system_fe = _fe_system(system, cmp.get("ne", DEFAULT_NE))
        mv["stationary_error"] = stationary_error(system_fe, (*ERROR_SPEEDS_KMH, speed * 3.6),
                                                  third_octave_bands(*mv["f_range_hz"], rule="centres"))
        timings["stationary_error"] = time.perf_counter() - tt
    summary = Summary(
        format=FORMAT, created=datetime.now(timezone.utc).isoformat(timespec="seconds"),
        versions=_versions(), system_toml=system.to_toml(), speed_kmh=speed * 3.6, seed=seed,
        synthesis=method, timings_s=timings, modes={m: ModeResult.from_dict(d) for m, d in modes.items()},
        moving_vs_fixed=cmp["moving_vs_fixed"], paper=paper,
        exit=Exit(fixed_passed=bool(modes.get("fixed", {}).get("passed", True)),
                  moving_passed=bool(modes.get("moving", {}).get("passed", True))))
    # "What each idealisation costs" (freqsolver.audit, docs/audit.md) at the run's speed: 10 solves, 5 in the
    # moving frame, 1.2-3.2 s at 250 km/h on 2 cores (a few per cent of a run); the run's own moving and fixed
    # logs check the stationary-frame entry (verify.twin_audit.frame_rows); `verify audit` checks the others
    from freqsolver.audit import audit

    from .bands import third_octave_bands
    from .twin_audit import frame_rows

    tt = time.perf_counter()
    f_rng = tuple((modes.get("fixed") or modes.get("moving") or {}).get("f_range_hz", (1.0, 80.0)))
    try:
        au = audit(system, [speed * 3.6], bands=third_octave_bands(*f_rng, rule="centres"))
    except ModelInputError as exc:  # e.g. a fixed-only run at a speed the moving frame refuses: no audit, say why
        au = None
        summary = replace(summary, audit={"skipped": f"the solver audit refused this system or speed: {exc}"})
    if au is not None:
        summary = replace(summary, audit=au.to_dict())
    if au is not None and cmp["moving_vs_fixed"]:
        from .twin_audit import TwinAudit, attach_audit

        rows = frame_rows(cmp["moving_vs_fixed"], au.channels)
        attach_audit(rows, au, speed * 3.6)
        summary.audit["twin"] = TwinAudit(speed_kmh=speed * 3.6, rows=rows, confidence=float("nan")).to_dict()["rows"]
    timings["audit"] = time.perf_counter() - tt
    t = time.perf_counter()
    write_outputs(out_dir, summary, cmp["spectra"])
    timings["write"] = time.perf_counter() - t
    t = time.perf_counter()
    from .report import render_report

    report = render_report(out_dir)  # its PSD figures go on to the recording
    timings["report"] = time.perf_counter() - t
    if recording is not None:
        t = time.perf_counter()
        recording.close(psd_images=report.psd_images, texts={"summary": summary_text(summary)})  # the record itself: no dict round trip
        timings["rrd"] = time.perf_counter() - t  # what the recording added to this call's time
        if recording.background:
            timings["rrd_background"] = recording.worker_s  # the worker's own time, beside the report
    write_outputs(out_dir, summary, None)  # only the timings changed (summary.timings_s is this dict)
    return summary.to_dict()


def summary_text(summary: Summary | dict, verbose: bool = True) -> str:
    """The console summary: per mode the verdict with its counts, the channels that failed or are marginal
    (every channel with ``verbose``), the comfort-and-safety verdicts and the moving-vs-fixed departures.

    Parameters
    ----------
    summary : Summary or dict
        The summary; a dict as written to ``summary.json`` is read with :meth:`Summary.from_dict`.
    verbose : bool
        Every channel's row and the full moving-vs-fixed statements (the Rerun recording's text and
        ``verify run -v``); otherwise only the rows that need a look ("marginal": passed with failed bands
        the multiplicity rule allows, or an RMS ratio outside 0.9-1.1).

    Returns
    -------
    str
        The lines, joined by newlines (no trailing newline).
    """
    s = summary if isinstance(summary, Summary) else Summary.from_dict(summary)
    lines = []
    for mode, m in s.modes.items():
        chans = m.channels
        nb = sum(c.n_bands for c in chans.values())
        nf = sum(c.n_failed for c in chans.values())
        bad = [n for n, c in chans.items() if not c.passed]
        verdict = "PASS" if m.passed else "FAIL"
        lines.append(f"{mode} mode: {verdict}: {len(chans) - len(bad)} of {len(chans)} channels pass, {nb - nf} of {nb} "
                     f"bands inside their {m.confidence:.0%} intervals ({m.f_range_hz[0]:g}-{m.f_range_hz[1]:g} "
                     f"Hz, {m.method} synthesis)")

        def marginal(c: ChannelResult) -> bool:
            return c.passed and (c.n_failed > 0 or not 0.9 <= c.rms_ratio <= 1.1)

        show = list(chans) if verbose else [n for n, c in chans.items() if not c.passed or marginal(c)]
        if show:
            lines.append(f"  {'channel':24s} {'bands':>9s} {'RMS ratio':>10s}  verdict")
        for name in show:
            c = chans[name]
            word = "FAIL" if not c.passed else ("marginal" if marginal(c) else "ok")
            lines.append(f"  {name:24s} {c.n_bands - c.n_failed:3d}/{c.n_bands:<3d}   {c.rms_ratio:9.3f}  {word}")
    for mode, m in s.modes.items():
        cs = m.comfort_safety  # verify.indices' own section: a JSON object
        if cs:
            lines.append(f"{mode} mode comfort and safety: {'PASS' if cs['passed'] else 'FAIL'} ({cs['n_failed']} of "
                         f"{cs['n_judged']} figures outside their {cs['confidence']:.0%} intervals)")
    mvf = s.moving_vs_fixed or {}  # verify.shared_input's own section: a JSON object
    names = [n for n in ("contact1.force", "wheelset1.bounce.acc", "rail1.acc", "carbody.bounce.acc", "bogie1.bounce.acc")
             if n in mvf]
    if names and verbose:
        lines.append("moving vs fixed:")
        lines += [f"  {n:24s} {mvf[n]['statement']}" for n in names]
    elif names:
        lines.append("moving vs fixed, largest departure: " + "; ".join(
            f"{n} {mvf[n]['max_departure_db']:+.1f} dB at {mvf[n]['at_hz']:.3g} Hz" for n in names))
    return "\n".join(lines)


def run_verification(system: System | None, config: VerifyConfig, out_dir: str | Path) -> dict:
    """Run the frequency solver and the twin, compare, and write the results folder.

    Parameters
    ----------
    system : System, optional
        Default: the packaged baseline.
    config : VerifyConfig
    out_dir : str or Path
        Results folder (created).

    Returns
    -------
    dict
        The summary (as written to ``summary.json``).
    """
    system = load_system() if system is None else system
    if "moving" in config.modes:  # before any run: the moving frame and the twin share the limit
        from freqsolver.moving import check_moving_speed

        check_moving_speed(system.track, config.speed, field="speed_kmh")
    # a failure keeps the simulated logs (expensive; --resume reuses them) but no empty folder
    with output_folder(out_dir, keep_on_error=True) as out:
        cmp, runs, logs, timings = simulate_and_compare(system, config, out)
        return finish(out, system, config.speed, config.seed, config.method, cmp, runs, rrd=config.rrd,
                      timings=timings, logs=logs)


def run_config(config: VerifyConfig, mode: str):
    """The :class:`timesim.run.RunConfig` of one mode of a ``verify run``.

    Parameters
    ----------
    config : VerifyConfig
    mode : {"fixed", "moving"}
    """
    from timesim.run import RunConfig

    return RunConfig(mode=mode, speed=config.speed, duration=float(config.durations[mode]), fs=config.fs,
                     seed=config.seed, method=config.method, ne=config.ne, contact=config.contact,
                     f_band=(min(0.5, config.f_range[0] / 2), config.f_range[1] * 1.25))


def simulate_and_compare(system: System, config: VerifyConfig, out_dir: str | Path):
    """The core of ``verify run`` without the results folder: simulate each mode, compare.

    Parameters
    ----------
    system : System
    config : VerifyConfig
    out_dir : str or Path
        Existing folder for the MCAP logs ``<mode>.mcap``.

    Returns
    -------
    cmp : dict
        From :func:`compare_logs`.
    runs : dict
        Mode -> run facts (``simulated_s``, ``wall_s``, ``seconds_per_simulated_second``).
    logs : dict of str to SignalLog
    timings : dict
        Stage timings [s].
    """
    runs, logs, timings = simulate(system, config, out_dir)
    cmp = compare_logs(logs, system, config.speed, f_range=config.f_range, confidence=config.confidence,
                       method=config.method, ne=config.ne)
    return cmp, runs, logs, timings


def simulate(system: System, config: VerifyConfig, out_dir: str | Path, *, names: dict | None = None):
    """Simulate each mode of ``config`` into ``out_dir`` (resuming or forcing as the config says).

    Parameters
    ----------
    system : System
    config : VerifyConfig
    out_dir : str or Path
        Existing folder for the MCAP logs.
    names : dict, optional
        Mode -> log file name (default ``<mode>.mcap``).

    Returns
    -------
    runs : dict
        Mode -> run facts (``simulated_s``, ``wall_s``, ``seconds_per_simulated_second``).
    logs : dict of str to SignalLog
    timings : dict
        Stage timings [s].
    """
    from timesim.mcaplog import read_log
    from timesim.run import check_run, identity_metadata, run
    from timesim.sizing import check_run_size

    from .resume import plan_log

    out = Path(out_dir)
    for mode in config.modes:
        if mode not in ("fixed", "moving"):
            raise ModelInputError("mode", mode, "must be fixed, moving or both")
    timings: dict = {}
    runs: dict = {}
    logs: dict = {}
    cfgs = {mode: run_config(config, mode) for mode in config.modes}
    for cfg in cfgs.values():
        check_run(system, cfg)
        check_run_size(system, cfg, out_dir=out)  # every mode before the first runs: no hour of work before a refusal
    # every mode's folder check before the first runs too, so a refusal comes before any work
    names = {m: (names or {}).get(m, f"{m}.mcap") for m in config.modes}
    plans = {mode: plan_log(out / names[mode], identity_metadata(system, cfg), resume=config.resume,
                            force=config.force) for mode, cfg in cfgs.items()}
    for mode, cfg in cfgs.items():
        plan, reused = plans[mode]
        for note in plan.notes:
            print(f"verify: {note}", file=sys.stderr)
        if plan.action == "reuse":
            logs[mode] = reused
            runs[mode] = {"reused": True}
            continue
        try:
            s = run(system, cfg, plan.write_to, progress=config.progress)
        except Interrupted as exc:
            if plan.replaces:
                exc.keep(f"{', '.join(str(p) for p in plan.replaces)} (untouched)")
            raise
        plan.finalise()
        runs[mode] = {"simulated_s": s.simulated, "wall_s": s.wall,
                      "seconds_per_simulated_second": s.seconds_per_simulated_second}
        timings[f"timesim_{mode}"] = s.wall
        t = time.perf_counter()
        logs[mode] = read_log(plan.path)
        timings["read"] = timings.get("read", 0.0) + time.perf_counter() - t
    return runs, logs, timings


