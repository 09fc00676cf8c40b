"""Track irregularity spectra and their conversion to temporal PSDs.

Spatial spectra are one-sided in the spatial angular frequency ``Omega``
[rad/m]: ``S_v(Omega)`` in m^2/(rad/m), with variance ``int_0^inf S_v dOmega``.
At speed ``v`` [m/s] the one-sided temporal PSD in Hz is

    S_r(f) = S_v(2 pi f / v) * 2 pi / v        [m^2/Hz]

(:func:`temporal_psd`). Any callable ``S(Omega)`` works as a spectrum; the
classes here add closed-form variances where they exist.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from .errors import ModelInputError

__all__ = [
    "GermanSpectrum",
    "TabulatedSpectrum",
    "german_low",
    "german_high",
    "temporal_psd",
    "spectrum_from_params",
]

SpatialSpectrum = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class GermanSpectrum:
    """German vertical track-profile spectrum.

    ``S_v(Omega) = A_v Omega_c^2 / ((Omega^2 + Omega_r^2) (Omega^2 + Omega_c^2))``

    Parameters
    ----------
    A_v : float
        Roughness constant [m rad].
    Omega_c, Omega_r : float
        Cut-off spatial angular frequencies [rad/m].
    """

    A_v: float
    Omega_c: float
    Omega_r: float

    def __call__(self, Omega):
        """Spectral density at ``Omega``.

        Parameters
        ----------
        Omega : array_like
            Spatial angular frequencies [rad/m], any shape.

        Returns
        -------
        ndarray, same shape as ``Omega``
            ``S_v(Omega)`` [m^2/(rad/m)].
        """
        W2 = np.asarray(Omega, dtype=float) ** 2
        return self.A_v * self.Omega_c**2 / ((W2 + self.Omega_r**2) * (W2 + self.Omega_c**2))

    def _primitive(self, Omega: float) -> float:
        a, b = self.Omega_r, self.Omega_c
        if math.isinf(Omega):
            t = math.pi / 2 * (1 / a - 1 / b)
        else:
            t = math.atan(Omega / a) / a - math.atan(Omega / b) / b
        return self.A_v * b * b / (b * b - a * a) * t

    def variance(self, band: tuple[float, float] | None = None) -> float:
        """Closed-form variance [m^2] over a band of ``Omega`` [rad/m] (default 0..inf).

        Uses partial fractions: ``1/((W^2+a^2)(W^2+b^2)) = (1/(W^2+a^2) - 1/(W^2+b^2))/(b^2-a^2)``.

        Parameters
        ----------
        band : (Omega1, Omega2) or None
            Band edges [rad/m], ``Omega2`` may be ``inf``; None: 0..inf.

        Returns
        -------
        float
            Variance [m^2].

        Raises
        ------
        ModelInputError
            If ``Omega_c == Omega_r``.
        """
        lo, hi = (0.0, math.inf) if band is None else band
        if self.Omega_c == self.Omega_r:
            raise ModelInputError("irregularity.Omega_c", self.Omega_c, "must differ from Omega_r")
        return self._primitive(hi) - self._primitive(lo)


def german_low() -> GermanSpectrum:
    """German low-interference spectrum (values of ``data/spectra.toml``)."""
    from .params import data_path  # late import: params imports nothing from here
    import tomllib

    with open(data_path("spectra.toml"), "rb") as fh:
        t = tomllib.load(fh)["german_low"]
    return GermanSpectrum(t["A_v"], t["Omega_c"], t["Omega_r"])


def german_high() -> GermanSpectrum:
    """German high-interference spectrum (values of ``data/spectra.toml``)."""
    from .params import data_path
    import tomllib

    with open(data_path("spectra.toml"), "rb") as fh:
        t = tomllib.load(fh)["german_high"]
    return GermanSpectrum(t["A_v"], t["Omega_c"], t["Omega_r"])


@dataclass(frozen=True, eq=False)
class TabulatedSpectrum:
    """A measured spatial PSD given as a table, interpolated log-log.

    Parameters
    ----------
    Omega : ndarray, shape (n,)
        Strictly increasing spatial angular frequencies [rad/m], > 0.
    S : ndarray, shape (n,)
        One-sided PSD [m^2/(rad/m)], > 0.
    outside : {"zero", "error"}
        What happens outside the table: zero spectral density, or
        :class:`ModelInputError` (default; no silent extrapolation).
    """

    Omega: np.ndarray
    S: np.ndarray
    outside: str = "error"

    def __post_init__(self):
        W = np.asarray(self.Omega, float)
        S = np.asarray(self.S, float)
        if W.ndim != 1 or W.shape != S.shape or W.size < 2:
            raise ModelInputError("irregularity.file", f"{W.shape} vs {S.shape}", "two equal-length columns with >= 2 rows")
        if not (np.all(W > 0) and np.all(np.diff(W) > 0)):
            raise ModelInputError("irregularity.file", "Omega column", "strictly increasing and > 0")
        if not np.all(S > 0):
            raise ModelInputError("irregularity.file", "S column", "all values > 0 (log-log interpolation)")
        if self.outside not in ("zero", "error"):
            raise ModelInputError("outside", self.outside, "'zero' or 'error'")
        object.__setattr__(self, "Omega", W)
        object.__setattr__(self, "S", S)

    @classmethod
    def from_csv(cls, path: str | Path, outside: str = "error") -> "TabulatedSpectrum":
        """Read a two-column CSV.

        The header names the units: ``Omega_rad_per_m, S_m2_per_rad_per_m`` or
        ``n_cycles_per_m, S_m2_per_cycle_per_m`` (converted: Omega = 2 pi n,
        S_Omega = S_n / (2 pi)). Lines starting with ``#`` are comments.

        Parameters
        ----------
        path : str or Path
            The CSV file.
        outside : {"zero", "error"}
            As the class parameter.

        Returns
        -------
        TabulatedSpectrum

        Raises
        ------
        ModelInputError
            Unreadable file, bad header or non-numeric rows.
        """
        path = Path(path)
        try:
            with open(path, newline="") as fh:
                rows = [r for r in csv.reader(line for line in fh if not line.lstrip().startswith("#")) if r]
        except OSError as exc:
            raise ModelInputError("irregularity.file", str(path), f"cannot be read ({exc})") from None
        if not rows:
            raise ModelInputError("irregularity.file", str(path), "empty file")
        header = [h.strip() for h in rows[0]]
        try:
            data = np.array([[float(x) for x in r[:2]] for r in rows[1:]])
        except ValueError:
            raise ModelInputError("irregularity.file", str(path), "numeric rows after the header") from None
        if data.ndim != 2 or data.shape[1] != 2:
            raise ModelInputError("irregularity.file", str(path), "two numeric columns")
        if header[:2] == ["Omega_rad_per_m", "S_m2_per_rad_per_m"]:
            W, S = data[:, 0], data[:, 1]
        elif header[:2] == ["n_cycles_per_m", "S_m2_per_cycle_per_m"]:
            W, S = 2 * np.pi * data[:, 0], data[:, 1] / (2 * np.pi)
        else:
            raise ModelInputError("irregularity.file", ",".join(header[:2]),
                                  "header must be 'Omega_rad_per_m,S_m2_per_rad_per_m' or 'n_cycles_per_m,S_m2_per_cycle_per_m'")
        return cls(W, S, outside)

    def __call__(self, Omega):
        """Spectral density at ``Omega``, log-log interpolated.

        Parameters
        ----------
        Omega : array_like
            Spatial angular frequencies [rad/m], any shape.

        Returns
        -------
        ndarray, same shape as ``Omega``
            ``S_v(Omega)`` [m^2/(rad/m)]; 0 outside the table if ``outside = "zero"``.

        Raises
        ------
        ModelInputError
            If ``outside = "error"`` and some ``Omega`` lies outside the table.
        """
        W = np.asarray(Omega, dtype=float)
        inside = (W >= self.Omega[0]) & (W <= self.Omega[-1])
        if self.outside == "error" and not np.all(inside):
            bad = W[~inside]
            raise ModelInputError(
                "f", f"Omega {bad.min():.4g}..{bad.max():.4g} rad/m",
                f"the tabulated spectrum covers Omega = {self.Omega[0]:.4g}..{self.Omega[-1]:.4g} rad/m only; "
                "narrow the frequency range or change the speed")
        with np.errstate(divide="ignore"):
            out = np.exp(np.interp(np.log(np.where(W > 0, W, 1.0)), np.log(self.Omega), np.log(self.S)))
        return np.where(inside, out, 0.0)

    def variance(self, band: tuple[float, float] | None = None) -> float:
        """Variance [m^2] over a band of ``Omega``, exact for the log-log (power-law) interpolant.

        Parameters
        ----------
        band : (Omega1, Omega2) or None
            Band edges [rad/m], clipped to the table's range; None: the
            table's range.

        Returns
        -------
        float
            Variance [m^2]; 0 for a band outside the table.
        """
        lo, hi = (self.Omega[0], self.Omega[-1]) if band is None else band
        lo, hi = max(lo, self.Omega[0]), min(hi, self.Omega[-1])
        if hi <= lo:
            return 0.0
        W = np.concatenate([[lo], self.Omega[(self.Omega > lo) & (self.Omega < hi)], [hi]])
        S = self(W)
        p = np.log(S[1:] / S[:-1]) / np.log(W[1:] / W[:-1])  # local power law S ~ W^p
        e = p + 1.0
        with np.errstate(divide="ignore", invalid="ignore"):
            seg = np.where(np.abs(e) > 1e-12, S[:-1] * W[:-1] / e * ((W[1:] / W[:-1]) ** e - 1.0),
                           S[:-1] * W[:-1] * np.log(W[1:] / W[:-1]))
        return float(seg.sum())


def temporal_psd(spectrum: SpatialSpectrum, f, speed: float) -> np.ndarray:
    """One-sided temporal irregularity PSD seen by a wheel at constant speed.

    Parameters
    ----------
    spectrum : callable
        One-sided spatial PSD ``S_v(Omega)`` [m^2/(rad/m)], ``Omega`` in rad/m.
    f : array_like, shape (nf,)
        Frequencies [Hz].
    speed : float
        Vehicle speed [m/s], > 0.

    Returns
    -------
    ndarray, shape (nf,)
        ``S_r(f) = S_v(2 pi f / v) 2 pi / v`` [m^2/Hz].
    """
    if not (isinstance(speed, (int, float)) and speed > 0 and math.isfinite(speed)):
        raise ModelInputError("speed", speed, "must be a finite number > 0 (m/s)")
    f = np.asarray(f, dtype=float)
    return np.asarray(spectrum(2 * np.pi * f / speed), dtype=float) * (2 * np.pi / speed)


def spectrum_from_params(irr) -> SpatialSpectrum:
    """Spectrum object for an :class:`~freqsolver.params.IrregularityParams`.

    Parameters
    ----------
    irr : IrregularityParams

    Returns
    -------
    GermanSpectrum or TabulatedSpectrum
        Callable ``S_v(Omega)`` [m^2/(rad/m)], ``Omega`` in rad/m; a table
        is read with ``outside = "error"``.
    """
    if irr.kind == "german":
        return GermanSpectrum(irr.A_v, irr.Omega_c, irr.Omega_r)
    return TabulatedSpectrum.from_csv(irr.file)
