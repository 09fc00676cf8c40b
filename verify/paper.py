"""The paper's conclusions as quantitative claims, and its Figs 4-9 (``verify paper``).

Xu et al. (2016), *Distribution characteristics and influencing factors of the
frequency-domain response of a vehicle-track coupled system*, Sections 3.3, 4
and 5. Every conclusion of Sections 4 and 5 (speed, suspension stiffness,
suspension damping, track stiffness, track damping, the energy distribution
per component and the geometric-filter valleys of Conclusion (1)) is turned
into one or more :class:`Claim` objects evaluated on the frequency solver's
study runs (:func:`freqsolver.study.run_all`: baseline system, 250 km/h unless
a case sets the speed). This module is the one place those claims are read
and evaluated: ``tests/freqsolver/test_paper_trends.py``,
``tests/verify/test_paper.py`` and the ``verify paper`` command all use it.

How the paper's words are read (fixed before measuring, in the paper-trend
tests this module replaces):

- "increase" / "decrease": strictly monotonic over the cases in table order.
- "slightly decrease": strictly decreasing, by less than half from the first
  to the last case (last/first > :data:`SLIGHT`).
- "basically unchanged", "little effect", "change little": the band variance
  of every case within a factor :data:`UNCHANGED` of every other (while the
  same parameter changes other bands by a factor 2-25).
- "shifts to higher frequency": the spectral centroid m1/m0 over 0.2-100 Hz
  rises strictly.
- Band statements use band-integrated one-sided PSDs (variances) of: car body
  bounce, bogie 1 bounce, wheelset 1 acceleration, wheel-rail force at wheel
  1, rail/sleeper/ballast acceleration under wheel 1.

Our baseline track is not the paper's (docs/conventions.md, "Baseline track"):
its wheel-on-track (P2) resonance sits at about 42 Hz and the paper's band
limits were read off its own curves. The claims that do not hold for our model
have ``expected=False`` and a ``note`` with the measured numbers and the
physical reason; they are never loosened until they pass.

No printing here; matplotlib is imported (through :mod:`freqsolver.plotting`)
only inside :func:`write_paper`.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import asdict, dataclass, fields
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from freqsolver.spectral import valley_frequencies
from freqsolver.channels import unit
from freqsolver.study import STUDY_ORDER

__all__ = [
    "Claim", "evaluate_claims", "write_paper", "claims_table_text", "claim_index", "compare_frames",
    "changes_table_text", "CHANGE_COLUMNS",
    "UNCHANGED", "SLIGHT", "REFERENCE_SPEED_KMH", "CSV_COLUMNS",
]

UNCHANGED = 1.20  #: "basically unchanged": max/min of a band variance over the cases
SLIGHT = 0.5      #: "slightly decrease": last/first stays above this
REFERENCE_SPEED_KMH = 250.0  #: speed of the paper's Fig. 4 and of the Section 3.3 statements [km/h]
FULL = (0.2, 100.0)  #: the paper's analysed range [Hz]

#: Geometric-filter valleys: the predicted frequency must lie within this
#: relative distance (the issue's acceptance figure, 0.5 %) or one grid step of
#: the PSD minimum in +-10 % around it, and the minimum must be at least this
#: far below the median PSD of that window (two decades; a sampled grid misses
#: the exact zero by up to half a step: the default grid gives <= 1.7e-3).
VALLEY_RTOL = 5e-3
VALLEY_DEPTH = 1e-2
VALLEY_FMAX = 90.0  #: valleys above this [Hz] are not checked (too near the grid's end)

#: Start method of the figure-drawing processes (see :func:`write_paper`): ``fork``
#: needs no ``if __name__ == "__main__"`` guard in the caller's script and no
#: re-import of matplotlib; where it is unavailable the figures are drawn serially.
_START_METHOD = "fork"

#: Columns of ``claims.csv``, in order (the fields of :class:`Claim`).
CSV_COLUMNS = ("id", "section", "claim", "metric", "value", "holds", "expected", "note")

CAR, BOGIE, WHEEL = "carbody.bounce.acc", "bogie1.bounce.acc", "wheelset1.bounce.acc"
FORCE, RAIL, SLEEPER, BALLAST = "contact1.force", "rail1.acc", "sleeper1.acc", "ballast1.acc"

_SHORT = {CAR: "carbody", BOGIE: "bogie", WHEEL: "wheelset", FORCE: "force",
          RAIL: "rail", SLEEPER: "sleeper", BALLAST: "ballast"}
_LABEL = {CAR: "car body vertical acc.", BOGIE: "bogie 1 vertical acc.", WHEEL: "wheelset 1 vertical acc.",
          FORCE: "wheel-rail force (wheel 1)", RAIL: "rail acc. (wheel 1)", SLEEPER: "sleeper acc. (wheel 1)",
          BALLAST: "ballast acc. (wheel 1)"}
_CASES = {"speed": "100-300 km/h", "suspension_stiffness": "cases 1-5 (Table 2)",
          "suspension_damping": "cases 1-5 (Table 3)", "track_stiffness": "cases 1-4 (Table 4)",
          "track_damping": "cases 1-4 (Table 5)"}
_READING = {"increase": "strictly increasing", "decrease": "strictly decreasing",
            "slight_decrease": f"strictly decreasing, last/first > {SLIGHT:g}",
            "unchanged": f"max/min <= {UNCHANGED:.2f}"}


@dataclass(frozen=True)
class Claim:
    """One of the paper's conclusions as a quantitative statement about our model.

    Attributes
    ----------
    id : str
        Stable identifier, ``<topic>.<statement>[.<channel>]``, e.g.
        ``"track_damping.reduces.force"``; topics are the study names of
        :data:`freqsolver.study.STUDY_ORDER` plus ``"distribution"`` and
        ``"geometric_filter"`` (Section 3.3 / Conclusion (1)).
    section : str
        Where the paper says it, e.g. ``"4.3.2; Concl. (4)"``.
    claim : str
        The paper's sentence (shortened).
    metric : str
        What we compute: quantity, band [Hz], units, cases and the reading of
        the paper's words.
    value : str
        The measured numbers, formatted.
    holds : bool
        Whether the metric satisfies the reading.
    expected : bool
        What our model is expected to give: True for claims that hold, False
        for the documented departures (our baseline track is not the paper's).
    note : str
        Why, for departures (measured numbers and the physical reason); empty
        or a short remark otherwise.
    """

    id: str
    section: str
    claim: str
    metric: str
    value: str
    holds: bool
    expected: bool
    note: str = ""


# ---- evaluation helpers ------------------------------------------------------------------


def _g(x: float) -> str:
    return f"{x:.4g}"


def _list(x) -> str:
    return ", ".join(_g(v) for v in x)


def _var_unit(name: str) -> str:
    u = unit(name)
    return f"({u})^2" if "/" in u else f"{u}^2"


def _band_text(band) -> str:
    return f"{band[0]:g}-{band[1]:g} Hz"


def _trend(x: np.ndarray, reading: str) -> tuple[bool, str]:
    """Test a reading of the paper's words on a per-case sequence; return (holds, ratio text)."""
    x = np.asarray(x, dtype=float)
    d = np.diff(x)
    if reading == "increase":
        ok = bool(np.all(d > 0))
    elif reading == "decrease":
        ok = bool(np.all(d < 0))
    elif reading == "slight_decrease":
        ok = bool(np.all(d < 0) and x[-1] / x[0] > SLIGHT)
    elif reading == "unchanged":
        ok = bool(x.max() / x.min() <= UNCHANGED)
    else:  # pragma: no cover - programming error
        raise ValueError(reading)
    ratio = f"max/min x{x.max() / x.min():.3g}" if reading == "unchanged" else f"last/first x{x[-1] / x[0]:.3g}"
    return ok, ratio


class _Runs:
    """The study runs as study name -> list of RandomResponse, with band variances."""

    def __init__(self, results: Mapping):
        missing = [s for s in STUDY_ORDER if s not in results]
        if missing:
            raise ValueError(f"results: missing studies {missing} (expected the dict of freqsolver.study.run_all)")
        self.runs = {name: [_FrameView(res) for _, res in results[name]] for name in STUDY_ORDER}
        for name, rs in self.runs.items():
            if len(rs) < 2:
                raise ValueError(f"results[{name!r}]: {len(rs)} case(s); a trend needs at least 2")
            for r in rs:
                if r.f[0] > FULL[0] * (1 + 1e-9) or r.f[-1] < FULL[1] * (1 - 1e-9):
                    raise ValueError(f"results[{name!r}]: grid {r.f[0]:g}-{r.f[-1]:g} Hz does not cover "
                                     f"the paper's {FULL[0]:g}-{FULL[1]:g} Hz")

    def var(self, study: str, name: str, band=FULL) -> np.ndarray:
        return np.array([r.variance(name, band) for r in self.runs[study]])

    def at_speed(self, kmh: float):
        for r in self.runs["speed"]:
            if abs(r.speed_kmh - kmh) < 1e-6 * kmh:
                return r
        raise ValueError(f"results['speed']: no case at {kmh:g} km/h")


class _FrameView:
    """A result as the claims see it: a channel the result's frame lacks (sleeper and ballast
    under a moving wheel, :mod:`freqsolver.moving_result`) gives NaN, so its claims read
    "not defined" instead of stopping the evaluation."""

    def __init__(self, res):
        self._res = res

    def __getattr__(self, name):
        return getattr(self._res, name)

    def variance(self, name: str, band=None) -> float:
        return self._res.variance(name, band) if name in self._res.channels else float("nan")

    def moment(self, name: str, k: int, band=None) -> float:
        return self._res.moment(name, k, band) if name in self._res.channels else float("nan")

    def psd(self, name: str) -> np.ndarray:
        return self._res.psd(name) if name in self._res.channels else np.full(self._res.f.shape, np.nan)


def _centroid(res, name: str, band=FULL) -> float:
    """Spectral centroid m1/m0 of a channel's PSD over a band [Hz]."""
    return res.moment(name, 1, band) / res.moment(name, 0, band)


class _Builder:
    """Collects claims; each ``add_*`` evaluates one."""

    def __init__(self, runs: _Runs):
        self.r = runs
        self.claims: list[Claim] = []

    def add(self, id, section, claim, metric, holds_value: tuple[bool, str], expected=True, note=""):
        holds, value = holds_value
        self.claims.append(Claim(id=id, section=section, claim=claim, metric=metric, value=value,
                                 holds=bool(holds), expected=bool(expected), note=note))

    def trend(self, id, section, claim, study, name, band, reading, expected=True, note=""):
        """A band variance over a study's cases, read as ``reading``."""
        x = self.r.var(study, name, band)
        ok, ratio = _trend(x, reading)
        metric = (f"{_LABEL[name]} variance {_band_text(band)} [{_var_unit(name)}] over {_CASES[study]}: "
                  f"{_READING[reading]}")
        self.add(id, section, claim, metric, (ok, f"{_list(x)}; {ratio}"), expected, note)


# ---- the claims --------------------------------------------------------------------------

_GEOM_FILTER_70HZ = (
    "the wheel-rail force peak moves 45.8, 58.6, 63.7, 68.0 Hz with track stiffness, i.e. onto the bogie's "
    "third bounce valley 5 v/(2 lt) = 69.4 Hz at 250 km/h; there the geometric filter cuts what the bogie "
    "(and through it the car body) receives (bogie PSD at the force peak 7.9e-3, 4.9e-2, 2.6e-2, 2.0e-3 "
    "(m/s^2)^2/Hz), although the force power above 50 Hz itself rises x8 (8.95e6 -> 7.12e7 N^2)")

_NOTES = {
    "speed.bogie_shifts_up": (
        "measured bogie acceleration centroid 20.11, 21.06, 24.86, 22.58, 26.42 Hz at 100..300 km/h: dips at "
        "250 km/h because the bogie's second bounce valley 3v/(2 lt) = 41.7 Hz then falls on the wheel-on-track "
        "resonance of our track (force peak 41.7 Hz), removing the bogie's high-frequency peak; see "
        "speed.bogie_centroid_dip_is_geometric_filter"),
    "suspension_stiffness.vehicle_below_40hz_decrease": (
        "measured car body variance below 40 Hz 0.00528 -> 0.0223 (m/s^2)^2 (x4.2) and bogie 0.688 -> 1.49 "
        "(x2.2) from case 1 to 5: it increases. The paper contradicts this sentence itself in the next one and "
        "in Conclusion (3) ('increases the low-frequency vertical vibration of the vehicle system'); a stiffer "
        "suspension transmits more of the wheelset motion, so the increase is the physical result"),
    "suspension_damping.force_below_50hz_increase": (
        "measured force variance below 50 Hz 2.509e7, 2.344e7, 2.472e7, 2.627e7, 2.806e7 N^2 for cases 1-5: "
        "falls 6.6 % from case 1 to 2, then rises (x1.12 overall). The fall is in 10-50 Hz (2.381e7 -> "
        "2.211e7): our track's wheel-on-track resonance is at 42 Hz, below 50 Hz, and more primary damping "
        "lowers its peak (2.47e6 -> 1.65e6 N^2/Hz); on the paper's track that resonance lies in 50-80 Hz, "
        "where the paper reports the decrease (suspension_damping.force_50_80hz_decrease holds)"),
    "track_stiffness.vehicle_above_50hz_increase": (
        "measured 50-100 Hz variance, car body 2.00e-5, 5.70e-5, 4.79e-5, 3.72e-5 (m/s^2)^2, bogie 0.171, "
        "0.534, 0.488, 0.422 (m/s^2)^2: up from case 1 to 2, then down; " + _GEOM_FILTER_70HZ),
    "track_stiffness.bogie_increases": (
        "measured bogie variance 1.087, 1.368, 1.275, 1.185 (m/s^2)^2: up from case 1 to 2, then down; the "
        "rise comes from above 50 Hz (0.171 -> 0.534 there), where " + _GEOM_FILTER_70HZ),
    "track_damping.vehicle_35_70hz_slight_decrease.bogie": (
        "measured bogie 35-70 Hz variance 0.0886, 0.0894, 0.0962, 0.1032 (m/s^2)^2: rises x1.17. At 250 km/h "
        "our force peak (42 Hz) sits on the bogie bounce valley 3v/(2 lt) = 41.7 Hz, so the bogie sees only "
        "the resonance's flanks, which track damping widens. Off that coincidence the claim holds: at 200 and "
        "300 km/h the same band falls x0.52 and x0.56 (0.204 -> 0.106, 0.590 -> 0.331)"),
    "track_damping.vehicle_above_70hz_slight_increase": (
        "measured 70-100 Hz variance, car body 3.00e-6, 1.96e-6, 1.55e-6, 1.37e-6 (m/s^2)^2 (x0.46), bogie "
        "0.0622, 0.0402, 0.0317, 0.0279 (m/s^2)^2 (x0.45): they decrease (also at 200 and 300 km/h). Our "
        "track has a second resonance at 80-95 Hz (Fig. 4c/d: force peak 85 Hz, rail 90 Hz) that track "
        "damping suppresses (force above 70 Hz x0.46), and the vehicle above 70 Hz is driven by it"),
    "track_damping.outside_40_70hz_little_change": (
        "measured case 4 / case 1 below 40 Hz: force x0.79, rail x0.49; above 70 Hz: force x0.46, rail x0.63. "
        "Our wheel-on-track resonance is at 40-42 Hz, at the lower edge of the paper's 40-70 Hz band, so its "
        "damped flank lies below 40 Hz; and our track's second resonance at 80-95 Hz is damped too. The "
        "paper's track (not available to us) evidently had its resonance inside 40-70 Hz"),
}


def _valleys(veh, v: float) -> dict[str, tuple[str, list[float]]]:
    """Predicted geometric-filter valleys (paper Section 3.3) per channel group [Hz]."""
    lc, lt = veh.lc, veh.lt
    return {
        "carbody_bounce": ("carbody.bounce.acc", valley_frequencies(lc, v, "bounce", count=3).tolist()),
        "carbody_pitch": ("carbody.pitch.acc", valley_frequencies(lc, v, "pitch", count=3).tolist()),
        "bogie_bounce": ("bogie1.bounce.acc", valley_frequencies(lt, v, "bounce", count=2).tolist()),
        "bogie_pitch": ("bogie1.pitch.acc", valley_frequencies(lt, v, "pitch", count=2).tolist()),
    }


_VALLEY_TEXT = {
    "carbody_bounce": ("car body bounce", "f = (2i-1) v/(2 lc), i = 1-3", "lambda_ci = 2 lc/(2i-1)"),
    "carbody_pitch": ("car body pitch", "f = j v/lc, j = 1-3", "lambda_cj = lc/j"),
    "bogie_bounce": ("bogie 1 bounce", "f = (2i-1) v/(2 lt), i = 1-2", "lambda_ti = 2 lt/(2i-1)"),
    "bogie_pitch": ("bogie 1 pitch", "f = j v/lt, j = 1-2", "lambda_tj = lt/j"),
}


def _valley_check(runs: _Runs, key: str) -> tuple[bool, str]:
    """Every predicted valley of one channel group, at every speed of the speed study."""
    n_ok = n = 0
    worst_err, worst_depth, where = 0.0, 0.0, ""
    for r in runs.runs["speed"]:
        name, freqs = _valleys(r.system.vehicle, r.speed)[key]
        p, f = r.psd(name), r.f
        for fp in freqs:
            if fp > VALLEY_FMAX or fp < f[0] * 1.1:
                continue
            n += 1
            idx = np.flatnonzero((f >= 0.9 * fp) & (f <= 1.1 * fp))
            if idx.size < 3:
                continue
            i = int(idx[np.argmin(p[idx])])
            interior = idx[0] < i < idx[-1]
            step = (f[min(i + 1, f.size - 1)] - f[max(i - 1, 0)]) / 2
            err = abs(f[i] - fp)
            depth = p[i] / np.median(p[idx])
            ok = interior and (err <= max(VALLEY_RTOL * fp, step)) and depth < VALLEY_DEPTH
            n_ok += ok
            if err / fp > worst_err:
                worst_err, where = err / fp, f"{fp:.3f} Hz at {r.speed_kmh:g} km/h"
            worst_depth = max(worst_depth, depth)
    value = (f"{n_ok}/{n} valleys found; worst offset {100 * worst_err:.2f} % ({where}); "
             f"shallowest valley min/median {worst_depth:.2g}")
    return (n > 0 and n_ok == n), value


def _build(runs: _Runs) -> list[Claim]:
    b = _Builder(runs)
    ref = runs.at_speed(REFERENCE_SPEED_KMH)
    share = lambda name, band: ref.variance(name, band) / ref.variance(name)

    # ---- Section 3.3 / Conclusion (1): geometric filter -----------------------------------
    for key, (what, formula, wavelength) in _VALLEY_TEXT.items():
        b.add(f"geometric_filter.{key}", "3.3; Concl. (1)",
              "Mutual interference between four wheelsets causes the geometrical filter: valleys at certain "
              f"frequencies in the vibrations of the car body and bogie ({wavelength})",
              f"{what} acceleration PSD minimum within +-10 % of {formula} (<= {VALLEY_FMAX:g} Hz) at each speed "
              f"100-300 km/h: within max({100 * VALLEY_RTOL:g} %, one grid step) of the prediction and below "
              f"{VALLEY_DEPTH:g} x the window's median",
              _valley_check(runs, key))

    # ---- Section 3.3 / Conclusion (1): where the energy is --------------------------------
    s = share(CAR, (0.2, 5.0))
    b.add("distribution.carbody_low_frequency", "3.3; Concl. (1)",
          "The vertical vibration of the car body is mainly in the low-frequency band",
          f"share of the car body vertical acc. variance 0.2-100 Hz lying in 0.2-5 Hz, "
          f"{REFERENCE_SPEED_KMH:g} km/h: > 80 %",
          (s > 0.80, f"{100 * s:.1f} %"))
    lo, mid, hi = share(BOGIE, (0.2, 2.0)), share(BOGIE, (2.0, 10.0)), share(BOGIE, (10.0, 100.0))
    b.add("distribution.bogie_broad", "3.3; Concl. (1)",
          "that of the bogie has a wide frequency distribution, being strong from several Hertz to dozens of Hertz",
          f"shares of the bogie 1 vertical acc. variance 0.2-100 Hz, {REFERENCE_SPEED_KMH:g} km/h: "
          "0.2-2 Hz < 10 %, 2-10 Hz > 25 %, 10-100 Hz > 25 %",
          (lo < 0.10 and mid > 0.25 and hi > 0.25,
           f"0.2-2 Hz {100 * lo:.1f} %, 2-10 Hz {100 * mid:.1f} %, 10-100 Hz {100 * hi:.1f} %"))
    for name in (FORCE, WHEEL, RAIL, SLEEPER, BALLAST):
        tens, low = share(name, (20.0, 80.0)), share(name, (0.2, 10.0))
        b.add(f"distribution.tens_of_hz.{_SHORT[name]}", "3.3; Concl. (1)",
              "The vertical vibrations of the wheel-rail force, wheelset, and track structure are weak in the "
              "low-frequency range and mainly occur at a frequency of dozens of Hertz",
              f"shares of the {_LABEL[name]} variance 0.2-100 Hz, {REFERENCE_SPEED_KMH:g} km/h: "
              "20-80 Hz > 50 %, 0.2-10 Hz < 10 %",
              (tens > 0.5 and low < 0.10, f"20-80 Hz {100 * tens:.1f} %, 0.2-10 Hz {100 * low:.2g} %"))

    # ---- Section 4.1 / Conclusion (2): speed -----------------------------------------------
    for name in (CAR, BOGIE, WHEEL, FORCE, RAIL, SLEEPER, BALLAST):
        b.trend(f"speed.vibration_increases.{_SHORT[name]}", "4.1; Concl. (2)",
                "With an increase in vehicle speed, the vertical vibration of the vehicle-track coupled system "
                "increases", "speed", name, FULL, "increase")
    for name, expected in ((CAR, True), (BOGIE, False)):
        c = np.array([_centroid(r, name) for r in runs.runs["speed"]])
        ok, ratio = _trend(c, "increase")
        cid = f"speed.{_SHORT[name]}_shifts_up"
        b.add(cid, "4.1; Concl. (2)",
              "the vertical vibration of the car body and bogie obviously shifts to higher frequency",
              f"spectral centroid m1/m0 [Hz] of the {_LABEL[name]} PSD 0.2-100 Hz over 100-300 km/h: "
              "strictly increasing", (ok, f"{_list(c)} Hz; {ratio}"), expected, _NOTES.get(cid, ""))
    # What the model does instead of a strictly rising bogie centroid, and why (supporting check).
    lt = ref.system.vehicle.lt
    r200 = runs.at_speed(200.0)
    peak = lambda r: float(r.f[np.argmax(r.psd(FORCE))])
    valley = lambda r: float(valley_frequencies(lt, r.speed, "bounce", count=2)[1])  # 3 v / (2 lt)
    cb = np.array([_centroid(r, BOGIE) for r in runs.runs["speed"]])
    d250, d200 = abs(valley(ref) - peak(ref)), abs(valley(r200) - peak(r200))
    b.add("speed.bogie_centroid_dip_is_geometric_filter", "4.1; 3.3",
          "the vertical vibration of the bogie obviously shifts to higher frequency (over the whole speed range; "
          "the dip at 250 km/h is the geometric filter)",
          "bogie 1 centroid 300 km/h / 100 km/h > 1.2; |3v/(2 lt) - force PSD peak| < 1 Hz at 250 km/h "
          "and > 5 Hz at 200 km/h",
          (cb[-1] > 1.2 * cb[0] and d250 < 1.0 and d200 > 5.0,
           f"centroid x{cb[-1] / cb[0]:.3g}; valley - peak: {d250:.2f} Hz at 250 km/h, {d200:.2f} Hz at 200 km/h"),
          note="supporting check for the departure speed.bogie_shifts_up")

    # ---- Section 4.2.1 / Conclusion (3): suspension stiffness (Table 2) --------------------
    st, sec = "suspension_stiffness", "4.2.1; Concl. (3)"
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_below_40hz_decrease.{_SHORT[name]}", "4.2.1",
                "with an increase in vehicle suspension stiffness, the vertical vibrations of the car body and "
                "bogie at a frequency lower than 40 Hz decrease", st, name, (0.2, 40.0), "decrease",
                expected=False, note=_NOTES[f"{st}.vehicle_below_40hz_decrease"])
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_low_freq_increase.{_SHORT[name]}", sec,
                "Increasing the vehicle suspension stiffness thus increases the low-frequency vertical vibration "
                "of the vehicle system", st, name, (0.2, 40.0), "increase")
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_above_40hz_unchanged.{_SHORT[name]}", "4.2.1",
                "... and those higher than 40 Hz are basically unchanged", st, name, (40.0, 100.0), "unchanged")
    force_claim = ("The vertical vibration of the wheel-rail force increases at a frequency lower than 15 Hz, "
                   "slightly decreases within 15-65 Hz, and is basically unchanged above 65 Hz")
    b.trend(f"{st}.force_below_15hz_increase", sec, force_claim, st, FORCE, (0.2, 15.0), "increase")
    b.trend(f"{st}.force_15_65hz_slight_decrease", "4.2.1", force_claim, st, FORCE, (15.0, 65.0),
            "slight_decrease")
    b.trend(f"{st}.force_above_65hz_unchanged", "4.2.1", force_claim, st, FORCE, (65.0, 100.0), "unchanged")
    for name in (RAIL, SLEEPER, BALLAST):
        b.trend(f"{st}.track_little_change.{_SHORT[name]}", "Concl. (3)",
                "With an increase in vehicle suspension stiffness, ... the vertical vibration of the track "
                "structure has little change", st, name, FULL, "unchanged")

    # ---- Section 4.2.2 / Conclusion (3): suspension damping (Table 3) ----------------------
    st, sec = "suspension_damping", "4.2.2; Concl. (3)"
    car = "the vertical vibration of the car body decreases at a frequency lower than 1 Hz and increases above 1 Hz"
    b.trend(f"{st}.carbody_below_1hz_decrease", sec, car, st, CAR, (0.2, 1.0), "decrease")
    b.trend(f"{st}.carbody_above_1hz_increase", sec, car, st, CAR, (1.0, 100.0), "increase")
    bog = "The vertical vibration of the bogie decreases at a frequency lower than 10 Hz and increases above 10 Hz"
    b.trend(f"{st}.bogie_below_10hz_decrease", sec, bog, st, BOGIE, (0.2, 10.0), "decrease")
    b.trend(f"{st}.bogie_above_10hz_increase", sec, bog, st, BOGIE, (10.0, 100.0), "increase")
    b.trend(f"{st}.force_below_50hz_increase", "4.2.2",
            "The vertical vibration of the wheel-rail force increases at a frequency lower than 50 Hz",
            st, FORCE, (0.2, 50.0), "increase", expected=False, note=_NOTES[f"{st}.force_below_50hz_increase"])
    b.trend(f"{st}.force_50_80hz_decrease", sec,
            "... appreciably decreases within the range of 50-80 Hz", st, FORCE, (50.0, 80.0), "decrease")
    b.trend(f"{st}.force_above_80hz_slight_decrease", "4.2.2",
            "... and slightly decreases above 80 Hz", st, FORCE, (80.0, 100.0), "slight_decrease")
    for name in (RAIL, SLEEPER, BALLAST):
        b.trend(f"{st}.track_50_80hz_decrease.{_SHORT[name]}", sec,
                "The vertical vibration of the rail decreases within the range of 50-80 Hz; suspension damping "
                "reduces the vibration of the track structure within 50-80 Hz", st, name, (50.0, 80.0), "decrease")

    # ---- Section 4.3.1 / Conclusion (4): track stiffness (Table 4) -------------------------
    st, sec = "track_stiffness", "4.3.1; Concl. (4)"
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_below_15hz_unchanged.{_SHORT[name]}", "4.3.1",
                "with an increase in track stiffness, the vertical vibrations of the car body and bogie are "
                "basically unchanged at a frequency lower than 15 Hz", st, name, (0.2, 15.0), "unchanged")
        b.trend(f"{st}.vehicle_15_50hz_slight_decrease.{_SHORT[name]}", "4.3.1",
                "... slightly decrease within the range of 15-50 Hz", st, name, (15.0, 50.0), "slight_decrease")
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_above_50hz_increase.{_SHORT[name]}", "4.3.1",
                "... and increase above 50 Hz", st, name, (50.0, 100.0), "increase",
                expected=False, note=_NOTES[f"{st}.vehicle_above_50hz_increase"])
    b.trend(f"{st}.carbody_little_effect", sec,
            "track stiffness has little effect on the vertical vibration of the car body", st, CAR, FULL, "unchanged")
    for name in (FORCE, RAIL, SLEEPER, BALLAST):
        b.trend(f"{st}.increases.{_SHORT[name]}", sec,
                "the vertical vibrations of the wheel-rail force and track structure (rail) increase with an "
                "increase in track stiffness", st, name, FULL, "increase")
    b.trend(f"{st}.bogie_increases", sec,
            "the vertical vibrations of the bogie ... increase with an increase in track stiffness",
            st, BOGIE, FULL, "increase", expected=False, note=_NOTES[f"{st}.bogie_increases"])

    # ---- Section 4.3.2 / Conclusion (4): track damping (Table 5) ---------------------------
    st, sec = "track_damping", "4.3.2; Concl. (4)"
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_below_35hz_unchanged.{_SHORT[name]}", "4.3.2",
                "with an increase in track damping, the vertical vibrations of the car body and bogie are "
                "basically unchanged at a frequency lower than 35 Hz", st, name, (0.2, 35.0), "unchanged")
    for name in (CAR, BOGIE):
        cid = f"{st}.vehicle_35_70hz_slight_decrease.{_SHORT[name]}"
        b.trend(cid, "4.3.2", "... slightly decrease within the range of 35-70 Hz", st, name, (35.0, 70.0),
                "slight_decrease", expected=cid not in _NOTES, note=_NOTES.get(cid, ""))
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_above_70hz_slight_increase.{_SHORT[name]}", "4.3.2",
                "... and slightly increase above 70 Hz", st, name, (70.0, 100.0), "increase",
                expected=False, note=_NOTES[f"{st}.vehicle_above_70hz_slight_increase"])
    for name in (CAR, BOGIE):
        b.trend(f"{st}.vehicle_little_effect.{_SHORT[name]}", sec,
                "track damping has little effect on the vertical vibrations of the car body and bogie",
                st, name, FULL, "unchanged")
    for name in (FORCE, RAIL):
        b.trend(f"{st}.force_rail_40_70hz_decrease.{_SHORT[name]}", "4.3.2",
                "The vertical vibrations of the wheel-rail force and rail decrease within the range of 40-70 Hz",
                st, name, (40.0, 70.0), "decrease")
    for name in (FORCE, RAIL):
        for tag, band in (("below_40hz", (0.2, 40.0)), ("above_70hz", (70.0, 100.0))):
            b.trend(f"{st}.outside_40_70hz_little_change.{_SHORT[name]}.{tag}",
                    "4.3.2", "... and change little at other frequencies", st, name, band, "unchanged",
                    expected=False, note=_NOTES[f"{st}.outside_40_70hz_little_change"])
    for name in (FORCE, RAIL, SLEEPER, BALLAST):
        b.trend(f"{st}.reduces.{_SHORT[name]}", sec,
                "an increase in track damping effectively reduces the vertical vibration of the wheel-rail force "
                "and track structure", st, name, FULL, "decrease")
    return b.claims


# ---- public API --------------------------------------------------------------------------


def evaluate_claims(results=None, *, system=None) -> list[Claim]:
    """Evaluate every conclusion of the paper's Sections 3.3, 4 and 5 on the study runs.

    Parameters
    ----------
    results : dict, optional
        The dict returned by :func:`freqsolver.study.run_all` (study name ->
        list of (Case, RandomResponse)) for the packaged studies, on a grid
        covering 0.2-100 Hz. Default: computed with ``run_all(system)``
        (2000 log-spaced frequencies, about 0.5 s).
    system : freqsolver.params.System, optional
        Base system for ``run_all`` when ``results`` is None (default: the
        packaged baseline). Not used when ``results`` is given (each result
        carries its own system, e.g. for the wheel spacings).

    Returns
    -------
    list of Claim
        In the paper's order (Section 3.3, then 4.1-4.3.2); ids are unique.

    Raises
    ------
    ValueError
        If ``results`` lacks one of the studies, a study has fewer than two
        cases, the speed study has no 200 or 250 km/h case, or a grid does
        not cover 0.2-100 Hz.
    """
    if results is None:
        from freqsolver.study import run_all

        results = run_all(system)
    claims = _build(_Runs(results))
    ids = [c.id for c in claims]
    assert len(set(ids)) == len(ids), "duplicate claim ids"
    return claims


def claim_index(claims: Sequence[Claim]) -> dict[str, Claim]:
    """Claims by id.

    Parameters
    ----------
    claims : sequence of Claim

    Returns
    -------
    dict of str to Claim
    """
    return {c.id: c for c in claims}


def _baseline_result(results, system, studies):
    """The result like paper Fig. 4: the study run without overrides at the baseline speed, or a fresh solve."""
    speed = next(iter(studies.values())).baseline_speed_kmh if studies else REFERENCE_SPEED_KMH
    for pairs in results.values():
        for case, res in pairs:
            if not case.overrides and abs(case.speed_kmh - speed) < 1e-9 * speed:
                return res
    from freqsolver import load_system, solve

    any_res = next(res for pairs in results.values() for _, res in pairs)
    base = system if system is not None else load_system()
    return solve(base, speed_kmh=speed, f=any_res.f, coupling=any_res.coupling)


#: Value of a moving-frame claim on a channel the frame lacks.
NOT_DEFINED = "not defined in the moving frame (no sleeper or ballast channel under a moving wheel)"

#: Columns of ``frame_changes.csv`` (:func:`compare_frames`).
CHANGE_COLUMNS = ("id", "section", "claim", "status", "stationary_holds", "moving_holds", "stationary_value",
                  "moving_value")


def compare_frames(stationary: Sequence[Claim], moving: Sequence[Claim]) -> list[dict]:
    """Which of the paper's claims change when the vehicle moves.

    Parameters
    ----------
    stationary, moving : sequence of Claim
        :func:`evaluate_claims` of the stationary and of the moving-frame study runs
        (``run_all(frame="stationary")`` and ``run_all(frame="moving")``, same grid).

    Returns
    -------
    list of dict
        Per claim (in the paper's order), the :data:`CHANGE_COLUMNS`; ``status`` is
        ``"same"``, ``"holds -> fails"``, ``"fails -> holds"`` or ``"not defined"`` (a claim
        on sleeper or ballast, which have no moving-frame channel under the wheel).
    """
    mv = claim_index(moving)
    rows = []
    for c in stationary:
        m = mv[c.id]
        if "nan" in m.value or m.value == NOT_DEFINED:
            status = "not defined"
        elif c.holds == m.holds:
            status = "same"
        else:
            status = "holds -> fails" if c.holds else "fails -> holds"
        rows.append({"id": c.id, "section": c.section, "claim": c.claim, "status": status,
                     "stationary_holds": c.holds, "moving_holds": m.holds, "stationary_value": c.value,
                     "moving_value": m.value})
    return rows


def changes_table_text(rows: Sequence[Mapping]) -> str:
    """Plain-text table of :func:`compare_frames` rows: the claims that change, then a count line.

    Parameters
    ----------
    rows : sequence of dict

    Returns
    -------
    str
    """
    changed = [r for r in rows if r["status"] in ("holds -> fails", "fails -> holds")]
    w = max([len("claim")] + [len(r["id"]) for r in changed])
    out = [f"{'claim':<{w}}  {'change':<15}  stationary value | moving value"]
    out += [f"{r['id']:<{w}}  {r['status']:<15}  {r['stationary_value']} | {r['moving_value']}" for r in changed]
    n = {k: sum(r["status"] == k for r in rows) for k in ("same", "holds -> fails", "fails -> holds", "not defined")}
    out.append(f"{len(rows)} claims: {n['same']} unchanged, {n['holds -> fails']} hold only for the stationary vehicle, "
               f"{n['fails -> holds']} hold only for the moving vehicle, {n['not defined']} not defined in the "
               "moving frame (sleeper, ballast)")
    return "\n".join(out) + "\n"


def _csv_text(claims: Sequence[Claim]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for c in claims:
        d = asdict(c)
        w.writerow(["true" if d[k] is True else "false" if d[k] is False else d[k] for k in CSV_COLUMNS])
    return buf.getvalue()


def _n_workers(workers: int | None, njobs: int) -> int:
    if workers is None:
        try:
            workers = len(os.sched_getaffinity(0))
        except AttributeError:  # not Linux
            workers = os.cpu_count() or 1
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers: {workers!r}; must be a whole number >= 1 (or None for the available cores)")
    return min(workers, njobs)


def _render_figure(out: Path, fname: str, study, payload) -> str:
    """Draw one figure (Fig. 4 when ``study`` is None, else Figs 5-9) and write it atomically; return its name.

    Top-level (picklable) so that a process pool can run it; ``payload`` is a
    RandomResponse for Fig. 4, else a list of (label, RandomResponse).
    """
    from freqsolver import plotting
    from freqsolver.io import write_png

    fig = plotting.baseline_figure(payload) if study is None else plotting.paper_figure(study, payload)
    try:
        write_png(fig, out / fname)
    finally:
        plotting.close(fig)
    return fname


def write_paper(out_dir, *, results=None, system=None, workers: int | None = None, frame: str = "stationary",
                stationary_results=None) -> dict:
    """Reproduce the paper's Figs 4-9 and write the claims table.

    Writes, atomically, into ``out_dir`` (created if needed):
    ``fig4_baseline.png`` and ``fig{N}_{study}.png`` for the packaged studies
    (the same names as ``freqsolver study``: ``fig5_speed.png`` ...
    ``fig9_track_damping.png``), ``claims.csv`` (columns :data:`CSV_COLUMNS`,
    booleans as ``true``/``false``) and ``claims.json`` (the returned dict).

    Parameters
    ----------
    out_dir : str or Path
        Output folder.
    results : dict, optional
        As for :func:`evaluate_claims`; default ``run_all(system)``.
    system : freqsolver.params.System, optional
        Base system for ``run_all`` when ``results`` is None, and for the
        Fig. 4 solve if ``results`` has no un-overridden case at the baseline
        speed (default: the packaged baseline).
    workers : int, optional
        Processes drawing the figures (matplotlib is single-threaded and a
        figure takes 1-2 s): forked workers, default one per available core
        (at most one per figure). ``1`` draws them in this process (use it
        where forking is unwelcome); if a worker fails to start or dies,
        the figures are drawn here.
    frame : {"stationary", "moving"}
        ``"moving"``: the study runs, claims and figures of the moving vehicle
        (:mod:`freqsolver.moving`), plus ``frame_changes.csv``: which claims
        change against the stationary vehicle (:func:`compare_frames`).
    stationary_results : dict, optional
        ``frame="moving"`` only: the stationary study runs to compare with
        (default ``run_all(system)`` on the moving results' grid).

    Returns
    -------
    dict
        ``{"claims": [asdict(claim), ...], "figures": [file name, ...], "frame": frame}``,
        plus ``"changes"`` (:func:`compare_frames` rows) for the moving frame:
        what the report's ``summary["paper"]`` holds.
    """
    from freqsolver.io import atomic_write_text
    from freqsolver.study import Study, load_studies, run_all

    if frame not in ("stationary", "moving"):
        raise ValueError(f"frame: {frame!r}; must be 'stationary' or 'moving'")
    n = _n_workers(workers, 1 + len(STUDY_ORDER))
    if results is None:
        results = run_all(system, frame=frame)
    claims = evaluate_claims(results)  # validates the results before anything is written
    changes = None
    if frame == "moving":
        claims = [c if "nan" not in c.value else
                  Claim(**{**asdict(c), "value": NOT_DEFINED, "holds": False, "note": NOT_DEFINED}) for c in claims]
        if stationary_results is None:
            f_grid = next(res for pairs in results.values() for _, res in pairs).f
            stationary_results = run_all(system, f=f_grid)
        changes = compare_frames(evaluate_claims(stationary_results), claims)
    studies = load_studies()
    base = _baseline_result(results, system, studies)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)

    # Jobs are picklable for the workers: a Case holds a mappingproxy, so pass labels and a Study without cases.
    jobs = [("fig4_baseline.png", None, base)]
    for name in STUDY_ORDER:
        st = studies[name]
        stub = Study(name=st.name, title=st.title, figure=st.figure, cases=(), baseline_speed_kmh=st.baseline_speed_kmh)
        jobs.append((f"fig{st.figure}_{name}.png", stub, [(case.label, res) for case, res in results[name]]))
    figures = None
    if n > 1:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor
        from concurrent.futures.process import BrokenProcessPool

        if _START_METHOD in multiprocessing.get_all_start_methods():
            try:
                with ProcessPoolExecutor(max_workers=n,
                                         mp_context=multiprocessing.get_context(_START_METHOD)) as pool:
                    figures = list(pool.map(_render_figure, [out] * len(jobs), *zip(*jobs)))
            except (BrokenProcessPool, OSError):
                figures = None  # a worker died or no process could start: draw them here instead
    if figures is None:
        figures = [_render_figure(out, *job) for job in jobs]

    summary = {"claims": [asdict(c) for c in claims], "figures": figures, "frame": frame}
    if changes is not None:
        summary["changes"] = changes
        buf = io.StringIO()
        w = csv.DictWriter(buf, fieldnames=CHANGE_COLUMNS, lineterminator="\n", extrasaction="ignore")
        w.writeheader()
        w.writerows(changes)
        atomic_write_text(out / "frame_changes.csv", buf.getvalue())
    atomic_write_text(out / "claims.csv", _csv_text(claims))
    atomic_write_text(out / "claims.json", json.dumps(summary, indent=2) + "\n")
    return summary


def claims_table_text(claims: Sequence[Claim | Mapping]) -> str:
    """A plain-text table of the claims for the command line.

    One row per claim: id, ``holds`` (``yes``/``no``), ``expected?``
    (``ok`` when the outcome is the expected one, ``departure`` for an
    expected, documented departure, ``UNEXPECTED`` otherwise) and the measured
    value; a last line counts them.

    Parameters
    ----------
    claims : sequence of Claim or of dict
        Claims, or their ``asdict`` form (as in ``claims.json``).

    Returns
    -------
    str
        Lines joined by newlines, ending with a newline.
    """
    rows = [c if isinstance(c, Mapping) else asdict(c) for c in claims]
    status = lambda d: ("UNEXPECTED" if d["holds"] != d["expected"] else "ok" if d["holds"] else "departure")
    w_id = max([len("claim")] + [len(d["id"]) for d in rows])
    lines = [f"{'claim':<{w_id}}  {'holds':<5}  {'outcome':<10}  value"]
    for d in rows:
        lines.append(f"{d['id']:<{w_id}}  {'yes' if d['holds'] else 'no':<5}  {status(d):<10}  {d['value']}")
    n_hold = sum(bool(d["holds"]) for d in rows)
    n_dep = sum((not d["holds"]) and (not d["expected"]) for d in rows)
    n_bad = sum(d["holds"] != d["expected"] for d in rows)
    lines.append(f"{len(rows)} claims: {n_hold} hold, {n_dep} documented departures, {n_bad} unexpected")
    return "\n".join(lines) + "\n"


# Keep the field list and the CSV columns in step.
assert tuple(f.name for f in fields(Claim)) == CSV_COLUMNS
