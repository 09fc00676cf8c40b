"""The Rerun recording of a run (``recording.rrd``): signals, an animated 3D vehicle, PSD images.

This is the only module of the project that imports ``rerun`` (rerun-sdk 0.41;
``.rrd`` files are only guaranteed to load in adjacent minor versions of the viewer).
:func:`write_recording` turns a ``railvib-signals/1`` log (:mod:`timesim.mcaplog`)
into one ``.rrd`` file that opens laid out in the Rerun viewer;
:func:`view` writes one and opens the viewer when there is a display.

Entity layout of the recording (timeline ``time``: simulated time, a duration
in integer nanoseconds, exactly the log's sample times):

``signals/<group>``
    One entity per signal group (:func:`freqsolver.channels.group`:
    ``carbody``, ``bogie1``, ``bogie2``, ``wheelset``, ``rail``, ``sleeper``,
    ``ballast``, ``irregularity``, ``contact``), holding every logged channel
    of the group as one multi-series ``Scalars`` column at the full log rate
    (float64, bit-exact). Series names are the channel names; the static
    ``SeriesLines`` names and an ``AnyValues`` record (``channel``, ``unit``,
    ``quantity``) say which column is which. If the channels of a group do not
    share one time base, each channel goes to its own child entity
    ``signals/<group>/<channel>`` instead.
``scene``
    The 3D scene, right-handed, z up, x along the track in the running
    direction (wheel 1 leads, at the largest x), in metres. ``x = 0`` is the
    sleeper behind wheel 1 (``layout.wheel1_offset`` behind it).
``scene/vehicle/<part>`` and ``scene/vehicle/<part>/body``
    ``<part>`` is ``carbody``, ``bogie1``, ``bogie2``, ``wheelset1`` ..
    ``wheelset4``. The part entity carries a static ``Transform3D``: the
    nominal position of the part's centre. Its ``body`` child carries the
    static ``Boxes3D`` (centred on its origin) and the animated
    ``Transform3D`` column: translation ``(0, 0, E * z)`` and a rotation about
    y by ``E * beta`` (nose-up positive, i.e. a quaternion about y of angle
    ``-E * beta``), where z and beta are the part's ``.bounce.disp`` and
    ``.pitch.disp`` channels and E is ``exaggeration``.
``scene/track/rail``
    Two rail lines (``LineStrips3D``, y = +-gauge/2, identical) per frame: the
    rail deflection ``E * w(x)``, where ``w`` passes exactly through
    ``rail<j>.disp`` under each wheel and is interpolated along x with the
    beam-on-elastic-foundation influence line of the track (decay rate
    ``beta = (k / 4EI)^(1/4)`` from the system's rail and series support stiffness).
``scene/track/irregularity``
    Per frame, four short vertical segments from the rail line up to
    ``E * (w_j + r_j)``: the running-surface height the wheel sees
    (``irregularity<j>.disp``), which the wheel follows.
``scene/track/sleepers``, ``scene/track/ballast`` (``fixed`` mode only)
    Static boxes at every sleeper in view; the four logged sleepers and ballast
    blocks (``sleeper<j>``, ``ballast<j>``) are separate animated boxes in
    ``scene/track/logged_sleepers`` and ``scene/track/logged_ballast``
    (centres ``nominal + E * disp``). A ``moving`` log has no sleeper channels
    and the scene is drawn in the vehicle's frame (the track would pass under
    it at the run speed), so no sleepers are drawn.
``psd/<name>``
    Static ``EncodedImage`` per PSD comparison image (Rerun has no log axes).
``notes/recording`` and ``notes/<name>``
    Static markdown ``TextDocument``: the description of this recording
    (source log, mode, speed, the exaggeration, units per group), and the
    caller's texts.

Vertical motion and pitch in the 3D scene are multiplied by ``exaggeration``
(default 200); x positions (``lc``, ``lt``, sleeper spacing, wheel offset) and
the wheel radius are to scale, from the log's ``system_toml``; the other body
dimensions are illustrative. The animation shows every k-th sample (snapshots,
no averaging) with k the smallest integer for which the frame rate is at most
``max_anim_rate_hz``; the ``signals/*`` time series keep every sample.

The recording carries a default blueprint: tabs "Time series" (one tab per
group; a group with several quantities gets one plot per quantity, the others
hidden through a per-view ``visible_series`` override), "Vehicle 3D" (the
scene with the contact forces), "PSD" (a grid of the images; one grid per
prefix such as ``fixed/`` when there are several) and "Notes".
"""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
import tempfile
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from freqsolver import channels as vocab

__all__ = ["write_recording", "view", "Geometry", "anim_stride", "TIMELINE"]

TIMELINE = "time"
"""Name of the recording's timeline (a duration in ns of simulated time)."""

_GAUGE_HALF = 0.7175  # [m] half of the standard gauge, for drawing the two rails
_QUANTITY_TITLE = {"disp": "displacement", "vel": "velocity", "acc": "acceleration", "force": "force"}
_COLORS = {
    "carbody": (70, 130, 200, 255), "bogie": (90, 90, 90, 255), "wheelset": (170, 40, 40, 255),
    "rail": (200, 200, 210, 255), "irregularity": (240, 160, 20, 255), "sleeper": (140, 110, 80, 255),
    "ballast": (120, 120, 100, 160),
}


# ----------------------------------------------------------------------------- geometry


@dataclass(frozen=True)
class Geometry:
    """Scene geometry of the vehicle on the track [m], from the system's TOML.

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
    beta : float
        Decay rate [1/m] of the rail's influence line, ``(k / 4EI)^(1/4)`` with
        k the series fastener-ballast-subgrade stiffness per sleeper divided by
        the spacing.
    """

    lc: float = 17.5
    lt: float = 2.5
    radius: float = 0.4575
    sleeper_spacing: float = 0.6
    wheel1_offset: float = 0.3
    beta: float = 1.17

    @classmethod
    def from_toml(cls, text: str | None) -> "Geometry":
        """Read the geometry from a system TOML text (a log's ``system_toml``).

        Missing keys (or no text) keep the baseline values of the class defaults.

        Parameters
        ----------
        text : str or None
            The TOML text.

        Returns
        -------
        Geometry
        """
        if not text:
            return cls()
        d = tomllib.loads(text)

        def get(*keys, default):
            node = d
            for k in keys:
                if not isinstance(node, dict) or k not in node:
                    return default
                node = node[k]
            try:
                return float(node)
            except (TypeError, ValueError):
                return default

        base = cls()
        spacing = get("track", "sleeper_spacing", default=base.sleeper_spacing)
        beta = base.beta
        E = get("track", "rail", "E", default=None)
        inertia = get("track", "rail", "I", default=None)
        ks = [get("track", part, "k", default=None) for part in ("fastener", "ballast", "subgrade")]
        if E and inertia and all(k and k > 0 for k in ks) and spacing > 0:
            k_series = 1.0 / sum(1.0 / k for k in ks)
            beta = (k_series / spacing / (4.0 * E * inertia)) ** 0.25
        return cls(lc=get("vehicle", "geometry", "lc", default=base.lc),
                   lt=get("vehicle", "geometry", "lt", default=base.lt),
                   radius=get("vehicle", "wheelset", "radius", default=base.radius),
                   sleeper_spacing=spacing,
                   wheel1_offset=get("layout", "wheel1_offset", default=base.wheel1_offset),
                   beta=beta)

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
        floor = 2 * R + 0.35
        height = 2.9
        out = {"carbody": (np.array([self.carbody_x, 0.0, floor + height / 2]),
                           np.array([body_len / 2, 1.5, height / 2]), _COLORS["carbody"])}
        for j, x in enumerate(self.bogie_x, start=1):
            out[f"bogie{j}"] = (np.array([x, 0.0, R + 0.15]), np.array([self.lt / 2 + 0.6, 1.0, 0.2]),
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
            Point spacing [m]; the wheel positions are added exactly.

        Returns
        -------
        ndarray, shape (m,)
        """
        w = self.wheel_x
        x = np.arange(w[-1] - margin, w[0] + margin + step / 2, step)
        return np.unique(np.concatenate([x, w]))

    def influence(self, x: np.ndarray) -> np.ndarray:
        """Rail-line shape functions: ``Phi`` with ``w(x) = Phi @ d`` through the deflections ``d`` under the wheels.

        ``w = sum_j a_j eta(x - x_j)`` with ``eta(s) = exp(-beta|s|) (cos(beta s) + sin(beta|s|))``
        (beam on elastic foundation), the ``a_j`` solved so that ``w(x_j) = d_j`` exactly.

        Parameters
        ----------
        x : ndarray, shape (m,)
            Points along the track [m].

        Returns
        -------
        ndarray, shape (m, 4)
        """
        def eta(s):
            b = self.beta * np.abs(s)
            return np.exp(-b) * (np.cos(b) + np.sin(b))

        w = self.wheel_x
        A = eta(w[:, None] - w[None, :])
        return eta(np.asarray(x)[:, None] - w[None, :]) @ np.linalg.inv(A)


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


def _log_signals(rec: rr.RecordingStream, log, series: Mapping[str, list[tuple[str, list[str]]]]) -> None:
    for g, ents in series.items():
        for path, names in ents:
            ref = log.signals[names[0]]
            rec.log(path, rr.SeriesLines(names=names),
                    rr.AnyValues(channel=names, unit=[_unit(log, n) for n in names],
                                 quantity=[_quantity(n) for n in names]), static=True)
            n = len(ref)
            if len(names) == 1:
                vals = np.asarray(ref.values, dtype=np.float64).reshape(n, 1)
            else:
                vals = np.empty((n, len(names)), dtype=np.float64)
                for j, c in enumerate(names):
                    vals[:, j] = log.signals[c].values
            rec.send_columns(path, indexes=[_time_column(ref.t0_ns, ref.dt_ns, np.arange(n))],
                             columns=rr.Scalars.columns(scalars=vals))


def _pitch_quaternions(angles: np.ndarray) -> np.ndarray:
    """xyzw quaternions for a nose-up pitch (front, +x, goes up): rotation about y by -angle."""
    h = -0.5 * angles
    q = np.zeros((angles.size, 4))
    q[:, 1] = np.sin(h)
    q[:, 3] = np.cos(h)
    return q


def _log_vehicle(rec, log, geo: Geometry, E: float, rate: float) -> dict[str, int]:
    frames = {}
    for part, (centre, half, color) in geo.parts().items():
        path = _entity("scene", "vehicle", part)
        rec.log(path, rr.Transform3D(translation=centre), static=True)
        rec.log(path + "/body", rr.Boxes3D(half_sizes=[half], colors=[color], labels=[part],
                                           fill_mode=rr.components.FillMode.Solid), static=True)
        pitched = not part.startswith("wheelset")
        names = [f"{part}.bounce.disp"] + ([f"{part}.pitch.disp"] if pitched else [])
        fr = _Frames(log, names, rate)
        if not fr.ok:
            continue
        m = fr.idx.size
        trans = np.zeros((m, 3))
        trans[:, 2] = E * fr.values[:, 0]
        cols = dict(translation=trans)
        if pitched:
            cols["quaternion"] = _pitch_quaternions(E * fr.values[:, 1])
        rec.send_columns(path + "/body", indexes=[fr.time_column()], columns=rr.Transform3D.columns(**cols))
        frames[part] = m
    return frames


def _log_track(rec, log, geo: Geometry, E: float, rate: float, mode: str) -> dict[str, int]:
    frames = {}
    x = geo.rail_x()
    phi = geo.influence(x)
    rails = [f"rail{j}.disp" for j in range(1, 5)]
    path = _entity("scene", "track", "rail")
    rec.log(path, rr.LineStrips3D.from_fields(colors=[_COLORS["rail"]], radii=[0.03]), static=True)
    fr = _Frames(log, rails, rate)
    ys = (-_GAUGE_HALF, _GAUGE_HALF)
    if fr.ok:
        w = fr.values @ phi.T * E  # (frames, points)
        m = fr.idx.size
        pts = np.empty((m, 2, x.size, 3))
        for k, y in enumerate(ys):
            pts[:, k, :, 0] = x
            pts[:, k, :, 1] = y
            pts[:, k, :, 2] = w
        rec.send_columns(path, indexes=[fr.time_column()],
                         columns=rr.LineStrips3D.columns(strips=pts.reshape(m * 2, x.size, 3))
                         .partition([2] * m))
        frames["rail"] = m
        irr = _Frames(log, [f"irregularity{j}.disp" for j in range(1, 5)], rate)
        if irr.ok and irr.t0_ns == fr.t0_ns and irr.dt_ns == fr.dt_ns:
            m2 = min(m, irr.idx.size)
            wj = fr.values[:m2] * E
            top = wj + irr.values[:m2] * E
            segs = np.empty((m2, 4 * len(ys), 2, 3))
            for k, y in enumerate(ys):
                sl = slice(4 * k, 4 * k + 4)
                segs[:, sl, :, 0] = geo.wheel_x[None, :, None]
                segs[:, sl, :, 1] = y
                segs[:, sl, 0, 2] = wj
                segs[:, sl, 1, 2] = top
            ipath = _entity("scene", "track", "irregularity")
            rec.log(ipath, rr.LineStrips3D.from_fields(colors=[_COLORS["irregularity"]], radii=[0.04]), static=True)
            rec.send_columns(ipath, indexes=[_time_column(fr.t0_ns, fr.dt_ns, fr.idx[:m2])],
                             columns=rr.LineStrips3D.columns(strips=segs.reshape(-1, 2, 3))
                             .partition([4 * len(ys)] * m2))
            frames["irregularity"] = m2
    else:
        rec.log(path, rr.LineStrips3D.from_fields(strips=[np.c_[x, np.full_like(x, y), np.zeros_like(x)] for y in ys]),
                static=True)

    has_sleepers = any(f"sleeper{j}.disp" in log.signals for j in range(1, 5))
    if mode == "moving" or not has_sleepers:
        return frames
    s = geo.sleeper_spacing
    xs = np.arange(np.ceil((x[0]) / s - 1e-9), np.floor(x[-1] / s + 1e-9) + 1) * s
    logged = geo.sleeper_x
    free = np.array([v for v in xs if np.min(np.abs(v - logged)) > 1e-6])
    for kind, cz, half in (("sleeper", -0.27, (0.13, 1.3, 0.09)), ("ballast", -0.6, (0.28, 1.6, 0.22))):
        color = _COLORS[kind]
        plural = "sleepers" if kind == "sleeper" else "ballast"
        if free.size:
            rec.log(_entity("scene", "track", plural),
                    rr.Boxes3D(centers=np.c_[free, np.zeros_like(free), np.full_like(free, cz)],
                               half_sizes=[half], colors=[color], fill_mode=rr.components.FillMode.Solid), static=True)
        fk = _Frames(log, [f"{kind}{j}.disp" for j in range(1, 5)], rate)
        lpath = _entity("scene", "track", f"logged_{plural}")
        rec.log(lpath, rr.Boxes3D(half_sizes=[half] * 4, colors=[color], labels=[f"{kind}{j}" for j in range(1, 5)],
                                  fill_mode=rr.components.FillMode.Solid), static=True)
        if not fk.ok:
            rec.log(lpath, rr.Boxes3D.from_fields(centers=np.c_[logged, np.zeros(4), np.full(4, cz)]), static=True)
            continue
        m = fk.idx.size
        c = np.empty((m, 4, 3))
        c[:, :, 0] = logged
        c[:, :, 1] = 0.0
        c[:, :, 2] = cz + E * fk.values
        rec.send_columns(lpath, indexes=[fk.time_column()],
                         columns=rr.Boxes3D.columns(centers=c.reshape(-1, 3)).partition([4] * m))
        frames[f"logged_{plural}"] = m
    return frames


def _describe(log, series, geo: Geometry, E: float, rate: float, frames: Mapping[str, int]) -> str:
    md = log.metadata
    mode = md.get("mode", "?")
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
    lines += [
        "",
        "## 3D scene (`scene/`)",
        "",
        f"- **Vertical motion and pitch are exaggerated x{E:g}**: a part drawn 1 m above its rest position "
        f"moved {1e3 / E:.3g} mm; a drawn pitch of 1 rad is {1 / E:.3g} rad.",
        "- x along the track in the running direction (wheel 1 leads), z up, metres. x positions "
        f"(lc = {geo.lc:g} m, lt = {geo.lt:g} m, sleeper spacing {geo.sleeper_spacing:g} m) and the wheel radius "
        f"({geo.radius:g} m) are to scale; other body dimensions are illustrative.",
        "- Car body and bogies: `.bounce.disp` and `.pitch.disp` (pitch nose-up positive); wheelsets: "
        "`.bounce.disp`. Rail lines: `rail<j>.disp` under each wheel, interpolated along x with the track's "
        f"beam-on-elastic-foundation influence line (beta = {geo.beta:.3g} 1/m). Orange segments: the irregularity "
        "`irregularity<j>.disp` on top of the rail under each wheel, the running surface the wheel follows.",
        f"- Animation: snapshots every {anim_stride(any_sig.dt_ns, rate) if any_sig else 1} samples "
        f"(at most {rate:g} frames/s of simulated time); the time series keep every sample.",
    ]
    if mode == "moving":
        lines.append("- `moving` mode: drawn in the vehicle's frame (the track moves under it at the run speed); "
                     "sleepers and ballast are not logged and not drawn.")
    elif "logged_sleepers" in frames:
        lines.append("- Sleepers and ballast blocks: the four logged ones (`sleeper<j>`, `ballast<j>`, under the bay "
                     "holding wheel j) move; the others are drawn at rest.")
    lines += ["", "## Time series (`signals/<group>`)", "", "| entity | channel | unit |", "|---|---|---|"]
    for ents in series.values():
        for path, names in ents:
            for n in names:
                lines.append(f"| `{path}` | `{n}` | {_unit(log, n)} |")
    return "\n".join(lines) + "\n"


def _blueprint(series, psd_paths: Sequence[tuple[str, str]], note_paths: Sequence[tuple[str, str]],
               geo: Geometry) -> rrb.Blueprint:
    ts_tabs = []
    for g, ents in series.items():
        chans = [n for _, ns in ents for n in ns]
        quantities = list(dict.fromkeys(_quantity(n) for n in chans))
        origin = "/" + _entity("signals", g)
        if len(quantities) == 1:
            ts_tabs.append(rrb.TimeSeriesView(origin=origin, name=g))
            continue
        views = []
        for q in quantities:
            overrides = {"/" + path: rr.SeriesLines(visible_series=[_quantity(n) == q for n in ns]).visualizer()
                         for path, ns in ents}
            views.append(rrb.TimeSeriesView(origin=origin, name=f"{g}: {_QUANTITY_TITLE.get(q, q)}",
                                            overrides=overrides))
        ts_tabs.append(rrb.Vertical(*views, name=g))
    tabs = []
    if ts_tabs:
        tabs.append(rrb.Tabs(*ts_tabs, name="Time series"))
    x0 = geo.carbody_x
    span = geo.lc + geo.lt + 12.0
    scene = rrb.Spatial3DView(
        origin="/scene", name="Vehicle 3D",
        eye_controls=rrb.EyeControls3D(position=[x0 + 0.15 * span, -1.1 * span, 0.25 * span],
                                       look_target=[x0, 0.0, 1.2], eye_up=[0.0, 0.0, 1.0]))
    if "contact" in series:
        tabs.append(rrb.Vertical(scene, rrb.TimeSeriesView(origin="/" + _entity("signals", "contact"),
                                                           name="contact forces"),
                                 row_shares=[3, 1], name="Vehicle 3D"))
    else:
        tabs.append(scene)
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
    return rrb.Blueprint(rrb.Tabs(*tabs), rrb.TimePanel(timeline=TIMELINE, expanded=True), collapse_panels=False)


# ----------------------------------------------------------------------------- API


def write_recording(log, path, *, psd_images: Mapping[str, bytes] | None = None,
                    texts: Mapping[str, str] | None = None, exaggeration: float = 200.0,
                    max_anim_rate_hz: float = 50.0, application_id: str = "railvib") -> Path:
    """Write the Rerun recording of a log: every signal, an animated 3D vehicle, PSD images, notes.

    The entity layout is in the module docstring. In short: ``signals/<group>``
    (every channel at the full rate, integer-ns times), ``scene/vehicle/*`` and
    ``scene/track/*`` (the 3D view), ``psd/<name>``, ``notes/recording`` and
    ``notes/<name>``, with a default blueprint stored in the file. No viewer is
    started. The file is written to ``<path>.part`` and renamed to ``path`` once complete.

    **Scale of the 3D scene:** vertical displacements and pitch angles are
    multiplied by ``exaggeration`` (a drawn 1 m is ``1/exaggeration`` m of
    motion); x positions along the track and the wheel radius are to scale
    (from the log's ``system_toml``), other body dimensions illustrative. The
    recording states this in ``notes/recording``.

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
        Factor on vertical motion and pitch in the 3D scene (> 0).
    max_anim_rate_hz : float
        Highest frame rate of the 3D animation [frames per simulated second]
        (> 0); the animation shows every k-th sample (:func:`anim_stride`).
    application_id : str
        Rerun application id.

    Returns
    -------
    pathlib.Path
        ``path``.

    Raises
    ------
    ValueError
        For a non-positive ``exaggeration`` or ``max_anim_rate_hz``, an image
        that is not PNG/JPEG, or a text named ``"recording"``.
    """
    if not (math.isfinite(exaggeration) and exaggeration > 0):
        raise ValueError(f"exaggeration must be a positive number, got {exaggeration!r}")
    if not (math.isfinite(max_anim_rate_hz) and max_anim_rate_hz > 0):
        raise ValueError(f"max_anim_rate_hz must be a positive number, got {max_anim_rate_hz!r}")
    texts = dict(texts or {})
    if "recording" in texts:
        raise ValueError("texts: the name 'recording' is reserved for the recording's own description")
    images = {str(k): bytes(v) for k, v in (psd_images or {}).items()}
    media = {k: _media_type(k, v) for k, v in images.items()}
    if not hasattr(log, "signals"):
        from timesim.mcaplog import read_log

        log = read_log(log)

    path = Path(path)
    part = path.with_name(path.name + ".part")
    geo = Geometry.from_toml(log.metadata.get("system_toml"))
    mode = log.metadata.get("mode", "")
    series = _series_entities(log)
    psd_paths = [(n, _named_entity("psd", n)) for n in images]
    note_paths = [("recording", _entity("notes", "recording"))] + [(n, _named_entity("notes", n)) for n in texts]
    blueprint = _blueprint(series, psd_paths, note_paths, geo)

    rec = rr.RecordingStream(application_id)
    try:
        rec.save(part, default_blueprint=blueprint)  # before logging: earlier data would be lost
        name = f"railvib {mode or 'run'} {log.metadata.get('speed_kmh', '')} km/h: {Path(log.path).name}"
        rec.send_recording_name(name.replace("  ", " "))
        rec.log("scene", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
        _log_signals(rec, log, series)
        frames = _log_vehicle(rec, log, geo, exaggeration, max_anim_rate_hz)
        frames.update(_log_track(rec, log, geo, exaggeration, max_anim_rate_hz, mode))
        for n, p in psd_paths:
            rec.log(p, rr.EncodedImage(contents=images[n], media_type=media[n]), static=True)
        rec.log(note_paths[0][1], rr.TextDocument(_describe(log, series, geo, exaggeration, max_anim_rate_hz,
                                                                     frames), media_type=rr.MediaType.MARKDOWN),
                static=True)
        for n, p in note_paths[1:]:
            rec.log(p, rr.TextDocument(str(texts[n]), media_type=rr.MediaType.MARKDOWN), static=True)
        rec.flush()
    except BaseException:
        rec.disconnect()
        part.unlink(missing_ok=True)
        raise
    rec.disconnect()
    os.replace(part, path)
    return path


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
