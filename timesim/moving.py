"""The time-domain twin in ``moving`` mode: the vehicle travels at speed v on a ring track.

The contact points move along the rail and read it through the deflection shape
functions of the element under each wheel (Hermite, or the Timoshenko
element's for ``track.rail_model = "timoshenko"``: :func:`timesim.assembly.shape_rows`); the irregularity is read at each
wheel's travelled distance, ``r_j(t) = r(v t - x_j)`` — the same input as in
``fixed`` mode for the same seed, so the two modes differ only by what the
stationary assumption leaves out (the moving load and the passing sleepers).

Logged channels: vehicle (disp, vel, acc), contact forces, the rail under
each wheel (deflection at the moving contact point and its total time
derivatives, which include the convective terms ``v w_x`` and
``2 v w_xt + v^2 w_xx``) and the irregularity inputs. Sleeper and ballast
channels are not defined under a moving wheel and are not logged.

The step samples go through a linear-phase FIR low-pass (pass band to 0.4 fs,
stop band from 0.5 fs, 80 dB) before decimation to the log rate: the sleeper
passing frequency v/l and its harmonics would otherwise fold into the low
bands. Its group delay is an integer number of steps and is removed from the
time stamps.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
import scipy.signal as sg
import scipy.sparse.linalg as spla

from freqsolver.channels import MOVING_CHANNELS
from freqsolver.params import System
from freqsolver.vehicle import DOF_NAMES

from .assembly import TrackModel, _local, assemble, fixed_contact, interior_compliance, shape_rows
from .exudyn_model import IntegratorSettings, MovingContactTwin
from .model import ContactSetup, stacked_inputs

__all__ = ["MovingModel", "MOVING_CHANNELS", "antialias_filter"]

NW = 4


def antialias_filter(decimation: int, numtaps: int | None = None) -> np.ndarray:
    """FIR taps for decimation by ``decimation``.

    Pass band to 0.4 of the output rate, stop band from its Nyquist (0.5),
    Kaiser window for 80 dB (``scipy.signal.kaiserord``); odd length, so the
    group delay ``(len - 1) / 2`` is a whole number of steps.

    Parameters
    ----------
    decimation : int
        Integration steps per logged sample, >= 1 (1: no filter).
    numtaps : int, optional
        Odd length instead of the Kaiser estimate (the differentiators: two taps shorter).

    Returns
    -------
    ndarray, shape (ntaps,)
    """
    if decimation == 1:
        return np.array([1.0])
    width = 0.1 / decimation  # transition band [cycles per step]
    n, beta = sg.kaiserord(80.0, width / 0.5)  # width relative to the step-rate Nyquist
    numtaps = (n | 1) if numtaps is None else int(numtaps)
    return sg.firwin(numtaps, 0.45 / decimation, window=("kaiser", beta), fs=1.0)


class MovingModel:
    """Vehicle travelling on a ring track.

    Parameters
    ----------
    system : System
    integrator : IntegratorSettings
    ne : int, optional
        Rail elements per bay (Hermite, or Timoshenko for ``track.rail_model = "timoshenko"``).
    ring_bays : int
        Ring length in bays.
    speed : float
        Vehicle speed [m/s].
    contact : {"linear", "hertz"}
        Contact law (:class:`timesim.model.ContactSetup`); the compression is
        measured from the static state with the wheels at their t = 0 positions.
    """

    antialias = True

    def __init__(self, system: System, integrator: IntegratorSettings, *, ne: int | None = None,
                 ring_bays: int = 100, speed: float | None = None, contact: str = "linear"):
        self.system = system
        self.contact_setup = ContactSetup.of(system, contact)
        self.integrator = integrator
        self.track: TrackModel = assemble(system, ne=ne, ring_bays=ring_bays)
        m = self.track
        self.speed = float(speed) if speed is not None else 0.0
        X0 = m.wheel_X.copy()
        # static equilibrium with the contact springs at the initial positions
        # (Timoshenko elements: each spring in series with its element's interior-load compliance c_j, as
        # the twin's contact carries it; the rail deflection and the compression are the true ones, less c_j f)
        Kc, _, G = fixed_contact(m, series=True)
        self.q_static = spla.spsolve((m.K + Kc).tocsc(), m.gravity)
        c0 = interior_compliance(m, _local(m, X0))
        x_geo = G @ self.q_static - self.q_static[6:10]
        self.contact_preload = m.kh * x_geo / (1.0 + m.kh * c0)
        self._w_static = G @ self.q_static - c0 * self.contact_preload  # static rail deflection at t = 0 [m]
        self._x_static = x_geo - c0 * self.contact_preload  # static compression coordinate at t = 0 [m]
        self._X0 = X0

    @property
    def channels(self) -> tuple[str, ...]:
        """Channels logged in moving mode."""
        return MOVING_CHANNELS

    def contact(self, t: float):
        """Rail coordinates and shape-function weights under every wheel at time ``t`` [s].

        One row of :meth:`contact_steps`.

        Parameters
        ----------
        t : float
            Time [s]; wheel j is at ``X_j(0) + v t`` on the ring.

        Returns
        -------
        dofs : ndarray of int, shape (4, 4)
            Rail coordinates (into q) of the element under each wheel.
        g, g1, g2 : ndarray, shape (4, 4)
            Shape-function weights of deflection, slope [1/m] and curvature [1/m^2].
        c : ndarray, shape (4,)
            Timoshenko elements only (a fifth item): the interior-load compliance under each wheel
            [m/N] (:func:`timesim.assembly.interior_compliance`).
        """
        return tuple(a[0] for a in self.contact_steps(np.array([float(t)])))

    def contact_steps(self, t: np.ndarray):
        """Rail coordinates and shape-function weights under every wheel at the times ``t`` [s].

        Wheel j is at ``X_j(0) + v t`` on the ring. The twin asks for a whole block of steps at once
        (``t_k = k dt``, the times Exudyn's step functions are given, bit for bit): per step in Python
        this geometry and the contact matrices built from it cost ~25 % of a moving step (cProfile,
        benchmarks/PROFILE_twin.md). Every value is the same elementwise arithmetic as one step's.

        Parameters
        ----------
        t : ndarray, shape (nb,)
            Times [s].

        Returns
        -------
        dofs : ndarray of int, shape (nb, 4, 4)
            Rail coordinates (into q) of the element under each wheel (step, wheel, w1 theta1 w2 theta2).
        g, g1, g2 : ndarray, shape (nb, 4, 4)
            Shape-function weights of deflection [-, m], slope [1/m, -] and curvature [1/m^2, 1/m].
        c : ndarray, shape (nb, 4)
            Timoshenko elements only (a fifth item): the interior-load compliance under each wheel [m/N].
        """
        m = self.track
        h, ne_tot, nn, r0 = m.h, m.n_bays * m.ne, m.n_nodes, m.slices["rail"].start
        t = np.asarray(t, dtype=float)
        s = ((self._X0[None, :] + self.speed * t[:, None] - m.x_first) / h) % ne_tot
        e = np.floor(s + 1e-12).astype(np.int64) % ne_tot
        x = np.minimum(np.maximum(s - e, 0.0), 1.0)
        d0 = r0 + 2 * e
        d1 = r0 + 2 * ((e + 1) % nn)
        dofs = np.stack([d0, d0 + 1, d1, d1 + 1], axis=-1)
        if m.shear_phi is not None:
            rows = shape_rows(m, x.ravel())  # each (4, nb * 4)
            g, g1, g2 = (np.ascontiguousarray(r.T.reshape(x.shape + (4,))) for r in rows)
            # the element's own deflection under a load inside it, in series with the contact spring
            return dofs, g, g1, g2, interior_compliance(m, x.ravel()).reshape(x.shape)
        x2 = x * x
        x3 = x2 * x
        g = np.stack([1 - 3 * x2 + 2 * x3, h * (x - 2 * x2 + x3), 3 * x2 - 2 * x3, h * (x3 - x2)], axis=-1)
        g1 = np.stack([(-6 * x + 6 * x2) / h, 1 - 4 * x + 3 * x2, (6 * x - 6 * x2) / h, 3 * x2 - 2 * x], axis=-1)
        g2 = np.stack([(-6 + 12 * x) / (h * h), (-4 + 6 * x) / h, (6 - 12 * x) / (h * h), (-2 + 6 * x) / h], axis=-1)
        return dofs, g, g1, g2

    def simulate(self, n_steps: int, inputs: Callable, on_block: Callable, *, block: int = 1000,
                 record_from: int = 1, record_every: int = 1) -> None:
        """Integrate and stream channel blocks.

        Parameters
        ----------
        n_steps : int
            Steps of ``integrator.dt`` (``delay`` more are integrated to flush the filter).
        inputs : callable
            ``inputs(k0, k1) -> (r, rt, rtt)``, each (4, k1 - k0), at ``t_k = k dt``.
        on_block : callable
            ``on_block(ks, channels)`` with the logged step indices and channel values.
        block : int
            Samples per block.
        record_from, record_every : int
            Log steps ``record_from + i * record_every``.

        Notes
        -----
        Every step from ``record_from - delay`` is recorded, low-pass filtered
        and decimated by ``record_every``; the blocks passed to ``on_block``
        carry the logged step indices (delay removed).
        """
        m = self.track
        taps = antialias_filter(record_every)
        delay = (taps.size - 1) // 2
        start = max(1, record_from - delay)
        zi: dict[str, np.ndarray] = {}
        zi1 = sg.lfilter_zi(taps, 1.0) if taps.size > 1 else None  # one solve, not one per channel

        def filt(name, x, b=taps, z1=zi1):
            if b.size == 1:
                return x
            if name not in zi:
                zi[name] = z1 * x[0]
            y, zi[name] = sg.lfilter(b, 1.0, x, zi=zi[name])
            return y

        # Timoshenko elements: the slope w_x = psi + gamma jumps at every node (the shear strain is constant per
        # element), so the inline rows' v w_x and v^2 w_xx miss the kinks of the contact point's deflection as the
        # wheel crosses a node -- measured: rail acc 40 dB above the moving frame at 1 Hz, 3-4 of 20 bands. The
        # moving frame's rail vel/acc are the total time derivatives of that deflection, (i omega)^n W: here they
        # are taken from the deflection itself by FIR differentiators at the step rate, the central difference
        # convolved with the same low-pass two taps shorter (the same delay, zero response to the static
        # deflection; the difference's error (omega dt)^2 / 6 is 0.1 % at 80 Hz and dt = 2e-4 s).
        deriv = None
        if m.shear_phi is not None and taps.size > 1:
            dt = float(self.integrator.dt)
            short = antialias_filter(record_every, numtaps=taps.size - 2)
            d1 = np.convolve(short, [0.5 / dt, 0.0, -0.5 / dt])
            d2 = np.convolve(short, [1 / dt**2, -2 / dt**2, 1 / dt**2])
            deriv = (d1, sg.lfilter_zi(d1, 1.0), d2, sg.lfilter_zi(d2, 1.0))
        derived = {f"rail{j + 1}.{q}" for j in range(NW) for q in ("vel", "acc")}

        def got(ks, qv, qvt, qvtt, rail):
            u = rail["u"]  # rows r, rt, rtt of the steps ks (stacked_inputs)
            ch: dict[str, np.ndarray] = {}
            q0 = self.q_static[:10, None]
            con = self.contact_setup
            delta = con.delta0 + (rail["x"] - self._x_static[:, None])
            force = con.force(delta, rail["f"] - self.contact_preload[:, None])
            for i, nm in enumerate(DOF_NAMES):
                ch[f"{nm}.disp"] = qv[i] - q0[i]
                ch[f"{nm}.vel"] = qvt[i]
                ch[f"{nm}.acc"] = qvtt[i]
            for j in range(NW):
                ch[f"rail{j + 1}.disp"] = rail["w"][j] - self._w_static[j]
                ch[f"rail{j + 1}.vel"] = rail["w_t"][j]
                ch[f"rail{j + 1}.acc"] = rail["w_tt"][j]
                ch[f"contact{j + 1}.force"] = force[j]
                ch[f"contact{j + 1}.compression"] = delta[j]
                ch[f"irregularity{j + 1}.disp"] = u[j]
                ch[f"irregularity{j + 1}.vel"] = u[NW + j]
                ch[f"irregularity{j + 1}.acc"] = u[2 * NW + j]
            # filter at the step rate, then keep the logged steps (delay removed)
            ks_out = ks - delay
            keep = (ks_out >= record_from) & ((ks_out - record_from) % record_every == 0) & (ks_out <= n_steps)
            if deriv is None:
                out = {name: filt(name, x)[keep] for name, x in ch.items()}
            else:  # the rail's vel/acc from the deflection's differentiators, not the inline rows
                d1, z1, d2, z2 = deriv
                out = {name: filt(name, x)[keep] for name, x in ch.items() if name not in derived}
                for j in range(NW):
                    out[f"rail{j + 1}.vel"] = filt(f"rail{j + 1}.vel/d", rail["w"][j], d1, z1)[keep]
                    out[f"rail{j + 1}.acc"] = filt(f"rail{j + 1}.acc/d", rail["w"][j], d2, z2)[keep]
            if np.any(keep):
                on_block(ks_out[keep], out)

        twin = MovingContactTwin(m.M, m.C, m.K, m.gravity, m.slices["rail"].stop - 10, (6, 7, 8, 9), self.contact_steps,
                                 m.kh, self.q_static, self.integrator, speed=self.speed, law=self.contact_setup.exudyn_law())
        # integrate `delay` steps more so the filter's output reaches the last logged step
        twin.run(n_steps + delay, stacked_inputs(inputs), got, block=block, record_from=start, record_every=1)
