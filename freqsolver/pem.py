"""The pseudo-excitation solve of the coupled vehicle-contact-track system.

Per frequency, with the vehicle ``D_v q = B f``, the rail under the wheels
``y = -R f`` and the linear contact ``f = kh (y + r - B^T q)`` (compression
positive), eliminating ``y`` gives the contact compliance
``C_c = R + I/kh`` and ``C_c f = r - B^T q``. The track side is therefore
the compliance ``C_c`` in series with the wheels. With ``D_v`` split into
wheel (w) and body (b) coordinates, the wheel rows and the contact law give

    (I + C_c D_ww) q_w = r - C_c D_wb q_b,

which is solved for ``q_w`` in terms of ``q_b``; the body rows
``D_bb q_b + D_bw q_w = 0`` then give ``q_b``, and the wheel rows the contact
forces. The coupled system is regular at omega -> 0 (the contact springs hold
the vehicle's free modes), unlike ``D_v`` alone, which is never inverted.
Everything is vectorised over frequency (see :mod:`freqsolver.linalg`).
"""

from __future__ import annotations

import numpy as np

from .linalg import eye, mm, solve_small

__all__ = ["pem_solve"]


def pem_solve(D_v: np.ndarray, wheel_dofs, C_c: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vehicle coordinates and contact forces for a given irregularity input.

    Parameters
    ----------
    D_v : ndarray, shape (n, n, nf)
        Vehicle dynamic stiffness ``K + i omega C - omega^2 M``.
    wheel_dofs : sequence of int, length nw
        Coordinate of the wheel in contact j.
    C_c : ndarray, shape (nw, nw, nf)
        Contact compliance ``R + I/kh`` [m/N] (R: rail receptance, up per up).
    r : ndarray, shape (nw, m, nf)
        Irregularity at each contact [m] for m load cases (the pseudo-excitation).

    Returns
    -------
    q : ndarray, shape (n, m, nf)
        Vehicle coordinates.
    f : ndarray, shape (nw, m, nf)
        Contact forces [N], compression positive.
    """
    n, nf = D_v.shape[0], D_v.shape[2]
    w = list(wheel_dofs)
    nw = len(w)
    b = [i for i in range(n) if i not in w]
    nb = len(b)
    # wheel rows D_ww q_w + D_wb q_b = f with C_c f = r - q_w give
    # (I + C_c D_ww) q_w = r - C_c D_wb q_b: the contact compliance is used as
    # it is (no inverse), and I + C_c D_ww is close to I at low frequency.
    Dww = D_v[np.ix_(w, w)]
    A = eye(nw, nf) + mm(C_c, Dww)
    q = np.empty((n, r.shape[1], nf), dtype=complex)
    if nb:
        Dwb, Dbw = D_v[np.ix_(w, b)], D_v[np.ix_(b, w)]
        Xw = solve_small(A, np.concatenate([-mm(C_c, Dwb), r], axis=1))
        Gw, qw0 = Xw[:, :nb], Xw[:, nb:]  # q_w = Gw q_b + qw0
        qb = solve_small(D_v[np.ix_(b, b)] + mm(Dbw, Gw), -mm(Dbw, qw0))
        qw = qw0 + mm(Gw, qb)
        q[b], q[w] = qb, qw
        f = mm(Dww, qw) + mm(Dwb, qb)
    else:
        qw = solve_small(A, r)
        q[w] = qw
        f = mm(Dww, qw)
    return q, f
