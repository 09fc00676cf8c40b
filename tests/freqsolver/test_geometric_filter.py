"""Geometric filtering by the wheel spacings (paper Section 3.3).

Car body bounce vanishes where the two bogie inputs cancel, f = (2i-1) v/(2 lc);
car body pitch at f = j v/lc; bogie bounce at (2i-1) v/(2 lt); bogie pitch at
j v/lt. The valleys are the zeros of the input combination, so the PSD minima
sit at these frequencies up to the small asymmetry of the wheels' positions in
their bays (measured: < 0.04 %). The issue's acceptance figure is 0.5 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver import solve
from freqsolver.spectral import valley_frequencies

VALLEY_RTOL = 5e-3


def _valleys(lc, lt, v):
    vf = valley_frequencies
    return {
        "carbody.bounce.acc": vf(lc, v, "bounce", count=3),
        "carbody.pitch.acc": vf(lc, v, "pitch", count=3),
        "bogie1.bounce.acc": vf(lt, v, "bounce", count=2),
        "bogie1.pitch.acc": vf(lt, v, "pitch", count=2),
        "bogie2.bounce.acc": vf(lt, v, "bounce", count=2),
        "bogie2.pitch.acc": vf(lt, v, "pitch", count=2),
    }


@pytest.mark.parametrize("speed_kmh", [100.0, 250.0, 300.0])
def test_valleys_at_predicted_frequencies(baseline, speed_kmh):
    v = speed_kmh / 3.6
    veh = baseline.vehicle
    checked = 0
    for name, freqs in _valleys(veh.lc, veh.lt, v).items():
        for fp in freqs:
            if fp > 90.0:
                continue
            f = np.linspace(0.9 * fp, 1.1 * fp, 801)  # grid step 0.025 % of fp
            p = solve(baseline, speed_kmh=speed_kmh, f=f).psd(name)
            i = int(np.argmin(p))
            assert 0 < i < f.size - 1, f"{name}: no interior minimum near {fp:.3f} Hz"
            assert abs(f[i] - fp) <= VALLEY_RTOL * fp, f"{name}: valley at {f[i]:.4f} Hz, predicted {fp:.4f} Hz"
            # a real valley, not a shoulder: orders of magnitude below its surroundings
            assert p[i] < 1e-3 * np.median(p), (name, fp, p[i] / np.median(p))
            checked += 1
    assert checked >= 14


def test_rear_bogie_lags_front_bogie(baseline):
    """Wheel j sees r(t - x_j/v): at low frequency the rear bogie follows the front
    one delayed by lc/v. A reversed sign convention would make it lead."""
    v = 250 / 3.6
    f = np.array([0.02, 0.05])
    res = solve(baseline, speed_kmh=250, f=f)
    ratio = res.transfer("bogie2.bounce") / res.transfer("bogie1.bounce")
    expected = np.exp(-1j * 2 * np.pi * f * baseline.vehicle.lc / v)
    assert np.all(np.abs(ratio - expected) < 1e-3), (ratio, expected)


def test_valley_closed_form_on_the_baseline_spacings():
    # data/vehicle_xu2016.toml: lt = 2.5 m (wheelbase), lc = 17.5 m (bogie pivots). At 250 km/h,
    # v = 69.444 m/s; pitch valleys f_j = j v / L, bounce valleys f_i = (2i - 1) v / (2 L):
    # v / lt = 27.7778 Hz, v / lc = 3.96825 Hz (computed by hand from the closed form).
    import tomllib
    from pathlib import Path

    import freqsolver

    geo = tomllib.loads((Path(freqsolver.__file__).parent.parent / "data" / "vehicle_xu2016.toml")
                        .read_text(encoding="utf-8"))
    lc, lt = geo["geometry"]["lc"], geo["geometry"]["lt"]
    assert (lc, lt) == (17.5, 2.5)
    v = 250 / 3.6
    assert valley_frequencies(lt, v, "pitch", count=1)[0] == pytest.approx(27.7778, rel=2e-6)
    assert valley_frequencies(lc, v, "pitch", count=1)[0] == pytest.approx(3.96825, rel=2e-6)
    np.testing.assert_allclose(valley_frequencies(lt, v, "bounce", count=3), [13.8889, 41.6667, 69.4444], rtol=5e-6)
    # up to f_max inclusive: 27.78, 55.56, 83.33 Hz below 90 Hz, none below 27 Hz
    np.testing.assert_allclose(valley_frequencies(lt, v, "pitch", f_max=90.0), [27.7778, 55.5556, 83.3333], rtol=5e-6)
    assert valley_frequencies(lt, v, "pitch", f_max=27.0).size == 0


@pytest.mark.parametrize("kw,field", [({"spacing": 0.0}, "spacing"), ({"speed": -1.0}, "speed"),
                                      ({"motion": "roll"}, "motion"), ({"count": None, "f_max": None}, "count")])
def test_valley_bad_input_names_the_field(kw, field):
    from freqsolver.errors import ModelInputError

    args = {"spacing": 2.5, "speed": 69.4, "motion": "pitch", "count": 2} | kw
    with pytest.raises(ModelInputError) as e:
        valley_frequencies(args.pop("spacing"), args.pop("speed"), args.pop("motion"), **args)
    assert e.value.field == field
