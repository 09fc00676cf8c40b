"""The twin's check of the audit (verify.twin_audit): the paired band-change estimator against exact answers.

Analytic model -> synthesise -> estimate: two records are white Gaussian noise through two known filters
(scipy.signal), the same noise in both, so the band change and its sampling spread are those of a pair of
twin runs driven by one irregularity. The exact expected Welch bin power of filtered white noise is
``sum_tau r(tau) c_w(tau) exp(-2 pi i f_j tau / fs)`` (output autocorrelation ``r`` from the impulse
response, window lag product ``c_w``): the truth the estimator must cover.
"""

import math

import numpy as np
import pytest
from scipy import signal as ss
from scipy import stats

from freqsolver.errors import ModelInputError
from verify.bands import Band, band_bins
from verify.twin_audit import TWIN_CHECKS, check_pairs, paired_band_change
from verify.welch import WelchSettings

FS, N = 200.0, 512
SETTINGS = WelchSettings(fs=FS, nperseg=N, noverlap=N // 2)
REF = ss.butter(2, [8, 30], btype="bandpass", fs=FS)
IDE = ss.butter(2, [10, 25], btype="bandpass", fs=FS)
BANDS = [Band(fc=12.5, f1=11.2, f2=14.1), Band(fc=20.0, f1=17.8, f2=22.4), Band(fc=31.5, f1=28.2, f2=35.5)]


def _expected_band(ba, band) -> float:
    """Exact expected Welch band power (up to a common factor) of white noise through filter ``ba``."""
    h = ss.lfilter(*ba, np.r_[1.0, np.zeros(8191)])  # the poles lie inside |z| < 0.9: the tail is < 1e-300
    r = np.correlate(h, h, "full")[h.size - N:h.size + N - 1]  # lags -(N-1) .. N-1
    w = ss.get_window("hann", N)
    cw = np.correlate(w, w, "full")
    tau = np.arange(-(N - 1), N)
    j0, j1, _, _ = band_bins(SETTINGS, band)
    fj = np.arange(j0, j1 + 1) * SETTINGS.df
    return float(np.sum(np.real(np.exp(-2j * np.pi * np.outer(fj, tau) / FS) @ (r * cw))))


TRUTH = np.array([10 * math.log10(_expected_band(IDE, b) / _expected_band(REF, b)) for b in BANDS])


def _pair(seed: int, n_seg: int):
    n = N // 2 * (n_seg + 1)
    u = np.random.default_rng(seed).standard_normal(n + 2000)
    return ss.lfilter(*REF, u)[2000:], ss.lfilter(*IDE, u)[2000:]


def test_identical_records_and_a_pure_gain_are_exact():
    x, _ = _pair(0, 9)
    db, lo, hi, B, _ = paired_band_change(x, x, SETTINGS, BANDS, 0.99)
    assert B == 4 and np.all(db == 0) and np.all(lo == 0) and np.all(hi == 0)
    db, lo, hi, _, _ = paired_band_change(x, 3.0 * x, SETTINGS, BANDS, 0.99)
    np.testing.assert_allclose(db, 20 * math.log10(3.0), rtol=1e-12)  # a gain constant over every bin: no spread
    np.testing.assert_allclose(hi - lo, 0.0, atol=1e-9)


def _coverage(seeds, confidence: float, n_seg: int = 17, old_rule: bool = False) -> tuple[int, int]:
    """Draws (seeds x bands) whose interval holds the exact change, and their number; ``old_rule``: the
    t_{B-1} quantile the interval used before issue 16."""
    import verify.twin_audit as ta

    dof = ta._jackknife_dof
    if old_rule:
        ta._jackknife_dof = lambda u, n_blocks, block: float(n_blocks - 1)
    try:
        hits, n = 0, 0
        for seed in seeds:
            x, y = _pair(seed, n_seg)
            _, lo, hi, _, _ = paired_band_change(x, y, SETTINGS, BANDS, confidence)
            hits += int(np.sum((lo <= TRUTH) & (TRUTH <= hi)))
            n += len(BANDS)
    finally:
        ta._jackknife_dof = dof
    return hits, n


@pytest.mark.parametrize("confidence", [0.90, 0.99])
def test_the_jackknife_interval_covers_the_exact_change_at_its_level(confidence):
    # 17 segments -> 8 blocks of 2 (the segments overlap by half): the t_nu jackknife interval. The
    # acceptance limits are the binomial's central 99.9 % for 3 bands x 600 seeds treated as independent
    # draws (the bands are nearly so: their bins do not overlap): 90 % +- 2.3 %, 99 % +- 0.8 %. Measured
    # with 4000 seeds (`python tests/verify/test_twin_audit.py`, docs/audit.md): 90.35 % and 98.85 %; the
    # old t_{B-1} rule 89.71 % and 98.65 % (its 99 % shortfall needs ~10^4 draws to show).
    hits, n = _coverage(range(600), confidence)
    k_lo, k_hi = stats.binom.ppf([0.0005, 0.9995], n, confidence)
    assert k_lo <= hits <= k_hi, (hits / n, k_lo / n, k_hi / n)


def test_the_degrees_of_freedom_are_satterthwaites_for_the_block_kurtosis():
    from verify.twin_audit import _jackknife_dof

    # a three-point distribution {-1, 0 (6 times), +1}: excess kurtosis 1/(2/8) - 3 = 1 exactly; the G2
    # small-sample factor is 1 + O(1/n) at n = 8000. Blocks of 2 -> kappa = 1/2; B = 8:
    # nu = 2 / (2/7 + 0.5/8) = 5.74
    u = np.tile([1.0, -1.0, 0, 0, 0, 0, 0, 0], 1000)
    np.testing.assert_allclose(_jackknife_dof(u, 8, 2), 2 / (2 / 7 + 0.5 / 8), rtol=1e-3)
    assert _jackknife_dof(np.tile([1.0, -1.0], 50), 8, 2) == 7.0  # platykurtic (-2): clipped, B - 1
    assert _jackknife_dof(np.zeros(17), 8, 2) == 7.0  # identical records: no spread, B - 1


def test_long_records_are_unbiased_and_their_interval_matches_the_spread():
    # 65 segments, 120 seeds: the mean change is the exact one within 4 standard errors of the mean, and the
    # mean 90 % half-width equals t(31) x the seeds' standard deviation within 25 % (the sd's own sampling
    # error over 120 seeds is ~7 %; the jackknife's bias for a ratio is O(1/B)).
    d, half = [], []
    for seed in range(120):
        x, y = _pair(1000 + seed, 65)
        db, lo, hi, B, _ = paired_band_change(x, y, SETTINGS, BANDS, 0.90)
        d.append(db)
        half.append((hi - lo) / 2)
    d = np.array(d)
    sd = d.std(axis=0, ddof=1)
    assert np.all(np.abs(d.mean(axis=0) - TRUTH) < 4 * sd / math.sqrt(len(d)))
    np.testing.assert_allclose(np.mean(half, axis=0), stats.t.ppf(0.95, B - 1) * sd, rtol=0.25)


def test_too_few_blocks_give_no_interval_and_bad_input_is_refused():
    x, y = _pair(3, 3)  # 3 segments -> 1 block: a change but no interval
    db, lo, hi, B, _ = paired_band_change(x, y, SETTINGS, BANDS, 0.9)
    assert B == 1 and np.all(np.isfinite(db)) and np.all(np.isnan(lo)) and np.all(np.isnan(hi))
    with pytest.raises(ModelInputError, match="confidence"):
        paired_band_change(x, y, SETTINGS, BANDS, 1.5)
    with pytest.raises(ModelInputError, match="checks"):
        check_pairs(["fe_rail"])
    assert check_pairs(["linear_contact", "linear_contact"]) == ("linear_contact",)
    assert set(TWIN_CHECKS) == {"euler_bernoulli_rail", "linear_contact", "stationary_frame"}


def test_frame_rows_invert_the_moving_vs_fixed_table_and_the_report_shows_them():
    from verify.report import _audit_twin_table
    from verify.twin_audit import AGREE_ABS_DB, AGREE_REL, frame_rows

    mvf = {"rail1.acc": {"bands": [
        {"fc": 50.0, "ratio_moving_over_fixed": 2.0, "ci_lo": 1.5, "ci_hi": 3.0, "predicted": 2.5},
        {"fc": 63.0, "ratio_moving_over_fixed": 1.0, "ci_lo": 0.99, "ci_hi": 1.01, "predicted": 1.1}]}}
    rows = frame_rows(mvf, ["rail1.acc", "carbody.bounce.acc"])
    assert len(rows) == 2 and rows[0]["idealisation"] == "stationary_frame"
    r = rows[0]  # fixed over moving: every figure is -10 log10 of the moving-over-fixed one, the ends swapped
    assert r["measured_db"] == -10 * math.log10(2.0) and r["predicted_db"] == -10 * math.log10(2.5)
    assert (r["ci_lo_db"], r["ci_hi_db"]) == (-10 * math.log10(3.0), -10 * math.log10(1.5))
    assert r["inside"] and r["agrees"]
    # 63 Hz: predicted -0.414 dB, interval [-0.043, +0.044] dB; the tolerance 0.1 x 0.414 + 0.01 = 0.051 dB
    # does not reach it
    r = rows[1]
    tol = AGREE_REL * abs(r["predicted_db"]) + AGREE_ABS_DB
    assert not r["inside"] and not r["agrees"] and r["predicted_db"] < r["ci_lo_db"] - tol
    html = _audit_twin_table({"speeds_kmh": [250.0], "twin": rows})
    assert "rail1.acc" in html and "1 of 2" in html and html.count("<tr>") == 2  # header + one channel


def test_frame_rows_use_the_input_normalised_ratio_where_the_table_has_it():
    from verify.twin_audit import frame_rows

    mvf = {"rail1.acc": {"bands": [{"fc": 1.58, "ratio_moving_over_fixed": 2.08, "ci_lo": 1.24, "ci_hi": 3.76,
                                    "predicted": 1.0,
                                    "normalised": {"ratio": 1.04, "ci_lo": 0.81, "ci_hi": 1.35, "predicted": 1.0}}]}}
    (r,) = frame_rows(mvf, ["rail1.acc"])
    assert r["measured_db"] == -10 * math.log10(1.04) and r["ci_lo_db"] == -10 * math.log10(1.35)
    assert r["predicted_db"] == 0.0 and r["inside"]  # the raw 2.08 [1.24, 3.76] would have missed the 1.0


@pytest.mark.parametrize("argv, field", [
    (["--checks", "fe_rail"], "checks"), (["--duration", "5"], "--duration"),
    (["--irregularity-scale", "0"], "--irregularity-scale"), (["--speed-kmh", "-3"], "--speed-kmh"),
    # a run the twin refuses (Hertz on the Timoshenko rail) is refused before the first run, not after two
    (["--set", "track.rail_model=timoshenko", "--checks", "euler_bernoulli_rail,linear_contact"], "contact")])
def test_cli_refuses_bad_input_before_any_run(tmp_path, capsys, argv, field):
    from verify.cli import main

    out = tmp_path / "aud"
    assert main(["audit", *argv, "--out", str(out), "--no-progress"]) == 2
    assert field in capsys.readouterr().err and not out.exists()


if __name__ == "__main__":  # the coverage figures of docs/audit.md: 4000 seeds x 3 bands, ~1 min
    for n_seg in (9, 17, 33):
        for conf in (0.90, 0.99):
            for old in (True, False):
                k, m = _coverage(range(4000), conf, n_seg, old)
                lo, hi = stats.beta.ppf([0.025, 0.975], [k, k + 1], [m - k + 1, m - k])
                print(f"{n_seg} segments, {conf:.0%}, {'t_(B-1)' if old else 't_nu   '}: {k}/{m} = {k / m:.2%} "
                      f"(95 % Clopper-Pearson {lo:.2%} - {hi:.2%})", flush=True)
