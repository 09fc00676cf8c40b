"""The paper's qualitative conclusions (Xu et al. 2016, Sections 3.3, 4 and 5) as
quantitative assertions on band-integrated PSDs of the study cases.

Every study is solved once per module with the real solver: baseline system,
default grid (2000 log-spaced points, 0.2-100 Hz), 250 km/h unless the case sets
a speed. Channels: car body bounce, bogie 1 bounce, wheelset 1 acceleration,
wheel-rail force at wheel 1, rail/sleeper/ballast acceleration under wheel 1.

Our baseline track is not the paper's (docs: conventions.md, "Baseline track"):
its wheel-on-track (P2) resonance sits at about 42 Hz, and the paper's
frequency-band statements were read off its own curves. Claims that do not hold
for our model are marked ``xfail(strict=True)`` with the measured numbers and
the physical reason, never loosened until they pass.

How the paper's words are read (fixed before measuring):

- "increase" / "decrease": strictly monotonic over the cases in table order.
- "slightly decrease": strictly decreasing, by less than half from first to last case.
- "basically unchanged", "little effect", "change little": the band variance of
  every case within a factor ``UNCHANGED`` of every other (while the same
  parameter changes other bands by a factor 2-25).

The geometric-filter valleys of Section 3.3 / Conclusion (1) are checked in
``test_geometric_filter.py``.
"""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver.study import run_all

UNCHANGED = 1.20  # "basically unchanged": max/min of a band variance over the cases
SLIGHT = 0.5      # "slightly decrease": last/first stays above this

CAR, BOGIE, WHEEL = "carbody.bounce.acc", "bogie1.bounce.acc", "wheelset1.bounce.acc"
FORCE, RAIL, SLEEPER, BALLAST = "contact1.force", "rail1.acc", "sleeper1.acc", "ballast1.acc"
FULL = (0.2, 100.0)


@pytest.fixture(scope="module")
def runs():
    """Study name -> list of RandomResponse in case order (solved once for the module)."""
    return {name: [res for _, res in pairs] for name, pairs in run_all().items()}


def var(runs, study, name, band=FULL):
    """Band variance of a channel for every case of a study, shape (ncases,) [unit^2]."""
    return np.array([r.variance(name, band) for r in runs[study]])


def _fmt(x):
    return "[" + ", ".join(f"{v:.4g}" for v in x) + "]"


def assert_increasing(x, what):
    assert np.all(np.diff(x) > 0), f"{what}: not increasing over the cases: {_fmt(x)}"


def assert_decreasing(x, what):
    assert np.all(np.diff(x) < 0), f"{what}: not decreasing over the cases: {_fmt(x)}"


def assert_slightly_decreasing(x, what):
    assert_decreasing(x, what)
    assert x[-1] / x[0] > SLIGHT, f"{what}: fell by more than 'slightly': {_fmt(x)}"


def assert_unchanged(x, what):
    assert x.max() / x.min() <= UNCHANGED, f"{what}: varies by x{x.max() / x.min():.3f} over the cases: {_fmt(x)}"


def centroid(res, name, band=FULL):
    """Spectral centroid m1/m0 of a channel's PSD over a band [Hz]."""
    return res.moment(name, 1, band) / res.moment(name, 0, band)


# ---- Section 3.3 / Conclusion (1): where the energy is -------------------------------


def test_carbody_vibration_is_low_frequency(runs):
    # "The vertical vibration of the car body is mainly in the low-frequency band" (Conclusion 1).
    # Measured: 86 % of the car body acceleration variance lies below 5 Hz.
    res = runs["speed"][3]  # 250 km/h
    assert res.variance(CAR, (0.2, 5.0)) > 0.80 * res.variance(CAR)


def test_bogie_vibration_is_broad(runs):
    # "... while that of the bogie has a wide frequency distribution, being strong from several
    # Hertz to dozens of Hertz" (Conclusion 1). Measured: 2 % below 2 Hz, 36 % in 2-10 Hz, 62 % in 10-100 Hz.
    res = runs["speed"][3]
    total = res.variance(BOGIE)
    assert res.variance(BOGIE, (0.2, 2.0)) < 0.10 * total
    assert res.variance(BOGIE, (2.0, 10.0)) > 0.25 * total
    assert res.variance(BOGIE, (10.0, 100.0)) > 0.25 * total


@pytest.mark.parametrize("name", [FORCE, WHEEL, RAIL, SLEEPER, BALLAST])
def test_force_wheelset_track_vibrate_at_tens_of_hz(runs, name):
    # "The vertical vibrations of the wheel-rail force, wheelset, and track structure mainly occur at a
    # frequency of dozens of Hertz" (Conclusion 1); "weak in the low-frequency range" (Section 3.3).
    # Measured shares in 20-80 Hz: force 72 %, wheelset 75 %, rail 69 %, sleeper 92 %, ballast 72 %;
    # below 10 Hz: force 4.1 %, wheelset 1.8 %, track < 0.1 %.
    res = runs["speed"][3]
    total = res.variance(name)
    assert res.variance(name, (20.0, 80.0)) > 0.5 * total
    assert res.variance(name, (0.2, 10.0)) < 0.10 * total


# ---- Section 4.1 / Conclusion (2): speed ----------------------------------------------


@pytest.mark.parametrize("name", [CAR, BOGIE, WHEEL, FORCE, RAIL])
def test_vibration_increases_with_speed(runs, name):
    # "with an increase in vehicle speed, the vertical vibration of the vehicle-track coupled system
    # increases" (Section 4.1). Measured variance ratio 300/100 km/h: car body x6.7, bogie x17,
    # wheelset x25, force x23, rail x27.
    assert_increasing(var(runs, "speed", name), f"{name} variance vs speed 100..300 km/h")


def test_carbody_vibration_shifts_up_with_speed(runs):
    # "... and the vertical vibration of the car body and bogie obviously shifts to higher frequency"
    # (Section 4.1). Measured car body centroid: 2.52, 3.01, 3.40, 3.61, 4.04 Hz.
    c = np.array([centroid(r, CAR) for r in runs["speed"]])
    assert_increasing(c, "car body acceleration centroid vs speed")


@pytest.mark.xfail(strict=True, reason=(
    "measured bogie acceleration centroid 20.11, 21.06, 24.86, 22.58, 26.42 Hz at 100..300 km/h: "
    "dips at 250 km/h because the bogie's second bounce valley 3v/(2 lt) = 41.7 Hz then falls on the "
    "wheel-on-track resonance of our track (force peak 41.7 Hz), removing the bogie's high-frequency "
    "peak; see test_bogie_centroid_dip_is_the_geometric_filter"))
def test_bogie_vibration_shifts_up_with_speed(runs):
    # "... and the vertical vibration of the car body and bogie obviously shifts to higher frequency"
    # (Section 4.1), bogie part, read as a monotonic spectral centroid.
    c = np.array([centroid(r, BOGIE) for r in runs["speed"]])
    assert_increasing(c, "bogie acceleration centroid vs speed")


def test_bogie_centroid_dip_is_the_geometric_filter(runs, baseline):
    # What our model does instead of the strictly rising bogie centroid, and why: at 250 km/h the
    # bogie bounce valley at f = 3 v / (2 lt) (Section 3.3) sits on the contact-force peak, at
    # 200 km/h it does not; over the whole speed range the centroid still rises (x1.31 measured).
    lt = baseline.vehicle.lt
    r200, r250 = runs["speed"][2], runs["speed"][3]
    peak = lambda r: r.f[np.argmax(r.psd(FORCE))]
    valley = lambda r: 3 * r.speed / (2 * lt)
    assert abs(valley(r250) - peak(r250)) < 1.0
    assert abs(valley(r200) - peak(r200)) > 5.0
    c = [centroid(r, BOGIE) for r in runs["speed"]]
    assert c[-1] > 1.2 * c[0]


# ---- Section 4.2.1 / Conclusion (3): suspension stiffness (Table 2) -------------------


@pytest.mark.xfail(strict=True, reason=(
    "measured car body variance below 40 Hz 0.00528 -> 0.0223 (m/s^2)^2 (x4.2) and bogie 0.688 -> 1.49 "
    "(x2.2) from case 1 to 5: it increases. The paper contradicts this sentence itself in the next one "
    "and in Conclusion (3) ('increases the low-frequency vertical vibration of the vehicle system'); "
    "a stiffer suspension transmits more of the wheelset motion, so the increase is the physical result"))
@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_suspension_stiffness_lowers_vehicle_vibration_below_40hz(runs, name):
    # "with an increase in vehicle suspension stiffness, the vertical vibrations of the car body and
    # bogie at a frequency lower than 40 Hz decrease" (Section 4.2.1, literal reading).
    assert_decreasing(var(runs, "suspension_stiffness", name, (0.2, 40.0)), f"{name} < 40 Hz")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_suspension_stiffness_raises_low_frequency_vehicle_vibration(runs, name):
    # "Increasing the vehicle suspension stiffness thus increases the low-frequency vertical vibration
    # of the vehicle system" (Section 4.2.1; Conclusion 3). Measured below 40 Hz: car x4.2, bogie x2.2.
    assert_increasing(var(runs, "suspension_stiffness", name, (0.2, 40.0)), f"{name} < 40 Hz")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_suspension_stiffness_leaves_vehicle_above_40hz(runs, name):
    # "... and those higher than 40 Hz are basically unchanged" (Section 4.2.1).
    # Measured 40-100 Hz, case 5 / case 1: car body x1.15, bogie x1.12.
    assert_unchanged(var(runs, "suspension_stiffness", name, (40.0, 100.0)), f"{name} 40-100 Hz")


def test_suspension_stiffness_wheel_rail_force_bands(runs):
    # "The vertical vibration of the wheel-rail force increases at a frequency lower than 15 Hz,
    # slightly decreases within the range of 15-65 Hz, and is basically remained unchanged above
    # 65 Hz" (Section 4.2.1). Measured case 5 / case 1: x1.88, x0.82, x0.98.
    assert_increasing(var(runs, "suspension_stiffness", FORCE, (0.2, 15.0)), "force < 15 Hz")
    assert_slightly_decreasing(var(runs, "suspension_stiffness", FORCE, (15.0, 65.0)), "force 15-65 Hz")
    assert_unchanged(var(runs, "suspension_stiffness", FORCE, (65.0, 100.0)), "force > 65 Hz")


@pytest.mark.parametrize("name", [RAIL, SLEEPER, BALLAST])
def test_suspension_stiffness_little_change_in_track(runs, name):
    # "With an increase in vehicle suspension stiffness, ... the vertical vibration of the track
    # structure has little change" (Conclusion 3). Measured case 5 / case 1: rail, sleeper x0.92, ballast x0.95.
    assert_unchanged(var(runs, "suspension_stiffness", name), name)


# ---- Section 4.2.2 / Conclusion (3): suspension damping (Table 3) ---------------------


def test_suspension_damping_car_body_bands(runs):
    # "with an increase in vehicle suspension damping, the vertical vibration of the car body decreases
    # at a frequency lower than 1 Hz and increases above 1 Hz" (Section 4.2.2). Measured x0.43, x6.2.
    assert_decreasing(var(runs, "suspension_damping", CAR, (0.2, 1.0)), "car body < 1 Hz")
    assert_increasing(var(runs, "suspension_damping", CAR, (1.0, 100.0)), "car body > 1 Hz")


def test_suspension_damping_bogie_bands(runs):
    # "The vertical vibration of the bogie decreases at a frequency lower than 10 Hz and increases
    # above 10 Hz" (Section 4.2.2). Measured x0.34, x12.7.
    assert_decreasing(var(runs, "suspension_damping", BOGIE, (0.2, 10.0)), "bogie < 10 Hz")
    assert_increasing(var(runs, "suspension_damping", BOGIE, (10.0, 100.0)), "bogie > 10 Hz")


@pytest.mark.xfail(strict=True, reason=(
    "measured force variance below 50 Hz 2.509e7, 2.344e7, 2.472e7, 2.627e7, 2.806e7 N^2 for cases 1-5: "
    "falls 6.6 % from case 1 to 2, then rises (x1.12 overall). The fall is in 10-50 Hz (2.381e7 -> 2.211e7): "
    "our track's wheel-on-track resonance is at 42 Hz, below 50 Hz, and more primary damping lowers its "
    "peak (2.47e6 -> 1.65e6 N^2/Hz); on the paper's track that resonance lies in 50-80 Hz, where the "
    "paper reports the decrease (test_suspension_damping_lowers_force_and_rail_50_80hz holds)"))
def test_suspension_damping_raises_force_below_50hz(runs):
    # "The vertical vibration of the wheel-rail force increases at a frequency lower than 50 Hz"
    # (Section 4.2.2).
    assert_increasing(var(runs, "suspension_damping", FORCE, (0.2, 50.0)), "force < 50 Hz")


def test_suspension_damping_lowers_force_and_rail_50_80hz(runs):
    # "... appreciably decreases within the range of 50-80 Hz, and slightly decreases above 80 Hz.
    # The vertical vibration of the rail decreases within the range of 50-80 Hz" (Section 4.2.2).
    # Measured case 5 / case 1: force 50-80 Hz x0.89, force > 80 Hz x0.76, rail 50-80 Hz x0.89.
    assert_decreasing(var(runs, "suspension_damping", FORCE, (50.0, 80.0)), "force 50-80 Hz")
    assert_slightly_decreasing(var(runs, "suspension_damping", FORCE, (80.0, 100.0)), "force > 80 Hz")
    assert_decreasing(var(runs, "suspension_damping", RAIL, (50.0, 80.0)), "rail 50-80 Hz")


# ---- Section 4.3.1 / Conclusion (4): track stiffness (Table 4) ------------------------


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_stiffness_vehicle_below_50hz(runs, name):
    # "with an increase in track stiffness, the vertical vibrations of the car body and bogie are
    # basically unchanged at a frequency lower than 15 Hz, slightly decrease within the range of
    # 15-50 Hz" (Section 4.3.1). Measured case 4 / case 1: < 15 Hz x0.99 (both); 15-50 Hz car x0.78, bogie x0.72.
    assert_unchanged(var(runs, "track_stiffness", name, (0.2, 15.0)), f"{name} < 15 Hz")
    assert_slightly_decreasing(var(runs, "track_stiffness", name, (15.0, 50.0)), f"{name} 15-50 Hz")


_GEOM_FILTER_70HZ = (
    "the wheel-rail force peak moves 45.8, 58.6, 63.7, 68.0 Hz with track stiffness, i.e. onto the bogie's "
    "third bounce valley 5 v/(2 lt) = 69.4 Hz at 250 km/h; there the geometric filter cuts what the bogie "
    "(and through it the car body) receives (bogie PSD at the force peak 7.9e-3, 4.9e-2, 2.6e-2, 2.0e-3 "
    "(m/s^2)^2/Hz), although the force power above 50 Hz itself rises x8 (8.95e6 -> 7.12e7 N^2)")


@pytest.mark.xfail(strict=True, reason="measured 50-100 Hz variance, car body 2.00e-5, 5.70e-5, 4.79e-5, 3.72e-5 "
                   "(m/s^2)^2, bogie 0.171, 0.534, 0.488, 0.422 (m/s^2)^2: up from case 1 to 2, then down; "
                   + _GEOM_FILTER_70HZ)
@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_stiffness_raises_vehicle_above_50hz(runs, name):
    # "... and increase above 50 Hz" (Section 4.3.1).
    assert_increasing(var(runs, "track_stiffness", name, (50.0, 100.0)), f"{name} > 50 Hz")


def test_track_stiffness_little_effect_on_car_body(runs):
    # "track stiffness has little effect on the vertical vibration of the car body" (Section 4.3.1;
    # Conclusion 4). Measured case 4 / case 1: x0.99.
    assert_unchanged(var(runs, "track_stiffness", CAR), "car body")


@pytest.mark.parametrize("name", [FORCE, RAIL, SLEEPER, BALLAST])
def test_track_stiffness_raises_force_and_track_vibration(runs, name):
    # "The vertical vibrations of the rail and wheel-rail force increase with an increase in track
    # stiffness" (Section 4.3.1); "the vibrations of the bogie, wheel-rail force, and track structure
    # increase with an increase in track stiffness" (Conclusion 4), force and track part.
    # Measured case 4 / case 1: force x2.6, rail x2.4, sleeper x2.4, ballast x1.5.
    assert_increasing(var(runs, "track_stiffness", name), name)


@pytest.mark.xfail(strict=True, reason="measured bogie variance 1.087, 1.368, 1.275, 1.185 (m/s^2)^2: up from case 1 "
                   "to 2, then down; the rise comes from above 50 Hz (0.171 -> 0.534 there), where " + _GEOM_FILTER_70HZ)
def test_track_stiffness_raises_bogie_vibration(runs):
    # "the vertical vibrations of the bogie, wheel-rail force, and track structure increase with an
    # increase in track stiffness" (Section 4.3.1; Conclusion 4), bogie part.
    assert_increasing(var(runs, "track_stiffness", BOGIE), "bogie")


# ---- Section 4.3.2 / Conclusion (4): track damping (Table 5) --------------------------


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_damping_vehicle_unchanged_below_35hz(runs, name):
    # "with an increase in track damping, the vertical vibrations of the car body and bogie are
    # basically unchanged at a frequency lower than 35 Hz" (Section 4.3.2). Measured x1.00, x0.95.
    assert_unchanged(var(runs, "track_damping", name, (0.2, 35.0)), f"{name} < 35 Hz")


@pytest.mark.parametrize("name", [
    CAR,
    pytest.param(BOGIE, marks=pytest.mark.xfail(strict=True, reason=(
        "measured bogie 35-70 Hz variance 0.0886, 0.0894, 0.0962, 0.1032 (m/s^2)^2: rises x1.17. At 250 km/h "
        "our force peak (42 Hz) sits on the bogie bounce valley 3v/(2 lt) = 41.7 Hz, so the bogie sees only "
        "the resonance's flanks, which track damping widens. Off that coincidence the claim holds: at 200 "
        "and 300 km/h the same band falls x0.52 and x0.56 (0.204 -> 0.106, 0.590 -> 0.331)"))),
])
def test_track_damping_vehicle_slightly_lower_35_70hz(runs, name):
    # "... slightly decrease within the range of 35-70 Hz" (Section 4.3.2). Measured car body x0.91.
    assert_slightly_decreasing(var(runs, "track_damping", name, (35.0, 70.0)), f"{name} 35-70 Hz")


@pytest.mark.xfail(strict=True, reason=(
    "measured 70-100 Hz variance, car body 3.00e-6, 1.96e-6, 1.55e-6, 1.37e-6 (m/s^2)^2 (x0.46), bogie "
    "0.0622, 0.0402, 0.0317, 0.0279 (m/s^2)^2 (x0.45): they decrease (also at 200 and 300 km/h). Our "
    "track has a second resonance at 80-95 Hz (Fig. 4c/d: force peak 85 Hz, rail 90 Hz) that track "
    "damping suppresses (force above 70 Hz x0.46), and the vehicle above 70 Hz is driven by it"))
@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_damping_vehicle_slightly_higher_above_70hz(runs, name):
    # "... and slightly increase above 70 Hz" (Section 4.3.2).
    assert_increasing(var(runs, "track_damping", name, (70.0, 100.0)), f"{name} > 70 Hz")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_damping_little_effect_on_vehicle(runs, name):
    # "an increase in track damping ... has little effect on the vertical vibrations of the car body
    # and bogie" (Section 4.3.2; Conclusion 4). Measured case 4 / case 1: x1.00, x0.94.
    assert_unchanged(var(runs, "track_damping", name), name)


@pytest.mark.parametrize("name", [FORCE, RAIL])
def test_track_damping_lowers_force_and_rail_40_70hz(runs, name):
    # "The vertical vibrations of the wheel-rail force and rail decrease within the range of 40-70 Hz"
    # (Section 4.3.2). Measured case 4 / case 1: force x0.67, rail x0.49.
    assert_decreasing(var(runs, "track_damping", name, (40.0, 70.0)), f"{name} 40-70 Hz")


@pytest.mark.xfail(strict=True, reason=(
    "measured case 4 / case 1 below 40 Hz: force x0.79, rail x0.49; above 70 Hz: force x0.46, rail x0.63. "
    "Our wheel-on-track resonance is at 40-42 Hz, at the lower edge of the paper's 40-70 Hz band, so "
    "its damped flank lies below 40 Hz; and our track's second resonance at 80-95 Hz is damped too. The "
    "paper's track (not available to us) evidently had its resonance inside 40-70 Hz"))
@pytest.mark.parametrize("name", [FORCE, RAIL])
def test_track_damping_changes_little_outside_40_70hz(runs, name):
    # "... and change little at other frequencies" (Section 4.3.2).
    for band in ((0.2, 40.0), (70.0, 100.0)):
        assert_unchanged(var(runs, "track_damping", name, band), f"{name} {band} Hz")


@pytest.mark.parametrize("name", [FORCE, RAIL, SLEEPER, BALLAST])
def test_track_damping_reduces_force_and_track_vibration(runs, name):
    # "an increase in track damping effectively reduces the vertical vibration of the wheel-rail force
    # and track structure" (Section 4.3.2; Conclusion 4). Measured case 4 / case 1: force x0.67,
    # rail x0.54, sleeper x0.45, ballast x0.31.
    assert_decreasing(var(runs, "track_damping", name), name)
