"""A small library of reference models, reused by tests, examples and benchmarks.

Each returns plain parameter objects or model objects of this package, so
the same code paths run on a problem whose answer is known in closed form.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from .params import System, SupportParams, TrackParams, load_system
from .vehicle import VehicleModel

__all__ = ["baseline", "one_dof_vehicle", "winkler_track", "winkler_receptance", "german_shaping_filter"]


def baseline(overrides=None) -> System:
    """The packaged baseline system (``data/baseline.toml``), optionally overridden.

    Parameters
    ----------
    overrides : mapping of str to value, optional
        Dotted-key overrides, as :func:`freqsolver.load_system`.
    """
    return load_system(overrides=overrides)


def one_dof_vehicle(m: float) -> VehicleModel:
    """A single rigid mass ``m`` [kg] standing on one contact spring.

    Put the spring (and any damper) in the contact compliance; with a rigid
    track the displacement transmissibility is the classical
    ``(k + i w c) / (k + i w c - w^2 m)``.

    Parameters
    ----------
    m : float
        Mass [kg].
    """
    z = np.zeros((1, 1))
    return VehicleModel(M=np.array([[m]]), C=z, K=z, wheel_dofs=(0,), wheel_x=(0.0,), dof_names=("mass",))


def winkler_track(track: TrackParams, l: float) -> TrackParams:
    """The same track with sleeper spacing ``l`` [m], each support scaled by ``l / l0``.

    Stiffness, damping and mass per unit length of track stay those of the
    original, so as ``l -> 0`` the discrete track tends to a beam on a
    continuous (Winkler-type, with the support masses) foundation.

    Parameters
    ----------
    track : TrackParams
        Original track (spacing ``l0 = track.l``).
    l : float
        New sleeper spacing [m].
    """
    s = l / track.l
    sp = track.support
    sup = SupportParams(kp=sp.kp * s, cp=sp.cp * s, ms=sp.ms * s, ks=sp.ks * s, cs=sp.cs * s,
                        mb=sp.mb * s, kb=sp.kb * s, cb=sp.cb * s)
    return replace(track, support=sup, l=l)


def winkler_receptance(EI: float, m: float, k_f, omega) -> np.ndarray:
    """Point receptance of an infinite beam on a continuous foundation [m/N].

    ``EI w'''' + (k_f - w^2 m) w = P delta(x)`` gives ``w(0)/P = 1/(8 EI kappa^3)``
    with ``kappa = ((k_f - w^2 m) / (4 EI))^(1/4)`` on the principal branch
    (the analytic continuation of the static ``beta/(2 k)``).

    Parameters
    ----------
    EI : float
        Bending stiffness [N m^2].
    m : float
        Beam mass per length [kg/m].
    k_f : array_like, shape (nf,)
        Complex foundation dynamic stiffness per length [N/m^2].
    omega : array_like, shape (nf,)
        Angular frequencies [rad/s].
    """
    D = np.asarray(k_f, dtype=complex) - np.asarray(omega, float) ** 2 * m
    kappa = (D / (4 * EI)) ** 0.25
    return 1.0 / (8 * EI * kappa**3)


def german_shaping_filter(A_v: float, Omega_c: float, Omega_r: float, speed: float):
    """State-space shaping filter whose output has the German temporal PSD at ``speed``.

    ``S_r(f) = W |G(i w)|^2`` with ``G(s) = 1/((s + a)(s + b))``,
    ``a = v Omega_r``, ``b = v Omega_c``, ``W = 2 pi A_v Omega_c^2 v^3``
    (one-sided per Hz). Driven by white noise of one-sided PSD ``W``
    (intensity ``q = W/2``, i.e. E[w(t) w(t+tau)] = q delta(tau)).

    Parameters
    ----------
    A_v : float
        [m rad].
    Omega_c, Omega_r : float
        [rad/m].
    speed : float
        [m/s].

    Returns
    -------
    A : ndarray, shape (2, 2)
    B : ndarray, shape (2, 1)
    Cout : ndarray, shape (1, 2)
        ``r = Cout x``; states ``(r, r')``.
    q : float
        White-noise intensity [m^2 s^-3 ...].
    """
    a, b = speed * Omega_r, speed * Omega_c
    W = 2 * math.pi * A_v * Omega_c**2 * speed**3
    A = np.array([[0.0, 1.0], [-a * b, -(a + b)]])
    B = np.array([[0.0], [1.0]])
    Cout = np.array([[1.0, 0.0]])
    return A, B, Cout, W / 2.0
