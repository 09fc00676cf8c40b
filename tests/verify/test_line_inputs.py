"""verify.moving_frame.fit_line_with_inputs: a line under a strong random background that the logged inputs explain.

Four inputs are one white profile seen at four delays (the wheels), the channel their sum through four
different filters, plus a weak independent noise and a line of known amplitude at 46.3 Hz. Seeded.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal, stats

from verify.moving_frame import fit_line_with_inputs, fit_lines, line_interval, window_enbw

FS, N, F0, AMP = 400.0, 6000, 46.3, 0.05
DELAYS = (0, 36, 310, 346)  # samples: wheel spacing / speed
FILTERS = [signal.butter(2, fc, fs=FS) for fc in (30.0, 35.0, 40.0, 45.0)]
NOISE = 0.003  # independent noise std: what no input explains


def _record(seed: int):
    rng = np.random.default_rng(seed)
    p = rng.standard_normal(N + 400)
    xs = [p[400 - d:400 - d + N] for d in DELAYS]
    y = sum(signal.lfilter(*f, p)[400 - d:400 - d + N] for f, d in zip(FILTERS, DELAYS))
    t = np.arange(N) / FS
    y = y + AMP * np.cos(2 * np.pi * F0 * t + rng.uniform(0, 2 * np.pi)) + NOISE * rng.standard_normal(N)
    return y, xs


def test_interval_covers_at_the_claimed_rate_and_is_far_narrower():
    """Over 60 seeds the 90 % interval of |A_est| under the true amplitude holds the joint estimate at least
    at the claimed rate and not far above it (misses inside the two-sided 99.9 % binomial limits), while it
    is > 10 times narrower than the per-channel fit's interval from the full background."""
    confidence, seeds = 0.9, 60
    T, enbw = N / FS, window_enbw("hann", N)
    miss, ratios = 0, []
    for seed in range(seeds):
        y, xs = _record(seed)
        jf = fit_line_with_inputs(y, FS, F0, xs)
        lo, hi = line_interval(AMP, jf.S_eff, T, confidence, enbw, jf.dof)
        miss += not lo <= abs(jf.amplitude) <= hi
        lo1, hi1 = line_interval(AMP, jf.S_background, T, confidence, enbw)
        ratios.append((hi1 - lo1) / (hi - lo))
    k_lo, k_hi = stats.binom.ppf([0.0005, 0.9995], seeds, 1 - confidence)
    print(f"line interval misses {miss} of {seeds}, limits [{k_lo:.0f}, {k_hi:.0f}]; width ratio {np.median(ratios):.0f}")
    assert k_lo <= miss <= k_hi, (miss, k_lo, k_hi)
    assert np.median(ratios) > 10, np.median(ratios)


def test_joint_estimate_is_unbiased_where_the_single_fit_scatters():
    """The joint amplitude's error over seeds is centred (< 1 % bias) and its spread is what S_eff says."""
    T, enbw = N / FS, window_enbw("hann", N)
    err, sd_pred, single = [], [], []
    for seed in range(25):
        y, xs = _record(100 + seed)
        jf = fit_line_with_inputs(y, FS, F0, xs)
        err.append(abs(jf.amplitude) / AMP - 1)
        sd_pred.append(np.sqrt(jf.S_eff * enbw / T) / AMP)  # each quadrature's sd, relative
        single.append(abs(fit_lines(y, FS, np.array([F0]))[0][0]) / AMP - 1)
    assert abs(np.mean(err)) < 0.01
    assert 0.6 < np.std(err) / np.mean(sd_pred) < 1.5
    assert np.std(single) > 5 * np.std(err)


def test_bad_input_is_refused():
    y, xs = _record(0)
    with pytest.raises(ValueError, match="samples"):
        fit_line_with_inputs(y, FS, F0, [xs[0][:-1]])
    with pytest.raises(ValueError, match="inside"):
        fit_line_with_inputs(y, FS, FS / 2 - 1.0, xs)
