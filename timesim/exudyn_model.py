"""The Exudyn adapter: the only module that imports exudyn.

The assembled linear system (:mod:`timesim.assembly`) goes into one
``ObjectGenericODE2`` with sparse mass, damping and stiffness. Its
coordinates are split over two ``NodeGenericODE2`` nodes: an *observation*
node holding every coordinate that is logged or excited (vehicle, the rail
coordinates of the elements under the wheels, the supports of the wheels'
bays) and a node with the rest, so that reading the logged state each step
touches a few dozen numbers, not the whole track. A second, matrix-free
``ObjectGenericODE2`` on the observation node carries the irregularity load,
rewritten before every step (a few dozen numbers).

Measured facts this follows (Exudyn 1.13.6): a ``jacobianUserFunction`` is
not needed when no user force is given; the pre-step function receives the
end-of-step time t_(n+1); ``newton.absoluteTolerance`` ~ 1e-6 (the default
1e-10 is below this model's round-off); modified Newton keeps the one
factorisation of the linear system.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sps

import exudyn as exu
from exudyn.itemInterface import NodeGenericODE2, ObjectGenericODE2

from freqsolver.errors import ModelInputError

__all__ = ["IntegratorSettings", "LinearTwin", "exudyn_version"]


def exudyn_version() -> str:
    """Installed Exudyn version string."""
    return exu.config.Version() if hasattr(exu, "config") else exu.__version__


@dataclass(frozen=True)
class IntegratorSettings:
    """Time integration settings.

    Attributes
    ----------
    dt : float
        Fixed step [s].
    scheme : {"generalized_alpha", "newmark"}
        Generalized-alpha with ``spectral_radius`` (damps the ~kHz FE modes,
        negligible below 100 Hz at dt = 2e-4 s), or trapezoidal Newmark
        (beta = 1/4, gamma = 1/2: no algorithmic damping; used to check the
        wiring against an independent integrator).
    spectral_radius : float
        rho_inf of generalized-alpha, 0 <= rho <= 1.
    newton_abs_tol : float
        Newton absolute tolerance on the residual [N].
    """

    dt: float
    scheme: str = "generalized_alpha"
    spectral_radius: float = 0.9
    newton_abs_tol: float = 1e-6

    def __post_init__(self):
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ModelInputError("dt", self.dt, "must be a finite number > 0 (s)")
        if self.scheme not in ("generalized_alpha", "newmark"):
            raise ModelInputError("scheme", self.scheme, "must be 'generalized_alpha' or 'newmark'")
        if not 0.0 <= self.spectral_radius <= 1.0:
            raise ModelInputError("spectral_radius", self.spectral_radius, "must be in [0, 1]")


def _container(A: sps.spmatrix) -> "exu.MatrixContainer":
    c = exu.MatrixContainer()
    A = sps.csr_matrix(A)
    A.eliminate_zeros()
    c.SetWithSparseMatrix(A)
    return c


class LinearTwin:
    """A linear second-order system ``M q'' + C q' + K q = F0 + B u(t)`` integrated by Exudyn.

    Parameters
    ----------
    M, C, K : scipy.sparse matrix, shape (n, n)
        System matrices [SI].
    F0 : ndarray, shape (n,)
        Constant load (gravity) [N].
    B : ndarray or sparse, shape (n, m)
        Load pattern of the inputs ``u`` (m inputs).
    observe : sequence of int
        Coordinates to record every step (disp, vel, acc).
    q0 : ndarray, shape (n,), optional
        Initial coordinates (default: the static equilibrium ``K q0 = F0``).
    settings : IntegratorSettings

    Notes
    -----
    Coordinates are permuted so that the observed and excited ones form the
    first node; the permutation is internal: every array in and out of this
    class uses the caller's order.
    """

    def __init__(self, M, C, K, F0, B, observe, settings: IntegratorSettings, q0=None):
        n = M.shape[0]
        B = sps.csr_matrix(B)
        excited = np.unique(B.nonzero()[0])
        observe = np.asarray(observe, dtype=int)
        first = list(dict.fromkeys(list(observe) + [int(i) for i in excited]))
        rest = [i for i in range(n) if i not in set(first)]
        perm = np.array(first + rest)  # new index -> old index
        self.n, self.n_obs_node = n, len(first)
        self.perm = perm
        self.settings = settings
        self.observe = observe
        self._obs_pos = np.array([first.index(int(i)) for i in observe])  # observed -> position in node
        P = sps.csr_matrix((np.ones(n), (np.arange(n), perm)), shape=(n, n))  # x_new = P x_old
        Mp, Cp, Kp = (P @ A @ P.T for A in (M, C, K))
        F0 = np.asarray(F0, dtype=float)
        if q0 is None:
            import scipy.sparse.linalg as spla

            q0 = spla.spsolve(sps.csc_matrix(K), F0)
        self.q0 = np.asarray(q0, dtype=float)
        q0p = self.q0[perm]
        self._B_obs = (P @ B)[: len(first)].toarray()  # (n_obs_node, m)
        self._F0 = F0[perm]

        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        self._SC, self.mbs = SC, mbs
        sizes = [len(first), n - len(first)]
        starts = [0, len(first)]
        nodes = []
        for a, sz in zip(starts, sizes):
            if sz == 0:
                continue
            nodes.append(mbs.AddNode(NodeGenericODE2(referenceCoordinates=[0.0] * sz,
                                                     initialCoordinates=list(q0p[a:a + sz]),
                                                     initialCoordinates_t=[0.0] * sz,
                                                     numberOfODE2Coordinates=sz)))
        self._node_obs = nodes[0]
        self._obj = mbs.AddObject(ObjectGenericODE2(nodeNumbers=nodes, massMatrix=_container(Mp),
                                                    stiffnessMatrix=_container(Kp), dampingMatrix=_container(Cp),
                                                    forceVector=list(self._F0)))
        # inputs act only on the observation node: a small matrix-free object carries them
        self._f_in = np.zeros(len(first))
        self._obj_in = mbs.AddObject(ObjectGenericODE2(nodeNumbers=[self._node_obs], forceVector=list(self._f_in)))
        self._u_source: Callable | None = None
        self._u = np.zeros(B.shape[1])
        self._record: Callable | None = None
        self._k = 0
        OV = exu.OutputVariableType
        self._ov = (OV.Coordinates, OV.Coordinates_t, OV.Coordinates_tt)

    # -- run -----------------------------------------------------------------
    def run(self, n_steps: int, inputs: Callable[[int], np.ndarray], on_step: Callable | None = None,
            block: int = 1000, on_block: Callable | None = None) -> None:
        """Integrate ``n_steps`` steps of ``dt`` from t = 0 (state: ``q0`` at rest).

        Parameters
        ----------
        n_steps : int
            Number of steps.
        inputs : callable
            ``inputs(k0, k1) -> ndarray (m, k1 - k0)``: the inputs at step
            times ``t_k = k dt`` for k0 <= k < k1 (called block-wise, ahead of
            the integration).
        block : int
            Steps per recorded block.
        on_block : callable
            ``on_block(k0, q, qt, qtt, u)`` with arrays of shape
            ``(len(observe), nb)`` (disp, vel, acc of the observed
            coordinates at steps k0+1 .. k0+nb) and ``u`` (m, nb) the inputs
            applied at those steps.
        """
        s = self.settings
        dt = s.dt
        mbs = self.mbs
        buf = np.empty((3, len(self.observe), block))
        ubuf = np.empty((len(self._u), block))
        state = {"k": 0, "u": None, "u0": 1}

        def fetch(k):
            # inputs for steps k .. k+block-1 (1-based step index k is at t = k dt)
            state["u"] = np.asarray(inputs(k, k + block), dtype=float)
            state["u0"] = k

        fetch(1)
        obs_node = self._node_obs
        B = self._B_obs
        obj_in = self._obj_in
        ov = self._ov
        pos = self._obs_pos

        def pre(mbs_, t):
            k = int(round(t / dt))  # t is the end-of-step time t_(n+1)
            i = k - state["u0"]
            if i >= block:
                fetch(k)
                i = 0
            u = state["u"][:, i]
            mbs_.SetObjectParameter(obj_in, "forceVector", B @ u)
            return True

        def post(mbs_, t):
            k = int(round(t / dt))
            if k < 1:  # Exudyn also calls it for the initial state
                return True
            j = (k - 1) % block
            for a in range(3):
                buf[a, :, j] = np.asarray(mbs_.GetNodeOutput(obs_node, ov[a]))[pos]
            ubuf[:, j] = state["u"][:, k - state["u0"]]
            if j == block - 1 or k == n_steps:
                nb = j + 1
                if on_block is not None:
                    on_block(k - nb, buf[0, :, :nb].copy(), buf[1, :, :nb].copy(), buf[2, :, :nb].copy(), ubuf[:, :nb].copy())
            return True

        mbs.SetPreStepUserFunction(pre)
        mbs.SetPostStepUserFunction(post)
        mbs.Assemble()
        ss = exu.SimulationSettings()
        ti = ss.timeIntegration
        ti.numberOfSteps = int(n_steps)
        ti.endTime = n_steps * dt
        ti.adaptiveStep = False
        ti.verboseMode = 0
        ti.newton.useModifiedNewton = True
        ti.newton.absoluteTolerance = s.newton_abs_tol
        ti.generalizedAlpha.computeInitialAccelerations = True
        if s.scheme == "newmark":
            ti.generalizedAlpha.useNewmark = True
            ti.generalizedAlpha.newmarkBeta = 0.25
            ti.generalizedAlpha.newmarkGamma = 0.5
        else:
            ti.generalizedAlpha.spectralRadius = s.spectral_radius
        ss.solution.file.write = False
        ss.solution.sensors.active = False
        ss.linearSolver.solverType = exu.LinearSolverType.EigenSparse
        ss.show.statistics = False
        ok = mbs.SolveDynamic(ss, autoAssemble=False)
        if ok is False:
            raise RuntimeError("Exudyn's dynamic solver failed")
