"""Third-octave bands are defined once (freqsolver.spectral.third_octave); verify.bands wraps them bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver import sweep
from freqsolver.errors import ModelInputError
from freqsolver.spectral import nominal_frequency, third_octave
from verify import bands


@pytest.mark.parametrize("f_range", [(1.0, 80.0), (0.5, 200.0)])
@pytest.mark.parametrize("rule", ["centres", "edges"])
def test_verify_bands_are_the_core_bands_bit_for_bit(f_range, rule):
    core = third_octave(*f_range, rule=rule)
    wrapped = np.array([(b.fc, b.f1, b.f2) for b in bands.third_octave_bands(*f_range, rule=rule)])
    assert wrapped.shape == core.shape and np.array_equal(wrapped, core)  # the same bits, not approximately
    assert [b.nominal for b in bands.third_octave_bands(*f_range, rule=rule)] == [nominal_frequency(fc) for fc in core[:, 0]]
    assert sweep.third_octave is third_octave and bands.nominal_frequency is nominal_frequency


def test_bands_follow_iec_61260():
    """Independent of the code: the IEC nominal series, the 10^(1/10) band ratio, the rule of each selection."""
    c = third_octave(1.0, 80.0)
    nominal = [1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8, 10, 12.5, 16, 20, 25, 31.5, 40, 50, 63, 80]
    assert [nominal_frequency(fc) for fc in c[:, 0]] == nominal
    # fc = 1000 10^(n/10) for n = -30 .. -11 (numpy's vectorised power may differ by 1 ulp: 2.2e-16),
    # edges at fc 10^(-+1/20): adjacent bands share an edge up to the roundings of pow and two products
    # on each side (<= 3 ulp each, 1e-15 together)
    np.testing.assert_allclose(c[:, 0], 1000.0 * 10.0 ** (np.arange(-30, -10) / 10), rtol=4e-16, atol=0)
    np.testing.assert_allclose(c[:, 2] / c[:, 1], 10 ** 0.1, rtol=1e-15, atol=0)
    np.testing.assert_allclose(c[1:, 1], c[:-1, 2], rtol=1e-15, atol=0)
    e = third_octave(1.0, 80.0, rule="edges")  # fully inside 1-80 Hz: 1.25 (1.12-1.41) ... 63 (56.2-70.8) Hz
    assert [nominal_frequency(fc) for fc in e[:, 0]] == nominal[1:-1]
    assert e[0, 1] >= 1.0 and e[-1, 2] <= 80.0 and c[0, 1] < 1.0 and c[-1, 2] > 80.0


@pytest.mark.parametrize("f_range", [(0.0, 80.0), (10.0, 5.0), (1.0, float("inf")), (float("nan"), 10.0)])
def test_bad_range_is_refused(f_range):
    with pytest.raises(ModelInputError):
        third_octave(*f_range)
