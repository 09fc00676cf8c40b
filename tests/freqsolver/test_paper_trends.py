"""The paper's qualitative conclusions (Xu et al. 2016, Sections 3.3, 4 and 5) as
quantitative claims on band-integrated PSDs of the study cases.

The claims are read and evaluated in one place, :mod:`verify.paper` (the
readings of "increase", "slightly decrease", "basically unchanged" and the
bands are documented there; ``UNCHANGED`` = 1.20, ``SLIGHT`` = 0.5); these
tests pin, per statement of the paper, the outcome our model is expected to
give. Every study is solved once per module with the real solver: baseline
system, default grid (2000 log-spaced points, 0.2-100 Hz), 250 km/h unless the
case sets a speed.

Our baseline track is not the paper's (docs: conventions.md, "Baseline track"):
its wheel-on-track (P2) resonance sits at about 42 Hz, and the paper's
frequency-band statements were read off its own curves. Claims that do not hold
for our model are pinned as departures (``departs``: the claim must evaluate
to False and carry the measured numbers and the physical reason in its
``note``), never loosened until they pass; if one starts to hold, its test
fails and the note has to be revisited.

The geometric-filter valleys of Section 3.3 / Conclusion (1) are checked on
fine local grids in ``test_geometric_filter.py``; ``verify.paper`` checks them
on the study grid too (``geometric_filter.*``).
"""

from __future__ import annotations

import pytest

from verify.paper import SLIGHT, UNCHANGED, claim_index, evaluate_claims

CAR, BOGIE, WHEEL = "carbody", "bogie", "wheelset"
FORCE, RAIL, SLEEPER, BALLAST = "force", "rail", "sleeper", "ballast"


@pytest.fixture(scope="module")
def claims():
    """Claim id -> Claim, evaluated once for the module on a fresh ``run_all()``."""
    return claim_index(evaluate_claims())


def holds(claims, cid):
    """The claim is expected to hold for our model, and does."""
    c = claims[cid]
    assert c.expected, f"{cid}: verify.paper no longer expects this claim to hold (note: {c.note!r})"
    assert c.holds, f"{cid} does not hold: {c.metric}: measured {c.value}"


def departs(claims, cid):
    """A documented departure: the claim is expected not to hold for our model, and does not."""
    c = claims[cid]
    assert not c.expected, f"{cid}: verify.paper now expects this claim to hold"
    assert len(c.note) > 80, f"{cid}: a departure needs its measured numbers and reason in the note"
    assert c.holds is False, (f"{cid}: documented departure now holds ({c.metric}: measured {c.value}); "
                              f"revisit its note: {c.note}")


def test_readings_are_the_documented_ones():
    # The tolerances the readings were fixed with (before measuring).
    assert (UNCHANGED, SLIGHT) == (1.20, 0.5)


# ---- Section 3.3 / Conclusion (1): where the energy is -------------------------------


def test_carbody_vibration_is_low_frequency(claims):
    # "The vertical vibration of the car body is mainly in the low-frequency band" (Conclusion 1).
    # > 80 % of the variance below 5 Hz at 250 km/h. Measured: 86 %.
    holds(claims, "distribution.carbody_low_frequency")


def test_bogie_vibration_is_broad(claims):
    # "... while that of the bogie has a wide frequency distribution, being strong from several
    # Hertz to dozens of Hertz" (Conclusion 1). < 10 % below 2 Hz, > 25 % in 2-10 Hz and in 10-100 Hz.
    # Measured: 2 % below 2 Hz, 36 % in 2-10 Hz, 62 % in 10-100 Hz.
    holds(claims, "distribution.bogie_broad")


@pytest.mark.parametrize("name", [FORCE, WHEEL, RAIL, SLEEPER, BALLAST])
def test_force_wheelset_track_vibrate_at_tens_of_hz(claims, name):
    # "The vertical vibrations of the wheel-rail force, wheelset, and track structure mainly occur at a
    # frequency of dozens of Hertz" (Conclusion 1); "weak in the low-frequency range" (Section 3.3).
    # > 50 % in 20-80 Hz, < 10 % below 10 Hz. Measured shares in 20-80 Hz: force 72 %, wheelset 75 %,
    # rail 69 %, sleeper 92 %, ballast 72 %; below 10 Hz: force 4.1 %, wheelset 1.8 %, track < 0.1 %.
    holds(claims, f"distribution.tens_of_hz.{name}")


@pytest.mark.parametrize("key", ["carbody_bounce", "carbody_pitch", "bogie_bounce", "bogie_pitch"])
def test_geometric_filter_valleys_on_the_study_grid(claims, key):
    # "Mutual interference between four wheelsets causes the phenomenon of the geometrical filter,
    # resulting in numerous alternating peaks and valleys" (Conclusion 1), at every speed of Fig. 5.
    holds(claims, f"geometric_filter.{key}")


# ---- Section 4.1 / Conclusion (2): speed ----------------------------------------------


@pytest.mark.parametrize("name", [CAR, BOGIE, WHEEL, FORCE, RAIL, SLEEPER, BALLAST])
def test_vibration_increases_with_speed(claims, name):
    # "with an increase in vehicle speed, the vertical vibration of the vehicle-track coupled system
    # increases" (Section 4.1). Measured variance ratio 300/100 km/h: car body x6.7, bogie x17,
    # wheelset x25, force x23, rail x27, sleeper x26, ballast x26.
    holds(claims, f"speed.vibration_increases.{name}")


def test_carbody_vibration_shifts_up_with_speed(claims):
    # "... and the vertical vibration of the car body and bogie obviously shifts to higher frequency"
    # (Section 4.1). Measured car body centroid: 2.52, 3.01, 3.40, 3.61, 4.04 Hz.
    holds(claims, "speed.carbody_shifts_up")


def test_bogie_vibration_shifts_up_with_speed_departs(claims):
    # Bogie part, read as a monotonic spectral centroid. Departure: the centroid dips at 250 km/h,
    # where the bogie's second bounce valley 3v/(2 lt) falls on our track's wheel-on-track resonance.
    departs(claims, "speed.bogie_shifts_up")


def test_bogie_centroid_dip_is_the_geometric_filter(claims):
    # What our model does instead of the strictly rising bogie centroid, and why: at 250 km/h the
    # bogie bounce valley at f = 3 v / (2 lt) (Section 3.3) sits within 1 Hz of the contact-force
    # peak, at 200 km/h more than 5 Hz from it; over the whole speed range the centroid still rises
    # (> x1.2; x1.31 measured).
    holds(claims, "speed.bogie_centroid_dip_is_geometric_filter")


# ---- Section 4.2.1 / Conclusion (3): suspension stiffness (Table 2) -------------------


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_suspension_stiffness_lowers_vehicle_vibration_below_40hz_departs(claims, name):
    # "with an increase in vehicle suspension stiffness, the vertical vibrations of the car body and
    # bogie at a frequency lower than 40 Hz decrease" (Section 4.2.1, literal reading). Departure: they
    # increase, as the paper's own next sentence and Conclusion (3) say.
    departs(claims, f"suspension_stiffness.vehicle_below_40hz_decrease.{name}")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_suspension_stiffness_raises_low_frequency_vehicle_vibration(claims, name):
    # "Increasing the vehicle suspension stiffness thus increases the low-frequency vertical vibration
    # of the vehicle system" (Section 4.2.1; Conclusion 3). Measured below 40 Hz: car x4.2, bogie x2.2.
    holds(claims, f"suspension_stiffness.vehicle_low_freq_increase.{name}")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_suspension_stiffness_leaves_vehicle_above_40hz(claims, name):
    # "... and those higher than 40 Hz are basically unchanged" (Section 4.2.1).
    # Measured 40-100 Hz, max/min: car body x1.15, bogie x1.12.
    holds(claims, f"suspension_stiffness.vehicle_above_40hz_unchanged.{name}")


def test_suspension_stiffness_wheel_rail_force_bands(claims):
    # "The vertical vibration of the wheel-rail force increases at a frequency lower than 15 Hz,
    # slightly decreases within the range of 15-65 Hz, and is basically remained unchanged above
    # 65 Hz" (Section 4.2.1). Measured case 5 / case 1: x1.88, x0.82, x0.98.
    holds(claims, "suspension_stiffness.force_below_15hz_increase")
    holds(claims, "suspension_stiffness.force_15_65hz_slight_decrease")
    holds(claims, "suspension_stiffness.force_above_65hz_unchanged")


@pytest.mark.parametrize("name", [RAIL, SLEEPER, BALLAST])
def test_suspension_stiffness_little_change_in_track(claims, name):
    # "With an increase in vehicle suspension stiffness, ... the vertical vibration of the track
    # structure has little change" (Conclusion 3). Measured max/min: rail, sleeper x1.09, ballast x1.05.
    holds(claims, f"suspension_stiffness.track_little_change.{name}")


# ---- Section 4.2.2 / Conclusion (3): suspension damping (Table 3) ---------------------


def test_suspension_damping_car_body_bands(claims):
    # "with an increase in vehicle suspension damping, the vertical vibration of the car body decreases
    # at a frequency lower than 1 Hz and increases above 1 Hz" (Section 4.2.2). Measured x0.43, x6.2.
    holds(claims, "suspension_damping.carbody_below_1hz_decrease")
    holds(claims, "suspension_damping.carbody_above_1hz_increase")


def test_suspension_damping_bogie_bands(claims):
    # "The vertical vibration of the bogie decreases at a frequency lower than 10 Hz and increases
    # above 10 Hz" (Section 4.2.2). Measured x0.34, x12.7.
    holds(claims, "suspension_damping.bogie_below_10hz_decrease")
    holds(claims, "suspension_damping.bogie_above_10hz_increase")


def test_suspension_damping_raises_force_below_50hz_departs(claims):
    # "The vertical vibration of the wheel-rail force increases at a frequency lower than 50 Hz"
    # (Section 4.2.2). Departure: our wheel-on-track resonance (42 Hz) is below 50 Hz and damped.
    departs(claims, "suspension_damping.force_below_50hz_increase")


def test_suspension_damping_lowers_force_and_rail_50_80hz(claims):
    # "... appreciably decreases within the range of 50-80 Hz, and slightly decreases above 80 Hz.
    # The vertical vibration of the rail decreases within the range of 50-80 Hz" (Section 4.2.2).
    # Measured case 5 / case 1: force 50-80 Hz x0.89, force > 80 Hz x0.76, rail 50-80 Hz x0.89.
    holds(claims, "suspension_damping.force_50_80hz_decrease")
    holds(claims, "suspension_damping.force_above_80hz_slight_decrease")
    holds(claims, "suspension_damping.track_50_80hz_decrease.rail")


@pytest.mark.parametrize("name", [SLEEPER, BALLAST])
def test_suspension_damping_lowers_track_structure_50_80hz(claims, name):
    # "An increase in vehicle suspension damping can effectively reduce ... the vibrations of the
    # wheel-rail vertical force and track structure within the frequency range of 50-80 Hz"
    # (Conclusion 3), the rest of the track structure. Measured case 5 / case 1: x0.90 both.
    holds(claims, f"suspension_damping.track_50_80hz_decrease.{name}")


# ---- Section 4.3.1 / Conclusion (4): track stiffness (Table 4) ------------------------


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_stiffness_vehicle_below_50hz(claims, name):
    # "with an increase in track stiffness, the vertical vibrations of the car body and bogie are
    # basically unchanged at a frequency lower than 15 Hz, slightly decrease within the range of
    # 15-50 Hz" (Section 4.3.1). Measured case 4 / case 1: < 15 Hz x0.99 (both); 15-50 Hz car x0.78, bogie x0.72.
    holds(claims, f"track_stiffness.vehicle_below_15hz_unchanged.{name}")
    holds(claims, f"track_stiffness.vehicle_15_50hz_slight_decrease.{name}")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_stiffness_raises_vehicle_above_50hz_departs(claims, name):
    # "... and increase above 50 Hz" (Section 4.3.1). Departure: up from case 1 to 2, then down, as
    # the force peak moves onto the bogie's third bounce valley 5 v/(2 lt) = 69.4 Hz.
    departs(claims, f"track_stiffness.vehicle_above_50hz_increase.{name}")


def test_track_stiffness_little_effect_on_car_body(claims):
    # "track stiffness has little effect on the vertical vibration of the car body" (Section 4.3.1;
    # Conclusion 4). Measured case 4 / case 1: x0.99.
    holds(claims, "track_stiffness.carbody_little_effect")


@pytest.mark.parametrize("name", [FORCE, RAIL, SLEEPER, BALLAST])
def test_track_stiffness_raises_force_and_track_vibration(claims, name):
    # "The vertical vibrations of the rail and wheel-rail force increase with an increase in track
    # stiffness" (Section 4.3.1); "the vibrations of the bogie, wheel-rail force, and track structure
    # increase with an increase in track stiffness" (Conclusion 4), force and track part.
    # Measured case 4 / case 1: force x2.6, rail x2.4, sleeper x2.4, ballast x1.5.
    holds(claims, f"track_stiffness.increases.{name}")


def test_track_stiffness_raises_bogie_vibration_departs(claims):
    # "the vertical vibrations of the bogie, wheel-rail force, and track structure increase with an
    # increase in track stiffness" (Section 4.3.1; Conclusion 4), bogie part. Departure: up from case
    # 1 to 2, then down (the same geometric filter at 69.4 Hz).
    departs(claims, "track_stiffness.bogie_increases")


# ---- Section 4.3.2 / Conclusion (4): track damping (Table 5) --------------------------


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_damping_vehicle_unchanged_below_35hz(claims, name):
    # "with an increase in track damping, the vertical vibrations of the car body and bogie are
    # basically unchanged at a frequency lower than 35 Hz" (Section 4.3.2). Measured x1.00, x0.95.
    holds(claims, f"track_damping.vehicle_below_35hz_unchanged.{name}")


def test_track_damping_car_body_slightly_lower_35_70hz(claims):
    # "... slightly decrease within the range of 35-70 Hz" (Section 4.3.2). Measured car body x0.91.
    holds(claims, "track_damping.vehicle_35_70hz_slight_decrease.carbody")


def test_track_damping_bogie_slightly_lower_35_70hz_departs(claims):
    # The same, bogie part. Departure: rises x1.17 at 250 km/h, where our force peak (42 Hz) sits on
    # the bogie bounce valley 3v/(2 lt) = 41.7 Hz; at 200 and 300 km/h the band falls.
    departs(claims, "track_damping.vehicle_35_70hz_slight_decrease.bogie")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_damping_vehicle_slightly_higher_above_70hz_departs(claims, name):
    # "... and slightly increase above 70 Hz" (Section 4.3.2). Departure: they decrease (x0.46, x0.45),
    # driven by our track's second resonance at 80-95 Hz, which track damping suppresses.
    departs(claims, f"track_damping.vehicle_above_70hz_slight_increase.{name}")


@pytest.mark.parametrize("name", [CAR, BOGIE])
def test_track_damping_little_effect_on_vehicle(claims, name):
    # "an increase in track damping ... has little effect on the vertical vibrations of the car body
    # and bogie" (Section 4.3.2; Conclusion 4). Measured case 4 / case 1: x1.00, x0.94.
    holds(claims, f"track_damping.vehicle_little_effect.{name}")


@pytest.mark.parametrize("name", [FORCE, RAIL])
def test_track_damping_lowers_force_and_rail_40_70hz(claims, name):
    # "The vertical vibrations of the wheel-rail force and rail decrease within the range of 40-70 Hz"
    # (Section 4.3.2). Measured case 4 / case 1: force x0.67, rail x0.49.
    holds(claims, f"track_damping.force_rail_40_70hz_decrease.{name}")


@pytest.mark.parametrize("name", [FORCE, RAIL])
@pytest.mark.parametrize("band", ["below_40hz", "above_70hz"])
def test_track_damping_changes_little_outside_40_70hz_departs(claims, name, band):
    # "... and change little at other frequencies" (Section 4.3.2). Departure: case 4 / case 1 below
    # 40 Hz force x0.79, rail x0.49; above 70 Hz force x0.46, rail x0.63 (our resonances sit at the
    # band's lower edge and at 80-95 Hz).
    departs(claims, f"track_damping.outside_40_70hz_little_change.{name}.{band}")


@pytest.mark.parametrize("name", [FORCE, RAIL, SLEEPER, BALLAST])
def test_track_damping_reduces_force_and_track_vibration(claims, name):
    # "an increase in track damping effectively reduces the vertical vibration of the wheel-rail force
    # and track structure" (Section 4.3.2; Conclusion 4). Measured case 4 / case 1: force x0.67,
    # rail x0.54, sleeper x0.45, ballast x0.31.
    holds(claims, f"track_damping.reduces.{name}")
