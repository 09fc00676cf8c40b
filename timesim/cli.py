"""The ``timesim`` command line: run the Exudyn twin, recover partial logs, inspect logs."""

from __future__ import annotations

import argparse
import errno
import sys
from pathlib import Path

from freqsolver.cliopts import add_speed_option, add_system_options, system_from_args
from freqsolver.cliutil import HelpFormatter as _Formatter
from freqsolver.cliutil import run_cli
from freqsolver.errors import ModelInputError

__all__ = ["main", "build_parser"]

PROG = "timesim"

_EPILOG = """examples:
  timesim run --mode fixed --speed-kmh 250 --duration 60 --out run.mcap
  timesim run --mode moving --duration 20 --seed 7 --set track.fastener.k=1.2e8 --out moving.mcap
  timesim recover run.mcap.part --out run.mcap
  timesim info run.mcap
  timesim export run.mcap --out run.csv                  # or run.parquet
  timesim import other_tool.csv --speed-kmh 250 --method gaussian --out other.mcap

Units: SI everywhere except --speed-kmh. The log holds every channel of the
project vocabulary (see `freqsolver channels`) that exists in the mode, as
topics signals/<channel>; docs/mcap-format.md describes the file.
"""


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``timesim``."""
    p = argparse.ArgumentParser(prog=PROG, formatter_class=_Formatter, epilog=_EPILOG,
                                description="Time-domain twin of the vehicle-track system (Exudyn), "
                                            "driven by irregularity samples synthesised from the same spectrum "
                                            "as freqsolver, every signal logged to MCAP.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", formatter_class=_Formatter, help="simulate and log one run",
                       description="Simulate ramp + settle + duration seconds and log the last `duration` "
                                   "seconds of every channel to an MCAP file (written as FILE.part, renamed "
                                   "when complete).")
    r.add_argument("--mode", choices=("fixed", "moving"), default="fixed",
                   help="fixed: the vehicle stands, the irregularity moves under it (freqsolver's assumption); "
                        "moving: the vehicle travels on a ring track")
    add_system_options(r)
    add_speed_option(r)
    r.add_argument("--duration", type=float, default=60.0, help="logged duration [s]")
    r.add_argument("--fs", type=float, default=2000.0, help="log sample rate [Hz]")
    r.add_argument("--dt", type=float, default=None,
                   help="integration step [s] (default: 1/(k fs) <= 2.5e-4 s, k whole)")
    r.add_argument("--seed", type=int, default=1, help="seed of the irregularity synthesis")
    r.add_argument("--method", choices=("random_phase", "gaussian"), default="random_phase",
                   help="irregularity synthesis: deterministic amplitudes with random phases, or Gaussian amplitudes")
    r.add_argument("--fmin", type=float, default=0.5, help="lower edge of the band of interest [Hz]")
    r.add_argument("--fmax", type=float, default=100.0, help="upper edge of the band of interest [Hz]")
    r.add_argument("--ramp", type=float, default=1.0, help="fade-in of the irregularity [s]")
    r.add_argument("--settle", type=float, default=2.0, help="settling time after the fade-in, not logged [s]")
    r.add_argument("--elements-per-bay", type=int, default=2, help="Hermite rail elements per sleeper bay")
    r.add_argument("--ring-bays", type=int, default=60, help="ring length in bays (moving mode)")
    r.add_argument("--margin-bays", type=int, default=15, help="free track beyond the outer wheels (fixed mode)")
    r.add_argument("--contact", default="linear", metavar="linear|hertz",
                   help="wheel-rail contact: linear spring kh (the paper's) or Hertz with loss of contact")
    r.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    r.add_argument("--force", action="store_true",
                   help="replace an existing RUN.mcap (once the new run is complete) and discard a stale RUN.mcap.part")
    r.add_argument("--out", required=True, metavar="RUN.mcap", help="output MCAP file")

    rc = sub.add_parser("recover", formatter_class=_Formatter, help="rebuild an indexed file from a partial log",
                        description="Scan a partial (killed) log linearly and write a valid, indexed MCAP "
                                    "file with every complete chunk; its run_end record says status = recovered.")
    rc.add_argument("part", metavar="PART", help="the partial file (e.g. run.mcap.part)")
    rc.add_argument("--out", default=None, metavar="FILE", help="output file (default: PART without .part)")

    inf = sub.add_parser("info", formatter_class=_Formatter, help="summarise a log",
                         description="Print a log's run metadata, its channels with sample counts, and whether it is partial.")
    inf.add_argument("log", metavar="RUN.mcap")

    im = sub.add_parser("import", formatter_class=_Formatter, help="convert a CSV/Parquet time history to a log",
                        description="Read a table with a 'time [s]' column and columns '<channel> [<unit>]' "
                                    "(docs/import-format.md), check it, and write it as a railvib-signals/1 MCAP "
                                    "log that `verify compare` reads. Options fill in run facts the file lacks.")
    im.add_argument("table", metavar="FILE", help="FILE.csv, FILE.parquet or FILE.pq")
    im.add_argument("--mode", choices=("fixed", "moving"), default=None, help="run mode (default: the file's, else fixed)")
    add_speed_option(im, default=None, when_none="the table's own, if it states one")
    im.add_argument("--method", choices=("random_phase", "gaussian"), default=None,
                    help="irregularity synthesis of the run (a measurement: gaussian)")
    add_system_options(im, of="the run", default="the table's own, if it names one (--set alone: the packaged "
                       "baseline with the overrides)")
    im.add_argument("--out", required=True, metavar="RUN.mcap", help="output MCAP file")

    ex = sub.add_parser("export", formatter_class=_Formatter, help="write a log's channels as CSV or Parquet",
                        description="Write every channel of a log (or --channels) as a table with a 'time [s]' "
                                    "column, in the layout `timesim import` reads back bit for bit.")
    ex.add_argument("log", metavar="RUN.mcap")
    ex.add_argument("--channels", default=None, metavar="A,B,...", help="channels to export (default: all)")
    ex.add_argument("--out", required=True, metavar="FILE", help="FILE.csv or FILE.parquet")
    return p


def _cmd_run(args) -> int:
    from .run import RunConfig, run

    _check_run_out(args)

    system = system_from_args(args)  # --speed-kmh is checked when parsed (freqsolver.cliopts)
    cfg = RunConfig(mode=args.mode, speed=args.speed_kmh / 3.6, duration=args.duration, fs=args.fs, dt=args.dt,
                    seed=args.seed, method=args.method, f_band=(args.fmin, args.fmax), ramp=args.ramp,
                    settle=args.settle, ne=args.elements_per_bay, ring_bays=args.ring_bays,
                    margin_bays=args.margin_bays, contact=args.contact)
    if args.elements_per_bay < 1:
        raise ModelInputError("--elements-per-bay", args.elements_per_bay, "must be >= 1")
    summary = run(system, cfg, args.out, progress=not args.no_progress)
    print(f"wrote {summary.path}: mode {cfg.mode}, {summary.samples} samples x {len(summary_channels(summary))} channels "
          f"at {cfg.fs:g} Hz, {summary.n_dof} DOF, {summary.simulated:.2f} s simulated in {summary.wall:.1f} s "
          f"({summary.seconds_per_simulated_second:.3f} s per simulated s)")
    return 0


def _check_run_out(args) -> None:
    """An existing log is not replaced without --force (the user's data), a stale .part never silently."""
    from freqsolver.io import part_path

    out = Path(args.out)
    if out.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder; the log file (.mcap) goes here", str(out))
    if out.exists() and not args.force:
        raise ModelInputError("--out", str(out), "exists (a log of an earlier run): --force replaces it once the new "
                              "run is complete, or choose another --out")
    part = part_path(out)
    if part.exists():
        if not args.force:
            raise ModelInputError("--out", str(out), f"{part} exists: a partial log of an earlier run; "
                                  f"`timesim recover {part}` makes it readable, --force discards it")
        part.unlink()
        print(f"{PROG}: --force: discarded {part}", file=sys.stderr)


def summary_channels(summary):
    """Channels of a run's mode."""
    from .model import FIXED_CHANNELS
    from .moving import MOVING_CHANNELS

    return FIXED_CHANNELS if summary.config.mode == "fixed" else MOVING_CHANNELS


def _cmd_recover(args) -> int:
    from .mcaplog import recover

    rep = recover(args.part, args.out)
    total = sum(rep.messages.values()) if hasattr(rep, "messages") else 0
    print(f"recovered {rep.path}: {total} messages from {getattr(rep, 'chunks', '?')} complete chunks "
          f"(last time {rep.last_time_ns / 1e9:.3f} s)")
    return 0


def _cmd_info(args) -> int:
    from .mcaplog import read_log

    log = read_log(args.log, require_run=False)  # another program's log has no run record: say so, still list it
    md = log.metadata
    if not md:
        print(f"{args.log}: no run metadata: a log written by another program (`verify compare` needs "
              f"--speed-kmh for it; docs/import-format.md)")
    print(f"{args.log}: format {md.get('format', '?')}, mode {md.get('mode', '?')}, "
          f"speed {md.get('speed_kmh', '?')} km/h, seed {md.get('seed', '?')}, "
          f"contact {md.get('contact_law', 'linear')}, {'PARTIAL' if log.partial else 'complete'}")
    for name in log.channels:
        sig = log.signal(name)
        print(f"  {name:24s} {sig.values.size:8d} samples  dt {sig.dt_ns} ns  [{log.units.get(name, '')}]")
    return 0


def _cmd_import(args) -> int:
    from .importer import import_table
    from .mcaplog import read_log

    system = system_from_args(args) if (args.system or args.sets) else None
    out = import_table(args.table, args.out, mode=args.mode, speed_kmh=args.speed_kmh, method=args.method,
                       system=system)
    log = read_log(out)
    s = log.signal(log.channels[0])
    print(f"wrote {out}: {len(log.channels)} channels x {s.values.size} samples at {s.fs_hz:g} Hz "
          f"from {args.table}")
    return 0


def _cmd_export(args) -> int:
    from .importer import export_log

    chans = [c.strip() for c in args.channels.split(",") if c.strip()] if args.channels else None
    print(f"wrote {export_log(args.log, args.out, chans)}")
    return 0


_COMMANDS = {"run": _cmd_run, "recover": _cmd_recover, "info": _cmd_info, "import": _cmd_import,
             "export": _cmd_export}


def main(argv=None) -> int:
    """Run the ``timesim`` command.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        0 success, 1 a file could not be read or written, 2 bad input.
    """
    # a missing or corrupt log (LogFormatError is a ValueError) is bad input, exit 2
    return run_cli(build_parser(), _COMMANDS, PROG, argv,
                   input_errors=(FileNotFoundError, FileExistsError, ValueError))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
