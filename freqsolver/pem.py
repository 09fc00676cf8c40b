"""The pseudo-excitation solve of the coupled vehicle-contact-track system.

Per frequency, with the vehicle ``D_v q = B f``, the rail under the wheels
``y = -R f`` and the linear contact ``f = kh (y + r - B^T q)`` (compression
positive), eliminating ``y`` gives the contact compliance
``C_c = R + I/kh`` and ``C_c f = r - B^T q``. The track side is therefore
the contact-track dynamic stiffness ``K_ct = C_c^-1`` at the wheels, and

    (D_v + B K_ct B^T) q = B K_ct r.

This coupled matrix is regular at omega -> 0 (the springs to the track hold
the vehicle's free modes), unlike ``D_v`` alone. It is solved by eliminating
the wheel coordinates, then the remaining body coordinates, all vectorised
over frequency (see :mod:`freqsolver.linalg`).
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
    m = r.shape[1]
    K_ct = solve_small(C_c, eye(nw, nf))
    Aww = D_v[np.ix_(w, w)] + K_ct
    rhs_w = mm(K_ct, r)
    q = np.empty((n, m, nf), dtype=complex)
    if b:
        Awb = D_v[np.ix_(w, b)]
        Abw = D_v[np.ix_(b, w)]
        Xw = solve_small(Aww, np.concatenate([Awb, rhs_w], axis=1))
        Abb = D_v[np.ix_(b, b)] - mm(Abw, Xw[:, : len(b)])
        qb = solve_small(Abb, -mm(Abw, Xw[:, len(b):]))
        qw = Xw[:, len(b):] - mm(Xw[:, : len(b)], qb)
        q[b] = qb
        q[w] = qw
    else:
        qw = solve_small(Aww, rhs_w)
        q[w] = qw
    f = mm(K_ct, r - qw)
    return q, f
