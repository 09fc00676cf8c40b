"""The project's contact predictions against an independent reduced model, and the verify side of a Hertz log.

The reduced wheel-track model of issue 14 (``tests/reduced_contact.py``: RK4 at 20 kHz, written without the
project's solvers) is integrated with both laws on one Gaussian irregularity; its linear force PSD is
written here in closed form (two bodies on the contact spring). From that PSD's moments
``freqsolver.contact`` predicts the running-safety figures (linear Gaussian force, the force closure
and the compression closure), which are set against the figures ``verify.safety`` measures from the
Hertz record, each with its interval (99 %). What each prediction gets right, as found (seed 1, 20 s):

- the linear model's time in separation, P(f < -P0) of its Gaussian force, and its Rice rate of
  separations lie inside the Hertz record's intervals at A = 20 (measured / predicted 0.96, 6 flights)
  and A = 30 (1.31, 35 clusters); so does its unloading exceedance P(dQ/Q <= -0.6) (the force stays
  near-Gaussian). The force closure gives the same separation;
- the textbook closure on the compression under-predicts the time in separation 240x (A = 20) and
  52x (A = 30), below the interval (the compression is the non-Gaussian variable);
- the Hertz record's largest force is 1.5x (A = 20) and 1.9x (A = 30) the linear model's expected
  largest (Davenport): the re-contact impacts the linear model misses (asserted: > 1.2x).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import norm

from freqsolver.contact import compression_closure, force_closure, predict_safety
from freqsolver.spectra import german_low
from tests import reduced_contact as rc
from verify.safety import measure_safety, verdict
from verify.validity import first_failures, validity_map, validity_rows

DURATION = 20.0  # [s] logged
CONF = 0.99


def reduced_force_psd(A: float, f: np.ndarray) -> np.ndarray:
    """One-sided PSD of the reduced model's linear dynamic contact force [N^2/Hz].

    ``f = kh (z_t + r - z_w)``, ``Z_w z_w = f``, ``Z_t z_t = -f`` with the dynamic stiffnesses
    ``Z = k - m w^2 + i c w``: ``f = H r``, ``H = kh / (1 + kh / Z_w + kh / Z_t)``.
    """
    w = 2 * np.pi * f
    zw = rc.K1 - w * w * rc.M_W + 1j * w * rc.C1
    zt = rc.K_T - w * w * rc.M_T + 1j * w * rc.C_T
    H = rc.KH / (1 + rc.KH / zw + rc.KH / zt)
    Sr = A * german_low()(2 * np.pi * f / rc.SPEED) * 2 * np.pi / rc.SPEED
    return np.abs(H) ** 2 * Sr


def moments(A: float):
    f = np.linspace(*rc.BAND_HZ, 200_001)  # the irregularity's band; trapezoid error < 1e-8 relative here
    S = reduced_force_psd(A, f)
    return np.trapezoid(S, f), np.trapezoid(f * f * S, f)


@pytest.fixture(scope="module", params=[20.0, 30.0])
def level(request):
    A = request.param
    run = rc.simulate(A, duration=DURATION, seed=1, fs_log=2000.0)
    m0, m2 = moments(A)
    return A, run, m0, m2


def test_closed_form_psd_matches_the_record(level):
    """The closed-form force variance against the linear-law record's: a Gaussian sample of N lines has a
    relative variance scatter of about sqrt(2/N_eff); over 20 s with a resonant force, N_eff is a few hundred:
    10 % covers it with margin (3 sigma of ~3 %)."""
    A, run, m0, _ = level
    assert np.var(run.force_linear) == pytest.approx(m0, rel=0.10)


def test_predictions_against_the_hertz_record(level):
    A, run, m0, m2 = level
    T = run.force_hertz.size / run.fs
    meas = measure_safety(run.force_hertz, run.fs, rc.P0, compression=run.compression_hertz, confidence=CONF)
    lin = predict_safety([m0], [m2], rc.P0, rc.KH, rc.G, duration_s=T)
    sigma = np.sqrt(m0)
    # the linear model's separation is P(f < -P0) for a Gaussian force: the closed form
    assert lin.p_separation[0] == pytest.approx(norm.cdf(-rc.P0 / sigma), rel=1e-9)
    sep = meas.separation
    assert meas.n_separations > 5  # these levels do separate
    # as found (seed 1, 20 s): inside at both levels (measured / predicted 0.96 at A = 20, 1.31 at A = 30)
    assert verdict(lin.p_separation[0], sep) == "inside", (sep, lin.p_separation[0])
    assert verdict(lin.separation_rate[0], meas.separation_rate) == "inside", (meas.separation_rate, lin.separation_rate)
    # the textbook closure (Gaussian compression) under-predicts separation by orders of magnitude
    r = sigma / rc.KH / rc.DELTA0
    p_comp = compression_closure(r).p_separation
    assert verdict(p_comp, sep) == "below" and p_comp < sep.value / 30, (p_comp, sep)  # 240x and 52x found
    # the force closure keeps the linear model's separation (F Gaussian about P0): same figure
    assert force_closure(sigma / rc.P0).p_separation == pytest.approx(lin.p_separation[0], rel=1e-6)
    # unloading at dQ/Q = 0.6: the force stays near-Gaussian, so the linear prediction holds
    ix = int(np.argmin(np.abs(meas.x - 0.6)))
    p06 = float(np.interp(0.6, lin.x, lin.p_unloading[0]))
    assert verdict(p06, (meas.exceedance_lo[ix], meas.exceedance_hi[ix])) == "inside"
    # re-contact impacts: the largest Hertz force beyond the linear model's expected largest
    assert meas.max_f_over_p0 > 1.2 * lin.max_force_expected[0] / rc.P0


# --- the validity map from task results (exact small answers) ---------------------------------------

def _task(speed, scale, seed, *, passed, eq_passed, sep, lo, hi, lin, eq, big, expected):
    fig = {"figure": "time in separation", "measured": sep, "lo": lo, "hi": hi, "linear": lin, "equivalent": eq,
           "linear_verdict": str(verdict(lin, (lo, hi))), "equivalent_verdict": str(verdict(eq, (lo, hi)))}
    wheel = {"figures": [fig], "largest": {"measured_f_over_p0": big, "linear_expected_f_over_p0": expected,
                                           "ratio_to_linear": big / expected, "linear_impact_f_over_p0": 2.0},
             "n_separations": 3, "dq_q_rms": 0.1 * scale ** 0.5}
    chans = {"contact1.force": {"passed": True}, "rail1.acc": {"passed": passed}}
    return {"case": f"baseline x{scale:g}", "config": {"speed_kmh": speed, "seed": seed}, "irregularity_scale": scale,
            "passed": passed, "channels": chans, "contact": {"law": "hertz", "equivalent": {"passed": eq_passed, "k_ratio": [0.99]},
                                          "safety": {"wheels": {"1": wheel}}}}


def test_validity_map_and_first_failures():
    res = [_task(250.0, 1.0, 1, passed=True, eq_passed=True, sep=0.0, lo=0.0, hi=1e-3, lin=1e-9, eq=1e-9,
                 big=1.4, expected=1.4),
           _task(250.0, 16.0, 1, passed=True, eq_passed=True, sep=5e-3, lo=3e-3, hi=8e-3, lin=4e-3, eq=4e-3,
                 big=2.5, expected=2.5),
           _task(250.0, 36.0, 1, passed=False, eq_passed=True, sep=7e-2, lo=5e-2, hi=8e-2, lin=4e-2, eq=6e-2,
                 big=3.9, expected=3.3),
           _task(250.0, 36.0, 2, passed=False, eq_passed=False, sep=6e-2, lo=5e-2, hi=8e-2, lin=4e-2, eq=4e-2,
                 big=3.6, expected=3.3)]
    rows = validity_rows(res)
    assert [r["scale"] for r in rows] == [1.0, 16.0, 36.0, 36.0]
    vmap = validity_map(rows)
    c = vmap["cells"][(250.0, 36.0)]
    assert c["n"] == 2 and c["linear_spectra"] == 0.0 and c["equivalent_spectra"] == 0.5
    assert c["separation_linear_ok"] == 0.0 and c["separation_equivalent_ok"] == 0.5
    assert c["largest_ratio_to_linear"] == pytest.approx((3.9 / 3.3 + 3.6 / 3.3) / 2, rel=1e-12)
    assert c["spectra_contact_force"] == 1.0 and c["spectra_rail"] == 0.0 and c["spectra_vehicle"] is None
    ff = first_failures(vmap)
    assert ff["linear_spectra"][250.0][0] == 36.0 and ff["separation_linear_ok"][250.0][0] == 36.0
    assert ff["equivalent_spectra"][250.0] is None  # fails in half the seeds only: < 0.5 is needed
    json.dumps(ff, default=str)


def test_campaign_expands_contacts_and_levels(tmp_path):
    from verify.campaign import load_campaign

    f = tmp_path / "v.toml"
    f.write_text('[campaign]\nname = "v"\n[systems]\nbaseline = true\n[run]\nspeeds_kmh = [200.0, 250.0]\n'
                 'contacts = ["linear", "hertz"]\nirregularity_scales = [1.0, 4.0]\nseeds = [1]\n')
    camp = load_campaign(f)
    assert len(camp.tasks) == 2 * 2 * 2
    import tomllib

    for spec in camp.tasks.values():
        a_v = tomllib.loads(spec["system_toml"])["irregularity"]["A_v"]
        base = 4.032e-7 if spec["irregularity_scale"] == 1.0 else 4 * 4.032e-7
        assert a_v == pytest.approx(base, rel=1e-12)
        # linear tasks keep the configuration (and so the key) they had before the contact factor existed
        assert ("contact" in spec["config"]) == (spec["config"].get("contact") == "hertz")
    packaged = load_campaign("validity.toml")
    assert len(packaged.tasks) == 5 * 6 * 2
    assert all(s["config"]["contact"] == "hertz" and s["config"]["mode"] == "fixed" for s in packaged.tasks.values())


# --- verify compare of a Hertz log: both spectra, the safety verdicts, the report section ---------------

def test_compare_a_hertz_log(tmp_path, baseline):
    """A 6 s Hertz log at the baseline level (no separation: dQ/Q RMS 0.1): the equivalent stiffness is within
    0.2 % of kh (docs/contact.md: k_eq/kh = 0.9990 at A_v x 1), so both predictions judge the contact forces
    alike, and every measured separation figure is zero with an interval that holds the (tiny) predictions."""
    from timesim.run import RunConfig, run
    from verify.cli import main

    log = tmp_path / "fixed.mcap"
    run(baseline, RunConfig(mode="fixed", duration=6.0, seed=3, ramp=0.5, settle=0.5, contact="hertz"), log,
        progress=False)
    out = tmp_path / "out"
    assert main(["compare", str(log), "--fmin", "8", "--no-rrd", "--out", str(out)]) in (0, 1)
    s = json.loads((out / "summary.json").read_text())
    import jsonschema  # a Hertz summary is a railvib-verify/1 summary (docs/summary.schema.json)

    schema = json.loads((Path(__file__).resolve().parents[2] / "docs" / "summary.schema.json").read_text())
    jsonschema.validate(s, schema, cls=jsonschema.Draft202012Validator)
    con = s["modes"]["fixed"]["contact"]
    assert con["law"] == "hertz"
    eq = con["equivalent"]
    assert all(0.998 < k <= 1.0 for k in eq["k_ratio"]) and eq["closure"] == "force"
    lin = s["modes"]["fixed"]["channels"]
    for j in range(1, 5):
        name = f"contact{j}.force"
        assert lin[name]["passed"] and eq["channels"][name]["passed"]
        w = con["safety"]["wheels"][str(j)]
        sep = next(r for r in w["figures"] if r["figure"] == "time in separation")
        assert sep["measured"] == 0.0 and sep["linear_verdict"] == "inside" and sep["equivalent_verdict"] == "inside"
        assert w["measured"]["n_separations"] == 0
        assert 0.9 < w["largest"]["ratio_to_linear"] < 1.1  # no impact: the largest force is the Gaussian one's
    html = (out / "report.html").read_text()
    assert 'id="running-safety"' in html and "running safety, wheel 1" in html
    assert "against the equivalent linearisation (force closure" in html
