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

Time domain (``data/golden_runs.json``)
---------------------------------------
The frequency solver alone is half the harness. :data:`TIME_CASES` are two short
runs of the Exudyn twin with a fixed seed, one ``fixed`` (4 s logged) and one
``moving`` (0.5 s logged), both at 250 km/h, logged at 1 kHz. For each logged
channel the golden summary holds the time-domain RMS of the log, the Welch band
powers of the log in the third-octave bands of the case's range (Hann, 50 %
overlap, the segment length of ``verify run``), and the verdicts of the
comparison: the channel's verdict and every band's pass flag, and the mode's.

What a mode's verdicts are compared against is the *verdict source* of the mode
(:data:`VERDICT_SOURCES`; now :func:`verify.pipeline.compare_logs`: the stationary
frequency-domain spectra for ``fixed``, the moving-frame spectra of
:mod:`freqsolver.moving` for ``moving``). The golden file records the
source's name, so when a mode's source changes (a moving-frame solver for
``moving``) the gate says so and asks for regenerated data, while the logged
band powers and RMS values stay a pure time-domain regression.

Tolerance of the logged figures: a run is bit-identical for the same seed,
version and platform (``tests/timesim/test_determinism.py``), so any tolerance is
for other platforms and library versions: libm ``sin``/``cos`` in the synthesis
(1 ulp at arguments up to ~1e4 rad: ~1e-12 relative per line) and the summation
and pivoting order of BLAS and the sparse solver (a relative perturbation of each
step's solution of order eps times the condition number of the step matrix). The
twin is a stable linear system, so such perturbations do not grow with the run.
Measured by :func:`roundoff_sensitivity` on the fixed case
(``python scripts/make_golden.py --sensitivity`` prints it): a relative change of
the fastener stiffness of 1e-12, a round-off-sized change of every matrix entry
that holds it, moves the band powers and RMS values by up to 1.1e-8 relative
(bogie bounce in the 50 Hz band; median over channels 1.7e-10), and 1e-9 moves
them by the same 1.2e-8: a noise floor of the integrator (its iteration stops at a
tolerance), not a linear sensitivity. A physical change of 1e-6 moves them by
9.3e-7 and one of 1e-4 by 9.3e-5. A value passes when
``|got - golden| <= TIME_RTOL |golden| + TIME_FLOOR max(golden of the channel)``:
TIME_RTOL = 1e-6 is ~100x above the measured round-off floor, and any parameter
change of 1e-5 or more (9e-6 effect) fails; the floor (1e-9 of the channel's
largest band) keeps bands far below the channel's peak from failing on round-off
alone. Verdicts must be identical:
a band's verdict could only flip on round-off if an interval edge lay within
~1e-8 of 1, and the gate then reports which one.
"""

from __future__ import annotations

import difflib
import functools
import json
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Callable, Mapping

import numpy as np

__all__ = ["RTOL", "FLOOR", "SPEED_KMH", "FREQUENCIES", "COUPLINGS", "CHANNELS", "golden_path",
           "compute_baseline", "compare_to_golden", "RegressionReport", "TimeCase", "TIME_CASES", "TIME_RTOL",
           "TIME_FLOOR", "VERDICT_SOURCES", "golden_runs_path", "compute_runs", "compare_runs_to_golden",
           "roundoff_sensitivity", "assert_no_regression"]

RTOL = 1e-9
FLOOR = 1e-12
SPEED_KMH = 250.0
FREQUENCIES = np.geomspace(0.2, 100.0, 400)
#: Relative tolerance of the frequency grid against the golden one (numpy releases differ in its last bit).
GRID_RTOL = 1e-13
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
    # np.geomspace's last bit differs between numpy releases (2.2e-16 relative measured on numpy 2.4.6 against
    # the stored grid): a grid is the same grid to 1e-13, and a 1-ulp frequency moves a PSD by ~1e-15 << RTOL
    if gold["f"].shape != fresh["f"].shape or not np.allclose(gold["f"], fresh["f"], rtol=GRID_RTOL, atol=0.0):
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


# ----------------------------------------------------------------------------- time domain

TIME_RTOL = 1e-6
TIME_FLOOR = 1e-9
RUNS_FORMAT = "railvib-golden-runs/1"


@dataclass(frozen=True)
class TimeCase:
    """One short run of the twin whose logged summary is golden.

    Attributes
    ----------
    mode : {"fixed", "moving"}
    duration : float
        Logged duration [s].
    seed : int
        Irregularity seed.
    fs : float
        Log rate [Hz].
    speed_kmh : float
        [km/h].
    f_range : (float, float)
        Range of the third-octave bands (centres inside) [Hz]; bands holding no Welch bin are left out.
    ramp, settle : float
        Fade-in and settling time before logging [s].
    """

    mode: str
    duration: float
    seed: int = 11
    fs: float = 1000.0
    speed_kmh: float = 250.0
    f_range: tuple = (4.0, 80.0)
    ramp: float = 0.5
    settle: float = 0.5

    @property
    def key(self) -> str:
        """Name of the case in the golden file (its mode)."""
        return self.mode

    def run_config(self):
        """The :class:`timesim.run.RunConfig` of the case."""
        from timesim.run import RunConfig

        return RunConfig(mode=self.mode, speed=self.speed_kmh / 3.6, duration=self.duration, fs=self.fs,
                         seed=self.seed, ramp=self.ramp, settle=self.settle,
                         f_band=(min(0.5, self.f_range[0] / 2), self.f_range[1] * 1.25))


TIME_CASES = (TimeCase("fixed", 4.0), TimeCase("moving", 0.5, f_range=(8.0, 80.0), ramp=0.25, settle=0.25))
"""The golden runs: ~3 s (fixed) and ~5-8 s (moving) of wall time on 2 cores."""


def _pipeline_verdicts(log, system, case: TimeCase) -> dict:
    """Verdicts of :func:`verify.pipeline.compare_logs`: ``fixed`` against the stationary spectra,
    ``moving`` against the moving-frame spectra (sleeper-passing lines subtracted)."""
    from .pipeline import compare_logs

    cmp = compare_logs({case.mode: log}, system, case.speed_kmh / 3.6, f_range=case.f_range)
    m = cmp["modes"][case.mode]
    return {"passed": bool(m["passed"]),
            "channels": {n: {"passed": bool(c["passed"]), "bands": [[float(b["fc"]), bool(b["passed"])]
                                                                     for b in c["bands"]]}
                         for n, c in m["channels"].items()}}


VERDICT_SOURCES: dict[str, tuple[str, Callable]] = {
    "fixed": ("stationary freqsolver spectra (verify.pipeline.compare_logs)", _pipeline_verdicts),
    "moving": ("moving-frame freqsolver spectra (verify.pipeline.compare_logs, freqsolver.moving)", _pipeline_verdicts),
}
"""Mode -> (name, function(log, system, case) -> verdicts) deciding the mode's verdicts.

Replace an entry to judge a mode against another reference (e.g. a moving-frame
solver for ``moving``); the golden file stores the name, and a changed name fails
the gate with a request to regenerate the golden data."""


def golden_runs_path() -> Path:
    """The packaged golden time-domain summaries, ``data/golden_runs.json``."""
    from freqsolver.params import data_path

    return data_path("golden_runs.json")


def _log_summary(log, case: TimeCase) -> dict:
    """Time-domain RMS and Welch band powers of every logged channel (no analytic input)."""
    from .bands import band_bins, band_power_estimate, third_octave_bands
    from .welch import settings_for, welch

    first = log.signal(log.channels[0])
    fs = 1e9 / first.dt_ns
    settings = settings_for(fs, case.f_range[0], bins_below_f_low=8, n_samples=len(first))
    bands = []
    for b in third_octave_bands(*case.f_range, rule="centres"):
        try:
            band_bins(settings, b)
        except ValueError:  # no Welch bin in the band at this resolution
            continue
        bands.append(b)
    chans = {}
    for name in log.channels:
        x = log.signal(name).values
        est = welch(x, settings)
        chans[name] = {"rms": float(np.sqrt(np.mean(x * x))),
                       "band_power": [band_power_estimate(est, b)[0] for b in bands]}
    return {"n_samples": len(first), "dt_ns": int(first.dt_ns), "nperseg": int(settings.nperseg),
            "bands_fc_hz": [float(b.fc) for b in bands], "bands_hz": [[float(b.f1), float(b.f2)] for b in bands],
            "channels": chans}


def _run_case_uncached(case: TimeCase, system_toml: str | None) -> dict:
    from freqsolver import load_system
    from freqsolver.params import System
    from timesim.mcaplog import read_log
    from timesim.run import run

    system = load_system() if system_toml is None else System.from_toml(system_toml, source="golden")
    with tempfile.TemporaryDirectory(prefix="railvib-golden-") as d:
        path = Path(d) / f"{case.mode}.mcap"
        run(system, case.run_config(), path, progress=False)
        log = read_log(path)
        out = _log_summary(log, case)
        source, judge = VERDICT_SOURCES[case.mode]
        out["verdict_source"] = source
        out["verdicts"] = judge(log, system, case)
    out["case"] = {k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(case).items()}
    return out


@functools.lru_cache(maxsize=8)
def _run_case(case: TimeCase, system_toml: str | None) -> dict:
    # deterministic: the same case gives bit-identical figures, so one run per process is enough
    return _run_case_uncached(case, system_toml)


def compute_runs(cases=TIME_CASES, system=None) -> dict:
    """Run the golden cases and summarise their logs: what ``data/golden_runs.json`` holds.

    Parameters
    ----------
    cases : sequence of TimeCase
        Default :data:`TIME_CASES`.
    system : System, optional
        Default: the packaged baseline.

    Returns
    -------
    dict
        ``format``, ``params_toml``, ``command`` and ``cases``: case key ->
        ``case`` (its settings), ``n_samples``, ``dt_ns``, ``nperseg``,
        ``bands_fc_hz``, ``bands_hz``, ``channels`` (channel -> ``rms`` [unit],
        ``band_power`` [unit^2] per band), ``verdict_source`` and ``verdicts``
        (``passed``; ``channels`` -> ``passed`` and ``bands`` as ``[fc, passed]``).
    """
    from freqsolver import load_system

    baseline = load_system().to_toml()
    toml = baseline if system is None else system.to_toml()
    key = None if toml == baseline else toml  # the baseline's runs share one cache entry
    return {"format": RUNS_FORMAT, "params_toml": toml, "command": COMMAND,
            "cases": {c.key: json.loads(json.dumps(_run_case(c, key))) for c in cases}}  # a copy, JSON-typed


@dataclass(frozen=True)
class RunsReport:
    """Outcome of the time-domain regression check.

    Attributes
    ----------
    passed : bool
    failures : tuple of str
        One readable line per failing figure or verdict.
    worst : dict
        ``"<case>|<channel>"`` -> largest relative difference of its RMS and band powers.
    params_diff : str
    path : Path or None
    """

    passed: bool
    failures: tuple = ()
    worst: dict = field(default_factory=dict)
    params_diff: str = ""
    path: Path | None = None

    def text(self) -> str:
        """A plain-text summary for the command line."""
        lines = [f"golden runs: {self.path}",
                 f"tolerance: |got - golden| <= {TIME_RTOL:g} |golden| + {TIME_FLOOR:g} max(golden of the channel); "
                 "verdicts identical"]
        by_case: dict[str, float] = {}
        for k, rel in self.worst.items():
            case = k.split("|")[0]
            by_case[case] = max(by_case.get(case, 0.0), rel)
        for case, rel in by_case.items():
            lines.append(f"  {case:8s} max rel. diff of RMS and band powers {rel:9.2e}")
        if self.params_diff:
            lines.append("parameters differ from the golden data:\n" + self.params_diff)
        lines += list(self.failures)
        lines.append("PASS" if self.passed else f"FAIL (regenerate with `{COMMAND}` only if the change is deliberate)")
        return "\n".join(lines)


def _close(got, want, scale) -> tuple[bool, float]:
    got, want = np.asarray(got, float), np.asarray(want, float)
    err = np.abs(got - want)
    ok = bool(np.all(err <= TIME_RTOL * np.abs(want) + TIME_FLOOR * scale))
    with np.errstate(divide="ignore", invalid="ignore"):
        rel = np.where(want != 0, err / np.abs(want), np.where(err == 0, 0.0, np.inf))
    return ok, float(np.max(rel)) if rel.size else 0.0


def compare_runs_to_golden(path=None, fresh: dict | None = None) -> RunsReport:
    """Compare fresh golden runs with ``data/golden_runs.json``.

    Parameters
    ----------
    path : str or Path, optional
        Golden file (default :func:`golden_runs_path`).
    fresh : dict, optional
        As from :func:`compute_runs` (computed if None; tests pass perturbed copies).

    Returns
    -------
    RunsReport
    """
    p = Path(path) if path is not None else golden_runs_path()
    gold = json.loads(p.read_text(encoding="utf-8"))
    if gold.get("format") != RUNS_FORMAT:
        return RunsReport(False, (f"  {p}: format {gold.get('format')!r}, expected {RUNS_FORMAT!r}",), path=p)
    fresh = compute_runs() if fresh is None else fresh
    diff = "" if gold["params_toml"] == fresh["params_toml"] else "".join(difflib.unified_diff(
        gold["params_toml"].splitlines(True), fresh["params_toml"].splitlines(True), "golden params_toml", "current"))
    failures, worst = [], {}
    for key, g in gold["cases"].items():
        f = fresh["cases"].get(key)
        if f is None:
            failures.append(f"  {key}: no fresh run")
            continue
        if f["case"] != g["case"]:
            failures.append(f"  {key}: case settings differ: golden {g['case']}, current {f['case']}")
            continue
        if (f["n_samples"], f["dt_ns"], f["nperseg"], f["bands_fc_hz"]) != (
                g["n_samples"], g["dt_ns"], g["nperseg"], g["bands_fc_hz"]):
            failures.append(f"  {key}: samples, rate, Welch segment or bands differ")
            continue
        if set(f["channels"]) != set(g["channels"]):
            failures.append(f"  {key}: channels differ: {sorted(set(f['channels']) ^ set(g['channels']))}")
        for ch, gc in g["channels"].items():
            fc = f["channels"].get(ch)
            if fc is None:
                continue
            ok_b, rel_b = _close(fc["band_power"], gc["band_power"], max(gc["band_power"], default=0.0))
            ok_r, rel_r = _close(fc["rms"], gc["rms"], abs(gc["rms"]))
            worst[f"{key}|{ch}"] = max(rel_b, rel_r)
            if not ok_b:
                i = int(np.argmax(np.abs(np.subtract(fc["band_power"], gc["band_power"]))))
                failures.append(f"  {key} {ch}: band power at {g['bands_fc_hz'][i]:.4g} Hz "
                                f"{fc['band_power'][i]:.9g} vs golden {gc['band_power'][i]:.9g}")
            if not ok_r:
                failures.append(f"  {key} {ch}: RMS {fc['rms']:.9g} vs golden {gc['rms']:.9g}")
        if f["verdict_source"] != g["verdict_source"]:
            failures.append(f"  {key}: verdicts now come from {f['verdict_source']!r}, the golden ones from "
                            f"{g['verdict_source']!r}: regenerate the golden data with `{COMMAND}`")
            continue
        gv, fv = g["verdicts"], f["verdicts"]
        if gv["passed"] != fv["passed"]:
            failures.append(f"  {key}: mode verdict {'PASS' if fv['passed'] else 'FAIL'}, golden "
                            f"{'PASS' if gv['passed'] else 'FAIL'}")
        for ch, gcv in gv["channels"].items():
            fcv = fv["channels"].get(ch)
            if fcv is None:
                failures.append(f"  {key} {ch}: no verdict")
            elif fcv != gcv:
                flips = [f"{a[0]:.3g} Hz" for a, b in zip(fcv["bands"], gcv["bands"]) if a != b]
                failures.append(f"  {key} {ch}: verdict {'ok' if fcv['passed'] else 'FAIL'} (golden "
                                f"{'ok' if gcv['passed'] else 'FAIL'}); bands differing: {', '.join(flips) or 'count'}")
    return RunsReport(passed=not failures and not diff, failures=tuple(failures), worst=worst, params_diff=diff,
                      path=p)


def roundoff_sensitivity(rel: float = 1e-12, key: str = "track.fastener.k", case: TimeCase = TIME_CASES[0]) -> float:
    """Largest relative change of the logged band powers and RMS values when one parameter moves by ``rel``.

    With ``rel`` at round-off size (1e-12) this measures how far platform
    round-off can move the golden figures; with a physical ``rel`` (1e-4) how
    much a real change moves them. ``scripts/make_golden.py`` prints both.

    Parameters
    ----------
    rel : float
        Relative change of the parameter.
    key : str
        Dotted parameter key.
    case : TimeCase

    Returns
    -------
    float
        Max over channels and bands of ``|changed - nominal| / (|nominal| + TIME_FLOOR max(nominal of the channel))``.
    """
    from freqsolver import load_system

    base = load_system()
    value = float(base.get(key))
    nominal = _run_case_uncached(case, None)
    changed = _run_case_uncached(case, base.with_overrides({key: value * (1 + rel)}).to_toml())
    worst = 0.0
    for ch, c in nominal["channels"].items():
        a = np.array([c["rms"]] + c["band_power"])
        b = np.array([changed["channels"][ch]["rms"]] + changed["channels"][ch]["band_power"])
        scale = np.abs(a) + TIME_FLOOR * np.max(np.abs(a[1:]), initial=0.0)
        worst = max(worst, float(np.max(np.abs(b - a) / np.where(scale > 0, scale, 1.0))))
    return worst


def assert_no_regression(parts=("baseline", "runs"), *, golden_baseline=None, golden_runs=None) -> None:
    """Assert that the harness reproduces its golden data (for your own pytest suite).

    Parameters
    ----------
    parts : sequence of {"baseline", "runs"}
        ``baseline``: the frequency solver's baseline PSDs (:func:`compare_to_golden`, ~1 s);
        ``runs``: the short fixed and moving twin runs (:func:`compare_runs_to_golden`, ~10-20 s).
    golden_baseline, golden_runs : str or Path, optional
        Golden files (default: the packaged ones).

    Raises
    ------
    AssertionError
        With the report of every failing part.
    """
    bad = []
    for part in parts:
        if part == "baseline":
            rep = compare_to_golden(golden_baseline)
        elif part == "runs":
            rep = compare_runs_to_golden(golden_runs)
        else:
            raise ValueError(f"parts: unknown part {part!r}; allowed: 'baseline', 'runs'")
        if not rep.passed:
            bad.append(rep.text())
    if bad:
        raise AssertionError("railvib regression:\n" + "\n\n".join(bad))
