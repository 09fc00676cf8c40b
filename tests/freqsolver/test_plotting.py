"""Figures laid out like the paper's: panel scales, units, one line per case, force in 10^6 N^2/Hz."""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver import solve
from freqsolver.solver import default_frequencies
from freqsolver.study import load_studies, run_study

plotting = pytest.importorskip("freqsolver.plotting")


@pytest.fixture(scope="module")
def track_damping(baseline):
    st = load_studies()["track_damping"]
    return st, run_study(st, baseline, f=default_frequencies(n=150))


def test_paper_figure_layout(track_damping):
    st, pairs = track_damping
    fig = plotting.paper_figure(st, pairs)
    try:
        a, b, c, d = fig.axes
        assert [ax.get_xscale() for ax in fig.axes] == ["log", "log", "linear", "linear"]
        assert [ax.get_yscale() for ax in fig.axes] == ["log", "log", "linear", "linear"]
        assert a.get_xlim() == pytest.approx((0.2, 100.0)) and c.get_xlim() == pytest.approx((0.0, 100.0))
        for ax in fig.axes:
            assert [t.get_text() for t in ax.get_legend().get_texts()] == ["Case 1", "Case 2", "Case 3", "Case 4"]
            assert ax.get_xlabel() == "Frequency f [Hz]"
        assert a.get_ylabel() == "PSD [(m/s$^{2}$)$^{2}$/Hz]"
        assert c.get_ylabel() == "PSD [10$^{6}$ N$^{2}$/Hz]"
        # panel (c) is the wheel-1 force in units of 10^6 N^2/Hz, panel (d) the rail under wheel 1
        np.testing.assert_allclose(c.lines[2].get_ydata(), pairs[2][1].psd("contact1.force") / 1e6)
        np.testing.assert_allclose(d.lines[0].get_ydata(), pairs[0][1].psd("rail1.acc"))
        np.testing.assert_allclose(b.lines[3].get_ydata(), pairs[3][1].psd("bogie1.bounce.acc"))
        assert "Fig. 9" in fig._suptitle.get_text()
    finally:
        plotting.close(fig)


def test_baseline_figure_panels(baseline):
    res = solve(baseline, speed_kmh=250.0, f=default_frequencies(n=150))
    fig = plotting.baseline_figure(res)
    try:
        a, b, c, d = fig.axes
        legends = [[t.get_text() for t in ax.get_legend().get_texts()] for ax in fig.axes]
        assert legends == [["Wheelset", "Bogie", "Car body"], ["Bogie", "Car body"], ["Wheel 1"],
                           ["Rail", "Sleeper", "Ballast"]]
        assert b.get_ylabel() == "PSD [(rad/s$^{2}$)$^{2}$/Hz]"  # pitch in rad, not m as the paper's label
        np.testing.assert_allclose(b.lines[1].get_ydata(), res.psd("carbody.pitch.acc"))
        np.testing.assert_allclose(d.lines[2].get_ydata(), res.psd("ballast1.acc"))
        # log panels show 9 decades below the highest line; linear panels start at 0
        top = max(res.psd("wheelset1.bounce.acc").max(), res.psd("bogie1.bounce.acc").max())
        assert a.get_ylim() == pytest.approx((top * 1e-9, top * 3))
        assert c.get_ylim()[0] == 0.0
    finally:
        plotting.close(fig)


def test_plot_psds_labels_and_mixed_units(baseline):
    f = default_frequencies(n=100)
    r1, r2 = solve(baseline, speed_kmh=250.0, f=f), solve(baseline, speed_kmh=150.0, f=f)
    ax = plotting.plot_psds([r1, r2], ["rail1.acc"])
    try:
        assert [t.get_text() for t in ax.get_legend().get_texts()] == ["250 km/h", "150 km/h"]
    finally:
        plotting.close(ax.figure)
    ax = r1.plot()  # RandomResponse.plot: force and accelerations on one axes
    try:
        assert ax.get_ylabel() == "PSD (mixed units, see legend)"
        # every line keeps its own top 9 decades in view (the car body peak is ~1e9 below the force peak)
        assert ax.get_ylim()[0] <= r1.psd("carbody.bounce.acc").max() * 1e-9 * (1 + 1e-12)
    finally:
        plotting.close(ax.figure)
    with pytest.raises(ValueError, match="labels"):
        plotting.plot_psds([r1], ["rail1.acc"], labels=["a", "b"])
