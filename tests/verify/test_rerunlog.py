"""The Rerun recording (``verify.rerunlog``), checked headlessly.

Real short timesim logs (fixed and moving) are turned into ``.rrd`` files; the
files are checked with ``rerun rrd verify`` and read back with
``rerun.chunk.RrdReader``: entities, exact integer-ns sample times, the
200 Hz overview of every channel (against scipy's own decimation), the key
channels at the full rate bit-exact, the decimated animation and its exaggeration, images, notes and the
stored blueprint. No viewer is started.
"""

from __future__ import annotations

import math
import os
import shutil
import struct
import subprocess
import sys
import zlib
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest

from freqsolver import load_system
from freqsolver.params import System
from freqsolver.channels import group
from timesim.mcaplog import Signal, SignalLog, read_log
from timesim.run import RunConfig, run
from verify import rerunlog
from verify.report import KEY_CHANNELS
from verify.rerunlog import (FULL_RATE_CHANNELS, Geometry, anim_stride, decimate_overview, track_statics, view,
                             write_recording)

from rerun.chunk import RrdReader


def _png(width=4, height=3, rgb=(200, 30, 30)) -> bytes:
    """A minimal valid PNG (8-bit RGB), written by hand."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))

    raw = b"".join(b"\x00" + bytes(rgb) * width for _ in range(height))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


PNG_A, PNG_B = _png(), _png(6, 5, (10, 200, 10))


def _rerun_cli() -> str | None:
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


class Readback:
    """An ``.rrd`` file read back: per entity, static components and temporal chunks."""

    def __init__(self, path: Path):
        reader = RrdReader(path)
        self.recordings = reader.recordings()
        self.blueprints = reader.blueprints()
        self.static: dict[str, dict] = defaultdict(dict)
        self.temporal: dict[str, list] = defaultdict(list)
        for ch in reader.stream():
            rb = ch.to_record_batch()
            if ch.is_static:
                for name in rb.schema.names:
                    if name != "rerun.controls.RowId":
                        self.static[ch.entity_path][name] = rb.column(name)
            else:
                self.temporal[ch.entity_path].append(rb)
        self.blueprint_rows = []
        for bp in self.blueprints:
            for ch in reader.stream(store=bp):
                self.blueprint_rows.append((ch.entity_path, ch.to_record_batch()))

    @property
    def entities(self) -> set[str]:
        return set(self.static) | set(self.temporal)

    def times(self, entity: str) -> np.ndarray:
        """The ``time`` index of an entity's temporal rows [ns], in order."""
        parts = sorted(self.temporal[entity], key=lambda rb: rb.column("time")[0].value)
        return np.concatenate([rb.column("time").cast("int64").to_numpy() for rb in parts])

    def component(self, entity: str, name: str, width: int | None = None) -> np.ndarray:
        """A temporal component, one row per time, flattened per row (width values each; None: all)."""
        parts = sorted(self.temporal[entity], key=lambda rb: rb.column("time")[0].value)
        flat = []
        for rb in parts:
            col = rb.column(name)
            while hasattr(col, "flatten"):
                col = col.flatten()
            flat.append(col.to_numpy(zero_copy_only=False))
        rows = sum(rb.num_rows for rb in parts)
        return np.concatenate(flat).reshape(rows, -1 if width is None else width)

    def view_classes(self) -> list[tuple[str, str]]:
        out = []
        for _, rb in self.blueprint_rows:
            if "ViewBlueprint:class_identifier" in rb.schema.names:
                cls = rb.column("ViewBlueprint:class_identifier").to_pylist()[0][0]
                name = (rb.column("ViewBlueprint:display_name").to_pylist()[0][0]
                        if "ViewBlueprint:display_name" in rb.schema.names else "")
                out.append((cls, name))
        return out


# ----------------------------------------------------------------------------- fixtures


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    d = tmp_path_factory.mktemp("rrlogs")
    system = load_system()
    run(system, RunConfig(mode="fixed", seed=3, duration=1.0, ramp=0.2, settle=0.3), d / "fixed.mcap", progress=False)
    run(system, RunConfig(mode="moving", seed=3, duration=0.25, ramp=0.1, settle=0.15), d / "moving.mcap",
        progress=False)
    return {"fixed": read_log(d / "fixed.mcap"), "moving": read_log(d / "moving.mcap"), "dir": d}


@pytest.fixture(scope="module")
def fixed_rrd(logs, tmp_path_factory):
    out = tmp_path_factory.mktemp("rrd") / "recording.rrd"
    images = {"fixed/contact1.force": PNG_A, "fixed/carbody.bounce.acc": PNG_B, "moving/contact1.force": PNG_B}
    texts = {"summary": "# Summary\n\nall bands pass"}
    got = write_recording(logs["fixed"], out, psd_images=images, texts=texts)
    assert got == out
    return out, Readback(out), images, texts


# ----------------------------------------------------------------------------- tests


def test_rrd_verify_accepts_the_file(fixed_rrd):
    cli = _rerun_cli()
    if cli is None:
        pytest.skip("rerun CLI not found")
    path = fixed_rrd[0]
    res = subprocess.run([cli, "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stdout + res.stderr
    assert not path.with_name(path.name + ".part").exists()


def test_expected_entities_and_blueprint(fixed_rrd, logs):
    _, rb, images, texts = fixed_rrd
    log = logs["fixed"]
    assert len(rb.recordings) == 1 and rb.recordings[0].application_id == "railvib"
    groups = {group(c) for c in log.channels}
    assert groups == {"carbody", "bogie1", "bogie2", "wheelset", "rail", "sleeper", "ballast", "irregularity",
                      "contact", "compression"}
    for g in groups:
        assert f"/signals/{g}" in rb.temporal, g
        names = rb.static[f"/signals/{g}"]["SeriesLines:names"].to_pylist()[0]
        assert names == [c for c in log.channels if group(c) == g]
        units = rb.static[f"/signals/{g}"]["unit"].to_pylist()[0]
        assert units == [log.signal(c).unit for c in names]
        # one colour per base channel (rail1 in every view the same), distinct within the group
        colors = rb.static[f"/signals/{g}"]["SeriesLines:colors"].to_pylist()[0]
        bases = [c.rsplit(".", 1)[0] if not c.endswith(".force") else c for c in names]
        assert len(set(colors)) == len(set(bases)), g
    for part in ("carbody", "bogie1", "bogie2", "wheelset1", "wheelset2", "wheelset3", "wheelset4"):
        assert "Transform3D:translation" in rb.static[f"/scene/vehicle/{part}"]  # nominal pose
        shape = "Cylinders3D:radii" if part.startswith("wheelset") else "Boxes3D:half_sizes"
        assert shape in rb.static[f"/scene/vehicle/{part}/body"]
        # no labels drawn in the scene (they overlapped): names on hover
        assert rb.static[f"/scene/vehicle/{part}/body"][shape.split(":")[0] + ":show_labels"].to_pylist()[0] == [False]
        assert f"/scene/vehicle/{part}/body" in rb.temporal
    for e in ("rail", "irregularity", "sleepers", "ballast"):
        assert f"/scene/track/{e}" in rb.temporal, e
    assert "/scene/forces" in rb.temporal
    assert "Boxes3D:half_sizes" in rb.static["/scene/track/sleepers"]
    for name, data in images.items():
        blob = rb.static[f"/psd/{name}"]["EncodedImage:blob"]
        while hasattr(blob, "flatten"):
            blob = blob.flatten()
        assert bytes(blob.to_numpy(zero_copy_only=False).astype(np.uint8)) == data
        assert rb.static[f"/psd/{name}"]["EncodedImage:media_type"].to_pylist()[0] == ["image/png"]
    assert rb.static["/notes/summary"]["TextDocument:text"].to_pylist()[0] == [texts["summary"]]
    about = rb.static["/notes/recording"]["TextDocument:text"].to_pylist()[0][0]
    assert "exaggerated **x50**" in about and "**x500**" in about and "fixed" in about
    # the blueprint is stored, with the time-series, 3D, image and text views
    assert len(rb.blueprints) == 1
    classes = rb.view_classes()
    kinds = {c for c, _ in classes}
    assert {"TimeSeries", "3D", "2D", "TextDocument"} <= kinds
    ts_names = {n for c, n in classes if c == "TimeSeries"}
    # one view per quantity and unit (bounce [m] and pitch [rad] apart), the unit in the title
    ov = ", 200 Hz overview"
    assert {"contact: force [N]" + ov, "carbody: acceleration, bounce [m/s\u00b2]" + ov,
            "carbody: acceleration, pitch [rad/s\u00b2]" + ov, "rail: displacement [m]" + ov} <= ts_names
    # the "full rate" tab: one view per key channel, the four contact forces together
    assert {"carbody.bounce.acc [m/s\u00b2], 2000 Hz (full rate)", "rail1.acc [m/s\u00b2], 2000 Hz (full rate)",
            "contact forces [N], 2000 Hz (full rate)"} <= ts_names
    assert "MCAP log `fixed.mcap` is the source of truth" in about and "decimated by 10" in about
    # the Vehicle 3D tab's force plot shows the frame's neighbourhood (+-0.25 s around the time cursor)
    assert "dynamic contact forces [N], \u00b10.25 s around the frame" in ts_names
    ranges = [r.column("VisibleTimeRanges:ranges").to_pylist()[0] for p, r in rb.blueprint_rows
              if p.endswith("/VisibleTimeRanges")]
    assert ranges == [[{"timeline": "time", "range": {"start": -250_000_000, "end": 250_000_000}}]]
    assert not any(n.startswith("carbody: displacement [") for n in ts_names)
    assert sorted(n for c, n in classes if c == "2D") == ["carbody.bounce.acc", "contact1.force", "contact1.force"]
    grids = [rb for _, rb in rb.blueprint_rows if "ContainerBlueprint:display_name" in rb.schema.names]
    names = {r.column("ContainerBlueprint:display_name").to_pylist()[0][0] for r in grids}
    assert {"Time series", "PSD", "fixed", "moving", "Notes", "full rate"} <= names  # one image grid per mode
    overrides = [p for p, _ in rb.blueprint_rows if "/overrides/signals/carbody/visualizers" in p]
    assert overrides, "per-quantity views hide the other series through visible_series overrides"


@pytest.mark.parametrize("name", ["contact1.force", "carbody.bounce.acc", "rail1.acc", "contact3.force",
                                  "ballast1.acc"])
def test_key_channels_round_trip_exactly_at_the_full_rate(fixed_rrd, logs, name):
    _, rb, _, _ = fixed_rrd
    sig = logs["fixed"].signal(name)
    q = "force" if name.endswith(".force") else "acc"
    entity = f"/full_rate/{q}"  # one entity per quantity
    names = rb.static[entity]["SeriesLines:names"].to_pylist()[0]
    assert names == [c for c in logs["fixed"].channels if c in FULL_RATE_CHANNELS and c.endswith(q)]
    t = rb.times(entity)
    assert t.size == len(sig) == 2000
    assert t[0] == sig.t0_ns == 500_000_000
    assert t[-1] == sig.end_ns - sig.dt_ns == 1_499_500_000
    assert np.array_equal(t, sig.time_ns())
    vals = rb.component(entity, "Scalars:scalars", width=len(names))[:, names.index(name)]
    assert vals.dtype == np.float64
    assert np.array_equal(vals, sig.values)  # bit-exact float64


def test_overview_of_every_channel_is_scipys_decimation(fixed_rrd, logs):
    """signals/<group> holds every channel at 200 Hz: scipy.signal.decimate(x, 10) of the logged signal."""
    from scipy.signal import decimate

    _, rb, _, _ = fixed_rrd
    log = logs["fixed"]
    assert set(KEY_CHANNELS) <= set(FULL_RATE_CHANNELS)
    seen = []
    for g in {group(c) for c in log.channels}:
        entity = f"/signals/{g}"
        names = rb.static[entity]["SeriesLines:names"].to_pylist()[0]
        assert rb.static[entity]["sample_rate_hz"].to_pylist()[0] == [200.0] * len(names)
        vals = rb.component(entity, "Scalars:scalars", width=len(names))
        for j, c in enumerate(names):
            sig = log.signal(c)
            t = rb.times(entity)
            assert np.array_equal(t, sig.t0_ns + np.arange(0, len(sig), 10) * sig.dt_ns)  # every 10th sample time
            want = decimate(sig.values, 10, ftype="iir", zero_phase=True)  # scipy's own, one channel at a time
            # rounded to float32 precision: relative error <= 2^-24 (plus ~1e-15 from filtering 2-D columns)
            np.testing.assert_allclose(vals[:, j], want, rtol=2.0 ** -24, atol=1e-13 * np.max(np.abs(want)), err_msg=c)
            assert np.array_equal(vals[:, j], vals[:, j].astype(np.float32))
            seen.append(c)
    assert sorted(seen) == sorted(log.channels)
    # the anti-aliasing: a 10 Hz component passes, 300 Hz (would alias onto 100 Hz) is gone
    t = np.arange(4000) / 2000.0
    y = decimate_overview(np.sin(2 * np.pi * 10 * t) + np.sin(2 * np.pi * 300 * t), 10)
    # (within the passband ripple: 0.05 dB each way, 0.1 dB = 1.2 % forwards and backwards)
    np.testing.assert_allclose(y[50:-50], np.sin(2 * np.pi * 10 * t[::10])[50:-50], atol=0.012)
    assert decimate_overview(np.ones((30, 2)), 100).shape == (1, 2)  # 10 x 10 in two stages, too short: strided


def test_legacy_layout_keeps_every_channel_at_the_full_rate(logs, tmp_path):
    log = logs["fixed"]
    rb = Readback(write_recording(log, tmp_path / "legacy.rrd", overview_hz=None, max_anim_rate_hz=50.0,
                                  rail_step=0.1))
    assert not any(e.startswith("/full_rate") for e in rb.entities)
    for name in ("rail3.disp", "irregularity4.acc", "bogie2.pitch.vel"):
        entity = f"/signals/{group(name)}"
        names = rb.static[entity]["SeriesLines:names"].to_pylist()[0]
        sig = log.signal(name)
        assert np.array_equal(rb.times(entity), sig.time_ns())
        assert np.array_equal(rb.component(entity, "Scalars:scalars", len(names))[:, names.index(name)], sig.values)
    assert rb.times("/scene/vehicle/carbody/body").size == 50
    x = Geometry.from_system(System.from_toml(log.metadata["system_toml"])).rail_x(step=0.1)
    assert rb.component("/scene/track/rail", "LineStrips3D:strips").size == 50 * 2 * x.size * 3


def test_animation_is_decimated_and_exaggerated(logs, tmp_path):
    log = logs["fixed"]
    E, Et, rate = 150.0, 400.0, 25.0
    out = write_recording(log, tmp_path / "anim.rrd", exaggeration=E, track_exaggeration=Et, max_anim_rate_hz=rate)
    rb = Readback(out)
    sig = log.signal("carbody.bounce.disp")
    stride = anim_stride(sig.dt_ns, rate)
    assert stride == 80  # 2000 Hz -> 25 frames per simulated second
    n_frames = math.ceil(len(sig) / stride)
    idx = np.arange(0, len(sig), stride)
    ent = "/scene/vehicle/carbody/body"
    t = rb.times(ent)
    assert t.size == n_frames == 25
    assert np.array_equal(t, sig.t0_ns + idx * sig.dt_ns)
    trans = rb.component(ent, "Transform3D:translation", 3)
    np.testing.assert_allclose(trans[:, 2], E * sig.values[idx], rtol=1e-6, atol=1e-9)  # float32 in Rerun
    assert np.all(trans[:, :2] == 0)
    # pitch: a rotation about y by -E * beta (nose-up positive lifts the +x end)
    quat = rb.component(ent, "Transform3D:quaternion", 4)
    beta = log.signal("carbody.pitch.disp").values[idx]
    np.testing.assert_allclose(quat[:, 1], np.sin(-E * beta / 2), rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(quat[:, 3], np.cos(-E * beta / 2), rtol=1e-6)
    # the rail top under wheel j: Et x (static + logged deflection) + E x irregularity (the running surface)
    geo = Geometry.from_system(System.from_toml(log.metadata["system_toml"]))
    st = track_statics(load_system(), geo.rail_x(), geo.wheel_x)
    x = geo.rail_x()
    pts = rb.component("/scene/track/rail", "LineStrips3D:strips").reshape(n_frames, 2, x.size, 3)
    for j, xw in enumerate(geo.wheel_x, start=1):
        k = int(np.argmin(np.abs(x - xw)))
        assert abs(x[k] - xw) < 1e-9
        top = (Et * (st.w0_wheels[j - 1] + log.signal(f"rail{j}.disp").values[idx])
               + E * log.signal(f"irregularity{j}.disp").values[idx])
        for side in range(2):
            np.testing.assert_allclose(pts[:, side, k, 2], top, rtol=1e-5, atol=1e-6)
        # the wheel stands on it: its centre is R above the running surface, plus E x the contact compression
        # (wheel - rail - irregularity: micrometres), whose sign and size the contact force gives
        zw = rb.component(f"/scene/vehicle/wheelset{j}/body", "Transform3D:translation", 3)[:, 2]
        z0 = rb.static[f"/scene/vehicle/wheelset{j}"]["Transform3D:translation"].to_pylist()[0][0][2]
        gap = (z0 + zw - geo.radius) - top
        f = log.signal(f"contact{j}.force").values[idx]
        np.testing.assert_allclose(gap, -E * f / load_system().kh, rtol=1e-3, atol=1e-5)
    # contact arrows: length 0.6 m at the static wheel load, plus the logged dynamic force
    vec = rb.component("/scene/forces", "Arrows3D:vectors").reshape(n_frames, 4, 3)
    P0 = load_system().static_wheel_load
    for j in range(4):
        f = log.signal(f"contact{j + 1}.force").values[idx]
        np.testing.assert_allclose(vec[:, j, 2], 0.6 * (P0 + f) / P0, rtol=1e-5)
    # springs: 8 secondary (2 x 2 per bogie) + 8 primary (2 per wheelset) strips per frame; each end rides on its body. The car-floor end of
    # the first secondary spring (bogie 1, -x side, y -1 m) from the log: the car body's nominal pose plus
    # E x bounce plus the lever arm turned by E x pitch (nose up lifts +x), as the viewer draws the body
    assert np.array_equal(rb.times("/scene/vehicle/suspension"), t)
    spr = rb.component("/scene/vehicle/suspension", "LineStrips3D:strips").reshape(n_frames, 16, -1, 3)
    c0 = np.array(rb.static["/scene/vehicle/carbody"]["Transform3D:translation"].to_pylist()[0][0])
    half_z = rb.static["/scene/vehicle/carbody/body"]["Boxes3D:half_sizes"].to_pylist()[0][0][2]
    dx, th = geo.bogie_x[0] - rerunlog._SPRING_DX - geo.carbody_x, E * beta
    np.testing.assert_allclose(spr[:, 0, -1, 2], c0[2] + E * sig.values[idx] + dx * np.sin(th) - half_z * np.cos(th),
                               rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(spr[:, 0, -1, 0], c0[0] + dx * np.cos(th) + half_z * np.sin(th), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(spr[:, 0, :, 1], -rerunlog._SPRING_Y, rtol=1e-6)
    # the lower end of the first primary spring is wheelset 1's axle centre, drawn
    zw1 = rb.component("/scene/vehicle/wheelset1/body", "Transform3D:translation", 3)[:, 2]
    z01 = rb.static["/scene/vehicle/wheelset1"]["Transform3D:translation"].to_pylist()[0][0][2]
    np.testing.assert_allclose(spr[:, 8, 0, 2], z01 + zw1, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(spr[:, 8, 0, 0], geo.wheel_x[0], rtol=1e-6)
    # the full-rate time series is untouched by the decimation
    assert rb.times("/full_rate/acc").size == len(sig)
    assert rb.times("/signals/carbody").size == len(sig) // 10
    assert "x150" in rb.static["/notes/recording"]["TextDocument:text"].to_pylist()[0][0]


def test_track_statics_equal_the_time_models_static_solution(logs):
    """The drawn static rail deflection (the frequency solver's periodic track at 0.01 Hz) equals the
    Exudyn twin's static equilibrium under the vehicle's weight (finite FE track, an independent
    assembly) to 0.5 % (Hermite rail with 2 elements per bay vs the exact spans: 0.1-0.3 % measured);
    the sleeper and ballast ratios equal the series-spring closed form."""
    import scipy.sparse as sps
    import scipy.sparse.linalg as spla

    from timesim.exudyn_model import IntegratorSettings
    from timesim.model import FixedModel

    system = load_system()
    geo = Geometry.from_system(System.from_toml(logs["fixed"].metadata["system_toml"]))
    st = track_statics(system, geo.rail_x(), geo.wheel_x)
    fm = FixedModel(system, IntegratorSettings(dt=2.5e-4), ne=2)
    # the vehicle's weight alone (gravity on the ten vehicle coordinates): the track's own weight adds a
    # uniform ~0.1 mm everywhere (0.83 mm in q_static), which the scene does not draw
    g = fm.track.gravity.copy()
    g[10:] = 0.0
    w_time = fm.G @ spla.spsolve(sps.csc_matrix(fm.K), g)  # z up
    np.testing.assert_allclose(st.w0_wheels, w_time, rtol=5e-3)
    assert -0.8e-3 < st.w0_wheels.mean() < -0.65e-3  # ~0.73 mm down under 61 kN
    np.testing.assert_allclose(st.phi[[int(np.argmin(np.abs(geo.rail_x() - xw))) for xw in geo.wheel_x]],
                               np.eye(4), atol=1e-9)
    sp = system.track.support
    total = 1 / sp.kp + 1 / sp.ks + 1 / sp.kb
    assert st.t_sleeper == pytest.approx((1 / sp.ks + 1 / sp.kb) / total, rel=1e-6)
    assert st.t_ballast == pytest.approx((1 / sp.kb) / total, rel=1e-6)
    assert st.wheel_load == system.static_wheel_load


def test_moving_mode_log(logs, tmp_path):
    log = logs["moving"]
    assert not any(c.startswith(("sleeper", "ballast")) for c in log.channels)
    out = write_recording(log.path, tmp_path / "moving.rrd")  # a path is accepted too
    rb = Readback(out)
    assert {e for e in rb.entities if e.startswith("/signals/")} == {f"/signals/{group(c)}" for c in log.channels}
    assert not any(e.startswith(("/signals/sleeper", "/signals/ballast")) for e in rb.entities)
    # the sleepers pass under the vehicle: between frames they move back by v dt (mod the spacing)
    xs = rb.component("/scene/track/sleepers", "Boxes3D:centers", None)
    geo = Geometry.from_system(System.from_toml(log.metadata["system_toml"]))
    n_sl = xs.shape[1] // 3
    xs = xs.reshape(xs.shape[0], n_sl, 3)[:, :, 0]
    stride = anim_stride(log.signal("contact1.force").dt_ns, 30.0)
    assert stride == 67  # at most 30 frames per simulated second
    v, dt = float(log.metadata["speed_mps"]), stride * log.signal("contact1.force").dt_ns / 1e9
    step = np.sort(xs[1])[n_sl // 2] - np.sort(xs[0])[n_sl // 2]
    assert math.isclose(np.mod(-step, geo.sleeper_spacing), np.mod(v * dt, geo.sleeper_spacing), abs_tol=1e-4)
    sig = log.signal("contact2.force")
    names = rb.static["/full_rate/force"]["SeriesLines:names"].to_pylist()[0]
    assert names == [f"contact{j}.force" for j in range(1, 5)]
    assert np.array_equal(rb.times("/full_rate/force"), sig.time_ns())
    assert np.array_equal(rb.component("/full_rate/force", "Scalars:scalars", len(names))[:, names.index("contact2.force")],
                          sig.values)
    assert rb.times("/signals/contact").size == math.ceil(len(sig) / 10)
    assert rb.times("/scene/vehicle/carbody/body").size == math.ceil(len(sig) / stride)
    assert "moving" in rb.static["/notes/recording"]["TextDocument:text"].to_pylist()[0][0]
    cli = _rerun_cli()
    if cli is not None:
        res = subprocess.run([cli, "rrd", "verify", str(out)], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stdout + res.stderr


def _synthetic_log(tmp_path, channels: dict[str, tuple[int, int, np.ndarray]]) -> SignalLog:
    sigs = {c: Signal(c, t0, dt, np.asarray(v, float), "m", "disp") for c, (t0, dt, v) in channels.items()}
    return SignalLog(path=tmp_path / "synthetic.mcap", metadata={"mode": "fixed"}, end=None, partial=True,
                     reason="synthetic", channels=tuple(sigs), units={c: "m" for c in sigs}, signals=sigs)


def test_group_without_common_time_base_gets_one_entity_per_channel(tmp_path):
    rng = np.random.default_rng(0)
    log = _synthetic_log(tmp_path, {
        "rail1.disp": (0, 1_000_000, rng.standard_normal(30)),
        "rail2.disp": (5_000_000, 1_000_000, rng.standard_normal(20)),
        "carbody.bounce.disp": (0, 1_000_000, rng.standard_normal(30)),
    })
    rb = Readback(write_recording(log, tmp_path / "mixed.rrd", overview_hz=None))
    for c in ("rail1.disp", "rail2.disp"):
        e = f"/signals/rail/{c}"
        assert np.array_equal(rb.times(e), log.signal(c).time_ns())
        assert np.array_equal(rb.component(e, "Scalars:scalars", 1)[:, 0], log.signal(c).values)
    # the overview (1000 Hz -> 200 Hz: every 5th sample time), each channel on its own time base
    rb = Readback(write_recording(log, tmp_path / "mixed_overview.rrd", full_rate=["rail1.disp", "rail2.disp"]))
    for c in ("rail1.disp", "rail2.disp"):
        sig = log.signal(c)
        assert np.array_equal(rb.times(f"/signals/rail/{c}"), sig.t0_ns + np.arange(0, len(sig), 5) * sig.dt_ns)
        assert np.array_equal(rb.component(f"/full_rate/disp/{c}", "Scalars:scalars", 1)[:, 0], sig.values)
    assert "/signals/carbody" in rb.temporal
    assert "partial" in rb.static["/notes/recording"]["TextDocument:text"].to_pylist()[0][0]


def test_empty_log_still_writes_a_valid_recording(tmp_path):
    rb = Readback(write_recording(_synthetic_log(tmp_path, {}), tmp_path / "empty.rrd"))
    assert "/notes/recording" in rb.static and "/scene/vehicle/carbody/body" in rb.static
    assert not [e for e in rb.entities if e.startswith("/signals")]


def test_write_is_atomic_and_inputs_are_checked(logs, tmp_path, monkeypatch):
    out = tmp_path / "r.rrd"
    with pytest.raises(ValueError, match="PNG"):
        write_recording(logs["fixed"], out, psd_images={"x": b"not an image"})
    with pytest.raises(ValueError, match="reserved"):
        write_recording(logs["fixed"], out, texts={"recording": "x"})
    for bad in ({"exaggeration": 0.0}, {"exaggeration": float("nan")}, {"track_exaggeration": -2.0},
                {"max_anim_rate_hz": -1.0}, {"active_tab": "no such tab"}):
        with pytest.raises(ValueError):
            write_recording(logs["fixed"], out, **bad)

    def boom(*a, **k):
        raise RuntimeError("killed mid-write")

    monkeypatch.setattr(rerunlog, "_log_vehicle", boom)
    with pytest.raises(RuntimeError):
        write_recording(logs["fixed"], out)
    assert not out.exists() and not out.with_name(out.name + ".part").exists()


def test_writer_in_two_halves_cleans_up_after_itself(logs, tmp_path):
    """RecordingWriter (what the forked worker uses): data first, the rest at close; abort or a bad close leaves no file."""
    out = tmp_path / "w.rrd"
    part = out.with_name(out.name + ".part")
    w = rerunlog.RecordingWriter(logs["fixed"], out)
    assert part.exists() and not out.exists()
    w.abort()
    assert not part.exists() and not out.exists()
    w = rerunlog.RecordingWriter(logs["fixed"], out)
    with pytest.raises(ValueError, match="active_tab must be one of"):
        w.close(active_tab="PSD")  # no images, so no PSD tab
    assert not part.exists() and not out.exists()
    with pytest.raises(ValueError, match="active_tab"):  # checked before any data is written
        rerunlog.RecordingWriter(logs["fixed"], out, active_tabs=("PSD", False))
    assert not part.exists()
    got = rerunlog.RecordingWriter(logs["fixed"], out).close(psd_images={"fixed/contact1.force": PNG_A},
                                                              active_tab="psd")
    rb = Readback(got)
    assert "/psd/fixed/contact1.force" in rb.static and len(rb.blueprints) == 1 and not part.exists()


def test_geometry_from_the_system(logs):
    geo = Geometry.from_system(System.from_toml(logs["fixed"].metadata["system_toml"]))
    assert (geo.lc, geo.lt, geo.radius, geo.sleeper_spacing, geo.wheel1_offset) == (17.5, 2.5, 0.4575, 0.6, 0.3)
    np.testing.assert_allclose(geo.wheel_x, [0.3, -2.2, -17.2, -19.7])
    np.testing.assert_allclose(geo.wheel_x - geo.sleeper_x, [0.3, 0.2, 0.2, 0.1], atol=1e-12)
    # one set of values, the system's: a changed system changes the scene (x_j = 0, lt, lc, lc + lt behind wheel 1)
    other = Geometry.from_system(load_system(overrides={"vehicle.geometry.lc": 16.0, "layout.wheel1_offset": 0.1,
                                                        "vehicle.wheelset.radius": 0.43}))
    np.testing.assert_allclose(other.wheel_x, [0.1, -2.4, -15.9, -18.4], rtol=0, atol=1e-12)
    assert other.radius == 0.43 and other.sleeper_spacing == 0.6
    assert Geometry.from_system(load_system()) == geo  # the log's system is the baseline here


@pytest.mark.parametrize("dt_ns, rate, k", [(500_000, 50.0, 40), (500_000, 2000.0, 1), (500_000, 5000.0, 1),
                                            (500_000, 30.0, 67), (333_333, 50.0, 61), (1_000_000, 0.5, 2000)])
def test_anim_stride_is_the_smallest_within_the_rate(dt_ns, rate, k):
    assert anim_stride(dt_ns, rate) == k
    assert 1e9 / (k * dt_ns) <= rate * (1 + 1e-12)
    assert k == 1 or 1e9 / ((k - 1) * dt_ns) > rate


def test_view_opens_the_viewer_only_with_a_display(logs, tmp_path, monkeypatch):
    calls = []

    class FakePopen:
        def __init__(self, cmd, **kw):
            calls.append(cmd)

    monkeypatch.setattr(rerunlog.subprocess, "Popen", FakePopen)
    log = logs["moving"]
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    p = view(log, save=tmp_path / "a.rrd")
    assert p == tmp_path / "a.rrd" and p.exists() and calls == []
    monkeypatch.setenv("DISPLAY", ":0")
    assert view(log, save=tmp_path / "b.rrd", spawn=False).exists() and calls == []
    p = view(log, save=tmp_path / "c.rrd")
    assert len(calls) == 1 and calls[0][-1] == str(p) and "rerun" in " ".join(calls[0])
    p = view(log)  # no --save: a kept temporary file
    assert p.exists() and p.name == "recording.rrd" and len(calls) == 2
    shutil.rmtree(p.parent)
