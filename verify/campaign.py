"""``verify campaign``: many ``verify run`` tasks on Dask, aggregated; the harness's own calibration.

A campaign file (TOML) declares factors; their product is the task list. A task is one
time-domain run plus its comparison, the same code as ``verify run``
(:func:`verify.pipeline.simulate_and_compare`), and returns the per-channel summary:
verdicts, band ratios with their intervals, RMS ratios, timings.

Every task is content-addressed: its key is a hash of the resolved system TOML, the run
configuration and the package version, so the same task has the same key in every session
and on every machine. Its result is written atomically to ``DIR/tasks/<key>.json`` by the
client as it arrives; ``--resume`` skips the keys already there. Running, retrying and
re-running tasks lost with a worker is Dask's (:mod:`freqsolver.dask_adapter`).

The aggregate is ``DIR/campaign.parquet`` (a row per task, channel and band) and
``DIR/campaign.html``: pass rates per case, mode and speed; the moving-vs-fixed departure
against speed; and the calibration of the harness: the empirical false-alarm rate of the
``fixed``-mode verdict and the per-band coverage across seeds, each against its claim,
with exact (Clopper-Pearson) binomial intervals.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import shutil
import sys
import tempfile
import time
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from freqsolver import __version__
from freqsolver.channels import ALL_CHANNELS
from freqsolver.errors import ModelInputError
from freqsolver.io import atomic_write_bytes, atomic_write_text
from freqsolver.params import System, check_keys, data_path, load_system, read_spec_file

from . import templates
from .verdict import CHANNEL_FALSE_ALARM, binomial_ci  # binomial_ci re-exported: its home is verify.verdict
from .validity import ROW_KEYS, first_failures, validity_context, validity_map, validity_rows

__all__ = ["Campaign", "load_campaign", "run_task", "run_campaign", "aggregate", "calibration", "binomial_ci",
           "TASK_FORMAT"]

TASK_FORMAT = "railvib-campaign-task/1"

_TOP = {"campaign", "systems", "run"}
_CAMPAIGN = {"name", "description", "keep_logs", "retries", "channels", "confidence", "f_range_hz", "fs_hz"}
_SYSTEMS = {"baseline", "cases", "study_file", "custom"}
_CUSTOM = {"name", "set"}
_RUN = {"speeds_kmh", "modes", "seeds", "duration_s", "methods", "spectra", "contacts", "irregularity_scales"}
_SEEDS = {"start", "count"}
_MODES = ("fixed", "moving")
_METHODS = ("random_phase", "gaussian")
_CONTACTS = ("linear", "hertz")
_DEFAULT_DURATION = {"fixed": 60.0, "moving": 20.0}  # [s] as `verify run`


@dataclass(frozen=True)
class Campaign:
    """A validated campaign: its settings and the expanded tasks.

    Attributes
    ----------
    name : str
    keep_logs : bool
        Keep every task's MCAP log (failing tasks keep theirs always).
    retries : int
        Dask retries of a task that raises.
    tasks : dict of str to dict
        Task key -> task specification (JSON-serialisable, see :func:`run_task`).
    source : str
        The campaign file.
    description : str
        The file's own word on what the campaign is (and is not), shown at the top of its page.
    """

    name: str
    keep_logs: bool
    retries: int
    tasks: dict
    source: str
    description: str = ""


def _whole(where: str, v, lo: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int) or v < lo:
        raise ModelInputError(where, v, f"must be a whole number >= {lo}")
    return v


def _list(where: str, value, kind, *, allowed=None, empty_ok: bool = False) -> list:
    vals = value if isinstance(value, list) else [value]
    if not vals and not empty_ok:
        raise ModelInputError(where, value, "must not be empty")
    out = []
    for v in vals:
        if kind is float:
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ModelInputError(where, v, "must be a finite number > 0")
            v = float(v)
        elif kind is int:
            _whole(where, v, 0)
        elif not isinstance(v, str):
            raise ModelInputError(where, v, "must be a string")
        if allowed is not None and v not in allowed:
            raise ModelInputError(where, v, "must be one of " + ", ".join(map(repr, allowed)))
        out.append(v)
    if len(set(out)) != len(out):
        raise ModelInputError(where, value, "has repeated entries")
    return out


def _systems(raw: dict, where: str = "systems.") -> list[tuple[str, dict, float | None]]:
    """(name, overrides, case speed or None) per system factor level."""
    from freqsolver.study import load_studies

    check_keys(where, raw, _SYSTEMS)
    out: list = []
    if raw.get("baseline", True if "cases" not in raw and "custom" not in raw else False):
        out.append(("baseline", {}, None))
    cases = raw.get("cases", [])
    if cases:
        studies = load_studies(raw.get("study_file"))
        names = {f"{s.name}/{c.label}": (s, c) for s in studies.values() for c in s.cases}
        slugs = {f"{s.name}/{c.slug}": f"{s.name}/{c.label}" for s in studies.values() for c in s.cases}
        wanted = list(names) if cases == "all" else _list(f"{where}cases", cases, str)
        for ref in wanted:
            ref = slugs.get(ref, ref)
            if ref not in names:
                raise ModelInputError(f"{where}cases", ref, "unknown study case; use 'all' or <study>/<case label>, "
                                      "e.g. 'track_stiffness/Case 1' (from data/study.toml)")
            s, c = names[ref]
            out.append((ref, dict(c.overrides), float(c.speed_kmh)))
    custom = raw.get("custom", [])
    if not isinstance(custom, list):
        raise ModelInputError(f"{where}custom", custom, "must be an array of tables [[systems.custom]]")
    for i, c in enumerate(custom):
        w = f"{where}custom[{i}]."
        if not isinstance(c, dict):
            raise ModelInputError(w[:-1], c, "must be a table with name and set")
        check_keys(w, c, _CUSTOM)
        if not isinstance(c.get("name"), str) or not c["name"]:
            raise ModelInputError(f"{w}name", c.get("name"), "must be a non-empty string")
        sets = c.get("set", {})
        if not isinstance(sets, dict):
            raise ModelInputError(f"{w}set", sets, "must be a table of dotted keys, e.g. { \"track.fastener.k\" = 1.2e8 }")
        out.append((c["name"], dict(sets), None))
    if not out:
        raise ModelInputError(f"{where}baseline", False, "the campaign has no system: set baseline, cases or custom")
    names_ = [n for n, _, _ in out]
    if len(set(names_)) != len(names_):
        raise ModelInputError(f"{where}custom", names_, "system names must be unique")
    return out


def _spectrum_overrides(name: str) -> dict:
    spectra = tomllib.loads(data_path("spectra.toml").read_text())
    if name not in spectra:
        raise ModelInputError("run.spectra", name, "must be one of " + ", ".join(map(repr, spectra)) +
                              " (tables of data/spectra.toml)")
    return {f"irregularity.{k}": v for k, v in spectra[name].items()}


def _seeds(value) -> list[int]:
    if isinstance(value, dict):
        check_keys("run.seeds.", value, _SEEDS)
        count = _whole("run.seeds.count", value.get("count"), 1)
        start = _whole("run.seeds.start", value.get("start", 1), 0)
        return list(range(start, start + count))
    return _list("run.seeds", value, int)


def task_key(spec: dict) -> str:
    """Content hash of a task: resolved system TOML, run configuration, summarised channels, package version.

    The channels are in it because they decide what the stored summary holds: a resumed
    campaign with another channel list must not reuse summaries that lack its channels.

    Parameters
    ----------
    spec : dict
        The task specification (its ``system_toml``, ``config`` and ``channels``).

    Returns
    -------
    str
        24 hex digits of SHA-256.
    """
    doc = json.dumps({"system_toml": spec["system_toml"], "config": spec["config"], "channels": list(spec["channels"]),
                      "version": __version__},
                     sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(doc.encode()).hexdigest()[:24]


def load_campaign(path: str | Path) -> Campaign:
    """Read, validate and expand a campaign file.

    Parameters
    ----------
    path : str or Path
        Campaign TOML file (a bare name is also looked up in the packaged ``data/campaigns/``).

    Returns
    -------
    Campaign

    Raises
    ------
    ModelInputError
        Unreadable file, unknown keys, empty factors, unknown cases, channels, modes,
        methods or spectra; invalid system overrides.
    """
    p, raw = read_spec_file(path, "campaigns", "CAMPAIGN", "campaign")
    check_keys("", raw, _TOP)
    for t in _TOP:
        if t in raw and not isinstance(raw[t], dict):
            raise ModelInputError(t, raw[t], "must be a table")
    c = raw.get("campaign", {})
    check_keys("campaign.", c, _CAMPAIGN)
    name = c.get("name", p.stem)
    keep_logs = c.get("keep_logs", False)
    if not isinstance(keep_logs, bool):
        raise ModelInputError("campaign.keep_logs", keep_logs, "must be true or false")
    retries = _whole("campaign.retries", c.get("retries", 2), 0)
    channels = c.get("channels", "all")
    channels = list(ALL_CHANNELS) if channels == "all" else _list("campaign.channels", channels, str, allowed=ALL_CHANNELS)
    confidence = c.get("confidence", 0.99)
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float)) or not 0.5 <= confidence < 1:
        raise ModelInputError("campaign.confidence", confidence, "must be in [0.5, 1)")
    f_range = c.get("f_range_hz", [1.0, 80.0])
    if (not isinstance(f_range, list) or len(f_range) != 2 or not all(isinstance(x, (int, float)) for x in f_range)
            or not 0 < f_range[0] < f_range[1]):
        raise ModelInputError("campaign.f_range_hz", f_range, "must be [fmin, fmax] with 0 < fmin < fmax (Hz)")
    fs = c.get("fs_hz", 2000.0)
    if isinstance(fs, bool) or not isinstance(fs, (int, float)) or fs < 2.5 * f_range[1]:
        raise ModelInputError("campaign.fs_hz", fs, f"must be a number >= 2.5 x fmax = {2.5 * f_range[1]:g} Hz")

    r = raw.get("run", {})
    check_keys("run.", r, _RUN)
    systems = _systems(raw.get("systems", {}))
    speeds = _list("run.speeds_kmh", r["speeds_kmh"], float) if "speeds_kmh" in r else None
    modes = _list("run.modes", r.get("modes", ["fixed"]), str, allowed=_MODES)
    seeds = _seeds(r.get("seeds", [1]))
    methods = _list("run.methods", r.get("methods", ["random_phase"]), str, allowed=_METHODS)
    spectra = _list("run.spectra", r.get("spectra", ["system"]), str)
    contacts = _list("run.contacts", r.get("contacts", ["linear"]), str, allowed=_CONTACTS)
    scales = _list("run.irregularity_scales", r.get("irregularity_scales", [1.0]), float)
    dur = r.get("duration_s", {})
    if not isinstance(dur, dict):
        dur = {m: dur for m in _MODES}
    check_keys("run.duration_s.", dur, set(_MODES))
    durations = {}
    for m in modes:
        d = dur.get(m, _DEFAULT_DURATION[m])
        if isinstance(d, bool) or not isinstance(d, (int, float)) or not d > 0:
            raise ModelInputError(f"run.duration_s.{m}" if isinstance(r.get("duration_s"), dict) else "run.duration_s",
                                  d, "must be a number > 0 (s)")
        durations[m] = float(d)

    tasks: dict = {}
    base = load_system()
    for sys_name0, overrides, case_speed in systems:
        for spec_name in spectra:
            for scale in scales:
                sets = dict(overrides)
                if spec_name != "system":
                    sets.update(_spectrum_overrides(spec_name))
                sys_name = sys_name0
                if scale != 1.0:  # the level of the irregularity: its spectrum times scale (RMS x sqrt(scale))
                    a_v = (base.with_overrides(sets) if sets else base).irregularity.A_v
                    sets["irregularity.A_v"] = a_v * scale
                    sys_name = f"{sys_name0} x{scale:g}"
                try:
                    system = base.with_overrides(sets) if sets else base
                except ModelInputError as exc:
                    raise ModelInputError(f"systems ({sys_name}): {exc.field}", exc.value, exc.allowed) from None
                toml_text = system.to_toml()
                for v in (speeds if speeds is not None else [case_speed or 250.0]):
                    for mode in modes:
                        for method in methods:
                            for contact in contacts:
                                for seed in seeds:
                                    config = {"mode": mode, "speed_kmh": v, "seed": seed, "method": method,
                                              "duration_s": durations[mode], "fs_hz": float(fs),
                                              "f_range_hz": [float(x) for x in f_range],
                                              "confidence": float(confidence)}
                                    if contact != "linear":  # linear tasks keep the keys they had
                                        config["contact"] = contact
                                    spec = {"case": sys_name, "spectrum": spec_name, "overrides": sets,
                                            "system_toml": toml_text, "config": config, "channels": channels,
                                            "irregularity_scale": scale}
                                    key = task_key(spec)
                                    if key in tasks:  # the same system and run under another name: one task
                                        tasks[key]["aliases"].append(sys_name)
                                    else:
                                        tasks[key] = {**spec, "aliases": []}
    return Campaign(name=str(name), keep_logs=keep_logs, retries=retries, tasks=tasks, source=str(p),
                    description=str(c.get("description", "")))


def run_task(spec: dict, log_dir: str | None, keep_logs: bool) -> dict:
    """One campaign task on a worker: simulate, compare, summarise.

    Parameters
    ----------
    spec : dict
        ``system_toml`` (resolved system), ``config`` (``mode``, ``speed_kmh``, ``seed``,
        ``method``, ``duration_s``, ``fs_hz``, ``f_range_hz``, ``confidence``), ``channels``,
        ``case``, ``spectrum``, ``overrides``.
    log_dir : str or None
        Folder for kept MCAP logs (shared with the client on a cluster); None keeps none.
    keep_logs : bool
        Keep the log even if the task passes.

    Returns
    -------
    dict
        ``passed``, per-channel ``channels`` (verdict, failed and allowed bands, RMS ratio
        with interval, bands with ratio and interval), ``transfer``, ``run``, ``timings``
        (wall-clock, the only part that differs between identical runs), ``log``.
    """
    from freqsolver.allocator import tune_allocator

    from .pipeline import VerifyConfig, simulate_and_compare

    tune_allocator()  # a worker process is not a CLI: tune it as the CLIs do (idempotent)
    t0 = time.perf_counter()
    cfg = spec["config"]
    system = System.from_toml(spec["system_toml"], source=f"campaign:{spec['case']}")
    mode = cfg["mode"]
    vc = VerifyConfig(speed=cfg["speed_kmh"] / 3.6, modes=(mode,), durations={mode: cfg["duration_s"]}, seed=cfg["seed"],
                      method=cfg["method"], fs=cfg["fs_hz"], f_range=tuple(cfg["f_range_hz"]),
                      confidence=cfg["confidence"], rrd=False, progress=False, contact=cfg.get("contact", "linear"))
    key = task_key(spec)
    with tempfile.TemporaryDirectory(prefix="railvib-task-") as tmp:
        with _console_captured() as console:
            cmp, runs, _logs, timings = simulate_and_compare(system, vc, tmp)
        m = cmp["modes"][mode]
        settings = _welch_settings(m)
        chans = {n: _with_band_powers(m["channels"][n], cmp["spectra"], mode, n, settings)
                 for n in spec["channels"] if n in m["channels"]}
        passed = all(c["passed"] for c in chans.values())
        kept = None
        if log_dir is not None and (keep_logs or not passed):
            os.makedirs(log_dir, exist_ok=True)
            kept = os.path.join(log_dir, f"{key}-{mode}.mcap")
            tmp_target = kept + f".{os.getpid()}.part"
            shutil.copyfile(os.path.join(tmp, f"{mode}.mcap"), tmp_target)
            os.replace(tmp_target, kept)
    timings["task"] = time.perf_counter() - t0
    run_facts = runs[mode]
    return {"format": TASK_FORMAT, "key": key, "case": spec["case"], "aliases": spec.get("aliases", []),
            "spectrum": spec["spectrum"],
            "overrides": spec["overrides"], "config": cfg, "version": __version__, "passed": passed,
            "channels": chans, "transfer": {n: v for n, v in m["transfer"].items() if n in chans},
            "welch": m["welch"], "channel_false_alarm": m["channel_false_alarm"],
            "analytic": m.get("analytic", "stationary (freqsolver.solve)"), "lines": m.get("lines"),
            "run": {"simulated_s": run_facts["simulated_s"]},
            "timings": {**timings, "timesim_wall_s": run_facts["wall_s"]},
            "log": os.path.basename(kept) if kept else None, "console": console,
            "irregularity_scale": spec.get("irregularity_scale", 1.0), "contact": task_contact(m.get("contact"))}


def task_contact(contact: dict | None) -> dict | None:
    """The part of a mode's ``contact`` summary a campaign keeps per task: the equivalent linearisation's
    verdicts and stiffness, and per wheel the judged safety figures and the largest force (not the
    measured curves and histograms, which the report of a single run draws)."""
    if not contact:
        return None
    eq = contact.get("equivalent")
    out = {"law": contact["law"]}
    if eq:
        out["equivalent"] = {"closure": eq["closure"], "k_ratio": eq["k_ratio"], "iterations": eq["iterations"],
                             "passed": eq["passed"],
                             "channels": {n: {k: c[k] for k in ("passed", "n_failed", "n_bands")}
                                          for n, c in eq["channels"].items()}}
    saf = contact["safety"]
    out["safety"] = {"P0": saf["P0"], "confidence": saf["confidence"],
                     "wheels": {j: {"figures": w["figures"], "largest": w["largest"],
                                    "n_separations": w["measured"]["n_separations"],
                                    "dq_q_rms": w["measured"]["dq_q_rms"]}
                                for j, w in saf["wheels"].items()}}
    return out


@contextlib.contextmanager
def _console_captured(max_lines: int = 20):
    """Capture what the task writes to file descriptor 1 (Exudyn's C++ solver console).

    On a worker those lines would go to the terminal of whoever started it, in between
    the campaign's progress bar, once per task; the distinct lines are kept in the task's
    result instead (``console``) and counted in ``campaign.html``.

    Yields
    ------
    list of str
        Filled on exit with the distinct non-empty lines (at most ``max_lines``).
    """
    lines: list = []
    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as tf:
        os.dup2(tf.fileno(), 1)
        try:
            yield lines
        finally:
            sys.stdout.flush()
            os.dup2(saved, 1)
            os.close(saved)
            tf.seek(0)
            text = tf.read().decode("utf-8", errors="replace")
            lines.extend(list(dict.fromkeys(x.strip() for x in text.splitlines() if x.strip()))[:max_lines])


def _welch_settings(m: dict):
    """The :class:`~verify.welch.WelchSettings` of a mode's estimates, from its summary (``fs_hz``, ``welch``)."""
    from .welch import WelchSettings

    w = m["welch"]
    return WelchSettings(fs=m["fs_hz"], nperseg=w["nperseg"], noverlap=w["noverlap"], window=w["window"],
                         detrend=w["detrend"], discard_s=w["discard_s"])


def _with_band_powers(ch: dict, spectra: dict, mode: str, name: str, settings) -> dict:
    """A channel's summary with each band's measured and analytic band powers added.

    ``power_est`` [unit^2] sums the Welch estimate over the band's bins as the verdict
    does (:func:`verify.bands.band_bins`: bins ``j df`` in ``[f1, f2)``); for a moving
    log it is the estimate after the sleeper-passing lines were subtracted.
    ``power_stationary`` and, for a moving log, ``power_moving`` [unit^2] integrate the
    stationary (``freqsolver.solve``) and moving-frame (``freqsolver.moving``) analytic
    PSDs on the report grid over the realised span. The verdict's ``ratio`` is relative
    to the spectrum of its own frame, so the moving-vs-fixed departure is formed from
    these powers: measured ``P_est(moving) / P_est(fixed)`` and predicted
    ``power_moving / power_stationary`` (:func:`departures`).

    ``settings`` is the estimate's :class:`~verify.welch.WelchSettings` (:func:`_welch_settings`).
    """
    from .bands import Band, band_bins, integrate_loglog

    psd = spectra[f"{mode}/{name}/psd"]
    fa = spectra["analytic_f"]
    sa = spectra[f"analytic/{name}"]
    sm = spectra.get(f"analytic_moving/{name}") if mode == "moving" else None
    bands = []
    for b in ch["bands"]:
        j0, j1, lo, hi = band_bins(settings, Band(fc=b["fc"], f1=b["f1"], f2=b["f2"]))
        e = {**b, "power_est": float(np.sum(psd[j0:j1 + 1]) * settings.df),
             "power_stationary": float(integrate_loglog(fa, sa, lo, hi))}
        if sm is not None:
            e["power_moving"] = float(integrate_loglog(fa, sm, lo, hi))
        bands.append(e)
    return {**ch, "bands": bands}


def _finished(tasks_dir: Path) -> set:
    done = set()
    if tasks_dir.is_dir():
        for f in tasks_dir.glob("*.json"):
            try:
                d = json.loads(f.read_text())
            except (OSError, ValueError):
                continue  # unreadable: the task runs again
            if d.get("format") == TASK_FORMAT and d.get("key") == f.stem:
                done.add(f.stem)
    return done


def run_campaign(campaign: Campaign, out: str | Path, *, scheduler: str | None = None, workers: int | None = None,
                 resume: bool = False, progress: bool = True) -> dict:
    """Run a campaign's unfinished tasks on Dask, then aggregate.

    Parameters
    ----------
    campaign : Campaign
    out : str or Path
        Results folder: ``tasks/<key>.json``, ``logs/``, ``campaign.parquet``, ``campaign.html``.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler (default: a local cluster).
    workers : int, optional
        Local cluster size (default: one process per core).
    resume : bool
        Continue a campaign in ``out``: finished tasks are skipped.
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    dict
        ``n_tasks``, ``skipped``, ``ran``, ``errors`` (key -> message), ``wall_s`` and
        the :func:`aggregate` figures.
    """
    from freqsolver.tasks import check_resume, run_keyed

    out = Path(out)
    tasks_dir = out / "tasks"
    done = _finished(tasks_dir) & set(campaign.tasks)
    check_resume(out, done, resume, "finished tasks of this campaign")
    tasks_dir.mkdir(parents=True, exist_ok=True)
    manifest = {k: {"case": s["case"], "aliases": s["aliases"], "spectrum": s["spectrum"], **s["config"]}
                for k, s in campaign.tasks.items()}
    atomic_write_text(out / "tasks.json", json.dumps({"campaign": campaign.name, "source": campaign.source,
                                                      "version": __version__, "tasks": manifest}, indent=1))
    todo = {k: (s, str((out / "logs").resolve()), campaign.keep_logs) for k, s in campaign.tasks.items() if k not in done}
    t0 = time.perf_counter()

    def write(key, result):
        atomic_write_bytes(tasks_dir / f"{key}.json", json.dumps(result, indent=None, allow_nan=True).encode())

    errors, _ = run_keyed(run_task, todo, write, label=f"campaign {campaign.name}", skipped=len(done),
                          scheduler=scheduler, workers=workers, retries=campaign.retries, progress=progress)
    if errors:
        atomic_write_text(out / "errors.json", json.dumps(errors, indent=1))
    agg = aggregate(out, campaign)
    return {"n_tasks": len(campaign.tasks), "skipped": len(done), "ran": len(todo) - len(errors), "errors": errors,
            "wall_s": time.perf_counter() - t0, **agg}


# ---------------------------------------------------------------------------
# Aggregation


def _load_results(out: Path, keys) -> list[dict]:
    res = []
    for k in sorted(keys):
        f = out / "tasks" / f"{k}.json"
        if f.exists():
            res.append(json.loads(f.read_text()))
    return res


def _table(results: list[dict]) -> dict:
    cols: dict[str, list] = {k: [] for k in (
        "task", "case", "spectrum", "mode", "speed_kmh", "seed", "method", "duration_s", "task_passed", "channel",
        "channel_passed", "n_bands", "n_failed", "allowed_failures", "rms_ratio", "rms_ratio_lo", "rms_ratio_hi",
        "band_fc_hz", "band_f1_hz", "band_f2_hz", "band_ratio", "band_ci_lo", "band_ci_hi", "band_passed",
        "task_wall_s")}
    for r in results:
        cfg = r["config"]
        for ch, c in r["channels"].items():
            for b in c["bands"]:
                for k, v in (("task", r["key"]), ("case", r["case"]), ("spectrum", r["spectrum"]), ("mode", cfg["mode"]),
                             ("speed_kmh", cfg["speed_kmh"]), ("seed", cfg["seed"]), ("method", cfg["method"]),
                             ("duration_s", cfg["duration_s"]), ("task_passed", r["passed"]), ("channel", ch),
                             ("channel_passed", c["passed"]), ("n_bands", c["n_bands"]), ("n_failed", c["n_failed"]),
                             ("allowed_failures", c["allowed_failures"]), ("rms_ratio", c["rms_ratio"]),
                             ("rms_ratio_lo", c["rms_ratio_ci"][0]), ("rms_ratio_hi", c["rms_ratio_ci"][1]),
                             ("band_fc_hz", b["fc"]), ("band_f1_hz", b["f1"]), ("band_f2_hz", b["f2"]),
                             ("band_ratio", b["ratio"]), ("band_ci_lo", b["ci_lo"]), ("band_ci_hi", b["ci_hi"]),
                             ("band_passed", b["passed"]), ("task_wall_s", r["timings"].get("task", float("nan")))):
                    cols[k].append(v)
    return cols


def calibration(results: list[dict], confidence: float = 0.95, mode: str = "fixed") -> dict:
    """Empirical false-alarm rate and band coverage of one mode's verdicts.

    Every task of the mode on a correct model is a trial (``moving`` tasks are judged
    against the moving-frame spectra with the same band statistics, so the same claims
    apply): a failing channel is a false
    alarm (claim: probability <= ``channel_false_alarm`` = 1e-4 per channel), a failing
    task (any channel) a false alarm of the verdict (claim: <= the channel count times
    1e-4, a union bound), and a band whose interval misses 1 a non-covering band
    (claim: coverage = the per-band confidence). Channels and bands of one task share
    one irregularity sample and are correlated, so the intervals over channels and
    bands are optimistic; the per-task figures are exact binomial.

    Parameters
    ----------
    results : list of dict
        Task results (only those of ``mode`` are used).
    confidence : float
        Level of the binomial intervals.
    mode : {"fixed", "moving"}

    Returns
    -------
    dict
        ``n_tasks``, ``n_samples`` (distinct irregularity samples: seed, spectrum, method),
        ``task`` / ``channel`` (``k``, ``n``, ``rate``, ``ci``, ``claim``), ``coverage``
        (overall and per band centre: ``k``, ``n``, ``rate``, ``ci``, ``claim`` and
        ``ci_by_seed``, the Student-t interval over the irregularity samples),
        ``per_channel`` (channel -> false alarms and coverage).
    """
    fixed = [r for r in results if r["config"]["mode"] == mode]
    out: dict = {"n_tasks": len(fixed), "mode": mode}
    if not fixed:
        return out
    n_ch = len(fixed[0]["channels"])
    claim_c = float(fixed[0].get("channel_false_alarm", CHANNEL_FALSE_ALARM))
    conf_band = float(fixed[0]["config"]["confidence"])
    kt = sum(1 for r in fixed if not r["passed"])
    kc = sum(1 for r in fixed for c in r["channels"].values() if not c["passed"])
    nc = sum(len(r["channels"]) for r in fixed)

    def entry(k, n, claim):
        return {"k": int(k), "n": int(n), "rate": k / n if n else float("nan"), "ci": binomial_ci(k, n, confidence),
                "claim": claim}

    out["task"] = entry(kt, len(fixed), min(1.0, n_ch * claim_c))
    out["channel"] = entry(kc, nc, claim_c)
    per_band: dict = {}
    per_channel: dict = {}
    for r in fixed:
        for name, c in r["channels"].items():
            pc = per_channel.setdefault(name, [0, 0, 0, 0])
            pc[0] += 0 if c["passed"] else 1
            pc[1] += 1
            for b in c["bands"]:
                pb = per_band.setdefault(round(b["fc"], 4), [0, 0])
                pb[0] += 1 if b["passed"] else 0
                pb[1] += 1
                pc[2] += 1 if b["passed"] else 0
                pc[3] += 1
    kb = sum(v[0] for v in per_band.values())
    nb = sum(v[1] for v in per_band.values())
    out["coverage"] = {"all": entry(kb, nb, conf_band),
                       "bands": {fc: entry(*v, conf_band) for fc, v in sorted(per_band.items())}}
    # The irregularity samples are the independent trials: tasks of one seed (and spectrum
    # and synthesis method) share one profile whatever the case or speed, so the coverage
    # fractions are pooled per sample and the interval is Student t over the samples; it
    # holds however the channels, bands and cases of one sample are correlated.
    groups: dict = {}
    for r in fixed:
        g = groups.setdefault((r["config"]["seed"], r["spectrum"], r["config"]["method"]),
                              {fc: [0, 0] for fc in per_band})
        for c in r["channels"].values():
            for b in c["bands"]:
                e = g[round(b["fc"], 4)]
                e[0] += 1 if b["passed"] else 0
                e[1] += 1
    per_seed = {fc: [g[fc][0] / g[fc][1] for g in groups.values() if g[fc][1]] for fc in per_band}
    per_seed_all = [sum(v[0] for v in g.values()) / sum(v[1] for v in g.values()) for g in groups.values()]
    out["n_samples"] = len(groups)
    out["coverage"]["all"]["ci_by_seed"] = _mean_ci(per_seed_all, confidence)
    for fc, x in per_seed.items():
        out["coverage"]["bands"][fc]["ci_by_seed"] = _mean_ci(x, confidence)
    out["per_channel"] = {n: {"false_alarm": entry(v[0], v[1], claim_c), "coverage": entry(v[2], v[3], conf_band)}
                          for n, v in per_channel.items()}
    out["interval_confidence"] = confidence
    return out


def _mean_ci(x, confidence: float) -> tuple[float, float]:
    """Student-t interval of the mean of independent fractions, clipped to [0, 1] (NaNs for fewer than 2)."""
    from scipy import stats

    x = np.asarray(x, float)
    if x.size < 2:
        return float("nan"), float("nan")
    h = stats.t.ppf(0.5 + confidence / 2, x.size - 1) * x.std(ddof=1) / math.sqrt(x.size)
    return float(max(x.mean() - h, 0.0)), float(min(x.mean() + h, 1.0))


def _group_rates(results: list[dict], key) -> dict:
    g: dict = {}
    for r in results:
        for case in [r["case"], *r.get("aliases", [])]:  # a task shared by two cases counts for both
            k = key({**r, "case": case})
            e = g.setdefault(k, [0, 0])
            e[0] += 1 if r["passed"] else 0
            e[1] += 1
            if k == key({**r, "case": None}):
                break  # the grouping does not depend on the case
    return {k: {"k": v[0], "n": v[1], "rate": v[0] / v[1], "ci": binomial_ci(v[0], v[1])} for k, v in sorted(g.items())}


def departures(results: list[dict]) -> dict:
    """Moving-vs-fixed band power departure [dB] per channel and speed, measured and predicted.

    The physics figure, not a verdict: how much the moving vehicle's response departs
    from the fixed-vehicle (stationary) one. Measured: the ``moving`` and ``fixed``
    tasks of the same case, spectrum, speed, seed and method are paired and the ratio
    of their estimated band powers (``power_est``, :func:`_with_band_powers`) taken;
    per pair and channel the largest ``|10 log10|`` over the common bands, signed, and
    its mean over the seeds (and cases). Predicted: the same statistic of the analytic
    moving-frame / stationary band powers of the moving tasks (no pairing needed).
    Task files without band powers (written before they were recorded) are skipped.

    Parameters
    ----------
    results : list of dict

    Returns
    -------
    dict
        ``measured`` and ``predicted``: channel -> {speed_kmh -> largest departure [dB]};
        ``at_hz``: channel -> {speed_kmh -> band centre of the predicted largest one [Hz]}.
    """
    def largest(pairs):
        db = [(10 * math.log10(a / b), fc) for a, b, fc in pairs if a > 0 and b > 0]
        return max(db, key=lambda t: abs(t[0])) if db else None

    by = {}
    for r in results:
        c = r["config"]
        by[(r["case"], r["spectrum"], c["speed_kmh"], c["seed"], c["method"], c["mode"])] = r
    meas: dict = {}
    pred: dict = {}
    at: dict = {}
    for (case, spec, v, seed, meth, mode), rm in by.items():
        if mode != "moving":
            continue
        rf = by.get((case, spec, v, seed, meth, "fixed"))
        for ch, cm in rm["channels"].items():
            if ch.startswith("irregularity") or not cm["bands"] or "power_moving" not in cm["bands"][0]:
                continue
            p = largest((b["power_moving"], b["power_stationary"], b["fc"]) for b in cm["bands"])
            if p is not None:  # the same for every seed; a mean over cases if there are several
                pred.setdefault(ch, {}).setdefault(v, []).append(p[0])
                at.setdefault(ch, {}).setdefault(v, p[1])
            if rf is None or ch not in rf["channels"]:
                continue
            bf = {round(b["fc"], 4): b.get("power_est") for b in rf["channels"][ch]["bands"]}
            m = largest((b["power_est"], bf[round(b["fc"], 4)], b["fc"]) for b in cm["bands"]
                        if bf.get(round(b["fc"], 4)) is not None)
            if m is not None:
                meas.setdefault(ch, {}).setdefault(v, []).append(m[0])
    return {"measured": {ch: {v: float(np.mean(x)) for v, x in sorted(d.items())} for ch, d in meas.items()},
            "predicted": {ch: {v: float(np.mean(x)) for v, x in sorted(d.items())} for ch, d in pred.items()},
            "at_hz": {ch: dict(sorted(d.items())) for ch, d in at.items()}}


def _console_total(results: list[dict]) -> dict:
    """Distinct solver console lines of the tasks -> how many tasks printed each."""
    c: dict = {}
    for r in results:
        for line in r.get("console") or []:
            c[line] = c.get(line, 0) + 1
    return dict(sorted(c.items(), key=lambda kv: -kv[1]))


def _lines_total(results: list[dict]) -> dict | None:
    """Sleeper-passing line amplitudes of the moving tasks inside their intervals (reported, not in the verdict)."""
    from .summary import LinesSummary

    recs = [LinesSummary.from_dict(r["lines"], f"task {r.get('key', '?')}: lines") for r in results
            if r["config"]["mode"] == "moving" and r.get("lines")]
    if not recs:
        return None
    k, n = sum(x.n_passed for x in recs), sum(x.n_checked for x in recs)
    return {"k": k, "n": n, "rate": k / n if n else float("nan"), "ci": binomial_ci(k, n), "tasks": len(recs)}


def aggregate(out: str | Path, campaign: Campaign) -> dict:
    """Write ``campaign.parquet``, ``summary.json`` and ``campaign.html`` from the task results.

    Parameters
    ----------
    out : str or Path
        Results folder.
    campaign : Campaign

    Returns
    -------
    dict
        ``finished``, ``pass_rate`` (per mode), ``calibration``, ``departures``.
    """
    from freqsolver.parquet import write_table

    out = Path(out)
    results = _load_results(out, campaign.tasks)
    linear = [r for r in results if r["config"].get("contact", "linear") == "linear"]
    cols = _table(results)
    write_table(out / "campaign.parquet", cols, metadata={"campaign": campaign.name, "version": __version__,
                                                          "rows": "one per (task, channel, band)"})
    summary = {"campaign": campaign.name, "source": campaign.source, "version": __version__,
               "description": campaign.description, "n_tasks": len(campaign.tasks), "finished": len(results),
               "pass_rate": {"mode": _group_rates(results, lambda r: r["config"]["mode"]),
                             "case": _group_rates(results, lambda r: f"{r['case']} ({r['config']['mode']})"),
                             "speed_kmh": _group_rates(results, lambda r: f"{r['config']['speed_kmh']:g} "
                                                                          f"({r['config']['mode']})")},
               # the calibration assumes the model is right: the linear twin against the linear spectra only
               "calibration": calibration(linear), "calibration_moving": calibration(linear, mode="moving"),
               "analytic": {r["config"]["mode"]: r.get("analytic", "stationary (freqsolver.solve)") for r in results},
               "lines": _lines_total(results), "departures": departures(results),
               "console": _console_total(results),
               "task_wall_s": {"median": float(np.median([r["timings"]["task"] for r in results])) if results else None,
                               "total": float(sum(r["timings"]["task"] for r in results))}}
    rows = validity_rows(results)
    if rows:  # a Hertz campaign: the validity map of the contact models (verify.validity)
        from freqsolver.parquet import write_table as _wt

        _wt(out / "validity.parquet", {k: [r[k] for r in rows] for k in ROW_KEYS},
            metadata={"campaign": campaign.name, "rows": "one per Hertz task (worst wheel)"})
        vmap = validity_map(rows)
        summary["validity"] = {"rows": rows, "first_failures": {p: {f"{v:g}": x for v, x in d.items()}
                                                               for p, d in first_failures(vmap).items()},
                               "cells": [{"speed_kmh": v, "scale": a, **c} for (v, a), c in vmap["cells"].items()]}
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1, default=str))
    atomic_write_text(out / "campaign.html", _html(summary, validity_context(vmap) if rows else None))
    return {"finished": len(results), "pass_rate": summary["pass_rate"]["mode"],
            "calibration": summary["calibration"], "departures": summary["departures"]}


def _rate_table(title: str, rates: dict, pivot: bool = False) -> dict:
    """Pass rates as a table's data; ``pivot``: keys ``"<level> (<mode>)"`` as rows by level, a column per mode."""
    if not pivot:
        return {"title": title, "modes": [""], "rows": [(str(k), [e]) for k, e in rates.items()]}
    cells: dict = {}
    modes: list = []
    for k, e in rates.items():
        level, _, mode = str(k).rpartition(" (")
        mode = mode.rstrip(")")
        cells.setdefault(level, {})[mode] = e
        if mode not in modes:
            modes.append(mode)
    return {"title": title, "modes": modes, "rows": [(lv, [d.get(m) for m in modes]) for lv, d in cells.items()]}


_FIG_DPI = 130  # 6.4 in wide -> 832 px: the page's width at its 60em, legible labels

_DEP_CHANNELS = ("contact1.force", "wheelset1.bounce.acc", "rail1.acc", "bogie1.bounce.acc", "carbody.bounce.acc")


def _departure_png(dep: dict) -> bytes | None:
    from .plots import figure_png, new_figure

    meas, pred = dep.get("measured", {}), dep.get("predicted", {})
    names = [n for n in _DEP_CHANNELS if n in meas or n in pred]
    if not names:
        return None
    fig, ax = new_figure(size=(6.4, 4.4))
    for i, n in enumerate(names):
        col = f"C{i}"
        if n in pred:
            v = sorted(pred[n])
            ax.plot(v, [pred[n][x] for x in v], color=col, lw=1.2, label=f"{n} predicted")
        if n in meas:
            v = sorted(meas[n])
            ax.plot(v, [meas[n][x] for x in v], color=col, ls="none", marker="o", ms=4, label=f"{n} measured")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set_xlabel("speed [km/h]")
    ax.set_ylabel("largest moving/fixed band departure [dB]")
    fig.subplots_adjust(top=0.74)
    ax.legend(fontsize=7, frameon=False, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2)  # above the data
    return figure_png(fig, dpi=_FIG_DPI)


def _departure_table(dep: dict) -> dict:
    """Measured and predicted largest departure [dB] per channel (not .disp/.vel) and speed [km/h]."""
    meas, pred = dep.get("measured", {}), dep.get("predicted", {})
    names = [n for n in {**pred, **meas} if not n.endswith((".disp", ".vel"))]
    speeds = sorted({v for d in (*meas.values(), *pred.values()) for v in d})
    return {"speeds": [f"{float(v):g}" for v in speeds], "rows": [(n, [(meas.get(n, {}).get(v), pred.get(n, {}).get(v)) for v in speeds])
                                       for n in names]}


def _coverage_png(cal: dict) -> bytes | None:
    from .plots import figure_png, new_figure

    bands = cal.get("coverage", {}).get("bands")
    if not bands:
        return None
    fig, ax = new_figure(size=(6.4, 3.9))
    fc = np.array([float(k) for k in bands])
    rate = np.array([e["rate"] for e in bands.values()])
    lo = np.array([e["ci"][0] for e in bands.values()])
    hi = np.array([e["ci"][1] for e in bands.values()])
    lo_t = np.array([e.get("ci_by_seed", e["ci"])[0] for e in bands.values()])
    hi_t = np.array([e.get("ci_by_seed", e["ci"])[1] for e in bands.values()])
    ax.errorbar(fc * 1.02, rate, yerr=[rate - lo_t, hi_t - rate], fmt="none", ecolor="0.6", capsize=2,
                label="95 % interval over seeds")
    ax.errorbar(fc, rate, yerr=[rate - lo, hi - rate], fmt="o", ms=3, capsize=2,
                label="empirical coverage (95 % Clopper-Pearson, channels pooled)")
    claim = next(iter(bands.values()))["claim"]
    ax.axhline(claim, color="C3", lw=1, label=f"claim {claim:g}")
    ax.set_xscale("log")
    ax.set_xlim(fc.min() / 1.3, fc.max() * 1.3)
    ticks = [t for t in (1, 2, 5, 10, 20, 50, 100) if fc.min() / 1.3 <= t <= fc.max() * 1.3]
    ax.set_xticks([], minor=True)
    ax.set_xticks(ticks, [f"{t:g}" for t in ticks])
    ax.set_xlabel("third-octave band centre [Hz]")
    ax.set_ylabel("coverage of the band interval")
    fig.subplots_adjust(top=0.82)
    ax.legend(fontsize=7, frameon=False, loc="lower center", bbox_to_anchor=(0.5, 1.0), ncol=2)  # above the data
    return figure_png(fig, dpi=_FIG_DPI)


def _calibration(cal: dict, title: str, anchor: str) -> dict:
    """One verdict's calibration: false-alarm rates, coverage overall and per band, the lowest-coverage channels."""
    worst = sorted(cal["per_channel"].items(), key=lambda kv: kv[1]["coverage"]["rate"])[:10]
    return {"id": anchor, "title": title, "task": cal["task"], "channel": cal["channel"],
            "coverage": cal["coverage"]["all"], "n_tasks": cal["n_tasks"], "n_samples": cal["n_samples"],
            "png": _coverage_png(cal), "bands": [(float(fc), e) for fc, e in cal["coverage"]["bands"].items()],
            "worst": worst}


def _verdict(s: dict) -> dict:
    """The page's first word: how many tasks pass per mode, and whether every task finished."""
    rates = (s.get("pass_rate") or {}).get("mode") or {}
    n_pass = sum(e["k"] for e in rates.values())
    n = sum(e["n"] for e in rates.values())
    unfinished = s["n_tasks"] - s["finished"]
    passed = bool(n) and n_pass == n and not unfinished
    headline = ("every task passed" if passed else f"{n - n_pass} of {n} finished tasks failed".upper()
                + (f", {unfinished} unfinished".upper() if unfinished else ""))
    return {"passed": passed, "n": n, "n_failed": n - n_pass, "unfinished": unfinished, "headline": headline,
            "counts": "; ".join(f"{m}: {e['k']} of {e['n']} tasks pass" for m, e in rates.items())}


_CALIBRATIONS = (("calibration", "Calibration of the fixed-mode verdict (correct model: every failure is a false alarm)"),
                 ("calibration_moving", "Calibration of the moving-mode verdict (against the moving-frame spectra; "
                                        "same claims)"))


def _html(s: dict, validity: dict | None = None) -> str:
    """``campaign.html`` from the campaign summary (verify/templates/campaign.html); ``validity``: the validity
    map as data for ``validity.html``, from :func:`verify.validity.validity_context` (None: no map)."""
    dep = s.get("departures") or {}
    departures = None
    if dep.get("measured") or dep.get("predicted"):
        departures = {"png": _departure_png(dep), **_departure_table(dep)}
    calibrations = [_calibration(s[k], title, k.replace("_", "-")) for k, title in _CALIBRATIONS
                    if (s.get(k) or {}).get("n_tasks")]
    nav = [("run", "Campaign"), ("pass-rates", "Pass rates")]
    nav += [("departures", "Moving vs fixed")] if departures else []
    nav += [("validity", "Validity map")] if validity else []
    nav += [(c["id"], "Calibration, " + ("moving" if c["id"].endswith("moving") else "fixed")) for c in calibrations]
    nav += [("console", "Solver messages")] if s.get("console") else []
    return templates.render(
        "campaign.html", title=f"Campaign {s['campaign']}", campaign=s["campaign"], nav=nav, verdict=_verdict(s),
        description=s.get("description") or "", finished=s["finished"], n_tasks=s["n_tasks"], version=s["version"],
        source=s["source"], median_s=s["task_wall_s"]["median"] or float("nan"),
        analytic=sorted((s.get("analytic") or {}).items()),
        rates=[_rate_table(title, s["pass_rate"][k], pivot=k != "mode")
               for k, title in (("mode", "mode"), ("case", "case"), ("speed_kmh", "speed km/h"))],
        lines=s.get("lines"), departures=departures, validity=validity, calibrations=calibrations,
        console=list((s.get("console") or {}).items()))
