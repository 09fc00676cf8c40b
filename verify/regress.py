"""Regression against golden data: ``verify regress``.

The golden file ``data/golden_baseline.npz`` (package data) holds the
baseline PSDs of twelve channels at 250 km/h, both couplings, 400
log-spaced frequencies 0.2-100 Hz, and the resolved parameter TOML they came
from. ``python scripts/make_golden.py`` regenerates it (deliberately, with
the change that caused it).

Tolerance: the solver is deterministic double precision, so a fresh solve
equals the golden data to round-off. A PSD value passes when
``|got - golden| <= RTOL |golden| + FLOOR max(golden of that channel)``:
RTOL = 1e-9 covers reordered floating-point operations (a refactor of the
elimination moved values by up to 2.5e-10 relative, in a geometric-filter
valley 2e-9 below the channel's peak); the floor 1e-12 of the peak keeps
those deep valleys from failing on round-off alone. A difference beyond
means the physics or the parameters changed.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

__all__ = ["RTOL", "FLOOR", "SPEED_KMH", "FREQUENCIES", "COUPLINGS", "CHANNELS", "golden_path",
           "compute_baseline", "compare_to_golden", "RegressionReport"]

RTOL = 1e-9
FLOOR = 1e-12
SPEED_KMH = 250.0
FREQUENCIES = np.geomspace(0.2, 100.0, 400)
COUPLINGS = ("coupled", "independent")
CHANNELS = (
    "carbody.bounce.acc", "carbody.pitch.acc", "bogie1.bounce.acc", "bogie2.pitch.acc",
    "wheelset1.bounce.acc", "wheelset4.bounce.acc", "contact1.force", "contact3.force",
    "rail1.acc", "sleeper1.acc", "ballast1.acc", "rail2.disp",
)
COMMAND = "python scripts/make_golden.py"


def golden_path() -> Path:
    """The packaged golden file, ``data/golden_baseline.npz``."""
    from freqsolver.params import data_path

    return data_path("golden_baseline.npz")


def compute_baseline() -> dict[str, np.ndarray]:
    """Solve the baseline at both couplings: the arrays the golden file stores.

    Returns
    -------
    dict of str to ndarray
        ``f`` [Hz] (400,), ``"<coupling>|<channel>"`` PSDs [unit^2/Hz] (400,),
        ``channels``, ``couplings``, ``speed_kmh``, ``params_toml``, ``command``.
    """
    from freqsolver import load_system, solve

    system = load_system()
    arrays: dict[str, np.ndarray] = {"f": FREQUENCIES, "channels": np.array(CHANNELS), "couplings": np.array(COUPLINGS),
                                     "speed_kmh": np.array(SPEED_KMH), "params_toml": np.array(system.to_toml()),
                                     "command": np.array(COMMAND)}
    for coupling in COUPLINGS:
        res = solve(system, speed_kmh=SPEED_KMH, f=FREQUENCIES, coupling=coupling)
        for ch in CHANNELS:
            arrays[f"{coupling}|{ch}"] = res.psd(ch)
    return arrays


@dataclass(frozen=True)
class RegressionReport:
    """Outcome of a regression check.

    Attributes
    ----------
    passed : bool
    params_diff : str
        Unified diff of the parameter TOML (empty when equal).
    worst : dict
        ``"<coupling>|<channel>"`` -> (max relative difference, frequency [Hz] where it occurs).
    failures : tuple of str
        One readable line per failing channel.
    path : Path
        The golden file used.
    """

    passed: bool
    params_diff: str
    worst: dict = field(default_factory=dict)
    failures: tuple = ()
    path: Path | None = None

    def text(self) -> str:
        """A plain-text summary for the command line."""
        lines = [f"golden data: {self.path}", f"tolerance: |got - golden| <= {RTOL:g} |golden| + {FLOOR:g} max(golden)"]
        for k, (rel, f) in sorted(self.worst.items()):
            lines.append(f"  {k:36s} max rel. diff {rel:9.2e} at {f:8.4g} Hz")
        if self.params_diff:
            lines.append("parameters differ from the golden data:\n" + self.params_diff)
        lines += list(self.failures)
        lines.append("PASS" if self.passed else "FAIL (regenerate with `python scripts/make_golden.py` only if the change is deliberate)")
        return "\n".join(lines)


def compare_to_golden(path: str | Path | None = None, fresh: dict | None = None) -> RegressionReport:
    """Compare a fresh baseline with the golden data.

    Parameters
    ----------
    path : str or Path, optional
        Golden file (default: :func:`golden_path`).
    fresh : dict, optional
        Arrays as from :func:`compute_baseline` (computed if None; tests pass
        perturbed copies to check that the comparison can fail).

    Returns
    -------
    RegressionReport
    """
    p = Path(path) if path is not None else golden_path()
    with np.load(p, allow_pickle=False) as d:
        gold = {k: d[k] for k in d.files}
    fresh = compute_baseline() if fresh is None else fresh
    stored, current = str(gold["params_toml"]), str(fresh["params_toml"])
    diff = "" if stored == current else "".join(difflib.unified_diff(
        stored.splitlines(True), current.splitlines(True), "golden params_toml", "current"))
    worst, failures = {}, []
    if not np.array_equal(gold["f"], fresh["f"]):
        failures.append("frequency grids differ")
    else:
        for coupling in [str(c) for c in gold["couplings"]]:
            for ch in [str(c) for c in gold["channels"]]:
                k = f"{coupling}|{ch}"
                want, got = gold[k], fresh[k]
                err = np.abs(got - want)
                tol = RTOL * np.abs(want) + FLOOR * np.abs(want).max()
                rel = err / np.abs(want)
                i = int(np.argmax(rel))
                worst[k] = (float(rel[i]), float(gold["f"][i]))
                if np.any(err > tol):
                    j = int(np.argmax(err / tol))
                    failures.append(f"  {k}: differs by {rel[j]:.3e} (relative) at {gold['f'][j]:.4g} Hz")
    return RegressionReport(passed=not failures and not diff, params_diff=diff, worst=worst,
                            failures=tuple(failures), path=p)
