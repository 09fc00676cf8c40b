"""Element and support definitions: the vehicle matrices, the support chain, the rail span."""

from __future__ import annotations

import numpy as np

from freqsolver.rail import hermite_element, hermite_shape, span_stiffness_exact, span_stiffness_fe
from freqsolver.support import support_matrices, support_response
from freqsolver.vehicle import vehicle_model
from tests.tolerances import ROUNDOFF, assert_rel


def test_vehicle_matrices(baseline):
    veh = vehicle_model(baseline.vehicle)
    for A in (veh.M, veh.C, veh.K):
        assert_rel(A, A.T, 0.0, "symmetric")
    # four zero-stiffness modes: car bounce+pitch with everything, each bogie pitching with its wheels
    ev = np.linalg.eigvalsh(veh.K)
    assert np.sum(np.abs(ev) < 1e-9 * ev.max()) == 4
    # half vehicle: total mass = share * (Mc + 2 Mt + 4 Mw)
    v = baseline.vehicle
    assert np.trace(veh.M) - veh.M[1, 1] - veh.M[3, 3] - veh.M[5, 5] == v.share * (v.mc + 2 * v.mt + 4 * v.mw)
    P = veh.static_wheel_loads(baseline.contact.g)
    assert_rel(P, np.full(4, baseline.static_wheel_load), 1e-12, "static wheel loads = P0")


def test_support_chain_static_and_direct():
    from freqsolver.params import load_system

    sp = load_system().track.support
    w = np.array([1e-6, 2 * np.pi * 30.0, 2 * np.pi * 300.0])
    k, ts, tb = support_response(sp, w)
    assert_rel(k[0], sp.static_stiffness, 1e-9, "series springs")
    M, C, K = support_matrices(sp)
    for i, om in enumerate(w):
        D = K + 1j * om * C - om**2 * M
        z = np.linalg.solve(D[1:, 1:], -D[1:, 0])
        assert_rel([ts[i], tb[i]], z, ROUNDOFF, "internal motion")
        assert_rel(k[i], D[0, 0] + D[0, 1:] @ z, ROUNDOFF, "condensed stiffness")


def test_exact_span_low_frequency_expansion():
    """K(w) = K_static - w^2 M_consistent + O(w^4): the Hermite element is the
    exact static span, and its consistent mass is the first-order term."""
    EI, m, L = 6.6e6, 60.6, 0.6
    Ks, Ms = hermite_element(EI, m, L)
    w = np.array([1e-3, 20.0, 40.0])  # low enough for the series, high enough above round-off
    K = span_stiffness_exact(EI, m, L, w)
    assert_rel(K[:, :, 0], Ks, 1e-12, "static")
    d1 = (Ks[:, :, None] - K[:, :, 1:]).real / w[1:] ** 2
    assert_rel(d1[:, :, 0], Ms, 1e-5, "consistent mass at 20 rad/s")
    # the remainder is O(w^2): halving w quarters the deviation from M
    r = np.abs(d1[:, :, 1] - Ms).max() / np.abs(d1[:, :, 0] - Ms).max()
    assert 3.99 < r < 4.01
    assert_rel(K, K.transpose(1, 0, 2), 1e-12, "symmetric")


def test_fe_span_single_element_is_element_matrix():
    EI, m, L = 6.6e6, 60.6, 0.6
    w = np.array([3.0, 300.0])
    Ke, Me = hermite_element(EI, m, L)
    assert_rel(span_stiffness_fe(EI, m, L, 1, w), Ke[:, :, None] - w**2 * Me[:, :, None], 1e-14, "one element")
    # many elements -> exact span
    assert_rel(span_stiffness_fe(EI, m, L, 16, w), span_stiffness_exact(EI, m, L, w), 1e-8, "16 elements")


def test_hermite_shape_functions_interpolate_cubics():
    L = 0.3
    s = np.linspace(0, L, 7)
    for coeffs in ([1.0, 0, 0, 0], [0.2, -1.0, 3.0, 5.0]):
        w = lambda x: np.polyval(coeffs[::-1], x)
        dw = lambda x: np.polyval(np.polyder(np.array(coeffs[::-1])), x)
        d = np.array([w(0.0), dw(0.0), w(L), dw(L)])
        assert_rel(d @ hermite_shape(s, L), w(s), 1e-13, "cubic reproduced")
        assert_rel(d @ hermite_shape(s, L, 1), dw(s), 1e-12, "slope reproduced")
