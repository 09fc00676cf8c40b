"""Irregularity samples synthesised from a spatial spectrum (pure numerics).

A :class:`Profile` is a finite sum of harmonics on the FFT grid of a periodic
spatial grid ``x = x0 + m dx``, ``m = 0 .. N-1`` (period ``P = N dx``):

    r(x) = Re sum_k c_k exp(i Omega_k (x - x0)),   Omega_k = k dOmega,  dOmega = 2 pi / (N dx)

with the line indices ``k`` restricted to a band ``[Omega_min, Omega_max]``
[rad/m]. Because it is a trigonometric polynomial it can be evaluated — with
its derivatives — *exactly* (to round-off) at any position
(:meth:`Profile.at`), so wheel inputs on any time grid need no interpolation
(linear interpolation of a coarse grid puts a white floor into rail
acceleration, see the Exudyn notes).

Spectrum convention (as in :mod:`freqsolver.spectra`): ``S(Omega)`` is
one-sided in ``Omega`` [rad/m], ``variance = int_0^inf S dOmega``
[m^2/(rad/m)]. Each line carries the variance ``S(Omega_k) dOmega`` of the
cell around it, so the profile variance is the rectangle (midpoint) rule
``sum_k S(Omega_k) dOmega`` of ``int S`` over the band.

Two synthesis methods (``method``)
----------------------------------
``"random_phase"``
    Deterministic amplitudes ``A_k = sqrt(2 S_k dOmega)``, independent uniform
    phases ``phi_k`` on [0, 2 pi): ``r = sum A_k cos(Omega_k (x - x0) + phi_k)``,
    ``c_k = A_k exp(i phi_k)``. The variance over one period is exactly
    ``sum A_k^2 / 2 = sum S_k dOmega`` for every seed, and the full-period
    periodogram at each line is deterministic. A Welch estimate therefore
    scatters *less* than the chi-square law with Welch's equivalent degrees of
    freedom (the intervals of the Gaussian case are conservative for it).
    Segment periodograms are still nearly chi-square(2): a segment shorter than
    the period mixes many lines with random phases.
``"gaussian"``
    Random complex amplitudes, ``a_k, b_k ~ N(0, S_k dOmega)`` independent:
    ``r = sum a_k cos + b_k sin``, ``c_k = a_k - i b_k``: a sample of a
    stationary Gaussian process (periodic). The periodogram at each line is
    ``S_k`` times chi-square(2)/2, the sample variance ``sum (a_k^2+b_k^2)/2``
    has mean ``sum S_k dOmega`` and variance ``sum (S_k dOmega)^2``, and Welch
    estimates follow the usual chi-square law with the equivalent dof.

DC and Nyquist
--------------
The DC line (k = 0) is always zero: a profile has no mean level. The Nyquist
line of an even grid (k = N/2) is always excluded: on the grid it degenerates
to ``A cos(phi) (-1)^m`` (a real coefficient), so the grid values and the
continuous sum would disagree in variance, and it cannot carry a random phase.
A band may reach ``pi/dx``; the Nyquist line is then simply not used.

Random numbers
--------------
The generator is passed in (``rng``: a :class:`numpy.random.Generator`, or an
``int`` seed for ``numpy.random.default_rng``); the global NumPy state is never
used. Draws are made for *every* interior line ``k = 1 .. (N-1)//2`` in index
order (random phase: one uniform per line; Gaussian: one standard normal
array of shape (2, n_lines), row 0 for ``a``, row 1 for ``b``), then masked to
the band — so the same seed and the same grid give bit-identical samples, and
nested bands share the coefficients of their common lines.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np
import scipy.fft as sfft

from freqsolver.errors import ModelInputError

__all__ = [
    "METHODS",
    "Profile",
    "WheelInputs",
    "synthesize",
    "synthesize_from_psd",
    "default_band",
    "profile_for_run",
    "wheel_inputs",
    "inputs_for_run",
]

METHODS = ("random_phase", "gaussian")

# Relative size (against the rms of the evaluated derivative) below which the
# Taylor tail of the off-grid evaluation is dropped: the float64 unit round-off.
_TAYLOR_TOL = 2.0**-53
_TAYLOR_MAX_TERMS = 60
# Elements per block of the direct harmonic sum (positions x lines).
_DIRECT_BLOCK = 1 << 21
# Positions per block of the Taylor evaluation (keeps temporaries in cache).
_TAYLOR_BLOCK = 1 << 16
# Relative tolerance when deciding whether a band edge lies on a line.
_EDGE_RTOL = 1e-9


# --------------------------------------------------------------------------- validation helpers
def _finite_positive(field: str, value, what: str = "must be a finite number > 0") -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ModelInputError(field, value, what)
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ModelInputError(field, value, what)
    return v


def _check_method(method) -> str:
    if method not in METHODS:
        raise ModelInputError("method", method, f"one of {', '.join(repr(m) for m in METHODS)}")
    return method


def _resolve_rng(rng) -> tuple[np.random.Generator, int | None]:
    if isinstance(rng, np.random.Generator):
        return rng, None
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool) and int(rng) >= 0:
        return np.random.default_rng(int(rng)), int(rng)
    raise ModelInputError("rng", rng, "a numpy.random.Generator or a non-negative int seed "
                                       "(the global random state is never used)")


def _check_band(band, nyquist: float) -> tuple[float, float]:
    try:
        lo, hi = (float(b) for b in band)
    except (TypeError, ValueError):
        raise ModelInputError("band", band, "a pair (Omega_min, Omega_max) in rad/m") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo > 0):
        raise ModelInputError("band", band, "finite, with Omega_min > 0 rad/m (the DC line is always zero)")
    if hi <= lo:
        raise ModelInputError("band", band, "Omega_max must exceed Omega_min")
    if hi > nyquist * (1 + 1e-12):
        raise ModelInputError("band", band, f"Omega_max must not exceed the grid Nyquist pi/dx = {nyquist:.6g} rad/m; "
                                            "reduce dx or the band")
    return lo, hi


# --------------------------------------------------------------------------- the profile
@dataclass(frozen=True, eq=False)
class Profile:
    """A synthesised spatial irregularity sample: a finite, periodic sum of harmonics.

    ``r(x) = Re sum_k coef[k] exp(i Omega[k] (x - x0))`` [m], ``Omega = k dOmega``,
    ``dOmega = 2 pi / (n dx)``; periodic with period ``n dx >= length``. Build it
    with :func:`synthesize`, :func:`synthesize_from_psd` or :func:`profile_for_run`
    (the constructor does not check that ``values`` matches ``coef``).

    Attributes
    ----------
    dx : float
        Grid spacing [m].
    x0 : float
        Position of the first grid point [m]; the unrepeated stretch is
        ``[x0, x0 + period)``.
    values : ndarray, shape (n,)
        ``r`` at the grid points ``x0 + m dx``, ``m = 0 .. n-1`` [m] (one full period).
    k : ndarray of int64, shape (M,)
        Indices of the lines used, increasing, ``1 <= k < n/2``.
    coef : ndarray of complex128, shape (M,)
        Complex line coefficients ``c_k`` [m] (``|c_k|`` is the amplitude of the cosine).
    S : ndarray, shape (M,)
        Target one-sided PSD at the lines, ``S(Omega_k)`` [m^2/(rad/m)].
    band : tuple of float
        ``(Omega_min, Omega_max)`` [rad/m]: the band lines were selected from
        (inclusive edges); lines outside it are zero.
    method : str
        ``"random_phase"`` or ``"gaussian"`` (module docstring).
    seed : int or None
        The integer seed if the sample was made from one, else None.
    length : float
        Length asked for [m] (``<= period``).
    """

    dx: float
    x0: float
    values: np.ndarray
    k: np.ndarray
    coef: np.ndarray
    S: np.ndarray
    band: tuple[float, float]
    method: str
    seed: int | None
    length: float

    def __post_init__(self):
        # private read-only copies: the profile is immutable and never freezes a caller's array
        values = np.array(self.values, dtype=float)
        k = np.array(self.k, dtype=np.int64)
        coef = np.array(self.coef, dtype=complex)
        S = np.array(self.S, dtype=float)
        n = values.size
        if values.ndim != 1 or n < 3:
            raise ModelInputError("values", values.shape, "a 1-D array of at least 3 grid values")
        if k.ndim != 1 or coef.shape != k.shape or S.shape != k.shape:
            raise ModelInputError("coef", (k.shape, coef.shape, S.shape), "k, coef and S of equal 1-D shape")
        if k.size and (k[0] < 1 or 2 * k[-1] >= n or np.any(np.diff(k) <= 0)):
            raise ModelInputError("k", (int(k[0]), int(k[-1])), f"increasing line indices with 1 <= k < n/2 = {n / 2}")
        for name, arr in (("values", values), ("k", k), ("coef", coef), ("S", S)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "band", (float(self.band[0]), float(self.band[1])))
        # derivative grids and Taylor term counts, computed once: evaluating block after block
        # of a long run must not redo an FFT of the whole profile each time
        object.__setattr__(self, "_grids", {})
        object.__setattr__(self, "_nterms", {})

    # ----------------------------------------------------------------- derived quantities
    @property
    def n(self) -> int:
        """Number of grid points in one period."""
        return self.values.size

    @property
    def period(self) -> float:
        """Period ``n dx`` [m]: the profile repeats after this distance."""
        return self.n * self.dx

    @property
    def dOmega(self) -> float:
        """Line spacing ``2 pi / (n dx)`` [rad/m]."""
        return 2 * math.pi / self.period

    @property
    def Omega(self) -> np.ndarray:
        """Spatial angular frequencies of the lines, shape (M,) [rad/m]."""
        return self.k * self.dOmega

    @property
    def amplitude(self) -> np.ndarray:
        """Cosine amplitudes ``|c_k|``, shape (M,) [m]."""
        return np.abs(self.coef)

    @property
    def x(self) -> np.ndarray:
        """Grid positions ``x0 + m dx``, shape (n,) [m]."""
        return self.x0 + self.dx * np.arange(self.n)

    @property
    def variance(self) -> float:
        """Exact variance of the sample over one period, ``sum |c_k|^2 / 2`` [m^2]."""
        return float(np.sum(np.abs(self.coef) ** 2) / 2)

    @property
    def target_variance(self) -> float:
        """``sum_k S(Omega_k) dOmega`` [m^2]: the expected variance (exact for random phase)."""
        return float(np.sum(self.S) * self.dOmega)

    # ----------------------------------------------------------------- evaluation
    def _spectrum_array(self, s: int = 0) -> np.ndarray:
        """rfft-layout array whose ``irfft`` is ``dx^s d^s r/dx^s`` on the grid, shape (n//2+1,)."""
        X = np.zeros(self.n // 2 + 1, dtype=complex)
        X[self.k] = self.coef * (self.n / 2)
        if s:
            X[self.k] *= (1j * self.Omega * self.dx) ** s
        return X

    def grid_values(self, order: int = 0) -> np.ndarray:
        """The ``order``-th derivative ``d^q r/dx^q`` at the grid points (exact, by FFT).

        Parameters
        ----------
        order : int
            Derivative order q >= 0 (0: the profile itself).

        Returns
        -------
        ndarray, shape (n,)
            Values at ``x0 + m dx`` [m/m^q]; ``order=0`` equals :attr:`values`.
        """
        q = _check_order(order)
        if q == 0:
            return self.values.copy()
        return sfft.irfft(self._spectrum_array(q), n=self.n) / self.dx**q

    def at(self, x, order: int = 0, *, algorithm: str = "auto") -> np.ndarray:
        """Exact value (or derivative) of the continuous profile at arbitrary positions.

        Outside ``[x0, x0 + period)`` the periodic continuation is returned.

        Parameters
        ----------
        x : array_like, any shape
            Positions [m].
        order : int
            Derivative order q: 0 gives r [m], 1 gives dr/dx [-], 2 gives d^2r/dx^2 [1/m], ...
        algorithm : {"auto", "direct", "taylor"}
            ``"direct"``: the harmonic sum ``Re sum c_k (i Omega_k)^q e^{i Omega_k (x-x0)}``
            in blocks, cost ~ (number of positions) x (number of lines).
            ``"taylor"``: exact derivatives on the grid by FFT, then the Taylor
            series about the nearest grid point (``|offset| <= dx/2``), summed
            until the tail bound ``sum |c_k| Omega_k^q (Omega_k |offset|)^P / P!``
            is below the unit round-off times the rms of the derivative; cost
            ~ P FFTs of size n plus P x (number of positions). Both are exact to
            round-off. ``"auto"`` picks the cheaper.

        Returns
        -------
        ndarray, same shape as ``x``
            ``d^q r / dx^q`` at ``x``.
        """
        q = _check_order(order)
        xa = np.asarray(x, dtype=float)
        return self._evaluate(xa.ravel(), (q,), algorithm)[0].reshape(xa.shape)

    def _evaluate(self, x: np.ndarray, orders: tuple[int, ...], algorithm: str = "auto") -> list[np.ndarray]:
        """Derivatives of the given orders at flat positions ``x`` (shared work)."""
        if algorithm not in ("auto", "direct", "taylor"):
            raise ModelInputError("algorithm", algorithm, "'auto', 'direct' or 'taylor'")
        if not np.all(np.isfinite(x)):
            raise ModelInputError("x", "non-finite position", "finite positions [m]")
        if self.k.size == 0 or x.size == 0:
            return [np.zeros(x.size) for _ in orders]
        u = (x - self.x0) / self.dx
        m = np.rint(u)
        f = u - m  # offset from the nearest grid point, in grid spacings, |f| <= 1/2
        P = max(self._taylor_terms(q, float(np.max(np.abs(f)))) for q in orders)
        if algorithm == "auto":
            n_fft = P + max(orders)
            cost_taylor = n_fft * self.n * max(math.log2(self.n), 1.0) + 3.0 * P * len(orders) * x.size
            cost_direct = 8.0 * x.size * self.k.size * len(orders)
            algorithm = "direct" if cost_direct <= cost_taylor else "taylor"
        if algorithm == "direct":
            return self._direct(x, orders)
        idx = np.mod(m, self.n).astype(np.intp)
        return self._taylor(idx, f, orders)

    def _taylor_terms(self, q: int, fmax: float) -> int:
        """Smallest P whose Taylor tail bound is below round-off (module constants)."""
        if fmax == 0.0:
            return 1
        W = self.Omega
        w = np.abs(self.coef) * W**q
        scale = math.sqrt(float(np.sum(w**2)) / 2) * _TAYLOR_TOL
        theta = W * self.dx * fmax  # <= pi/2
        term = w.copy()
        for P in range(1, _TAYLOR_MAX_TERMS + 1):
            term = term * theta / P  # = w theta^P / P!
            if float(np.sum(term)) <= scale:
                return P
        return _TAYLOR_MAX_TERMS

    def _grid(self, s: int) -> np.ndarray:
        """``dx^s r^(s)`` on the grid (cached)."""
        g = self._grids.get(s)
        if g is None:
            g = sfft.irfft(self._spectrum_array(s), n=self.n)
            g.setflags(write=False)
            self._grids[s] = g
        return g

    def _taylor(self, idx: np.ndarray, f: np.ndarray, orders: tuple[int, ...]) -> list[np.ndarray]:
        fmax = float(np.max(np.abs(f)))
        fkey = 0.5 if fmax <= 0.5 else fmax  # offsets to the nearest grid point are <= 1/2: one bound serves
        nterms = {}
        for q in orders:
            if (q, fkey) not in self._nterms:
                self._nterms[(q, fkey)] = self._taylor_terms(q, fkey)
            nterms[q] = self._nterms[(q, fkey)]
        smax = max(q + nterms[q] - 1 for q in orders)
        # G[s] = dx^s r^(s) on the grid, s = 0 .. smax (exact: the lines' multipliers (i Omega dx)^s)
        G = [self._grid(s) for s in range(smax + 1)]
        out = [np.empty(idx.size) for _ in orders]
        for a in range(0, idx.size, _TAYLOR_BLOCK):
            ii = idx[a:a + _TAYLOR_BLOCK]
            ff = f[a:a + _TAYLOR_BLOCK]
            for o, q in zip(out, orders):
                P = nterms[q]
                acc = G[q + P - 1].take(ii)  # Horner: sum_p f^p/p! G[q+p]
                for p in range(P - 2, -1, -1):
                    acc *= ff
                    acc *= 1.0 / (p + 1)
                    acc += G[q + p].take(ii)
                o[a:a + _TAYLOR_BLOCK] = acc
        return [o / self.dx**q for o, q in zip(out, orders)]

    def _direct(self, x: np.ndarray, orders: tuple[int, ...]) -> list[np.ndarray]:
        # phase = Omega_k (x - x0) = 2 pi ((k m) mod n)/n + Omega_k f dx with x = x0 + (m + f) dx:
        # the integer part is reduced exactly, so phases stay below 2 pi + pi/2 whatever x is.
        u = (x - self.x0) / self.dx
        m = np.rint(u)
        h = (u - m) * self.dx
        mm = np.mod(m, self.n).astype(np.int64)
        W = self.Omega
        out = [np.empty(x.size) for _ in orders]
        cq = [self.coef * (1j * W) ** q for q in orders]
        step = max(1, _DIRECT_BLOCK // W.size)
        for a in range(0, x.size, step):
            km = np.mod(np.outer(mm[a:a + step], self.k), self.n)
            E = np.exp(1j * ((2 * math.pi / self.n) * km + np.outer(h[a:a + step], W)))
            for o, c in zip(out, cq):
                o[a:a + step] = (E @ c).real
        return out

    def shifted(self, offset: float) -> "Profile":
        """The same profile moved by ``offset`` [m]: ``r_new(x) = r(x - offset)``.

        Parameters
        ----------
        offset : float
            Shift [m] (positive: features move to larger x).

        Returns
        -------
        Profile
            Same lines and grid values, ``x0 + offset``.
        """
        return Profile(self.dx, self.x0 + float(offset), self.values, self.k, self.coef, self.S,
                       self.band, self.method, self.seed, self.length)


def _check_order(order) -> int:
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
        raise ModelInputError("order", order, "a derivative order: int >= 0")
    return int(order)


# --------------------------------------------------------------------------- synthesis
def synthesize_from_psd(S_lines, *, n: int, dx: float, method: str = "random_phase", rng,
                        x0: float = 0.0, band: tuple[float, float] | None = None,
                        length: float | None = None) -> Profile:
    """Sample from PSD values given directly on the rfft lines of an ``n``-point grid.

    Parameters
    ----------
    S_lines : array_like, shape (n//2 + 1,)
        One-sided PSD [m^2/(rad/m)] at ``Omega_k = k 2 pi/(n dx)``, ``k = 0 .. n//2``
        (the ``numpy.fft.rfftfreq`` layout, times 2 pi). Finite and >= 0. The DC
        entry, and the Nyquist entry of an even ``n``, must be 0 (module docstring:
        they are never synthesised). Lines with zero PSD are left out.
    n : int
        Number of grid points (one period), >= 3.
    dx : float
        Grid spacing [m], > 0.
    method : {"random_phase", "gaussian"}
        Synthesis method (module docstring).
    rng : numpy.random.Generator or int
        Random generator, or a seed for ``numpy.random.default_rng``.
    x0 : float
        Position of the first grid point [m].
    band : tuple of float, optional
        Band recorded in the profile; default: the first and last line with non-zero PSD.
    length : float, optional
        Length recorded in the profile [m]; default ``n dx``.

    Returns
    -------
    Profile

    Raises
    ------
    ModelInputError
        ``S_lines`` of the wrong length (mismatched with ``n``), negative,
        non-finite or non-zero at DC/Nyquist; no non-zero line; bad ``n``, ``dx``,
        ``method`` or ``rng``.
    """
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 3:
        raise ModelInputError("n", n, "an int >= 3 (grid points per period)")
    n = int(n)
    dx = _finite_positive("dx", dx)
    method = _check_method(method)
    gen, seed = _resolve_rng(rng)
    S_all = np.asarray(S_lines, dtype=float)
    if S_all.ndim != 1 or S_all.size != n // 2 + 1:
        raise ModelInputError("S_lines", f"shape {S_all.shape}",
                              f"one value per rfft line of the {n}-point grid: shape ({n // 2 + 1},)")
    if not np.all(np.isfinite(S_all)) or np.any(S_all < 0):
        raise ModelInputError("S_lines", "negative or non-finite entry", "finite values >= 0 [m^2/(rad/m)]")
    if S_all[0] != 0:
        raise ModelInputError("S_lines[0]", S_all[0], "0: the DC line is never synthesised (no mean level)")
    if n % 2 == 0 and S_all[-1] != 0:
        raise ModelInputError(f"S_lines[{n // 2}]", S_all[-1],
                              "0: the Nyquist line of an even grid is never synthesised")
    n_int = (n - 1) // 2  # interior lines 1 .. n_int
    dOmega = 2 * math.pi / (n * dx)
    # draws for every interior line, in index order (reproducible, band-independent)
    if method == "random_phase":
        phi = gen.uniform(0.0, 2 * math.pi, size=n_int)
    else:
        z = gen.standard_normal((2, n_int))
    S_int = S_all[1:n_int + 1]
    sel = np.nonzero(S_int > 0)[0]
    if sel.size == 0:
        raise ModelInputError("S_lines", "all zero", "at least one interior line with PSD > 0")
    k = sel + 1
    S = S_int[sel]
    if method == "random_phase":
        coef = np.sqrt(2 * S * dOmega) * np.exp(1j * phi[sel])
    else:
        sd = np.sqrt(S * dOmega)
        coef = sd * z[0, sel] - 1j * (sd * z[1, sel])  # a - i b: r = a cos + b sin
    X = np.zeros(n // 2 + 1, dtype=complex)
    X[k] = coef * (n / 2)
    values = sfft.irfft(X, n=n)
    if band is None:
        band = (float(k[0] * dOmega), float(k[-1] * dOmega))
    return Profile(dx=dx, x0=float(x0), values=values, k=k, coef=coef, S=S, band=tuple(band),
                   method=method, seed=seed, length=float(n * dx if length is None else length))


def synthesize(spectrum: Callable, length: float, *, dx: float, band: tuple[float, float],
               method: str = "random_phase", rng, x0: float = 0.0) -> Profile:
    """Spatial irregularity sample of (at least) ``length`` metres from a spectrum.

    The grid has ``n = next_fast_len(ceil(length/dx))`` points (a fast FFT size),
    so the period ``n dx >= length``: the sample never repeats within
    ``[x0, x0 + length]``. The lines ``Omega_k = k 2 pi/(n dx)`` that fall in
    ``band`` (inclusive edges, relative tolerance 1e-9) get ``S(Omega_k)``; all
    others, DC and Nyquist are zero (module docstring).

    Parameters
    ----------
    spectrum : callable
        One-sided spatial PSD ``S(Omega)`` [m^2/(rad/m)], vectorised over ``Omega`` [rad/m]
        (e.g. :class:`freqsolver.spectra.GermanSpectrum`).
    length : float
        Required unrepeated length [m], > 0.
    dx : float
        Grid spacing [m], > 0, with ``pi/dx >= Omega_max``.
    band : tuple of float
        ``(Omega_min, Omega_max)`` [rad/m], ``0 < Omega_min < Omega_max <= pi/dx``,
        containing at least one line.
    method : {"random_phase", "gaussian"}
        Synthesis method (module docstring).
    rng : numpy.random.Generator or int
        Random generator, or a seed for ``numpy.random.default_rng``.
    x0 : float
        Position of the first grid point [m].

    Returns
    -------
    Profile

    Raises
    ------
    ModelInputError
        Naming the field: ``length``, ``dx``, ``band`` (outside (0, pi/dx], upper <=
        lower, or no line in it), ``method``, ``rng``, or ``spectrum`` (negative or
        non-finite values).
    """
    length = _finite_positive("length", length)
    dx = _finite_positive("dx", dx)
    method = _check_method(method)
    lo, hi = _check_band(band, math.pi / dx)
    if not isinstance(rng, np.random.Generator):
        _resolve_rng(rng)  # validate before any work
    n = sfft.next_fast_len(max(3, math.ceil(length / dx * (1 - 1e-12))), real=True)
    dOmega = 2 * math.pi / (n * dx)
    k_lo = max(1, math.ceil(lo / dOmega * (1 - _EDGE_RTOL)))
    k_hi = min((n - 1) // 2, math.floor(hi / dOmega * (1 + _EDGE_RTOL)))
    if k_hi < k_lo:
        raise ModelInputError("band", (lo, hi), f"contains no line of the grid dOmega = 2 pi/(n dx) = {dOmega:.6g} "
                                                "rad/m; lengthen the sample or widen the band")
    kk = np.arange(k_lo, k_hi + 1)
    S_band = np.asarray(spectrum(kk * dOmega), dtype=float)
    if S_band.shape != kk.shape or not np.all(np.isfinite(S_band)) or np.any(S_band < 0):
        raise ModelInputError("spectrum", "values in the band", "finite values >= 0, one per Omega (vectorised)")
    if not np.any(S_band > 0):
        raise ModelInputError("band", (lo, hi), "the spectrum is zero at every line of the band")
    S_all = np.zeros(n // 2 + 1)
    S_all[kk] = S_band
    return synthesize_from_psd(S_all, n=n, dx=dx, method=method, rng=rng, x0=x0, band=(lo, hi), length=length)


# --------------------------------------------------------------------------- run helpers
def default_band(f_band: tuple[float, float], speed: float, margin: float = 1.5) -> tuple[float, float]:
    """Spatial band for a run: the frequency range mapped to space, widened by a factor.

    ``Omega = 2 pi f / v``; the band is ``(2 pi f1 / (v margin), 2 pi f2 margin / v)``.
    The default factor 1.5 (a bit over half an octave each side) keeps the
    band edges — where a Welch estimate leaks across the spectrum's cut — out of
    the analysed range ``[f1, f2]``.

    Parameters
    ----------
    f_band : tuple of float
        ``(f1, f2)`` [Hz], ``0 < f1 < f2``.
    speed : float
        Vehicle speed v [m/s], > 0.
    margin : float
        Widening factor >= 1 applied below and above.

    Returns
    -------
    tuple of float
        ``(Omega_min, Omega_max)`` [rad/m].
    """
    v = _finite_positive("speed", speed, "must be a finite number > 0 (m/s)")
    mg = _finite_positive("margin", margin, "a finite factor >= 1")
    if mg < 1:
        raise ModelInputError("margin", margin, "a finite factor >= 1")
    try:
        f1, f2 = (float(f) for f in f_band)
    except (TypeError, ValueError):
        raise ModelInputError("f_band", f_band, "a pair (f1, f2) in Hz") from None
    if not (math.isfinite(f1) and math.isfinite(f2) and 0 < f1 < f2):
        raise ModelInputError("f_band", f_band, "finite, 0 < f1 < f2 (Hz)")
    return (2 * math.pi * f1 / (v * mg), 2 * math.pi * f2 * mg / v)


def _run_grid(speed, duration, dt, x_wheels):
    v = _finite_positive("speed", speed, "must be a finite number > 0 (m/s)")
    T = _finite_positive("duration", duration, "must be a finite number > 0 (s)")
    h = _finite_positive("dt", dt, "must be a finite number > 0 (s)")
    xw = np.atleast_1d(np.asarray(x_wheels, dtype=float))
    if xw.ndim != 1 or xw.size == 0 or not np.all(np.isfinite(xw)):
        raise ModelInputError("x_wheels", x_wheels, "a non-empty 1-D list of finite offsets behind wheel 1 [m]")
    nt = int(math.floor(T / h * (1 + 1e-12))) + 1
    return v, T, h, xw, nt


def profile_for_run(spectrum: Callable, speed: float, duration: float, dt: float,
                    f_band: tuple[float, float], *, x_wheels, seed, method: str = "random_phase",
                    margin: float = 1.5, pad: float = 1.0) -> Profile:
    """Profile sized and resolved for a run of ``duration`` s at ``speed``.

    Wheel j (offset ``x_j`` behind wheel 1) is at ``x = v t - x_j`` for
    ``t in [0, duration]``, so the sample covers
    ``[-max x_j - pad, v duration - min x_j + pad]`` (``x0 = -max x_j - pad``)
    without repeating. The band is :func:`default_band` ``(f_band, speed, margin)``.
    The grid spacing is ``dx = v dt / q`` with the smallest integer ``q >= 1``
    such that ``dx <= pi / (2 Omega_max)`` — twice oversampled relative to the
    band's Nyquist, so the grid values are a faithful picture and the exact
    off-grid evaluation needs few Taylor terms — and commensurate with the time
    grid (wheel positions at ``t_k = k dt`` step by ``q`` grid points).

    Parameters
    ----------
    spectrum : callable
        One-sided spatial PSD ``S(Omega)`` [m^2/(rad/m)].
    speed : float
        Vehicle speed v [m/s], > 0.
    duration : float
        Run length T [s], > 0.
    dt : float
        Time step [s], > 0; the synthesised band must lie below the time grid's
        Nyquist: ``f2 margin <= 1/(2 dt)`` (else the sampled input would alias).
    f_band : tuple of float
        Analysed frequency range ``(f1, f2)`` [Hz].
    x_wheels : array_like, shape (nw,)
        Offsets of the wheels behind wheel 1 [m] (wheel 1: 0).
    seed : int or numpy.random.Generator
        Seed (recorded in the profile) or generator.
    method : {"random_phase", "gaussian"}
        Synthesis method (module docstring).
    margin : float
        Band widening factor of :func:`default_band`.
    pad : float
        Extra unrepeated length at each end [m], >= 0 (e.g. for a start-up
        evaluated slightly before t = 0).

    Returns
    -------
    Profile
    """
    v, T, h, xw, nt = _run_grid(speed, duration, dt, x_wheels)
    band = default_band(f_band, v, margin)
    f_top = band[1] * v / (2 * math.pi)
    if f_top > 0.5 / h * (1 + 1e-12):
        raise ModelInputError("dt", dt, f"the synthesised band reaches {f_top:.6g} Hz (f2 x margin) but the time grid's "
                                        f"Nyquist is 1/(2 dt) = {0.5 / h:.6g} Hz; reduce dt, f2 or margin")
    if pad != 0:
        pad = _finite_positive("pad", pad, "a finite length >= 0 [m]")
    dx_max = math.pi / (2 * band[1])
    q = max(1, math.ceil(v * h / dx_max * (1 - 1e-12)))
    dx = v * h / q
    x0 = -float(np.max(xw)) - pad
    length = v * (nt - 1) * h + float(np.max(xw) - np.min(xw)) + 2 * pad
    return synthesize(spectrum, length, dx=dx, band=band, method=method, rng=seed, x0=x0)


def _wheel_positions(profile: Profile, speed: float, x_wheels, t) -> np.ndarray:
    v = _finite_positive("speed", speed, "must be a finite number > 0 (m/s)")
    xw = np.atleast_1d(np.asarray(x_wheels, dtype=float))
    ta = np.asarray(t, dtype=float)
    if xw.ndim != 1 or xw.size == 0 or not np.all(np.isfinite(xw)):
        raise ModelInputError("x_wheels", x_wheels, "a non-empty 1-D list of finite offsets behind wheel 1 [m]")
    if ta.ndim != 1 or ta.size == 0 or not np.all(np.isfinite(ta)):
        raise ModelInputError("t", f"shape {ta.shape}", "a non-empty 1-D array of finite times [s]")
    X = v * ta[None, :] - xw[:, None]
    span = float(X.max() - X.min())
    if span > profile.period * (1 + 1e-12):
        raise ModelInputError("t", f"wheel positions spanning {span:.6g} m",
                              f"within one profile period ({profile.period:.6g} m), or the input repeats; "
                              "synthesise a longer profile")
    return X


def wheel_inputs(profile: Profile, speed: float, x_wheels, t, *, order: int = 0) -> np.ndarray:
    """Irregularity input at each wheel on a time grid, evaluated exactly.

    Wheel j sees ``r_j(t) = r(v t - x_j)`` (wheel 1 leads; ``x_j`` is its offset
    behind wheel 1), i.e. wheel 1's input delayed by ``x_j / v``. No
    interpolation: :meth:`Profile.at` evaluates the harmonic sum exactly.

    Parameters
    ----------
    profile : Profile
        The sample.
    speed : float
        Vehicle speed v [m/s], > 0.
    x_wheels : array_like, shape (nw,)
        Wheel offsets behind wheel 1 [m].
    t : array_like, shape (nt,)
        Times [s] (any, not necessarily uniform). All positions must lie within
        one period of the profile.
    order : int
        Time-derivative order: 0 displacement [m], 1 velocity ``v dr/dx`` [m/s],
        2 acceleration ``v^2 d^2r/dx^2`` [m/s^2].

    Returns
    -------
    ndarray, shape (nw, nt)
    """
    q = _check_order(order)
    X = _wheel_positions(profile, speed, x_wheels, t)
    return profile._evaluate(X.ravel(), (q,))[0].reshape(X.shape) * float(speed) ** q


@dataclass(frozen=True, eq=False)
class WheelInputs:
    """Irregularity inputs of a run at the wheels, on ``t_k = k dt``.

    Attributes
    ----------
    t : ndarray, shape (nt,)
        Times [s].
    x_wheels : ndarray, shape (nw,)
        Wheel offsets behind wheel 1 [m].
    speed : float
        Vehicle speed [m/s].
    disp : ndarray, shape (nw, nt)
        ``r(v t - x_j)`` [m].
    vel : ndarray, shape (nw, nt), or None
        ``v r'(v t - x_j)`` [m/s] (None unless asked for).
    acc : ndarray, shape (nw, nt), or None
        ``v^2 r''(v t - x_j)`` [m/s^2] (None unless asked for).
    profile : Profile
        The sample the inputs were taken from.
    """

    t: np.ndarray
    x_wheels: np.ndarray
    speed: float
    disp: np.ndarray
    vel: np.ndarray | None
    acc: np.ndarray | None
    profile: Profile


def inputs_for_run(spectrum: Callable, speed: float, duration: float, dt: float,
                   f_band: tuple[float, float], *, x_wheels, seed, method: str = "random_phase",
                   margin: float = 1.5, pad: float = 1.0, rates: bool = False) -> WheelInputs:
    """Synthesise a profile for a run and evaluate the wheel inputs at ``t_k = k dt``.

    ``nt = floor(duration/dt) + 1`` samples (``t = 0 .. duration``). The profile is
    :func:`profile_for_run` with the same arguments.

    Parameters
    ----------
    spectrum : callable
        One-sided spatial PSD ``S(Omega)`` [m^2/(rad/m)].
    speed : float
        Vehicle speed v [m/s].
    duration : float
        Run length [s].
    dt : float
        Time step [s].
    f_band : tuple of float
        Analysed frequency range ``(f1, f2)`` [Hz].
    x_wheels : array_like, shape (nw,)
        Wheel offsets behind wheel 1 [m].
    seed : int or numpy.random.Generator
        Seed or generator.
    method : {"random_phase", "gaussian"}
        Synthesis method.
    margin : float
        Band widening factor (:func:`default_band`).
    pad : float
        Extra unrepeated length at each end [m].
    rates : bool
        Also return velocity ``dr/dt = v dr/dx`` and acceleration ``v^2 d^2r/dx^2``.

    Returns
    -------
    WheelInputs
    """
    prof = profile_for_run(spectrum, speed, duration, dt, f_band, x_wheels=x_wheels, seed=seed,
                           method=method, margin=margin, pad=pad)
    v, T, h, xw, nt = _run_grid(speed, duration, dt, x_wheels)
    t = np.arange(nt) * h
    X = _wheel_positions(prof, v, xw, t)
    orders = (0, 1, 2) if rates else (0,)
    res = prof._evaluate(X.ravel(), orders)
    res = [r.reshape(X.shape) * v**q for r, q in zip(res, orders)]
    for r in res:
        r.setflags(write=False)
    t.setflags(write=False)
    return WheelInputs(t=t, x_wheels=xw, speed=v, disp=res[0], vel=res[1] if rates else None,
                       acc=res[2] if rates else None, profile=prof)
