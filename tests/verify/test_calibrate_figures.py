"""Coverage of the figures other than band power (verify.calibrate_figures), seeded and small.

Acceptance: the covered count k of n records lies in the binomial acceptance region of the nominal level p,
[binom.ppf(5e-5, n, p), binom.isf(5e-5, n, p)] (two-sided tail 1e-4 when the interval is right: the records
are independent draws, one synthesis each).
"""

from __future__ import annotations

import csv

import pytest
import scipy.stats as st

from verify import calibrate_figures as F


def _region(n, p, tail=1e-4):
    return st.binom.ppf(tail / 2, n, p), st.binom.isf(tail / 2, n, p)


@pytest.fixture(scope="module")
def gaussian_osc3():
    return F.figure_coverage("gaussian", 20.0, 300, seed=4, confidences=(0.90, 0.99), channels=("osc3",),
                             figures=("rms", "wb_rms", "cc_p95", "maximum", "minimum", "line_amp"), max_fits=150)


def test_gaussian_figures_cover_their_level(gaussian_osc3):
    """Gaussian logs, 20 s, the narrow-band osc3 channel: RMS, Wb RMS, Cc P95 (3 windows of 5 s), the maxima
    (Vanmarcke) and the fitted line amplitude each cover 90 % and 99 % within the binomial acceptance region."""
    assert {c.figure for c in gaussian_osc3} == {"rms", "wb_rms", "cc_p95", "maximum", "minimum", "line_amp"}
    for c in gaussian_osc3:
        assert c.n == (150 if c.figure == "line_amp" else 300)
        lo, hi = _region(c.n, c.confidence)
        assert lo <= c.covered <= hi, c


def test_random_phase_rms_is_conservative_and_maxima_of_a_bimodal_spectrum_under_cover():
    """Random phase: the record mean square's variance is smaller than the Gaussian one the interval uses, so
    the RMS interval over-covers (k above the region's lower end, here all 600 records at 90 %: the
    random-phase variance of the mean square is ~0 for 150+ lines of fixed amplitude). The osc40 channel
    (a 1-2 Hz swell plus the 40 Hz resonance) is where Vanmarcke's law fails: its 90 % maxima interval covers
    ~80 % (measured 77.8-82.0 % on 400-600 records, docs/verify.md), below the acceptance region."""
    cells = F.figure_coverage("random_phase", 20.0, 600, seed=5, confidences=(0.90,), channels=("osc40",),
                              figures=("rms", "maximum"))
    by = {c.figure: c for c in cells}
    assert by["rms"].covered == 600
    lo, _ = _region(600, 0.90)
    assert by["maximum"].covered < lo, by["maximum"]


@pytest.mark.parametrize("method, channel", [("gaussian", "osc3"), ("random_phase", "osc40")])
def test_line_amplitude_fitted_with_the_inputs_covers_its_level(method, channel):
    """The line fitted jointly with the logged input (the moving-frame check's fit), judged against the probe
    lines' S_eff and dof, covers 90 % and 99 % within the binomial acceptance region on 10 s records (the
    old S_eff, the residual PSD measured beside the line, covered 66-82 % at 90 %: below the region's
    lower end of 94 of 120)."""
    cells = F.figure_coverage(method, 10.0, 120, seed=6, confidences=(0.90, 0.99), channels=(channel,),
                              figures=("line_amp_inputs",), max_fits=120)
    assert len(cells) == 2
    for c in cells:
        lo, hi = _region(c.n, c.confidence)
        assert c.n == 120 and lo <= c.covered <= hi, (c, lo, hi)


def test_pool_table_and_notes():
    """Pooling adds the counts over channels; a figure with no trial has a note and a '-' row; 10 s records
    leave one Cc window (not judged)."""
    cells = [F.FigureCell("rms", "gaussian", 20.0, 0.9, "osc3", 100, 91), F.FigureCell("rms", "gaussian", 20.0, 0.9,
                                                                                       "osc40", 50, 44)]
    p, = F.pool(cells)
    assert (p.n, p.covered, p.channel) == (150, 135, "all") and p.consistent
    c, = F.figure_coverage("gaussian", 10.0, 2, seed=1, confidences=(0.9,), channels=("osc3",), figures=("cc_p95",))
    assert c.n == 0 and "1 window" in c.note and c.consistent is None
    txt = F.format_figure_table([p, c])
    assert "90.00%" in txt and "not judged" in txt


def test_calibrate_command_writes_figures_csv(tmp_path, capsys):
    """`verify calibrate` writes figures.csv: one row per (figure, channel, method, length, level) plus the
    pooled rows, counts that add up; --no-figures writes none."""
    from verify.cli import main

    rc = main(["calibrate", "--records", "3", "--durations", "20", "--levels", "0.9", "--no-progress",
               "--method", "gaussian", "--fits", "2", "--out", str(tmp_path / "c")])
    assert rc == 0
    assert "line_amp" in capsys.readouterr().out
    rows = list(csv.DictReader(open(tmp_path / "c" / "figures.csv")))
    per = [r for r in rows if r["channel"] != "all"]
    assert len(per) == len(F.FIGURES) * 3 and len(rows) == len(per) + len(F.FIGURES)
    for r in rows:
        assert 0 <= int(r["covered"]) <= int(r["n"])
    assert sum(int(r["n"]) for r in per if r["figure"] == "rms") == 9
    assert sum(int(r["n"]) for r in per if r["figure"] == "line_amp") == 6
    rc = main(["calibrate", "--records", "2", "--durations", "10", "--levels", "0.9", "--no-progress",
               "--method", "gaussian", "--no-figures", "--out", str(tmp_path / "d")])
    assert rc == 0 and not (tmp_path / "d" / "figures.csv").exists()


def test_calibrate_bad_fits_is_a_clear_error(capsys):
    """A negative --fits is exit 2 with a message naming the option, the value and what is allowed."""
    from verify.cli import main

    assert main(["calibrate", "--fits", "-1", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--fits" in err and "-1" in err and ">= 0" in err
