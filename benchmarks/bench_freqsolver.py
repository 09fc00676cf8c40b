"""Timing of the frequency-domain solver (a benchmark, not a test: it asserts nothing).

    python benchmarks/bench_freqsolver.py            # full: >= 15 / 5 repeats
    python benchmarks/bench_freqsolver.py --quick    # a smoke run with few repeats

Measures, as medians after a warm-up:

1. the baseline, 250 km/h, 2000 log-spaced frequencies 0.2-100 Hz, coupled:
   ``solve`` plus ``res.psd(c)`` of all 82 channels, the whole job a user
   runs (target <= 20 ms), with its cost split (track, vehicle PEM, the rest
   of ``solve``, PSD extraction) and with glibc's default allocator (RAILVIB_TUNE_ALLOCATOR=0); then
   ``solve`` alone, ``solve`` + ``res.table()``, and the ``independent`` coupling;
2. the paper's full study (5 speeds + Tables 2-5 = 23 solves of 2000
   frequencies; target <= 0.5 s);
3. solve time at 500 ... 8000 frequencies, with the time per frequency, so
   one can see that the cost grows linearly.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
import tomllib

import numpy as np

from freqsolver import load_system, solve
from freqsolver.channels import ALL_CHANNELS

TARGET_BASELINE_S = 0.020
TARGET_BASELINE_CPU_S = 0.005  # issue 19: solve + all PSDs, CPU time
TARGET_STUDY_S = 0.5
F = np.geomspace(0.2, 100.0, 2000)


def median_time(fn, repeats: int, warmup: int = 1, clock=time.perf_counter) -> float:
    """Median wall time (or another ``clock``) of ``fn()`` [s].

    Parameters
    ----------
    fn : callable
        Work to time, called without arguments.
    repeats : int
        Timed calls.
    warmup : int
        Untimed calls first (imports, caches, page faults).
    clock : callable
        ``time.perf_counter`` (wall) or ``time.process_time`` (CPU of this
        process: less sensitive to other processes on a shared machine).
    """
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = clock()
        fn()
        times.append(clock() - t0)
    return statistics.median(times)


def cost_split(system, repeats: int) -> dict[str, float]:
    """Median CPU times [s] of the parts of a baseline solve + all PSDs, on the path ``solve`` takes.

    The track (:func:`freqsolver.solver.track_response`: set-up, spans, waves and the
    loaded chain) and the vehicle pseudo-excitation solve are timed on their own with
    the inputs ``solve`` gives them, compiled (:mod:`freqsolver.compiled`) unless
    ``RAILVIB_NUMBA=0``; for the numpy reference the track's set-up
    (``PeriodicTrack``: spans and waves) is also timed alone. "rest of solve" is the
    median ``solve`` minus those (spectrum, vehicle matrices, assembly of the transfer
    functions).

    Parameters
    ----------
    system : System
        The baseline.
    repeats : int
        Timed calls per part.
    """
    from freqsolver import compiled
    from freqsolver.pem import pem_solve
    from freqsolver.periodic import PeriodicTrack
    from freqsolver.solver import track_response, wheel_positions
    from freqsolver.vehicle import vehicle_model

    omega = 2 * np.pi * F
    X = wheel_positions(system)
    veh = vehicle_model(system.vehicle)
    tr = track_response(system.track, omega, X)
    C_c = tr.R + np.eye(len(veh.wheel_dofs))[:, :, None] / system.kh
    r = np.exp(-1j * omega[None, :] * np.asarray(veh.wheel_x)[:, None] / (250 / 3.6))
    res = solve(system, speed_kmh=250, f=F)
    cpu = time.process_time  # CPU time: the split stays readable on a shared machine
    if compiled.enabled():
        def pem():
            return compiled.pem_solve_compiled(veh, omega, C_c, r)

        def setup():
            return PeriodicTrack(system.track, omega)  # checks and support only: its waves are lazy
    else:
        pattern = (veh.K != 0) | (veh.C != 0) | (veh.M != 0)  # as solve passes it

        def pem():
            return pem_solve(veh.dynamic_stiffness(omega), veh.wheel_dofs, C_c, r[:, None, :], pattern=pattern)

        def setup():
            pt = PeriodicTrack(system.track, omega)
            return pt.K_right  # the spans and waves
    out = {
        "track set-up": median_time(setup, repeats, clock=cpu),
        "track response (wheels)": median_time(lambda: track_response(system.track, omega, X), repeats, clock=cpu),
        "vehicle PEM": median_time(pem, repeats, clock=cpu),
        "solve": median_time(lambda: solve(system, speed_kmh=250, f=F), repeats, clock=cpu),
        # a fresh result each time: the PSD cache of a result must not hide the first extraction
        "psd of 82 channels": median_time(lambda: [r_.psd(c) for r_ in [_copy(res)] for c in ALL_CHANNELS], repeats,
                                          clock=cpu),
    }
    out["track response (wheels)"] -= out["track set-up"]
    out["rest of solve"] = out["solve"] - out["track set-up"] - out["track response (wheels)"] - out["vehicle PEM"]
    return out


def _copy(res):
    """A new result with the same arrays (no derived values cached yet)."""
    from freqsolver.result import RandomResponse

    return RandomResponse(f=res.f, speed=res.speed, coupling=res.coupling, system=res.system, S_r=res.S_r, H=res.H,
                          track_offsets=res.track_offsets)


def whole_job(system):
    """``solve`` + ``psd`` of every channel: what a user's script or an independent harness times."""
    res = solve(system, speed_kmh=250, f=F)
    return [res.psd(c) for c in ALL_CHANNELS]


def study_runner():
    """A callable running the whole paper study, and the number of solves it makes.

    Uses :func:`freqsolver.study.run_all` when that module exists; otherwise
    loops over ``data/study.toml`` here.
    """
    try:
        from freqsolver.study import load_studies, run_all
    except ImportError:
        return _own_study_runner()
    n = sum(len(st.cases) for st in load_studies().values())
    return (lambda: run_all(f=F)), n, "freqsolver.study.run_all"


def _own_study_runner():
    from freqsolver.params import data_path

    with open(data_path("study.toml"), "rb") as fh:
        studies = tomllib.load(fh)
    v0 = studies.get("baseline_speed_kmh", 250.0)
    cases = [c for st in studies.values() if isinstance(st, dict) for c in st.get("case", [])]

    def run():
        base = load_system()  # part of the job: each run starts from the file, as the CLI does
        for c in cases:
            system = load_system(overrides=c["set"]) if "set" in c else base
            solve(system, speed_kmh=c.get("speed_kmh", v0), f=F)

    return run, len(cases), "loop over data/study.toml (freqsolver.study not available)"


def ab_compiled(system, repeats: int) -> dict[str, tuple[float, float]]:
    """Interleaved A/B of the whole job: numpy reference (``RAILVIB_NUMBA=0``) vs compiled chain.

    Both paths run in this process, alternating call by call, so the machine's load hits
    both alike. Returns per path the median (wall, CPU) [s].

    Parameters
    ----------
    system : System
        The baseline.
    repeats : int
        Timed calls per path.
    """
    old = os.environ.get("RAILVIB_NUMBA")
    times: dict[str, tuple[list, list]] = {"numpy": ([], []), "compiled": ([], [])}
    try:
        for i in range(2 + repeats):
            for name, flag in (("numpy", "0"), ("compiled", "1")):
                os.environ["RAILVIB_NUMBA"] = flag
                t0, c0 = time.perf_counter(), time.process_time()
                whole_job(system)
                if i >= 2:  # two warm-up rounds
                    times[name][0].append(time.perf_counter() - t0)
                    times[name][1].append(time.process_time() - c0)
    finally:
        if old is None:
            os.environ.pop("RAILVIB_NUMBA", None)
        else:
            os.environ["RAILVIB_NUMBA"] = old
    return {k: (statistics.median(w), statistics.median(c)) for k, (w, c) in times.items()}


def first_use() -> dict[str, float]:
    """Wall time [s] of import + first solve in a fresh process: numba cache empty (compiles) and filled.

    Runs ``python -c`` twice with ``NUMBA_CACHE_DIR`` set to a new temporary folder (so the
    cache next to the sources is neither used nor touched), then once with the numpy
    reference (``RAILVIB_NUMBA=0``) for comparison.
    """
    import subprocess
    import tempfile

    code = ("import time; t0 = time.perf_counter(); import numpy as np; from freqsolver import load_system, solve; "
            "solve(load_system(), speed_kmh=250, f=np.geomspace(0.2, 100, 2000)); print(time.perf_counter() - t0)")
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=tmp, RAILVIB_NUMBA="1")
        for name in ("cold (compiles)", "cached"):
            out[name] = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                                             check=True).stdout.split()[-1])
        env["RAILVIB_NUMBA"] = "0"
        out["numpy reference"] = float(subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                                                      text=True, check=True).stdout.split()[-1])
    return out


def verdict(value: float, target: float) -> str:
    """``PASS`` if ``value <= target`` else ``MISS`` with the factor.

    Parameters
    ----------
    value, target : float
        Measured and target times [s].
    """
    return "PASS" if value <= target else f"MISS (x{value / target:.2f})"


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the medians; returns the exit code (0).

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(description="Time freqsolver.solve and the paper study.")
    ap.add_argument("--quick", action="store_true", help="few repeats (a smoke run; the target line keeps 15)")
    ap.add_argument("--first-use", action="store_true", help="also time import + first solve in fresh processes "
                    "(numba cache empty / filled; ~15 s)")
    args = ap.parse_args(argv)
    # the solve at its fastest: the compiled chain, which a sweep uses (solve's own default is the numpy
    # reference, freqsolver.solver._compiled); RAILVIB_NUMBA=0 in the caller's environment times numpy instead
    os.environ.setdefault("RAILVIB_NUMBA", "1")
    print(f"engine: {'numpy reference' if os.environ['RAILVIB_NUMBA'].strip() == '0' else 'compiled chain'} "
          f"(RAILVIB_NUMBA={os.environ['RAILVIB_NUMBA']})")
    rep_solve, rep_study, rep_lin = (5, 2, 3) if args.quick else (15, 5, 7)

    print(f"freqsolver benchmark{' (quick)' if args.quick else ''}: Python {platform.python_version()}, "
          f"numpy {np.__version__}, {os.cpu_count()} CPUs, {platform.machine()}")
    system = load_system()

    # first with the default allocator (solve tunes it on its first call unless told not to),
    # then tuned, as solve and the command-line tools run
    os.environ["RAILVIB_TUNE_ALLOCATOR"] = "0"
    t_untuned = median_time(lambda: whole_job(system), rep_solve, warmup=2)
    del os.environ["RAILVIB_TUNE_ALLOCATOR"]
    from freqsolver import tune_allocator

    tuned = tune_allocator()
    # the target line gets 15 repeats even in --quick (0.3 s): a median of 5 moved by 10-20 % between runs
    t_whole = median_time(lambda: whole_job(system), max(rep_solve, 15), warmup=2)
    c_whole = median_time(lambda: whole_job(system), rep_solve, clock=time.process_time)
    t_solve = median_time(lambda: solve(system, speed_kmh=250, f=F), rep_solve, warmup=2)
    t_table = median_time(lambda: solve(system, speed_kmh=250, f=F).table(), rep_solve)
    t_indep = median_time(lambda: solve(system, speed_kmh=250, f=F, coupling="independent"), rep_solve)
    split = cost_split(system, rep_solve)
    print(f"\nbaseline, 250 km/h, {F.size} frequencies 0.2-100 Hz (median of {max(rep_solve, 15)} for the first line, {rep_solve} for the others; "
          f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs):")
    print(f"  solve + psd() of all {len(ALL_CHANNELS)} channels {t_whole * 1e3:6.2f} ms   target <= "
          f"{TARGET_BASELINE_S * 1e3:.0f} ms  {verdict(t_whole, TARGET_BASELINE_S)}"
          + ("  (allocator tuned, as solve does by default)" if tuned else "  (allocator not tunable here)"))
    print(f"  the same, CPU time              {c_whole * 1e3:6.2f} ms   target <= {TARGET_BASELINE_CPU_S * 1e3:.0f} ms  "
          f"{verdict(c_whole, TARGET_BASELINE_CPU_S)}  (robust to other processes on a shared machine)")
    print(f"  the same, glibc's malloc        {t_untuned * 1e3:6.2f} ms   (RAILVIB_TUNE_ALLOCATOR=0: the allocator's defaults)")
    from freqsolver import compiled

    print(f"  cost split ({'compiled chain' if compiled.enabled() else 'numpy reference'}; each part timed alone, "
          "CPU time, tuned allocator):")
    for k in ("track set-up", "track response (wheels)", "vehicle PEM", "rest of solve", "psd of 82 channels"):
        print(f"    {k:30s} {split[k] * 1e3:7.2f} ms  {split[k] / (split['solve'] + split['psd of 82 channels']):5.0%}")
    ab = ab_compiled(system, max(rep_solve, 15))
    (wn, cn), (wc, cc) = ab["numpy"], ab["compiled"]
    print(f"  A/B interleaved, median of {max(rep_solve, 15)}: numpy reference (RAILVIB_NUMBA=0) {wn * 1e3:.2f} ms wall "
          f"{cn * 1e3:.2f} ms CPU; compiled {wc * 1e3:.2f} ms wall {cc * 1e3:.2f} ms CPU; ratio (CPU) {cn / cc:.2f}")
    if args.first_use:
        fu = first_use()
        print("  import + first solve in a fresh process [s]: " + ", ".join(f"{k} {v:.2f}" for k, v in fu.items()))
    print(f"  solve alone, coupled            {t_solve * 1e3:6.2f} ms")
    print(f"  solve + table(), coupled        {t_table * 1e3:6.2f} ms")
    print(f"  solve, independent              {t_indep * 1e3:6.2f} ms")

    run, n_solves, how = study_runner()
    t_study = median_time(run, rep_study)
    print(f"\npaper study, {n_solves} solves x {F.size} frequencies, coupled (median of {rep_study}; {how}):")
    print(f"  all cases                      {t_study:8.3f} s    target <= {TARGET_STUDY_S} s   "
          f"{verdict(t_study, TARGET_STUDY_S)}")

    print(f"\nlinearity in the number of frequencies (coupled, median of {rep_lin}):")
    print(f"  {'n':>6} {'time [ms]':>10} {'per frequency [us]':>19}")
    ns = (500, 1000, 2000, 4000, 8000)
    ts = []
    for n in ns:
        f = np.geomspace(0.2, 100.0, n)
        ts.append(median_time(lambda: solve(system, speed_kmh=250, f=f), rep_lin))
        print(f"  {n:>6} {ts[-1] * 1e3:>10.2f} {ts[-1] / n * 1e6:>19.2f}")
    slope, t0 = np.polyfit(ns, ts, 1)
    worst = max(abs(t - (t0 + slope * n)) / t for n, t in zip(ns, ts))
    print(f"  straight-line fit: t = {t0 * 1e3:.2f} ms + n x {slope * 1e6:.2f} us "
          f"(largest deviation {worst:.0%}; a constant per-frequency cost means linear growth)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
