"""Regenerate the golden regression data ``data/golden_baseline.npz``.

Run it only when the physics or the baseline parameters change on purpose::

    python scripts/make_golden.py

and commit the new file together with the change that caused it, saying why
in the commit message. ``verify regress`` (and ``tests/freqsolver/test_golden.py``)
compare the current solver with this file; what it holds is defined in
``verify/regress.py``.

The file holds
``f``                  frequencies [Hz], shape (400,)
``<coupling>|<name>``  one-sided PSD of channel ``name`` [unit^2/Hz] for
                       coupling ``coupled`` or ``independent``
``channels``, ``couplings``  the string arrays naming them
``speed_kmh``          speed [km/h]
``params_toml``        ``load_system().to_toml()``: the resolved baseline parameters
``command``            how the file was made
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
DEFAULT_OUT = REPO / "data" / "golden_baseline.npz"


def write_atomic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Write an npz file so a reader never sees a half-written one.

    Parameters
    ----------
    path : Path
        Destination file.
    arrays : dict of str to ndarray
        Arrays to store (no object arrays: the test loads with ``allow_pickle=False``).
    """
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".part")
    try:
        with os.fdopen(fd, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the file normal permissions
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code.

    Parameters
    ----------
    argv : list of str, optional
        Arguments (default: ``sys.argv[1:]``).
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"output file (default {DEFAULT_OUT.relative_to(REPO)})")
    args = ap.parse_args(argv)
    from verify.regress import CHANNELS, COUPLINGS, FREQUENCIES, compute_baseline

    arrays = compute_baseline()  # the one definition of what the golden file holds
    write_atomic(args.out, arrays)
    print(f"wrote {args.out} ({args.out.stat().st_size / 1024:.1f} kB, {len(CHANNELS)} channels x "
          f"{len(COUPLINGS)} couplings, {FREQUENCIES.size} frequencies)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
