"""Orchestration of a time-domain run: synthesis -> Exudyn -> MCAP, streamed block by block.

A run simulates ``ramp + settle + duration`` seconds. The irregularity is
faded in over ``ramp`` seconds with a raised cosine (a step of ``kh r(0)``
would be an MN-level impact), the response settles for ``settle`` seconds,
and only the following ``duration`` seconds are logged: the start-up
transient never reaches the log (the ``run`` metadata records where logging
starts). Every block of integration steps is converted to channels,
decimated to ``fs`` and written to the MCAP file at once, so memory does not
grow with the duration.
"""

from __future__ import annotations

import errno
import math
import numbers
import platform
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from freqsolver.errors import ModelInputError
from freqsolver.interrupt import Interrupted
from freqsolver.io import part_path
from freqsolver.params import System
from freqsolver.progress import ProgressLine
from freqsolver.spectra import spectrum_from_params

from . import irregularity as irr
from .exudyn_model import IntegratorSettings, exudyn_version
from .mcaplog import SignalLogWriter

__all__ = ["RunConfig", "RunSummary", "run", "check_run", "run_system", "default_dt", "identity_metadata"]

MAX_DT = 2.5e-4  # [s] largest default step: ~40 steps per period at 100 Hz, see docs


def default_dt(fs: float) -> float:
    """Default integration step for a log rate.

    Parameters
    ----------
    fs : float
        Log sample rate [Hz].

    Returns
    -------
    float
        ``1/(k fs)`` [s] with the smallest whole k that gives ``dt <= 2.5e-4 s``.
    """
    k = max(1, math.ceil(1.0 / (fs * MAX_DT) - 1e-9))
    return 1.0 / (k * fs)


@dataclass(frozen=True)
class RunConfig:
    """Settings of a run (SI; km/h only at the CLI).

    Attributes
    ----------
    mode : {"fixed", "moving"}
        ``fixed``: the vehicle stands, the irregularity moves under it (the
        frequency solver's assumption). ``moving``: the vehicle travels on a ring track.
    speed : float
        Vehicle speed [m/s].
    duration : float
        Logged duration [s].
    fs : float
        Log sample rate [Hz]; ``1/fs`` must be a whole number of ns and a
        whole number of integration steps.
    dt : float or None
        Integration step [s]; None: :func:`default_dt`.
    seed : int
        Seed of the irregularity synthesis.
    method : {"random_phase", "gaussian"}
        Synthesis method (:mod:`timesim.irregularity`).
    f_band : (float, float)
        Frequency band of interest [Hz]; the synthesised spatial band is this
        band at the run's speed, widened by ``band_margin``.
    band_margin : float
        Widening factor of the synthesised band (>= 1).
    ramp, settle : float
        Fade-in and settling time before logging [s].
    ne : int or None
        Hermite elements per bay of the twin's rail. None: the system's ``track.fe_elements_per_bay``; a
        number (default 2, what ``verify`` compares at) overrides that system value for the run, and the
        log's system TOML then carries it (:func:`run_system`): one value, not two.
    margin_bays : int
        Free track beyond the outer wheels (``fixed``).
    ring_bays : int
        Ring length in bays (``moving``).
    preview_decimation : int or None
        Foxglove preview: one message per this many logged samples (None: none).
    block : int
        Integration steps per streamed block.
    contact : {"linear", "hertz"}
        Wheel-rail contact law: the linear spring kh (the paper's model) or
        Hertz with separation (:class:`timesim.model.ContactSetup`).
    """

    mode: str = "fixed"
    speed: float = 250.0 / 3.6
    duration: float = 60.0
    fs: float = 2000.0
    dt: float | None = None
    seed: int = 1
    method: str = "random_phase"
    f_band: tuple = (0.5, 100.0)
    band_margin: float = 1.5
    ramp: float = 1.0
    settle: float = 2.0
    ne: int | None = 2
    margin_bays: int = 15
    ring_bays: int = 60
    preview_decimation: int | None = 20
    block: int = 1000
    contact: str = "linear"

    def resolved_dt(self) -> float:
        """The integration step [s] actually used."""
        return default_dt(self.fs) if self.dt is None else float(self.dt)

    def validate(self) -> None:
        """Raise :class:`ModelInputError` for inconsistent settings."""
        if self.mode not in ("fixed", "moving"):
            raise ModelInputError("mode", self.mode, "must be 'fixed' or 'moving'")
        for name in ("speed", "duration", "fs"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val > 0):
                raise ModelInputError(name, val, "must be a finite number > 0")
        for name in ("ramp", "settle"):
            val = getattr(self, name)
            if not (isinstance(val, (int, float)) and math.isfinite(val) and val >= 0):
                raise ModelInputError(name, val, "must be a finite number >= 0 (s)")
        dt = self.resolved_dt()
        if not (dt > 0 and math.isfinite(dt)):
            raise ModelInputError("dt", self.dt, "must be a finite number > 0 (s)")
        dt_log_ns = 1e9 / self.fs
        if abs(dt_log_ns - round(dt_log_ns)) > 1e-6:
            raise ModelInputError("fs", self.fs, "1/fs must be a whole number of nanoseconds (e.g. 1000, 2000, 2500, 5000 Hz)")
        ratio = 1.0 / (self.fs * dt)
        if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
            raise ModelInputError("dt", dt, f"1/(fs dt) must be a whole number >= 1 (fs = {self.fs} Hz); "
                                            f"e.g. dt = {default_dt(self.fs):.6g} s")
        dt_ns = dt * 1e9
        if abs(dt_ns - round(dt_ns)) > 1e-6:
            raise ModelInputError("dt", dt, "must be a whole number of nanoseconds")
        f1, f2 = self.f_band
        if not (0 < f1 < f2):
            raise ModelInputError("f_band", self.f_band, "need 0 < f1 < f2 (Hz)")
        if f2 * self.band_margin > 0.5 * self.fs:
            raise ModelInputError("fs", self.fs, f"must exceed 2 x f2 x band_margin = {2 * f2 * self.band_margin:g} Hz")
        if self.method not in ("random_phase", "gaussian"):
            raise ModelInputError("method", self.method, "must be 'random_phase' or 'gaussian'")
        if self.contact not in ("linear", "hertz"):
            raise ModelInputError("contact", self.contact, "must be 'linear' or 'hertz'")
        if self.ne is not None and not (isinstance(self.ne, numbers.Integral) and not isinstance(self.ne, bool) and self.ne >= 1):
            raise ModelInputError("ne", self.ne, "must be a whole number >= 1 (Hermite elements per bay) or None "
                                                 "(the system's track.fe_elements_per_bay)")


@dataclass(frozen=True)
class RunSummary:
    """What a run did.

    Attributes
    ----------
    path : Path
        The MCAP file.
    config : RunConfig
    n_dof : int
        Coordinates of the time model.
    simulated : float
        Simulated time including ramp and settling [s].
    wall : float
        Wall time of the integration [s].
    samples : int
        Logged samples per channel.
    timings : dict
        Wall seconds per stage (build, synthesis, integrate, log).
    """

    path: Path
    config: RunConfig
    n_dof: int
    simulated: float
    wall: float
    samples: int
    timings: dict = field(default_factory=dict)

    @property
    def seconds_per_simulated_second(self) -> float:
        """Wall seconds per simulated second of the integration."""
        return self.wall / self.simulated


class _Progress(ProgressLine):
    """A one-line progress bar on stderr: simulated time, speed, ETA."""

    def __init__(self, total: float, label: str, stream=None, enabled: bool = True):
        super().__init__(label, enabled, stream)
        self.total, self.t_sim = total, 0.0

    def _status(self, wall: float) -> tuple[float, str]:
        frac = min(1.0, self.t_sim / self.total) if self.total else 1.0
        rate = self.t_sim / wall if wall > 0 else 0.0
        # no ETA before 5 % or 5 s: the first ticks include the model's assembly and the solver's start
        eta = (self.total - self.t_sim) / rate if rate > 0 and (frac >= 0.05 or wall >= 5.0) else None
        eta_s = f"{eta:5.0f} s" if eta is not None else "   -- s"
        return frac, f"t = {self.t_sim:7.2f}/{self.total:.2f} s  {rate:5.2f} sim-s/s  ETA {eta_s} "

    def update(self, t_sim: float, force: bool = False) -> None:
        self.t_sim = t_sim
        self.redraw(force)

    def close(self, t_sim: float) -> None:
        self.t_sim = t_sim
        self.finish()


def _versions() -> dict[str, str]:
    import mcap

    from freqsolver import __version__ as fs_version

    return {"version_railvib": fs_version, "version_exudyn": exudyn_version(),
            "version_numpy": np.__version__, "version_mcap": getattr(mcap, "__version__", "unknown"),
            "version_python": platform.python_version()}


def _ramp(t: np.ndarray, T: float):
    """Raised-cosine fade-in w(t) and its first two derivatives."""
    if T <= 0:
        one = np.ones_like(t)
        return one, 0 * t, 0 * t
    s = np.clip(t / T, 0.0, 1.0)
    inside = (t > 0) & (t < T)
    w = 0.5 - 0.5 * np.cos(np.pi * s)
    w1 = np.where(inside, 0.5 * np.pi / T * np.sin(np.pi * s), 0.0)
    w2 = np.where(inside, 0.5 * (np.pi / T) ** 2 * np.cos(np.pi * s), 0.0)
    return w, w1, w2


def identity_metadata(system: System, config: RunConfig) -> dict[str, str]:
    """The run-metadata entries that decide a log's content: same values, same version, same platform ->
    the same samples bit for bit (what ``verify run --resume`` compares before reusing a log).

    Parameters
    ----------
    system : System
    config : RunConfig

    Returns
    -------
    dict of str to str
        ``system_toml`` (of :func:`run_system`), ``mode``, ``config`` (the whole :class:`RunConfig`), the versions and ``format``.
    """
    from .mcaplog import FORMAT

    system = run_system(system, config)  # the system the run simulates (config.ne in its TOML)
    return {"system_toml": system.to_toml(), "mode": config.mode, "config": repr(asdict(config)),
            **_versions(), "format": FORMAT}


def run_system(system: System, config: RunConfig) -> System:
    """The system a run simulates: ``system`` with ``track.fe_elements_per_bay`` set to ``config.ne`` when
    that is given (the twin's rail takes its elements per bay from the system, so that a log's system TOML
    and its ``elements_per_bay`` are one value).

    Parameters
    ----------
    system : System
    config : RunConfig

    Returns
    -------
    System
        ``system`` itself when ``config.ne`` is None or already the system's value.
    """
    if config.ne is None or int(config.ne) == system.track.fe_elements:
        return system
    return system.with_overrides({"track.fe_elements_per_bay": int(config.ne)})


def check_run(system: System, config: RunConfig) -> None:
    """Every check of a run's settings against its system that needs no model: so that ``verify run`` can
    refuse its second mode before the first has run.

    Parameters
    ----------
    system : System
    config : RunConfig

    Raises
    ------
    ModelInputError
        Inconsistent settings (:meth:`RunConfig.validate`), a moving run at or beyond 0.6 of the track's
        critical speed.
    """
    config.validate()
    if config.mode == "moving":
        from freqsolver.moving import check_moving_speed

        # beyond this the twin's implicit integration diverges near the critical speed (exudyn.SolverError seen at
        # 5000 km/h); the same limit as the moving frame it is validated against
        check_moving_speed(system.track, config.speed, field="speed_kmh")
    if system.track.rail_model == "timoshenko" and config.contact != "linear":
        # the Timoshenko twins carry the element's interior-load compliance in series with the linear spring
        # (timesim.assembly.interior_compliance, a third of 1/kh); with Hertz that series is implicit per
        # residual and is not built
        raise ModelInputError("contact", config.contact,
                              "linear with track.rail_model = timoshenko (Hertz contact runs on the "
                              "Euler-Bernoulli rail: rail_model exact or fe)")


def run(system: System, config: RunConfig, out: str | Path, *, progress: bool = True) -> RunSummary:
    """Simulate and log one run.

    Parameters
    ----------
    system : System
        Parameters (the same files as the frequency solver).
    config : RunConfig
    out : str or Path
        MCAP file to write (``<out>.part`` while running).
    progress : bool
        Show a progress bar on stderr.

    Returns
    -------
    RunSummary
    """
    check_run(system, config)
    system = run_system(system, config)
    from .sizing import check_run_size

    if Path(out).is_dir() or part_path(out).is_dir():  # found before the run, not after it
        bad = out if Path(out).is_dir() else part_path(out)
        raise IsADirectoryError(errno.EISDIR, "is a folder; the log file (.mcap) goes here", str(bad))
    check_run_size(system, config, out_dir=Path(out).parent, analyse=False)  # before any allocation
    if config.mode == "moving":
        from .moving import MovingModel as Model
    else:
        from .model import FixedModel as Model
    timings: dict[str, float] = {}
    t_start = time.perf_counter()
    dt = config.resolved_dt()
    dt_ns = int(round(dt * 1e9))
    k_dec = int(round(1.0 / (config.fs * dt)))
    from .model import newton_settings

    integ = IntegratorSettings(dt=dt, **newton_settings(config.contact))
    kw = {"contact": config.contact}  # elements per bay: the system's (run_system)
    kw.update({"margin_bays": config.margin_bays} if config.mode == "fixed"
              else {"ring_bays": config.ring_bays, "speed": config.speed})
    model = Model(system, integ, **kw)
    timings["build"] = time.perf_counter() - t_start

    v = float(config.speed)
    lead = config.ramp + config.settle
    k_log0 = int(math.ceil(lead / dt - 1e-9))  # first logged step
    n_log = int(round(config.duration * config.fs))
    n_steps = k_log0 + (n_log - 1) * k_dec
    T_sim = n_steps * dt
    t1 = time.perf_counter()
    spectrum = spectrum_from_params(system.irregularity)
    xw = np.asarray(system.vehicle.wheel_x)
    profile = irr.profile_for_run(spectrum, v, T_sim + config.block * dt, dt, tuple(config.f_band), x_wheels=xw,
                                  seed=int(config.seed), method=config.method, margin=config.band_margin)
    timings["synthesis"] = time.perf_counter() - t1
    bar = _Progress(T_sim, f"timesim {config.mode}", enabled=progress)

    def inputs(k0, k1):
        bar.update(k0 * dt)  # fetched block-wise ahead of the integration: a cheap progress tick
        t = np.arange(k0, k1) * dt
        r0, r1, r2 = (irr.wheel_inputs(profile, v, xw, t, order=o) for o in (0, 1, 2))
        w, w1, w2 = _ramp(t, config.ramp)
        return w * r0, w * r1 + w1 * r0, w * r2 + 2 * w1 * r1 + w2 * r0

    channels = model.channels
    meta = {
        "system_toml": system.to_toml(), "system_source": str(system.source), "mode": config.mode,
        "speed_mps": repr(v), "speed_kmh": repr(v * 3.6), "seed": str(config.seed), "synthesis": config.method,
        "dt_s": repr(dt), "fs_hz": repr(float(config.fs)), "f_band_hz": f"{config.f_band[0]!r},{config.f_band[1]!r}",
        "synthesis_band_rad_per_m": f"{profile.band[0]!r},{profile.band[1]!r}",
        "synthesis_lines": str(int(profile.k.size)), "line_spacing_hz": repr(v / profile.period),
        "ramp_s": repr(float(config.ramp)), "settle_s": repr(float(config.settle)),
        "logged_from_s": repr(k_log0 * dt), "duration_s": repr(float(config.duration)),
        "integrator": f"{integ.scheme} rho_inf={integ.spectral_radius}", "n_dof": str(model.track.n),
        "elements_per_bay": str(model.track.ne), "track_bays": str(model.track.n_bays),
        "decimation": f"every {k_dec}th step" + (", FIR anti-alias" if getattr(model, "antialias", False) else ""),
    }
    meta.update({k: v for k, v in identity_metadata(system, config).items() if k != "format"})
    meta.update(model.contact_setup.metadata())
    out = Path(out)
    t_log = [0.0]
    written = [0]
    log = SignalLogWriter(out, channels, meta, preview_decimation=config.preview_decimation)
    try:
        def on_block(ks, values):
            tl = time.perf_counter()
            log.write_blocks(int(ks[0]) * dt_ns, k_dec * dt_ns, {c: values[c] for c in channels})
            written[0] += len(ks)
            t_log[0] += time.perf_counter() - tl
            bar.update(int(ks[-1]) * dt)

        t2 = time.perf_counter()
        model.simulate(n_steps, inputs, on_block, block=config.block, record_from=k_log0, record_every=k_dec)
        wall = time.perf_counter() - t2
        bar.close(T_sim)
    except BaseException as exc:
        part = log.abort()  # the .part file stays, recoverable with `timesim recover`
        if isinstance(exc, Interrupted):
            exc.keep(f"{part} ({written[0] / config.fs:.1f} s of log; `timesim recover {part}` makes it a "
                     f"readable log)")
        raise
    log.close({"samples_per_channel": str(written[0]), "wall_integration_s": repr(wall)})
    timings["integrate+log"] = wall
    timings["log"] = t_log[0]
    timings["total"] = time.perf_counter() - t_start
    return RunSummary(path=out, config=config, n_dof=model.track.n, simulated=T_sim, wall=wall,
                      samples=written[0], timings=timings)
