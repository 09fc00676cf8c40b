"""Timing of the moving-frame frequency solver (a benchmark, not a test: it asserts nothing).

    python benchmarks/bench_moving.py              # full: 7 repeats, the twin's 60 s record run once
    python benchmarks/bench_moving.py --quick      # 3 repeats, a 6 s twin record scaled to 60 s
    python benchmarks/bench_moving.py --twin-wall 332 --twin-cpu 98   # twin times measured elsewhere [s]
    python benchmarks/bench_moving.py --quick --twin-wall 100 --old main  # + A/B of the cold solve vs main

Measures, as medians after a warm-up, at 250 km/h, 2000 log-spaced frequencies
0.2-100 Hz, coupled, each job = ``solve(..., frame="moving")`` plus ``psd()`` of
all 58 moving-frame channels:

1. cold solves (no track cache: every wavenumber quadrature computed) at
   ``n_harmonics="auto"`` (the baseline: the convergence check picks N = 0),
   N = 0 and N = 1; target for the baseline <= 1 s (issue 7);
2. warm solves: a second vehicle (primary stiffness changed) on the same track
   through a :class:`~freqsolver.solver.TrackCache` filled by the first, i.e.
   what a vehicle study pays per case;
3. the cost split of the cold baseline: the kappa quadratures of the N choice,
   of the final grid and of the sleeper-passing lines, and the vehicle side
   (harmonic balance and PSDs: the warm solve); and, inside the final
   quadrature, the support stiffness and lattice sum on its grids;
   with ``--old REV``, the cold baseline solve of git revision REV against this
   tree, interleaved (fresh interpreters, alternating);
4. the ratio to the moving Exudyn twin: wall time of
   ``timesim run --mode moving --duration 60`` (a 60 s record, run once) over
   the cold solve.

Wall times on the shared 2-core machine depend on the other processes: the load
average is printed with them, and CPU times (``time.process_time``) beside.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_freqsolver import median_time, verdict  # noqa: E402

from freqsolver import load_system, solve, tune_allocator  # noqa: E402
from freqsolver.moving_result import MOVING_CHANNELS  # noqa: E402
from freqsolver.solver import TrackCache  # noqa: E402

TARGET_S = 1.0
TARGET_COLD_S = 0.05  # issue 19: the cold baseline solve
SPEED_KMH = 250.0
F = np.geomspace(0.2, 100.0, 2000)
#: the issue's unoptimised reference [s per frequency] at N = 0 and N = 1
REFERENCE_PER_F = {0: 1.5e-3, 1: 2.4e-3}


def job(system, n_harmonics, track_cache=None):
    """One moving-frame solve and the PSDs of every moving channel."""
    r = solve(system, speed_kmh=SPEED_KMH, f=F, frame="moving", n_harmonics=n_harmonics, track_cache=track_cache)
    return r, [r.psd(c) for c in MOVING_CHANNELS]


def timed(fn, repeats: int, warmup: int = 1) -> tuple[float, float]:
    """Median wall and CPU time [s] of ``fn()``."""
    wall = median_time(fn, repeats, warmup=warmup)
    cpu = median_time(fn, repeats, warmup=0, clock=time.process_time)
    return wall, cpu


def load() -> str:
    return f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs"


def cost_split(system, repeats: int) -> tuple[dict[str, float], dict[str, float], str]:
    """Median CPU times [s] of the parts of a cold baseline solve (the inputs ``solve_moving`` uses).

    CPU, not wall: the parts are timed one after the other while the load of the
    shared machine changes, and their shares of the CPU total add up.
    """
    def med(fn):
        return median_time(fn, repeats, clock=time.process_time)

    from freqsolver.moving import N_PILOT, KappaQuadrature, MovingTrack, _input_grid, _nodes, lattice_sum
    from freqsolver.solver import wheel_positions
    from freqsolver.support import support_stiffness

    X = wheel_positions(system)
    v = SPEED_KMH / 3.6
    f_s = v / system.track.l
    sub = F[np.unique(np.linspace(0, F.size - 1, N_PILOT).round().astype(int))]
    q = KappaQuadrature()
    qp = KappaQuadrature(tol=max(q.tol, 1e-3 * 1e-3))  # the N choice's (solve_moving: rtol / 1000)

    def grid(f, N):
        return 2 * np.pi * _input_grid(f, f_s, N)[0].ravel()

    def mt(quad=q):
        return MovingTrack(system.track, v, quad)

    r, _ = job(system, "auto")
    N = r.n_harmonics
    P = max(1, int(math.floor(F[-1] / f_s))) + max(N, 1)  # harmonics of the lines' solve (static_lines)
    out = {
        f"N choice: quadrature N=0 ({sub.size} f)": med(lambda: mt(qp).receptances(grid(sub, 0), X, 0)),
        f"N choice: quadrature N=1 (3x{sub.size} f)": med(lambda: mt(qp).receptances(grid(sub, 1), X, 1)),
        f"final quadrature N={N} ({F.size} f)": med(lambda: mt().receptances(grid(F, N), X, N)),
        "lines: quadrature at f=0": med(lambda: mt().receptances(np.zeros(1), X, P)),
    }
    tc = TrackCache()
    job(system, "auto", tc)
    out["vehicle: harmonic balance + PSDs"] = med(lambda: job(system, "auto", tc))
    # inside the final quadrature: the elementwise track functions on its grids (each frequency's own, in the
    # 64-frequency blocks the quadrature uses; the interpolated ones at their spline nodes are not included)
    m = mt()
    w_all = grid(F, N)
    m.receptances(w_all, X, N)
    zones = m.zones
    blocks = []
    for Pz in np.unique(m.per_zone_f[m.per_zone_f > 0]):
        kap, _ = _nodes(system.track.l, int(Pz), zones)
        w = w_all[m.per_zone_f == Pz]
        blocks += [(kap, w[None, i:i + 64] - kap[:, None] * v) for i in range(0, w.size, 64)]
    nodes = sum(b.size for _, b in blocks)
    tr = system.track
    inner = {
        "  of which support_stiffness": med(lambda: [support_stiffness(tr.support, wp) for _, wp in blocks]),
        "  of which lattice_sum": med(lambda: [lattice_sum(kap[:, None], wp, tr.rail.EI, tr.rail.m, tr.l)
                                               for kap, wp in blocks]),
    }
    n_int = int(np.sum(m.per_zone_f == 0))
    grids = ", ".join(f"{int(c)} f at {int(p)}" for p, c in zip(*np.unique(m.per_zone_f[m.per_zone_f > 0],
                                                                           return_counts=True)))
    desc = (f"{nodes} wavenumber-frequency nodes: {grids} nodes per zone x {2 * zones} zones; {n_int} f interpolated")
    return out, inner, desc


AB_SNIPPET = """
import json, sys, time
import numpy as np
from freqsolver import load_system, solve, tune_allocator
from freqsolver.moving_result import MOVING_CHANNELS
tune_allocator()
s = load_system()
F = np.geomspace(0.2, 100.0, 2000)
def job():
    r = solve(s, speed_kmh=250.0, f=F, frame="moving", n_harmonics="auto")
    return [r.psd(c) for c in MOVING_CHANNELS]
job()
out = []
for _ in range(int(sys.argv[1])):
    w0, c0 = time.perf_counter(), time.process_time()
    job()
    out.append((time.perf_counter() - w0, time.process_time() - c0))
print(json.dumps(out))
"""


def ab_compare(rev: str, rounds: int, per_round: int = 3) -> None:
    """Cold baseline solve (N=auto + all PSDs) of git revision ``rev`` against this tree, interleaved.

    Each round runs a fresh interpreter for the old tree, then one for this tree, each timing
    ``per_round`` cold solves after a warm-up; medians over all rounds, wall and CPU.
    """
    root = Path(__file__).resolve().parent.parent
    with tempfile.TemporaryDirectory() as tmp:
        old = Path(tmp) / "old"
        old.mkdir()
        arch = subprocess.run(["git", "-C", str(root), "archive", rev, "freqsolver", "data"], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old)], input=arch, check=True)
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "--short", rev], check=True, capture_output=True,
                             text=True).stdout.strip()
        res = {"old": [], "new": []}
        for _ in range(rounds):
            for name, tree in (("old", old), ("new", root)):
                env = dict(os.environ, PYTHONPATH=str(tree))
                o = subprocess.run([sys.executable, "-c", AB_SNIPPET, str(per_round)], check=True, env=env,
                                   cwd=str(tree), capture_output=True, text=True).stdout
                res[name] += json.loads(o.strip().splitlines()[-1])
    med = {k: np.median(np.array(v), axis=0) for k, v in res.items()}
    print(f"\nA/B, cold baseline N=auto + PSDs, {rounds} interleaved rounds x {per_round} solves (old = {rev}, {sha}):")
    for k in ("old", "new"):
        print(f"  {k:4s} {med[k][0]:7.3f} s wall  {med[k][1]:7.3f} s CPU")
    print(f"  new / old: wall {med['new'][0] / med['old'][0]:.3f}, CPU {med['new'][1] / med['old'][1]:.3f}"
          f"  (old / new: {med['old'][1] / med['new'][1]:.2f} x CPU; {load()})")


def twin_wall(duration: float) -> tuple[float, float]:
    """Wall and CPU time [s] of ``timesim run --mode moving --duration <duration>`` at the baseline speed."""
    exe = Path(sys.executable).with_name("timesim")
    cmd = [str(exe) if exe.exists() else "timesim", "run", "--mode", "moving", "--duration", f"{duration:g}",
           "--speed-kmh", f"{SPEED_KMH:g}"]
    with tempfile.TemporaryDirectory() as tmp:
        c0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd + ["--out", str(Path(tmp) / "twin.mcap")], check=True, stdout=subprocess.DEVNULL,
                       stderr=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        c1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        return wall, (c1.ru_utime - c0.ru_utime) + (c1.ru_stime - c0.ru_stime)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print the medians; returns the exit code (0).

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(description="Time the moving-frame solve (freqsolver.moving) and its twin.")
    ap.add_argument("--quick", action="store_true", help="3 repeats and a 6 s twin record scaled to 60 s")
    ap.add_argument("--twin-wall", type=float, default=None,
                    help="wall time [s] of a 60 s moving twin record measured elsewhere (skips the twin run)")
    ap.add_argument("--twin-cpu", type=float, default=None, help="its CPU time [s], if known (with --twin-wall)")
    ap.add_argument("--old", default=None, help="git revision to A/B the cold baseline solve against (e.g. main)")
    args = ap.parse_args(argv)
    rep = 3 if args.quick else 7
    tune_allocator()
    system = load_system()
    other = system.with_overrides({"vehicle.primary.k": 2.4e6})  # a second vehicle on the same track

    print(f"moving-frame benchmark{' (quick)' if args.quick else ''}: Python {platform.python_version()}, "
          f"numpy {np.__version__}, {os.cpu_count()} CPUs, {platform.machine()}")
    print(f"baseline, {SPEED_KMH:.0f} km/h, {F.size} frequencies 0.2-100 Hz, coupled; each job: solve(frame='moving') "
          f"+ psd() of all {len(MOVING_CHANNELS)} moving channels (median of {rep}; start: {load()})")
    results = {}
    for N in ("auto", 0, 1):
        r, _ = job(system, N)
        wall, cpu = timed(lambda: job(system, N), rep)
        results[N] = (wall, cpu, r.n_harmonics)
        tag = f"N=auto (picks {r.n_harmonics})" if N == "auto" else f"N={N}"
        extra = ""
        if N in REFERENCE_PER_F:
            extra = f"   {wall / F.size * 1e3:.3f} ms/f (unoptimised reference {REFERENCE_PER_F[N] * 1e3:.1f})"
        target = (f"   target <= {TARGET_S:.0f} s  {verdict(wall, TARGET_S)}; issue 19 (CPU) <= {TARGET_COLD_S} s  "
                  f"{verdict(cpu, TARGET_COLD_S)}" if N == "auto" else "")
        print(f"  cold  {tag:22s} {wall:7.3f} s wall  {cpu:7.3f} s CPU{extra}{target}")
    for N in ("auto", 1):
        tc = TrackCache()
        job(system, N, tc)
        wall, cpu = timed(lambda: job(other, N, tc), rep, warmup=0)
        print(f"  warm  {'N=' + str(N):22s} {wall:7.3f} s wall  {cpu:7.3f} s CPU   (second vehicle on the same "
              f"track: its {tc.misses} kappa quadratures from the TrackCache)")
    print(f"  ({load()})")

    split, inner, desc = cost_split(system, rep)
    total = results["auto"][1]
    print(f"\ncost split of the cold baseline N=auto, CPU (each part timed alone, median of {rep}; share of its "
          f"{total:.3f} s CPU; {load()}):")
    for k, t in split.items():
        print(f"    {k:38s} {t * 1e3:8.1f} ms  {t / total:5.0%}")
    for k, t in inner.items():
        print(f"    {k:38s} {t * 1e3:8.1f} ms  {t / total:5.0%}")
    print(f"    ({desc})")
    if args.old:
        ab_compare(args.old, 3 if args.quick else 5)

    if args.twin_wall is not None:
        tw, tc_, how = args.twin_wall, args.twin_cpu, "given with --twin-wall"
    elif args.quick:
        tw, tc_ = (10.0 * t for t in twin_wall(6.0))
        how = "6 s record x 10 (quick; the set-up is counted 10 times)"
    else:
        (tw, tc_), how = twin_wall(60.0), "measured once"
    cpu_txt = f", {tc_:.1f} s CPU" if tc_ is not None else ""
    print(f"\nmoving Exudyn twin, 60 s record at {SPEED_KMH:.0f} km/h: {tw:.1f} s wall{cpu_txt} ({how}; {load()})")
    for N in ("auto", 1):
        wall, cpu, _ = results[N]
        txt = f", CPU {tc_ / cpu:5.0f} x" if tc_ is not None else ""
        print(f"  twin / cold moving-frame solve, N={N}: wall {tw / wall:5.0f} x{txt}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
