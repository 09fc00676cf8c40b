"""The Rerun recording of a run (``recording.rrd``): signals, an animated 3D vehicle, PSD images.

This is the only module of the project that imports ``rerun`` (rerun-sdk 0.41;
``.rrd`` files are only guaranteed to load in adjacent minor versions of the viewer).
:func:`write_recording` turns a ``railvib-signals/1`` log (:mod:`timesim.mcaplog`)
into one ``.rrd`` file that opens laid out in the Rerun viewer;
:func:`view` writes one and opens the viewer when there is a display.

The MCAP log beside the recording is the source of truth: it holds every
channel at the full rate (float64). The recording is for looking: every
channel as a 200 Hz overview, the report's key channels and the contact forces
at every sample, the 3D scene at 30 frames/s (the legacy layout,
``overview_hz=None``, kept every channel at the full rate: 126 MB against 34 MB
for the baseline's 60 s fixed log, ``benchmarks/bench_recording.py``).

Entity layout of the recording (timeline ``time``: simulated time, a duration
in integer nanoseconds, exactly the log's sample times):

``signals/<group>``
    One entity per signal group (:func:`freqsolver.channels.group`:
    ``carbody``, ``bogie1``, ``bogie2``, ``wheelset``, ``rail``, ``sleeper``,
    ``ballast``, ``irregularity``, ``contact``, ``compression``), holding every
    logged channel of the group as one multi-series ``Scalars`` column: the
    **overview**, anti-aliased and decimated to at most ``overview_hz`` (200 Hz:
    every 10th sample time of a 2000 Hz log) by :func:`decimate_overview`
    (``scipy.signal.decimate``, zero-phase IIR), rounded to float32 precision
    (relative error <= 2^-24; stored as float64, Rerun's scalar type); in the
    legacy layout every sample (float64, bit-exact). Series names are the channel names; the static
    ``SeriesLines`` names and an ``AnyValues`` record (``channel``, ``unit``,
    ``quantity``, ``sample_rate_hz``) say which column is which. If the channels
    of a group do not share one time base, each channel goes to its own child
    entity ``signals/<group>/<channel>`` instead.
``full_rate/<quantity>``
    The channels of ``full_rate`` (default :data:`FULL_RATE_CHANNELS`: the
    report's key channels and the four contact forces) at **every sample**,
    float64, bit-exact: ``full_rate/acc`` and ``full_rate/force`` for the
    defaults (one entity per quantity, so a plot of the forces lists only the
    forces; one row per sample time holds all of an entity's channels: the
    28 bytes of row id, time and offsets per row are paid once). Channels off
    the common time base go to ``full_rate/<quantity>/<channel>``.
``scene``
    The 3D scene, right-handed, z up, x along the track in the running
    direction (wheel 1 leads, at the largest x), in metres. ``x = 0`` is the
    sleeper behind wheel 1 (``layout.wheel1_offset`` behind it).
Two vertical scales: E = ``exaggeration`` (default 50) on the vehicle's
motion, its pitch and the irregularity, Et = ``track_exaggeration`` (default
500) on the track's deflection. The rail's dynamic deflection is ~1/30 of the
vehicle's motion (0.1 mm against 3.7 mm RMS in the baseline), so one factor
shows either a flat rail or a vehicle jumping metres. Both are stated in
``notes/recording``.

``scene/vehicle/<part>`` and ``scene/vehicle/<part>/body``
    ``<part>`` is ``carbody``, ``bogie1``, ``bogie2``, ``wheelset1`` ..
    ``wheelset4``. The part entity carries a static ``Transform3D``: the
    nominal position of the part's centre, lowered by the static rail
    deflection x Et (under its wheel for a wheelset, the mean under the four
    wheels for the others). Its ``body`` child carries the static shape
    (``Boxes3D``; a wheelset's two wheels and axle as ``Cylinders3D``; no labels,
    names on hover) and the animated ``Transform3D`` column. Car body and
    bogies: translation ``(0, 0, E z)`` and a rotation about y by ``E beta``
    (nose-up positive: a quaternion about y of angle ``-E beta``), z and beta
    the part's ``.bounce.disp`` and ``.pitch.disp``. Wheelsets stand on the drawn
    running surface: its height under the wheel (below) plus
    ``E (z_w - w_j - r_j)``, the contact compression (micrometres).
``scene/track/rail``
    Two rail lines (``LineStrips3D``, y = +-gauge/2, identical) per frame: the
    running surface ``Et (w0(x) + w(x)) + E r(x)``. ``w0`` is the static
    deflection under the four static wheel loads and ``w = phi @ d`` spreads
    the logged ``rail<j>.disp`` along x with the static deflection shapes
    ``phi``, both from the frequency solver's periodic track at 0.01 Hz
    (:func:`freqsolver.statics.track_statics`); ``r(x)`` is the irregularity profile, read from
    ``irregularity<j>.disp`` (wheel j sees ``r(v t - d_j)``, so the profile at
    x is what a wheel saw or will see ``(x - x_j)/v`` later).
``scene/track/irregularity``
    The unloaded running surface ``E r(x)`` (thin orange lines): its gap to the
    rail is the deflection.
``scene/track/sleepers``, ``scene/track/ballast``
    Every sleeper and ballast block in view, animated ``Boxes3D`` centres: on
    the profile ``E r``, deflected by the static sleeper (ballast) to rail
    deflection ratio x the drawn rail deflection at the seat; in ``fixed`` mode
    the four logged ones (``sleeper<j>``, ``ballast<j>``) carry their logged
    deflection x Et instead of the quasi-static one. In ``moving`` mode the
    scene is in the vehicle's frame and the sleepers pass backwards at the
    run speed.
``scene/forces``
    Four arrows beside the wheels (camera side), from the running surface up:
    length 0.6 m x (static wheel load + ``contact<j>.force``) / static load,
    colour grey - red (loading) - blue (unloading) with the dynamic force,
    saturating at 3x its RMS.
``psd/<name>``
    Static ``EncodedImage`` per PSD comparison image (Rerun has no log axes).
``notes/recording`` and ``notes/<name>``
    Static markdown ``TextDocument``: the description of this recording
    (source log, mode, speed, the exaggeration, units per group), and the
    caller's texts.

x positions (``lc``, ``lt``, sleeper spacing, wheel offset) and the wheel
radius are to scale, from the log's ``system_toml`` (the packaged baseline when
the log names no system); the other body dimensions are illustrative (the bogie
frames are drawn above the wheels, where the wheels do not hide them). The
animation shows every k-th sample (snapshots, no averaging) with k the smallest
integer for which the frame rate is at most ``max_anim_rate_hz`` (30);
the rail line has a point every ``rail_step`` (0.2 m) and at the wheels.

The recording carries a default blueprint: tabs "Time series" (one tab per
group showing its overview, the rate in each plot's title; a group with
several quantities gets one plot per quantity, the others hidden through a
per-view ``visible_series`` override; and a last tab "full rate", one plot per
``full_rate`` channel, the contact forces together), "Vehicle 3D" (the whole
vehicle, a close-up of the leading bogie and the dynamic contact forces within
+-0.25 s of the time cursor, from ``full_rate/force``), "PSD" (a
grid of the images; one grid per prefix such as ``fixed/`` when there are
several) and "Notes"; the side panels start collapsed. ``active_tab`` chooses
the tab the viewer opens on.
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from freqsolver import channels as vocab
from freqsolver.io import part_path
from freqsolver.statics import TrackStatics, track_statics  # re-exported: their home is freqsolver.statics

from .report import KEY_CHANNELS

__all__ = ["write_recording", "RecordingWriter", "view", "Geometry", "TrackStatics", "track_statics", "anim_stride",
           "overview_factor", "decimate_overview", "TIMELINE", "OVERVIEW_HZ", "FULL_RATE_CHANNELS"]

TIMELINE = "time"
"""Name of the recording's timeline (a duration in ns of simulated time)."""

_GAUGE_HALF = 0.7175  # [m] half of the standard gauge, for drawing the two rails
_QUANTITY_TITLE = {"disp": "displacement", "vel": "velocity", "acc": "acceleration", "force": "force"}
_COLORS = {
    "carbody": (70, 130, 200, 255), "bogie": (90, 90, 90, 255), "wheelset": (170, 40, 40, 255),
    "rail": (200, 200, 210, 255), "irregularity": (240, 160, 20, 255), "sleeper": (140, 110, 80, 255),
    "ballast": (95, 95, 80, 255), "suspension": (215, 205, 120, 255),
}


# ----------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class Geometry:
    """Scene geometry of the vehicle on the track [m], from a :class:`freqsolver.params.System`.

    Attributes
    ----------
    lc : float
        Distance between bogie pivot centres (``vehicle.geometry.lc``).
    lt : float
        Fixed wheelbase (``vehicle.geometry.lt``).
    radius : float
        Wheel radius (``vehicle.wheelset.radius``).
    sleeper_spacing : float
        ``track.sleeper_spacing``.
    wheel1_offset : float
        Wheel 1 position past the sleeper behind it (``layout.wheel1_offset``).
    """

    lc: float
    lt: float
    radius: float
    sleeper_spacing: float
    wheel1_offset: float

    @classmethod
    def from_system(cls, system) -> "Geometry":
        """The geometry of a system (e.g. a log's, :func:`verify.analytic.system_from_log`).

        Parameters
        ----------
        system : freqsolver.params.System

        Returns
        -------
        Geometry
        """
        v = system.vehicle
        return cls(lc=v.lc, lt=v.lt, radius=v.radius, sleeper_spacing=system.track.l,
                   wheel1_offset=system.layout.wheel1_offset)

    @property
    def wheel_x(self) -> np.ndarray:
        """x of wheels 1..4 in the scene [m], shape (4,): wheel 1 leads (largest x)."""
        return self.wheel1_offset - np.array([0.0, self.lt, self.lc, self.lc + self.lt])

    @property
    def bogie_x(self) -> np.ndarray:
        """x of bogie pivots 1, 2 [m], shape (2,)."""
        w = self.wheel_x
        return np.array([(w[0] + w[1]) / 2, (w[2] + w[3]) / 2])

    @property
    def carbody_x(self) -> float:
        """x of the car-body centre [m]."""
        return float(self.bogie_x.mean())

    @property
    def sleeper_x(self) -> np.ndarray:
        """x of the sleeper at the lower-x end of the bay holding each wheel [m], shape (4,)."""
        s = self.sleeper_spacing
        return np.floor(self.wheel_x / s + 1e-9) * s

    def parts(self) -> dict[str, tuple[np.ndarray, np.ndarray, tuple[int, int, int, int]]]:
        """Vehicle parts: name -> (nominal centre, box half sizes, colour).

        Returns
        -------
        dict
            ``carbody``, ``bogie1``, ``bogie2``, ``wheelset1`` .. ``wheelset4``.
        """
        R = self.radius
        body_len = self.lc + self.lt + 5.0  # illustrative overhang beyond the end wheels
        # the bogie frame is drawn above the wheels (not at axle height, where the wheels hide it)
        # and the car body above the bogies, with gaps the exaggerated motion can use
        bogie_z, bogie_half = 2 * R + 0.3, 0.15
        floor = bogie_z + bogie_half + 0.45
        height = 2.9
        out = {"carbody": (np.array([self.carbody_x, 0.0, floor + height / 2]),
                           np.array([body_len / 2, 1.5, height / 2]), _COLORS["carbody"])}
        for j, x in enumerate(self.bogie_x, start=1):
            out[f"bogie{j}"] = (np.array([x, 0.0, bogie_z]), np.array([self.lt / 2 + 0.7, 1.05, bogie_half]),
                                _COLORS["bogie"])
        for j, x in enumerate(self.wheel_x, start=1):
            out[f"wheelset{j}"] = (np.array([x, 0.0, R]), np.array([R, 0.8, R]), _COLORS["wheelset"])
        return out

    def rail_x(self, margin: float = 6.0, step: float = 0.2) -> np.ndarray:
        """x samples of the rail line [m]: from ``margin`` behind wheel 4 to ``margin`` ahead of wheel 1.

        Parameters
        ----------
        margin : float
            Extent beyond the end wheels [m].
        step : float
            Point spacing [m]; the wheel positions are added exactly. 0.2 m: the
            rail's deflection bowl is ~1.6 m long (1/beta ~ 0.8 m) and the
            shortest irregularity wavelength of the 1-80 Hz band at 250 km/h is
            0.87 m, both drawn with 4 or more points.

        Returns
        -------
        ndarray, shape (m,)
        """
        w = self.wheel_x
        x = np.arange(w[-1] - margin, w[0] + margin + step / 2, step)
        return np.unique(np.concatenate([x, w]))


# ----------------------------------------------------------------------------- helpers


def anim_stride(dt_ns: int, max_rate_hz: float) -> int:
    """Decimation of the animation: the smallest k >= 1 with ``1e9 / (k * dt_ns) <= max_rate_hz``.

    Parameters
    ----------
    dt_ns : int
        Sample period of the log [ns].
    max_rate_hz : float
        Highest frame rate wanted [Hz].

    Returns
    -------
    int
    """
    if dt_ns <= 0:
        return 1
    k = math.ceil(1e9 / (dt_ns * max_rate_hz))
    while k > 1 and 1e9 / ((k - 1) * dt_ns) <= max_rate_hz:  # guard against float rounding up
        k -= 1
    while 1e9 / (k * dt_ns) > max_rate_hz * (1 + 1e-12):
        k += 1
    return max(k, 1)


def _times(t0_ns: int, dt_ns: int, idx: np.ndarray) -> np.ndarray:
    return (np.int64(t0_ns) + idx.astype(np.int64) * np.int64(dt_ns)).astype("timedelta64[ns]")


def _time_column(t0_ns: int, dt_ns: int, idx: np.ndarray) -> rr.TimeColumn:
    return rr.TimeColumn(TIMELINE, duration=_times(t0_ns, dt_ns, idx))


OVERVIEW_HZ = 200.0
"""Default highest sample rate of the ``signals/<group>`` overview [Hz] (its anti-aliasing filter passes 0-80 Hz)."""

FULL_RATE_CHANNELS: tuple[str, ...] = tuple(dict.fromkeys(
    KEY_CHANNELS + tuple(f"contact{j}.force" for j in range(1, 5))))
"""Channels kept at the log's full rate in ``full_rate``: the report's key channels
(:data:`verify.report.KEY_CHANNELS`) and the four contact forces (the Vehicle 3D tab's force plot)."""

_IIR_MAX_Q = 13  # scipy.signal.decimate: an IIR decimation by more than 13 is done in stages


def overview_factor(dt_ns: int, overview_hz: float) -> int:
    """Decimation factor of the overview: the smallest q >= 1 with ``1e9 / (q * dt_ns) <= overview_hz``.

    Parameters
    ----------
    dt_ns : int
        Sample period of the log [ns].
    overview_hz : float
        Highest overview rate wanted [Hz].

    Returns
    -------
    int
    """
    return anim_stride(dt_ns, overview_hz)


def decimate_overview(values, q: int) -> np.ndarray:
    """The overview of signals: anti-aliased and decimated by ``q`` along axis 0.

    ``scipy.signal.decimate(x, q, ftype="iir", zero_phase=True)``: an 8th-order
    Chebyshev type I low-pass (0.05 dB ripple) at 0.8 x the new Nyquist
    frequency (80 Hz for 2000 Hz -> 200 Hz), run forwards and backwards
    (``filtfilt``: no phase shift, so the overview's peaks stay at the full-rate
    trace's times), then every q-th sample, starting with the first. A factor
    above 13 is split into stages of at most 13 (scipy's advice for the IIR
    filter). Signals too short for ``filtfilt``'s edge padding (fewer than 28
    samples per stage) are only strided.

    Parameters
    ----------
    values : array_like, shape (n,) or (n, k)
    q : int
        Decimation factor (>= 1).

    Returns
    -------
    ndarray, shape (ceil(n / q),) or (ceil(n / q), k), float64
        Sample i is at the time of input sample ``i q``.
    """
    from scipy.signal import decimate

    x = np.asarray(values, dtype=np.float64)
    stages = _stages(int(q))
    for f in stages:
        x = decimate(x, f, ftype="iir", zero_phase=True, axis=0) if x.shape[0] > 27 else x[::f]
    return np.ascontiguousarray(x)


def _stages(q: int) -> list[int]:
    """Factors of q, each at most 13 when q has such a factorisation (else one stage of q)."""
    out, rest = [], q
    while rest > 1:
        f = next((d for d in range(min(rest, _IIR_MAX_Q), 1, -1) if rest % d == 0), rest)
        out.append(f)
        rest //= f
    return out


class _Frames:
    """Decimated snapshots of a set of channels that share one time base."""

    def __init__(self, log, names: Sequence[str], max_rate_hz: float):
        sigs = [log.signals.get(n) for n in names]
        present = [s for s in sigs if s is not None and len(s)]
        self.ok = bool(present)
        if not self.ok:
            return
        ref = present[0]
        same = [s for s in present if s.t0_ns == ref.t0_ns and s.dt_ns == ref.dt_ns]
        n = min(len(s) for s in same)
        self.t0_ns, self.dt_ns = ref.t0_ns, ref.dt_ns
        self.idx = np.arange(0, n, anim_stride(ref.dt_ns, max_rate_hz))
        # columns of channels missing (or on another time base) stay zero
        self.values = np.zeros((self.idx.size, len(names)))
        for j, s in enumerate(sigs):
            if s is not None and any(s is q for q in same):
                self.values[:, j] = s.values[self.idx]

    def time_column(self) -> rr.TimeColumn:
        return _time_column(self.t0_ns, self.dt_ns, self.idx)


def _entity(*parts: str) -> str:
    return "/".join(rr.escape_entity_path_part(p) for p in parts)


def _named_entity(prefix: str, name: str) -> str:
    parts = [p for p in str(name).split("/") if p]
    if not parts:
        raise ValueError(f"empty name for {prefix}/...")
    return _entity(prefix, *parts)


def _media_type(name: str, data: bytes) -> str:
    if data[:8] == b"\x89PNG\r\n\x1a\n":
        return "image/png"
    if data[:3] == b"\xff\xd8\xff":
        return "image/jpeg"
    raise ValueError(f"psd_images[{name!r}] is not a PNG (or JPEG) image")


def _series_entities(log) -> dict[str, list[tuple[str, list[str]]]]:
    """Group -> list of (entity path, channels) holding the time series."""
    groups: dict[str, list[str]] = {}
    for name in log.channels:
        s = log.signals.get(name)
        if s is None or not len(s):
            continue
        groups.setdefault(vocab.group(name), []).append(name)
    out = {}
    for g, names in groups.items():
        bases = {(log.signals[n].t0_ns, log.signals[n].dt_ns, len(log.signals[n])) for n in names}
        if len(bases) == 1:
            out[g] = [(_entity("signals", g), names)]
        else:
            out[g] = [(_entity("signals", g, n), [n]) for n in names]
    return out


def _quantity(name: str) -> str:
    return vocab.parse(name)[1]


def _unit(log, name: str) -> str:
    s = log.signals.get(name)
    return (s.unit if s is not None and s.unit else None) or log.units.get(name) or vocab.unit(name)


# ----------------------------------------------------------------------------- logging


# series colours: one per base channel of a group (rail1 .. rail4, bounce / pitch), the same in every
# view; the viewer's default colours put e.g. contact1 and contact3 in two near-identical pinks
_SERIES_PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75))


def _series_colors(names: Sequence[str]) -> list[tuple[int, int, int, int]]:
    """RGBA per channel: the palette entry of its base channel's rank within ``names``."""
    bases = list(dict.fromkeys(vocab.parse(n)[0] for n in names))
    return [(*_SERIES_PALETTE[bases.index(vocab.parse(n)[0]) % len(_SERIES_PALETTE)], 255) for n in names]


@dataclass(frozen=True)
class _Layout:
    """Where the time series go.

    ``series``: group -> [(entity, channels)] under ``signals/``; ``full``: [(entity, channels)] under
    ``full_rate``; ``overview_hz``: the overview's highest rate (None: the legacy layout, every channel at
    the full rate in ``signals/`` and no ``full_rate``); ``dt_ns``: the first signal's sample period (0: none).
    """

    series: Mapping[str, list[tuple[str, list[str]]]]
    full: list[tuple[str, list[str]]]
    overview_hz: float | None
    dt_ns: int

    @property
    def legacy(self) -> bool:
        return self.overview_hz is None

    def factor(self, dt_ns: int | None = None) -> int:
        """The overview's decimation factor for signals of period ``dt_ns`` (default the first signal's)."""
        dt_ns = self.dt_ns if dt_ns is None else dt_ns
        return 1 if self.legacy or not dt_ns else overview_factor(dt_ns, self.overview_hz)

    @property
    def rate_hz(self) -> float:
        """The overview's rate [Hz] (the first signal's)."""
        return 1e9 / (self.factor() * self.dt_ns) if self.dt_ns else 0.0

    @property
    def full_hz(self) -> float:
        return 1e9 / self.dt_ns if self.dt_ns else 0.0

    def colors(self) -> dict[str, tuple[int, int, int, int]]:
        """Channel -> RGBA, the same in the overview and the full-rate entity (one palette per group)."""
        out = {}
        for ents in self.series.values():
            names = [n for _, ns in ents for n in ns]
            out.update(zip(names, _series_colors(names)))
        return out

    def full_entity_of(self, channel: str) -> str | None:
        return next((p for p, ns in self.full if channel in ns), None)


def _layout(log, overview_hz: float | None, full_rate: Sequence[str] | None) -> _Layout:
    series = _series_entities(log)
    first = next((log.signals[ns[0]] for ents in series.values() for _, ns in ents), None)
    dt_ns = int(first.dt_ns) if first is not None else 0
    if overview_hz is None:
        return _Layout(series, [], None, dt_ns)
    wanted = set(FULL_RATE_CHANNELS if full_rate is None else full_rate)
    by_quantity: dict[str, list[str]] = {}  # one entity per quantity: the force plot lists only the forces
    for n in (n for ents in series.values() for _, ns in ents for n in ns if n in wanted):
        by_quantity.setdefault(_quantity(n), []).append(n)
    full = []
    for q, names in by_quantity.items():
        bases = {(log.signals[n].t0_ns, log.signals[n].dt_ns, len(log.signals[n])) for n in names}
        full += [(_entity("full_rate", q), names)] if len(bases) == 1 else [(_entity("full_rate", q, n), [n])
                                                                             for n in names]
    return _Layout(series, full, float(overview_hz), dt_ns)


def _matrix(log, names: Sequence[str]) -> np.ndarray:
    ref = log.signals[names[0]]
    vals = np.empty((len(ref), len(names)), dtype=np.float64)
    for j, c in enumerate(names):
        vals[:, j] = log.signals[c].values
    return vals


def _log_signals(rec: rr.RecordingStream, log, layout: _Layout) -> None:
    """The time series: ``signals/<group>`` (the overview, or every sample in the legacy layout), ``full_rate``.

    One ``send_columns`` per entity: one chunk holding all its rows (a row per sample time, one value per
    channel), so the per-row overhead (row id, time, list offset: 28 bytes) is paid once per time, not once
    per channel.
    """
    colors = layout.colors()
    for ents, overview in (([e for ents in layout.series.values() for e in ents], True), (layout.full, False)):
        for path, names in ents:
            ref = log.signals[names[0]]
            n = len(ref)
            factor = layout.factor(ref.dt_ns) if overview else 1
            rate = 1e9 / (factor * ref.dt_ns)
            rec.log(path, rr.SeriesLines(names=names, colors=[colors[c] for c in names]),
                    rr.AnyValues(channel=names, unit=[_unit(log, c) for c in names],
                                 quantity=[_quantity(c) for c in names], sample_rate_hz=[rate] * len(names)),
                    static=True)
            vals = _matrix(log, names)
            if factor > 1:
                # rounded to float32 (relative error <= 2^-24 = 6e-8, against the filter's 1.2 % ripple):
                # Rerun's Scalars are float64, but the zero low mantissa bytes compress (36.2 -> 34.1 MB)
                vals = decimate_overview(vals, factor).astype(np.float32).astype(np.float64)
            idx = np.arange(0, n, factor)
            rec.send_columns(path, indexes=[_time_column(ref.t0_ns, ref.dt_ns, idx)],
                             columns=rr.Scalars.columns(scalars=vals))


def _pitched(dx: float, dz: float, angles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x, z) of the body point (dx, dz) turned by :func:`_pitch_quaternions` (angles,), each (angles,)."""
    c, s = np.cos(angles), np.sin(angles)
    return dx * c - dz * s, dx * s + dz * c


def _pitch_quaternions(angles: np.ndarray) -> np.ndarray:
    """xyzw quaternions for a nose-up pitch (front, +x, goes up): rotation about y by -angle."""
    h = -0.5 * angles
    q = np.zeros((angles.size, 4))
    q[:, 1] = np.sin(h)
    q[:, 3] = np.cos(h)
    return q


def _system_of(log):
    """The log's system (``system_toml``), else the packaged baseline; and whether it was the log's."""
    from freqsolver import load_system

    from .analytic import system_from_log

    if log.metadata.get("system_toml"):
        try:
            return system_from_log(log), True
        except ValueError:  # ModelInputError: a system that does not parse or validate
            pass
    return load_system(), False


def _force_colors(f: np.ndarray, scale: float) -> np.ndarray:
    """RGBA per force: blue (unloading) - grey (static load) - red (loading), saturating at +-scale."""
    s = np.clip(f / scale, -1.0, 1.0)[..., None]
    grey, red, blue = np.array([205, 205, 205]), np.array([235, 45, 35]), np.array([40, 110, 240])
    rgb = np.where(s >= 0, grey + s * (red - grey), grey - s * (blue - grey))
    return np.concatenate([np.rint(rgb), np.full(s.shape, 255)], axis=-1).astype(np.uint8)


class _Scene:
    """Per-frame geometry shared by the vehicle and the track: rail deflection, wheel heights, forces."""

    def __init__(self, log, geo: Geometry, statics: TrackStatics, E: float, Et: float, rate: float, mode: str,
                 system_from_log: bool):
        self.log, self.geo, self.E, self.Et, self.rate, self.mode = log, geo, E, Et, rate, mode
        self.force_scale = 0.0  # [N] saturation of the force arrows' colour (set by _log_vehicle)
        self.system_from_log = system_from_log  # False: the packaged baseline stood in (said in the notes)
        self.x = statics.x
        self.statics = statics
        self.rails = _Frames(log, [f"rail{j}.disp" for j in range(1, 5)], rate)
        st = self.statics
        if self.rails.ok:
            # rail line [m, drawn]: static deflection + the logged deflection under the wheels, spread
            # along x with the track's static deflection shapes, both x Et
            self.w = self.rails.values  # (frames, 4) logged (dynamic) deflection under the wheels
            self.deflection_z = Et * (st.w0[None, :] + self.w @ st.phi.T)
        else:
            self.w = np.zeros((1, 4))
            self.deflection_z = Et * st.w0[None, :]
        # deflection_z: the track structure's drawn deflection, without the profile
        self.profile_z = E * self._profile(log, geo, rate) if self.rails.ok else np.zeros_like(self.deflection_z)
        self.rail_z = self.deflection_z + self.profile_z  # the running surface: profile x E on the deflected rail
        k = [int(np.argmin(np.abs(self.x - xw))) for xw in geo.wheel_x]
        self.rail_z_wheels = self.rail_z[:, k]  # (frames, 4) drawn rail top under each wheel
        self.wheel_cols = k
        self.vehicle_drop = Et * float(np.mean(st.w0_wheels))  # the vehicle rests in the static bowls

    def _profile(self, log, geo: Geometry, rate: float) -> np.ndarray:
        """The irregularity along the rail at each frame [m], shape (frames, m).

        Wheel j sees ``r(v t - d_j)``, so the profile at scene point x is what
        wheel j saw (behind it) or will see (ahead of it) ``(x - x_j) / v``
        later: ``irregularity<j>.disp`` at ``t + (x - x_j) / v``, linearly
        interpolated, from the nearest wheel whose time lies inside the log
        (all wheels give the same profile). Where none does (ahead of wheel 1
        in the last ~0.1 s at 250 km/h, behind wheel 4 in the first) the
        nearest wheel's value is held at the log's end.
        """
        v = float(log.metadata.get("speed_mps", 0.0) or 0.0)
        fr = self.rails
        nf, m = fr.idx.size, self.x.size
        out = np.zeros((nf, m))
        if v <= 0:
            return out
        best = np.full((nf, m), np.inf)  # |shift| of the wheel used so far, +1e9 when clamped
        for j in range(4):
            sig = log.signals.get(f"irregularity{j + 1}.disp")
            if sig is None or sig.t0_ns != fr.t0_ns or sig.dt_ns != fr.dt_ns:
                continue
            shift = (self.x - geo.wheel_x[j]) / v * 1e9 / fr.dt_ns  # [samples]
            k = fr.idx[:, None] + shift[None, :]
            cost = np.abs(shift)[None, :] + np.where((k >= 0) & (k <= len(sig) - 1), 0.0, 1e9)
            take = cost < best
            best = np.where(take, cost, best)
            out = np.where(take, np.interp(k, np.arange(len(sig)), sig.values), out)
        return out

    def same_base(self, fr: "_Frames") -> bool:
        return self.rails.ok and fr.ok and fr.t0_ns == self.rails.t0_ns and fr.dt_ns == self.rails.dt_ns

    def times_s(self) -> np.ndarray:
        fr = self.rails
        return (fr.t0_ns + fr.idx.astype(np.int64) * fr.dt_ns) / 1e9


def _log_vehicle(rec, log, geo: Geometry, scene: _Scene) -> dict[str, int]:
    frames = {}
    E, rate = scene.E, scene.rate
    R = geo.radius
    nominal: dict = {}  # part -> nominal pose [m]
    motion: dict = {}  # animated part -> (sample indices, drawn translation (m, 3), drawn pitch (m,), (t0, dt) [ns])
    for part, (centre, half, color) in geo.parts().items():
        path = _entity("scene", "vehicle", part)
        wheel = part.startswith("wheelset")
        j = int(part[-1]) - 1 if wheel else None
        z_static = scene.statics.w0_wheels[j] * scene.Et if wheel else scene.vehicle_drop
        nominal[part] = centre + np.array([0.0, 0.0, z_static])
        rec.log(path, rr.Transform3D(translation=nominal[part]), static=True)
        if wheel:  # two wheels and the axle, axis along y
            rec.log(path + "/body", rr.Cylinders3D(
                lengths=[0.14, 0.14, 2 * _GAUGE_HALF], radii=[R, R, 0.09],
                centers=[[0, -_GAUGE_HALF - 0.07, 0], [0, _GAUGE_HALF + 0.07, 0], [0, 0, 0]],
                rotation_axis_angles=[rr.RotationAxisAngle(axis=[1, 0, 0], degrees=90)] * 3,
                colors=[color, color, (120, 120, 120, 255)], fill_mode=rr.components.FillMode.Solid,
                show_labels=False), static=True)
        else:
            rec.log(path + "/body", rr.Boxes3D(half_sizes=[half], colors=[color], show_labels=False,
                                               fill_mode=rr.components.FillMode.Solid), static=True)
        names = [f"{part}.bounce.disp"] + ([] if wheel else [f"{part}.pitch.disp"])
        fr = _Frames(log, names, rate)
        if not fr.ok:
            continue
        m = fr.idx.size
        trans = np.zeros((m, 3))
        if wheel and scene.same_base(fr):
            # on the drawn running surface: rail (x Et) plus the wheel's motion relative to the rail (x E)
            n = min(m, scene.rail_z.shape[0])
            trans = trans[:n]
            m = n
            # wheel - (rail + irregularity) is the contact compression (micrometres): drawn x E
            dz_rail = scene.rail_z_wheels[:n, j] - scene.statics.w0_wheels[j] * scene.Et
            r = scene.profile_z[:n, scene.wheel_cols[j]] / E
            trans[:, 2] = dz_rail + E * (fr.values[:n, 0] - scene.w[:n, j] - r)
            idx = fr.idx[:n]
        else:
            trans[:, 2] = E * fr.values[:, 0]
            idx = fr.idx
        cols = dict(translation=trans)
        theta = np.zeros(m)
        if not wheel:
            theta = E * fr.values[:, 1]
            cols["quaternion"] = _pitch_quaternions(theta)
        motion[part] = (idx, trans, theta, (fr.t0_ns, fr.dt_ns))
        rec.send_columns(path + "/body", indexes=[_time_column(fr.t0_ns, fr.dt_ns, idx)],
                         columns=rr.Transform3D.columns(**cols))
        frames[part] = m
    # contact forces: arrows at the wheels (camera side), length ~ the total wheel load, colour ~ the dynamic part
    fc = _Frames(log, [f"contact{j}.force" for j in range(1, 5)], rate)
    if fc.ok and scene.same_base(fc):
        m = min(fc.idx.size, scene.rail_z.shape[0])
        P = scene.statics.wheel_load
        s = _ARROW_M / P
        origins = np.empty((m, 4, 3))
        origins[:, :, 0] = geo.wheel_x
        origins[:, :, 1] = -_GAUGE_HALF - 0.2
        origins[:, :, 2] = scene.rail_z_wheels[:m]
        vec = np.zeros((m, 4, 3))
        vec[:, :, 2] = s * np.maximum(P + fc.values[:m], 0.0)  # a lifted wheel carries nothing
        f_scale = max(3.0 * float(np.sqrt(np.mean(fc.values ** 2))), 1.0)
        path = _entity("scene", "forces")
        rec.log(path, rr.Arrows3D.from_fields(radii=[0.05], show_labels=False), static=True)
        rec.send_columns(path, indexes=[_time_column(fc.t0_ns, fc.dt_ns, fc.idx[:m])],
                         columns=rr.Arrows3D.columns(origins=origins.reshape(-1, 3), vectors=vec.reshape(-1, 3),
                                                     colors=_force_colors(fc.values[:m], f_scale).reshape(-1, 4))
                         .partition([4] * m))
        frames["forces"] = m
        scene.force_scale = f_scale
    frames.update(_log_suspension(rec, geo, nominal, motion))
    return frames


_SPRING_Y = 1.0  # [m] lateral place of the drawn springs (illustrative: beside the wheels, under the frame's sides)
_SPRING_DX = 0.55  # [m] the secondary springs' distance from the bogie centre (illustrative)


def _spring_points(a: np.ndarray, b: np.ndarray, turns: int = 4, width: float = 0.07) -> np.ndarray:
    """A zig-zag spring from ``a`` to ``b`` (both (n, 3)), straight at both ends: (n, 2 turns + 4, 3)."""
    s = np.concatenate([[0.0, 0.12], np.linspace(0.18, 0.82, 2 * turns), [0.88, 1.0]])
    zig = np.zeros_like(s)
    zig[2:-2] = width * np.where(np.arange(2 * turns) % 2 == 0, -1.0, 1.0)
    pts = a[:, None, :] + (b - a)[:, None, :] * s[None, :, None]
    pts[:, :, 0] += zig[None, :]
    return pts


def _log_suspension(rec, geo: Geometry, nominal: dict, motion: dict) -> dict[str, int]:
    """Secondary (bogie frame to car floor) and primary (axle box to bogie frame) springs between the drawn bodies.

    Each end rides on its body: nominal pose + the body's drawn translation + its drawn pitch about its centre,
    the same transform the viewer applies to the body itself, so the springs stretch and tilt with the motion.
    """
    parts = geo.parts()
    idxs = [m[0] for m in motion.values()]
    n = min((i.size for i in idxs), default=0)
    # animated when every body moves on one time base and the same frames (the wheels may stop earlier)
    animated = (len(motion) == len(nominal) and n > 0 and len({m[3] for m in motion.values()}) == 1
                and all(np.array_equal(i[:n], idxs[0][:n]) for i in idxs))
    if not animated:
        n = 1

    def world(part: str, local) -> np.ndarray:
        """The drawn position of the body-fixed point ``local`` (relative to the part's centre) per frame, (n, 3)."""
        _idx, tr, th, _base = motion[part] if animated else (None, np.zeros((1, 3)), np.zeros(1), None)
        x, z = _pitched(local[0], local[2], th[:n])
        return nominal[part] + tr[:n] + np.stack([x, np.full_like(x, local[1]), z], axis=-1)

    cb_c, cb_half, _ = parts["carbody"]
    springs = []
    for jb, xb in enumerate(geo.bogie_x, start=1):
        b_c, b_half, _ = parts[f"bogie{jb}"]
        for dx in (-_SPRING_DX, _SPRING_DX):
            for y in (-_SPRING_Y, _SPRING_Y):
                springs.append(_spring_points(world(f"bogie{jb}", (dx, y, b_half[2])),
                                              world("carbody", (xb + dx - cb_c[0], y, -cb_half[2]))))
    for jw, xw in enumerate(geo.wheel_x, start=1):
        jb = int(np.argmin(np.abs(np.asarray(geo.bogie_x) - xw))) + 1
        b_c, b_half, _ = parts[f"bogie{jb}"]
        for y in (-_SPRING_Y, _SPRING_Y):
            springs.append(_spring_points(world(f"wheelset{jw}", (0.0, y, 0.0)),
                                          world(f"bogie{jb}", (xw - b_c[0], y, -b_half[2]))))
    pts = np.stack(springs, axis=1)  # (n, springs, points, 3)
    path = _entity("scene", "vehicle", "suspension")
    rec.log(path, rr.LineStrips3D.from_fields(colors=[_COLORS["suspension"]], radii=[0.025], show_labels=False),
            static=True)
    if not animated:
        rec.log(path, rr.LineStrips3D.from_fields(strips=list(pts[0])), static=True)
        return {}
    t0_ns, dt_ns = next(iter(motion.values()))[3]
    k = pts.shape[1]
    rec.send_columns(path, indexes=[_time_column(t0_ns, dt_ns, idxs[0][:n])],
                     columns=rr.LineStrips3D.columns(strips=pts.reshape(n * k, -1, 3)).partition([k] * n))
    return {"suspension": n}


_ARROW_M = 0.6  # [m] drawn length of the static wheel load's arrow
_SLEEPER = (-0.26, (0.13, 1.3, 0.09))  # centre z [m] below the rail top, half sizes (illustrative)
_BALLAST = (-0.5, (0.27, 1.45, 0.12))


def _log_track(rec, log, geo: Geometry, scene: _Scene) -> dict[str, int]:
    frames = {}
    x, E, Et = scene.x, scene.E, scene.Et
    ys = (-_GAUGE_HALF, _GAUGE_HALF)
    path = _entity("scene", "track", "rail")
    rec.log(path, rr.LineStrips3D.from_fields(colors=[_COLORS["rail"]], radii=[0.04]), static=True)
    m = scene.rail_z.shape[0]
    pts = np.empty((m, 2, x.size, 3))
    for k, y in enumerate(ys):
        pts[:, k, :, 0] = x
        pts[:, k, :, 1] = y
        pts[:, k, :, 2] = scene.rail_z
    if scene.rails.ok:
        rec.send_columns(path, indexes=[scene.rails.time_column()],
                         columns=rr.LineStrips3D.columns(strips=pts.reshape(m * 2, x.size, 3)).partition([2] * m))
        frames["rail"] = m
    else:
        rec.log(path, rr.LineStrips3D.from_fields(strips=list(pts[0])), static=True)

    if scene.rails.ok:  # the unloaded running surface (the profile alone): the gap to the rail is the deflection
        ipath = _entity("scene", "track", "irregularity")
        prof = pts.copy()
        prof[:, :, :, 2] = scene.profile_z[:, None, :]
        rec.log(ipath, rr.LineStrips3D.from_fields(colors=[_COLORS["irregularity"]], radii=[0.02]), static=True)
        rec.send_columns(ipath, indexes=[scene.rails.time_column()],
                         columns=rr.LineStrips3D.columns(strips=prof.reshape(m * 2, x.size, 3)).partition([2] * m))
        frames["irregularity"] = m

    # every sleeper and ballast block in view. fixed: at their places, the four logged ones with their logged
    # deflection, the others quasi-statically (ratio x rail deflection at the seat). moving: the track runs
    # backwards under the vehicle at the run speed, so the sleepers pass (all quasi-static).
    s = geo.sleeper_spacing
    n_sl = int(np.floor((x[-1] - x[0]) / s + 1e-9))
    k0 = np.ceil(x[0] / s - 1e-9)
    base_x = (k0 + np.arange(n_sl)) * s  # (n,)
    moving = scene.mode == "moving"
    if moving and scene.rails.ok:
        v = float(log.metadata.get("speed_mps", 0.0) or 0.0)
        shift = np.mod(v * scene.times_s(), s)  # (frames,)
        xs = base_x[None, :] + s - shift[:, None]  # stays inside [x0, x1] for shift in [0, s)
        xs = np.where(xs > x[-1], xs - s, xs)
    else:
        xs = np.broadcast_to(base_x, (m, n_sl))
    rail_at = np.stack([np.interp(xs[i], x, scene.deflection_z[i]) for i in range(m)])  # drawn deflection at seats
    prof_at = np.stack([np.interp(xs[i], x, scene.profile_z[i]) for i in range(m)])  # the track's profile there
    static_at = Et * np.interp(xs, x, scene.statics.w0)
    for kind, ratio, (cz, half) in (("sleeper", scene.statics.t_sleeper, _SLEEPER),
                                    ("ballast", scene.statics.t_ballast, _BALLAST)):
        # quasi-static: sleeper/ballast deflection = ratio x rail deflection at the seat (both x Et), on the profile
        z = cz + prof_at + ratio * rail_at
        if not moving:
            fk = _Frames(log, [f"{kind}{j}.disp" for j in range(1, 5)], scene.rate)
            if scene.same_base(fk):
                n = min(m, fk.idx.size)
                z = z[:n].copy()
                for j, xsl in enumerate(geo.sleeper_x):
                    i = int(np.argmin(np.abs(base_x - xsl)))
                    if abs(base_x[i] - xsl) < 1e-6:
                        z[:, i] = cz + prof_at[:n, i] + ratio * static_at[:n, i] + Et * fk.values[:n, j]
        n = z.shape[0]
        centers = np.stack([xs[:n], np.zeros((n, n_sl)), z], axis=-1)
        plural = "sleepers" if kind == "sleeper" else "ballast"
        bpath = _entity("scene", "track", plural)
        rec.log(bpath, rr.Boxes3D(half_sizes=[half] * n_sl, colors=[_COLORS[kind]], show_labels=False,
                                  fill_mode=rr.components.FillMode.Solid), static=True)
        if scene.rails.ok:
            rec.send_columns(bpath, indexes=[_time_column(scene.rails.t0_ns, scene.rails.dt_ns, scene.rails.idx[:n])],
                             columns=rr.Boxes3D.columns(centers=centers.reshape(-1, 3)).partition([n_sl] * n))
            frames[plural] = n
        else:
            rec.log(bpath, rr.Boxes3D.from_fields(centers=centers[0]), static=True)
    return frames


def _log_scene(rec, log, geo: Geometry, scene: _Scene) -> dict[str, int]:
    """Log the 3D scene (``scene/vehicle/*``, ``scene/track/*``); the frames logged per entity."""
    frames = _log_vehicle(rec, log, geo, scene)
    frames.update(_log_track(rec, log, geo, scene))
    return frames


def _describe(log, layout: _Layout, geo: Geometry, scene: _Scene, frames: Mapping[str, int]) -> str:
    series = layout.series
    md = log.metadata
    mode = md.get("mode", "?")
    E, Et, rate, st = scene.E, scene.Et, scene.rate, scene.statics
    lines = [
        "# railvib recording",
        "",
        f"Source log: `{Path(log.path).name}`; mode **{mode}**; speed "
        f"{md.get('speed_kmh', '?')} km/h; seed {md.get('seed', '?')}; synthesis {md.get('synthesis', '?')}.",
    ]
    if log.partial:
        lines += ["", f"**The log is partial** ({log.reason or 'no reason given'}): it ends early."]
    any_sig = next((log.signals[n] for ents in series.values() for _, ns in ents for n in ns), None)
    if any_sig is not None:
        lines += ["", f"Timeline `{TIMELINE}`: simulated time, exactly the log's sample times "
                      f"({any_sig.t0_ns} ns to {any_sig.end_ns - any_sig.dt_ns} ns, dt = {any_sig.dt_ns} ns)."]
    src = f"`{Path(log.path).name}`"
    if layout.legacy:
        lines += ["", f"**Every channel at the log's full rate** (`signals/<group>`, float64, bit-exact). The MCAP "
                      f"log {src} is the source of truth."]
    else:
        q = layout.factor()
        full = [n for _, ns in layout.full for n in ns]
        lines += ["", "**What is at which rate.** The MCAP log " + src + " is the source of truth: it holds every "
                  f"channel at the full rate ({layout.full_hz:.4g} Hz, float64); read it with "
                  "`timesim.mcaplog.read_log` (or open it in Foxglove). This recording shows:",
                  "",
                  f"- `signals/<group>` (the group tabs): an **overview of every channel at {layout.rate_hz:.4g} Hz**, "
                  f"decimated by {q} with `scipy.signal.decimate(x, {q}, ftype=\"iir\", zero_phase=True)` (8th-order "
                  f"Chebyshev I low-pass at {0.4 * layout.rate_hz:.4g} Hz, run forwards and backwards: no phase shift, "
                  f"0.1 dB ripple; sample i at the log's sample {q} i), rounded to float32 precision (relative error "
                  "<= 6e-8). It is for looking, not for spectra.",
                  "- " + (", ".join(f"`{p}`" for p, _ in layout.full) or "`full_rate`")
                  + " (the \"full rate\" tab and the Vehicle 3D tab's force plot): **every sample** "
                  f"({layout.full_hz:.4g} Hz, float64, bit-exact) of "
                  + (", ".join(f"`{n}`" for n in full) or "no channel")
                  + ": the report's key channels and the contact forces."]
    lines += [
        "",
        "## 3D scene (`scene/`)",
        "",
        f"- **Two vertical scales.** Vehicle motion, pitch and the irregularity are exaggerated **x{E:g}** "
        f"(a drawn 1 m is {1e3 / E:.3g} mm); the track's deflection (rail, sleepers, ballast) **x{Et:g}** "
        f"(a drawn 1 m is {1e3 / Et:.3g} mm). x positions (lc = {geo.lc:g} m, lt = {geo.lt:g} m, sleeper spacing "
        f"{geo.sleeper_spacing:g} m) and the wheel radius ({geo.radius:g} m) are to scale; the other dimensions "
        "are illustrative (the bogie frames are drawn above the wheels).",
        f"- **Rail** (grey lines): the running surface, i.e. the irregularity profile x{E:g} on the track's "
        f"deflection x{Et:g}. The deflection is the static one under the four static wheel loads "
        f"({st.wheel_load / 1e3:.3g} kN each; {-1e3 * float(np.mean(st.w0_wheels)):.3g} mm under a wheel) plus "
        "the logged `rail<j>.disp` under each wheel, spread along x with the track's static deflection shapes "
        "(the frequency solver's periodic track at 0.01 Hz: the curve passes exactly through the logged values). "
        "The profile along x is read from `irregularity<j>.disp` (what a wheel saw, or will see, (x - x_j)/v "
        "later; held at the log's ends where that time is outside it).",
        "- **Orange lines**: the unloaded running surface (the profile alone): their gap to the rail is the "
        "deflection.",
        "- **Sleepers and ballast blocks** (every one in view): on the profile, deflected by the static deflection "
        f"ratio x the rail deflection at the seat ({st.t_sleeper:.3g} and {st.t_ballast:.3g}); in `fixed` mode the "
        "four logged ones (`sleeper<j>`, `ballast<j>`, the bay holding wheel j) carry their logged deflection. In "
        "`moving` mode the scene is in the vehicle's frame and the track runs backwards under it at the run "
        "speed: the sleepers pass.",
        "- **Wheelsets** stand on the rail: the centre is the wheel radius above the drawn running surface, plus "
        f"`(wheelset<j>.bounce.disp - rail<j>.disp - irregularity<j>.disp) x {E:g}`, the contact compression "
        f"(micrometres). Bogies and car body: `.bounce.disp` and `.pitch.disp` (nose-up positive) x{E:g}, resting "
        f"{-scene.vehicle_drop:.2g} m lower with the static rail deflection.",
        "- **Springs** (yellow, `scene/vehicle/suspension`): secondary, bogie frame to car floor, and primary, axle "
        "box to bogie frame; each end rides on its body's drawn motion, so they stretch and tilt with it "
        "(places illustrative).",
        f"- **Contact forces** (arrows beside the wheels, `scene/forces`): length = the wheel load (static + "
        f"`contact<j>.force`; the static {st.wheel_load / 1e3:.3g} kN is {_ARROW_M:g} m), colour = the dynamic part "
        f"(grey 0, red loading, blue unloading, saturated at +-{scene.force_scale / 1e3:.3g} kN, "
        "3x its RMS).",
        "- No labels in the scene: hover over a part for its entity name (`scene/vehicle/wheelset3/body` ...).",
        f"- Animation: snapshots every {anim_stride(any_sig.dt_ns, rate) if any_sig else 1} samples "
        f"(at most {rate:g} frames/s of simulated time); the rail drawn every {scene.x[1] - scene.x[0]:.2g} m.",
    ]
    if not scene.system_from_log:
        lines.append("- The log names no system: the track statics and geometry are the packaged baseline's.")
    lines += ["", "## Time series (`signals/<group>`, `full_rate`)", "", "| entity | channel | unit | rate [Hz] |",
              "|---|---|---|---|"]
    for path, names in [e for ents in series.values() for e in ents] + list(layout.full):
        for n in names:
            sig = log.signals[n]
            f = 1 if path.startswith("full_rate") else layout.factor(sig.dt_ns)
            lines.append(f"| `{path}` | `{n}` | {_unit(log, n)} | {1e9 / (f * sig.dt_ns):.4g} |")
    return "\n".join(lines) + "\n"


def _blueprint(layout: _Layout, psd_paths: Sequence[tuple[str, str]], note_paths: Sequence[tuple[str, str]],
               geo: Geometry, active_tab: str | None = None) -> rrb.Blueprint:
    series = layout.series
    sfx = "" if layout.legacy else f", {layout.rate_hz:.4g} Hz overview"
    ts_tabs = []
    for g, ents in series.items():
        chans = [n for _, ns in ents for n in ns]
        quantities = list(dict.fromkeys(_quantity(n) for n in chans))
        origin = "/" + _entity("signals", g)
        if len(quantities) == 1:  # the tab keeps the group's name, the plot's title says what and in which unit
            q, units = quantities[0], ", ".join(dict.fromkeys(vocab.unit(n) for n in chans))
            title = f"{g}: {_QUANTITY_TITLE.get(q, q)} [{units.replace('^2', chr(0xB2))}]{sfx}"
            ts_tabs.append(rrb.Vertical(rrb.TimeSeriesView(origin=origin, name=title), name=g))
            continue
        views = []
        for q in quantities:
            # one view per unit: bounce [m] and pitch [rad] on one axis left the pitch a flat line at 0
            units = list(dict.fromkeys(vocab.unit(n) for n in chans if _quantity(n) == q))
            row = []
            for u in units:
                def shown(n, q=q, u=u):
                    return _quantity(n) == q and vocab.unit(n) == u
                overrides = {"/" + path: rr.SeriesLines(visible_series=[shown(n) for n in ns]).visualizer()
                             for path, ns in ents}
                dof = {vocab.parse(n)[0].rpartition(".")[2] for n in chans if shown(n)} if len(units) > 1 else set()
                what = f"{_QUANTITY_TITLE.get(q, q)}{', ' + ', '.join(sorted(dof)) if len(dof) == 1 else ''}"
                unit = u.replace("^2", "\u00b2")
                # a legend listing the group's hidden series covers the data; with one series shown
                # the title names it, so no legend
                single = sum(shown(n) for n in chans) == 1
                row.append(rrb.TimeSeriesView(origin=origin, name=f"{g}: {what} [{unit}]{sfx}", overrides=overrides,
                                              plot_legend=rrb.PlotLegend(visible=False) if single else None))
            views.append(row[0] if len(row) == 1 else rrb.Horizontal(*row))
        ts_tabs.append(rrb.Vertical(*views, name=g))
    if layout.full:
        ts_tabs.append(_full_rate_tab(layout))
    tabs = []
    if ts_tabs:
        tabs.append(rrb.Tabs(*ts_tabs, name="Time series"))
    tabs.append(_vehicle_tab(layout, geo))
    if psd_paths:
        # "fixed/contact1.force", "moving/..." -> one grid per prefix (mode), as tabs when there are several
        by_prefix: dict[str, list] = {}
        for n, p in psd_paths:
            head, sep, tail = n.partition("/")
            by_prefix.setdefault(head if sep else "", []).append(
                rrb.Spatial2DView(origin="/" + p, name=tail if sep else n))
        if len(by_prefix) == 1:
            tabs.append(rrb.Grid(*next(iter(by_prefix.values())), name="PSD"))
        else:
            tabs.append(rrb.Tabs(*[rrb.Grid(*v, name=k or "other") for k, v in by_prefix.items()], name="PSD"))
    tabs.append(rrb.Tabs(*[rrb.TextDocumentView(origin="/" + p, name=n) for n, p in note_paths], name="Notes"))
    names = [str(t.name) for t in tabs]  # Tabs(active_tab=<str>) matches views only, not containers
    assert names == _tab_names(series, bool(psd_paths))
    active = _active_index(names, active_tab)
    # side panels collapsed (their buttons at the top right open them): the views get the window
    return rrb.Blueprint(rrb.Tabs(*tabs, active_tab=active), rrb.TimePanel(timeline=TIMELINE, state="collapsed"),
                         rrb.BlueprintPanel(state="collapsed"), rrb.SelectionPanel(state="collapsed"))


def _full_rate_tab(layout: _Layout):
    """The "full rate" tab of the time series: one view per full-rate channel (the contact forces together)."""
    forces = [n for _, ns in layout.full for n in ns if n.endswith(".force")]
    groups = [[n] for _, ns in layout.full for n in ns if n not in forces] + ([forces] if forces else [])
    views = []
    for shown in groups:
        unit = vocab.unit(shown[0]).replace("^2", "\u00b2")
        what = shown[0] if len(shown) == 1 else "contact forces"
        path = layout.full_entity_of(shown[0])
        origin = "/" + (path if len(shown) == 1 else path.rpartition("/")[0] if path.count("/") > 1 else path)
        overrides = {"/" + p: rr.SeriesLines(visible_series=[n in shown for n in ns]).visualizer()
                     for p, ns in layout.full if any(n in shown for n in ns) and len(ns) > 1}
        views.append(rrb.TimeSeriesView(origin=origin, name=f"{what} [{unit}], {layout.full_hz:.4g} Hz (full rate)",
                                        overrides=overrides or None,
                                        plot_legend=rrb.PlotLegend(visible=False) if len(shown) == 1 else None))
    return rrb.Grid(*views, name="full rate")


def _tab_names(series, has_images: bool) -> list[str]:
    """The blueprint's tabs, in order."""
    return ["Time series"] * bool(series) + ["Vehicle 3D"] + ["PSD"] * has_images + ["Notes"]


def _active_index(names: Sequence[str], active_tab: str | None) -> int:
    if active_tab is None:
        return 0
    active = next((i for i, n in enumerate(names) if n.lower() == str(active_tab).lower()), None)
    if active is None:
        raise ValueError(f"active_tab must be one of {names}, got {active_tab!r}")
    return active


_FORCE_WINDOW_S = 0.25  # [s] half width of the Vehicle 3D tab's force plot around the time cursor


def _vehicle_tab(layout: _Layout, geo: Geometry):
    """The "Vehicle 3D" tab: the whole vehicle, a close-up of the leading bogie, the contact forces."""
    x0 = geo.carbody_x
    span = geo.lc + geo.lt + 5.0
    whole = rrb.Spatial3DView(
        origin="/scene", name="whole vehicle",
        eye_controls=rrb.EyeControls3D(position=[x0 + 0.1 * span, -0.62 * span, 0.16 * span],
                                       look_target=[x0, 0.0, 1.2], eye_up=[0.0, 0.0, 1.0]))
    xb = float(geo.bogie_x[0])
    close = rrb.Spatial3DView(
        # the 3D view has no legend: the title says which line is which
        origin="/scene", name="leading bogie: rail (white), unloaded profile (orange), springs, contact forces",
        eye_controls=rrb.EyeControls3D(position=[xb + 1.0, -4.8, 0.8], look_target=[xb, 0.0, -0.1],
                                       eye_up=[0.0, 0.0, 1.0]))
    lower = [close]
    forces = [f"contact{j}.force" for j in range(1, 5)]
    full = [p for p, ns in layout.full if any(f in ns for f in forces)]
    if "contact" in layout.series:
        # the forces around the animated frame, not the whole log: over seconds the four 20-80 Hz traces
        # fill the plot as one block of colour and the frame's force cannot be read. At the full rate when
        # the recording has them there (the 200 Hz overview draws an 80 Hz force with 2.5 points a period)
        w = _FORCE_WINDOW_S
        origin = "/" + (_entity("full_rate", "force") if full else _entity("signals", "contact"))
        overrides = None
        lower.append(rrb.TimeSeriesView(
            origin=origin, overrides=overrides,
            name=f"dynamic contact forces [N], \u00b1{w:g} s around the frame",
            time_ranges=rrb.VisibleTimeRange(TIMELINE, start=rrb.TimeRangeBoundary.cursor_relative(seconds=-w),
                                             end=rrb.TimeRangeBoundary.cursor_relative(seconds=w))))
    return rrb.Vertical(whole, rrb.Horizontal(*lower, column_shares=[3, 2][:len(lower)]), row_shares=[1, 1],
                        name="Vehicle 3D")


# ----------------------------------------------------------------------------- API


def write_recording(log, path, *, psd_images: Mapping[str, bytes] | None = None,
                    texts: Mapping[str, str] | None = None, exaggeration: float = 50.0,
                    track_exaggeration: float = 500.0, max_anim_rate_hz: float = 30.0,
                    application_id: str = "railvib", active_tab: str | None = None,
                    overview_hz: float | None = OVERVIEW_HZ, full_rate: Sequence[str] | None = None,
                    rail_step: float = 0.2) -> Path:
    """Write the Rerun recording of a log: every signal, an animated 3D vehicle, PSD images, notes.

    The entity layout is in the module docstring. In short: ``signals/<group>``
    (every channel at the full rate, integer-ns times), ``scene/vehicle/*`` and
    ``scene/track/*`` (the 3D view), ``psd/<name>``, ``notes/recording`` and
    ``notes/<name>``, with a default blueprint stored in the file. No viewer is
    started. The file is written to ``<path>.part`` and renamed to ``path`` once complete.

    **Scale of the 3D scene:** the vehicle's vertical motion, pitch and the
    irregularity are multiplied by ``exaggeration`` (a drawn 1 m is
    ``1/exaggeration`` m of motion), the track's deflection (static plus
    logged) by ``track_exaggeration``: the rail's dynamic deflection is ~1/30
    of the vehicle's motion, so one factor would show either a flat rail or a
    vehicle jumping metres. x positions along the track and the wheel radius
    are to scale (from the log's ``system_toml``), other body dimensions
    illustrative. The recording states this in ``notes/recording``.

    Parameters
    ----------
    log : timesim.mcaplog.SignalLog or str or os.PathLike
        The log, or the path of a ``railvib-signals/1`` MCAP file (read with
        :func:`timesim.mcaplog.read_log`).
    path : str or os.PathLike
        The ``.rrd`` file to write (its directory must exist).
    psd_images : mapping of str to bytes, optional
        Name (e.g. ``"fixed/contact1.force"``; ``/`` nests) -> PNG (or JPEG)
        bytes, logged as static images under ``psd/<name>``.
    texts : mapping of str to str, optional
        Name -> markdown, logged as static text documents under ``notes/<name>``.
        ``"recording"`` is reserved for the recording's own description.
    exaggeration : float
        Factor on the vehicle's vertical motion, its pitch and the irregularity
        in the 3D scene (> 0).
    track_exaggeration : float
        Factor on the rail, sleeper and ballast deflection (> 0).
    max_anim_rate_hz : float
        Highest frame rate of the 3D animation [frames per simulated second]
        (> 0); the animation shows every k-th sample (:func:`anim_stride`).
        30 (a person sees no more; 50 before, 1.7x the scene's bytes).
    application_id : str
        Rerun application id.
    active_tab : str, optional
        The tab the viewer opens on: ``"Time series"``, ``"Vehicle 3D"``,
        ``"PSD"`` (if there are images) or ``"Notes"`` (case-insensitive);
        default the first (``"Time series"`` when the log has signals).
    overview_hz : float or None
        Highest rate of the ``signals/<group>`` overview of every channel [Hz]
        (:func:`decimate_overview`; default 200). None: the legacy layout,
        every channel at the full rate in ``signals/<group>`` and no
        ``full_rate`` (about 6x the bytes for a 2000 Hz log; kept for A/B
        comparisons, ``benchmarks/bench_recording.py``).
    full_rate : sequence of str, optional
        The channels also kept at the log's full rate, in ``full_rate``
        (default :data:`FULL_RATE_CHANNELS`); ignored in the legacy layout.
    rail_step : float
        Spacing of the rail's points in the 3D scene [m] (default 0.2; 0.1 before).

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        For a non-positive ``exaggeration``, ``track_exaggeration``,
        ``max_anim_rate_hz``, ``overview_hz`` or ``rail_step``, an image that is not PNG/JPEG, a text named
        ``"recording"`` or an unknown ``active_tab``.
    """
    images, texts, _media = _extras(psd_images, texts)  # checked before any data is written
    writer = RecordingWriter(log, path, exaggeration=exaggeration, track_exaggeration=track_exaggeration,
                             max_anim_rate_hz=max_anim_rate_hz, application_id=application_id,
                             active_tabs=(active_tab, bool(images)), overview_hz=overview_hz,
                             full_rate=full_rate, rail_step=rail_step)
    return writer.close(psd_images=images, texts=texts, active_tab=active_tab)


def _extras(psd_images, texts) -> tuple[dict[str, bytes], dict[str, str], dict[str, str]]:
    """The images and texts as plain dicts, and each image's media type.

    ValueError for an image that is not PNG/JPEG or a text named "recording".
    """
    texts = dict(texts or {})
    images = {str(k): bytes(v) for k, v in (psd_images or {}).items()}
    if "recording" in texts:
        raise ValueError("texts: the name 'recording' is reserved for the recording's own description")
    return images, texts, {k: _media_type(k, v) for k, v in images.items()}


class RecordingWriter:
    """:func:`write_recording` in two halves: the log's data now, images, notes and blueprint at :meth:`close`.

    The first half (every signal and the 3D scene) is the bulk of the work;
    splitting it off lets it run while the PSD images are still being drawn
    (:class:`verify.overlap.RecordingJob`). The file is ``<path>.part`` until
    :meth:`close` renames it; :meth:`abort` (or an error in either half)
    deletes it. The blueprint is sent last, as the application's default
    (what ``save(default_blueprint=...)`` does at the start).

    Parameters
    ----------
    log, path, exaggeration, track_exaggeration, max_anim_rate_hz, application_id, overview_hz, full_rate, rail_step
        As for :func:`write_recording`.
    active_tabs : (str or None, bool), optional
        An ``active_tab`` to check now, and whether there will be PSD
        images: a bad tab name then fails before the data is written.
    """

    def __init__(self, log, path, *, exaggeration: float = 50.0, track_exaggeration: float = 500.0,
                 max_anim_rate_hz: float = 30.0, application_id: str = "railvib",
                 active_tabs: tuple | None = None, overview_hz: float | None = OVERVIEW_HZ,
                 full_rate: Sequence[str] | None = None, rail_step: float = 0.2):
        for name, value in (("exaggeration", exaggeration), ("track_exaggeration", track_exaggeration)):
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        checks = [("max_anim_rate_hz", max_anim_rate_hz), ("rail_step", rail_step)]
        if overview_hz is not None:
            checks.append(("overview_hz", overview_hz))
        for name, value in checks:
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        if not hasattr(log, "signals"):
            from timesim.mcaplog import read_log

            log = read_log(log)
        self.path = Path(path)
        self._part = part_path(self.path)
        self._log = log
        system, from_log = _system_of(log)
        self._geo = Geometry.from_system(system)
        self._layout = _layout(log, overview_hz, full_rate)
        self._series = self._layout.series
        if active_tabs is not None:
            _active_index(_tab_names(self._series, active_tabs[1]), active_tabs[0])
        rec = self._rec = rr.RecordingStream(application_id)
        try:
            rec.save(self._part)  # before logging: earlier data would be lost
            mode = log.metadata.get("mode", "")
            name = f"railvib {mode or 'run'} {log.metadata.get('speed_kmh', '')} km/h: {Path(log.path).name}"
            rec.send_recording_name(name.replace("  ", " "))
            rec.log("scene", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
            _log_signals(rec, log, self._layout)
            statics = track_statics(system, self._geo.rail_x(step=rail_step), self._geo.wheel_x)
            self._scene = _Scene(log, self._geo, statics, exaggeration, track_exaggeration, max_anim_rate_hz, mode,
                                 from_log)
            self._frames = _log_scene(rec, log, self._geo, self._scene)
        except BaseException:
            self.abort()
            raise

    def close(self, *, psd_images: Mapping[str, bytes] | None = None, texts: Mapping[str, str] | None = None,
              active_tab: str | None = None) -> Path:
        """Log the images and notes, send the blueprint, and rename the file to ``path``.

        Parameters
        ----------
        psd_images, texts, active_tab
            As for :func:`write_recording`.

        Returns
        -------
        pathlib.Path
            ``path``.
        """
        rec = self._rec
        try:
            images, texts, media = _extras(psd_images, texts)
            psd_paths = [(n, _named_entity("psd", n)) for n in images]
            note_paths = [("recording", _entity("notes", "recording"))] + [(n, _named_entity("notes", n))
                                                                          for n in texts]
            blueprint = _blueprint(self._layout, psd_paths, note_paths, self._geo, active_tab)
            for n, p in psd_paths:
                rec.log(p, rr.EncodedImage(contents=images[n], media_type=media[n]), static=True)
            rec.log(note_paths[0][1], rr.TextDocument(_describe(self._log, self._layout, self._geo, self._scene,
                                                                self._frames),
                                                      media_type=rr.MediaType.MARKDOWN), static=True)
            for n, p in note_paths[1:]:
                rec.log(p, rr.TextDocument(str(texts[n]), media_type=rr.MediaType.MARKDOWN), static=True)
            rec.send_blueprint(blueprint, make_active=False, make_default=True)
            rec.flush()
        except BaseException:
            self.abort()
            raise
        rec.disconnect()
        os.replace(self._part, self.path)
        return self.path

    def abort(self) -> None:
        """Stop writing and delete the partial file."""
        self._rec.disconnect()
        self._part.unlink(missing_ok=True)


def _has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _viewer_command(file: Path) -> list[str]:
    exe = Path(sys.executable).parent / "rerun"
    if exe.exists():
        return [str(exe), str(file)]
    found = shutil.which("rerun")
    if found:
        return [found, str(file)]
    return [sys.executable, "-m", "rerun", str(file)]


def view(path_or_log, *, save=None, spawn: bool | None = None, **kwargs) -> Path:
    """Write a recording of a log and open it in the Rerun viewer when there is a display.

    Parameters
    ----------
    path_or_log : timesim.mcaplog.SignalLog or str or os.PathLike
        The log or its MCAP file.
    save : str or os.PathLike, optional
        Where to write the ``.rrd``; default a new temporary directory's
        ``recording.rrd`` (kept, so the viewer can read it).
    spawn : bool, optional
        False never starts the viewer. Otherwise (None or True) the viewer
        (``rerun FILE``, not waited for) starts only if ``DISPLAY`` or
        ``WAYLAND_DISPLAY`` is set; headless, the file is just written.
    **kwargs
        Passed to :func:`write_recording` (``psd_images``, ``texts``, ``exaggeration`` ...).

    Returns
    -------
    pathlib.Path
        The recording written.
    """
    out = Path(save) if save is not None else Path(tempfile.mkdtemp(prefix="railvib-rrd-")) / "recording.rrd"
    write_recording(path_or_log, out, **kwargs)
    if spawn is not False and _has_display():
        subprocess.Popen(_viewer_command(out), stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, start_new_session=True)
    return out
