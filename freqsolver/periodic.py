"""The infinite periodic track: cell transfer matrix, semi-infinite stiffness, wheel receptances.

A *cell* is one sleeper bay: the support at its left (lower-x) node plus the
rail span to the next sleeper. Its state at a section is ``(q, p)``: rail
deflection and rotation ``q = (w, theta)`` and ``p`` the end force of the
cell on the left (``p = f_b`` of the left cell ``= -f_a`` of the right cell).
With the cell's dynamic stiffness ``[[Kaa, Kab], [Kba, Kbb]]`` the transfer
matrix is

    S = [[-Kab^-1 Kaa, -Kab^-1], [Kba - Kbb Kab^-1 Kaa, -Kbb Kab^-1]],

symplectic with the plain transpose (``S^T J S = J``) because the dynamic
stiffness is complex symmetric.

Numerics (see docs/conventions.md): everything here is non-dimensional,
lengths in units of the sleeper spacing ``l`` and forces in ``EI/l^2``
(translational stiffness scales by ``l^3/EI``); in SI the transfer matrix has
condition numbers 1e15-1e18. Waves are never propagated with powers of S:
only decaying waves are raised to powers, so every factor is bounded by one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .errors import ModelInputError
from .linalg import T, block_tridiag_solve, eye, mm, solve2
from .params import TrackParams
from .rail import hermite_element, hermite_shape, pinned_pinned_frequency, span_stiffness_exact
from .support import support_response
from .timoshenko import span_stiffness_timoshenko

__all__ = [
    "PeriodicTrack",
    "TrackResponse",
    "transfer_matrix",
    "symplectic_J",
    "wheel_layout",
    "max_frequency",
]


def symplectic_J() -> np.ndarray:
    """The 4 x 4 symplectic unit ``[[0, I], [-I, 0]]``."""
    J = np.zeros((4, 4))
    J[:2, 2:] = np.eye(2)
    J[2:, :2] = -np.eye(2)
    return J


def transfer_matrix(Kc: np.ndarray) -> np.ndarray:
    """Transfer matrix of a cell from its dynamic stiffness.

    Parameters
    ----------
    Kc : ndarray, shape (4, 4, nf)
        Cell dynamic stiffness over ``(q_a, q_b)`` (non-dimensional).

    Returns
    -------
    S : ndarray, shape (4, 4, nf)
        ``(q_b, p_b) = S (q_a, p_a)``.
    """
    Kaa, Kab, Kba, Kbb = Kc[:2, :2], Kc[:2, 2:], Kc[2:, :2], Kc[2:, 2:]
    X = solve2(Kab, np.concatenate([Kaa, eye(2, Kc.shape[2])], axis=1))  # Kab^-1 [Kaa, I]
    S11, S12 = -X[:, :2], -X[:, 2:]
    S21 = Kba + mm(Kbb, S11)
    S22 = mm(Kbb, S12)
    return np.concatenate([np.concatenate([S11, S12], axis=1), np.concatenate([S21, S22], axis=1)], axis=0)


def _big_root(lam: np.ndarray) -> np.ndarray:
    """The root of mu^2 - lam mu + 1 = 0 with |mu| >= 1, computed without cancellation."""
    s = np.sqrt(lam * lam - 4.0 + 0j)
    a, b = (lam + s) / 2, (lam - s) / 2
    return np.where(np.abs(a) >= np.abs(b), a, b)


def wave_eigenvalues(S: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Growing eigenvalues (|nu| > 1) of a symplectic 4 x 4 stack, shape (2, nf) each.

    The characteristic polynomial of a symplectic matrix is palindromic,
    ``mu^4 - c1 mu^3 + c2 mu^2 - c1 mu + 1``; with ``lambda = mu + 1/mu`` it
    reduces to ``lambda^2 - c1 lambda + c2 - 2 = 0``.

    Parameters
    ----------
    S : ndarray, shape (4, 4, nf)
        Non-dimensional cell transfer matrix (:func:`transfer_matrix`),
        symplectic with the plain transpose.

    Returns
    -------
    nu_grow, mu_decay : ndarray, shape (2, nf)
        The two eigenvalues with |.| > 1 and their reciprocals.
    """
    c1 = S[0, 0] + S[1, 1] + S[2, 2] + S[3, 3]
    c2 = 0
    for i in range(4):
        for j in range(i + 1, 4):
            c2 = c2 + S[i, i] * S[j, j] - S[i, j] * S[j, i]
    sq = np.sqrt(c1 * c1 - 4.0 * (c2 - 2.0) + 0j)
    la = np.where(np.abs(c1 + sq) >= np.abs(c1 - sq), (c1 + sq) / 2, (c1 - sq) / 2)
    lb = (c2 - 2.0) / la
    nu = np.stack([_big_root(la), _big_root(lb)])
    return nu, 1.0 / nu


def _invariant_graph(S: np.ndarray, remove: np.ndarray, sign: float) -> np.ndarray:
    """``P`` with ``p = P q`` on the 2-D invariant subspace left after removing two eigenvalues.

    ``Y = (S - r1 I)(S - r2 I)`` has rank 2 and its range is the wanted
    subspace (Cayley-Hamilton); ``P = Yp Yq^H (Yq Yq^H)^-1`` fits all four columns.
    """
    # S - r I: only the diagonal changes (the off-diagonal r * 0 terms are exact zeros)
    A, B = S.copy(), S.copy()
    for i in range(4):
        A[i, i] -= remove[0]
        B[i, i] -= remove[1]
    Y = mm(A, B)
    Yq, Yp = Y[:2], Y[2:]
    YqH = np.conj(T(Yq))
    G = mm(Yq, YqH)
    P = T(solve2(T(G), T(mm(Yp, YqH))))  # (Yp Yq^H) G^-1 via G^T X^T = (...)^T
    return sign * P


@dataclass(frozen=True, eq=False)
class TrackResponse:
    """Rail response to unit contact forces at the wheels, for one frequency grid.

    Attributes
    ----------
    omega : ndarray, shape (nf,)
        [rad/s].
    R : ndarray, shape (nw, nw, nf)
        Rail receptance [m/N]: rail deflection under wheel j per unit
        downward force at wheel k.
    R_sleeper_node : ndarray, shape (nw, nw, nf)
        Rail deflection [m/N] at the sleeper at the lower-x end of wheel j's
        bay per unit downward force at wheel k.
    t_sleeper, t_ballast : ndarray, shape (nf,)
        Sleeper and ballast deflection per unit rail deflection at the seat [-].
    bay_offsets : tuple of float
        Position of wheel j past the sleeper behind it [m].
    """

    omega: np.ndarray
    R: np.ndarray
    R_sleeper_node: np.ndarray
    t_sleeper: np.ndarray
    t_ballast: np.ndarray
    bay_offsets: tuple


def wheel_layout(X: np.ndarray, l: float) -> tuple[np.ndarray, np.ndarray]:
    """Bay index and offset of track positions.

    Parameters
    ----------
    X : ndarray, shape (nw,)
        Positions along the track [m]; sleeper n stands at ``x = n l``.
    l : float
        Sleeper spacing [m].

    Returns
    -------
    bay : ndarray of int, shape (nw,)
        Sleeper index at the lower-x end of the bay that holds each position.
    xi : ndarray, shape (nw,)
        Offset past that sleeper, ``0 <= xi < l`` [m].
    """
    X = np.asarray(X, dtype=float)
    u = X / l
    bay = np.floor(u + 1e-9).astype(int)  # a wheel within 1e-9 l of a sleeper stands on it
    xi = np.clip(X - bay * l, 0.0, None)
    xi = np.where(xi < 1e-9 * l, 0.0, xi)
    return bay, xi


def max_frequency(track: TrackParams) -> float:
    """Highest frequency [Hz] the track model serves: 0.95 x the bay's pinned-pinned frequency.

    The limit is physical: the rail is an Euler-Bernoulli beam without shear
    or rotary inertia, and near the pinned-pinned frequency (``beta l = pi``,
    about 1.4 kHz for the baseline) that model no longer describes a real
    rail. The exact span series itself
    (:func:`~freqsolver.rail.span_stiffness_exact`) is accurate up to
    ``beta L = 8``. The same limit is kept for ``rail_model = "timoshenko"``:
    its pinned-pinned frequency lies below it (1.05 kHz on the baseline), so
    that resonance is inside the range.

    Parameters
    ----------
    track : TrackParams

    Returns
    -------
    float
        ``0.95 pi / (2 l^2) sqrt(EI/m)`` [Hz].
    """
    return 0.95 * pinned_pinned_frequency(track.rail.EI, track.rail.m, track.l)


class PeriodicTrack:
    """The infinite periodic track at a set of frequencies.

    Parameters
    ----------
    track : TrackParams
    omega : array_like, shape (nf,)
        Angular frequencies [rad/s], > 0, at most ``2 pi max_frequency(track)``.

    Attributes
    ----------
    K_right, K_left : ndarray, shape (2, 2, nf)
        Non-dimensional dynamic stiffness of the semi-infinite track to the
        right of a sleeper section (including that sleeper's support) and to
        its left (excluding it).
    S : ndarray, shape (4, 4, nf)
        Non-dimensional cell transfer matrix.
    """

    def __init__(self, track: TrackParams, omega):
        omega = np.atleast_1d(np.asarray(omega, dtype=float))
        fmax = max_frequency(track)
        if omega.size == 0 or not np.all(np.isfinite(omega)) or np.any(omega <= 0) or np.any(omega > 2 * np.pi * fmax * (1 + 1e-12)):
            raise ModelInputError("f", f"{omega.min() / 2 / np.pi:.6g}..{omega.max() / 2 / np.pi:.6g} Hz" if omega.size else "[]",
                                  f"frequencies must lie in (0, {fmax:.1f}] Hz for this track "
                                  "(0.95 x the pinned-pinned frequency of one bay)")
        self.track = track
        self.omega = omega
        self.l = track.l
        self.EI = track.rail.EI
        self.nf = omega.size
        self.k_scale = self.l**3 / self.EI  # physical stiffness [N/m] -> non-dimensional
        k_sup, self.t_sleeper, self.t_ballast = support_response(track.support, omega)
        self.k_sup = k_sup * self.k_scale
        self._span_cache: dict = {}
        self._stretch_cache: dict = {}
        self._squares: dict = {}

    # the cell's transfer matrix and waves are computed on first use: the compiled solve
    # (freqsolver.compiled) uses the layout and checks of this class but computes them itself
    @cached_property
    def _waves(self) -> dict:
        cell = self.span(self.l).copy()
        cell[0, 0] += self.k_sup
        S = transfer_matrix(cell)
        nu, mu = wave_eigenvalues(S)
        K_right = _invariant_graph(S, nu, -1.0)  # f = K_right q, decaying in +x
        K_left = _invariant_graph(S, mu, +1.0)  # f = K_left q, decaying in -x
        S11, S12, S22 = S[:2, :2], S[:2, 2:], S[2:, 2:]
        return {"K_cell": cell, "S": S, "mu_decay": mu, "K_right": K_right, "K_left": K_left,
                "A_right": S11 - mm(S12, K_right),  # q_{k+1} = A_right q_k on right-decaying waves
                "A_left_inv": T(S22) - mm(T(S12), K_left)}  # q_{k-1} = A_left_inv q_k on left-decaying waves

    K_cell = property(lambda self: self._waves["K_cell"], doc="Cell dynamic stiffness, shape (4, 4, nf).")
    S = property(lambda self: self._waves["S"], doc="Cell transfer matrix, shape (4, 4, nf).")
    mu_decay = property(lambda self: self._waves["mu_decay"], doc="Decaying wave eigenvalues, shape (2, nf).")
    K_right = property(lambda self: self._waves["K_right"], doc="Semi-infinite stiffness to the right, (2, 2, nf).")
    K_left = property(lambda self: self._waves["K_left"], doc="Semi-infinite stiffness to the left, (2, 2, nf).")
    A_right = property(lambda self: self._waves["A_right"], doc="Right-decaying wave map, (2, 2, nf).")
    A_left_inv = property(lambda self: self._waves["A_left_inv"], doc="Left-decaying wave map, (2, 2, nf).")

    # -- element pieces (non-dimensional) ---------------------------------
    def _scale(self, K: np.ndarray) -> np.ndarray:
        D = np.array([self.l, 1.0, self.l, 1.0])
        fac = (self.l / self.EI) * np.outer(D, D)
        return (K * fac.reshape(fac.shape + (1,) * (K.ndim - 2))).astype(complex, copy=False)

    def span(self, L: float) -> np.ndarray:
        """Non-dimensional dynamic stiffness of a rail span of length ``L`` (cached).

        Exact Euler-Bernoulli for ``rail_model = "exact"``, exact Timoshenko
        (:func:`~freqsolver.timoshenko.span_stiffness_timoshenko`) for
        ``"timoshenko"``; for ``"fe"`` the span is made of Hermite elements of
        the bay's element length.

        Parameters
        ----------
        L : float
            Span length [m], > 0. The exact model needs ``beta L <= 8``,
            which holds for ``L <= l`` up to :func:`max_frequency`.

        Returns
        -------
        ndarray, shape (4, 4, nf), complex
            Over ``(w1/l, theta1, w2/l, theta2)``, end forces in ``EI/l^2``
            and moments in ``EI/l``: a translational entry is the SI
            stiffness [N/m] times ``l^3/EI``.
        """
        self.prepare_spans([L])
        return self._span_cache[round(L / self.l, 12)]

    def prepare_spans(self, lengths) -> None:
        """Compute and cache the spans of several lengths (exact model: in one vectorised pass).

        Parameters
        ----------
        lengths : iterable of float
            Span lengths [m], > 0; lengths equal to 12 digits in units of
            ``l`` share one cache entry.
        """
        keys = {round(L / self.l, 12): L for L in lengths}
        todo = [k for k in keys if k not in self._span_cache]
        if not todo:
            return
        r = self.track.rail
        if self.track.rail_model == "fe":
            from .rail import span_stiffness_fe

            ne = self.track.fe_elements
            for k in todo:
                n_el = max(1, round(keys[k] / (self.l / ne)))
                self._span_cache[k] = self._scale(span_stiffness_fe(r.EI, r.m, keys[k], n_el, self.omega))
            return
        Ls = np.array([keys[k] for k in todo])
        if self.track.rail_model == "timoshenko":
            K = self._scale(span_stiffness_timoshenko(r.EI, r.m, r.rhoI, r.kGA, Ls, self.omega))
        else:
            K = self._scale(span_stiffness_exact(r.EI, r.m, Ls, self.omega))
        for i, k in enumerate(todo):
            self._span_cache[k] = K[:, :, i]

    def element(self) -> np.ndarray:
        """Non-dimensional dynamic stiffness of one Hermite element of the bay, shape (4, 4, nf)."""
        key = ("element",)
        if key not in self._span_cache:
            r = self.track.rail
            Ke, Me = hermite_element(r.EI, r.m, self.l / self.track.fe_elements)
            K = (Ke[:, :, None] - self.omega**2 * Me[:, :, None]).astype(complex)
            self._span_cache[key] = self._scale(K)
        return self._span_cache[key]

    def stretch(self, n: int) -> np.ndarray:
        """Two-port stiffness of ``n >= 1`` unloaded cells (supports at nodes 0..n-1), shape (4, 4, nf).

        Written with decaying waves only: on the state at node k,
        ``v_k = [I; -K_right] A_right^k a + [I; K_left] A_left^(k-n) b``,
        and both powers have spectral radius below one.

        Parameters
        ----------
        n : int
            Number of cells, >= 1.

        Returns
        -------
        ndarray, shape (4, 4, nf), complex
            Non-dimensional, over ``(q_0, q_n)`` with ``q = (w/l, theta)``,
            scaled as :meth:`span`.
        """
        if n in self._stretch_cache:
            return self._stretch_cache[n]
        E = self._power(self.A_right, "right", n)
        F = self._power(self.A_left_inv, "left", n)
        I2 = eye(2, self.nf)
        W = solve2(I2 - mm(E, F), I2)  # W = (I - E F)^-1, so E F W = W E F = W - I
        FW = mm(F, W)
        WE_FWE = mm(np.concatenate([W, FW], axis=0), E)  # [W E; F W E]
        KR = self.K_right
        # with S = K_right + K_left and E (I + F W E) = W E: T11 = KR + S F W E, T12 = -S F W,
        # T21 = -S W E, T22 = S W - KR; the four products with S in one (5 products instead of 12)
        SP = mm(KR + self.K_left, np.concatenate([WE_FWE[2:], FW, WE_FWE[:2], W], axis=1))
        out = np.concatenate([np.concatenate([KR + SP[:, 0:2], -SP[:, 2:4]], axis=1),
                              np.concatenate([-SP[:, 4:6], SP[:, 6:8] - KR], axis=1)], axis=0)
        self._stretch_cache[n] = out
        return out

    def _power(self, A: np.ndarray, key: str, n: int) -> np.ndarray:
        """``A**n`` by repeated squaring, sharing the squares between calls."""
        sq = self._squares.setdefault(key, [A])
        result = None
        k = 0
        while n:
            if k == len(sq):
                sq.append(mm(sq[-1], sq[-1]))
            if n & 1:
                result = sq[k] if result is None else mm(result, sq[k])
            n >>= 1
            k += 1
        return result if result is not None else eye(2, self.nf)

    def point_receptance_sleeper(self) -> np.ndarray:
        """Rail receptance [m/N] at a sleeper of the unloaded infinite track, shape (nf,)."""
        K = self.K_right + self.K_left
        return (K[1, 1] / (K[0, 0] * K[1, 1] - K[0, 1] * K[1, 0])) * self.k_scale

    # -- loaded track ------------------------------------------------------
    def response(self, X, coupling: str = "coupled") -> TrackResponse:
        """Rail receptances at wheels standing at track positions ``X``.

        Parameters
        ----------
        X : array_like, shape (nw,)
            Contact positions along the track [m] (sleeper n at ``n l``).
        coupling : {"coupled", "independent"}
            ``"coupled"``: one infinite track carries all wheels (full
            receptance matrix). ``"independent"``: each wheel on its own
            infinite track (the paper's Eq. 8; diagonal receptance).

        Returns
        -------
        TrackResponse
        """
        X = np.asarray(X, dtype=float)
        nw = X.size
        if coupling not in ("coupled", "independent"):
            raise ModelInputError("coupling", coupling, "must be 'coupled' or 'independent'")
        bay, xi = wheel_layout(X, self.l)
        R = np.zeros((nw, nw, self.nf), dtype=complex)
        Rs = np.zeros((nw, nw, self.nf), dtype=complex)
        groups = [list(range(nw))] if coupling == "coupled" else [[j] for j in range(nw)]
        if self.track.rail_model in ("exact", "timoshenko"):  # every sub-span length in one vectorised pass
            lengths = [self.l]
            for b in set(bay.tolist()):
                _, links, _ = self._bay_nodes([float(x) for x in xi[bay == b]])
                lengths += [lk * self.l for lk in links]
            if coupling == "independent":
                for x in xi:
                    lengths += [lk * self.l for lk in self._bay_nodes([float(x)])[1]]
            self.prepare_spans(lengths)
        for g in groups:
            r, rs = self._solve_chain(bay[g], xi[g])
            R[np.ix_(g, g)] = r
            Rs[np.ix_(g, g)] = rs
        return TrackResponse(omega=self.omega, R=R * self.k_scale, R_sleeper_node=Rs * self.k_scale,
                             t_sleeper=self.t_sleeper, t_ballast=self.t_ballast,
                             bay_offsets=tuple(float(x) for x in xi))

    def _bay_nodes(self, xis: list[float]):
        """Local nodes of a loaded bay and how each contact reads the rail.

        Returns positions (in units of l), link lengths, and per contact a
        list of (local node, weights over (w, theta)) pairs (non-dimensional).
        """
        if self.track.rail_model == "fe":
            ne = self.track.fe_elements
            h = 1.0 / ne
            pos = [k * h for k in range(ne + 1)]
            reads = []
            for x in xis:
                s = x / self.l
                e = min(int(math.floor(s / h + 1e-12)), ne - 1)
                N = hermite_shape((s - e * h) * self.l, h * self.l)
                # w/l = N1 w1/l + N2 th1/l + N3 w2/l + N4 th2/l
                reads.append([(e, np.array([N[0], N[1] / self.l])), (e + 1, np.array([N[2], N[3] / self.l]))])
            return pos, ["element"] * ne, reads
        pos = sorted({0.0, 1.0} | {round(x / self.l, 12) for x in xis})
        reads = [[(pos.index(round(x / self.l, 12)), np.array([1.0, 0.0]))] for x in xis]
        links = [pos[k + 1] - pos[k] for k in range(len(pos) - 1)]
        return pos, links, reads

    def chain_layout(self, bay: np.ndarray, xi: np.ndarray):
        """The loaded chain's structure (frequency-independent), shared by the numpy and compiled solves.

        Parameters
        ----------
        bay, xi : ndarray, shape (nw,)
            From :func:`wheel_layout` [-, m].

        Returns
        -------
        links : list
            Link i joins nodes i and i+1: ``("span", L)`` [m], ``("element",)`` or ``("stretch", n)``.
        support : list of bool
            Per node: a sleeper's support acts there (the first node of a loaded bay).
        reads : list
            Per wheel, ``[(node, weights over (w, theta)), ...]`` (non-dimensional).
        sleeper_node : list of int
            Per wheel, the node of the sleeper at the lower-x end of its bay.
        """
        order = np.argsort(bay * self.l + xi, kind="stable")
        links: list = []
        support: list = [False]
        reads: list = [None] * len(bay)
        sleeper_node: list = [None] * len(bay)
        bays = sorted(set(int(b) for b in bay))
        for ib, b in enumerate(bays):
            members = [j for j in order if bay[j] == b]
            start = len(support) - 1
            support[start] = True
            pos, lks, rd = self._bay_nodes([float(xi[j]) for j in members])
            for link in lks:
                links.append(("element",) if link == "element" else ("span", link * self.l))
                support.append(False)
            for j, r in zip(members, rd):
                reads[j] = [(start + node, wgt) for node, wgt in r]
                sleeper_node[j] = start
            if ib + 1 < len(bays):
                gap = bays[ib + 1] - (b + 1)
                if gap > 0:
                    links.append(("stretch", gap))
                    support.append(False)
        return links, support, reads, sleeper_node

    def _solve_chain(self, bay: np.ndarray, xi: np.ndarray):
        nf = self.nf
        links, support, reads, sleeper_node = self.chain_layout(bay, xi)
        # diagonal blocks and the coupling to the next node, in the order the links were met
        D: list = [self.K_left.copy()]
        U: list = []
        for i, link in enumerate(links):
            if support[i]:
                D[i] = D[i].copy()
                D[i][0, 0] = D[i][0, 0] + self.k_sup
            Kl = (self.element() if link[0] == "element" else self.span(link[1]) if link[0] == "span"
                  else self.stretch(link[1]))
            D[-1] = D[-1] + Kl[:2, :2]
            U.append(Kl[:2, 2:])
            D.append(Kl[2:, 2:].copy())
        D[-1] = D[-1] + self.K_right
        N = len(D)
        nw = len(bay)
        # load columns in the order of their first node, so the forward sweep
        # carries only the loads met so far; inv maps wheel k to its column
        cols = sorted(range(nw), key=lambda k: min(node for node, _ in reads[k]))
        inv = np.argsort(cols)
        rhs = np.zeros((N, 2, nw, nf), dtype=complex)
        for c, k in enumerate(cols):
            for node, wgt in reads[k]:
                rhs[node, :, c, :] += wgt[:, None]
        Xs = block_tridiag_solve(D, U, rhs, first=[min(node for node, _ in reads[k]) for k in cols])
        R = np.zeros((nw, nw, nf), dtype=complex)
        for j in range(nw):
            for node, wgt in reads[j]:
                R[j] += wgt[0] * Xs[node, 0] + wgt[1] * Xs[node, 1]
        Rs = np.stack([Xs[sleeper_node[j], 0] for j in range(nw)])
        return R[:, inv], Rs[:, inv]
