"""The ``verify`` command line: the cross-validation harness's front door."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from freqsolver.cliopts import add_cluster_options, add_speed_option, add_system_options, system_from_args
from freqsolver.cliutil import HelpFormatter as _Formatter
from freqsolver.cliutil import run_cli
from freqsolver.errors import ModelInputError
from freqsolver.io import make_folder, output_folder
from freqsolver.interrupt import Interrupted
from freqsolver.params import load_system

__all__ = ["main", "build_parser"]

PROG = "verify"

_EPILOG = """examples:
  verify run --out results                 # baseline, 250 km/h, fixed + moving (~2 min on 2 cores)
  verify run --mode fixed --duration 30 --seed 3 --set track.fastener.c=1.2e5 --out r2
  verify compare results/fixed.mcap --out again
  verify compare simpack.csv --speed-kmh 250 --method gaussian --out theirs   # another tool's log
  verify report results
  verify view results/fixed.mcap --save fixed.rrd
  verify paper --out paper
  verify regress
  verify campaign smoke.toml --out camp --workers 2
  verify power --out power                 # detection power: which wrong references fail (docs/verify.md)
  verify audit --out aud                   # what each idealisation costs, and the twin run both ways (docs/audit.md)
  verify campaign paper.toml --out camp --scheduler tls://10.0.0.5:8786 --resume   # docs/campaign.md: Security

Exit codes: 0 success (every mode's validation passed: fixed against the
stationary spectra, moving against the moving-frame spectra), 1 validation or
regression failed, 2 bad input.
"""


def _exit_code(summary: dict) -> int:
    """0 when every compared mode passed (``summary["exit"]``), else 1."""
    return 0 if all(summary["exit"].values()) else 1


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``verify``."""
    p = argparse.ArgumentParser(prog=PROG, formatter_class=_Formatter, epilog=_EPILOG,
                                description="Cross-validate the frequency-domain solver against the Exudyn time-domain "
                                            "twin: Welch PSDs of the logged signals against the analytic spectra, "
                                            "with confidence intervals, a report, a Rerun recording and a verdict.")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")
    r = sub.add_parser("run", formatter_class=_Formatter, help="run both solvers and compare (the main job)",
                       description="Solve the spectra, simulate the twin, compare, and write DIR/ with the MCAP "
                                   "log(s), report.html, summary.json, spectra.npz and recording.rrd.")
    add_system_options(r)
    add_speed_option(r)
    r.add_argument("--mode", choices=("fixed", "moving", "both"), default="both", help="time-model mode(s)")
    r.add_argument("--duration", type=float, default=None,
                   help="logged duration per mode [s] (default: fixed 60, moving 20)")
    r.add_argument("--seed", type=int, default=1, help="irregularity seed")
    r.add_argument("--method", choices=("random_phase", "gaussian"), default="random_phase", help="synthesis method")
    r.add_argument("--fmin", type=float, default=1.0, help="lowest compared frequency [Hz]")
    r.add_argument("--fmax", type=float, default=80.0, help="highest compared frequency [Hz]")
    r.add_argument("--confidence", type=float, default=0.99, help="per-band confidence level")
    r.add_argument("--contact", choices=("linear", "hertz"), default="linear",
                   help="wheel-rail contact of the twin: the paper's linear spring, or Hertz with loss of contact "
                        "(judged against the linear and the equivalent-linearised spectra, and on running safety)")
    r.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    r.add_argument("-v", "--verbose", action="store_true",
                   help="print every channel's row and the full moving-vs-fixed statements (default: counts, and "
                        "the channels that failed or are marginal)")
    r.add_argument("--no-progress", action="store_true", help="no progress bars")
    r.add_argument("--resume", action="store_true",
                   help="continue in DIR: reuse the complete logs made with the same settings, recompute the "
                        "incomplete ones (same seed: the same samples bit for bit)")
    r.add_argument("--force", action="store_true",
                   help="start afresh in DIR, replacing its logs (a recovered log is moved aside, never deleted)")
    r.add_argument("--out", default="verify-results", metavar="DIR", help="results folder")

    c = sub.add_parser("compare", formatter_class=_Formatter, help="compare existing log(s), ours or another tool's",
                       description="The same comparison for existing logs: railvib MCAP logs, MCAP files of "
                                   "another program that follow docs/mcap-format.md, or CSV/Parquet time "
                                   "histories (docs/import-format.md; imported to DIR/<name>.imported.mcap). "
                                   "The system, speed, seed and synthesis method come from each file's run "
                                   "metadata; the options below supply (and override) them.")
    c.add_argument("logs", nargs="+", metavar="LOG", help="RUN.mcap, FILE.csv or FILE.parquet")
    add_system_options(c, of="the run", default="the log's, else the packaged baseline")
    add_speed_option(c, default=None, when_none="the log's")
    c.add_argument("--method", choices=("random_phase", "gaussian"), default=None,
                   help="irregularity synthesis of the run (default: the log's, else gaussian, right for a measurement)")
    c.add_argument("--mode", choices=("fixed", "moving"), default=None, help="mode of the run (default: the log's, else fixed)")
    c.add_argument("--confidence", type=float, default=0.99, help="per-band confidence level")
    c.add_argument("--fmin", type=float, default=1.0, help="lowest compared frequency [Hz]")
    c.add_argument("--fmax", type=float, default=80.0, help="highest compared frequency [Hz]")
    c.add_argument("--no-rrd", action="store_true", help="skip the Rerun recording")
    c.add_argument("-v", "--verbose", action="store_true", help="print every channel's row (default: counts and "
                                                                 "the channels that failed or are marginal)")
    c.add_argument("--out", default=None, metavar="DIR", help="results folder (default: next to the first log)")

    rp = sub.add_parser("report", formatter_class=_Formatter, help="rebuild report.html from saved results")
    rp.add_argument("dir", metavar="DIR")

    v = sub.add_parser("view", formatter_class=_Formatter, help="write a Rerun recording of a log (and open the viewer)")
    v.add_argument("log", metavar="RUN.mcap")
    v.add_argument("--save", default=None, metavar="FILE.rrd", help="where to write the recording")

    pa = sub.add_parser("paper", formatter_class=_Formatter, help="reproduce the paper's Figs 4-9 and check its claims")
    pa.add_argument("--out", default="paper", metavar="DIR", help="output folder")
    pa.add_argument("--frame", choices=("stationary", "moving"), default="stationary",
                    help="'moving': evaluate the claims on the moving vehicle (freqsolver.moving: one moving-frame "
                         "solve per case) and "
                         "write frame_changes.csv: which claims change against the stationary vehicle; "
                         "default %(default)s")

    rg = sub.add_parser("regress", formatter_class=_Formatter, help="compare fresh results with the golden data",
                        description="Solve the baseline and compare it with data/golden_baseline.npz, run the short "
                                    "fixed and moving golden runs and compare their band powers, RMS values and "
                                    "verdicts with data/golden_runs.json; exit 1 on a difference.")
    rg.add_argument("--only", choices=("baseline", "runs"), default=None,
                    help="check only the frequency baseline (~1 s) or only the runs (~15 s)")

    cb = sub.add_parser("calibrate", formatter_class=_Formatter,
                        help="measure the band intervals' coverage on synthetic logs (no twin)",
                        description="Measure how often the band intervals of `verify compare` contain the true band "
                                    "power, on synthetic logs made by the project's own irregularity synthesis through "
                                    "known transfer functions (verify/calibrate.py: the identity and 1-DOF oscillators "
                                    "at 3 Hz / 5 % and 40 Hz / 2 %; 256 Hz, third-octave bands of 1-80 Hz). For each "
                                    "synthesis method, record length and nominal level, the measured coverage per band "
                                    "group (Welch bins per band: <=5, 6-20, >20) with its 95 % Clopper-Pearson "
                                    "interval; 'ok' when the nominal level lies inside it. Then every other figure with an "
                                    "interval (verify/calibrate_figures.py: RMS, Wb RMS, Cc P95, maxima by Vanmarcke, "
                                    "crossing counts, line amplitudes), the same way. Writes DIR/calibration.csv, "
                                    "DIR/figures.csv and prints the tables. Exit 0 (a measurement, not a gate).",
                        epilog="examples:\n  verify calibrate --records 1000 --out cal          # the table of docs/verify.md\n"
                               "  verify calibrate --records 200 --durations 20 --method random_phase --tail chi2")
    cb.add_argument("--records", type=int, default=400, metavar="N",
                    help="synthetic records per channel and cell (3 channels; trials = 3 N x bands of the group)")
    cb.add_argument("--seed", type=int, default=0, help="seed (each method and length draws its own stream)")
    cb.add_argument("--method", choices=("both", "random_phase", "gaussian"), default="both", help="synthesis method(s)")
    cb.add_argument("--durations", type=float, nargs="+", default=[10.0, 20.0, 60.0], metavar="S",
                    help="record lengths [s]")
    cb.add_argument("--levels", type=float, nargs="+", default=[0.90, 0.99, 0.999], metavar="P",
                    help="nominal two-sided levels")
    cb.add_argument("--tail", choices=("pearson3", "chi2"), default="pearson3",
                    help="random-phase interval shape: the harness's three-moment Pearson III, or the two-moment "
                         "chi-square it replaced (Gaussian logs always use the chi-square)")
    cb.add_argument("--no-figures", action="store_true", help="band powers only (no RMS, maxima, lines, Cc P95)")
    cb.add_argument("--fits", type=int, default=200, metavar="N", help="records per channel for the line figures")
    cb.add_argument("--no-progress", action="store_true", help="no progress line")
    cb.add_argument("--out", default=".", metavar="DIR", help="folder for calibration.csv and figures.csv")

    au = sub.add_parser("audit", formatter_class=_Formatter,
                        help="what each idealisation costs, predicted and measured by the twin run both ways",
                        description="The idealisation audit (freqsolver audit) at one speed, and the twin's check of "
                                    "the three idealisations it can run both ways, each pair on the same irregularity: "
                                    "Euler-Bernoulli against Timoshenko rail elements (fixed), the linear spring against "
                                    "Hertz with loss of contact (fixed), the fixed against the moving mode. Per channel "
                                    "and third-octave band: the predicted change 10 log10(P_idealised / P_reference) of "
                                    "the twin's own models beside the measured one with its interval (paired segments, "
                                    "delete-a-block jackknife; moving vs fixed: the F interval of verify run). Writes "
                                    "DIR/twin_audit.csv, twin_audit.json, audit.csv, audit.png and the logs (reused "
                                    "with --resume). About 2 min at the defaults on 2 cores. Exit 0 (a measurement).",
                        epilog="examples:\n  verify audit --out aud\n"
                               "  verify audit --speed-kmh 300 --checks euler_bernoulli_rail --duration 80 --out aud300\n"
                               "  verify audit --irregularity-scale 36 --checks linear_contact --out aud-rough")
    add_system_options(au)
    add_speed_option(au)
    au.add_argument("--checks", default="euler_bernoulli_rail,linear_contact,stationary_frame",
                    help="comma-separated idealisations the twin checks")
    au.add_argument("--duration", type=float, default=60.0, help="logged duration of the fixed runs [s]")
    au.add_argument("--moving-duration", type=float, default=20.0, help="logged duration of the moving run [s]")
    au.add_argument("--irregularity-scale", type=float, default=1.0,
                    help="irregularity level of every run: the system's spectrum times this")
    au.add_argument("--seed", type=int, default=1, help="irregularity seed (shared by every run)")
    au.add_argument("--method", choices=("random_phase", "gaussian"), default="random_phase", help="synthesis method")
    au.add_argument("--fmin", type=float, default=1.0, help="lowest band centre [Hz]")
    au.add_argument("--fmax", type=float, default=80.0, help="highest band centre [Hz]")
    au.add_argument("--confidence", type=float, default=0.99, help="confidence of the intervals")
    au.add_argument("--no-progress", action="store_true", help="no progress bars")
    au.add_argument("--resume", action="store_true", help="reuse the complete logs made with the same settings in DIR")
    au.add_argument("--out", required=True, metavar="DIR", help="results folder")

    pw = sub.add_parser("power", formatter_class=_Formatter,
                        help="detection power: how often verify fails a run against a reference with a known error",
                        description="Simulate the twin once per seed at the true model (the longest record length; "
                                    "shorter records are its first seconds), judge each log with the verdict of "
                                    "`verify compare` against references with seeded errors (a key of the system "
                                    "scaled, the track coupling off, the stationary frame for a moving log; each "
                                    "only a frequency-domain solve) and against the true model (false alarms), and "
                                    "write DIR/power.csv and DIR/power_table.json: per error, magnitude and length "
                                    "the failure rate with its 95 % Clopper-Pearson interval, and the smallest error "
                                    "of each kind caught. See verify/power.py and docs/verify.md. Exit 0 (a "
                                    "measurement, not a gate).",
                        epilog="examples:\n  verify power --out power                      # data/campaigns/power.toml\n"
                               "  verify power --seeds 4 --moving-seeds 0 --out quick\n"
                               "  verify power power.toml --out power --publish   # also data/power_table.json "
                               "(the report's footer)")
    pw.add_argument("power", metavar="POWER.toml", nargs="?", default="power.toml",
                    help="power file (or a packaged name)")
    add_system_options(pw, of="the true model")
    pw.add_argument("--seeds", type=int, default=None, metavar="N", help="fixed-mode seeds (default: the file's)")
    pw.add_argument("--moving-seeds", type=int, default=None, metavar="N",
                    help="moving-mode seeds; 0 leaves the moving mode out (default: the file's)")
    pw.add_argument("--lengths", type=float, nargs="+", default=None, metavar="S",
                    help="record lengths [s] (default: the file's)")
    pw.add_argument("--records", choices=("truncated", "own"), default=None,
                    help="'truncated': the shorter records are the first seconds of the longest log (cheap; for "
                         "random-phase logs a lower bound of the power); 'own': a twin run per length (what a "
                         "verify run of that length logs; costs the sum of the lengths); default: the file's")
    pw.add_argument("--keep-logs", action="store_true", help="keep the twin logs in DIR/logs/")
    pw.add_argument("--publish", action="store_true",
                    help="also write the table to the packaged data/power_table.json, which the report quotes")
    pw.add_argument("--no-progress", action="store_true", help="no progress line")
    pw.add_argument("--out", required=True, metavar="DIR", help="results folder (continues what it holds)")

    ca = sub.add_parser("campaign", formatter_class=_Formatter, help="many runs on Dask: cases x speeds x modes x seeds",
                        description="Expand a campaign file into tasks (one time-domain run + its comparison each), "
                                    "run them on Dask and write DIR/tasks/<hash>.json, campaign.parquet, summary.json "
                                    "and campaign.html (pass rates, moving-vs-fixed departure, calibration). "
                                    "Packaged campaigns: smoke, paper, speeds, calibration (data/campaigns/). "
                                    "See docs/campaign.md.")
    ca.add_argument("campaign", metavar="CAMPAIGN.toml", help="campaign file (or a packaged name, e.g. smoke.toml)")
    ca.add_argument("--out", required=True, metavar="DIR", help="results folder")
    add_cluster_options(ca, "tasks")
    return p


def _check_common(args) -> None:
    if not (0.5 <= args.confidence < 1):
        raise ModelInputError("--confidence", args.confidence, "must be in [0.5, 1)")
    if not (0 < args.fmin < args.fmax):
        raise ModelInputError("--fmin/--fmax", (args.fmin, args.fmax), "need 0 < fmin < fmax (Hz)")


def _cmd_run(args) -> int:
    from .pipeline import VerifyConfig, run_verification, summary_text
    from .welch import check_record_length

    _check_common(args)  # --speed-kmh is checked when parsed (freqsolver.cliopts)
    system = system_from_args(args)
    modes = ("fixed", "moving") if args.mode == "both" else (args.mode,)
    durations = {"fixed": 60.0, "moving": 20.0}
    if args.duration is not None:
        if not args.duration > 0:
            raise ModelInputError("--duration", args.duration, "must be > 0 (s)")
        durations = {m: args.duration for m in durations}
    if args.resume and args.force:
        raise ModelInputError("--resume/--force", "both", "give one: --resume reuses complete logs, --force starts afresh")
    for m in modes:
        check_record_length(durations[m], args.fmin, field="--duration")
    cfg = VerifyConfig(speed=args.speed_kmh / 3.6, modes=modes, durations=durations, seed=args.seed, method=args.method,
                       f_range=(args.fmin, args.fmax), confidence=args.confidence, rrd=not args.no_rrd,
                       progress=not args.no_progress, resume=args.resume, force=args.force, contact=args.contact)
    try:
        summary = run_verification(system, cfg, args.out)
    except Interrupted as exc:
        for m in modes:
            if (Path(args.out) / f"{m}.mcap").exists():
                exc.keep(f"{Path(args.out) / f'{m}.mcap'} (complete)")
        again = [a for a in args.argv if a not in ("--resume", "--force")]
        exc.keep(f"continue with: verify {' '.join(shlex.quote(a) for a in again)} --resume")
        raise
    print(summary_text(summary, verbose=args.verbose))
    logs = ", ".join(f"{m}.mcap" for m in modes)
    print(f"results in {args.out}/ ({logs}, report.html, summary.json, spectra.npz{', recording.rrd' if cfg.rrd else ''})")
    return _exit_code(summary)


def _cmd_compare(args) -> int:
    from timesim.importer import load_log

    from .pipeline import compare_logs, finish, summary_text, system_from_log
    from .welch import check_record_length

    _check_common(args)
    for p in args.logs:
        _check_input_file(p)
    out = Path(args.out) if args.out else Path(args.logs[0]).resolve().parent
    facts = {"mode": args.mode, "speed_kmh": args.speed_kmh, "method": args.method,
             "system": system_from_args(args) if (args.system or args.sets) else None}
    with output_folder(out) as out:  # a failure removes what this command put there (copies, imports)
        logs = {}
        for p in args.logs:
            log = load_log(p, out_dir=out, **facts)
            if "speed_mps" not in log.metadata:
                raise ModelInputError("--speed-kmh", None, f"{p} states no speed (no run metadata): give the run's speed")
            if "system_toml" not in log.metadata:
                print(f"{PROG}: note: {p} names no system: comparing with the packaged baseline (give --system)",
                      file=sys.stderr)
            if log.partial:  # a recovered or cut log: its channels end at different samples
                try:
                    log = log.common_span()
                except ValueError as exc:
                    raise ModelInputError("LOG", p, f"nothing to compare: {exc}") from None
            sig = log.signal(log.channels[0])
            if log.partial:
                print(f"{PROG}: note: {p} is partial ({log.reason}): comparing the {sig.values.size / sig.fs_hz:.3f} s "
                      f"that every channel holds", file=sys.stderr)
            check_record_length(sig.values.size / sig.fs_hz, args.fmin, fs=sig.fs_hz, field=f"LOG {p}")
            mode = log.metadata.get("mode", "fixed")
            if mode in logs:
                raise ModelInputError("logs", p, f"two logs of mode {mode!r}; give at most one per mode")
            logs[mode] = log
        first = next(iter(logs.values()))
        system = system_from_log(first) if "system_toml" in first.metadata else load_system()
        speed = float(first.metadata["speed_mps"])
        method = first.metadata.get("synthesis", "gaussian")
        ne = int(first.metadata.get("elements_per_bay", 2))
        cmp = compare_logs(logs, system, speed, f_range=(args.fmin, args.fmax), confidence=args.confidence,
                           method=method, ne=ne)
        for mode, log in logs.items():  # the report and recording refer to the logs by name inside DIR
            target = out / Path(log.path).name
            if Path(log.path).resolve() != target.resolve():
                import shutil

                shutil.copyfile(log.path, target)
        summary = finish(out, system, speed, first.metadata.get("seed"), method, cmp, {}, rrd=not args.no_rrd,
                         timings={}, logs=logs)
    print(summary_text(summary, verbose=args.verbose))
    return _exit_code(summary)


def _check_input_file(p: str) -> None:
    """A log given on the command line: an existing, non-empty file that fits in memory."""
    import errno
    import os

    from timesim.sizing import available_memory

    path = Path(p)
    if path.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder; a log file (.mcap, .csv, .parquet) is expected", p)
    if not path.exists():
        raise FileNotFoundError(errno.ENOENT, "no such file", p)
    size = path.stat().st_size
    if size == 0:
        raise ModelInputError("LOG", p, "the file is empty")
    if not os.access(path, os.R_OK):
        raise PermissionError(errno.EACCES, "cannot be read (permission denied)", p)
    mem = available_memory()
    if 3.0 * size > mem:  # the comparison holds about 3x the log (timesim.sizing)
        raise ModelInputError("LOG", p, f"a {size / 1e9:.3g} GB log needs about {3 * size / 1e9:.3g} GB of memory "
                              f"to compare; {mem / 1e9:.3g} GB are available")


def _cmd_report(args) -> int:
    from .report import build_report

    d = Path(args.dir)
    if not (d / "summary.json").exists():
        raise ModelInputError("DIR", str(d), "must contain summary.json (from `verify run`, `compare` or `paper`)")
    print(f"wrote {build_report(d)}")
    return 0


def _cmd_view(args) -> int:
    from .rerunlog import view

    print(f"wrote {view(args.log, save=args.save)}")
    return 0


def _cmd_paper(args) -> int:
    from .paper import Claim, changes_table_text, claims_table_text, write_paper
    from .pipeline import FORMAT, write_outputs
    from .report import build_report

    out = make_folder(args.out)
    paper = write_paper(out, frame=args.frame)
    sfile = out / "summary.json"
    if sfile.exists():
        summary = json.loads(sfile.read_text())
        summary["paper"] = paper
        import numpy as np

        with np.load(out / "spectra.npz", allow_pickle=False) as d:
            spectra = {k: d[k] for k in d.files}
    else:
        from freqsolver import solve

        from .pipeline import _versions

        system = load_system()
        summary = {"format": FORMAT, "versions": _versions(), "system_toml": system.to_toml(),
                   "speed_kmh": 250.0, "seed": None, "synthesis": None, "timings_s": {}, "modes": {},
                   "moving_vs_fixed": {}, "paper": paper, "exit": {"fixed_passed": True}}
        # spectra.npz beside the summary holds what it says, the stationary spectra (those of Fig. 4:
        # the baseline at 250 km/h on the default grid), not an empty file; ~20 ms
        base = solve(system, speed_kmh=250.0)
        spectra = {"analytic_f": base.f, **{f"analytic/{ch}": base.psd(ch) for ch in base.channels}}
    write_outputs(out, summary, spectra)
    build_report(out)
    claims = paper["claims"]
    if args.frame == "stationary":  # the moving frame's claims have no expected outcome: print what changes
        print(claims_table_text([Claim(**c) for c in claims]))
    held = sum(1 for c in claims if c["holds"])
    which = "the moving vehicle" if args.frame == "moving" else "this model"
    print(f"{held} of {len(claims)} claims hold on {which}; figures and report.html in {out}/")
    if "changes" in paper:
        print("claims that change when the vehicle moves (frame_changes.csv):")
        print(changes_table_text(paper["changes"]), end="")
    return 0


def _cmd_regress(args) -> int:
    from .regress import compare_runs_to_golden, compare_to_golden

    reps = []
    if args.only in (None, "baseline"):
        reps.append(compare_to_golden())
    if args.only in (None, "runs"):
        reps.append(compare_runs_to_golden())
    print("\n\n".join(r.text() for r in reps))
    return 0 if all(r.passed for r in reps) else 1


def _cmd_calibrate(args) -> int:
    import csv
    import io

    from freqsolver.io import atomic_write_text
    from freqsolver.progress import ProgressLine

    from . import calibrate as cal
    from . import calibrate_figures as calf

    if args.records < 1:
        raise ModelInputError("--records", args.records, "must be >= 1")
    if args.fits < 0:
        raise ModelInputError("--fits", args.fits, "must be >= 0")
    if not all(d > 0 for d in args.durations):
        raise ModelInputError("--durations", args.durations, "must be > 0 (s)")
    if not all(0 < p < 1 for p in args.levels):
        raise ModelInputError("--levels", args.levels, "must lie strictly between 0 and 1")
    methods = ("random_phase", "gaussian") if args.method == "both" else (args.method,)
    cells_todo = [(m, float(d)) for m in methods for d in args.durations]

    class _Bar(ProgressLine):
        def _status(self, wall):
            return done[0] / len(cells_todo), f"{done[0]}/{len(cells_todo)} cells ({now[0]}), {wall:.0f} s"

    done, now = [0], [""]
    bar = _Bar(f"{PROG} calibrate", enabled=not args.no_progress)
    cells = []
    for m, d in cells_todo:
        now[0] = f"{m}, {d:g} s"
        bar.redraw(force=True)
        cells += cal.coverage(m, d, args.records, seed=args.seed, confidences=tuple(args.levels),
                              tail=args.tail if m == "random_phase" else "chi2")
        done[0] += 1
    figs = []
    for m, d in ([] if args.no_figures else cells_todo):
        now[0] = f"figures, {m}, {d:g} s"
        bar.redraw(force=True)
        figs += calf.figure_coverage(m, d, args.records, seed=args.seed, confidences=tuple(args.levels),
                                     max_fits=args.fits)
    now[0] = "done"
    bar.finish()
    out = make_folder(args.out)
    path = Path(out) / "calibration.csv"
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(["method", "interval", "duration_s", "group", "confidence", "n", "covered", "coverage",
                "ci95_lo", "ci95_hi", "consistent", "records", "seed"])
    for c in cells:
        lo, hi = c.interval()
        w.writerow([c.method, args.tail if c.method == "random_phase" else "chi2", c.duration_s, c.group,
                    c.confidence, c.n, c.covered, f"{c.rate:.6f}", f"{lo:.6f}", f"{hi:.6f}",
                    int(c.consistent), args.records, args.seed])
    atomic_write_text(path, buf.getvalue())
    print(cal.format_coverage_table(cells))
    print(f"{sum(c.consistent for c in cells)} of {len(cells)} cells have the nominal level inside the 95 % "
          f"interval; wrote {path}")
    if figs:
        pooled = calf.pool(figs)
        buf = io.StringIO(newline="")
        w = csv.writer(buf)
        w.writerow(["figure", "channel", "method", "duration_s", "confidence", "n", "covered", "coverage",
                    "ci95_lo", "ci95_hi", "consistent", "note", "records", "seed"])
        for c in figs + pooled:
            lo, hi = c.interval()
            w.writerow([c.figure, c.channel, c.method, c.duration_s, c.confidence, c.n, c.covered,
                        f"{c.rate:.6f}", f"{lo:.6f}", f"{hi:.6f}", "" if c.consistent is None else int(c.consistent),
                        c.note, args.records, args.seed])
        fpath = Path(out) / "figures.csv"
        atomic_write_text(fpath, buf.getvalue())
        print()
        print(calf.format_figure_table(pooled))
        print("band_rms: the band power's coverage above (the square root of both ends of the same interval); "
              f"per channel in {fpath}")
    return 0


def _cmd_audit(args) -> int:
    import json as _json

    from freqsolver.audit import audit
    from freqsolver.io import atomic_write_text

    from .pipeline import VerifyConfig
    from .audit_run import twin_audit
    from .twin_audit import check_pairs
    from .welch import check_record_length

    _check_common(args)  # --speed-kmh is checked when parsed (freqsolver.cliopts)
    checks = check_pairs([c.strip() for c in args.checks.split(",") if c.strip()])
    for name, d in (("--duration", args.duration), ("--moving-duration", args.moving_duration)):
        if not d > 0:
            raise ModelInputError(name, d, "must be > 0 (s)")
    check_record_length(args.duration, args.fmin, field="--duration")
    if "stationary_frame" in checks:
        check_record_length(args.moving_duration, args.fmin, field="--moving-duration")
    if not args.irregularity_scale > 0:
        raise ModelInputError("--irregularity-scale", args.irregularity_scale, "must be > 0")
    system = system_from_args(args)
    if "stationary_frame" in checks:
        from freqsolver.moving import check_moving_speed

        check_moving_speed(system.track, args.speed_kmh / 3.6, field="--speed-kmh")
    from .bands import third_octave_bands

    bands = third_octave_bands(args.fmin, args.fmax, rule="centres")
    cfg = VerifyConfig(speed=args.speed_kmh / 3.6, durations={"fixed": args.duration, "moving": args.moving_duration},
                       seed=args.seed, method=args.method, f_range=(args.fmin, args.fmax), confidence=args.confidence,
                       rrd=False, progress=not args.no_progress, resume=args.resume)
    sys_audit = system
    if args.irregularity_scale != 1.0:
        sys_audit = system.with_overrides({"irregularity.A_v": float(system.irregularity.A_v) * args.irregularity_scale})
    from .audit_run import planned_runs

    planned_runs(system, cfg, checks, args.irregularity_scale)  # every run checked before any folder or work
    au = audit(sys_audit, [args.speed_kmh], bands=bands)
    with output_folder(args.out, keep_on_error=True) as out:
        try:
            res = twin_audit(system, cfg, out, checks=checks, scale=args.irregularity_scale, audit_table=au)
        except Interrupted as exc:
            again = [a for a in args.argv if a != "--resume"]
            raise exc.keep(f"the complete logs in {out}/; continue with: verify "
                           f"{' '.join(shlex.quote(a) for a in again)} --resume")
        au.to_csv(out / "audit.csv")
        from freqsolver import plotting

        plotting.close(au.plot(out / "audit.png"))
        res.to_csv(out / "twin_audit.csv")
        atomic_write_text(out / "twin_audit.json", _json.dumps(res.to_dict(), indent=1, allow_nan=False) + "\n")
    print(f"solver audit at {args.speed_kmh:g} km/h ({au.n_solves} solves, {au.seconds:.1f} s):")
    print(au.text())
    print(res.text())
    print(f"results in {args.out}/ (twin_audit.csv, twin_audit.json, audit.csv, audit.png, logs) in {res.seconds:.0f} s")
    return 0


def _cmd_power(args) -> int:
    import dataclasses

    from freqsolver.io import atomic_write_bytes
    from freqsolver.params import data_path

    from . import power as pw

    true = system_from_args(args)
    study = pw.load_power(args.power, true)
    seeds = dict(study.seeds)
    for mode, n in (("fixed", args.seeds), ("moving", args.moving_seeds)):
        if n is None:
            continue
        if n < 0 or (mode == "fixed" and n == 0):
            raise ModelInputError(f"--{'moving-' if mode == 'moving' else ''}seeds", n,
                                  "must be >= 1" if mode == "fixed" else "must be >= 0")
        if mode not in seeds and n:
            raise ModelInputError(f"--{mode}-seeds", n, f"the power file has no {mode}-mode error or seeds")
        start = seeds[mode][0] if seeds.get(mode) else 1
        seeds[mode] = tuple(range(start, start + n))
    seeds = {m: s for m, s in seeds.items() if s}
    study = dataclasses.replace(study, seeds=seeds, errors=tuple(e for e in study.errors if e.mode in seeds))
    if args.lengths is not None:
        if not all(x > 0 for x in args.lengths):
            raise ModelInputError("--lengths", args.lengths, "must be > 0 (s)")
        for x in args.lengths:
            pw.record_f_range(x, study.f_range, study.fs)  # too short to resolve anything: refused now
        study = dataclasses.replace(study, lengths_s=tuple(sorted(set(float(x) for x in args.lengths))))
    if args.records is not None:
        study = dataclasses.replace(study, records=args.records)
    if not study.modes:
        raise ModelInputError("--seeds", seeds, "no mode left to measure")
    try:
        res = pw.run_power(study, true, args.out, progress=not args.no_progress, keep_logs=args.keep_logs)
    except Interrupted as exc:
        seeds_dir = Path(args.out) / "seeds"
        done = len(list(seeds_dir.glob("*.json"))) if seeds_dir.is_dir() else 0
        raise exc.keep(f"{done} finished seed(s) in {seeds_dir}; the same command continues from them")
    out = Path(args.out)
    pw.write_power_csv(out / "power.csv", res["rows"])
    command = "verify " + " ".join(shlex.quote(a) for a in args.argv if a != "--no-progress")
    table = pw.power_table(study, res["rows"], command)
    blob = json.dumps(table, indent=1).encode()
    atomic_write_bytes(out / pw.TABLE_FILE, blob)
    print(pw.format_power_table(res["rows"]))
    print(pw.headline_text(table))
    wrote = f"wrote {out / 'power.csv'} and {out / pw.TABLE_FILE}"
    if args.publish:
        atomic_write_bytes(data_path(pw.TABLE_FILE), blob)
        wrote += f" and {data_path(pw.TABLE_FILE)}"
    print(f"{wrote} ({res['wall_s']:.0f} s)")
    return 0


def _cmd_campaign(args) -> int:
    from .campaign import load_campaign, run_campaign

    camp = load_campaign(args.campaign)
    if args.scheduler:  # before the output folder is made: a refused address leaves nothing behind
        from freqsolver.dask_adapter import check_scheduler

        check_scheduler(args.scheduler, warn=False)
    try:
        res = run_campaign(camp, args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                           progress=not args.no_progress)
    except Interrupted as exc:
        done = len(list((Path(args.out) / "tasks").glob("*.json"))) if (Path(args.out) / "tasks").is_dir() else 0
        again = [a for a in args.argv if a != "--resume"]
        raise exc.keep(f"{done} finished task(s) in {Path(args.out) / 'tasks'}; continue with: verify "
                       f"{' '.join(shlex.quote(a) for a in again)} --resume")
    print(f"campaign {camp.name}: {res['finished']} of {res['n_tasks']} tasks finished "
          f"({res['skipped']} resumed, {res['ran']} run, {len(res['errors'])} errors) in {res['wall_s']:.0f} s")
    for mode, e in res["pass_rate"].items():
        print(f"  {mode}: {e['k']}/{e['n']} tasks pass")
    cal = res["calibration"]
    if cal.get("n_tasks"):
        print(f"  fixed-mode false alarms: {cal['task']['k']}/{cal['task']['n']} tasks, "
              f"{cal['channel']['k']}/{cal['channel']['n']} channels; band coverage {cal['coverage']['all']['rate']:.4f}")
    for key, msg in res["errors"].items():
        print(f"{PROG}: task {key} failed: {msg}", file=sys.stderr)
    print(f"results in {args.out}/ (campaign.html, campaign.parquet, summary.json, tasks/)")
    return 1 if res["errors"] else 0


_COMMANDS = {"audit": _cmd_audit, "power": _cmd_power, "calibrate": _cmd_calibrate, "campaign": _cmd_campaign, "run": _cmd_run, "compare": _cmd_compare, "report": _cmd_report, "view": _cmd_view,
             "paper": _cmd_paper, "regress": _cmd_regress}


def main(argv=None) -> int:
    """Run the ``verify`` command.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        0 success, 1 validation/regression failed or a file could not be written, 2 bad input.
    """
    return run_cli(build_parser(), _COMMANDS, PROG, argv,
                   input_errors=(FileNotFoundError, FileExistsError, ValueError))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
