"""A pytest-friendly assertion for users' own test suites.

Example
-------
::

    from verify.testing import assert_psd_agrees
    from verify.welch import settings_for, welch

    est = welch(x, settings_for(fs, 1.0, n_samples=x.size))
    assert_psd_agrees(est, lambda f: my_analytic_psd(f), f_range=(1, 80), confidence=0.99,
                      method="random_phase", line_spacing_hz=meta["line_spacing_hz"])

On failure an ``AssertionError`` lists the failing bands (centre, realised
span, ratio estimate/analytic and the interval of the true ratio); on success
the :class:`verify.compare.ChannelComparison` is returned for further checks.
"""

from __future__ import annotations

import numpy as np

from freqsolver.errors import ModelInputError

from .compare import ChannelComparison, analysis_frequencies, compare_channel, format_band_table
from .welch import SpectralEstimate

__all__ = ["assert_psd_agrees"]


def assert_psd_agrees(estimate: SpectralEstimate, analytic, *, bands=None, f_range=(1, 80),
                      confidence: float = 0.99, method: str = "gaussian", min_pass_rate: float = 1.0,
                      line_spacing_hz: float | None = None, line_band_hz=None,
                      channel: str = "") -> ChannelComparison:
    """Assert that a Welch estimate agrees with an analytic PSD band by band.

    Parameters
    ----------
    estimate : SpectralEstimate
        Welch estimate of one real signal (:func:`verify.welch.welch`).
    analytic : callable or tuple of ndarray
        ``analytic(f) -> psd`` [unit^2/Hz] (evaluated at
        :func:`verify.compare.analysis_frequencies`), or an ``(f, psd)`` pair on a
        grid covering the range (log-log interpolated).
    bands : sequence of Band or (f1, f2), or None
        Bands to test; None: the 1/3-octave bands inside ``f_range``.
    f_range : tuple of float
        Compared range [Hz] (bands when ``bands`` is None, RMS and log-spectral distance).
    confidence : float
        Two-sided confidence of each band's interval.
    method : {"gaussian", "random_phase"}
        Synthesis of the signal (the interval is made for its scatter).
    min_pass_rate : float
        Fraction of bands that must pass (default 1.0: all).
    line_spacing_hz : float or None
        Synthesis line spacing [Hz] (required for random phase).
    line_band_hz : tuple of float or None
        Synthesis band [Hz].
    channel : str
        Name used in the message.

    Returns
    -------
    ChannelComparison
        When the check passes.

    Raises
    ------
    AssertionError
        Naming the failing bands in a table.
    """
    f_range = (float(f_range[0]), float(f_range[1]))
    if callable(analytic):
        fa = analysis_frequencies(estimate.settings, f_range, line_spacing_hz=line_spacing_hz,
                                  line_band_hz=line_band_hz)
        Sa = np.asarray(analytic(fa), dtype=float)
    else:
        try:
            fa, Sa = (np.asarray(a, dtype=float) for a in analytic)
        except (TypeError, ValueError):
            raise ModelInputError("analytic", type(analytic).__name__, "a callable f -> psd or an (f, psd) pair") \
                from None
    res = compare_channel(estimate, fa, Sa, bands="third_octave" if bands is None else bands,
                          confidence=confidence, method=method, line_spacing_hz=line_spacing_hz,
                          min_pass_rate=min_pass_rate, f_range=f_range, channel=channel, line_band_hz=line_band_hz)
    if not res.passed:
        failed = res.failed_bands
        name = f"{channel}: " if channel else ""
        msg = (f"{name}PSD disagrees with the analytic spectrum in {len(failed)} of {len(res.bands)} bands "
               f"(pass rate {res.pass_rate:.3f} < {min_pass_rate:.3f}; method {method}, "
               f"{100 * confidence:.8g} % intervals of the true/analytic band-power ratio):\n"
               + format_band_table(failed)
               + f"\nRMS ratio {res.rms_ratio:.4f} [{res.rms_ratio_ci[0]:.4f}, {res.rms_ratio_ci[1]:.4f}] over "
                 f"{res.f_range[0]:.3g}-{res.f_range[1]:.3g} Hz; log-spectral distance "
                 f"{res.log_spectral_distance_db:.3f} dB")
        raise AssertionError(msg)
    return res
