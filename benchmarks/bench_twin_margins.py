"""How long the fixed twin's finite track must be: its PSDs against a much longer one (prints; asserts nothing).

    python benchmarks/bench_twin_margins.py [--margins 6 8 10 12 15 20 30] [--reference 60]

The fixed model's matrices (vehicle, free-ended track of ``margin_bays`` bays beyond the outer wheels' bays,
the contact springs; `timesim.model.FixedModel`, 2 Hermite elements per bay as `timesim run`) are solved in the
frequency domain, ``(K - w^2 M + i w C) q = B_r e^{-i w x_j / v}`` (the four wheels' inputs with their delays,
unit irregularity), on 300 log-spaced frequencies 0.5-100 Hz and 149 up to 1000 Hz; every channel's
``|H|^2`` (its PSD per unit irregularity PSD) is compared with that of the reference length. A cheaper twin
(fewer coordinates) must not move these: issue 19 measured it before keeping the 15 bays.
"""

from __future__ import annotations

import argparse

import numpy as np
import scipy.sparse as sps
import scipy.sparse.linalg as spla

from freqsolver import load_system
from timesim.exudyn_model import IntegratorSettings
from timesim.model import FixedModel

V = 250 / 3.6  # [m/s]
F = np.concatenate([np.geomspace(0.5, 100, 300), np.geomspace(100, 1000, 150)[1:]])  # [Hz]


def responses(system, margin: int):
    """|H|^2 of every channel (nf, n_channels), the model's coordinate count and the channel names."""
    fm = FixedModel(system, IntegratorSettings(dt=2.5e-4), ne=2, margin_bays=margin)
    m = fm.track
    K, M, C = fm.K.tocsc(), sps.csc_matrix(m.M), sps.csc_matrix(m.C)
    xw = np.asarray(system.vehicle.wheel_x)
    Br = fm.B_r.toarray() if sps.issparse(fm.B_r) else np.asarray(fm.B_r)
    out = []
    for f in F:
        w = 2 * np.pi * f
        e = np.exp(-1j * w * xw / V)
        q = spla.spsolve((K - w * w * M + 1j * w * C).tocsc(), Br @ e)
        qo = q[fm.observe]
        out.append(np.concatenate([fm._A @ qo, fm._Af @ qo + fm._kj * e]))
    names = list(fm._motion) + [f"contact{j + 1}.force" for j in range(4)]
    return np.abs(np.array(out)) ** 2, m.n, names


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--margins", type=int, nargs="+", default=[6, 8, 10, 12, 15, 20, 30])
    ap.add_argument("--reference", type=int, default=60)
    a = ap.parse_args(argv)
    system = load_system()
    ref, n_ref, names = responses(system, a.reference)
    lo = F <= 100.0
    print(f"reference: {a.reference} margin bays, {n_ref} coordinates; |PSD ratio - 1| per channel, then over channels")
    for mg in a.margins:
        h, n, _ = responses(system, mg)
        r = np.abs(h / ref - 1)
        e_lo, e_hi = r[lo].max(0), r[~lo].max(0)
        i = int(np.argmax(e_lo))
        print(f"margin {mg:3d} bays, {n:4d} coordinates: 0.5-100 Hz largest {e_lo.max():.2e} ({names[i]}), "
              f"median channel {np.median(e_lo):.1e}; 100-1000 Hz largest {e_hi.max():.2e}")


if __name__ == "__main__":
    main()
