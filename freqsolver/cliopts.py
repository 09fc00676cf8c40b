"""The options the three command lines (``freqsolver``, ``timesim``, ``verify``) share, declared once.

One builder per option group, one type, help text and error message per option:

* :func:`add_system_options` -- ``--system FILE`` (a :class:`~pathlib.Path`, checked to be an
  existing file when the command line is parsed) and ``--set KEY=VALUE`` (repeatable, into
  ``args.sets``); :func:`system_from_args` turns them into a :class:`~freqsolver.params.System`.
* :func:`add_speed_option` -- ``--speed-kmh V``, a finite speed > 0 [km/h], checked when parsed.
* :func:`add_cluster_options` -- ``--scheduler`` or ``--workers N`` (a whole number >= 1),
  ``--resume`` and ``--no-progress`` of the Dask drivers.

A value refused when parsed exits 2 through argparse's own usage error,
``<prog> <command>: error: argument --speed-kmh: -1 is not allowed: a finite speed > 0 [km/h]``,
with the same words in every command; each command keeps its own default.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

from .errors import ModelInputError

__all__ = ["add_system_options", "add_speed_option", "add_cluster_options", "parse_sets", "system_from_args",
           "speed_kmh", "system_file", "whole_number"]

#: What ``--system`` means when it is not given, for the commands that start from the packaged baseline.
BASELINE = ("the packaged baseline (the paper's vehicle on the Zhai et al. (2004) track, German "
            "low-interference spectrum)")


def _refused(text: str, allowed: str) -> argparse.ArgumentTypeError:
    return argparse.ArgumentTypeError(f"{text} is not allowed: {allowed}")


def speed_kmh(text: str) -> float:
    """The argparse type of ``--speed-kmh``: a finite speed > 0 [km/h].

    Parameters
    ----------
    text : str
        The command-line word.

    Returns
    -------
    float
        The speed [km/h].

    Raises
    ------
    argparse.ArgumentTypeError
        Not a number, not finite or not > 0 (argparse: usage error, exit 2).
    """
    try:
        v = float(text)
    except ValueError:
        raise _refused(repr(text), "a finite speed > 0 [km/h], e.g. 250") from None
    if not (math.isfinite(v) and v > 0):
        raise _refused(text, "a finite speed > 0 [km/h], e.g. 250")
    return v


def whole_number(text: str) -> int:
    """The argparse type of ``--workers``: a whole number >= 1.

    Parameters
    ----------
    text : str

    Returns
    -------
    int

    Raises
    ------
    argparse.ArgumentTypeError
    """
    try:
        n = int(text)
    except ValueError:
        raise _refused(repr(text), "a whole number >= 1") from None
    if n < 1:
        raise _refused(text, "a whole number >= 1")
    return n


def system_file(text: str) -> Path:
    """The argparse type of ``--system``: an existing file (its content is checked when loaded).

    Parameters
    ----------
    text : str

    Returns
    -------
    Path

    Raises
    ------
    argparse.ArgumentTypeError
        No such file, or a folder.
    """
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: is a folder; a system TOML file is expected")
    if not p.exists():
        raise argparse.ArgumentTypeError(f"{text}: no such file (a system TOML file is expected)")
    return p


def add_system_options(p, *, default: str = BASELINE, of: str | None = None) -> None:
    """``--system FILE`` and ``--set KEY=VALUE`` (into ``args.system``, ``args.sets``).

    Parameters
    ----------
    p : argparse.ArgumentParser or argument group
    default : str
        What the command uses without ``--system`` (help text only; ``args.system`` is None then).
    of : str, optional
        What the file describes when it is not simply the system, e.g. ``"the true model"`` (help text).
    """
    of_ = f" of {of}" if of else ""
    p.add_argument("--system", metavar="FILE", type=system_file, default=None,
                   help=f"system TOML file{of_} (tables vehicle, track, contact, irregularity, layout; "
                        f"'include' allowed); default: {default}")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], dest="sets",
                   help=f"override one parameter{of_} by dotted key in SI units, e.g. track.fastener.k=1.2e8 "
                        "[N/m]; repeatable; applied after --system")


def add_speed_option(p, *, default: float | None = 250.0, when_none: str = "") -> None:
    """``--speed-kmh V`` (into ``args.speed_kmh``): a finite speed > 0 [km/h], checked when parsed.

    Parameters
    ----------
    p : argparse.ArgumentParser or argument group
    default : float or None
        The command's default [km/h].
    when_none : str
        With ``default=None``: what the command uses instead (help text), e.g. ``"the log's"``.
    """
    said = (f"{default:g} km/h" + (" (the paper's baseline)" if default == 250.0 else "")) if default is not None \
        else when_none
    p.add_argument("--speed-kmh", metavar="V", type=speed_kmh, default=default,
                   help=f"vehicle speed [km/h], finite and > 0; default: {said}")


def add_cluster_options(p: argparse.ArgumentParser, unit: str) -> None:
    """The Dask options of ``freqsolver sweep`` and ``verify campaign``: ``--scheduler`` or
    ``--workers``, ``--resume``, ``--no-progress``.

    Parameters
    ----------
    p : argparse.ArgumentParser
    unit : str
        What ``--resume`` skips, e.g. ``"chunks"`` or ``"tasks"``; the run is named from it.
    """
    g = p.add_mutually_exclusive_group()
    g.add_argument("--scheduler", default=None, metavar="tls://HOST:PORT",
                   help="submit to a running Dask scheduler (or give its scheduler JSON file); tls:// takes "
                        "its certificates from Dask's configuration (distributed.comm.tls.ca-file, "
                        ".client.cert, .client.key); tcp:// is unauthenticated: whoever reaches the port runs "
                        "code on the workers, so a non-loopback tcp:// address is warned about")
    g.add_argument("--workers", type=whole_number, default=None, metavar="N",
                   help="size of the local cluster, a whole number >= 1 (default: one process per core)")
    p.add_argument("--resume", action="store_true", help=f"continue in DIR, skipping finished {unit}")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def parse_sets(items) -> dict[str, str]:
    """Turn ``["a.b=1", ...]`` into ``{"a.b": "1"}`` (values are coerced by :func:`~freqsolver.params.load_system`).

    Parameters
    ----------
    items : iterable of str
        The ``--set`` arguments, each ``KEY=VALUE``; a repeated key keeps the last value.

    Returns
    -------
    dict of str to str

    Raises
    ------
    ModelInputError
        For an item without ``=`` or with an empty key or value.
    """
    out: dict[str, str] = {}
    for item in items:
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or not key or not value:
            raise ModelInputError("--set", item, "expected KEY=VALUE with a dotted parameter key, "
                                  "e.g. track.fastener.k=1.2e8")
        out[key] = value
    return out


def system_from_args(args):
    """The system of ``--system`` with the ``--set`` overrides applied.

    An ``irregularity.file`` named by ``--set`` that exists relative to the working directory is
    taken from there (the core resolves relative names against the system file's folder, then the
    packaged data).

    Parameters
    ----------
    args : argparse.Namespace
        With ``system`` (Path or None) and ``sets`` (list of str).

    Returns
    -------
    freqsolver.params.System
    """
    from .params import load_system

    sets = parse_sets(args.sets)
    fname = sets.get("irregularity.file")
    if fname and not Path(fname).is_absolute() and Path(fname).exists():
        sets["irregularity.file"] = str(Path(fname).resolve())
    return load_system(args.system, sets)
