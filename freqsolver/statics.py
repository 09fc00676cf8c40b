"""The track's quasi-static deflection under the vehicle's static wheel loads, and its deflection shapes.

Solved on the frequency solver's periodic track (:class:`freqsolver.periodic.PeriodicTrack`: exact
rail spans between the discrete supports) at a frequency low enough to be static. The 3D scene of
the recording (:mod:`verify.rerunlog`) draws the rail, the sleepers and the ballast with it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["TrackStatics", "track_statics"]


@dataclass(frozen=True)
class TrackStatics:
    """The track model's quasi-static response at scene points (the frequency solver's periodic track).

    Attributes
    ----------
    x : ndarray, shape (m,)
        Points along the rail [m] (track x: sleeper n at ``n l``; the recording's scene x is the same).
    w0 : ndarray, shape (m,)
        Static rail deflection under the four static wheel loads [m], z up (negative: down).
    phi : ndarray, shape (m, 4)
        Deflection shapes: rail deflection at ``x`` when the rail under wheel j deflects by 1 m and
        under the other wheels by 0 (``R_xw R_ww^-1``, R the static receptance); ``w = phi @ d``
        passes exactly through the deflections ``d`` under the wheels.
    w0_wheels : ndarray, shape (4,)
        ``w0`` under the wheels [m].
    t_sleeper, t_ballast : float
        Static sleeper and ballast deflection per unit rail deflection at the seat [-].
    wheel_load : float
        Static wheel load on the modelled rail [N].
    """

    x: np.ndarray
    w0: np.ndarray
    phi: np.ndarray
    w0_wheels: np.ndarray
    t_sleeper: float
    t_ballast: float
    wheel_load: float


_STATIC_HZ = 0.01  # quasi-static: inertia terms are (0.01 Hz / 40 Hz, the lowest track mode)^2 ~ 6e-8 of stiffness


def track_statics(system, x, wheel_x) -> TrackStatics:
    """Static deflection and deflection shapes of the system's periodic track at points ``x``.

    Computed with :class:`freqsolver.periodic.PeriodicTrack` (the frequency solver's
    track, exact rail spans between the discrete supports) at 0.01 Hz.

    Parameters
    ----------
    system : freqsolver.params.System
    x : array_like, shape (m,)
        Points along the track [m] (sleeper n at ``n l``).
    wheel_x : array_like, shape (4,)
        Wheel positions [m].

    Returns
    -------
    TrackStatics
    """
    from .periodic import PeriodicTrack

    x = np.asarray(x, dtype=float)
    wx = np.asarray(wheel_x, dtype=float)
    others = x[np.min(np.abs(x[:, None] - wx[None, :]), axis=1) > 1e-9]  # each wheel point once
    X = np.concatenate([wx, others])
    resp = PeriodicTrack(system.track, [2 * np.pi * _STATIC_HZ]).response(X)
    R = resp.R[:, :4, 0].real  # [m/N] deflection (down) at X per unit downward force at wheel k
    P = system.static_wheel_load
    where = np.argmin(np.abs(X[None, :] - x[:, None]), axis=1)
    w0 = -(R @ np.full(4, P))  # z up
    phi = R @ np.linalg.inv(R[:4])
    return TrackStatics(x=x, w0=w0[where], phi=phi[where], w0_wheels=w0[:4],
                        t_sleeper=float(resp.t_sleeper[0].real), t_ballast=float(resp.t_ballast[0].real),
                        wheel_load=float(P))
