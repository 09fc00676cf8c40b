"""The ``verify`` command line (placeholder until the verify package is written)."""

from __future__ import annotations

import argparse
import sys

__all__ = ["main"]


def main(argv=None) -> int:
    """Parse the arguments and report that ``verify`` is not implemented yet.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        1 (not implemented); 0 for ``--help``; 2 for usage errors.
    """
    parser = argparse.ArgumentParser(
        prog="verify",
        description="verify: not implemented yet (tracked in the verify issue). This placeholder "
                    "accepts any arguments and exits with code 1 without writing anything.")
    try:
        parser.parse_known_args(argv)
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else 0
    print("verify: not implemented yet (tracked in the verify issue)", file=sys.stderr)
    return 1
