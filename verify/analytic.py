"""The analytic side of a log: the system it was made with, the twin's rail for the solvers, the spectra.

One home for what the orchestrator (:mod:`verify.pipeline`) and the modules below it (indices,
recording, testing, the audit) need, so that none of them reaches up into the pipeline.
"""

from __future__ import annotations

import numpy as np

from freqsolver import solve
from freqsolver.errors import ModelInputError
from freqsolver.params import System

__all__ = ["DEFAULT_NE", "fe_system", "analytic_spectra", "system_from_log"]

#: Hermite elements per bay of the time model's rail (``timesim``'s default) that the analytic side uses.
DEFAULT_NE = 2


def analytic_spectra(system_fe: System, speed: float, f_max: float, coupling: str = "coupled"):
    """The stationary solution of ``system_fe`` on the pipeline's display grid (4000 log-spaced points
    from 0.2 Hz to ``f_max``).

    Parameters
    ----------
    system_fe : System
        The system on the twin's rail (:func:`fe_system`).
    speed : float
        [m/s].
    f_max : float
        Highest frequency [Hz].
    coupling : {"coupled", "independent"}

    Returns
    -------
    freqsolver.result.RandomResponse
    """
    f = np.geomspace(0.2, f_max, 4000)
    return solve(system_fe, speed=speed, f=f, coupling=coupling)


def fe_system(system: System, ne: int) -> System:
    """The analytic side of the twin's rail: Hermite (Euler-Bernoulli) elements as the twin's, or the exact
    Timoshenko span for a Timoshenko twin (its elements are exact statically, with the interior-load
    compliance under the wheels; 2 per bay differ from the exact span by 1.2e-4 at 100 Hz, docs/timoshenko.md).

    Parameters
    ----------
    system : System
    ne : int
        Hermite elements per bay of the twin's Euler-Bernoulli rail.

    Returns
    -------
    System
    """
    if system.track.rail_model == "timoshenko":
        return system
    return system.with_overrides({"track.rail_model": "fe", "track.fe_elements_per_bay": ne})


def system_from_log(log) -> System:
    """The system a log was made with, from its ``system_toml`` metadata.

    Parameters
    ----------
    log : SignalLog

    Returns
    -------
    System

    Raises
    ------
    ModelInputError
        The log carries no system, or one that does not parse or validate.
    """
    text = (getattr(log, "metadata", None) or {}).get("system_toml")
    if not text:  # e.g. a damaged or foreign log: say so, not KeyError
        raise ModelInputError("system_toml", f"{getattr(log, 'path', 'the log')}: no system in the metadata",
                              "a log of `timesim run` (or give --system and --speed-kmh)")
    return System.from_toml(text, source=f"{getattr(log, 'path', 'the log')} (metadata)")
