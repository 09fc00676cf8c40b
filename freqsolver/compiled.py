"""The stationary solve's per-frequency chain as compiled loops (numba); numpy stays the reference.

Why compiled: the numpy chain (:class:`~freqsolver.periodic.PeriodicTrack` and
:func:`~freqsolver.pem.pem_solve`) is a few thousand small array operations over
``(.., nf)`` stacks per solve; its cost is per call and per temporary, not arithmetic
(benchmarks/PROFILE_solver.md, section 1). Compiling two of its kernels gained nothing
(their ~35 % share, eaten by the stacking around them); here the *whole* per-frequency
chain is one loop body, so the intermediates are a few hundred complex numbers in
buffers reused at every frequency: spans (Krylov series), cell transfer matrix, wave
eigenvalues, invariant graphs, decaying-wave stretches, the loaded chain's block
Thomas solve, the receptances, then the vehicle's pseudo-excitation solve. Measured
in benchmarks/PROFILE_solver.md section 1 (A/B in the same run): the baseline solve + all PSDs
at 2000 f takes about half the reference's CPU time; the per-frequency arithmetic (~3500 complex
multiply-adds, ~1 ns each in scalar code) now bounds it, not numpy's per-call overhead.

The operations follow the numpy reference term by term (same formulas, same summation
order, same pivot rule), except where a measured cost said otherwise: divisions become
products by a reciprocal (the span series, the pivots), the pivot's modulus is compared
squared, ``(S - r1 I)(S - r2 I)`` is formed from one ``S^2`` and multiply-adds may be fused
(``fastmath={"contract"}``, which is deterministic for a given machine). So the results agree
with the reference to round-off, not bit for bit: worst 4.4e-12 of a channel's peak over all
86 channels (baseline, 2000 f), where moving the reference's own support stiffness by one
ulp moves them by 5.7e-12. ``RAILVIB_NUMBA=0`` selects the numpy reference (numba is then not
imported); ``tests/freqsolver/test_compiled.py`` compares the two on every channel.

Compilation happens on first use and is cached on disk (``cache=True``): next to this
file in ``__pycache__`` when that is writable, else in numba's per-user cache
directory (``NUMBA_CACHE_DIR`` overrides both). Single-threaded: a sweep parallelises
over samples, and the result does not depend on the thread count.
"""

from __future__ import annotations

import os

import numpy as np

from .errors import ModelInputError
from .periodic import PeriodicTrack, TrackResponse, wheel_layout
from .rail import hermite_element

__all__ = ["enabled", "track_response", "pem_solve_compiled"]

try:  # numba is a dependency; without it (a broken install) the numpy reference runs
    from numba import njit

    _HAVE_NUMBA = True
except ImportError:  # pragma: no cover
    _HAVE_NUMBA = False


def enabled() -> bool:
    """True unless ``RAILVIB_NUMBA=0`` (or numba is missing): the stationary solve then runs compiled."""
    return _HAVE_NUMBA and os.environ.get("RAILVIB_NUMBA", "1").strip() != "0"


if _HAVE_NUMBA:
    _jit = njit(cache=True, nogil=True, error_model="numpy", fastmath={"contract"})
else:  # pragma: no cover
    def _jit(fn):
        return fn


# -- 2 x 2 helpers (the numpy reference's formulas, one frequency) ----------------------------------

# Helpers write into a slot of a stack (array, index) rather than into a view: no array
# objects are made inside the frequency loop (measured: no faster, 3.8 ms either way; kept
# because the kernel then allocates nothing per frequency).

@_jit
def _solve2_into(a, b, c, d, B, out, io, ncol):
    """``out[io, :, :ncol] = [[a, b], [c, d]]^-1 B[:, :ncol]`` by Cramer's rule (as :func:`~freqsolver.linalg.solve2`)."""
    idet = 1.0 / (a * d - b * c)
    da, bb, aa, cc = d * idet, b * idet, a * idet, c * idet
    for j in range(ncol):
        b0, b1 = B[0, j], B[1, j]
        out[io, 0, j] = da * b0 - bb * b1
        out[io, 1, j] = aa * b1 - cc * b0


@_jit
def _mm2(A, ia, B, ib, out, io):
    """``out[io] = A[ia] @ B[ib]`` for 2 x 2 stacks, summed over k in order (as :func:`~freqsolver.linalg.mm`)."""
    a00, a01, a10, a11 = A[ia, 0, 0], A[ia, 0, 1], A[ia, 1, 0], A[ia, 1, 1]
    b00, b01, b10, b11 = B[ib, 0, 0], B[ib, 0, 1], B[ib, 1, 0], B[ib, 1, 1]
    out[io, 0, 0] = a00 * b00 + a01 * b10
    out[io, 0, 1] = a00 * b01 + a01 * b11
    out[io, 1, 0] = a10 * b00 + a11 * b10
    out[io, 1, 1] = a10 * b01 + a11 * b11


@_jit
def _big_root(lam):
    s = np.sqrt(lam * lam - 4.0 + 0j)
    a, b = (lam + s) * 0.5, (lam - s) * 0.5  # halving is exact: as numpy's / 2
    return a if abs(a) >= abs(b) else b


_NK = 64  # series terms tabled; x <= 8 (the span's limit) converges within 20


def _krylov_reciprocals() -> np.ndarray:
    """``1 / ((n0-3)(n0-2)(n0-1) n0)`` with ``n0 = 4k + s``, shape (4, _NK): the series' divisions as products."""
    k = np.arange(1, _NK + 1, dtype=float)[None, :]
    n0 = 4.0 * k + np.arange(4.0)[:, None]
    return 1.0 / ((n0 - 3) * (n0 - 2) * (n0 - 1) * n0)


_KRYLOV_INV = _krylov_reciprocals()


@_jit
def _krylov(x, inv, tol=1e-17):
    """S, T, U, V of real x >= 0 by their all-positive series (as :func:`freqsolver.rail._krylov`).

    ``inv``: :func:`_krylov_reciprocals` (a multiplication instead of a division per term:
    the spans 0.70 -> 0.65 ms of 2000 f).
    """
    x4 = x**4
    t0, t1, t2, t3 = 1.0, x, x**2 / 2.0, x**3 / 6.0
    a0, a1, a2, a3 = t0, t1, t2, t3
    for k in range(_NK):
        t0 = t0 * x4 * inv[0, k]
        t1 = t1 * x4 * inv[1, k]
        t2 = t2 * x4 * inv[2, k]
        t3 = t3 * x4 * inv[3, k]
        a0 += t0
        a1 += t1
        a2 += t2
        a3 += t3
        if t0 <= tol * a0 and t1 <= tol * a1 and t2 <= tol * a2 and t3 <= tol * a3:
            break
    return a0, a1, a2, a3


@_jit
def _span_exact(EI, m, L, beta, w, Kst, Mst, fac, inv, out, s):
    """Non-dimensional exact span stiffness at one frequency (:func:`~freqsolver.rail.span_stiffness_exact`
    then :meth:`~freqsolver.periodic.PeriodicTrack._scale`); divisions as products by reciprocals."""
    x = beta * L
    if x < 1e-3:  # static Hermite matrix where the series' ratios are 0/0 (as the reference)
        for i in range(4):
            for j in range(4):
                out[s, i, j] = (Kst[s, i, j] - (w * w) * Mst[s, i, j]) * fac[i, j]
        return
    S, T, U, V = _krylov(x, inv)
    idet = 1.0 / (U * U - T * V)
    iL2, iL3 = 1.0 / (L * L), 1.0 / (L * L * L)
    A2, nA2, A1, nA1 = EI * x * x * iL3, -EI * x * x * iL3, EI * x * iL2, -EI * x * iL2
    for col in range(4):
        if col == 0:
            r0, r1, ca, ea = -(S * x), -(V * x), U * x, T * x
        elif col == 1:
            r0, r1, ca, ea = -(T * L), -(S * L), V * L, U * L
        elif col == 2:
            r0, r1, ca, ea = x, 0.0, 0.0, 0.0
        else:
            r0, r1, ca, ea = 0.0, L, 0.0, 0.0
        c0x = (U * r0 - V * r1) * idet
        e0x = ((-T) * r0 + U * r1) * idet
        cLx = ca + S * c0x + T * e0x
        eLx = ea + V * c0x + S * e0x
        out[s, 0, col] = (A2 * e0x) * fac[0, col]
        out[s, 1, col] = (nA1 * c0x) * fac[1, col]
        out[s, 2, col] = (nA2 * eLx) * fac[2, col]
        out[s, 3, col] = (A1 * cLx) * fac[3, col]


@_jit
def _invariant_graph(S, S2, r1, r2, sign, Y, P, ip):
    """``P`` of :func:`freqsolver.periodic._invariant_graph` at one frequency (``Y``: a 4 x 4 buffer).

    ``Y = (S - r1 I)(S - r2 I)`` is formed as ``S^2 - (r1 + r2) S + r1 r2 I`` from the square
    ``S2`` shared by both graphs (16 instead of 64 products each; round-off as the reference).
    """
    sr, pr = r1 + r2, r1 * r2
    for i in range(4):
        for j in range(4):
            v = S2[i, j] - sr * S[i, j]
            Y[i, j] = v + pr if i == j else v
    g00 = g01 = g10 = g11 = 0j
    h00 = h01 = h10 = h11 = 0j
    for k in range(4):
        q0, q1 = Y[0, k], Y[1, k]
        c0, c1 = np.conj(q0), np.conj(q1)
        g00 += q0 * c0
        g01 += q0 * c1
        g10 += q1 * c0
        g11 += q1 * c1
        p0, p1 = Y[2, k], Y[3, k]
        h00 += p0 * c0
        h01 += p0 * c1
        h10 += p1 * c0
        h11 += p1 * c1
    # P = H G^-1 via G^T P^T = H^T (Cramer on G^T = [[g00, g10], [g01, g11]])
    idet = 1.0 / (g00 * g11 - g10 * g01)
    da, bb, aa, cc = g11 * idet, g10 * idet, g00 * idet, g01 * idet
    P[ip, 0, 0] = sign * (da * h00 - bb * h01)
    P[ip, 0, 1] = sign * (aa * h01 - cc * h00)
    P[ip, 1, 0] = sign * (da * h10 - bb * h11)
    P[ip, 1, 1] = sign * (aa * h11 - cc * h10)


@_jit
def _chain_kernel(omega, ksup, EI, m, lengths, Kst, Mst, fac, kinv, table, use_table, link, support, gaps, rhs0, active, colmap,
                  read_node, read_w, sleeper_node, k_scale, R, Rs):
    """Receptances ``R``, ``Rs`` (nw, nw, nf) [m/N] of the loaded periodic track, one frequency at a time.

    ``link[i] >= 0``: span ``link[i]`` of ``lengths`` (or of ``table``); ``link[i] < 0``: the stretch of
    ``gaps[-link[i] - 1]`` unloaded cells. Span 0 is the bay (the cell). Everything else as
    :meth:`freqsolver.periodic.PeriodicTrack.response` for one wheel group.
    """
    nf = omega.size
    nL = lengths.size
    N = support.size
    nw = rhs0.shape[2]
    ng = gaps.size
    nbits = 1
    for g in range(ng):
        while (1 << nbits) <= gaps[g]:
            nbits += 1
    sp = np.zeros((nL, 4, 4), np.complex128)
    st = np.zeros((max(ng, 1), 4, 4), np.complex128)
    S = np.zeros((4, 4), np.complex128)
    Y = np.zeros((4, 4), np.complex128)
    S2 = np.zeros((4, 4), np.complex128)
    B24 = np.zeros((2, 4), np.complex128)
    X24 = np.zeros((1, 2, 4), np.complex128)
    K2 = np.zeros((2, 2, 2), np.complex128)  # K_right, K_left
    Ar = np.zeros((nbits, 2, 2), np.complex128)  # squares A_right^(2^k)
    Al = np.zeros((nbits, 2, 2), np.complex128)
    # 2 x 2 work stack: 0 E, 1 F, 2 product, 3 W, 4 F W, 5 W E, 6 F W E
    Wk = np.zeros((7, 2, 2), np.complex128)
    Dn = np.zeros((N, 2, 2), np.complex128)
    CD = np.zeros((N, 2, 2 + nw), np.complex128)
    B = np.zeros((2, 2 + nw), np.complex128)
    Xn = np.zeros((N, 2, nw), np.complex128)
    for f in range(nf):
        w = omega[f]
        beta = (w * w * m / EI) ** 0.25
        for s in range(nL):
            if use_table:
                for i in range(4):
                    for j in range(4):
                        sp[s, i, j] = table[s, i, j, f]
            else:
                _span_exact(EI, m, lengths[s], beta, w, Kst, Mst, fac, kinv, sp, s)
        # cell transfer matrix (transfer_matrix): X = Kab^-1 [Kaa, I]
        for i in range(2):
            for j in range(2):
                B24[i, j] = sp[0, i, j] + (ksup[f] if i == 0 and j == 0 else 0.0)
                B24[i, 2 + j] = 1.0 if i == j else 0.0
        _solve2_into(sp[0, 0, 2], sp[0, 0, 3], sp[0, 1, 2], sp[0, 1, 3], B24, X24, 0, 4)
        for i in range(2):
            for j in range(2):
                S[i, j] = -X24[0, i, j]
                S[i, 2 + j] = -X24[0, i, 2 + j]
        for i in range(2):
            for j in range(2):
                S[2 + i, j] = sp[0, 2 + i, j] + (sp[0, 2 + i, 2] * S[0, j] + sp[0, 2 + i, 3] * S[1, j])
                S[2 + i, 2 + j] = sp[0, 2 + i, 2] * S[0, 2 + j] + sp[0, 2 + i, 3] * S[1, 2 + j]
        # growing eigenvalues (wave_eigenvalues)
        c1 = S[0, 0] + S[1, 1] + S[2, 2] + S[3, 3]
        c2 = 0j
        for i in range(4):
            for j in range(i + 1, 4):
                c2 = c2 + S[i, i] * S[j, j] - S[i, j] * S[j, i]
        sq = np.sqrt(c1 * c1 - 4.0 * (c2 - 2.0) + 0j)
        la = (c1 + sq) * 0.5 if abs(c1 + sq) >= abs(c1 - sq) else (c1 - sq) * 0.5
        lb = (c2 - 2.0) / la
        nu0, nu1 = _big_root(la), _big_root(lb)
        for i in range(4):
            for j in range(4):
                acc = S[i, 0] * S[0, j]
                for k in range(1, 4):
                    acc += S[i, k] * S[k, j]
                S2[i, j] = acc
        _invariant_graph(S, S2, nu0, nu1, -1.0, Y, K2, 0)
        _invariant_graph(S, S2, 1.0 / nu0, 1.0 / nu1, 1.0, Y, K2, 1)
        # A_right = S11 - S12 K_right, A_left_inv = S22^T - S12^T K_left
        for i in range(2):
            for j in range(2):
                Ar[0, i, j] = S[i, j] - (S[i, 2] * K2[0, 0, j] + S[i, 3] * K2[0, 1, j])
                Al[0, i, j] = S[2 + j, 2 + i] - (S[0, 2 + i] * K2[1, 0, j] + S[1, 2 + i] * K2[1, 1, j])
        for k in range(1, nbits):
            _mm2(Ar, k - 1, Ar, k - 1, Ar, k)
            _mm2(Al, k - 1, Al, k - 1, Al, k)
        # stretches of unloaded cells (PeriodicTrack.stretch), decaying waves only
        for g in range(ng):
            n, k, first = gaps[g], 0, True
            while n:
                if n & 1:
                    if first:
                        for i in range(2):
                            for j in range(2):
                                Wk[0, i, j] = Ar[k, i, j]
                                Wk[1, i, j] = Al[k, i, j]
                        first = False
                    else:
                        _mm2(Wk, 0, Ar, k, Wk, 2)
                        _mm2(Wk, 1, Al, k, Wk, 1)
                        for i in range(2):
                            for j in range(2):
                                Wk[0, i, j] = Wk[2, i, j]
                n >>= 1
                k += 1
            _mm2(Wk, 0, Wk, 1, Wk, 2)
            a, b, cc, d = 1.0 - Wk[2, 0, 0], -Wk[2, 0, 1], -Wk[2, 1, 0], 1.0 - Wk[2, 1, 1]
            idet = 1.0 / (a * d - b * cc)
            Wk[3, 0, 0], Wk[3, 0, 1] = d * idet, -(b * idet)
            Wk[3, 1, 0], Wk[3, 1, 1] = -(cc * idet), a * idet
            _mm2(Wk, 1, Wk, 3, Wk, 4)  # F W
            _mm2(Wk, 3, Wk, 0, Wk, 5)  # W E
            _mm2(Wk, 4, Wk, 0, Wk, 6)  # F W E
            for i in range(2):
                s0, s1 = K2[0, i, 0] + K2[1, i, 0], K2[0, i, 1] + K2[1, i, 1]
                for j in range(2):
                    st[g, i, j] = K2[0, i, j] + (s0 * Wk[6, 0, j] + s1 * Wk[6, 1, j])
                    st[g, i, 2 + j] = -(s0 * Wk[4, 0, j] + s1 * Wk[4, 1, j])
                    st[g, 2 + i, j] = -(s0 * Wk[5, 0, j] + s1 * Wk[5, 1, j])
                    st[g, 2 + i, 2 + j] = (s0 * Wk[3, 0, j] + s1 * Wk[3, 1, j]) - K2[0, i, j]
        # diagonal blocks: arriving link + support + leaving link (+ K_right at the end), as _solve_chain
        for i in range(N):
            for r in range(2):
                for q in range(2):
                    if i == 0:
                        v = K2[1, r, q]
                    elif link[i - 1] >= 0:
                        v = sp[link[i - 1], 2 + r, 2 + q]
                    else:
                        v = st[-link[i - 1] - 1, 2 + r, 2 + q]
                    if support[i] and r == 0 and q == 0:
                        v = v + ksup[f]
                    if i < N - 1:
                        v = v + (sp[link[i], r, q] if link[i] >= 0 else st[-link[i] - 1, r, q])
                    else:
                        v = v + K2[0, r, q]
                    Dn[i, r, q] = v
        # block Thomas elimination (block_tridiag_solve) with U_i the leaving link's off-diagonal block;
        # the blocks in scalars: the loops over array slots cost 2.2 of the chain's 4.5 ms (2000 f)
        u00 = u01 = u10 = u11 = 0j
        for i in range(N):
            d00, d01, d10, d11 = Dn[i, 0, 0], Dn[i, 0, 1], Dn[i, 1, 0], Dn[i, 1, 1]
            if i > 0:  # piv = D_i - U^T C_{i-1}, b = rhs_i - U^T d_{i-1} (U of the arriving link)
                c0, c1 = CD[i - 1, 0, 0], CD[i - 1, 1, 0]
                d00 = d00 - (u00 * c0 + u10 * c1)
                d10 = d10 - (u01 * c0 + u11 * c1)
                c0, c1 = CD[i - 1, 0, 1], CD[i - 1, 1, 1]
                d01 = d01 - (u00 * c0 + u10 * c1)
                d11 = d11 - (u01 * c0 + u11 * c1)
                for col in range(active[i]):
                    c0, c1 = CD[i - 1, 0, 2 + col], CD[i - 1, 1, 2 + col]
                    B[0, 2 + col] = rhs0[i, 0, col] - (u00 * c0 + u10 * c1)
                    B[1, 2 + col] = rhs0[i, 1, col] - (u01 * c0 + u11 * c1)
            else:
                for col in range(active[0]):
                    B[0, 2 + col] = rhs0[0, 0, col]
                    B[1, 2 + col] = rhs0[0, 1, col]
            if i < N - 1:
                lk = link[i]
                if lk >= 0:
                    u00, u01, u10, u11 = sp[lk, 0, 2], sp[lk, 0, 3], sp[lk, 1, 2], sp[lk, 1, 3]
                else:
                    lk = -lk - 1
                    u00, u01, u10, u11 = st[lk, 0, 2], st[lk, 0, 3], st[lk, 1, 2], st[lk, 1, 3]
            else:
                u00 = u01 = u10 = u11 = 0j
            B[0, 0], B[0, 1], B[1, 0], B[1, 1] = u00, u01, u10, u11
            # columns not yet started (sorted by first node) stay zero: the reference's ``first``
            _solve2_into(d00, d01, d10, d11, B, CD, i, 2 + active[i])
        for col in range(nw):
            Xn[N - 1, 0, col] = CD[N - 1, 0, 2 + col]
            Xn[N - 1, 1, col] = CD[N - 1, 1, 2 + col]
        for i in range(N - 2, -1, -1):
            c00, c01, c10, c11 = CD[i, 0, 0], CD[i, 0, 1], CD[i, 1, 0], CD[i, 1, 1]
            for col in range(nw):
                x0, x1 = Xn[i + 1, 0, col], Xn[i + 1, 1, col]
                Xn[i, 0, col] = CD[i, 0, 2 + col] - (c00 * x0 + c01 * x1)
                Xn[i, 1, col] = CD[i, 1, 2 + col] - (c10 * x0 + c11 * x1)
        for j in range(nw):
            for col in range(nw):
                acc = 0j
                for t in range(read_node.shape[1]):
                    nd = read_node[j, t]
                    if nd >= 0:
                        acc += read_w[j, t, 0] * Xn[nd, 0, col] + read_w[j, t, 1] * Xn[nd, 1, col]
                R[j, colmap[col], f] = acc * k_scale
                Rs[j, colmap[col], f] = Xn[sleeper_node[j], 0, col] * k_scale


_PLANS: dict = {}  # the chain's frequency-independent arrays per layout (a sweep keeps its wheels and bays)


def _chain_plan(pt: PeriodicTrack, bay: np.ndarray, xi: np.ndarray) -> tuple:
    """The kernel's description of one wheel group's chain (links, supports, loads, reads), cached."""
    r = pt.track.rail
    key = (pt.l, pt.track.rail_model, pt.track.fe_elements, r.EI, r.m, tuple(bay.tolist()), tuple(xi.tolist()))
    if key in _PLANS:
        return _PLANS[key]
    links, support, reads, sleeper_node = pt.chain_layout(bay, xi)
    spans = [("span", pt.l)]  # span 0: the cell
    gaps: list = []
    code = []
    for lk in links:
        if lk[0] == "stretch":
            if lk[1] not in gaps:
                gaps.append(lk[1])
            code.append(-gaps.index(lk[1]) - 1)
        else:
            k = lk if lk[0] == "element" else ("span", round(lk[1] / pt.l, 12) * pt.l)
            if k not in spans:
                spans.append(k)
            code.append(spans.index(k))
    lengths = np.array([s[1] if s[0] == "span" else pt.l / pt.track.fe_elements for s in spans])
    HK = np.array([hermite_element(r.EI, r.m, float(L)) for L in lengths])  # (nL, 2, 4, 4): the static spans
    ng, N = len(bay), len(support)
    # load columns in the order of their first node: the forward sweep carries the started ones only
    first = [min(node for node, _ in rd) for rd in reads]
    colmap = np.array(sorted(range(ng), key=lambda k: first[k]), dtype=np.int64)
    active = np.searchsorted(np.sort(first), np.arange(N), side="right").astype(np.int64)
    rhs0 = np.zeros((N, 2, ng))
    nread = max(len(rd) for rd in reads)
    read_node = np.full((ng, nread), -1, dtype=np.int64)
    read_w = np.zeros((ng, nread, 2))
    for j, rd in enumerate(reads):
        for t, (node, wgt) in enumerate(rd):
            read_node[j, t] = node
            read_w[j, t] = wgt
    for c, k in enumerate(colmap):
        for node, wgt in reads[k]:
            rhs0[node, :, c] += wgt
    plan = (lengths, np.ascontiguousarray(HK[:, 0]), np.ascontiguousarray(HK[:, 1]), np.array(code, dtype=np.int64),
            np.array(support, dtype=np.bool_), np.array(gaps, dtype=np.int64), rhs0, active, colmap, read_node,
            read_w, np.array(sleeper_node, dtype=np.int64), spans)
    for arr in plan[:-1]:
        arr.flags.writeable = False
    if len(_PLANS) > 256:
        _PLANS.clear()
    _PLANS[key] = plan
    return plan


def track_response(track, omega, X, coupling: str = "coupled") -> TrackResponse:
    """Compiled :meth:`freqsolver.periodic.PeriodicTrack.response` (same inputs, same result to round-off).

    Parameters
    ----------
    track : TrackParams
    omega : array_like, shape (nf,)
        Angular frequencies [rad/s], validated as :class:`~freqsolver.periodic.PeriodicTrack` does.
    X : array_like, shape (nw,)
        Contact positions along the track [m].
    coupling : {"coupled", "independent"}

    Returns
    -------
    TrackResponse
    """
    if coupling not in ("coupled", "independent"):
        raise ModelInputError("coupling", coupling, "must be 'coupled' or 'independent'")
    omega = np.atleast_1d(np.asarray(omega, dtype=float))
    pt = PeriodicTrack(track, omega)  # the reference's input checks and layout; its waves are never computed here
    Xa = np.asarray(X, dtype=float)
    nw = Xa.size
    bay, xi = wheel_layout(Xa, pt.l)
    groups = [list(range(nw))] if coupling == "coupled" else [[j] for j in range(nw)]
    ksup, t_s, t_b = np.ascontiguousarray(pt.k_sup), pt.t_sleeper, pt.t_ballast
    exact = track.rail_model == "exact"
    r = track.rail
    D = np.array([pt.l, 1.0, pt.l, 1.0])
    fac = (pt.l / pt.EI) * np.outer(D, D)
    R = np.zeros((nw, nw, omega.size), dtype=complex)
    Rs = np.zeros((nw, nw, omega.size), dtype=complex)
    for g in groups:
        plan = _chain_plan(pt, bay[g], xi[g])
        lengths, Kst, Mst, code, support, gaps, rhs0, active, colmap, read_node, read_w, sleeper_node, spans = plan
        if exact:
            table = np.zeros((1, 4, 4, 1), dtype=complex)
        else:  # Timoshenko and Hermite-element spans: the reference's numpy spans, then the compiled chain
            table = np.stack([pt.element() if s[0] == "element" else pt.span(s[1]) for s in spans])
        ng = len(g)
        Rg = np.zeros((ng, ng, omega.size), dtype=complex)
        Rsg = np.zeros((ng, ng, omega.size), dtype=complex)
        _chain_kernel(omega, ksup, float(r.EI), float(r.m), lengths, Kst, Mst, fac, _KRYLOV_INV, table, not exact,
                      code, support, gaps, rhs0, active, colmap, read_node, read_w, sleeper_node, float(pt.k_scale),
                      Rg, Rsg)
        R[np.ix_(g, g)] = Rg
        Rs[np.ix_(g, g)] = Rsg
    return TrackResponse(omega=omega, R=R, R_sleeper_node=Rs, t_sleeper=t_s, t_ballast=t_b,
                         bay_offsets=tuple(float(x) for x in xi))


# -- vehicle: the pseudo-excitation solve ------------------------------------------------------------

@_jit
def _solve_pivot(M, n, ncol, X):
    """Solve ``M[:, :n] X = M[:, n:n+ncol]`` in place by partial pivoting (the rule of
    :func:`~freqsolver.linalg.solve_small`: the largest modulus, the first of equals).

    The modulus is compared squared and each pivot is inverted once (one division per row,
    not per entry): with the fused multiply-adds, the PEM kernel 2.75 -> 1.8 ms at 2000 f
    (a complex division ~7 ns, a hypot ~17 ns, a complex product ~1 ns here).
    """
    for k in range(n - 1):
        p, best = k, M[k, k].real ** 2 + M[k, k].imag ** 2
        for i in range(k + 1, n):
            a = M[i, k].real ** 2 + M[i, k].imag ** 2
            if a > best:
                p, best = i, a
        if p != k:
            for j in range(n + ncol):
                M[k, j], M[p, j] = M[p, j], M[k, j]
        ipiv = 1.0 / M[k, k]
        for i in range(k + 1, n):
            fac = M[i, k] * ipiv
            for j in range(k, n + ncol):
                M[i, j] = M[i, j] - fac * M[k, j]
    for k in range(n - 1, -1, -1):
        idg = 1.0 / M[k, k]
        for c in range(ncol):
            rhs = M[k, n + c]
            if k < n - 1:
                acc = M[k, k + 1] * X[k + 1, c]
                for j in range(k + 2, n):
                    acc += M[k, j] * X[j, c]
                rhs = rhs - acc
            X[k, c] = rhs * idg


@_jit
def _pem_kernel(ent, Kv, Cv, Mv, w_idx, b_idx, cptr, crow, bptr, bcol, fwp, fwk, fbp, fbk, omega, C_c, r, q, fc):
    """:func:`~freqsolver.pem.pem_solve` per frequency, one load case.

    The structural non-zeros come as lists (a wheelset couples only to its own bogie): ``ent``
    (nnz, 2) with the values ``Kv``, ``Cv``, ``Mv`` of ``D``; per column j of ``[D_ww | D_wb]``
    the wheels ``crow[cptr[j]:cptr[j+1]]`` with a non-zero; per body row the wheels
    ``bcol[bptr[i]:bptr[i+1]]``; per wheel row the wheels ``fwk[fwp..]`` and bodies ``fbk[fbp..]``.
    The same sums in the same order as the reference's masked products (lists rather than a
    test of the pattern per term: measured as fast, 1.77 vs 1.81 ms at 2000 f).
    """
    nf = omega.size
    n = q.shape[0]
    nw = w_idx.size
    nb = b_idx.size
    D = np.zeros((n, n), np.complex128)
    Aw = np.zeros((nw, nw + nb + 1), np.complex128)
    Xw = np.zeros((nw, nb + 1), np.complex128)
    Ab = np.zeros((max(nb, 1), nb + 1), np.complex128)
    Xb = np.zeros((max(nb, 1), 1), np.complex128)
    qw = np.zeros(nw, np.complex128)
    for f in range(nf):
        w = omega[f]
        w2 = w * w
        for e in range(ent.shape[0]):
            D[ent[e, 0], ent[e, 1]] = complex(Kv[e] - w2 * Mv[e], w * Cv[e])
        # (I + C_c D_ww) q_w = r - C_c D_wb q_b  ->  [A | -C_c D_wb | r]
        for j in range(nw + nb):
            jj = w_idx[j] if j < nw else b_idx[j - nw]
            for i in range(nw):
                acc = 0j
                for p in range(cptr[j], cptr[j + 1]):
                    k = crow[p]
                    acc += C_c[i, k, f] * D[w_idx[k], jj]
                if j < nw:
                    Aw[i, j] = acc + 1.0 if i == j else acc
                else:
                    Aw[i, j] = -acc
        for i in range(nw):
            Aw[i, nw + nb] = r[i, f]
        _solve_pivot(Aw, nw, nb + 1, Xw)  # q_w = Gw q_b + qw0
        if nb:
            # (D_bb + D_bw Gw) q_b = -D_bw qw0
            for i in range(nb):
                bi = b_idx[i]
                for j in range(nb + 1):
                    acc = 0j
                    for p in range(bptr[i], bptr[i + 1]):
                        k = bcol[p]
                        acc += D[bi, w_idx[k]] * Xw[k, j]
                    if j < nb:
                        Ab[i, j] = D[bi, b_idx[j]] + acc
                    else:
                        Ab[i, j] = -acc
            _solve_pivot(Ab, nb, 1, Xb)
            for i in range(nb):
                q[b_idx[i], f] = Xb[i, 0]
        for i in range(nw):
            acc = Xw[i, nb]
            if nb:
                s = Xw[i, 0] * Xb[0, 0]
                for j in range(1, nb):
                    s += Xw[i, j] * Xb[j, 0]
                acc = acc + s
            qw[i] = acc
            q[w_idx[i], f] = acc
        for i in range(nw):  # contact forces: the wheel rows D_ww q_w + D_wb q_b
            wi = w_idx[i]
            acc = 0j
            for p in range(fwp[i], fwp[i + 1]):
                acc += D[wi, w_idx[fwk[p]]] * qw[fwk[p]]
            if nb:
                acb = 0j
                for p in range(fbp[i], fbp[i + 1]):
                    acb += D[wi, b_idx[fbk[p]]] * Xb[fbk[p], 0]
                acc = acc + acb
            fc[i, f] = acc


_PEM_PLANS: dict = {}  # structural-zero lists per vehicle pattern


def _lists(mask) -> tuple[np.ndarray, np.ndarray]:
    """Compressed rows of a boolean matrix: ``ptr`` (rows + 1) and the column of each true entry."""
    mask = np.asarray(mask, dtype=bool)
    ptr = np.concatenate([[0], np.cumsum(mask.sum(axis=1))]).astype(np.int64)
    return ptr, np.nonzero(mask)[1].astype(np.int64)


def pem_solve_compiled(veh, omega, C_c, r) -> tuple[np.ndarray, np.ndarray]:
    """Compiled :func:`~freqsolver.pem.pem_solve` for one load case, from the vehicle's matrices.

    Parameters
    ----------
    veh : VehicleModel
        Its ``K``, ``C``, ``M``: the dynamic stiffness ``K + i omega C - omega^2 M`` is formed per
        frequency (structural zeros skipped, as ``pattern`` in the reference).
    omega : ndarray, shape (nf,)
        [rad/s].
    C_c : ndarray, shape (nw, nw, nf)
        Contact compliance [m/N].
    r : ndarray, shape (nw, nf)
        Irregularity at each contact [m] (the pseudo-excitation).

    Returns
    -------
    q : ndarray, shape (n, nf)
        Vehicle coordinates [m, rad].
    f : ndarray, shape (nw, nf)
        Contact forces [N], compression positive.
    """
    K, C, M = (np.asarray(a, dtype=float) for a in (veh.K, veh.C, veh.M))
    P = (K != 0) | (C != 0) | (M != 0)
    key = (P.shape, P.tobytes(), tuple(veh.wheel_dofs))
    if key not in _PEM_PLANS:
        w = np.array(veh.wheel_dofs, dtype=np.int64)
        b = np.array([i for i in range(K.shape[0]) if i not in veh.wheel_dofs], dtype=np.int64)
        _PEM_PLANS[key] = (w, b, np.ascontiguousarray(np.argwhere(P), dtype=np.int64),
                           *_lists(P[np.ix_(w, np.concatenate([w, b]))].T),  # per column of [D_ww | D_wb]
                           *_lists(P[np.ix_(b, w)]), *_lists(P[np.ix_(w, w)]), *_lists(P[np.ix_(w, b)]))
    w, b, ent, cptr, crow, bptr, bcol, fwp, fwk, fbp, fbk = _PEM_PLANS[key]
    nf = omega.size
    q = np.zeros((K.shape[0], nf), dtype=complex)
    fc = np.zeros((w.size, nf), dtype=complex)
    _pem_kernel(ent, K[P], C[P], M[P], w, b, cptr, crow, bptr, bcol, fwp, fwk, fbp, fbk,
                np.ascontiguousarray(omega, dtype=float), np.ascontiguousarray(C_c, dtype=complex),
                np.ascontiguousarray(r, dtype=complex), q, fc)
    return q, fc
