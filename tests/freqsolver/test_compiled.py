"""The compiled stationary chain (freqsolver.compiled) equals the numpy reference to round-off.

The independent prediction is the numpy reference itself (``RAILVIB_NUMBA=0``). The two
evaluate the same formulas in the same order but not bit for bit (libm against numpy's
complex sqrt and division, ``x**3`` by products), so they differ by round-off amplified
by the chain's conditioning. That amplification is measured on the reference: moving the
support stiffness by one ulp changes the PSDs by up to 5.7e-12 of a channel's peak
(baseline, 2000 f), and the compiled chain differs by 5.0e-12. The tolerance,
1e-10 of each channel's peak, is ~20 such ulp-responses; a wrong term (a sign, a
transposed block) changes a channel by far more than that.
"""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver import load_system, solve
from freqsolver.channels import ALL_CHANNELS
from freqsolver.compiled import enabled

PEAK_RTOL = 1e-10  # of each channel's peak: ~20x the reference's own 1-ulp response (module docstring)
F = np.geomspace(0.2, 100.0, 400)


def _psds(system, monkeypatch, numba: str, **kw):
    monkeypatch.setenv("RAILVIB_NUMBA", numba)
    res = solve(system, speed_kmh=250, f=F, **kw)
    return np.stack([res.psd(c) for c in ALL_CHANNELS])


@pytest.mark.parametrize("overrides, coupling", [
    ({}, "coupled"),
    ({}, "independent"),
    ({"track.rail_model": "timoshenko"}, "coupled"),
    ({"track.rail_model": "fe"}, "coupled"),
    ({"vehicle.primary.k": 3.1e6, "track.fastener.k": 5.0e7}, "coupled"),
])
def test_compiled_equals_numpy_reference(monkeypatch, overrides, coupling):
    system = load_system(overrides=overrides) if overrides else load_system()
    ref = _psds(system, monkeypatch, "0", coupling=coupling)
    new = _psds(system, monkeypatch, "1", coupling=coupling)
    peak = np.abs(ref).max(axis=1, keepdims=True)
    assert np.all(peak > 0)
    worst = (np.abs(new - ref) / peak).max(axis=1)
    bad = {ALL_CHANNELS[i]: float(worst[i]) for i in np.flatnonzero(worst > PEAK_RTOL)}
    assert not bad, bad


def test_compiled_is_deterministic(monkeypatch, baseline):
    a = _psds(baseline, monkeypatch, "1")
    b = _psds(baseline, monkeypatch, "1")
    assert np.array_equal(a, b)


def test_switch(monkeypatch):
    """``RAILVIB_NUMBA`` switches the compiled module off and on."""
    monkeypatch.setenv("RAILVIB_NUMBA", "0")
    assert not enabled()
    monkeypatch.setenv("RAILVIB_NUMBA", "1")
    assert enabled()


def test_equivalent_contact_path(monkeypatch, baseline):
    """The equivalent-contact iteration calls the PEM repeatedly on one track response."""
    out = []
    for numba in ("0", "1"):
        monkeypatch.setenv("RAILVIB_NUMBA", numba)
        out.append(solve(baseline, speed_kmh=250, f=F, contact="equivalent"))
    k0, k1 = np.array(out[0].contact.k), np.array(out[1].contact.k)
    np.testing.assert_allclose(k1, k0, rtol=1e-9)
    a, b = out[0].psd("contact1.force"), out[1].psd("contact1.force")
    assert np.abs(a - b).max() <= PEAK_RTOL * np.abs(a).max()


def test_bad_coupling_is_refused_as_by_the_reference(baseline):
    from freqsolver.compiled import track_response
    from freqsolver.errors import ModelInputError

    with pytest.raises(ModelInputError, match="coupling"):
        track_response(baseline.track, 2 * np.pi * F, baseline.wheel_positions(), coupling="sideways")


def test_engine_option_and_its_default(monkeypatch, baseline):
    """``engine``: the default is the numpy reference (loading numba costs a process more than a few solves
    save: freqsolver.solver._compiled), bit for bit what ``RAILVIB_NUMBA=0`` gives; ``"compiled"`` is
    what ``RAILVIB_NUMBA=1`` gives, bit for bit; ``RAILVIB_NUMBA=0`` wins over ``"compiled"``; anything
    else is refused naming the field (a sweep asks for the compiled chain: tests/freqsolver/test_sweep.py)."""
    from freqsolver.errors import ModelInputError

    monkeypatch.delenv("RAILVIB_NUMBA", raising=False)
    default = np.stack([solve(baseline, speed_kmh=250, f=F).psd(c) for c in ALL_CHANNELS])
    chosen = np.stack([solve(baseline, speed_kmh=250, f=F, engine="compiled").psd(c) for c in ALL_CHANNELS])
    assert np.array_equal(default, _psds(baseline, monkeypatch, "0"))
    assert np.array_equal(chosen, _psds(baseline, monkeypatch, "1"))
    assert not np.array_equal(default, chosen)  # the two engines round differently: the switch is real
    monkeypatch.setenv("RAILVIB_NUMBA", "0")
    forced = np.stack([solve(baseline, speed_kmh=250, f=F, engine="compiled").psd(c) for c in ALL_CHANNELS])
    assert np.array_equal(forced, default)
    with pytest.raises(ModelInputError, match="engine"):
        solve(baseline, speed_kmh=250, f=F, engine="fortran")
