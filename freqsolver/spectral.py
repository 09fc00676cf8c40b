"""Spectral integration, bands and the geometric filter: one home for what the result, comfort, sweep,
audit, report and paper modules share.

A leaf module (numpy and the error type only), so that every floor above can use it without an
import circle (``result`` <-> ``comfort`` before).
"""

from __future__ import annotations

import math

import numpy as np

from .errors import ModelInputError

__all__ = ["band_integral", "third_octave", "nominal_frequency", "valley_frequencies", "band_nodes_per_band",
           "band_quadrature"]


def band_integral(f: np.ndarray, y: np.ndarray, band: tuple[float, float] | None) -> np.ndarray:
    """Trapezoidal integral of ``y`` over ``f`` within a band, along the last axis.

    Parameters
    ----------
    f : ndarray, shape (nf,)
        Strictly increasing frequencies [Hz].
    y : ndarray, shape (..., nf)
        Integrand sampled at ``f``.
    band : (f1, f2) or None
        Band edges [Hz] inside ``[f[0], f[-1]]``; the integrand is linearly
        interpolated at the edges. None: the whole grid.
    """
    if band is None:
        return np.trapezoid(y, f, axis=-1)
    f1, f2 = float(band[0]), float(band[1])
    if not (f[0] * (1 - 1e-12) <= f1 < f2 <= f[-1] * (1 + 1e-12)):
        raise ModelInputError("band", band, f"need f1 < f2 within the solved range {f[0]:.6g}..{f[-1]:.6g} Hz")
    inside = (f > f1) & (f < f2)
    fb = np.concatenate([[f1], f[inside], [f2]])
    y = np.asarray(y)
    interp = lambda x: np.stack([np.interp(x, f, row) for row in y.reshape(-1, f.size)]).reshape(y.shape[:-1])
    yb = np.concatenate([interp(f1)[..., None], y[..., inside], interp(f2)[..., None]], axis=-1)
    return np.trapezoid(yb, fb, axis=-1)


_EDGE_RTOL = 1e-9  # a band centre or edge on the range's end counts as inside
_NOMINAL = (1.0, 1.25, 1.6, 2.0, 2.5, 3.15, 4.0, 5.0, 6.3, 8.0)


def third_octave(f_lo: float, f_hi: float, *, rule: str = "centres") -> np.ndarray:
    """Base-10 one-third-octave bands (IEC 61260-1) within ``[f_lo, f_hi]``: the one definition
    (:func:`verify.bands.third_octave_bands` wraps it).

    Mid-band frequencies ``fc = 1000 * 10^(n/10)`` Hz (n whole), edges ``fc 10^(-1/20)``, ``fc 10^(+1/20)``.

    Parameters
    ----------
    f_lo, f_hi : float
        Range [Hz], finite, ``0 < f_lo <= f_hi``.
    rule : {"centres", "edges"}
        ``"centres"`` (default): the bands whose centre lies in the range (1-80 Hz gives the
        bands 1 ... 80 Hz, 0.89-89.1 Hz). ``"edges"``: the bands whose both edges lie in it, so
        every band is fully inside (1-80 Hz gives 1.25 ... 63 Hz, 1.12-70.8 Hz). Relative
        tolerance 1e-9 at the range's ends.

    Returns
    -------
    ndarray, shape (n_bands, 3)
        ``fc, f1, f2`` [Hz] per band, increasing ``fc``.

    Raises
    ------
    ModelInputError
        A range that is not finite with ``0 < f_lo <= f_hi``, or an unknown ``rule``.
    """
    lo, hi = float(f_lo), float(f_hi)
    if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
        raise ModelInputError("f_range", (f_lo, f_hi), "finite, 0 < f_lo <= f_hi [Hz]")
    if rule not in ("edges", "centres"):
        raise ModelInputError("rule", rule, "'edges' or 'centres'")
    rows = []
    for n in range(math.floor(10 * math.log10(lo / 1000)) - 2, math.ceil(10 * math.log10(hi / 1000)) + 3):
        fc = 1000.0 * 10 ** (n / 10)  # Python's float power (libm pow), element by element: the same bits everywhere
        f1, f2 = fc * 10 ** (-1 / 20), fc * 10 ** (1 / 20)
        if rule == "edges":
            ok = f1 >= lo * (1 - _EDGE_RTOL) and f2 <= hi * (1 + _EDGE_RTOL)
        else:
            ok = lo * (1 - _EDGE_RTOL) <= fc <= hi * (1 + _EDGE_RTOL)
        if ok:
            rows.append((fc, f1, f2))
    return np.array(rows, dtype=float).reshape(-1, 3)


def nominal_frequency(fc: float) -> float:
    """IEC nominal label of a third-octave centre ``fc`` [Hz] (1, 1.25, 1.6, 2, 2.5, 3.15, 4, 5, 6.3, 8 x 10^k).

    A centre that is not a third-octave one is rounded to 3 significant figures.

    Parameters
    ----------
    fc : float
        Band centre [Hz], > 0.
    """
    e = math.floor(math.log10(fc) + 1e-9)
    m = fc / 10**e
    best = min(_NOMINAL + (10.0,), key=lambda v: abs(math.log(m / v)))
    if abs(math.log(m / best)) < 0.012:
        return float(f"{best * 10**e:.4g}")
    return float(f"{fc:.3g}")


def valley_frequencies(spacing: float, speed: float, motion: str, *, count: int | None = None,
                       f_max: float | None = None) -> np.ndarray:
    """Geometric-filter valleys [Hz]: where two inputs ``spacing`` apart cancel (paper Section 3.3).

    Two equal inputs a distance L apart, seen at speed v, are a delay L/v
    apart. Their sum (the bounce of a body resting on both) vanishes at
    f = (2i-1) v / (2 L), i = 1, 2, ...; their difference (its pitch) at
    f = j v / L, j = 1, 2, ... With L = lc (bogie pivot spacing) these are
    the car body's valleys, with L = lt (wheelbase) the bogies'
    (docs/conventions.md).

    Parameters
    ----------
    spacing : float
        L, the distance between the two inputs [m], > 0.
    speed : float
        v, the running speed [m/s], > 0.
    motion : {"bounce", "pitch"}
        Which combination of the two inputs.
    count : int, optional
        Return the first ``count`` valleys.
    f_max : float, optional
        Return the valleys up to ``f_max`` [Hz] (inclusive); used when
        ``count`` is None. One of the two is required.

    Returns
    -------
    ndarray, shape (n,)
        Valley frequencies [Hz], increasing.

    Raises
    ------
    ModelInputError
        For a spacing or speed that is not positive, an unknown motion, or
        neither ``count`` nor ``f_max``.
    """
    length, v = float(spacing), float(speed)
    if not (math.isfinite(length) and length > 0):
        raise ModelInputError("spacing", spacing, "a positive distance in m")
    if not (math.isfinite(v) and v > 0):
        raise ModelInputError("speed", speed, "a positive speed in m/s")
    if motion not in ("bounce", "pitch"):
        raise ModelInputError("motion", motion, "'bounce' or 'pitch'")
    if count is None and f_max is None:
        raise ModelInputError("count", count, "a number of valleys, or f_max")
    n = int(count) if count is not None else int(f_max * length / v) + 2
    k = np.arange(1, n + 1)
    # the expressions as written above, in this order: the valleys stay bit-identical to the former copies
    freqs = (2 * k - 1) * v / (2 * length) if motion == "bounce" else k * v / length
    return freqs if count is not None else freqs[freqs <= f_max]


_MIN_NODES = 4  # Gauss-Legendre nodes of every band: exact for a cubic, enough for the narrow low bands


def band_nodes_per_band(bands: np.ndarray, n: int) -> np.ndarray:
    """Split a budget of ``n`` quadrature nodes over bands: 4 each, the rest in proportion to width [Hz].

    Why width in Hz: the geometric filter's peaks and valleys are evenly spaced in Hz
    (``v / L``, :func:`valley_frequencies`), so a band holds oscillations in proportion to
    its width in Hz, and Gauss-Legendre needs about two nodes per oscillation. The rest
    is shared by largest remainder, so the counts add up to ``n`` exactly.

    Parameters
    ----------
    bands : ndarray, shape (n_bands, 3)
        ``fc, f1, f2`` [Hz] per band (:func:`third_octave`).
    n : int
        Total number of nodes, >= 4 per band.

    Returns
    -------
    ndarray of int, shape (n_bands,)

    Raises
    ------
    ModelInputError
        For fewer than 4 nodes per band.
    """
    bands = np.asarray(bands, float).reshape(-1, 3)
    nb = bands.shape[0]
    if not (isinstance(n, (int, np.integer)) and n >= _MIN_NODES * nb):
        raise ModelInputError("n", n, f"need at least {_MIN_NODES} nodes per band: >= {_MIN_NODES * nb} "
                              f"for {nb} bands")
    width = bands[:, 2] - bands[:, 1]
    rest = int(n) - _MIN_NODES * nb
    share = rest * width / width.sum()
    counts = np.floor(share).astype(int)
    counts[np.argsort(-(share - counts), kind="stable")[:rest - counts.sum()]] += 1
    return _MIN_NODES + counts


def band_quadrature(bands: np.ndarray, counts) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes per band and the weights that turn a PSD on them into band variances.

    Each band ``[f1, f2]`` gets ``counts[b]`` Gauss-Legendre nodes, linear in f (the
    geometric filter is periodic in f, see :func:`band_nodes_per_band`), so that
    ``psd @ W.T`` is the integral of the PSD over every band. Adjacent bands share only
    their edge, where no node lies, so the nodes are strictly increasing.

    Parameters
    ----------
    bands : ndarray, shape (n_bands, 3)
        ``fc, f1, f2`` [Hz] per band, increasing, not overlapping.
    counts : array_like of int, shape (n_bands,)
        Nodes per band, >= 1 (:func:`band_nodes_per_band`).

    Returns
    -------
    f : ndarray, shape (nf,)
        The nodes [Hz], ``nf = sum(counts)``, strictly increasing.
    W : ndarray, shape (n_bands, nf)
        Weights [Hz]: band variance = ``W @ psd`` for a PSD sampled at ``f``; zero outside
        the band.
    """
    bands = np.asarray(bands, float).reshape(-1, 3)
    counts = [int(c) for c in counts]
    W = np.zeros((bands.shape[0], sum(counts)))
    nodes, k = [], 0
    for b, ((_fc, f1, f2), m) in enumerate(zip(bands, counts)):
        x, w = np.polynomial.legendre.leggauss(m)
        nodes.append(0.5 * (f1 + f2) + 0.5 * (f2 - f1) * x)
        W[b, k:k + m] = 0.5 * (f2 - f1) * w
        k += m
    return np.concatenate(nodes), W
