"""verify: cross-validation of the frequency-domain solver against the Exudyn time-domain twin.

Welch PSDs of MCAP logs against the analytic spectra with intervals right
for the synthesis method, reports, Rerun recordings and a regression suite.

>>> from verify import assert_psd_agrees  # doctest: +SKIP
"""

from .testing import assert_psd_agrees

__all__ = ["assert_psd_agrees"]
