"""The 10-DOF vertical vehicle: car body and two bogies (bounce, pitch), four wheelsets (bounce).

Coordinates ``q`` (up positive, pitch nose-up positive: a point at forward
offset a moves ``z + a * beta``), in this order::

    0 carbody.bounce [m]   1 carbody.pitch [rad]
    2 bogie1.bounce        3 bogie1.pitch        (front bogie, wheels 1-2)
    4 bogie2.bounce        5 bogie2.pitch        (rear bogie, wheels 3-4)
    6..9 wheelset1..4.bounce

The vehicle runs in +x; wheel 1 leads and wheel j is ``x_j`` behind it,
``x = (0, lt, lc, lc + lt)``. Every Table-1 value is multiplied by
``share`` (the part of the car on the modelled rail).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import VehicleParams

__all__ = ["VehicleModel", "vehicle_model", "DOF_NAMES"]

DOF_NAMES = (
    "carbody.bounce", "carbody.pitch", "bogie1.bounce", "bogie1.pitch", "bogie2.bounce", "bogie2.pitch",
    "wheelset1.bounce", "wheelset2.bounce", "wheelset3.bounce", "wheelset4.bounce",
)


@dataclass(frozen=True, eq=False)
class VehicleModel:
    """Linear vehicle model ``M q'' + C q' + K q = B f``.

    Attributes
    ----------
    M, C, K : ndarray, shape (n, n)
        Mass [kg, kg m^2], damping [N s/m ...], stiffness [N/m ...].
    wheel_dofs : tuple of int
        Index in ``q`` of the wheel in contact j (length nw); contact force
        ``f_j`` (compression positive) pushes that coordinate up.
    wheel_x : tuple of float
        Distance of wheel j behind wheel 1 [m].
    dof_names : tuple of str
    """

    M: np.ndarray
    C: np.ndarray
    K: np.ndarray
    wheel_dofs: tuple
    wheel_x: tuple
    dof_names: tuple

    @property
    def n(self) -> int:
        """Number of coordinates."""
        return self.M.shape[0]

    def dynamic_stiffness(self, omega) -> np.ndarray:
        """Dynamic stiffness ``K + i omega C - omega^2 M``.

        Parameters
        ----------
        omega : array_like, shape (nf,)
            Angular frequencies [rad/s].

        Returns
        -------
        ndarray, shape (n, n, nf), complex
        """
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        D = np.zeros(self.K.shape + omega.shape, dtype=complex)
        w2 = omega**2
        for i, j in zip(*np.nonzero((self.K != 0) | (self.C != 0) | (self.M != 0))):  # skip structural zeros
            D[i, j].real = self.K[i, j] - w2 * self.M[i, j]
            D[i, j].imag = omega * self.C[i, j]
        return D

    def static_wheel_loads(self, g: float) -> np.ndarray:
        """Static contact forces [N] that hold the vehicle's weight, shape (nw,).

        Solves the static equilibrium with the wheels on rigid ground (the
        vehicle is statically determinate on four wheels only for symmetric
        layouts, so this uses the suspension stiffness).

        Parameters
        ----------
        g : float
            Gravitational acceleration [m/s^2].

        Returns
        -------
        ndarray, shape (nw,)
            Force [N] at each wheel, compression positive, in the order of ``wheel_dofs``.
        """
        nw = len(self.wheel_dofs)
        free = [i for i in range(self.n) if i not in self.wheel_dofs]
        w = np.array(self.wheel_dofs)
        weight = -g * np.diag(self.M)  # gravity force per coordinate (pitch inertias give 0 via mask)
        weight[[i for i, nm in enumerate(self.dof_names) if nm.endswith("pitch")]] = 0.0
        Kff = self.K[np.ix_(free, free)]
        qf = np.linalg.solve(Kff, weight[free]) if free else np.zeros(0)
        # wheel rows of K q = F_gravity + f with q_wheel = 0
        return self.K[np.ix_(w, free)] @ qf - weight[w] if nw else np.zeros(0)


def vehicle_model(vp: VehicleParams) -> VehicleModel:
    """Build the 10-DOF model from whole-car parameters.

    Parameters
    ----------
    vp : VehicleParams

    Returns
    -------
    VehicleModel
    """
    s = vp.share
    m = s * np.array([vp.mc, vp.jc, vp.mt, vp.jt, vp.mt, vp.jt, vp.mw, vp.mw, vp.mw, vp.mw])
    M = np.diag(m)
    K = np.zeros((10, 10))
    C = np.zeros((10, 10))

    def spring(d: np.ndarray, k: float, c: float) -> None:
        K[:, :] += s * k * np.outer(d, d)
        C[:, :] += s * c * np.outer(d, d)

    # secondary: car point at +lc/2 (bogie 1) / -lc/2 (bogie 2) to the bogie centre
    for i, a in enumerate((vp.lc / 2, -vp.lc / 2)):
        d = np.zeros(10)
        d[0], d[1], d[2 + 2 * i] = 1.0, a, -1.0
        spring(d, vp.k2, vp.c2)
    # primary: bogie point at +lt/2 (leading wheel of the bogie) / -lt/2 to the wheelset
    for j in range(4):
        bogie = j // 2
        b = vp.lt / 2 if j % 2 == 0 else -vp.lt / 2
        d = np.zeros(10)
        d[2 + 2 * bogie], d[3 + 2 * bogie], d[6 + j] = 1.0, b, -1.0
        spring(d, vp.k1, vp.c1)
    return VehicleModel(M=M, C=C, K=K, wheel_dofs=(6, 7, 8, 9), wheel_x=vp.wheel_x, dof_names=DOF_NAMES)
