"""End to end: a short `verify run` passes in fixed mode, and its outputs are complete.

Short records (a few seconds) keep this in the suite's budget; the compared
range starts at 4 Hz so that every third-octave band holds several Welch bins
and enough segments (the production default is 60 s from 1 Hz).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from freqsolver import load_system
from verify.cli import main
from verify.pipeline import VerifyConfig, allowed_failures, run_verification

SCHEMA = Path(__file__).resolve().parents[2] / "docs" / "summary.schema.json"


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("verify")
    cfg = VerifyConfig(modes=("fixed", "moving"), durations={"fixed": 12.0, "moving": 3.0}, seed=2,
                       f_range=(4.0, 80.0), progress=False)
    summary = run_verification(load_system(), cfg, out)
    return out, summary


def test_fixed_mode_validation_passes(short_run):
    out, summary = short_run
    fixed = summary["modes"]["fixed"]
    assert fixed["passed"], [(c, v["n_failed"]) for c, v in fixed["channels"].items() if not v["passed"]]
    assert summary["exit"]["fixed_passed"]
    # the RMS over the compared range agrees within its own interval for the key channels
    for name in ("contact1.force", "rail1.acc", "bogie1.bounce.acc", "wheelset2.bounce.acc"):
        c = fixed["channels"][name]
        assert c["rms_ratio_ci"][0] <= 1.0 <= c["rms_ratio_ci"][1], (name, c["rms_ratio"], c["rms_ratio_ci"])


def test_moving_mode_is_judged_against_the_moving_frame(short_run):
    """The moving log gets a real verdict that gates the exit: against the moving-frame spectra it
    passes like fixed mode (against the stationary ones 25 of 58 channels passed at 250 km/h)."""
    out, summary = short_run
    mv = summary["modes"]["moving"]
    assert mv["analytic"].startswith("moving frame")
    # This 3 s record (Welch segments of 1024 samples) is too short for the car body's displacement: its
    # PSD falls ~8 decades over 4-80 Hz, and the Hann window's leakage of the 1-4 Hz motion fills the
    # upper bands (ratios 5-300 there). In the default 20 s run (8192-sample segments) they pass 20/20.
    leak = {"carbody.bounce.disp", "carbody.pitch.disp"}
    bad = [(c, v["n_failed"]) for c, v in mv["channels"].items() if not v["passed"] and c not in leak]
    assert not bad, bad
    assert summary["exit"]["fixed_passed"] and summary["exit"]["moving_passed"] == mv["passed"]
    # at 250 km/h f_s = 115.7 Hz is above the compared range: no line to remove
    assert mv["lines"]["f_hz"] == [] and mv["lines"]["n_checked"] == 0
    with np.load(out / "spectra.npz", allow_pickle=False) as d:
        st, mf = d["analytic/contact4.force"], d["analytic_moving/contact4.force"]
        f = d["analytic_f"]
    band = (f > 45) & (f < 56)  # the trailing wheel's force near the track resonance: 0.16 x stationary
    assert 0.1 < np.trapezoid(mf[band], f[band]) / np.trapezoid(st[band], f[band]) < 0.25
    err = mv["stationary_error"]
    assert err["speeds_kmh"] == [100.0, 150.0, 200.0, 250.0, 300.0]
    assert max(err["max_db"]["contact4.force"]) > 6.0  # up to 8 dB at 250 km/h (issue 7's measurement)


def test_transfer_functions_agree_tightly(short_run):
    """The log's own input as reference removes its sampling scatter: the solvers agree
    to ~1 % where the coherence is high (leakage bias of the estimator remains)."""
    _, summary = short_run
    tr = summary["modes"]["fixed"]["transfer"]
    for name in ("contact1.force", "rail1.disp", "sleeper1.disp", "wheelset1.bounce.disp", "bogie1.bounce.disp"):
        assert abs(tr[name]["median_abs_ratio"] - 1) < 0.01, (name, tr[name])
        assert tr[name]["p95_phase_rad"] < 0.05, (name, tr[name])


def test_outputs_exist_and_are_consistent(short_run):
    out, summary = short_run
    for f in ("fixed.mcap", "moving.mcap", "summary.json", "spectra.npz", "report.html", "recording.rrd"):
        assert (out / f).exists() and (out / f).stat().st_size > 0, f
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["format"] == "railvib-verify/1" and set(on_disk["modes"]) == {"fixed", "moving"}
    with np.load(out / "spectra.npz", allow_pickle=False) as d:
        assert "analytic/contact1.force" in d.files and "fixed/contact1.force/psd" in d.files
        assert "moving/rail1.acc/ci_hi" in d.files
    mvf = summary["moving_vs_fixed"]
    assert "contact1.force" in mvf and isinstance(mvf["contact1.force"]["statement"], str)
    # each band carries the solvers' prediction of the same ratio: trailing wheel at 50 Hz, 0.158 (-8 dB)
    b50 = next(b for b in mvf["contact4.force"]["bands"] if abs(b["fc"] - 50.1) < 0.1)
    assert 0.1 < b50["predicted"] < 0.25 and "moving frame / stationary there" in mvf["contact4.force"]["statement"]
    # the statement says how many bands the moving frame explains and how many differences chance allows
    for ch in ("contact1.force", "contact4.force", "carbody.bounce.acc"):
        st, bands = mvf[ch]["statement"], mvf[ch]["bands"]
        # the verdict rests on the input-normalised ratio (verify/shared_input.py); the raw one is kept
        assert all("normalised" in b and "significant_raw" in b and "ratio_moving_over_fixed" in b for b in bands)
        assert mvf[ch]["normalised_by"] == ("irregularity1.disp" if ch.startswith(("contact1", "carbody"))
                                            else "irregularity4.disp")
        n_in = sum(b["normalised"]["ci_lo"] <= b["normalised"]["predicted"] <= b["normalised"]["ci_hi"] for b in bands)
        assert f"prediction lies inside the interval in {n_in} of {len(bands)} bands" in st, st
        if any(b["significant"] for b in bands):
            assert f"{len(bands) * 0.01:.1g} expected by chance at 99%" in st, st
    for key in ("freqsolver", "timesim_fixed", "read", "welch", "compare", "report", "rrd"):
        assert key in summary["timings_s"], key


def test_summary_of_both_modes_matches_the_schema_and_the_records(short_run):
    """The real fixed + moving summary validates against docs/summary.schema.json and reads into
    verify.summary's records, written again byte for byte."""
    import jsonschema

    from verify.summary import LinesSummary, read_summary

    out, summary = short_run
    text = (out / "summary.json").read_text()
    jsonschema.validate(json.loads(text), json.loads(SCHEMA.read_text()), cls=jsonschema.Draft202012Validator)
    s = read_summary(out / "summary.json")
    mv = s.modes["moving"]
    assert isinstance(mv.lines, LinesSummary) and mv.lines.n_checked == sum(len(c.lines) for c in mv.channels.values())
    assert mv.analytic.startswith("moving frame") and s.modes["fixed"].analytic.startswith("stationary")
    assert json.dumps(s.to_dict(), indent=1, allow_nan=True) == text


def test_allowed_failures_is_the_binomial_quantile():
    from scipy import stats

    k = allowed_failures(20, 0.99)
    assert stats.binom.sf(k, 20, 0.01) <= 1e-4 < stats.binom.sf(k - 1, 20, 0.01)


def test_compare_and_report_commands(short_run, tmp_path, capsys):
    out, _ = short_run
    assert main(["compare", str(out / "fixed.mcap"), "--fmin", "4", "--no-rrd", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "report.html").exists()
    assert main(["report", str(tmp_path)]) == 0
    text = capsys.readouterr().out
    assert "fixed mode: PASS" in text


@pytest.mark.parametrize("argv,fragment", [
    (["run", "--speed-kmh", "-1"], "--speed-kmh"),
    (["run", "--confidence", "1.5"], "--confidence"),
    (["run", "--fmin", "50", "--fmax", "10"], "fmin"),
    (["run", "--set", "vehicle.carbody.mass=0"], "vehicle.carbody.mass"),
    (["compare", "nope.mcap"], "nope.mcap"),
    (["report", "/nonexistent-dir"], "summary.json"),
    (["run", "--speed-kmh", "5000"], "critical speed 2745 km/h"),  # rejected before the fixed run starts
])
def test_bad_input_exit_2(argv, fragment, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def test_regress_command(capsys):
    assert main(["regress"]) == 0
    assert "PASS" in capsys.readouterr().out


def test_paper_command_writes_figures_claims_and_report(tmp_path, capsys):
    assert main(["paper", "--out", str(tmp_path)]) == 0
    for name in ("fig4_baseline.png", "fig9_track_damping.png", "claims.csv", "claims.json", "report.html"):
        assert (tmp_path / name).exists(), name
    html = (tmp_path / "report.html").read_text()
    assert "claim" in html.lower() and "speed" in html.lower()
    out = capsys.readouterr().out
    assert "59 of 73 claims hold" in out
    # its summary (no modes) is a railvib-verify/1 summary too
    from verify.summary import ABSENT, read_summary

    s = read_summary(tmp_path)
    assert s.modes == {} and s.paper["claims"] and s.created is ABSENT and s.exit.moving_passed is ABSENT
    import jsonschema

    jsonschema.validate(json.loads((tmp_path / "summary.json").read_text()), json.loads(SCHEMA.read_text()),
                        cls=jsonschema.Draft202012Validator)


def test_safety_figures_on_one_reused_figure_are_the_fresh_figures(short_run):
    """verify.plots.SafetyFigures (one figure redrawn per wheel, as the report draws them): the same PNG bytes
    as a fresh figure each."""
    from verify import plots

    _out, summary = short_run
    wheels = [(w, f"{m}, wheel {j}: ") for m in ("fixed", "moving")
              for j, w in summary["modes"][m]["contact"]["safety"]["wheels"].items()][:3]
    assert len(wheels) == 3
    figs = plots.SafetyFigures()
    for w, title in wheels:
        fig, axes = plots.new_figure(1, 3, size=(13.5, 3.7))
        plots.running_safety_plot(w, axes=axes, title=title)
        assert figs.png(w, title) == plots.figure_png(fig)
