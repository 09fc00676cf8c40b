"""Benchmark of ``verify``: the stages of a run and the post-processing budget.

Run: ``python benchmarks/bench_verify.py [--quick] [--log RUN.mcap]``

1. Makes (or takes) a 60 s, 2 kHz, all-channel fixed-mode log.
2. Times the cold post-processing of it, stage by stage, median of several
   runs, each in a fresh process: read (CRC-checked) + Welch + compare + the
   transfer check + comfort/safety + outputs + report + Rerun recording (its
   worker runs beside the report, :mod:`verify.overlap`). Target: <= 5 s in
   all on the 2-core reference machine.
3. With ``--full``: one whole ``verify run`` (both modes, default durations),
   printing every stage's time and the frequency/time speed ratio.

Benchmarks print; they never assert.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from freqsolver import load_system

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_freqsolver import verdict  # noqa: E402

TARGET_POST = 5.0


def make_log(path: Path, duration: float = 60.0) -> Path:
    from timesim.run import RunConfig, run

    run(load_system(), RunConfig(mode="fixed", duration=duration, seed=1), path, progress=False)
    return path


def post_process(log_path: Path, out: Path) -> dict[str, float]:
    from timesim.mcaplog import read_log

    from verify.pipeline import compare_logs, finish, system_from_log

    t = {}
    w0, c0 = time.perf_counter(), time.process_time()
    t0 = time.perf_counter()
    log = read_log(log_path)
    t["read"] = time.perf_counter() - t0
    system = system_from_log(log)
    cmp = compare_logs({"fixed": log}, system, float(log.metadata["speed_mps"]),
                       method=log.metadata.get("synthesis", "random_phase"))
    timings: dict = {}
    out.mkdir(parents=True, exist_ok=True)
    target = out / log_path.name
    if not target.exists():
        target.write_bytes(log_path.read_bytes())
    finish(out, system, float(log.metadata["speed_mps"]), 1, "random_phase", cmp, {}, rrd=True, timings=timings,
           logs={"fixed": log})
    t.update({k: v for k, v in timings.items() if k not in t})  # every stage the pipeline times (comfort_safety, ...)
    t["total"] = sum(v for k, v in t.items() if not k.endswith("_background"))  # overlapped stages are not added
    # the whole call, also what lies between the stages (system_from_log, summary rewrite); CPU time is
    # what the stages cost this process, robust to other processes on a shared machine
    t["wall, whole call"] = time.perf_counter() - w0
    t["CPU, whole call"] = time.process_time() - c0
    return t


def _cold_run(log: Path, out: Path) -> dict[str, float]:
    """One cold post-processing, in a fresh interpreter (as a command-line ``verify compare`` is)."""
    import json
    import subprocess

    proc = subprocess.run([sys.executable, __file__, "--one", str(log), str(out)], capture_output=True, text=True)
    if proc.returncode:
        raise RuntimeError(f"cold run failed:\n{proc.stderr[-2000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="3 cold runs instead of 7")
    ap.add_argument("--log", type=Path, default=None, help="an existing 60 s log to post-process")
    ap.add_argument("--full", action="store_true", help="also time one whole `verify run`")
    ap.add_argument("--one", nargs=2, type=Path, metavar=("LOG", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    from freqsolver import tune_allocator

    tune_allocator()  # as the command-line tools run
    if args.one:  # the child of _cold_run: numpy, scipy, freqsolver and verify are imported, nothing else
        import json

        print(json.dumps(post_process(*args.one)))
        return 0
    import os

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        log = args.log
        if log is None:
            t0 = time.perf_counter()
            log = make_log(tmp / "fixed.mcap")
            print(f"made a 60 s fixed-mode log in {time.perf_counter() - t0:.1f} s")
        reps = 3 if args.quick else 7
        load = os.getloadavg()[0]
        rows = [_cold_run(log, tmp / f"out{i}") for i in range(reps)]
        keys = rows[0].keys()
        print(f"cold post-processing of a 60 s, 2 kHz, all-channel log, each run in a fresh process "
              f"(load average {load:.1f} on {os.cpu_count()} CPUs: other processes slow every stage):")
        print(f"  {'stage':17s} {'median of ' + str(reps):>13s} {'min':>8s} {'max':>8s}")
        for k in keys:
            v = [r[k] for r in rows]
            print(f"  {k:17s} {float(np.median(v)):11.3f} s {min(v):6.3f} s {max(v):6.3f} s")
        cold = float(np.median([r["wall, whole call"] for r in rows]))
        flag = verdict(cold, TARGET_POST)
        print(f"  target <= {TARGET_POST} s (cold run, whole call, wall, median): {flag}")
        print("  (cold = the first post-processing in a fresh process: imports of matplotlib, rerun and pandas "
              "included, numpy/scipy/verify not; a command-line `verify compare` adds those and the interpreter, "
              "~1 s CPU.\n   rrd is what the recording adds to the call; rrd_background is its worker's own time, "
              "beside the report on the second core, not added to the total)")
        if args.full:
            from verify.pipeline import VerifyConfig, run_verification

            t0 = time.perf_counter()
            summary = run_verification(load_system(), VerifyConfig(progress=False), tmp / "full")
            total = time.perf_counter() - t0
            print(f"whole `verify run` (fixed 60 s + moving 20 s): {total:.1f} s")
            for k, v in summary["timings_s"].items():
                print(f"  {k:16s} {v:7.2f} s")
            for m, d in summary["modes"].items():
                print(f"  {m}: {d['seconds_per_simulated_second']:.3f} s per simulated s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
