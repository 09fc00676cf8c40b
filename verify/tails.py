"""The fourth cumulant of a random-phase band power and its four-moment quantiles (bands of few bins).

A random-phase log's band power is ``P = mu + Q``, ``Q = sum_{k != l} A_kl conj(w_k) w_l`` with ``w_k = e^{i phi_k}``
independent uniform phases and ``A`` the band form ``A_f = Lam^(1/2) M Lam^(1/2)`` without its diagonal
(:mod:`verify.compare`, 'Coverage'). Its second and third cumulants are ``tr A^2`` (``V_rp``) and ``2 tr A^3``
(as for a circular Gaussian vector: with a zero diagonal no index of those sums can repeat). The fourth is not:
expanding ``E Q^4`` over the index quadruples whose multisets of ``k`` and ``l`` agree (the only ones a uniform
phase leaves), and comparing with Wick's count for a Gaussian vector (which counts a quadruple with a repeated
index once per permutation of the repeats, i.e. ``prod m_j!`` times), gives::

    kappa_4 = 6 tr A^4 - 12 sum_k ((A^2)_kk)^2 + 3 sum_{k,l} |A_kl|^4

(the Gaussian ``6 tr A^4`` less the repeats; for two lines ``Q = 2 |A_12| cos theta``: ``-6 |A_12|^4``, exact).

The Pearson III on three cumulants (:func:`verify.compare._pearson3_z`) fixes the excess kurtosis at
``1.5 g^2``; in bands of <= 5 bins of smooth spectra the random-phase band power has more (0.47 against 0.33 at
skew -0.47, 20000 records of 10 s), which is why those bands covered 98.68-98.87 % at a nominal 99 %
(``docs/verify.md``). With the exact fourth cumulant the quantiles come from a four-moment curve (:func:`four_moment_z`:
Johnson SU above the lognormal line, between it and the Pearson III's kurtosis an interpolation of the two
three-moment curves). The Cornish-Fisher expansion (:func:`cornish_fisher_z`) was tried and is kept for
reference only: at skew -1.24 its upper 99.5 % quantile leaves 4.8 % above it.

Cost: the form is handled in the (segment, bin) space, ``A_f = B B^H`` with ``B`` (lines x K nb), so every
trace is a product of ``K nb``-square matrices or a ``lines x (K nb)^2`` one; :data:`KAPPA4_BUDGET` bounds it.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.stats as st

from .welch import window_response

__all__ = ["KAPPA4_BUDGET", "MAX_BINS", "band_factor", "cumulants", "cornish_fisher_z", "johnson_su_z",
           "lognormal_exkurt", "four_moment_z", "few_bin_z"]

#: largest lines x (K nb)^2 of one band's fourth cumulant (a 5-bin band of a 60 s, 2 kHz log: 280 x 140^2 = 5.5e6)
KAPPA4_BUDGET = 6e6
#: widest band (Welch bins) that takes the four-moment quantiles; wider bands keep the Pearson III
MAX_BINS = 5
# largest m n k of one BLAS call (as verify.compare: larger calls wake OpenBLAS's thread pool, which on two loaded
# cores turned 1 ms products into 30-200 ms ones, measured here)
_SERIAL_MNK = 32768


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a @ b`` with the inner dimension cut so that every BLAS call stays serial."""
    m, k, n = a.shape[0], a.shape[1], b.shape[1]
    kc = max(1, _SERIAL_MNK // max(1, m * n))
    if k <= kc:
        return a @ b
    out = a[:, :kc] @ b[:kc]
    for c in range(kc, k, kc):
        out += a[:, c:c + kc] @ b[c:c + kc]
    return out


def band_factor(settings, K: int, j0: int, j1: int, f: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``B`` with ``A_f = B B^H``: rows ``sqrt(c u_k / 2) W(j - f_k/df) e^{2 pi i f_k tau_s}``, shape (L, K nb).

    Parameters
    ----------
    settings : WelchSettings
    K : int
        Segments.
    j0, j1 : int
        First and last bin of the band.
    f : ndarray, shape (L,)
        Line frequencies [Hz].
    u : ndarray, shape (L,)
        Line variances ``S(f_k) df_L`` [unit^2].
    """
    N, fs, step = settings.nperseg, float(settings.fs), settings.step
    E = N * float(np.sum(settings.window_array() ** 2))
    c = 2.0 / (E * K)
    jj = np.arange(j0, j1 + 1)
    W = window_response(settings.window, N, jj[None, :] - f[:, None] / settings.df)          # (L, nb)
    ph = np.exp(2j * np.pi * f[:, None] * (np.arange(K) * step / fs)[None, :])                 # (L, K)
    return (np.sqrt(c * u / 2)[:, None, None] * ph[:, :, None] * W[:, None, :]).reshape(f.size, -1)


def cumulants(B: np.ndarray, pairs: np.ndarray | None = None) -> tuple[float, float, float]:
    """``kappa_2, kappa_3, kappa_4`` of the random-phase form ``A = B B^H`` less its diagonal.

    Parameters
    ----------
    B : ndarray, shape (L, n)
        :func:`band_factor`.
    pairs : ndarray, shape (L, Lb), optional
        ``|A_{k, k+d}|^2`` for ``d = 1 .. Lb`` (zero past the last line), e.g. from
        :mod:`verify.compare`'s banded line kernel; default: from ``B`` (an ``L^2 n`` product).

    Returns
    -------
    k2, k3, k4 : float
        [unit^4], [unit^6], [unit^8].
    """
    L = B.shape[0]
    d = np.sum(np.abs(B) ** 2, axis=1)                     # (A_f)_kk
    Bh = np.ascontiguousarray(B.conj().T)
    G = _mm(Bh, B)                                         # n x n: tr A_f^p = tr G^p
    G2 = _mm(G, G)
    BG = _mm(B, G)
    X2 = np.real(np.einsum("kc,kc->k", BG, B.conj()))      # (A_f^2)_kk = b_k G b_k^H
    X3 = np.sum(np.abs(BG) ** 2, axis=1)                   # (A_f^3)_kk = |b_k G|^2 (G Hermitian)
    if pairs is None:
        C = np.abs(_mm(B, Bh)) ** 2
        pairs = np.zeros((L, max(L - 1, 1)))
        for dd in range(1, L):
            pairs[:L - dd, dd - 1] = np.diagonal(C, dd)
    Lb = pairs.shape[1]
    dn = np.concatenate([d, np.zeros(Lb)])
    dshift = np.stack([dn[1 + j:1 + j + L] for j in range(Lb)], axis=1)  # d_{k+d}
    trG2, trG3, trG4 = (float(np.real(np.trace(G2))), float(np.real(np.sum(G2 * G.T))),
                        float(np.sum(np.abs(G2) ** 2)))
    s_d2, s_d3, s_d4 = float(np.sum(d**2)), float(np.sum(d**3)), float(np.sum(d**4))
    xyxy = s_d4 + 2 * float(np.sum(d[:, None] * dshift * pairs))  # tr(X Y X Y) = sum_kl d_k d_l |A_f,kl|^2
    # tr (X - Y)^p, X = A_f, Y = diag(d), X_kk = d_k
    k2 = trG2 - s_d2
    tr3 = trG3 - 3 * float(np.dot(d, X2)) + 2 * s_d3
    tr4 = trG4 - 4 * float(np.dot(d, X3)) + 4 * float(np.dot(d**2, X2)) + 2 * xyxy - 3 * s_d4
    r = X2 - d**2                                          # (A^2)_kk
    s4 = 2 * float(np.sum(pairs**2))
    return k2, 2 * tr3, 6 * tr4 - 12 * float(np.sum(r**2)) + 3 * s4


def cornish_fisher_z(p, skew, exkurt):
    """Cornish-Fisher quantile of a standardised variable from its skewness and excess kurtosis.

    ``z + (z^2 - 1) g / 6 + (z^3 - 3 z) k / 24 - (2 z^3 - 5 z) g^2 / 36``, ``z = Phi^-1(p)``.

    Parameters
    ----------
    p : float or ndarray
        Probability.
    skew, exkurt : float or ndarray
        ``g = kappa_3 / kappa_2^1.5``, ``k = kappa_4 / kappa_2^2``.
    """
    z = st.norm.ppf(p)
    g, k = np.asarray(skew, float), np.asarray(exkurt, float)
    return z + (z * z - 1) * g / 6 + (z**3 - 3 * z) * k / 24 - (2 * z**3 - 5 * z) * g * g / 36


def _su_shape(w: float, Om: float) -> tuple[float, float]:
    """Skewness and excess kurtosis of Johnson's SU with ``w = exp(1/delta^2)``, ``Om = gamma / delta``
    (Johnson 1949; the moments of ``lambda sinh((Z - gamma)/delta)``, Z standard normal)."""
    var = (w - 1) * (w * math.cosh(2 * Om) + 1) / 2
    m3 = -math.sqrt(w) * (w - 1) ** 2 * (w * (w + 2) * math.sinh(3 * Om) + 3 * math.sinh(Om)) / 4
    m4 = (w - 1) ** 2 * (w * w * (w**4 + 2 * w**3 + 3 * w * w - 3) * math.cosh(4 * Om)
                         + 4 * w * w * (w + 2) * math.cosh(2 * Om) + 3 * (2 * w + 1)) / 8
    return m3 / var**1.5, m4 / var**2 - 3


def johnson_su_z(p, skew, exkurt):
    """Standardised quantiles of the Johnson SU curve with the given skewness and excess kurtosis, or None.

    ``x = sinh((z - gamma) / delta)``, standardised by its mean ``-sqrt(w) sinh(Om)`` and variance; the shape
    ``(w, Om)`` solves the two closed-form moment equations (:func:`scipy.optimize.fsolve`); None when the target
    lies outside the SU region (kurtosis at or below the lognormal line: the bounded SB curves) or the solve
    fails.

    Parameters
    ----------
    p : sequence of float
        Probabilities.
    skew, exkurt : float
    """
    from scipy.optimize import fsolve

    g, k = float(skew), float(exkurt)
    if not (k > 0 and math.isfinite(g) and math.isfinite(k)):
        return None

    def eq(v):
        w, Om = 1 + math.exp(v[0]), v[1]
        sg, kk = _su_shape(w, Om)
        return [sg - g, kk - k]

    w0 = math.sqrt(math.sqrt(2 * k + 4) - 1)  # the symmetric SU of that kurtosis
    v, info, ier, _ = fsolve(eq, [math.log(max(w0 - 1, 1e-6)), -g / 2], full_output=True, xtol=1e-12)
    if ier != 1 or max(abs(x) for x in info["fvec"]) > 1e-8:
        return None
    w, Om = 1 + math.exp(v[0]), float(v[1])
    delta = 1 / math.sqrt(math.log(w))
    x = np.sinh((st.norm.ppf(np.asarray(p, float)) - Om * delta) / delta)
    mean = -math.sqrt(w) * math.sinh(Om)
    sd = math.sqrt((w - 1) * (w * math.cosh(2 * Om) + 1) / 2)
    return (x - mean) / sd


def _lognormal_z(p, skew: float):
    """Standardised quantiles of the (reflected, for negative skew) three-parameter lognormal of that skew."""
    g = abs(float(skew))
    # g = (e^{s^2} + 2) sqrt(e^{s^2} - 1): solve for y = e^{s^2} - 1 > 0 (cubic y (y + 3)^2 = g^2, one real root > 0)
    y = max(float(np.real(r)) for r in np.roots([1.0, 6.0, 9.0, -g * g]) if abs(np.imag(r)) < 1e-9)
    sl = math.sqrt(math.log1p(y))
    q = np.asarray(p, float) if skew >= 0 else 1 - np.asarray(p, float)
    z = (np.exp(sl * st.norm.ppf(q)) - math.exp(sl * sl / 2)) / math.sqrt(y * (1 + y))
    return z if skew >= 0 else -z


def lognormal_exkurt(skew: float) -> float:
    """Excess kurtosis of the lognormal of that skewness (the line between Johnson's SB and SU regions)."""
    g = abs(float(skew))
    y = max(float(np.real(r)) for r in np.roots([1.0, 6.0, 9.0, -g * g]) if abs(np.imag(r)) < 1e-9)
    w = 1 + y
    return w**4 + 2 * w**3 + 3 * w**2 - 6


def four_moment_z(p, skew: float, exkurt: float, pearson3_z):
    """Standardised quantiles for a skewness and excess kurtosis, or None (kurtosis below the Pearson III's).

    Above the lognormal line: Johnson SU (:func:`johnson_su_z`). Between the Pearson III's kurtosis
    ``1.5 g^2`` and the lognormal line (the start of the bounded SB region, where moment fits have no
    closed form): the quantiles interpolated linearly in kurtosis between the two three-moment curves of
    that skew, the Pearson III and the lognormal, which hold that kurtosis at their ends.

    Parameters
    ----------
    p : sequence of float
    skew, exkurt : float
    pearson3_z : callable
        ``(skew, p) -> z`` of the Pearson III (:func:`verify.compare._pearson3_z`).
    """
    p = np.asarray(p, float)
    k_p3, k_ln = 1.5 * skew * skew, lognormal_exkurt(skew)
    if exkurt >= k_ln:
        return johnson_su_z(p, skew, exkurt)
    if not exkurt >= k_p3 or not k_ln > k_p3:
        return None
    t = (exkurt - k_p3) / (k_ln - k_p3)
    zp = np.array([float(pearson3_z(skew, q)) for q in p])
    return (1 - t) * zp + t * _lognormal_z(p, skew)


def few_bin_z(settings, K: int, spans, alpha: float, lines_of, pearson3_z) -> dict:
    """Four-moment standardised limits of the random-phase band power in the bands of <= :data:`MAX_BINS` bins.

    Parameters
    ----------
    settings : WelchSettings
    K : int
        Segments.
    spans : sequence of tuple
        :func:`verify.bands.band_bins` of each band.
    alpha : float
        Two-sided level's complement.
    lines_of : callable
        ``(j0, j1) -> (f, u, pairs)``: the band's lines [Hz], line variances [unit^2] and the banded
        ``|A_{k,k+d}|^2`` (:func:`cumulants`; None: computed densely) of :mod:`verify.compare`'s kernels.
    pearson3_z : callable
        ``(skew, p) -> z`` (:func:`four_moment_z`).

    Returns
    -------
    dict of int to (float, float)
        Span index -> ``(z_lo, z_hi)``, quantiles of ``(P - mu) / sqrt(V_rp)`` at ``alpha/2`` and
        ``1 - alpha/2`` (:func:`four_moment_z` on the exact skewness and excess kurtosis); spans left out
        keep their Pearson III (wider, over :data:`KAPPA4_BUDGET`, or a kurtosis below the Pearson III's).
    """
    out = {}
    for i, sp in enumerate(spans):
        j0, j1 = int(sp[0]), int(sp[1])
        nb = j1 - j0 + 1
        if nb > MAX_BINS:
            continue
        f, u, pairs = lines_of(j0, j1)
        if f.size < 2 or f.size * (K * nb) ** 2 > KAPPA4_BUDGET:
            continue
        k2, k3, k4 = cumulants(band_factor(settings, K, j0, j1, f, u), pairs)
        if not k2 > 0:
            continue
        z = four_moment_z([alpha / 2, 1 - alpha / 2], k3 / k2**1.5, k4 / k2**2, pearson3_z)
        if z is not None:
            out[i] = (float(z[0]), float(z[1]))
    return out
