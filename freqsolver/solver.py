"""``solve``: the random response of the vehicle on the infinite periodic track."""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from .allocator import auto_tune
from .contact import CLOSURES, ContactInfo, equivalent_stiffness
from .errors import ModelInputError
from .params import System
from .pem import pem_solve
from .periodic import PeriodicTrack, max_frequency
from .result import RandomResponse
from .spectra import spectrum_from_params, temporal_psd
from .vehicle import vehicle_model

__all__ = ["solve", "TrackCache", "track_response", "default_frequencies", "check_speed", "check_frequencies", "wheel_positions",
           "check_contact"]


class TrackCache:
    """Memo of track responses shared by several solves (e.g. a parameter study).

    The track response depends only on the track parameters, the frequency
    grid, the wheel positions and the coupling mode, not on the speed or the
    vehicle; a study that varies those reuses it. Pass one instance to
    :func:`solve` explicitly: ``solve`` never caches on its own, so timing a
    single solve always measures the whole computation.
    """

    def __init__(self):
        self._store: dict = {}
        self.hits = 0
        self.misses = 0

    def response(self, track, omega, X, coupling, engine=None):
        """The :class:`~freqsolver.periodic.TrackResponse` for these inputs (computed once).

        Parameters
        ----------
        track : TrackParams
        omega : ndarray, shape (nf,)
            [rad/s].
        X : ndarray, shape (nw,)
            Wheel positions along the track [m].
        coupling : str
        engine : {None, "numpy", "compiled"}
            As :func:`solve`.
        """
        key = (track, omega.tobytes(), np.asarray(X, float).tobytes(), coupling, _engine_name(engine))
        return self.memo(key, lambda: track_response(track, omega, X, coupling, engine=engine))

    def memo(self, key, compute):
        """The value stored under ``key``, computed once by ``compute()`` (e.g. moving-frame receptances).

        Parameters
        ----------
        key : hashable
        compute : callable
            Called without arguments on a miss.
        """
        if key in self._store:
            self.hits += 1
        else:
            self.misses += 1
            self._store[key] = compute()
        return self._store[key]


def track_response(track, omega, X, coupling: str = "coupled", *, engine=None):
    """The rail receptances at the wheels, by the numpy reference or the compiled chain (:func:`solve`'s ``engine``).

    Parameters
    ----------
    track : TrackParams
    omega : ndarray, shape (nf,)
        [rad/s].
    X : ndarray, shape (nw,)
        Wheel positions along the track [m].
    coupling : {"coupled", "independent"}
    engine : {None, "numpy", "compiled"}
        As :func:`solve`.

    Returns
    -------
    TrackResponse
        As :meth:`freqsolver.periodic.PeriodicTrack.response` (the numpy reference), equal to round-off.
    """
    compiled = _compiled(engine)
    if compiled is not None:
        return compiled.track_response(track, omega, X, coupling)
    return PeriodicTrack(track, omega).response(X, coupling=coupling)


ENGINES = (None, "numpy", "compiled")


def _check_engine(engine) -> None:
    if engine not in ENGINES:
        raise ModelInputError("engine", engine, "must be None (the default: numpy), 'numpy' or 'compiled'")


def _engine_name(engine) -> str:
    """The engine a solve will use: ``"numpy"`` or ``"compiled"``."""
    return "compiled" if _compiled(engine) is not None else "numpy"


def _compiled(engine=None):
    """:mod:`freqsolver.compiled`, or None for the numpy reference.

    ``RAILVIB_NUMBA=0`` never compiles and ``=1`` always does (whatever ``engine`` says); otherwise
    ``engine="compiled"`` does and ``None`` (the default) means numpy. The default is numpy because a
    process pays to load numba and its cached kernels (+0.3 s CPU, +0.5 s wall, measured; 9-17 s to
    compile them the first time after an install) and gains ~5 ms per 2000-frequency solve: it pays
    after ~100 solves, i.e. in sweeps (which ask for it), not in one command's few solves. numba is
    imported here, on first use, and never under ``RAILVIB_NUMBA=0``.
    """
    _check_engine(engine)
    env = os.environ.get("RAILVIB_NUMBA", "").strip()
    if env == "0" or (env != "1" and engine != "compiled"):
        return None
    from . import compiled

    return compiled if compiled.enabled() else None


def default_frequencies(fmin: float = 0.2, fmax: float = 100.0, n: int = 2000) -> np.ndarray:
    """Log-spaced frequency grid [Hz], shape (n,) (default: the paper's 0.2-100 Hz).

    Parameters
    ----------
    fmin : float
        Lowest frequency [Hz], > 0.
    fmax : float
        Highest frequency [Hz], > ``fmin``.
    n : int
        Number of frequencies, >= 2.

    Returns
    -------
    ndarray, shape (n,)

    Raises
    ------
    ModelInputError
        For an invalid ``fmin``, ``fmax`` or ``n``.
    """
    if not (fmin > 0 and math.isfinite(fmin)):
        raise ModelInputError("fmin", fmin, "must be a finite number > 0 Hz")
    if not (fmax > fmin and math.isfinite(fmax)):
        raise ModelInputError("fmax", fmax, f"must be a finite number > fmin = {fmin} Hz")
    if not (isinstance(n, (int, np.integer)) and n >= 2):
        raise ModelInputError("n", n, "must be a whole number >= 2")
    return np.geomspace(fmin, fmax, int(n))


def check_speed(speed=None, speed_kmh=None) -> float:
    """Resolve ``speed`` [m/s] or ``speed_kmh`` [km/h] (exactly one) to m/s, validated.

    Parameters
    ----------
    speed : float, optional
        Vehicle speed [m/s], > 0.
    speed_kmh : float, optional
        Vehicle speed [km/h], > 0.

    Returns
    -------
    float
        Speed [m/s].

    Raises
    ------
    ModelInputError
        If both or neither are given, or the value is not a finite number > 0.
    """
    if (speed is None) == (speed_kmh is None):
        raise ModelInputError("speed", (speed, speed_kmh), "give exactly one of speed [m/s] or speed_kmh [km/h]")
    name, val = ("speed", speed) if speed is not None else ("speed_kmh", speed_kmh)
    if isinstance(val, bool) or not isinstance(val, (int, float, np.floating, np.integer)) or not math.isfinite(val) or val <= 0:
        raise ModelInputError(name, val, "must be a finite number > 0")
    return float(val) if speed is not None else float(val) / 3.6


def check_frequencies(f, system: System) -> np.ndarray:
    """Validate a frequency grid [Hz]: 1-D, finite, > 0, strictly increasing, within the model's range.

    Parameters
    ----------
    f : array_like, shape (nf,)
        Frequencies [Hz].
    system : System
        Its track sets the upper limit, :func:`~freqsolver.periodic.max_frequency`.

    Returns
    -------
    ndarray, shape (nf,), float

    Raises
    ------
    ModelInputError
        For a grid that breaks any of the rules.
    """
    arr = np.asarray(f, dtype=float) if not isinstance(f, str) else None
    if arr is None or arr.ndim != 1 or arr.size < 1:
        raise ModelInputError("f", f, "must be a 1-D array of frequencies in Hz")
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ModelInputError("f", f"{arr.min()}..{arr.max()}", "frequencies must be finite and > 0 Hz")
    if arr.size > 1 and np.any(np.diff(arr) <= 0):
        raise ModelInputError("f", "grid", "frequencies must be strictly increasing")
    fmax = max_frequency(system.track)
    if arr[-1] > fmax:
        raise ModelInputError("f", float(arr[-1]), f"must be <= {fmax:.1f} Hz for this track "
                              "(0.95 x the pinned-pinned frequency of one bay: the Euler-Bernoulli rail ends there)")
    return arr


def wheel_positions(system: System) -> np.ndarray:
    """Track positions [m] of wheels 1..4 (sleeper 0 at x = 0, wheel 1 at ``layout.wheel1_offset``).

    Parameters
    ----------
    system : System

    Returns
    -------
    ndarray, shape (4,)
        ``wheel1_offset - x_j``: the trailing wheels stand at lower x [m].
    """
    return system.wheel_positions()  # the geometry's home is System: the moving frame reads it there too


def _check_spectrum(spec, f, v) -> np.ndarray:
    """``S_r`` on the grid [m^2/Hz], or a clear error when the spectrum is not finite and >= 0."""
    S_r = temporal_psd(spec, f, v)
    if not (np.all(np.isfinite(S_r)) and np.all(S_r >= 0)):
        raise ModelInputError("spectrum", "S(Omega)", "must return finite values >= 0 on the frequency grid")
    return S_r


def check_contact(contact: str, closure: str, contact_stiffness, nw: int):
    """Validate the contact options of :func:`solve`; the per-wheel stiffness [N/m] as an array or None.

    Parameters
    ----------
    contact : {"linear", "equivalent"}
    closure : {"force", "compression"}
    contact_stiffness : array_like, shape (nw,), or None
        [N/m], finite and > 0.
    nw : int
        Number of wheels.

    Returns
    -------
    ndarray, shape (nw,), or None
    """
    if contact not in ("linear", "equivalent"):
        raise ModelInputError("contact", contact, "must be 'linear' or 'equivalent'")
    if closure not in CLOSURES:
        raise ModelInputError("closure", closure, "must be " + " or ".join(repr(c) for c in CLOSURES))
    if contact_stiffness is None:
        return None
    k = np.array(contact_stiffness, dtype=float)
    if k.ndim == 0:
        k = np.full(nw, float(k))
    if k.shape != (nw,) or not (np.all(np.isfinite(k)) and np.all(k > 0)):
        raise ModelInputError("contact_stiffness", np.asarray(contact_stiffness).tolist(),
                              f"{nw} finite stiffnesses > 0 N/m, one per wheel (or one for all)")
    return k


def _equivalent(system: System, evaluate, closure: str, k0, rtol: float, max_iter: int, relaxation: float, nw: int):
    """Fixed point of the equivalent contact stiffness; ``evaluate(k)`` returns (result, sigma_force per wheel)."""
    kh, P0 = system.kh, system.static_wheel_load
    last = {}

    def force_std(k):
        last["k"], (last["res"], sig) = k.copy(), evaluate(k)
        return sig

    info = equivalent_stiffness(force_std, kh, P0, 1.5 * P0 / kh, closure, k0=k0, rtol=rtol, max_iter=max_iter,
                                relaxation=relaxation, nw=nw)
    return dataclasses.replace(last["res"], contact=info)


def solve(system: System, speed_kmh: float | None = None, f=None, *, speed: float | None = None,
          coupling: str = "coupled", spectrum=None, track_cache: "TrackCache | None" = None,
          frame: str = "stationary", n_harmonics="auto", contact: str = "linear", closure: str = "force",
          contact_stiffness=None, contact_rtol: float = 1e-6, contact_max_iter: int = 50,
          contact_relaxation: float = 1.0, engine=None) -> RandomResponse:
    """Random response of the vehicle on the infinite periodic track (pseudo-excitation method).

    Parameters
    ----------
    system : System
        From :func:`freqsolver.load_system`.
    speed_kmh : float, optional
        Vehicle speed [km/h] (or give ``speed`` in m/s; exactly one).
    f : array_like, shape (nf,), optional
        Strictly increasing frequencies [Hz]. Default: 2000 log-spaced, 0.2-100 Hz.
    speed : float, optional
        Vehicle speed [m/s].
    coupling : {"coupled", "independent"}
        ``"coupled"`` (default): one infinite track carries all four wheels;
        ``"independent"``: each wheel on its own track (paper Eq. 8).
    spectrum : callable, optional
        Spatial irregularity PSD ``S_v(Omega)`` [m^2/(rad/m)], ``Omega`` in
        rad/m. Default: the system's ``irregularity``.
    track_cache : TrackCache, optional
        Reuse track responses across solves that share the track and grid.
    frame : {"stationary", "moving"}
        ``"stationary"`` (default, the paper's method): the wheels stand at
        fixed track positions and the irregularity moves under them.
        ``"moving"``: the vehicle travels over the discrete supports
        (:mod:`freqsolver.moving`): convected track waves, sleeper-passing
        harmonics and lines; returns a
        :class:`~freqsolver.moving_result.MovingResponse` (time-averaged spectra).
    n_harmonics : int or "auto"
        Moving frame only: harmonics ``-N..N`` of the sleeper-passing frequency
        kept in the harmonic balance; ``"auto"`` chooses the smallest N whose
        spectra change by less than 1e-3 when N grows by one.
    contact : {"linear", "equivalent"}
        ``"linear"`` (default, the paper's model): the tangent stiffness ``kh``
        at every wheel (or ``contact_stiffness``). ``"equivalent"``: the
        statistically linearised Hertz contact with separation
        (:mod:`freqsolver.contact`, docs/contact.md), a stiffness ``k_eq`` per
        wheel iterated with the response to a fixed point; ``res.contact``
        reports it.
    closure : {"force", "compression"}
        ``contact="equivalent"``: Gaussian force (default, provisional until the
        Hertz twin has measured both) or Gaussian compression.
    contact_stiffness : float or array_like, shape (4,), optional
        Contact stiffness per wheel [N/m]: used as it is with ``contact="linear"``,
        the start of the iteration with ``"equivalent"``. Default ``kh``.
    contact_rtol : float
        ``"equivalent"``: relative tolerance on ``k_eq`` (default 1e-6).
    contact_max_iter : int
        ``"equivalent"``: largest number of updates (default 50).
    contact_relaxation : float
        ``"equivalent"``: under-relaxation factor in (0, 1] (default 1, none).
    engine : {None, "numpy", "compiled"}
        Stationary frame: the per-frequency track chain and PEM by numpy (the reference) or by the
        numba-compiled loops of :mod:`freqsolver.compiled` (equal to round-off, ~1e-12 of a channel's
        peak; ~2x faster per solve, but loading them costs a process ~0.3 s, so they pay in sweeps).
        Default None: numpy, unless the environment variable ``RAILVIB_NUMBA=1`` (``=0`` forces numpy
        even for ``"compiled"``).

    Returns
    -------
    RandomResponse
        (:class:`~freqsolver.moving_result.MovingResponse` for ``frame="moving"``.)
        ``res.contact`` is a :class:`~freqsolver.contact.ContactInfo`.

    Raises
    ------
    ModelInputError
        For a bad speed, frequency grid, coupling or contact option; ``contact``
        when the equivalent stiffness does not converge or the closure has no
        solution connected to the linear contact.
    """
    auto_tune()  # glibc: keep the large temporaries in the heap (2x faster; freqsolver.allocator)
    v = check_speed(speed, speed_kmh)
    f = check_frequencies(default_frequencies() if f is None else f, system)
    if coupling not in ("coupled", "independent"):
        raise ModelInputError("coupling", coupling, "must be 'coupled' or 'independent'")
    if frame not in ("stationary", "moving"):
        raise ModelInputError("frame", frame, "must be 'stationary' or 'moving'")
    _check_engine(engine)  # here too: the moving frame never asks for the chain
    nw = len(system.vehicle.wheel_x)
    k_given = check_contact(contact, closure, contact_stiffness, nw)
    if frame == "moving":
        from .moving import solve_moving

        if spectrum is not None:
            _check_spectrum(spectrum, f, v)
        if contact == "linear":
            res = solve_moving(system, v, f, coupling=coupling, spectrum=spectrum, n_harmonics=n_harmonics,
                               track_cache=track_cache, contact_stiffness=k_given)
            return dataclasses.replace(res, contact=_linear_info(system, k_given, nw))
        cache = track_cache if track_cache is not None else TrackCache()  # receptances once, not per iteration
        first = solve_moving(system, v, f, coupling=coupling, spectrum=spectrum, n_harmonics=n_harmonics,
                             track_cache=cache, contact_stiffness=k_given)

        pending = [first]  # the iteration's first evaluation is at the start stiffness: that is `first`

        def evaluate_moving(k):  # N is kept from the first solve: the iteration only changes the contact
            res = pending.pop() if pending else solve_moving(
                system, v, f, coupling=coupling, spectrum=spectrum, n_harmonics=first.n_harmonics,
                track_cache=cache, contact_stiffness=k)
            return res, np.array([res.rms(f"contact{j + 1}.force") for j in range(nw)])

        return _equivalent(system, evaluate_moving, closure, k_given, contact_rtol, contact_max_iter,
                           contact_relaxation, nw)
    spec = spectrum if spectrum is not None else spectrum_from_params(system.irregularity)
    S_r = _check_spectrum(spec, f, v)
    omega = 2 * np.pi * f
    veh = vehicle_model(system.vehicle)
    X = wheel_positions(system)
    if track_cache is not None:
        tr = track_cache.response(system.track, omega, X, coupling, engine=engine)
    else:
        tr = track_response(system.track, omega, X, coupling, engine=engine)
    x = np.asarray(veh.wheel_x)
    r = np.exp(-1j * omega[None, :] * x[:, None] / v)  # (nw, nf)
    compiled = _compiled(engine)
    if compiled is not None:
        def pem(C_c):
            return compiled.pem_solve_compiled(veh, omega, C_c, r)
    else:
        pattern = (veh.K != 0) | (veh.C != 0) | (veh.M != 0)  # structural zeros of the vehicle's dynamic stiffness
        D_v = veh.dynamic_stiffness(omega)

        def pem(C_c):
            q, fc = pem_solve(D_v, veh.wheel_dofs, C_c, r[:, None, :], pattern=pattern)
            return q[:, 0], fc[:, 0]

    def evaluate(k):
        """The response for contact stiffnesses ``k`` [N/m] (None: ``kh``); the track response is reused."""
        if k is None:
            C_c = tr.R + np.eye(nw)[:, :, None] / system.kh
        else:
            C_c = tr.R + np.eye(nw)[:, :, None] / np.asarray(k, float)[:, None, None]
        q, fc = pem(C_c)
        rail = -np.einsum("jkf,kf->jf", tr.R, fc)
        w_seat = -np.einsum("jkf,kf->jf", tr.R_sleeper_node, fc)
        H = np.concatenate([q, rail, tr.t_sleeper * w_seat, tr.t_ballast * w_seat, r, fc], axis=0)
        return RandomResponse(f=f, speed=v, coupling=coupling, system=system, S_r=S_r, H=H,
                              track_offsets=tr.bay_offsets, contact=_linear_info(system, k, nw)), fc

    if contact == "linear":
        return evaluate(k_given)[0]

    def evaluate_sigma(k):  # sigma_F over the solved grid, as res.rms("contactN.force")
        res, fc = evaluate(k)
        return res, np.sqrt(np.trapezoid(np.abs(fc) ** 2 * S_r, f, axis=-1))

    return _equivalent(system, evaluate_sigma, closure, k_given, contact_rtol, contact_max_iter,
                       contact_relaxation, nw)


def _linear_info(system: System, k, nw: int) -> ContactInfo:
    """The :class:`~freqsolver.contact.ContactInfo` of a linear solve (``k`` None: ``kh``)."""
    kh, P0 = system.kh, system.static_wheel_load
    kk = (kh,) * nw if k is None else tuple(float(x) for x in k)
    return ContactInfo("linear", None, float(kh), kk, float(P0), 1.5 * P0 / kh)
