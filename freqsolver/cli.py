"""The ``freqsolver`` command line: ``psd``, ``study``, ``sweep``, ``comfort``, ``audit`` and ``channels``.

Run ``freqsolver --help`` or ``freqsolver <command> --help``. Bad input
(unknown or out-of-range parameters, bad speed or frequency grid, missing
files) prints ``freqsolver: error: <message>`` to stderr and exits with
code 2; a failed write exits with code 1.
"""

from __future__ import annotations

import argparse
import json
import shlex
import textwrap
from pathlib import Path

from . import __version__
from .channels import ALL_CHANNELS, psd_unit, require, unit
from .cliopts import add_cluster_options, add_speed_option, add_system_options, parse_sets, system_from_args
from .errors import ModelInputError
from .solver import check_frequencies, default_frequencies, solve

__all__ = ["main", "build_parser", "parse_sets", "KEY_CHANNELS"]

PROG = "freqsolver"

#: Channels summarised on stdout (RMS over the solved band).
KEY_CHANNELS = (
    "carbody.bounce.acc", "carbody.pitch.acc", "bogie1.bounce.acc", "wheelset1.bounce.acc",
    "contact1.force", "rail1.acc", "sleeper1.acc", "ballast1.acc",
)
#: Channels of the per-case RMS table of ``freqsolver study`` (the paper's four indicators).
STUDY_CHANNELS = ("carbody.bounce.acc", "bogie1.bounce.acc", "contact1.force", "rail1.acc")

# Where a ModelInputError field comes from on the command line, for the message.
_OPTION_OF = {"speed_kmh": "--speed-kmh", "fmin": "--fmin", "fmax": "--fmax", "n": "--n",
              "coupling": "--coupling", "channel": "--channels", "out": "--out", "duration_s": "--duration",
              "contact": "--contact", "closure": "--closure", "speeds_kmh": "--speeds", "bands": "--fmin/--fmax"}

_DESCRIPTION = """\
Frequency-domain random vertical vibration of a 10-DOF railway vehicle on an
infinite periodic ballasted track (pseudo-excitation method of Xu et al. 2016).

Units: SI throughout except the speed, given in km/h. All PSDs are one-sided,
per Hz (variance = integral over f), in the square of the channel's unit per Hz:
(m/s^2)^2/Hz for translational accelerations, (rad/s^2)^2/Hz for pitch,
N^2/Hz for wheel-rail forces. Run 'freqsolver channels' for the list.
"""

_EXAMPLES = """\
examples:
  freqsolver psd --out psd.csv --plot psd.png
  freqsolver psd --speed-kmh 300 --set track.fastener.k=1.2e8 --channels carbody.bounce.acc,contact1.force --out stiff.csv
  freqsolver study --n 500 --out studies/
  freqsolver sweep smoke.toml --out sweep --workers 2
  freqsolver audit --speeds 200,300 --out audit/
  freqsolver channels
"""


class _Formatter(argparse.RawDescriptionHelpFormatter):
    """Keep the description's line breaks (defaults are written into each help text)."""


def _add_model_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("model")
    add_system_options(g)
    g.add_argument("--coupling", choices=("coupled", "independent"), default="coupled",
                   help="'coupled': all four wheels on one infinite track; "
                        "'independent': each wheel on its own track (paper Eq. 8); default %(default)s")
    g = p.add_argument_group("frequency grid (log-spaced)")
    g.add_argument("--fmin", type=float, default=0.2, metavar="HZ", help="lowest frequency [Hz], > 0; default %(default)s")
    g.add_argument("--fmax", type=float, default=100.0, metavar="HZ",
                   help="highest frequency [Hz]; at most 0.95 x the rail's pinned-pinned frequency "
                        "(about 1.37 kHz for the baseline track); default %(default)s")
    g.add_argument("--n", type=int, default=2000, metavar="N", help="number of frequencies, >= 2; default %(default)s")


def _add_frame_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frame", choices=("stationary", "moving"), default="stationary",
                   help="'stationary': the paper's method (wheels fixed over the track, irregularity moving under "
                        "them); 'moving': the vehicle moving over the discrete supports (moving-load receptances, "
                        "sleeper passing, deterministic lines; no sleeper/ballast channels; about 0.07 s instead of "
                        "~12 ms of CPU per solve of 2000 frequencies); default %(default)s")


def _add_contact_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("wheel-rail contact (docs/contact.md)")
    g.add_argument("--contact", choices=("linear", "equivalent"), default="linear",
                   help="'linear': the paper's linearised Hertz spring kh at every wheel (it also pulls); "
                        "'equivalent': the Hertz law with loss of contact, statistically linearised: one "
                        "stiffness k_eq per wheel iterated with the response (the CSV header and the tables "
                        "record k_eq/kh and the iterations); default %(default)s")
    g.add_argument("--closure", choices=("force", "compression"), default="force",
                   help="with --contact equivalent, the Gaussian variable of the linearisation: 'force' "
                        "(k_eq/kh = E[(F/P0)^(1/3)]) or 'compression' (k_eq = E[dF/ddelta]; refused, exit 2, "
                        "where its mean compression turns negative); default %(default)s")


def _contact_kw(args) -> dict:
    """``solve`` keywords of ``--contact``/``--closure`` (the linear call stays the paper's default)."""
    return {"contact": "equivalent", "closure": args.closure} if args.contact == "equivalent" else {}


def _contact_line(res) -> str:
    return "contact = " + json.dumps(res.contact.to_dict(), separators=(",", ":"))


def _write_csv(res, path: Path, names=None) -> None:
    """:func:`freqsolver.io.write_csv` with the contact model as one more ``#`` provenance line."""
    from .io import atomic_write_text, write_csv

    write_csv(res, path, names)
    lines = path.read_text().splitlines(keepends=True)
    at = next(i for i, ln in enumerate(lines) if ln.startswith("# coupling = ")) + 1
    lines.insert(at, f"# {_contact_line(res)}\n")
    atomic_write_text(path, "".join(lines))


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``freqsolver`` command (for docs and tests)."""
    parser = argparse.ArgumentParser(prog=PROG, description=_DESCRIPTION, epilog=_EXAMPLES,
                                     formatter_class=_Formatter)
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser(
        "psd", formatter_class=_Formatter,
        help="PSDs of the response at one speed -> CSV (and a Fig.-4-like PNG)",
        description=_DESCRIPTION + textwrap.dedent("""
            Solves one speed and writes the PSD of every channel (or those of
            --channels) as CSV: '#' comment lines (tool, speed, coupling, the contact
            model as JSON, the unit of every column, the resolved parameters as TOML), a header row
            'f_hz,<channel>,...' and one row per frequency. Prints the RMS of key
            channels over the frequency band.
            """),
        epilog="example:\n  freqsolver psd --speed-kmh 250 --set vehicle.primary.c=8e4 --out psd.csv --plot psd.png\n")
    _add_model_options(p)
    add_speed_option(p)
    _add_frame_option(p)
    _add_contact_options(p)
    p.add_argument("--channels", metavar="A,B,...", default=None,
                   help="comma-separated channels to write (default: all 86, or the frame's 62 with --frame moving; "
                        "see 'freqsolver channels')")
    p.add_argument("--out", metavar="FILE.csv", type=Path, required=True,
                   help="CSV file to write (--frame moving: also FILE.lines.csv, the sleeper-passing lines)")
    p.add_argument("--plot", metavar="FILE.png", type=Path, default=None,
                   help="also write a PNG laid out like the paper's Fig. 4")

    p = sub.add_parser(
        "study", formatter_class=_Formatter,
        help="run the paper's parameter studies (Figs 5-9) -> CSVs, PNGs, comfort.csv; prints an RMS table",
        description=_DESCRIPTION + textwrap.dedent("""
            Runs every study of the study file (the paper's speed study and
            Tables 2-5) on the system (after --set), and writes
              DIR/<study>/<case-label>.csv      one CSV per case (all channels)
              DIR/fig4_baseline.png             the baseline at the file's baseline speed
              DIR/fig<N>_<study>.png            one 2x2 figure per study, like paper Fig. N
              DIR/comfort.csv                   comfort and safety figures per case
              DIR/comfort_speed.png             Sperling Wz and ISO 2631-1 a_w against speed
            Prints a table of RMS values and of comfort/safety figures per case.
            Case overrides are applied on top of --set.
            """),
        epilog="example:\n  freqsolver study --n 1000 --out studies/\n")
    _add_model_options(p)
    _add_frame_option(p)
    _add_contact_options(p)
    p.add_argument("--study-file", metavar="FILE", type=Path, default=None,
                   help="study TOML file; default: the packaged data/study.toml (the paper's studies)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder (created if missing)")

    p = sub.add_parser(
        "sweep", formatter_class=_Formatter,
        help="sampled parameter sweep on Dask -> per-band RMS table, Sobol indices, heat map",
        description=textwrap.dedent("""
            Samples the parameters of a sweep file (dotted keys as --set, plus speed_kmh) on a
            grid, a Latin hypercube or the Saltelli/Sobol sequence, solves every sample (chunks of
            samples per Dask task) and writes
              DIR/samples.parquet   RMS per third-octave band per channel, a row per sample, channel, band
              DIR/sweep.npz         the same as arrays (rms: sample x channel x band; X: sample x parameter)
              DIR/sobol.parquet     first-order and total Sobol indices with bootstrap intervals (Saltelli)
              DIR/sobol.png         heat map of the total indices
              DIR/summary.json      the top factors per channel, throughput
            Packaged sweeps: smoke.toml, track_and_suspension.toml (data/sweeps/). See docs/campaign.md.
            """),
        epilog="example:\n  freqsolver sweep smoke.toml --out sweep --workers 2\n")
    p.add_argument("sweep", metavar="SWEEP.toml", help="sweep file (or a packaged name, e.g. smoke.toml)")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="results folder")
    add_cluster_options(p, "chunks")

    p = sub.add_parser(
        "comfort", formatter_class=_Formatter,
        help="ride comfort (ISO 2631 / EN 12299 / Sperling) and running safety at one speed -> table",
        description=_DESCRIPTION + textwrap.dedent("""
            Solves one speed and prints, from the spectra, the comfort figures at the
            car-body floor over each bogie and mid-car (ISO 2631-1 Wk and EN 12299 Wb
            weighted RMS, Sperling's Wz, the 5 s comfort Cc percentiles, the vertical
            mean comfort N_MV,z) and the running-safety figures per wheel (dQ/Q, the
            probability of contact loss, Rice crossing rates, Davenport's expected
            largest values in a run). Definitions: docs/comfort.md.
            """),
        epilog="example:\n  freqsolver comfort --speed-kmh 300 --set irregularity.A_v=1.08e-6 --out comfort.csv\n")
    _add_model_options(p)
    add_speed_option(p)
    _add_frame_option(p)
    _add_contact_options(p)
    p.add_argument("--duration", type=float, default=300.0, metavar="S",
                   help="run length [s] for the expected largest values; default %(default)s (EN 12299's 5 min)")
    p.add_argument("--out", metavar="FILE", type=Path, default=None,
                   help="also write the table: FILE.csv (with '#' provenance lines) or FILE.json")

    p = sub.add_parser(
        "audit", formatter_class=_Formatter,
        help="what each idealisation costs: band-RMS changes against the fullest model -> CSV, heat map",
        description=_DESCRIPTION + textwrap.dedent("""
            For each speed, applies each idealisation of the paper one at a time to the fullest
            model (wheels coupled through the track, moving frame, Timoshenko rail, statistically
            linearised Hertz contact at the system's irregularity level) and reports the change of
            the band power 10 log10(P_idealised / P_reference) [dB] of key channels per
            third-octave band: independent wheels, stationary frame, Euler-Bernoulli rail, linear
            contact, finite-element rail (2 Hermite elements per bay, against the exact
            Euler-Bernoulli rail). Sleeper and ballast channels: stationary reference. Writes
              DIR/audit.csv   one row per idealisation, speed, channel and band
              DIR/audit.png   heat map: idealisation x channel, largest |dB| over bands, a panel per speed
            and prints the largest change of each idealisation per speed. See docs/audit.md.
            """),
        epilog="example:\n  freqsolver audit --speeds 100,200,300 --set track.fastener.k=1.2e8 --out audit/\n")
    add_system_options(p.add_argument_group("model"))
    p.add_argument("--speeds", metavar="V1,V2,...", default="100,150,200,250,300",
                   help="comma-separated speeds [km/h], each > 0; default %(default)s")
    p.add_argument("--fmin", type=float, default=1.0, metavar="HZ",
                   help="lowest third-octave band centre [Hz]; default %(default)s")
    p.add_argument("--fmax", type=float, default=80.0, metavar="HZ",
                   help="highest third-octave band centre [Hz]; default %(default)s")
    p.add_argument("--out", metavar="DIR", type=Path, required=True, help="output folder (created if missing)")

    sub.add_parser("channels", formatter_class=_Formatter,
                   help="list the channel names with their units",
                   description="List every channel name, its signal unit and its PSD unit.")
    return parser


def _load_system(args):
    """The system of --system with the --set overrides applied."""
    return system_from_args(args)


def _grid(args, system):
    f = default_frequencies(args.fmin, args.fmax, args.n)
    try:
        return check_frequencies(f, system)
    except ModelInputError as exc:
        if exc.field == "f":  # only the upper-limit check can fail on a valid log grid
            raise ModelInputError("fmax", args.fmax, exc.allowed) from None
        raise


def _channels(spec: str | None) -> list[str] | None:
    if spec is None:
        return None
    names = [s.strip() for s in spec.split(",") if s.strip()]
    if not names:
        raise ModelInputError("channel", spec, "give at least one channel name")
    for n in names:
        require(n, field="channel")  # exactly a vocabulary name: a bare base is refused, with what it may mean
    return list(dict.fromkeys(names))  # drop repeats, keep order


def _fmt_rms(x: float) -> str:
    return f"{x:.4g}"


def _frame_kw(args) -> dict:
    """``solve`` keywords of ``--frame`` (the stationary call stays the paper's default)."""
    return {"frame": "moving"} if args.frame == "moving" else {}


def _band(f) -> str:
    return f"{f[0]:g}-{f[-1]:g} Hz"


def _cmd_psd(args) -> int:
    system = _load_system(args)
    names = _channels(args.channels)
    f = _grid(args, system)
    res = solve(system, speed_kmh=args.speed_kmh, f=f, coupling=args.coupling, **_frame_kw(args),
                **_contact_kw(args))
    moving = args.frame == "moving"
    if names is not None:
        for n in names:
            res.psd(n)  # a channel the frame lacks is bad input before anything is written
    args.out.parent.mkdir(parents=True, exist_ok=True)
    _write_csv(res, args.out, names)
    frame = (f"moving frame (N = {res.n_harmonics} harmonics of f_s = {res.f_s:.4g} Hz each side)" if moving
             else "stationary frame")
    print(f"{PROG} psd: {res.speed_kmh:g} km/h ({res.speed:.4g} m/s), {frame}, {res.coupling} track, "
          f"{f.size} frequencies {_band(f)}, system {system.source}")
    print(_contact_summary(res))
    print(f"RMS over {_band(f)}" + (" (random part; with the sleeper-passing lines in the band):" if moving else ":"))
    for n in KEY_CHANNELS:
        if n not in res.channels:
            continue
        extra = f"  {_fmt_rms(res.rms(n, lines=True)):>10s}" if moving else ""
        print(f"  {n:<22s} {_fmt_rms(res.rms(n)):>10s}{extra}  {unit(n)}")
    print(f"wrote {args.out} ({len(names) if names else len(res.channels)} PSD columns, one-sided per Hz)")
    if moving:
        from .io import write_lines_csv

        lines_path = args.out.with_suffix(".lines.csv")
        write_lines_csv(res, lines_path, names)
        print(f"wrote {lines_path} (the sleeper-passing lines p f_s, p = 1..{res.line_orders[-1]}, up to "
              f"{res.line_orders[-1] * res.f_s:.4g} Hz)")
    if args.plot is not None:
        _save_figure(lambda p: p.baseline_figure(res), args.plot)
        print(f"wrote {args.plot}")
    return 0


def _contact_summary(res) -> str:
    c = res.contact
    if c.law == "linear":
        return f"contact: linear, kh = {c.kh:.4g} N/m at every wheel"
    return (f"contact: equivalent ({c.closure} closure), k_eq/kh = {', '.join(f'{x:.5f}' for x in c.k_ratio)} "
            f"(wheels 1-4), {c.iterations} iterations, last relative change {c.residual:.2g}")


def _save_figure(make, path: Path) -> None:
    from . import plotting
    from .io import write_png

    path.parent.mkdir(parents=True, exist_ok=True)
    fig = make(plotting)
    try:
        write_png(fig, path)
    finally:
        plotting.close(fig)


def _cmd_study(args) -> int:
    from .io import make_folder
    from .solver import TrackCache
    from .study import load_studies

    system = _load_system(args)
    studies = load_studies(args.study_file)
    f = _grid(args, system)
    first = next(iter(studies.values()))
    kw = {**_frame_kw(args), **_contact_kw(args)}
    # Solve everything before writing anything, so bad input leaves no partial output.
    base = solve(system, speed_kmh=first.baseline_speed_kmh, f=f, coupling=args.coupling, **kw)
    cache = TrackCache()  # as freqsolver.study.run_study: the cases of one vehicle reuse the track solve
    runs = {name: [(case, solve(system.with_overrides(case.overrides) if case.overrides else system,
                                speed_kmh=case.speed_kmh, f=f, coupling=args.coupling, track_cache=cache, **kw))
                   for case in st.cases] for name, st in studies.items()}

    out: Path = make_folder(args.out)
    written = 0
    for name, pairs in runs.items():
        (out / name).mkdir(exist_ok=True)
        for case, res in pairs:
            _write_csv(res, out / name / f"{case.slug}.csv")
            written += 1
    _save_figure(lambda p: p.baseline_figure(base), out / "fig4_baseline.png")
    for name, pairs in runs.items():
        st = studies[name]
        _save_figure(lambda p, st=st, pairs=pairs: p.paper_figure(st, pairs), out / f"fig{st.figure}_{name}.png")

    heads = [f"{n} [{unit(n)}]" for n in STUDY_CHANNELS]
    print(f"{PROG} study: {args.frame} frame, {args.coupling} track, {args.contact} contact"
          f"{f' ({args.closure} closure)' if args.contact == 'equivalent' else ''}, {f.size} frequencies, "
          f"RMS over {_band(f)}{' (random part)' if args.frame == 'moving' else ''}, system {system.source}")
    w0 = max(len(n) for n in runs) + 2
    print(f"{'study':<{w0}}{'case':<10}{'km/h':>7}  " + "  ".join(f"{h:>26s}" for h in heads))
    for name, pairs in runs.items():
        for case, res in pairs:
            vals = "  ".join(f"{_fmt_rms(res.rms(n)):>26s}" for n in STUDY_CHANNELS)
            print(f"{name:<{w0}}{case.label:<10}{case.speed_kmh:>7g}  {vals}")
    from .io import atomic_write_text
    from .study import COMFORT_COLUMNS, comfort_rows

    crow = comfort_rows(runs)
    print("comfort and safety (worst floor point / wheel; a_w in m/s^2; see 'freqsolver comfort'):")
    print(f"  {'study':<{w0}}{'case':<10}{'km/h':>7}  " + "  ".join(f"{c:>18s}" for c in COMFORT_COLUMNS))
    for r in crow:
        print(f"  {r['study']:<{w0}}{r['case']:<10}{r['speed_kmh']:>7g}  "
              + "  ".join(f"{r[c]:>18.4g}" for c in COMFORT_COLUMNS))
    cols = ["study", "case", "speed_kmh", *COMFORT_COLUMNS]
    atomic_write_text(out / "comfort.csv", ",".join(cols) + "\n"
                      + "".join(",".join(repr(r[c]) if isinstance(r[c], float) else str(r[c]) for c in cols) + "\n"
                                for r in crow))
    n_fig = len(runs) + 1
    if "speed" in runs:
        _save_figure(lambda p: p.comfort_figure(runs["speed"]), out / "comfort_speed.png")
        n_fig += 1
    print(f"wrote {written} CSV files, comfort.csv and {n_fig} figures to {out}")
    return 0


def _cmd_comfort(args) -> int:
    from .io import atomic_write_text

    suffix = args.out.suffix.lower() if args.out is not None else None
    if suffix not in (None, ".csv", ".json"):
        raise ModelInputError("out", str(args.out), "a file name ending in .csv or .json")
    system = _load_system(args)
    f = _grid(args, system)
    res = solve(system, speed_kmh=args.speed_kmh, f=f, coupling=args.coupling, **_frame_kw(args),
                **_contact_kw(args))
    table = res.comfort(duration_s=args.duration)
    print(f"{PROG} comfort: {res.speed_kmh:g} km/h, {args.frame} frame, {res.coupling} track, {f.size} frequencies "
          f"{_band(f)}, run length {args.duration:g} s, system {system.source}")
    print(_contact_summary(res))
    print(table.text())
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        info = json.dumps(res.contact.to_dict(), separators=(",", ":"))
        if suffix == ".csv":  # the contact model as one more provenance line, after the first
            head, rest = table.to_csv().split("\n", 1)
            text = f"{head}\n# contact: {info}\n{rest}"
        else:
            text = json.dumps({**table.to_dict(), "contact": res.contact.to_dict()}, indent=1) + "\n"
        atomic_write_text(args.out, text)
        print(f"wrote {args.out}")
    return 0


def _speed_list(spec: str) -> list[float]:
    try:
        out = [float(x) for x in spec.split(",") if x.strip()]
    except ValueError:
        raise ModelInputError("speeds_kmh", spec, "comma-separated speeds [km/h], e.g. 100,200,300") from None
    if not out:
        raise ModelInputError("speeds_kmh", spec, "at least one speed [km/h]")
    return out


def _cmd_audit(args) -> int:
    import math

    from .audit import audit
    from .io import output_folder
    from .sweep import third_octave

    system = _load_system(args)
    speeds = _speed_list(args.speeds)
    if not (math.isfinite(args.fmin) and math.isfinite(args.fmax) and 0 < args.fmin <= args.fmax):
        raise ModelInputError("bands", (args.fmin, args.fmax), "0 < --fmin <= --fmax [Hz]")
    bands = third_octave(args.fmin, args.fmax)
    if bands.shape[0] == 0:
        raise ModelInputError("bands", (args.fmin, args.fmax), "a range holding at least one third-octave centre")
    res = audit(system, speeds, bands=bands)  # everything is solved before anything is written
    with output_folder(args.out) as out:
        res.to_csv(out / "audit.csv")
        _save_figure(lambda p: res.plot(), out / "audit.png")
    print(f"{PROG} audit: {len(res.speeds_kmh)} speeds, {len(res.bands)} third-octave bands "
          f"{res.bands[0, 0]:.3g}-{res.bands[-1, 0]:.3g} Hz, {res.n_solves} solves in {res.seconds:.1f} s, "
          f"system {system.source}")
    print("largest change of each idealisation, 10 log10(P_idealised / P_reference), over channels and bands:")
    print(res.text())
    print(f"wrote {out / 'audit.csv'} and {out / 'audit.png'}")
    return 0


def _cmd_channels(args) -> int:
    print(f"{'channel':<24s} {'unit':<10s} PSD unit")
    for n in ALL_CHANNELS:
        print(f"{n:<24s} {unit(n):<10s} {psd_unit(n)}")
    return 0


def _cmd_sweep(args) -> int:
    from .sweep import load_sweep, run_sweep

    from .interrupt import Interrupted

    sw = load_sweep(args.sweep)
    if args.scheduler:  # before the output folder is made: a refused address leaves nothing behind
        from .dask_adapter import check_scheduler

        check_scheduler(args.scheduler, warn=False)
    try:
        res = run_sweep(sw, args.out, scheduler=args.scheduler, workers=args.workers, resume=args.resume,
                        progress=not args.no_progress)
    except Interrupted as exc:  # finished chunks are on disk as they arrive
        again = " ".join(shlex.quote(a) for a in args.argv if a != "--resume")
        raise exc.keep(f"the finished chunks in {args.out}/; continue with: {PROG} {again} --resume")
    rate = f", {res['solves_per_s']:.1f} solves/s" if res["solves_per_s"] else ""
    print(f"{PROG} sweep {sw.name}: {res['n_samples']} samples in {res['n_chunks']} chunks "
          f"({res['skipped']} resumed) in {res['wall_s']:.1f} s{rate}")
    for ch, top in res.get("top", {}).items():
        print(f"  {ch}: " + ", ".join(f"{t['parameter']} (ST {t['ST']:.2f} +- {t['ST_conf']:.2f})" for t in top))
    print(f"wrote {args.out}/ (samples.parquet, sweep.npz, summary.json"
          f"{', sobol.parquet, sobol.png' if 'sobol' in res else ''})")
    return 0


_COMMANDS = {"psd": _cmd_psd, "study": _cmd_study, "sweep": _cmd_sweep, "comfort": _cmd_comfort,
             "audit": _cmd_audit, "channels": _cmd_channels}


def main(argv=None) -> int:
    """Run the ``freqsolver`` command.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        Exit code: 0 success, 1 a file could not be written, 2 bad input
        (including argparse's own usage errors; ``--help`` returns 0).
    """
    from .cliutil import run_cli

    return run_cli(build_parser(), _COMMANDS, PROG, argv,
                   hint=lambda exc: f" (option {_OPTION_OF[exc.field]})" if exc.field in _OPTION_OF else "")
