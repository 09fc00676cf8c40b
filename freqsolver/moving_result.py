"""The result of a moving-frame solve: time-averaged spectra, harmonic transfer functions, lines."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .channels import MOVING_CHANNELS, parse, quantity_order
from .errors import ModelInputError
from .result import RandomResponse, _row

__all__ = ["MovingResponse", "MOVING_CHANNELS"]


@dataclass(frozen=True, eq=False)
class MovingResponse(RandomResponse):
    """Random response of the vehicle moving over the discrete supports (harmonic balance).

    The response to the irregularity input at frequency ``nu`` is
    ``exp(i nu t) sum_p Y_p(nu) exp(i p omega_s t)``, ``omega_s = 2 pi f_s``,
    ``f_s = v / l``; the process is periodically correlated, and what a long
    record's Welch estimate measures is the time-averaged PSD
    ``S_y(f) = sum_p |Y_p(f - p f_s)|^2 S_r(|f - p f_s|)``, which :meth:`psd`
    returns. On top of it, the static wheel loads passing the sleepers give
    deterministic lines at ``p f_s`` (:meth:`lines`), not included in
    :meth:`psd`.

    Attributes
    ----------
    H : ndarray, shape (nbase, nf), complex
        Harmonic 0 of the transfer functions at input ``f`` (what
        :meth:`transfer` returns); NaN for sleeper and ballast.
    n_harmonics : int
        N: harmonics ``-N..N`` were kept.
    f_s : float
        Sleeper-passing frequency ``v / l`` [Hz] (of the track-passing speed).
    Y : ndarray, shape (nbase, nh, nf), complex
        Harmonic transfer functions ``Y_p(f)`` of the displacement/force of every
        base channel at input ``f`` [m/m, rad/m, N/m].
    Y_shift : ndarray, shape (nbase, nh, nf), complex
        ``Y_p(f - p f_s)``: the harmonic that lands on output ``f``.
    S_shift : ndarray, shape (nh, nf)
        ``S_r(|f - p f_s|)`` [m^2/Hz].
    line_orders : ndarray of int, shape (nl,)
        Line orders p >= 1 (frequencies ``p f_s``).
    line_amplitudes : ndarray, shape (nbase, nl), complex
        ``Y_p`` of ``y(t) = sum_p Y_p exp(i p omega_s t)`` for the static loads
        (displacement/force) [m, rad, N].
    harmonic_changes : tuple of float
        Relative change of the spectra from N to N + 1 measured when N was chosen.
    quadrature : dict
        The wavenumber grid used (``per_zone``: the finest of the per-frequency
        grids, ``zones``) and its estimated relative error (``error``: the largest
        against a 3x finer nested grid or of the frequency interpolation's checks;
        None when the grid was given) and target ``tol``.
    """

    frame = "moving"
    n_harmonics: int = 0
    f_s: float = 0.0
    Y: np.ndarray = field(default=None, repr=False)
    Y_shift: np.ndarray = field(default=None, repr=False)
    S_shift: np.ndarray = field(default=None, repr=False)
    line_orders: np.ndarray = field(default=None, repr=False)
    line_amplitudes: np.ndarray = field(default=None, repr=False)
    harmonic_changes: tuple = ()
    quadrature: dict = field(default_factory=dict)

    def __post_init__(self):
        super().__post_init__()
        for name in ("Y", "Y_shift", "S_shift", "line_orders", "line_amplitudes"):
            arr = np.array(getattr(self, name), copy=True)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @property
    def channels(self) -> tuple[str, ...]:
        """Channels of the moving frame (no sleeper or ballast channels)."""
        return MOVING_CHANNELS

    def _base(self, name: str) -> tuple[int, int, float]:
        """Row index, derivative order and factor of a channel (a compression: the force row over kh)."""
        base, q = parse(name)
        if base.startswith(("sleeper", "ballast")):
            raise ModelInputError("channel", name, "sleeper and ballast channels are not defined under a moving wheel "
                                  "(moving frame); use frame='stationary' for them")
        i, c = _row(base, self.system.kh)
        return i, quantity_order(q), c

    def transfer(self, name: str) -> np.ndarray:
        """Harmonic-0 transfer function of a channel per metre of profile at wheel 1, shape (nf,).

        Parameters
        ----------
        name : str
            Channel name (see :attr:`channels`).

        Returns
        -------
        ndarray, shape (nf,), complex
            [channel unit / m].
        """
        i, k, c = self._base(name)
        return c * self.Y[i, self.n_harmonics] * (1j * self.omega) ** k

    def harmonics(self, name: str) -> np.ndarray:
        """Harmonic transfer functions ``Y_p(f)``, p = -N..N, of a channel, shape (nh, nf).

        Output harmonic p of an input at ``f`` is at ``f + p f_s``; velocity and
        acceleration carry ``i 2 pi (f + p f_s)`` per order (total time
        derivatives along the moving wheel).

        Parameters
        ----------
        name : str
            Channel name (see :attr:`channels`).

        Returns
        -------
        ndarray, shape (2N + 1, nf), complex
            [channel unit / m].
        """
        i, k, c = self._base(name)
        p = np.arange(-self.n_harmonics, self.n_harmonics + 1)[:, None]
        return c * self.Y[i] * (1j * 2 * np.pi * (self.f[None, :] + p * self.f_s)) ** k

    def _shifted(self, name: str) -> np.ndarray:
        i, k, c = self._base(name)
        return c * self.Y_shift[i] * (1j * self.omega) ** k  # every harmonic lands on output f

    def psd(self, name: str) -> np.ndarray:
        """Time-averaged one-sided PSD ``sum_p |Y_p(f - p f_s)|^2 S_r(|f - p f_s|)``, shape (nf,).

        Parameters
        ----------
        name : str
            Channel name (see :attr:`channels`).

        Returns
        -------
        ndarray, shape (nf,)
            [unit^2/Hz]; the deterministic lines are not included (:meth:`lines`).
        """
        return np.sum(np.abs(self._shifted(name)) ** 2 * self.S_shift, axis=0)

    def csd(self, a: str, b: str) -> np.ndarray:
        """Time-averaged one-sided cross-spectral density, shape (nf,).

        Parameters
        ----------
        a, b : str
            Channel names (see :attr:`channels`).

        Returns
        -------
        ndarray, shape (nf,), complex
            [unit_a unit_b / Hz].
        """
        return np.sum(np.conj(self._shifted(a)) * self._shifted(b) * self.S_shift, axis=0)

    def csd_matrix(self, names) -> np.ndarray:
        """Time-averaged cross-spectral matrix, shape (n, n, nf) (Hermitian, rank <= 2N + 1).

        Parameters
        ----------
        names : sequence of str, length n
            Channel names (see :attr:`channels`).

        Returns
        -------
        ndarray, shape (n, n, nf), complex
        """
        Ys = np.stack([self._shifted(n) for n in names])  # (n, nh, nf)
        return np.einsum("ipf,jpf,pf->ijf", np.conj(Ys), Ys, self.S_shift)

    def lines(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Deterministic sleeper-passing lines of a channel from the static wheel loads.

        Parameters
        ----------
        name : str
            Channel name (see :attr:`channels`).

        Returns
        -------
        f_lines : ndarray, shape (nl,)
            ``p f_s`` [Hz], p = 1, 2, ...
        amplitude : ndarray, shape (nl,), complex
            Complex amplitude ``A`` of ``Re(A exp(i 2 pi p f_s t))`` [unit]: peak
            value ``|A|``, mean square ``|A|^2 / 2``; the phase refers to the
            wheels' start positions at t = 0.
        """
        i, k, c = self._base(name)
        f_l = self.line_orders * self.f_s
        return f_l, 2.0 * c * self.line_amplitudes[i] * (1j * 2 * np.pi * f_l) ** k

    def rms(self, name: str, band: tuple[float, float] | None = None, lines: bool = False) -> float:
        """RMS value over a band, optionally with the deterministic lines in the band [unit].

        Parameters
        ----------
        name : str
            Channel name (see :attr:`channels`).
        band : (f1, f2) or None
            Band edges [Hz] within the solved range; None: the whole grid.
        lines : bool
            Add the mean square ``|A|^2/2`` of every line inside the band.

        Returns
        -------
        float
        """
        var = self.variance(name, band)
        if lines:
            f_l, A = self.lines(name)
            lo, hi = (self.f[0], self.f[-1]) if band is None else band
            inside = (f_l >= lo) & (f_l <= hi)
            var += float(np.sum(np.abs(A[inside]) ** 2) / 2)
        return float(np.sqrt(var))

    def table(self, names=None) -> tuple[list[str], np.ndarray]:
        """Column names and a ``(nf, 1 + n)`` array of ``f_hz`` and time-averaged PSDs.

        Parameters
        ----------
        names : sequence of str, length n, optional
            Channel names; default every moving-frame channel.

        Returns
        -------
        columns : list of str
        data : ndarray, shape (nf, 1 + n)
        """
        return super().table(self.channels if names is None else names)
