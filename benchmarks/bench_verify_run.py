"""A/B benchmark of the main job, ``verify run --out DIR`` (issue 19: cold, fresh process, <= 60 s).

Run: ``python benchmarks/bench_verify_run.py [--repeats 2] [--duration S] [--old-python PY] [--old-path DIR] [--no-check]``

``--old-path DIR``: the old side imports the packages from ``DIR`` (``PYTHONPATH``, e.g. this branch's base
commit unpacked with ``git archive BASE | tar -x -C DIR``) with this interpreter, for an A/B of this branch's
change alone when main has moved on.

Each repeat runs the whole command in a fresh process, this checkout (``sys.executable``) and the old
install (``--old-python``, default ``$RAILVIB_OLD_PYTHON``, else this interpreter) alternated so that the shared
machine's load falls on both alike. Printed: the median wall and CPU time [s] of each (CPU: the
command's user + system time with its forked workers, from ``resource.getrusage(RUSAGE_CHILDREN)``),
their new/old ratios, and each stage's median wall time from ``summary.json``'s ``timings_s``.
Then (unless ``--no-check``) the outputs of the first repeats are compared: ``summary.json`` less its
wall-clock fields, ``spectra.npz`` byte for byte, each MCAP log's samples bit for bit and its metadata
less ``wall_*``.

Default options are the packaged defaults (fixed 60 s + moving 20 s, 250 km/h, seed 1) with
``--no-progress``. Benchmarks print; they never assert.
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import os
import sys
import tempfile
import time
from pathlib import Path

OLD_PYTHON = os.environ.get("RAILVIB_OLD_PYTHON", sys.executable)  # the other install of the A/B (default: this one)
TARGET_S = 60.0


def run_once(python: str, out: Path, extra: list[str], path: str | None = None) -> dict:
    """One cold ``verify run`` in a fresh process (packages from ``path`` when given); wall [s], CPU [s] and
    the stage timings."""
    import os

    env = dict(os.environ, PYTHONPATH=path) if path else None
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    # cwd: a neutral folder, or `-m` would import the package of the current directory instead of the install's
    proc = subprocess.run([python, "-m", "verify.cli", "run", "--out", str(out), "--no-progress", *extra],
                          capture_output=True, text=True, cwd=path or out.parent, env=env)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"{python}: exit {proc.returncode}\n{proc.stderr[-2000:]}")
    timings = json.loads((out / "summary.json").read_text())["timings_s"]
    return {"wall": wall, "cpu": cpu, "timings": timings}


def _strip(summary: dict) -> dict:
    s = dict(summary)
    s.pop("timings_s", None)
    s.pop("created", None)
    for m in s.get("modes", {}).values():
        for k in ("wall_s", "seconds_per_simulated_second"):
            m.pop(k, None)
    if isinstance(s.get("audit"), dict):
        s["audit"] = {k: v for k, v in s["audit"].items() if k != "seconds"}
    return s


def compare_outputs(a: Path, b: Path) -> list[str]:
    """What differs between two results folders, beyond wall-clock fields (empty: nothing)."""
    from timesim.mcaplog import read_log

    bad = []
    sa, sb = (_strip(json.loads((d / "summary.json").read_text())) for d in (a, b))
    bad += [f"summary.json: {k}" for k in sorted(set(sa) | set(sb)) if sa.get(k) != sb.get(k)]
    if (a / "spectra.npz").read_bytes() != (b / "spectra.npz").read_bytes():
        bad.append("spectra.npz bytes")
    for mcap in sorted(p.name for p in a.glob("*.mcap")):
        la, lb = read_log(a / mcap), read_log(b / mcap)
        if la.channels != lb.channels:
            bad.append(f"{mcap}: channels")
            continue
        for c in la.channels:
            x, y = la.signal(c), lb.signal(c)
            if (x.t0_ns, x.dt_ns) != (y.t0_ns, y.dt_ns) or x.values.tobytes() != y.values.tobytes():
                bad.append(f"{mcap}: {c}")
        wall = {k for k in {**la.metadata, **lb.metadata} if k.startswith("wall")}
        if {k: v for k, v in la.metadata.items() if k not in wall} != \
                {k: v for k, v in lb.metadata.items() if k not in wall}:
            bad.append(f"{mcap}: metadata")
    return bad


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=2, help="fresh-process runs of each install (>= 2)")
    ap.add_argument("--duration", type=float, default=None, help="logged duration per mode [s] (default: the job's)")
    ap.add_argument("--old-python", default=OLD_PYTHON, help="interpreter of the old install (main's)")
    ap.add_argument("--old-path", default=None, help="folder the old side imports the packages from (PYTHONPATH)")
    ap.add_argument("--no-check", action="store_true", help="skip the comparison of the outputs")
    args = ap.parse_args(argv)
    extra = [] if args.duration is None else ["--duration", str(args.duration)]
    res: dict = {"new": [], "old": []}
    with tempfile.TemporaryDirectory(prefix="bench_verify_run_") as tmp:
        import os

        old_py = sys.executable if args.old_path else args.old_python
        for who, py, path in (("new", sys.executable, None), ("old", old_py, args.old_path)):
            where = subprocess.run([py, "-c", "import verify; print(verify.__file__)"], capture_output=True, text=True,
                                   cwd=path or tmp, env=dict(os.environ, PYTHONPATH=path) if path else None).stdout.strip()
            print(f"{who}: {py} imports {where}")
        for i in range(max(2, args.repeats)):
            pair = (("new", sys.executable, None), ("old", old_py, args.old_path))
            for who, py, path in pair if i % 2 == 0 else pair[::-1]:
                r = run_once(py, Path(tmp) / f"{who}{i}", extra, path)
                res[who].append(r)
                print(f"repeat {i + 1} {who}: wall {r['wall']:6.1f} s, CPU {r['cpu']:6.1f} s", flush=True)
        print(f"\nverify run {' '.join(extra) or '(packaged defaults)'}: medians of {len(res['new'])} fresh processes")
        med = {w: {k: statistics.median(r[k] for r in res[w]) for k in ("wall", "cpu")} for w in res}
        for k, label in (("wall", "wall"), ("cpu", "CPU ")):
            print(f"  {label} new {med['new'][k]:6.1f} s  old {med['old'][k]:6.1f} s  "
                  f"ratio {med['new'][k] / med['old'][k]:.3f}")
        print(f"  target: wall <= {TARGET_S:.0f} s: {'met' if med['new']['wall'] <= TARGET_S else 'not met'}")
        keys = list(dict.fromkeys([*res["old"][0]["timings"], *res["new"][0]["timings"]]))
        print(f"\n  {'stage (timings_s)':22s} {'new s':>8s} {'old s':>8s}")
        for k in keys:
            vals = {w: [r["timings"][k] for r in res[w] if k in r["timings"]] for w in res}
            cell = {w: f"{statistics.median(v):8.2f}" if v else f"{'-':>8s}" for w, v in vals.items()}
            print(f"  {k:22s} {cell['new']} {cell['old']}")
        if not args.no_check:
            bad = compare_outputs(Path(tmp) / "new0", Path(tmp) / "old0")
            print("\noutputs (first repeats): " + ("identical beyond wall-clock fields: summary.json, spectra.npz "
                                                   "bytes, every MCAP log's samples and metadata" if not bad else
                                                   "DIFFER: " + "; ".join(bad[:20])))
    return 0


if __name__ == "__main__":
    sys.exit(main())
