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

A nonlinear contact law (Hertz with separation) enters as a *correction* to
the linear contact springs ``kh d d^T`` that stay in the stiffness matrix: a
``forceUserFunction`` on the small object adds ``-c_j d_j`` with
``c_j = F(delta_j) - kh x_j - P_j`` (``x_j`` the compression about the static
state, ``P_j`` the static contact force), so the total contact force is the
law's. Its Jacobian is left out (a dummy): the Newton matrix keeps the linear
springs, ``M/(beta dt^2)`` dominates it at these steps, and modified Newton
converges through contact and separation because the law is C^1
(``docs/timesim.md``: iterations measured).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.sparse as sps


from freqsolver.errors import ModelInputError
from freqsolver.interrupt import deferred, requested


def _import_exudyn():
    """Import Exudyn, its AVX2 module ``exudynCPPfast`` unless ``TIMESIM_EXUDYN_MODULE=regular``.

    ``exudynCPPfast`` (shipped in the same wheel: no range checks, AVX2) takes 25-30 % less CPU per step on
    this model (``benchmarks/PROFILE_twin.md``); its vectorised sums round differently, so its logs differ
    from the regular module's by round-off (largest difference 4e-11 of a channel's RMS on a fixed run) and
    :func:`exudyn_version` names the module (``verify run --resume`` then tells the two apart). Exudyn
    falls back to the regular module on a CPU without AVX2. Its import notice on stdout is swallowed
    (stdout carries the commands' results).
    """
    import contextlib
    import importlib
    import io
    import os
    import sys

    if "exudyn" in sys.modules or hasattr(sys, "exudynFast"):  # imported already, or the caller chose
        return importlib.import_module("exudyn")
    want = (os.environ.get("TIMESIM_EXUDYN_MODULE") or "fast").strip().lower()
    if want not in ("fast", "regular"):
        raise ModelInputError("TIMESIM_EXUDYN_MODULE", want, "must be 'fast' or 'regular'")
    sys.exudynFast = want == "fast"  # read by exudyn's __init__ only
    try:
        with contextlib.redirect_stdout(io.StringIO()):
            return importlib.import_module("exudyn")
    finally:
        del sys.exudynFast


exu = _import_exudyn()
from exudyn.itemInterface import NodeGenericODE2, ObjectGenericODE2  # noqa: E402

__all__ = ["IntegratorSettings", "LinearTwin", "MovingContactTwin", "ContactLaw", "exudyn_version"]


def exudyn_version() -> str:
    """Installed Exudyn version string, with `` (exudynCPPfast)`` when the AVX2 module is loaded
    (:func:`_import_exudyn`: its logs differ from the regular module's by round-off)."""
    v = exu.config.Version() if hasattr(exu, "config") else exu.__version__
    return v + (" (exudynCPPfast)" if getattr(exu, "_compiledModuleName", "") == "exudynCPPfast" else "")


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
    newton_rel_tol : float or None
        Newton tolerance relative to the step's initial residual (None:
        Exudyn's default, 1e-8).
    """

    dt: float
    scheme: str = "generalized_alpha"
    spectral_radius: float = 0.9
    newton_abs_tol: float = 1e-6
    newton_rel_tol: float | None = None

    def __post_init__(self):
        if not (self.dt > 0 and np.isfinite(self.dt)):
            raise ModelInputError("dt", self.dt, "must be a finite number > 0 (s)")
        if self.scheme not in ("generalized_alpha", "newmark"):
            raise ModelInputError("scheme", self.scheme, "must be 'generalized_alpha' or 'newmark'")
        if not 0.0 <= self.spectral_radius <= 1.0:
            raise ModelInputError("spectral_radius", self.spectral_radius, "must be in [0, 1]")


@dataclass(frozen=True, eq=False)
class ContactLaw:
    """A nonlinear contact law, given as its departure from the linear springs ``kh``.

    Attributes
    ----------
    correction : callable
        ``correction(x) -> c``: ``x`` ndarray (nw,), the compression of each
        contact about the static state [m] (``x = d . (q - q_static) + r``);
        ``c`` ndarray (nw,) [N], the force the law adds to the linear spring's
        ``P_j + kh x`` (compression positive). Must return 0 at ``x = 0``, so
        the linear static state stays the static state.
    name : str
        For messages and metadata (e.g. ``"hertz"``).
    scalar : callable or None
        Optional ``scalar(x: float) -> float``, the same correction for one contact in plain floats: the
        twins' user forces then evaluate the four contacts without numpy (a few microseconds per residual
        instead of ~10; the results agree with ``correction`` to round-off, not bit for bit).
    """

    correction: Callable
    name: str = "nonlinear"
    scalar: Callable | None = None


def _debug_stats(ss) -> None:
    """TIMESIM_EXUDYN_STATS=1 prints Exudyn's timer and Newton statistics (profiling aid)."""
    import os

    if os.environ.get("TIMESIM_EXUDYN_STATS"):
        ss.show.statistics = True
        ss.show.computationTime = True
        ss.timeIntegration.verboseMode = 1


def _legacy_loop() -> bool:
    """``TIMESIM_TWIN_LOOP=legacy`` selects the step loops as they were before issue 19 (A/B benchmarks only)."""
    import os

    return os.environ.get("TIMESIM_TWIN_LOOP", "").strip().lower() == "legacy"


def _solve(mbs, s: IntegratorSettings, n_steps: int, pre, post, reuse_pattern: bool, no_gc: bool = False) -> None:
    """Run Exudyn's implicit solver with the pre/post-step functions.

    An exception inside a user function (a bug, an I/O error) would
    reach the caller as Exudyn's generic ModelError; it is caught here, the
    step function returns False (Exudyn stops), and the original exception is
    re-raised, so the caller can tell and clean up (e.g. keep a partial log).
    SIGINT/SIGTERM are deferred during the solve: the step functions return
    False at the next step and :class:`freqsolver.interrupt.Interrupted` is
    raised after Exudyn has returned.
    """
    err: list = []

    def guard(fn):
        def wrapped(mbs_, t):
            if err or requested() is not None:  # Ctrl-C / SIGTERM: stop here, deferred() raises after the solve
                return False
            try:
                return fn(mbs_, t)
            except BaseException as exc:  # noqa: BLE001 - re-raised below
                err.append(exc)
                return False
        return wrapped

    mbs.SetPreStepUserFunction(guard(pre))
    if post is not None:
        mbs.SetPostStepUserFunction(guard(post))
    mbs.Assemble()
    ss = exu.SimulationSettings()
    ti = ss.timeIntegration
    ti.numberOfSteps = int(n_steps)
    ti.endTime = n_steps * s.dt
    ti.adaptiveStep = False
    ti.verboseMode = 0
    ti.newton.useModifiedNewton = True
    ti.newton.absoluteTolerance = s.newton_abs_tol
    if s.newton_rel_tol is not None:
        ti.newton.relativeTolerance = s.newton_rel_tol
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
    ss.linearSolver.reuseAnalyzedPattern = reuse_pattern
    _debug_stats(ss)
    import gc

    gc_was = gc.isenabled()
    if no_gc:  # the step functions make no reference cycles; the collector's passes cost ~5 % of a step
        gc.disable()
    try:
        with deferred():  # a signal only sets a flag while Exudyn runs: see freqsolver.interrupt
            ok = mbs.SolveDynamic(ss, autoAssemble=False)
    except Exception:
        if err:
            raise err[0] from None
        raise
    finally:
        if gc_was:
            gc.enable()
    if err:
        raise err[0]
    if ok is False:
        raise RuntimeError("Exudyn's dynamic solver failed")


def _solve_quietly(mbs, s: IntegratorSettings, n_steps: int, pre, post, reuse_pattern: bool, no_gc: bool = False) -> None:
    """:func:`_solve` with Exudyn's console off: for user functions that allocate per step by design, whose
    per-step-allocation warning would only alarm the user (``suppressWarnings`` does not cover that
    message; failures still raise, see :func:`_solve`)."""
    cfg = exu.config
    old = (cfg.suppressWarnings, cfg.printToConsole)
    cfg.suppressWarnings, cfg.printToConsole = True, False
    try:
        _solve(mbs, s, n_steps, pre, post, reuse_pattern=reuse_pattern, no_gc=no_gc)
    finally:
        cfg.suppressWarnings, cfg.printToConsole = old


def _state_views(mbs) -> tuple:
    """Views on Exudyn's own state vectors ``q, q_t, q_tt`` (``systemData.GetODE2Coordinates(copy=False)`` ...).

    They hold the numbers ``GetNodeOutput`` returns, without its calls (3 per recorded step in ``fixed``, 6 in
    ``moving``: ~10 % of a fixed run, measured). Take them inside a step function: the solver allocates the
    vectors when it starts (their address then stays for the whole solve, checked at every step of a run).
    """
    sd = mbs.systemData
    return sd.GetODE2Coordinates(copy=False), sd.GetODE2Coordinates_t(copy=False), sd.GetODE2Coordinates_tt(copy=False)


def _fetch_inputs(inputs: Callable, k: int, block: int, m: int) -> np.ndarray:
    """``inputs(k, k + block)`` as a float array of at least ``m`` rows (the applied ones)."""
    u = np.asarray(inputs(k, k + block), dtype=float)
    if u.ndim != 2 or u.shape[0] < m or u.shape[1] != block:
        raise ValueError(f"inputs({k}, {k + block}) returned shape {u.shape}, need ({m} or more, {block})")
    return u


def _add_nodes(mbs, q0: np.ndarray, sizes, qt0: np.ndarray | None = None) -> list:
    """One ``NodeGenericODE2`` per consecutive slice of ``q0`` (empty slices skipped), at rest unless ``qt0``."""
    nodes, a = [], 0
    for sz in sizes:
        if sz:
            v0 = [0.0] * sz if qt0 is None else list(qt0[a:a + sz])
            nodes.append(mbs.AddNode(NodeGenericODE2(referenceCoordinates=[0.0] * sz, initialCoordinates=list(q0[a:a + sz]),
                                                     initialCoordinates_t=v0, numberOfODE2Coordinates=sz)))
        a += sz
    return nodes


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
    contact_rows : ndarray, shape (nw, n), optional
        With ``law``: contact j's direction ``d_j = g_j - e_wj`` (rail read
        minus wheel), whose linear springs ``kh d_j d_j^T`` are in ``K``;
        input row j is contact j's irregularity [m].
    law : ContactLaw, optional
        Nonlinear contact law applied on top of those springs (None: linear).
    qt0 : ndarray, shape (n,), optional
        Initial velocities (default: at rest; e.g. an impact test).
    q_ref : ndarray, shape (n,), optional
        The static state, where the law's ``x`` is 0 (default: ``q0``; give
        it when ``q0`` is a disturbed start).

    Notes
    -----
    Coordinates are permuted so that the observed and excited ones form the
    first node; the permutation is internal: every array in and out of this
    class uses the caller's order.
    """

    def __init__(self, M, C, K, F0, B, observe, settings: IntegratorSettings, q0=None, *, contact_rows=None,
                 law: ContactLaw | None = None, qt0=None, q_ref=None):
        n = M.shape[0]
        B = sps.csr_matrix(B)
        excited = np.unique(B.nonzero()[0])
        observe = np.asarray(observe, dtype=int)
        if law is not None:  # the law reads the contact coordinates: they go into the small node too
            contact_rows = np.asarray(contact_rows, dtype=float)
            excited = np.union1d(excited, np.nonzero(np.any(contact_rows != 0, axis=0))[0])
        first = list(dict.fromkeys([int(i) for i in observe] + [int(i) for i in excited]))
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
        nodes = _add_nodes(mbs, q0p, [len(first), n - len(first)], None if qt0 is None else np.asarray(qt0, float)[perm])
        self._node_obs = nodes[0]
        self._obj = mbs.AddObject(ObjectGenericODE2(nodeNumbers=nodes, massMatrix=_container(Mp),
                                                    stiffnessMatrix=_container(Kp), dampingMatrix=_container(Cp),
                                                    forceVector=list(self._F0)))
        # inputs act only on the observation node: a small matrix-free object carries them
        self._f_in = np.zeros(len(first))
        self.law = law
        self._r_now = np.zeros(0)
        self._r_list: list = []  # the contact law's irregularity of the step, as floats (scalar law)
        self._legacy = _legacy_loop()
        extra = {}
        if law is not None:
            Dp = contact_rows[:, perm][:, : len(first)]  # contact directions on the small node
            qr = q0p if q_ref is None else np.asarray(q_ref, dtype=float)[perm]
            xs = Dp @ qr[: len(first)]  # static value of d . q (x is measured from it)
            r_now = self._r_now = np.zeros(Dp.shape[0])
            self._r_list[:] = [0.0] * Dp.shape[0]
            corr = law.correction
            DT = np.ascontiguousarray(-Dp.T)

            def contact_force(mbs_, t, item, q, q_t):
                # x = d.(q - q_static) + r at the current Newton iterate; the force -c d on the wheel/rail coordinates
                return DT @ corr(Dp @ np.asarray(q) - xs + r_now)

            self._legacy = _legacy_loop()
            if law.scalar is not None and not self._legacy:
                contact_force = _scalar_contact_force(Dp, xs, law.scalar, self._r_list)
            extra = {"forceUserFunction": contact_force, "jacobianUserFunction": _dummy_jacobian}
        self._obj_in = mbs.AddObject(ObjectGenericODE2(nodeNumbers=[self._node_obs], forceVector=list(self._f_in),
                                                       **extra))
        self._u = np.zeros(B.shape[1])
        OV = exu.OutputVariableType
        self._ov = (OV.Coordinates, OV.Coordinates_t, OV.Coordinates_tt)

    # -- run -----------------------------------------------------------------
    def run(self, n_steps: int, inputs: Callable, on_block: Callable, *, block: int = 1000,
            record_from: int = 1, record_every: int = 1) -> None:
        """Integrate ``n_steps`` steps of ``dt`` from t = 0 (state: ``q0``, at rest unless ``qt0`` was given).

        Parameters
        ----------
        n_steps : int
            Number of steps; step k ends at ``t_k = k dt``.
        inputs : callable
            ``inputs(k0, k1) -> ndarray (mu, k1 - k0)``, mu >= m: the inputs
            at ``t_k`` for k0 <= k < k1 (called block-wise, ahead of the
            integration). Rows 0..m-1 load the system; rows m.. (e.g. the
            inputs' rates) are only carried along to ``on_block``, so every
            recorded value comes from the one fetch the integrator used.
        on_block : callable
            ``on_block(ks, q, qt, qtt, u)``: ``ks`` (nb,) the recorded step
            indices, then disp, vel, acc of the observed coordinates, each
            ``(len(observe), nb)``, and all rows of the inputs ``u`` (mu, nb)
            at those steps.
        block : int
            Recorded samples per block (and input steps per fetch).
        record_from, record_every : int
            Record steps ``record_from + i * record_every`` only: reading the
            state costs more than the step itself, so steps that are not
            logged are not read.

        Notes
        -----
        One Python crossing per step: the pre-step function of step k + 1
        sets that step's load (precomputed for the block, one array row per step) and
        reads the state of step k, which Exudyn has finished and not yet
        touched (the same numbers a post-step function of step k reads, bit
        for bit: ``tests/timesim/test_fixed_model.py``); the last step's state
        is read after the solve. ``TIMESIM_TWIN_LOOP=legacy`` selects the
        previous loop (pre- and post-step functions, numpy per step).
        """
        if self._legacy:
            return self._run_legacy(n_steps, inputs, on_block, block=block, record_from=record_from,
                                    record_every=record_every)
        s = self.settings
        inv_dt = 1.0 / s.dt
        mbs = self.mbs
        no = len(self.observe)
        m = len(self._u)
        B = np.ascontiguousarray(self._B_obs)
        # with at most one load per coordinate, B @ U is B.dot(u) column by column exactly (a product and zeros)
        one_per_row = bool(np.all(np.count_nonzero(B, axis=1) <= 1))
        r_now, r_list = self._r_now, self._r_list
        nr = r_now.size
        list_law = self.law is not None and self.law.scalar is not None
        state = {"u": None, "u0": 1, "j": 0, "F": None, "r": None}

        def fetch(k):
            u = _fetch_inputs(inputs, k, block, m)
            F = B @ u[:m] if one_per_row else np.stack([B.dot(u[:m, i]) for i in range(block)], axis=1)
            # contiguous rows: Exudyn takes a float64 array in ~1.6 us, a list of the same numbers in ~5.7
            state["u"], state["u0"], state["F"] = u, k, np.ascontiguousarray(F.T)
            if nr:
                state["r"] = u[:nr].T.tolist()

        fetch(1)
        # only [:, :nb] of the buffers, written in this run, ever leaves (flush)
        buf = np.empty((3, no, block))
        ubuf = np.empty((state["u"].shape[0], block))
        kbuf = np.empty(block, dtype=np.int64)
        obs_node = self._node_obs
        obj_in = self._obj_in
        OVq, OVv, OVa = self._ov
        pos = self._obs_pos
        contiguous = np.array_equal(pos, np.arange(no))
        set_param = mbs.SetObjectParameter
        get_out = mbs.GetNodeOutput

        def flush():
            nb = state["j"]
            if nb:
                on_block(kbuf[:nb].copy(), buf[0, :, :nb].copy(), buf[1, :, :nb].copy(), buf[2, :, :nb].copy(),
                         ubuf[:, :nb].copy())
            state["j"] = 0

        views: list = []  # q, q_t, q_tt and the observed entries, taken at the first step (_state_views)

        def record(k, inside=True):
            """The state now is step k's: store it (the inputs of step k are in the current block)."""
            j = state["j"]
            if inside:
                if not views:
                    off = mbs.GetNodeODE2Index(obs_node)
                    views.extend((*_state_views(mbs), slice(off, off + no) if contiguous else pos + off))
                q, qt, qtt, sel = views
                buf[0, :, j] = q[sel]
                buf[1, :, j] = qt[sel]
                buf[2, :, j] = qtt[sel]
            elif contiguous:
                buf[0, :, j] = get_out(obs_node, OVq)[:no]
                buf[1, :, j] = get_out(obs_node, OVv)[:no]
                buf[2, :, j] = get_out(obs_node, OVa)[:no]
            else:
                buf[0, :, j] = np.asarray(get_out(obs_node, OVq))[pos]
                buf[1, :, j] = np.asarray(get_out(obs_node, OVv))[pos]
                buf[2, :, j] = np.asarray(get_out(obs_node, OVa))[pos]
            ubuf[:, j] = state["u"][:, k - state["u0"]]
            kbuf[j] = k
            state["j"] = j + 1
            if j + 1 == block:
                flush()

        def pre(mbs_, t):
            k = int(t * inv_dt + 0.5)  # t is the end-of-step time t_(n+1)
            kp = k - 1  # the step just finished (k = 1: the initial state, never recorded)
            if kp >= record_from and not (kp - record_from) % record_every:
                record(kp)  # before a fetch: step kp's inputs are in the current block
            i = k - state["u0"]
            if i >= block:
                fetch(k)
                i = 0
            set_param(obj_in, "forceVector", state["F"][i])
            if nr:  # the contact law reads the irregularity of this step
                if list_law:
                    r_list[:] = state["r"][i]
                else:
                    r_now[:] = state["u"][:nr, i]
            return True

        import os

        quiet = not os.environ.get("TIMESIM_EXUDYN_STATS")
        # the contact law's user force returns a new vector per call by design, and the load vector set each
        # step is a new one: with Timoshenko elements (more loaded coordinates) Exudyn counted 120 013
        # allocations in a 20 s run and printed its per-step-allocation warning (measured), which only alarms
        (_solve_quietly if quiet else _solve)(mbs, s, n_steps, pre, None, reuse_pattern=False, no_gc=True)
        if n_steps >= record_from and not (n_steps - record_from) % record_every:
            record(n_steps, inside=False)  # the last step has no next pre-step (and the solver has ended)
        flush()

    # -- run -----------------------------------------------------------------
    def _run_legacy(self, n_steps: int, inputs: Callable, on_block: Callable, *, block: int = 1000,
                    record_from: int = 1, record_every: int = 1) -> None:
        """:meth:`run` as it was before issue 19 (``TIMESIM_TWIN_LOOP=legacy``, for A/B benchmarks only)."""
        s = self.settings
        dt = s.dt
        inv_dt = 1.0 / dt
        mbs = self.mbs
        no = len(self.observe)
        m = len(self._u)
        state = {"u": None, "u0": 1, "j": 0}

        def fetch(k):
            state["u"], state["u0"] = _fetch_inputs(inputs, k, block, m), k

        fetch(1)
        # only [:, :nb] of the buffers, written in this run, ever leaves (flush)
        buf = np.empty((3, no, block))
        ubuf = np.empty((state["u"].shape[0], block))
        kbuf = np.empty(block, dtype=np.int64)
        obs_node = self._node_obs
        B = np.ascontiguousarray(self._B_obs)
        obj_in = self._obj_in
        OVq, OVv, OVa = self._ov
        pos = self._obs_pos
        contiguous = np.array_equal(pos, np.arange(no))
        set_param = mbs.SetObjectParameter
        r_now = self._r_now
        nr = r_now.size
        get_out = mbs.GetNodeOutput

        def flush():
            nb = state["j"]
            if nb:
                on_block(kbuf[:nb].copy(), buf[0, :, :nb].copy(), buf[1, :, :nb].copy(), buf[2, :, :nb].copy(),
                         ubuf[:, :nb].copy())
            state["j"] = 0

        def pre(mbs_, t):
            k = int(t * inv_dt + 0.5)  # t is the end-of-step time t_(n+1)
            i = k - state["u0"]
            if i >= block:
                fetch(k)
                i = 0
            set_param(obj_in, "forceVector", B.dot(state["u"][:m, i]))
            if nr:
                r_now[:] = state["u"][:nr, i]  # the contact law reads the irregularity of this step
            return True

        def post(mbs_, t):
            k = int(t * inv_dt + 0.5)
            if k < record_from or (k - record_from) % record_every:
                return True  # also skips Exudyn's call for the initial state (k = 0)
            j = state["j"]
            if contiguous:
                buf[0, :, j] = get_out(obs_node, OVq)[:no]
                buf[1, :, j] = get_out(obs_node, OVv)[:no]
                buf[2, :, j] = get_out(obs_node, OVa)[:no]
            else:
                buf[0, :, j] = np.asarray(get_out(obs_node, OVq))[pos]
                buf[1, :, j] = np.asarray(get_out(obs_node, OVv))[pos]
                buf[2, :, j] = np.asarray(get_out(obs_node, OVa))[pos]
            ubuf[:, j] = state["u"][:, k - state["u0"]]
            kbuf[j] = k
            state["j"] = j + 1
            if j + 1 == block:
                flush()
            return True

        import os

        if os.environ.get("TIMESIM_EXUDYN_STATS"):
            _solve(mbs, s, n_steps, pre, post, reuse_pattern=False)
        else:  # user forces return a new vector per call by design (the allocation warning showed with Timoshenko)
            _solve_quietly(mbs, s, n_steps, pre, post, reuse_pattern=False)
        flush()


def _scalar_contact_force(D: np.ndarray, xs: np.ndarray, scalar: Callable, r: list) -> Callable:
    """A ``forceUserFunction`` for contact directions ``D`` (nw, nq) in plain floats.

    ``x_j = D_j . q - xs_j + r_j`` over the few nonzero entries of ``D_j`` only (the Python list ``q`` is
    indexed, never converted), ``c_j = scalar(x_j)``, and the force ``-c_j D_j`` returned as a list.
    """
    nq = D.shape[1]
    rows = []
    for j in range(D.shape[0]):
        nz = np.nonzero(D[j])[0]
        rows.append((j, [int(i) for i in nz], [float(w) for w in D[j, nz]], float(xs[j])))

    def contact_force(mbs_, t, item, q, q_t):
        out = [0.0] * nq
        for j, idx, w, x0 in rows:
            x = -x0 + r[j]
            for i, wi in zip(idx, w):
                x += wi * q[i]
            c = scalar(x)
            for i, wi in zip(idx, w):
                out[i] -= c * wi
        return out

    return contact_force


def _dummy_jacobian(mbs, t, item, q, q_t, fODE2, fODE2_t):
    """A one-triplet user Jacobian: with it Exudyn adds K and D itself instead of
    differentiating the object numerically (dense, ~10 ms per update here)."""
    c = exu.MatrixContainer()
    c.SetWithSparseMatrix(_TINY, 1, 1, useDenseMatrix=False)
    return c


_TINY = np.array([[0, 0, 1e-300]])  # triplets must not be zero
_ROWS5 = np.repeat(np.arange(5), 5)  # (row, col) pattern of a 5 x 5 block, row-major
_COLS5 = np.tile(np.arange(5), 5)


class MovingContactTwin:
    """Vehicle on a ring track with moving contact points, integrated by Exudyn.

    Three nodes (vehicle, rail, supports) carry one linear ``ObjectGenericODE2``
    (track and vehicle without contact) and a second one on the vehicle and
    rail nodes holding the four contact springs: its sparse stiffness matrix
    ``sum_j kh d_j d_j^T`` (``d_j``: the Hermite shape functions of the
    element under wheel j on the rail coordinates, -1 on the wheel) and its
    load ``-kh r_j d_j`` are rewritten before every step for the wheels'
    positions at the end of the step (built for a whole block of steps at once,
    when the block's inputs are fetched; the step functions only hand rows to
    Exudyn and read the state). The residual is then evaluated in C++;
    modified Newton keeps a factorisation while it converges and refactorises
    when the wheels have moved enough for the contraction to drop.

    Parameters
    ----------
    M, C, K : scipy.sparse matrix, shape (n, n)
        Vehicle and ring track without contact springs, coordinates ordered
        vehicle (10), rail, supports (:mod:`timesim.assembly`).
    F0 : ndarray, shape (n,)
        Gravity [N].
    n_rail : int
        Number of rail coordinates (they follow the 10 vehicle coordinates).
    wheel_dofs : sequence of int
        Vehicle coordinate of each wheel.
    contact : callable
        ``contact(t) -> (dofs (nb, nw, 4), g (nb, nw, 4), g1 (nb, nw, 4), g2 (nb, nw, 4)[, c (nb, nw)])``
        for times ``t`` (nb,): the rail coordinates (indices into q) of the element under each wheel
        and the shape-function weights of deflection, slope and curvature (Timoshenko elements: and
        the interior-load compliance ``c``), for a whole block of steps at once.
    kh : float
        Contact stiffness [N/m].
    q0 : ndarray, shape (n,)
        Initial coordinates (static equilibrium with the wheels at t = 0).
    settings : IntegratorSettings
    speed : float
        Speed of the contact points along the rail [m/s] (for the total
        time derivatives of the rail deflection under the wheels).
    law : ContactLaw, optional
        Nonlinear contact law on top of the springs (None: linear). Its
        ``x_j`` is ``d_j . q + r_j`` minus its value in ``q0`` at t = 0.
    """

    def __init__(self, M, C, K, F0, n_rail, wheel_dofs, contact, kh, q0, settings: IntegratorSettings, speed: float = 0.0,
                 law: ContactLaw | None = None):
        n = M.shape[0]
        self.speed = float(speed)
        self.n, self.n_rail = n, n_rail
        self.settings = settings
        self.kh = float(kh)
        self.contact = contact
        self.wheel_dofs = np.asarray(wheel_dofs, dtype=int)
        self.q0 = np.asarray(q0, dtype=float)
        SC = exu.SystemContainer()
        mbs = SC.AddSystem()
        self._SC, self.mbs = SC, mbs
        self._nodes = _add_nodes(mbs, self.q0, [10, n_rail, n - 10 - n_rail])
        mbs.AddObject(ObjectGenericODE2(nodeNumbers=self._nodes, massMatrix=_container(M), stiffnessMatrix=_container(K),
                                        dampingMatrix=_container(C), forceVector=list(np.asarray(F0, float)),
                                        jacobianUserFunction=_dummy_jacobian))
        self._nc = 10 + n_rail  # coordinates of the contact object (vehicle + rail nodes)
        nw = self.wheel_dofs.size
        empty = exu.MatrixContainer()
        empty.SetWithSparseMatrix(np.zeros((0, 3)), self._nc, self._nc, useDenseMatrix=False)
        trip0, F0c, idx0, d0 = self._contact_block(np.zeros(1), np.zeros((1, nw)))
        Kc = exu.MatrixContainer()
        Kc.SetWithSparseMatrix(trip0[0], self._nc, self._nc, useDenseMatrix=False)
        Fc = F0c[0]
        # the elements under the wheels at the current step, rewritten in place by the pre-step function
        # (the contact law's user force reads them)
        self._idx, self._d = idx0[0].copy(), d0[0].copy()
        # the same rows as lists, for the contact law in plain floats (t = 0 until the first step)
        self._rows_now: list = [self._idx.tolist(), self._d.tolist(), [0.0] * nw]
        self._scalar_law = False
        self.law = law
        self._r_now = np.zeros(nw)
        self._legacy = _legacy_loop()
        extra = {}
        if law is not None:
            # x is measured from the static state at t = 0 (its d . q0, r = 0)
            xs = (self._d * self.q0[self._idx]).sum(1)
            idx, d, r_now, corr = self._idx, self._d, self._r_now, law.correction
            Fu = np.zeros(self._nc)

            def contact_force(mbs_, t, item, q, q_t):
                # idx, d: the elements under the wheels at this step (set by the pre-step function)
                qa = np.asarray(q)
                c = corr((d * qa[idx]).sum(1) + r_now - xs)
                Fu[:] = 0.0
                Fu[idx.ravel()] = (-c[:, None] * d).ravel()  # wheels are metres apart: no coordinate twice
                return Fu

            self._scalar_law = law.scalar is not None and not self._legacy
            if self._scalar_law:
                contact_force = self._scalar_contact_force(xs, law.scalar)
            extra = {"forceUserFunction": contact_force}
        self._obj_c = mbs.AddObject(ObjectGenericODE2(nodeNumbers=self._nodes[:2], massMatrix=empty, dampingMatrix=empty,
                                                      stiffnessMatrix=Kc, forceVector=list(Fc.copy()),
                                                      jacobianUserFunction=_dummy_jacobian, **extra))

    def _scalar_contact_force(self, xs: np.ndarray, scalar: Callable) -> Callable:
        """The contact law's user force in plain floats: reads the 5 coordinates of each contact from the
        list ``q`` (never converts its ~250 entries), returns the force as an array with 20 entries set.

        The step's rows as lists come from the pre-step function (:attr:`_rows_now`, converted once per
        block of steps) rather than once per Newton iteration (7.6 per step)."""
        nw = self._idx.shape[0]
        xs = [float(v) for v in xs]
        Fu = np.zeros(self._nc)
        touched: list = []
        rows = self._rows_now

        def contact_force(mbs_, t, item, q, q_t):
            nonlocal touched
            I, W, r = rows
            Fu[touched] = 0.0
            vals = []
            for j in range(nw):
                ij, wj = I[j], W[j]
                x = (wj[0] * q[ij[0]] + wj[1] * q[ij[1]] + wj[2] * q[ij[2]] + wj[3] * q[ij[3]] + wj[4] * q[ij[4]]
                     + r[j] - xs[j])
                c = scalar(x)
                vals.extend([-c * w for w in wj])
            touched = [i for ij in I for i in ij]
            Fu[touched] = vals  # wheels are metres apart: no coordinate twice
            return Fu

        return contact_force

    def _contact_block(self, t: np.ndarray, r: np.ndarray):
        """The contact springs' triplets and load for the steps ending at the times ``t``.

        Parameters
        ----------
        t : ndarray, shape (nb,)
            End-of-step times [s].
        r : ndarray, shape (nb, nw)
            Irregularity under each wheel at those times [m].

        Returns
        -------
        trip : ndarray, shape (nb, nw * 25, 3)
            Per step, the (row, col, value) triplets of ``sum_j k_j d_j d_j^T`` [N/m].
        F : ndarray, shape (nb, nc)
            Per step, the load ``-k_j r_j d_j`` on the contact object's coordinates [N].
        idx : ndarray of int, shape (nb, nw, 5)
            Per step, the coordinates of ``d_j``: the element's four rail coordinates, then the wheel.
        d : ndarray, shape (nb, nw, 5)
            Per step, ``d_j``: the element's shape-function weights, then -1.
        """
        geo = self.contact(t)
        dofs, g = geo[0], geo[1]
        nb, nw = dofs.shape[0], self.wheel_dofs.size
        # Timoshenko elements: the element's interior-load compliance c_j in series with the spring,
        # k_j = kh / (1 + kh c_j) (c_j = 0 on a node; Hermite elements give no c and kh itself)
        k = self.kh if len(geo) < 5 else (self.kh / (1.0 + self.kh * geo[4]))[:, :, None]
        idx = np.zeros((nb, nw, 5), dtype=np.int64)
        idx[:, :, :4] = dofs
        idx[:, :, 4] = self.wheel_dofs
        d = -np.ones((nb, nw, 5))
        d[:, :, :4] = g
        # a shape function that is exactly 0 (wheel on a node) would give a zero triplet,
        # which Exudyn rejects; 1e-300 instead changes nothing physically
        dd = np.where(d == 0.0, 1e-300, d)
        trip = np.zeros((nb, nw * 25, 3))
        trip[:, :, 0] = idx[:, :, _ROWS5].reshape(nb, -1)
        trip[:, :, 1] = idx[:, :, _COLS5].reshape(nb, -1)
        trip[:, :, 2] = ((k[:, :, :, None] if len(geo) > 4 else k) * (dd[:, :, :, None] * dd[:, :, None, :])).reshape(nb, -1)
        F = np.zeros((nb, self._nc))
        # the bump pushes the wheel up and the rail down; wheels are metres apart: no coordinate twice
        F[np.arange(nb)[:, None], idx.reshape(nb, -1)] = (-k * r[:, :, None] * d).reshape(nb, -1)
        return trip, F, idx, d

    def run(self, n_steps: int, inputs: Callable, on_block: Callable, *, block: int = 1000,
            record_from: int = 1, record_every: int = 1) -> None:
        """Integrate and record.

        Parameters
        ----------
        n_steps : int
            Number of steps of ``dt``; step k ends at ``t_k = k dt``.
        inputs : callable
            ``inputs(k0, k1) -> ndarray (mu, k1 - k0)``, mu >= nw: rows
            0..nw-1 the irregularity at the wheels at ``t_k`` [m], fetched
            block-wise ahead of the integration; rows nw.. (e.g. its rates)
            are only carried along to ``on_block`` in ``rail["u"]``.
        on_block : callable
            Receives the recorded samples (below).
        block : int
            Recorded samples per block.
        record_from, record_every : int
            Record steps ``record_from + i * record_every``.

        Notes
        -----
        ``on_block(ks, q_vehicle, qt_vehicle, qtt_vehicle, rail)`` receives the
        vehicle coordinates (10, nb) and ``rail``, a dict with the rail
        deflection ``w`` and its total time derivatives ``w_t``, ``w_tt``
        along each contact point (nw, nb), the linear springs' compression
        coordinate ``x = w + r - z_w`` (nw, nb) [m] and their force ``f = kh x``
        (nw, nb) [N, total, compression positive], and all rows of the inputs ``u`` (mu, nb).
        """
        s = self.settings
        dt = s.dt
        inv_dt = 1.0 / dt
        mbs = self.mbs
        kh = self.kh
        wd = self.wheel_dofs
        nw = wd.size
        V = self.speed
        nc = self._nc
        law, scalar_law = self.law is not None, self._scalar_law
        state = {"u": None, "u0": 1, "j": 0, "trip": None, "F": None, "idx": None, "d": None, "r": None, "dofs": None}

        def fetch(k):
            # the whole block's contact geometry and matrices at once, at the times Exudyn will give the
            # step functions (t_k = k dt, bit for bit); per step only the hand-over to Exudyn is left
            u = _fetch_inputs(inputs, k, block, nw)
            t = np.arange(k, k + block) * dt
            r = np.ascontiguousarray(u[:nw].T)
            trip, F, idx, d = self._contact_block(t, r)
            state.update(u=u, u0=k, trip=trip, F=F, idx=idx, d=d, r=r, dofs=np.ascontiguousarray(idx[:, :, :4]))
            if scalar_law:  # the law's rows as lists, once per block
                state["rows"] = (idx.tolist(), d.tolist(), r.tolist())

        fetch(1)
        # only [:, :nb] of the buffers, written in this run, ever leaves (flush)
        bufv = np.zeros((3, 10, block))
        bufq = np.zeros((3, block, nw, 4))  # rail coordinates of the element under each wheel
        bufu = np.zeros((state["u"].shape[0], block))
        kbuf = np.zeros(block, dtype=np.int64)

        obj_c = self._obj_c
        set_param = mbs.SetObjectParameter
        r_now, idx_now, d_now, rows_now = self._r_now, self._idx, self._d, self._rows_now
        Container = exu.MatrixContainer

        def pre(mbs_, t):
            k = int(t * inv_dt + 0.5)  # end-of-step time
            i = k - state["u0"]
            if i >= block:
                fetch(k)
                i = 0
            Kc = Container()
            Kc.SetWithSparseMatrix(state["trip"][i], nc, nc, useDenseMatrix=False)
            set_param(obj_c, "stiffnessMatrix", Kc)
            set_param(obj_c, "forceVector", state["F"][i])
            # the contact law's user force reads this step's elements and irregularity
            if scalar_law:
                I, W, R = state["rows"]
                rows_now[:] = [I[i], W[i], R[i]]
            elif law:
                idx_now[:] = state["idx"][i]
                d_now[:] = state["d"][i]
                r_now[:] = state["r"][i]
            return True

        nv, nr = self._nodes[0], self._nodes[1]
        views: list = []  # q, q_t, q_tt, taken at the first recorded step (_state_views)

        def flush():
            nb = state["j"]
            state["j"] = 0
            if not nb:
                return
            ks = kbuf[:nb].copy()
            geo = self.contact(ks * dt)  # the steps' times again: one call per block, cheaper than keeping rows per step
            g, g1, g2 = geo[1:4]
            qr, qrt, qrtt = bufq[0, :nb], bufq[1, :nb], bufq[2, :nb]
            qv = bufv[0, :, :nb].copy()
            u = bufu[:, :nb].copy()
            w = (g * qr).sum(-1).T
            # total derivatives along the contact point moving at V
            w_t = ((g * qrt).sum(-1) + V * (g1 * qr).sum(-1)).T
            w_tt = ((g * qrtt).sum(-1) + 2 * V * (g1 * qrt).sum(-1) + V * V * (g2 * qr).sum(-1)).T
            x = w + u[:nw] - qv[wd]
            if len(geo) > 4:  # series compliance: force k_j x; true compression and rail deflection less c_j f
                c = geo[4].T
                f = kh * x / (1.0 + kh * c)
                x = x - c * f
                w = w - c * f
            rail = {"w": np.ascontiguousarray(w), "w_t": np.ascontiguousarray(w_t), "w_tt": np.ascontiguousarray(w_tt),
                    "x": np.ascontiguousarray(x), "f": kh * x, "u": u}
            on_block(ks, qv, bufv[1, :, :nb].copy(), bufv[2, :, :nb].copy(), rail)

        def post(mbs_, t):
            k = int(t * inv_dt + 0.5)
            if k < record_from or (k - record_from) % record_every:
                return True
            j = state["j"]
            i = k - state["u0"]  # this step's row of the current input block (the pre-step fetched it)
            if not views:
                # the nodes hold q in its own order (vehicle, rail, supports): a contact's rail coordinates index them
                if (mbs.GetNodeODE2Index(nv), mbs.GetNodeODE2Index(nr)) != (0, 10):
                    raise RuntimeError("moving twin: the vehicle and rail nodes are not q[0:10] and q[10:]")
                views.extend(_state_views(mbs))
            q, qt, qtt = views
            bufv[0, :, j] = q[:10]
            bufv[1, :, j] = qt[:10]
            bufv[2, :, j] = qtt[:10]
            dofs = state["dofs"][i]
            bufq[0, j] = q[dofs]
            bufq[1, j] = qt[dofs]
            bufq[2, j] = qtt[dofs]
            bufu[:, j] = state["u"][:, i]
            kbuf[j] = k
            state["j"] = j + 1
            if j + 1 == block:
                flush()
            return True

        _solve_quietly(mbs, s, n_steps, pre, post, reuse_pattern=True, no_gc=not self._legacy)
        flush()
