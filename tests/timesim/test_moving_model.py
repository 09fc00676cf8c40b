"""The moving-contact twin: quasi-static limit and the sleeper-passing excitation."""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver import load_system
from timesim.exudyn_model import IntegratorSettings
from timesim.moving import MovingModel, antialias_filter


def _zero_inputs(k0, k1):
    z = np.zeros((4, k1 - k0))
    return z, z, z


def test_slow_vehicle_follows_the_static_deflection_line():
    """At 0.2 m/s the rail deflection under wheel 1 equals the static solution with
    the wheels at the same positions (the moving contact reads the rail through
    the shape functions of the element it is on, element changes included)."""
    s = load_system()
    v, dt, N = 0.2, 1e-3, 1250  # 0.25 m of travel: from mid-span towards the next sleeper
    mm = MovingModel(s, IntegratorSettings(dt=dt), ne=2, ring_bays=60, speed=v)
    rec = []
    mm.simulate(N, _zero_inputs, lambda ks, ch: rec.append((ks, ch["rail1.disp"], ch["contact1.force"])),
                record_from=1, record_every=1)
    ks = np.concatenate([r[0] for r in rec])
    w = np.concatenate([r[1] for r in rec]) + mm._w_static[0]
    picks = [200, 600, 1000, 1250]
    got, ref = [], []
    for k in picks:
        i = int(np.nonzero(ks == k)[0][0])
        d = v * k * dt
        st = MovingModel(load_system(overrides={"layout.wheel1_offset": 0.3 + d}), IntegratorSettings(dt=dt),
                         ne=2, ring_bays=60, speed=0.0)
        assert st.track.x_first == mm.track.x_first  # the same ring, wheels moved by d
        got.append(w[i])
        ref.append(st._w_static[0])
    got, ref = np.array(got), np.array(ref)
    variation = np.abs(ref - mm._w_static[0]).max()
    assert variation > 2e-6  # the track is stiffer near a sleeper: a measurable change [m]
    # quasi-static: dynamic effects at 0.2 m/s (sleeper passing 0.33 Hz) are O(1e-4) of the load
    assert np.all(np.abs(got - ref) < 0.02 * variation), (got, ref, variation)


def test_sleeper_passing_line_in_contact_force():
    """No irregularity at 250 km/h: the dynamic contact force is a periodic
    excitation at the sleeper-passing frequency v/l = 115.7 Hz (and harmonics)."""
    s = load_system()
    v, dt = 250 / 3.6, 2.5e-4
    mm = MovingModel(s, IntegratorSettings(dt=dt), ne=2, ring_bays=60, speed=v)
    N = 2400  # 0.6 s
    rec = []
    mm.simulate(N, _zero_inputs, lambda ks, ch: rec.append(ch["contact1.force"]), record_from=800, record_every=1)
    f = np.concatenate(rec)
    spec = np.abs(np.fft.rfft((f - f.mean()) * np.hanning(f.size)))
    freqs = np.fft.rfftfreq(f.size, dt)
    f_peak = freqs[np.argmax(spec[freqs > 20]) + np.count_nonzero(freqs <= 20)]
    fp = v / s.track.l
    assert abs(f_peak - fp) <= freqs[1], (f_peak, fp)
    assert 10.0 < f.std() < 1e4  # a real, bounded parametric excitation [N]


@pytest.mark.parametrize("dec", [2, 4])
def test_antialias_filter_meets_its_specification(dec):
    import scipy.signal as sg

    taps = antialias_filter(dec)
    assert taps.size % 2 == 1
    w, h = sg.freqz(taps, worN=8192, fs=1.0)
    passband = w <= 0.4 / dec
    stopband = w >= 0.5 / dec
    assert np.max(np.abs(np.abs(h[passband]) - 1)) < 1e-3  # 80 dB Kaiser: ripple ~1e-4
    assert 20 * np.log10(np.max(np.abs(h[stopband]))) < -75


@pytest.mark.parametrize("rail_model", ["fe", "timoshenko"])
def test_block_contact_rows_are_the_elements_shape_functions(rail_model):
    """The twin builds a block of steps' contact rows at once (``contact_steps``): every row is the
    element under the wheel (found independently from its travelled distance) and its shape functions
    (``freqsolver.rail.hermite_shape``; Timoshenko: ``timesim.assembly.shape_rows`` one wheel at a
    time) at the wheel's place in it, to round-off (1e-12: a few ulp of the ~1 weights); and a single
    time's rows (``contact``) are that block's row, bit for bit. Tolerance: the place in the element
    computed two ways agrees to ~1e-13 of an element (a few ulp of a distance along the ring in
    elements); 1e-12 of an element times the largest slope of a row family in it (12 / h^d for the
    d-th derivative's weights) bounds the rows' difference."""
    from freqsolver.rail import hermite_shape
    from timesim.assembly import interior_compliance, shape_rows

    s = load_system(overrides={"track.rail_model": rail_model})
    mm = MovingModel(s, IntegratorSettings(dt=2.5e-4), ring_bays=60, speed=250 / 3.6)
    m = mm.track
    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(0.0, 2.0, 40))  # ~1.5 laps of the 36 m ring: wraps and node crossings
    t[:2] = [0.0, m.h / mm.speed]  # the start and a wheel exactly one element further
    geo = mm.contact_steps(t)
    ne_tot, r0 = m.n_bays * m.ne, m.slices["rail"].start
    for i, ti in enumerate(t):
        for j in range(4):
            dist = (m.wheel_X[j] + mm.speed * ti - m.x_first) % (ne_tot * m.h)
            e = int(np.floor(dist / m.h + 1e-12)) % ne_tot
            x = min(max(dist / m.h - e, 0.0), 1.0)
            n0, n1 = e, (e + 1) % m.n_nodes
            assert geo[0][i, j].tolist() == [r0 + 2 * n0, r0 + 2 * n0 + 1, r0 + 2 * n1, r0 + 2 * n1 + 1]
            if rail_model == "fe":
                ref = [hermite_shape(x * m.h, m.h, d) for d in range(3)]
            else:
                ref = [r[:, 0] for r in shape_rows(m, np.array([x]))]
                assert abs(geo[4][i, j] - interior_compliance(m, np.array([x]))[0]) < 1e-12 * 1e-9
            for d in range(3):
                np.testing.assert_allclose(geo[1 + d][i, j], ref[d], rtol=0, atol=1e-12 * 12 * m.h ** -d)
    one = mm.contact(float(t[5]))
    for a, b in zip(one, geo):
        assert np.array_equal(a, b[5])
