"""Throughput of ``freqsolver sweep`` on Dask (a benchmark, not a test: it asserts nothing).

    python benchmarks/bench_sweep.py            # 3 repeats per setting
    python benchmarks/bench_sweep.py --quick    # 1 repeat, fewer samples
    python benchmarks/bench_sweep.py --accuracy # band RMS error of the smoke sweep, old grid vs new nodes
    python benchmarks/bench_sweep.py --ab /work/main   # in-process A/B: that source tree vs this one, interleaved

For 500 and 2000 log-spaced frequencies (0.5-100 Hz), a Latin-hypercube sweep of the
eleven parameters of ``data/sweeps/track_and_suspension.toml`` (every sample changes the
track, so no track response is reused), two channels, 20 third-octave bands:

- in process, no Dask (:func:`freqsolver.sweep.evaluate_chunk` on one core);
- on a LocalCluster of 1 and of 2 process workers, started and warmed up before the clock runs
  (each worker imports freqsolver and loads the compiled chain from numba's cache once:
  ~0.5 s wall, a one-time cost per worker, printed apart);

as the median of the repeats: solves per second, per worker, the workers' CPU time per
solve (``time.process_time`` in each worker, before and after), and the speed-up 1 -> 2
workers. Prints the machine's load average: on a shared machine the speed-up is what the
other users leave.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from freqsolver import tune_allocator
from freqsolver.dask_adapter import open_client
from freqsolver.params import data_path
from freqsolver.sweep import evaluate_chunk, load_sweep, run_sweep


def make_sweep(folder: Path, n_freq: int, n_samples: int):
    """The packaged track-and-suspension sweep as a Latin hypercube of ``n_samples`` at ``n_freq`` frequencies."""
    text = (data_path("sweeps") / "track_and_suspension.toml").read_text()
    text = text.replace('method = "saltelli"', 'method = "lhs"').replace("n = 512", f"n = {n_samples}")
    text = text.replace("n = 500 }", f"n = {n_freq} }}").replace("chunk = 128", f"chunk = {max(1, n_samples // 8)}")
    text = text.replace('channels = ["contact1.force", "carbody.bounce.acc", "bogie1.bounce.acc", "rail1.acc"]',
                        'channels = ["contact1.force", "carbody.bounce.acc"]')
    f = folder / f"bench_{n_freq}.toml"
    f.write_text(text)
    return load_sweep(f)


def accuracy(step: int = 1) -> None:
    """Band RMS of the smoke sweep's samples against the converged integral, former grid vs the new nodes.

    Former: 300 log-spaced frequencies 0.5-100 Hz, trapezoid per band
    (:func:`freqsolver.spectral.band_integral`). New: the sweep's own 300 Gauss-Legendre
    nodes per band (:func:`freqsolver.sweep.evaluate_chunk`). Converged: 120 Gauss-Legendre
    nodes per band (2400 frequencies). Prints per channel and band the worst relative error
    over the samples, the largest change new vs former, and the CPU time per sample of each.

    Parameters
    ----------
    step : int
        Use every ``step``-th sample.
    """
    import numpy as np

    from freqsolver.params import System
    from freqsolver.solver import TrackCache, solve
    from freqsolver.spectral import band_integral, band_quadrature
    from freqsolver.sweep import _sample_system

    sw = load_sweep("smoke.toml")
    m = sw.model
    bands = np.asarray(m["bands"])
    base = System.from_toml(m["system_toml"], source="bench")
    X = sw.X[::step]
    f_old = np.geomspace(0.5, 100.0, 300)
    f_ref, W_ref = band_quadrature(bands, [120] * len(bands))
    t0 = time.process_time()
    new = evaluate_chunk(m, sw.names, X)
    t_new = (time.process_time() - t0) / len(X)
    old = np.zeros_like(new)
    ref = np.zeros_like(new)
    t_old, cache = 0.0, TrackCache()  # the former path with the same track reuse as evaluate_chunk
    for i, row in enumerate(X):
        system, v = _sample_system(base, sw.names, row, m["speed_kmh"])
        t0 = time.process_time()
        p = np.stack([solve(system, speed_kmh=v, f=f_old, track_cache=cache).psd(c) for c in m["channels"]])
        old[i] = np.sqrt(np.stack([band_integral(f_old, p, (b1, b2)) for _fc, b1, b2 in bands], axis=-1))
        t_old += time.process_time() - t0
        ref[i] = np.sqrt(np.stack([solve(system, speed_kmh=v, f=f_ref).psd(c) for c in m["channels"]]) @ W_ref.T)
    t_old /= len(X)
    e_old, e_new = np.abs(old / ref - 1).max(axis=0), np.abs(new / ref - 1).max(axis=0)
    change = np.abs(new / old - 1).max(axis=0)
    print(f"smoke sweep, {len(X)} samples, bands {' '.join(f'{fc:.3g}' for fc in bands[:, 0])} Hz")
    for c, name in enumerate(m["channels"]):
        print(f"{name}: worst |RMS / converged - 1| per band [%]")
        print("  former grid (300 log, trapezoid): " + " ".join(f"{100 * x:.3f}" for x in e_old[c]))
        print("  new nodes (300 Gauss-Legendre):   " + " ".join(f"{100 * x:.1e}" for x in e_new[c]))
        print("  |new / former - 1| [%]:           " + " ".join(f"{100 * x:.3f}" for x in change[c]))
    print(f"worst over all bands: former {100 * e_old.max():.2f} %, new {100 * e_new.max():.2e} %; "
          f"solved frequencies former {f_old.size}, new {len(m['f'])}; CPU s per sample former {t_old:.4f}, "
          f"new {t_new:.4f} (ratio new/former {t_new / t_old:.2f})")


def _warm_worker() -> float:
    """Import freqsolver and run one small solve in this (worker) process, on the compiled chain as a sweep
    solves (loading numba's cached kernels is a process's first-use cost); returns the wall time [s]."""
    t0 = time.perf_counter()
    import numpy as np

    from freqsolver import load_system, solve

    solve(load_system(), speed_kmh=250, f=np.geomspace(0.5, 100.0, 8), engine="compiled")
    return time.perf_counter() - t0


def _cpu() -> float:
    return time.process_time()


_AB_CODE = """
import json, sys, time, statistics
sys.path.insert(0, {bench!r})
from bench_sweep import make_sweep
from freqsolver import tune_allocator
from freqsolver.sweep import evaluate_chunk
from pathlib import Path
import tempfile, freqsolver
assert freqsolver.__file__.startswith({tree!r}), freqsolver.__file__
tune_allocator()
with tempfile.TemporaryDirectory() as tmp:
    sw = make_sweep(Path(tmp), {n_freq}, {n_samples})
    evaluate_chunk(sw.model, sw.names, sw.X[:4])
    t0, c0 = time.perf_counter(), time.process_time()
    evaluate_chunk(sw.model, sw.names, sw.X)
    print(json.dumps([time.perf_counter() - t0, time.process_time() - c0]))
"""


def ab(other: str, rounds: int, n_freq: int = 500, n_samples: int = 96) -> None:
    """In-process sweep throughput, the source tree ``other`` vs this one, interleaved in fresh processes.

    Each round runs ``evaluate_chunk`` on the same Latin-hypercube sweep in a new process
    per tree (``PYTHONPATH`` set to the tree), after a warm-up chunk of four samples; prints
    the medians of wall and CPU time per sample and their ratios.

    Parameters
    ----------
    other : str
        Folder of the other source tree (e.g. a checkout of main).
    rounds : int
        Processes per tree.
    n_freq, n_samples : int
        Sweep size.
    """
    import json
    import subprocess
    import sys

    here = str(Path(__file__).resolve().parents[1])
    res: dict[str, list] = {other: [], here: []}
    for _ in range(rounds):
        for tree in (other, here):
            code = _AB_CODE.format(bench=str(Path(__file__).resolve().parent), n_freq=n_freq, n_samples=n_samples,
                                   tree=str(Path(tree).resolve()))
            env = dict(os.environ, PYTHONPATH=tree, PYTHONDONTWRITEBYTECODE="1")  # leaves the other tree as it is
            # cwd: a neutral folder, since "python -c" puts the working directory before PYTHONPATH
            out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True,
                                 cwd=tempfile.gettempdir())
            res[tree].append(json.loads(out.stdout.strip().splitlines()[-1]))
    med = {t: (statistics.median(r[0] for r in v) / n_samples, statistics.median(r[1] for r in v) / n_samples)
           for t, v in res.items()}
    print(f"in-process A/B, {n_freq} f, {n_samples} samples, median of {rounds} interleaved processes "
          f"(load average {os.getloadavg()[0]:.2f}):")
    for t in (other, here):
        w, c = med[t]
        print(f"  {t:30s} wall {w * 1e3:6.2f} ms  CPU {c * 1e3:6.2f} ms per sample  -> {1 / w:6.1f} solves/s wall, "
              f"{1 / c:6.1f} per CPU second")
    print(f"  ratio other/this: wall {med[other][0] / med[here][0]:.2f}, CPU {med[other][1] / med[here][1]:.2f}")


def main(argv=None) -> int:
    """Run the benchmark and print the table.

    Parameters
    ----------
    argv : list of str, optional
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="one repeat, fewer samples")
    ap.add_argument("--accuracy", action="store_true", help="band RMS accuracy of the smoke sweep, then exit")
    ap.add_argument("--scale", type=int, default=1, help="samples x this (a longer sweep: the scheduler's "
                    "per-task overhead and the client's share of the 2 cores weigh less)")
    ap.add_argument("--ab", metavar="DIR", help="in-process A/B against the source tree DIR (e.g. a main checkout), "
                    "then exit")
    args = ap.parse_args(argv)
    tune_allocator()
    if args.accuracy:
        accuracy()
        return 0
    if args.ab:
        ab(args.ab, rounds=3 if args.quick else 7)
        return 0
    repeats = 1 if args.quick else 3
    print(f"load average before: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f}; cores: {os.cpu_count()}")
    rows, warmups = [], []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for n_freq, n_samples in ((500, (96 if args.quick else 320) * args.scale),
                                  (2000, (32 if args.quick else 96) * args.scale)):
            sw = make_sweep(tmp, n_freq, n_samples)
            evaluate_chunk(sw.model, sw.names, sw.X[:2])  # this process's first use (numba cache)
            t, c = [], []
            for _ in range(repeats):
                t0, c0 = time.perf_counter(), time.process_time()
                evaluate_chunk(sw.model, sw.names, sw.X)
                t.append(time.perf_counter() - t0)
                c.append(time.process_time() - c0)
            rate0, cpu0 = n_samples / statistics.median(t), statistics.median(c) / n_samples
            rates, cpus = {}, {}
            for w in (1, 2):
                with open_client(workers=w) as client:
                    warm = client.run(_warm_worker)  # imports + the compiled chain's cache, before the clock
                    warmups.append((n_freq, w, max(warm.values())))
                    addr = client.scheduler.address
                    r, cw = [], []
                    for i in range(repeats):
                        c_before = client.run(_cpu)
                        res = run_sweep(sw, tmp / f"o{n_freq}_{w}_{i}", scheduler=addr, progress=False)
                        c_after = client.run(_cpu)
                        r.append(res["solves_per_s"])
                        cw.append(sum(c_after[k] - c_before[k] for k in c_after) / n_samples)
                    rates[w], cpus[w] = statistics.median(r), statistics.median(cw)
            rows.append((n_freq, n_samples, rate0, rates[1], rates[2], cpu0, cpus[1], cpus[2]))
    print(f"{'freqs':>6s} {'samples':>8s} {'in-process':>11s} {'1 worker':>9s} {'2 workers':>10s} "
          f"{'per worker (2)':>15s} {'speed-up 1->2':>14s}   [solves/s]   CPU per solve [ms]: in-process, 1 w, 2 w")
    for n_freq, n, r0, r1, r2, c0, c1, c2 in rows:
        print(f"{n_freq:6d} {n:8d} {r0:11.1f} {r1:9.1f} {r2:10.1f} {r2 / 2:15.1f} {r2 / r1:14.2f}   "
              f"{c0 * 1e3:22.2f} {c1 * 1e3:5.2f} {c2 * 1e3:5.2f}")
    print("worker warm-up (import + first solve, before the clock) [s]: "
          + ", ".join(f"{n} f {w} worker(s) {t:.2f}" for n, w, t in warmups))
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
