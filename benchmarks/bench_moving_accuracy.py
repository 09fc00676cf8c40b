"""Accuracy of the moving-frame wavenumber quadrature (a benchmark, not a test: it asserts nothing).

    python benchmarks/bench_moving_accuracy.py                 # old = git main, 250 km/h
    python benchmarks/bench_moving_accuracy.py --old ebdb866 --speeds 100 250 300
    python benchmarks/bench_moving_accuracy.py --per-channel   # every channel's figures
    python benchmarks/bench_moving_accuracy.py --rail-model timoshenko

Compares the PSDs of all moving-frame channels (``solve(..., frame="moving")``,
2000 log-spaced frequencies 0.2-100 Hz, coupled, N = 0: what the baseline's
automatic choice picks; by

``solve_moving``: what ``solve`` calls, with a quadrature argument) of

- ``old``: the package at git revision ``--old`` (exported to a temporary
  directory and run in a subprocess), its default quadrature;
- ``new``: this tree, its default quadrature;

against two converged references, each run at N = 0 on a fixed grid:

- ``ref_old``: the old code at 864 nodes per zone (h = 0.012 rad/m, 4x the
  216 that its automatic rule picks) and 4 zones (Timoshenko: 6): the plain
  midpoint rule with the analytic ``kappa^-4`` tail, whose O(h^2) window end
  error is 16x below the old default's;
- ``ref_new``: this tree at 648 nodes per zone and 4 zones (Timoshenko: 6).

The two references come from different forms (with and without the subtracted
kernel), so their difference bounds the reference's own error. Per channel,
two figures: the largest ``|S - S_ref|`` over the peak of ``S_ref`` ("peak"),
and the largest ``|S - S_ref| / S_ref`` where ``S_ref`` exceeds 1e-3 of its
peak ("pointwise", away from the geometric-filter valleys).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
F = np.geomspace(0.2, 100.0, 2000)
VALLEY = 1e-3  # pointwise errors only where S_ref > VALLEY x peak


def worker(out: str, speed_kmh: float, per_zone: str, zones: str, n_harmonics: str, rail: str) -> None:
    """Solve with the importable ``freqsolver`` and save the PSDs of every moving channel to ``out``."""
    from freqsolver import load_system
    from freqsolver.moving import KappaQuadrature, solve_moving
    from freqsolver.moving_result import MOVING_CHANNELS

    q = KappaQuadrature(per_zone=per_zone if per_zone == "auto" else int(per_zone),
                        zones=zones if zones == "auto" else int(zones))
    N = n_harmonics if n_harmonics == "auto" else int(n_harmonics)
    system = load_system()
    if rail != "default":
        system = system.with_overrides({"track.rail_model": rail})
    r = solve_moving(system, speed_kmh / 3.6, F, n_harmonics=N, quadrature=q)  # solve() minus contact info
    psd = np.array([r.psd(c) for c in MOVING_CHANNELS])
    np.savez(out, psd=psd, channels=np.array(MOVING_CHANNELS), n=r.n_harmonics,
             per_zone=r.quadrature["per_zone"], err=r.quadrature["error"] or np.nan)


def run(tree: Path, out: Path, speed: float, per_zone="auto", zones="auto", n="auto", rail="default") -> dict:
    env = dict(os.environ, PYTHONPATH=str(tree))
    subprocess.run([sys.executable, __file__, "--worker", str(out), str(speed), str(per_zone), str(zones), str(n),
                    rail],
                   check=True, env=env, cwd=str(tree))
    d = np.load(out)
    return {k: d[k] for k in d.files}


def errors(S: np.ndarray, R: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per channel: max |S - R| / max R, and max |S - R| / R where R > VALLEY max R."""
    peak = np.max(np.abs(R), axis=1)
    d = np.abs(S - R)
    e_peak = np.max(d, axis=1) / peak
    mask = np.abs(R) > VALLEY * peak[:, None]
    e_pt = np.max(np.where(mask, d / np.where(mask, np.abs(R), 1.0), 0.0), axis=1)
    return e_peak, e_pt


def main(argv: list[str] | None = None) -> int:
    """Run the study and print the figures; returns the exit code (0)."""
    ap = argparse.ArgumentParser(description="Accuracy of the moving-frame kappa quadrature, old vs new.")
    ap.add_argument("--old", default="main", help="git revision of the previous implementation (default main)")
    ap.add_argument("--speeds", type=float, nargs="+", default=[250.0], help="speeds [km/h]")
    ap.add_argument("--per-channel", action="store_true", help="print every channel")
    ap.add_argument("--rail-model", default="default", help="track.rail_model override (e.g. timoshenko)")
    ap.add_argument("--worker", nargs=6, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        out, sp, pz, zn, n, rail = args.worker
        worker(out, float(sp), pz, zn, n, rail)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        old_tree = tmp / "old"
        old_tree.mkdir()
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", args.old, "freqsolver", "data"], check=True,
                              capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(old_tree)], input=arch, check=True)
        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", args.old], check=True,
                             capture_output=True, text=True).stdout.strip()
        for speed in args.speeds:
            rm = args.rail_model
            zr = 6 if rm == "timoshenko" else 4  # the Timoshenko default is N + 4 zones
            res = {
                "old": run(old_tree, tmp / "old.npz", speed, rail=rm),
                "new": run(ROOT, tmp / "new.npz", speed, rail=rm),
                "ref_old": run(old_tree, tmp / "ro.npz", speed, 864, zr, 0, rm),
                "ref_new": run(ROOT, tmp / "rn.npz", speed, 648, zr, 0, rm),
            }
            ch = res["new"]["channels"]
            print(f"\n{speed:.0f} km/h, rail {rm}, {F.size} f 0.2-100 Hz, {ch.size} channels; old = {args.old} ({rev}); "
                  f"N picked: old {int(res['old']['n'])}, new {int(res['new']['n'])}; grids (finest per zone): "
                  f"old {int(res['old']['per_zone'])}, new {int(res['new']['per_zone'])}; estimated error: "
                  f"old {float(res['old']['err']):.1e}, new {float(res['new']['err']):.1e}")
            table = {}
            for name in ("old", "new", "ref_new"):
                for ref in ("ref_old", "ref_new"):
                    if name != ref:
                        table[(name, ref)] = errors(res[name]["psd"], res[ref]["psd"])
            table[("new", "old")] = errors(res["new"]["psd"], res["old"]["psd"])
            print(f"  {'rule vs reference':22s} {'worst peak':>11s} {'median peak':>12s} {'worst pointwise':>16s} "
                  f"{'median pointwise':>17s}  worst channel (pointwise)")
            for (name, ref), (ep, et) in table.items():
                print(f"  {name + ' vs ' + ref:22s} {ep.max():11.2e} {np.median(ep):12.2e} {et.max():16.2e} "
                      f"{np.median(et):17.2e}  {ch[np.argmax(et)]}")
            for ref in ("ref_old", "ref_new"):
                (op, ot), (nwp, nwt) = table[("old", ref)], table[("new", ref)]
                live = op > 0  # the irregularity channels are exact in both
                worse = [f"{c} ({a:.1e} vs {b:.1e})" for c, a, b in zip(ch, nwp, op) if a > b]
                print(f"  against {ref}: new at least as accurate as old (peak / pointwise) in "
                      f"{np.sum(nwp <= op)} / {np.sum(nwt <= ot)} of {ch.size} channels; largest ratio new/old "
                      f"{np.max(nwp[live] / op[live]):.2f} / {np.max(nwt[live] / ot[live]):.2f}; "
                      f"worse (peak, new vs old): {', '.join(worse) or 'none'}")
            if args.per_channel:
                op, ot = table[("old", "ref_old")]
                nwp, nwt = table[("new", "ref_old")]
                print(f"  {'channel':28s} {'old peak':>10s} {'new peak':>10s} {'old pointw':>11s} {'new pointw':>11s}"
                      "   (vs ref_old)")
                for i, c in enumerate(ch):
                    print(f"  {str(c):28s} {op[i]:10.2e} {nwp[i]:10.2e} {ot[i]:11.2e} {nwt[i]:11.2e}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
