"""A/B benchmark of the twin's speed: this checkout against another install (main's), CPU per simulated second.

Run: ``python benchmarks/bench_twin_speed.py [--mode fixed|moving|both] [--repeats 3] [--old-python PY]``
or ``python benchmarks/bench_twin_speed.py --profile fixed|moving [--duration S]`` (the profile tables of
``benchmarks/PROFILE_twin.md``), or ``--split [--repeats N]`` (the uninstrumented CPU split of a fixed run).

Each measurement is one ``timesim.run.run`` in a fresh child process (250 km/h, fs = 2000 Hz, the default
dt = 2.5e-4 s, ramp 0.5 s + settle 0.5 s, seed 1, 2 elements per bay, the Foxglove preview on as ``timesim
run`` writes it), timed by ``time.process_time`` around the run (the machine is shared and loaded: wall time
is printed beside it but is noisy). The variants are interleaved within each repeat, their order rotated:

- ``old``: ``--old-python`` (default ``$RAILVIB_OLD_PYTHON``, else this interpreter) with the packages it has
  installed (e.g. main's editable install);
- ``new``: this checkout (its root put on ``PYTHONPATH`` of the child), as it runs by default.

Both with Exudyn's default module (``exudynCPPfast``; ``TIMESIM_EXUDYN_MODULE=regular`` in the caller's
environment selects the regular one for both).

Printed: the median CPU (and wall) seconds per simulated second of each, the ratios to ``old``, and, from the
first repeat's logs, how far each new log is from the old one (bit-identical channels, largest
``max|diff| / RMS``). Targets (issue 19): fixed <= 0.10, moving <= 0.50 s per simulated second.
Benchmarks print; they never assert.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

TARGETS = {"fixed": 0.10, "moving": 0.50}
DURATION = {"fixed": 10.0, "moving": 2.0}  # logged seconds (+ 1 s lead-in)
OLD_PYTHON = os.environ.get("RAILVIB_OLD_PYTHON", sys.executable)  # the other install of the A/B (default: this one)


def child(mode: str, duration: float, out: str) -> None:
    """One run in this process; prints JSON {cpu, wall, simulated} (CPU and wall of ``run`` itself)."""
    import time

    from freqsolver import load_system

    try:
        from freqsolver import tune_allocator

        tune_allocator()  # as the command-line tools run
    except ImportError:
        pass
    from timesim.run import RunConfig, run

    cfg = RunConfig(mode=mode, speed=250 / 3.6, duration=duration, fs=2000.0, seed=1, ramp=0.5, settle=0.5, ne=2)
    system = load_system()
    c0, w0 = time.process_time(), time.perf_counter()
    s = run(system, cfg, out, progress=False)
    print(json.dumps({"cpu": time.process_time() - c0, "wall": time.perf_counter() - w0, "simulated": s.simulated,
                      "integrate_wall": s.wall}))


ROOT = Path(__file__).resolve().parents[1]


def _one(python: str, checkout: bool, mode: str, duration: float, out: Path) -> dict:
    """One child run: this checkout (its root on ``PYTHONPATH``) or what ``python`` has installed."""
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    if checkout:
        env["PYTHONPATH"] = str(ROOT)
    p = subprocess.run([python, __file__, "--child", mode, str(duration), str(out)], capture_output=True, text=True,
                       env=env, check=True)
    return json.loads(p.stdout.strip().splitlines()[-1])


def compare_logs(a: Path, b: Path) -> tuple[int, int, float]:
    """(bit-identical channels, channels, largest max|a - b| / RMS(a) over the channels)."""
    from timesim.mcaplog import read_log

    la, lb = read_log(a), read_log(b)
    same, worst = 0, 0.0
    for c in la.channels:
        x, y = la.signal(c).values, lb.signal(c).values
        if x.shape == y.shape and np.array_equal(x, y):
            same += 1
            continue
        if x.shape != y.shape:
            return same, len(la.channels), float("inf")
        rms = float(np.sqrt(np.mean(x * x)))
        worst = max(worst, float(np.max(np.abs(x - y))) / rms if rms > 0 else float("inf"))
    return same, len(la.channels), worst


def bench(mode: str, repeats: int, old_python: str, duration: float) -> None:
    variants = {"old": (old_python, False), "new": (sys.executable, True)}
    names = list(variants)
    res: dict[str, list[dict]] = {n: [] for n in names}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            order = names[i % len(names):] + names[:i % len(names)]
            for n in order:
                py, checkout = variants[n]
                res[n].append(_one(py, checkout, mode, duration, Path(tmp) / f"{n}{i}.mcap"))
        diffs = {n: compare_logs(Path(tmp) / "old0.mcap", Path(tmp) / f"{n}0.mcap") for n in names[1:]}
    sim = res["old"][0]["simulated"]
    cpu = {n: float(np.median([r["cpu"] / r["simulated"] for r in res[n]])) for n in names}
    wall = {n: float(np.median([r["wall"] / r["simulated"] for r in res[n]])) for n in names}
    load = os.getloadavg()
    print(f"{mode}: {sim:.1f} s simulated per run, medians of {repeats}, interleaved  [load {load[0]:.2f} "
          f"{load[1]:.2f} {load[2]:.2f}]")
    for n in names:
        line = f"  {n:12s} CPU {cpu[n]:6.3f}  wall {wall[n]:6.3f} s per simulated s"
        if n != "old":
            same, tot, worst = diffs[n]
            line += (f";  CPU ratio to old {cpu[n] / cpu['old']:.2f}, wall {wall[n] / wall['old']:.2f};  log vs old: "
                     f"{same}/{tot} channels bit-identical, largest max|diff|/RMS {worst:.1e}")
        print(line, flush=True)
    print(f"  target <= {TARGETS[mode]} s per simulated s: new {cpu['new']:.3f} CPU "
          f"({'met' if cpu['new'] <= TARGETS[mode] else 'not met'})")


def profile(mode: str, duration: float, top: int = 25) -> None:
    """cProfile of one run in this process: where the step time goes, grouped, then the top entries.

    Groups (cumulative seconds, % of ``run``): Exudyn's C++ (``SolveSystem``'s own time), the per-step
    Python callbacks less the block hand-over they trigger, the block hand-over (channels + MCAP writing,
    including the Foxglove preview), the irregularity look-ups (``inputs``, block-wise), the rest (model
    build, synthesis, solver start). cProfile adds ~1 us per Python call, so the callbacks read high.
    """
    import cProfile
    import pstats
    import time

    from freqsolver import load_system, tune_allocator
    from timesim.exudyn_model import exudyn_version
    from timesim.run import RunConfig, run

    tune_allocator()
    cfg = RunConfig(mode=mode, speed=250 / 3.6, duration=duration, fs=2000.0, seed=1, ramp=0.5, settle=0.5, ne=2)
    system = load_system()
    run(system, RunConfig(mode=mode, duration=0.05, ramp=0.0, settle=0.0, ne=2), Path(tempfile.mkdtemp()) / "w.mcap",
        progress=False)  # warm: imports and first-call costs out of the table
    with tempfile.TemporaryDirectory() as tmp:
        pr = cProfile.Profile()  # wall clock: a process_time timer costs a system call per event and skews it
        c0 = time.process_time()
        pr.enable()
        s = run(system, cfg, Path(tmp) / "p.mcap", progress=False)
        pr.disable()
        cpu = time.process_time() - c0
    st = pstats.Stats(pr)

    def cum(pred, own=False):
        return sum((tt if own else ct) for (fn, _, name), (_, _, tt, ct, _) in st.stats.items() if pred(fn, name))

    total = cum(lambda fn, n: n == "run" and fn.endswith("timesim/run.py"))
    solve = cum(lambda fn, n: "SolveSystem" in n, own=True)
    handover = cum(lambda fn, n: n == "on_block" and fn.endswith("timesim/run.py"))
    inputs = cum(lambda fn, n: n == "inputs" and fn.endswith("timesim/run.py"))
    calls = cum(lambda fn, n: n == "wrapped" and fn.endswith("exudyn_model.py"))
    preview = cum(lambda fn, n: n == "messages" and fn.endswith("timesim/preview.py"))
    # the hand-over and the input fetch run inside the callbacks (and once after the solve)
    groups = [("Exudyn C++ (SolveSystem own time)", solve),
              ("per-step Python callbacks (pre/post-step, user forces; less the two below)",
               max(calls - handover - inputs, 0.0)),
              ("block hand-over: channels + MCAP write", handover),
              ("  of which the Foxglove preview's JSON", preview),
              ("irregularity look-ups (block-wise inputs)", inputs),
              ("the rest (build, synthesis, solver start)", total - solve - max(calls - handover - inputs, 0.0)
               - handover - inputs)]
    T = s.simulated
    print(f"profile (wall seconds under cProfile): {mode}, {T:.1f} s simulated (250 km/h, dt {cfg.resolved_dt():g} s, log 2000 Hz, preview on, "
          f"2 elements per bay), Exudyn {exudyn_version()}; run() {total:.2f} s under cProfile, "
          f"{cpu / T:.3f} CPU s per simulated s")
    print("| where | s | s per simulated s | % of run |")
    print("|---|---:|---:|---:|")
    for name, v in groups:
        print(f"| {name} | {v:.3f} | {v / T:.4f} | {100 * v / total:.1f} |")
    print()
    print(f"top {top} by cumulative time:")
    print("| function | calls | own s | cumulative s | cumulative % |")
    print("|---|---:|---:|---:|---:|")
    rows = sorted(st.stats.items(), key=lambda kv: -kv[1][3])
    for (fn, line, name), (cc, nc, tt, ct, _) in rows[:top]:
        where = fn.split("site-packages/")[-1].split("wt-rrd/")[-1].split("/work/main/")[-1]
        print(f"| `{where}:{line}({name})` | {nc} | {tt:.3f} | {ct:.3f} | {100 * ct / total:.1f} |")


def split_fixed(repeats: int = 3, steps: int = 20000) -> None:
    """Uninstrumented CPU split of a fixed run (no profiler): the same model integrated (a) with a pre-step
    function that does nothing (Exudyn's C++ alone: the floor of this model and solver), (b) with the twin's
    step loop (load per step, state read every 2nd step, channels computed, nothing written), (c) the whole
    ``run`` (also synthesis, MCAP and preview). Alternated in one process, medians, CPU per simulated s."""
    import time

    from freqsolver import load_system, tune_allocator
    from timesim.exudyn_model import IntegratorSettings, _solve, exudyn_version
    from timesim.model import FixedModel
    from timesim.run import RunConfig, run

    tune_allocator()
    system = load_system()
    integ = IntegratorSettings(dt=2.5e-4)
    T = steps * integ.dt
    zero = lambda k0, k1: (np.zeros((4, k1 - k0)),) * 3  # noqa: E731 - the load path costs the same for zeros
    out = {"a": [], "b": [], "c": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeats):
            m = FixedModel(system, integ, ne=2, margin_bays=15)
            c0 = time.process_time()
            _solve(m.twin.mbs, integ, steps, lambda mbs, t: True, None, reuse_pattern=False, no_gc=True)
            out["a"].append((time.process_time() - c0) / T)
            m = FixedModel(system, integ, ne=2, margin_bays=15)
            c0 = time.process_time()
            m.simulate(steps, zero, lambda ks, ch: None, record_from=1, record_every=2)
            out["b"].append((time.process_time() - c0) / T)
            cfg = RunConfig(mode="fixed", duration=(steps - 4000) * integ.dt, fs=2000.0, seed=1, ramp=0.5, settle=0.5,
                            ne=2)
            c0 = time.process_time()
            s = run(system, cfg, Path(tmp) / f"c{i}.mcap", progress=False)
            out["c"].append((time.process_time() - c0) / s.simulated)
    a, b, c = (float(np.median(out[k])) for k in "abc")
    load = os.getloadavg()
    print(f"fixed-mode CPU split, Exudyn {exudyn_version()}, {T:g} s simulated, medians of {repeats}  "
          f"[load {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}]")
    print("| part | CPU s per simulated s | % of the run |")
    print("|---|---:|---:|")
    print(f"| Exudyn C++ alone (empty pre-step function) | {a:.3f} | {100 * a / c:.0f} |")
    print(f"| + the step loop (load, state reads, channels) | {b - a:.3f} | {100 * (b - a) / c:.0f} |")
    print(f"| + synthesis, MCAP signals and preview, model build | {c - b:.3f} | {100 * (c - b) / c:.0f} |")
    print(f"| whole run | {c:.3f} | 100 |")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mode", choices=("fixed", "moving", "both"), default="both")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--duration", type=float, default=None, help="logged seconds per run (default 10 fixed, 2 moving)")
    ap.add_argument("--old-python", default=OLD_PYTHON, help="interpreter of the old install (main's)")
    ap.add_argument("--profile", choices=("fixed", "moving"), default=None,
                    help="instead: cProfile one run of this checkout and print the tables of benchmarks/PROFILE_twin.md")
    ap.add_argument("--split", action="store_true",
                    help="instead: the uninstrumented CPU split of a fixed run (C++ floor, step loop, logging)")
    ap.add_argument("--child", nargs=3, metavar=("MODE", "DURATION", "OUT"), help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        child(args.child[0], float(args.child[1]), args.child[2])
        return 0
    if args.split:
        split_fixed(args.repeats)
        return 0
    if args.profile:
        profile(args.profile, args.duration or DURATION[args.profile])
        return 0
    for mode in (("fixed", "moving") if args.mode == "both" else (args.mode,)):
        bench(mode, args.repeats, args.old_python, args.duration or DURATION[mode])
    return 0


if __name__ == "__main__":
    sys.exit(main())
