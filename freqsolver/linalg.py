"""Small dense linear algebra vectorised over a trailing frequency axis.

Every array here is "frequency last": a stack of n x m matrices, one per
frequency, has shape ``(n, m, nf)``. numpy's batched LAPACK calls loop over
the stack matrix by matrix (about 6 us per 14 x 14 solve here), which is too
slow for thousands of frequencies; elimination written over the trailing axis
touches each frequency in one vector operation instead.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mm", "T", "solve2", "solve_small", "block_tridiag_solve", "matpow2", "eye"]


def eye(n: int, nf: int, dtype=complex) -> np.ndarray:
    """Identity stack, shape ``(n, n, nf)``."""
    out = np.zeros((n, n, nf), dtype=dtype)
    out[np.arange(n), np.arange(n), :] = 1.0
    return out


def mm(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Matrix product of stacks: ``(n, k, nf) @ (k, m, nf) -> (n, m, nf)``."""
    # a short loop over the inner dimension beats einsum and a broadcast-sum
    # for the 2- to 6-wide blocks used here
    out = A[:, 0, None, :] * B[None, 0, :, :]
    for k in range(1, A.shape[1]):
        out += A[:, k, None, :] * B[None, k, :, :]
    return out


def T(A: np.ndarray) -> np.ndarray:
    """Plain (non-conjugate) transpose of a stack: ``(n, m, nf) -> (m, n, nf)``."""
    return A.transpose(1, 0, 2)


def solve2(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve 2 x 2 systems by Cramer's rule: ``A (2, 2, nf)``, ``B (2, m, nf)``.

    Used only on well-scaled blocks (the track is non-dimensionalised), where
    Cramer's rule is as accurate as pivoted elimination.
    """
    a, b, c, d = A[0, 0], A[0, 1], A[1, 0], A[1, 1]
    det = a * d - b * c
    x0 = (d * B[0] - b * B[1]) / det
    x1 = (a * B[1] - c * B[0]) / det
    return np.stack([x0, x1])


def solve_small(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Solve ``A X = B`` for a stack of small systems, with partial pivoting.

    Parameters
    ----------
    A : ndarray, shape (n, n, nf)
    B : ndarray, shape (n, m, nf)

    Returns
    -------
    X : ndarray, shape (n, m, nf)
    """
    n = A.shape[0]
    if n == 1:
        return B / A[0, 0][None, None, :]
    if n == 2:
        return solve2(A, B)
    nf = A.shape[2]
    M = np.concatenate([A, B], axis=1).astype(complex, copy=True)
    cols = np.arange(nf)
    for k in range(n - 1):
        p = k + np.argmax(np.abs(M[k:, k, :]), axis=0)  # (nf,)
        if np.any(p != k):
            rowk = M[k].copy()
            M[k] = M[p, :, cols].T
            M[p, :, cols] = rowk.T
        piv = M[k, k]
        fac = M[k + 1:, k, :] / piv  # (n-k-1, nf)
        M[k + 1:, k:, :] -= fac[:, None, :] * M[k, k:, :][None]
    X = np.empty((n, B.shape[1], nf), dtype=complex)
    for k in range(n - 1, -1, -1):
        rhs = M[k, n:, :]
        if k < n - 1:
            rhs = rhs - (M[k, k + 1:n, :][:, None, :] * X[k + 1:]).sum(axis=0)
        X[k] = rhs / M[k, k]
    return X


def block_tridiag_solve(D: list, U: list, rhs: np.ndarray) -> np.ndarray:
    """Solve a complex-symmetric block-tridiagonal system with 2 x 2 blocks.

    Parameters
    ----------
    D : list of N arrays, shape (2, 2, nf)
        Diagonal blocks.
    U : list of N-1 arrays, shape (2, 2, nf)
        Block (i, i+1); block (i+1, i) is its plain transpose.
    rhs : ndarray, shape (N, 2, m, nf)

    Returns
    -------
    X : ndarray, shape (N, 2, m, nf)

    Notes
    -----
    Block Thomas elimination. The running pivot ``D_i - U_{i-1}^T C_{i-1}`` is
    the dynamic stiffness of the track left of node i with node i free: for a
    damped track it never vanishes, so no block pivoting is needed.
    """
    N = len(D)
    C: list = [None] * N
    d: list = [None] * N
    piv = D[0]
    for i in range(N):
        if i > 0:
            Lt = T(U[i - 1])
            piv = D[i] - mm(Lt, C[i - 1])
            b = rhs[i] - mm(Lt, d[i - 1])
        else:
            b = rhs[0]
        if i < N - 1:
            sol = solve2(piv, np.concatenate([U[i], b], axis=1))
            C[i], d[i] = sol[:, :2], sol[:, 2:]
        else:
            d[i] = solve2(piv, b)
    X = np.empty((N,) + rhs.shape[1:], dtype=complex)
    X[N - 1] = d[N - 1]
    for i in range(N - 2, -1, -1):
        X[i] = d[i] - mm(C[i], X[i + 1])
    return X


def matpow2(A: np.ndarray, n: int) -> np.ndarray:
    """``A**n`` for a stack of matrices, by repeated squaring. ``A (k, k, nf)``, ``n >= 0``."""
    result = eye(A.shape[0], A.shape[2])
    base = A
    while n:
        if n & 1:
            result = mm(result, base)
        n >>= 1
        if n:
            base = mm(base, base)
    return result
