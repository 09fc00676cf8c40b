"""Timing of the frequency-domain solver (a benchmark, not a test: it asserts nothing).

    python benchmarks/bench_freqsolver.py            # full: >= 15 / 5 repeats
    python benchmarks/bench_freqsolver.py --quick    # a smoke run with few repeats

Measures, as medians after a warm-up:

1. ``solve`` of the baseline, 250 km/h, 2000 log-spaced frequencies 0.2-100 Hz,
   coupled (target <= 20 ms), then the same plus ``res.table()`` (every
   channel's PSD materialised), and the ``independent`` coupling;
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
TARGET_STUDY_S = 0.5
F = np.geomspace(0.2, 100.0, 2000)


def median_time(fn, repeats: int, warmup: int = 1) -> float:
    """Median wall time of ``fn()`` [s].

    Parameters
    ----------
    fn : callable
        Work to time, called without arguments.
    repeats : int
        Timed calls.
    warmup : int
        Untimed calls first (imports, caches, page faults).
    """
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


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
    ap.add_argument("--quick", action="store_true", help="few repeats (a smoke run, noisy medians)")
    args = ap.parse_args(argv)
    rep_solve, rep_study, rep_lin = (5, 2, 3) if args.quick else (15, 5, 7)

    print(f"freqsolver benchmark{' (quick)' if args.quick else ''}: Python {platform.python_version()}, "
          f"numpy {np.__version__}, {os.cpu_count()} CPUs, {platform.machine()}")
    system = load_system()

    # first with the default allocator, then tuned as the command-line tools run
    t_untuned = median_time(lambda: solve(system, speed_kmh=250, f=F), rep_solve, warmup=2)
    from freqsolver import tune_allocator

    tuned = tune_allocator()
    t_solve = median_time(lambda: solve(system, speed_kmh=250, f=F), rep_solve, warmup=2)
    t_table = median_time(lambda: solve(system, speed_kmh=250, f=F).table(), rep_solve)
    t_indep = median_time(lambda: solve(system, speed_kmh=250, f=F, coupling="independent"), rep_solve)
    print(f"\nbaseline, 250 km/h, {F.size} frequencies 0.2-100 Hz (median of {rep_solve}):")
    print(f"  solve, coupled, default malloc {t_untuned * 1e3:8.2f} ms")
    print(f"  solve, coupled                 {t_solve * 1e3:8.2f} ms   target <= {TARGET_BASELINE_S * 1e3:.0f} ms  "
          f"{verdict(t_solve, TARGET_BASELINE_S)}"
          + ("  (freqsolver.tune_allocator(), as the CLIs run)" if tuned else "  (allocator not tunable here)"))
    print(f"  solve + table(), coupled       {t_table * 1e3:8.2f} ms   (all {len(ALL_CHANNELS)} channel PSDs)")
    print(f"  solve, independent             {t_indep * 1e3:8.2f} ms")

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
