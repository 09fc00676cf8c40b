"""``freqsolver sweep``: sampled parameter sweeps on Dask and global (Sobol) sensitivity.

A sweep file (TOML) names parameters by the same dotted keys as ``--set`` (plus
``speed_kmh``), each with a range and a distribution; the samples come from a grid,
a Latin hypercube or the Saltelli/Sobol sequence (SALib). Samples are cut into chunks
and one Dask task solves a chunk (:func:`evaluate_chunk`), sharing one
:class:`~freqsolver.solver.TrackCache`, so samples with an unchanged track reuse its
response. Each chunk's result is content-addressed (hash of the model settings, the
samples and the package version) and written atomically to ``DIR/chunks/<hash>.npy``;
``--resume`` skips chunks already there.

Frequencies: ``frequencies.n`` is the number of solved frequencies, placed as Gauss-Legendre nodes
inside the third-octave bands (4 per band, the rest in proportion to the band's width in Hz:
:func:`freqsolver.spectral.band_nodes_per_band`); ``fmin``/``fmax`` bound the bands. On the smoke
sweep 300 such nodes give each band's RMS within 1e-5 of the converged integral, where a global
log-spaced grid of 300 was up to 7.6 % off (car body, 80 Hz band: the geometric-filter valleys).

Output: per-sample RMS per third-octave band per channel (``samples.parquet``, a row per
sample, channel and band, carrying the parameter values under their keys), the same as
arrays (``sweep.npz``: ``rms`` with dims (sample, channel, band), ``X`` (sample,
parameter)), and for a Saltelli sweep the first-order and total Sobol indices with
bootstrap intervals per (channel, band) (``sobol.parquet``, ``sobol.png``).

``frame = "moving"`` solves the moving-frame model (:mod:`freqsolver.moving`, the vehicle
over the discrete supports) instead of the stationary one; the band RMS is then that of the
time-averaged random response (the deterministic sleeper-passing lines are not in it).

``model = "ishigami"`` evaluates the Ishigami function instead of the solver (three
parameters ``x1..x3``; closed-form indices, :data:`ISHIGAMI_INDICES`) through the same
sampling, chunking and analysis: the check of the whole path.
"""

from __future__ import annotations

import hashlib
import io
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from . import __version__
from .channels import parse as parse_channel
from .channels import unit as channel_unit
from .errors import ModelInputError
from .spectral import band_nodes_per_band, band_quadrature
from .spectral import third_octave  # re-exported: its home is freqsolver.spectral
from .io import atomic_write_bytes, atomic_write_text
from .params import SCHEMA, System, check_keys, load_system, read_spec_file

__all__ = ["Sweep", "load_sweep", "sample", "evaluate_chunk", "run_sweep", "sobol_indices", "third_octave",
           "ishigami", "ISHIGAMI_INDICES"]

_TOP = {"sweep", "parameters"}
_SWEEP = {"name", "description", "model", "method", "n", "seed", "chunk", "channels", "band_range_hz",
          "frequencies", "coupling", "frame", "bootstrap", "confidence", "system"}
_FREQ = {"fmin", "fmax", "n"}
_PARAM = {"range", "dist", "levels"}
_DISTS = ("uniform", "log_uniform")
_METHODS = ("saltelli", "lhs", "grid")
_MODELS = ("freqsolver", "ishigami")
_SPEED_KMH = 250.0  # [km/h] of the samples when speed_kmh is not a parameter (the CLIs' default)

#: Ishigami function (a = 7, b = 0.1) on [-pi, pi]^3: exact first-order and total indices
#: (Ishigami & Homma 1990; Saltelli et al. 2008, Sec. 4.6): V = a^2/8 + b pi^4/5 + b^2 pi^8/18 + 1/2.
ISHIGAMI_INDICES = {"S1": (0.3139051827, 0.4424111447, 0.0), "ST": (0.5575888553, 0.4424111447, 0.2436836726)}


def ishigami(X: np.ndarray, a: float = 7.0, b: float = 0.1) -> np.ndarray:
    """The Ishigami function ``sin x1 + a sin^2 x2 + b x3^4 sin x1``.

    Parameters
    ----------
    X : ndarray, shape (n, 3)
    a, b : float

    Returns
    -------
    ndarray, shape (n,)
    """
    return np.sin(X[:, 0]) + a * np.sin(X[:, 1]) ** 2 + b * X[:, 2] ** 4 * np.sin(X[:, 0])


@dataclass(frozen=True)
class Sweep:
    """A validated sweep.

    Attributes
    ----------
    name : str
    model : dict
        What a chunk needs (JSON-serialisable): ``kind``, ``system_toml``, ``f`` (the solved
        frequencies [Hz]: Gauss-Legendre nodes per band), ``coupling``, ``channels``,
        ``bands`` (rows ``fc, f1, f2`` [Hz]), ``nodes_per_band`` (ints summing to ``len(f)``).
    names : tuple of str
        Parameter keys (dotted system keys or ``speed_kmh``).
    X : ndarray, shape (n_samples, n_params)
        The samples, in the parameters' own units (SI; km/h for ``speed_kmh``).
    problem : dict
        SALib problem on the sampling scale (log for ``log_uniform``).
    method : str
    chunk : int
    bootstrap : int
    confidence : float
    seed : int
    source : str
    """

    name: str
    model: dict
    names: tuple
    X: np.ndarray
    problem: dict
    method: str
    chunk: int
    bootstrap: int
    confidence: float
    seed: int
    source: str


def _num(where, v, *, pos=False, integer=False, lo=None):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ModelInputError(where, v, "must be a finite number")
    if integer and (not isinstance(v, int) or v < (lo if lo is not None else 1)):
        raise ModelInputError(where, v, f"must be a whole number >= {lo if lo is not None else 1}")
    if pos and not v > 0:
        raise ModelInputError(where, v, "must be > 0")
    return v


def load_sweep(path: str | Path) -> Sweep:
    """Read, validate and sample a sweep file.

    Parameters
    ----------
    path : str or Path
        Sweep TOML file (a bare name is also looked up in the packaged ``data/sweeps/``).

    Returns
    -------
    Sweep

    Raises
    ------
    ModelInputError
        Unreadable file; unknown keys, parameters or channels; empty or inverted ranges;
        bad counts.
    """
    p, raw = read_spec_file(path, "sweeps", "SWEEP", "sweep")
    check_keys("", raw, _TOP)
    s = raw.get("sweep", {})
    if not isinstance(s, dict):
        raise ModelInputError("sweep", s, "must be a table")
    check_keys("sweep.", s, _SWEEP)
    kind = s.get("model", "freqsolver")
    if kind not in _MODELS:
        raise ModelInputError("sweep.model", kind, "must be one of " + ", ".join(map(repr, _MODELS)))
    method = s.get("method", "saltelli")
    if method not in _METHODS:
        raise ModelInputError("sweep.method", method, "must be one of " + ", ".join(map(repr, _METHODS)))
    n = _num("sweep.n", s.get("n", 64), integer=True, lo=2)
    if method == "saltelli" and n & (n - 1):
        raise ModelInputError("sweep.n", n, "must be a power of 2 for the Saltelli/Sobol sequence")
    seed = _num("sweep.seed", s.get("seed", 1), integer=True, lo=0)
    chunk = _num("sweep.chunk", s.get("chunk", 64), integer=True)
    bootstrap = _num("sweep.bootstrap", s.get("bootstrap", 200), integer=True, lo=10)
    confidence = _num("sweep.confidence", s.get("confidence", 0.95))
    if not 0.5 <= confidence < 1:
        raise ModelInputError("sweep.confidence", confidence, "must be in [0.5, 1)")

    params = raw.get("parameters", {})
    if not isinstance(params, dict) or not params:
        raise ModelInputError("parameters", params, "give at least one [parameters.\"<dotted.key>\"] table")
    allowed = {"x1", "x2", "x3"} if kind == "ishigami" else {k for k, v in SCHEMA.items() if v[0] == "float"} | {"speed_kmh"}
    names, bounds, dists, levels = [], [], [], []
    for key, spec in params.items():
        w = f"parameters.{key}"
        if key not in allowed:
            raise ModelInputError(w, key, "unknown parameter; allowed: " + ", ".join(sorted(allowed)))
        if not isinstance(spec, dict):
            raise ModelInputError(w, spec, "must be a table with range = [lo, hi] (and dist)")
        check_keys(f"{w}.", spec, _PARAM)
        rng = spec.get("range")
        if not (isinstance(rng, list) and len(rng) == 2):
            raise ModelInputError(f"{w}.range", rng, "must be [lo, hi]")
        lo, hi = (_num(f"{w}.range", x) for x in rng)
        if not hi > lo:
            raise ModelInputError(f"{w}.range", rng, "is empty: need lo < hi")
        dist = spec.get("dist", "uniform")
        if dist not in _DISTS:
            raise ModelInputError(f"{w}.dist", dist, "must be one of " + ", ".join(map(repr, _DISTS)))
        if dist == "log_uniform" and not lo > 0:
            raise ModelInputError(f"{w}.range", rng, "log_uniform needs lo > 0")
        names.append(key)
        bounds.append([math.log(lo), math.log(hi)] if dist == "log_uniform" else [float(lo), float(hi)])
        dists.append(dist)
        levels.append(_num(f"{w}.levels", spec.get("levels", n), integer=True, lo=2))
    problem = {"num_vars": len(names), "names": names, "bounds": bounds}
    X = sample(problem, method, n, seed, levels)
    for j, d in enumerate(dists):
        if d == "log_uniform":
            X[:, j] = np.exp(X[:, j])

    if kind == "ishigami":
        model = {"kind": "ishigami", "channels": ["y"], "bands": [[float("nan")] * 3]}
    else:
        model = _solver_model(s, names, X)
    return Sweep(name=str(s.get("name", p.stem)), model=model, names=tuple(names), X=X, problem=problem, method=method,
                 chunk=chunk, bootstrap=bootstrap, confidence=float(confidence), seed=seed, source=str(p))


def _solver_model(s: dict, names: list, X: np.ndarray) -> dict:
    from .solver import check_frequencies, default_frequencies

    system = load_system(s.get("system"))
    chans = s.get("channels", ["contact1.force", "carbody.bounce.acc"])
    if not isinstance(chans, list) or not chans:
        raise ModelInputError("sweep.channels", chans, "must be a non-empty list of channel names")
    for c in chans:
        try:
            parse_channel(c)
        except ModelInputError:
            raise ModelInputError("sweep.channels", c, "unknown channel; `freqsolver channels` lists them") from None
    fr = s.get("frequencies", {})
    check_keys("sweep.frequencies.", fr, _FREQ)
    fmin = _num("sweep.frequencies.fmin", fr.get("fmin", 0.5), pos=True)
    fmax = _num("sweep.frequencies.fmax", fr.get("fmax", 100.0), pos=True)
    n_freq = _num("sweep.frequencies.n", fr.get("n", 500), integer=True, lo=2)
    default_frequencies(fmin, fmax, n_freq)  # the same checks of the range as before
    br = s.get("band_range_hz", [1.0, 80.0])
    if not (isinstance(br, list) and len(br) == 2 and 0 < br[0] < br[1]):
        raise ModelInputError("sweep.band_range_hz", br, "must be [lo, hi] with 0 < lo < hi (Hz)")
    bands = third_octave(*br)
    if bands.size == 0 or bands[0, 1] < fmin or bands[-1, 2] > fmax:
        raise ModelInputError("sweep.band_range_hz", br, f"the bands' edges must lie within the frequency range "
                              f"{fmin:g}-{fmax:g} Hz, and at least one band centre in the range")
    # the n solved frequencies are Gauss-Legendre nodes per band, not one global grid: a log grid of 300
    # missed the car body's geometric-filter valleys by up to 7.6 % of a band's RMS (smoke sweep, 80 Hz band)
    if n_freq < 4 * bands.shape[0]:
        raise ModelInputError("sweep.frequencies.n", n_freq, f"must be >= {4 * bands.shape[0]}: 4 quadrature "
                              f"nodes per band for the {bands.shape[0]} bands of {br[0]:g}-{br[1]:g} Hz")
    counts = band_nodes_per_band(bands, n_freq)
    f, _ = band_quadrature(bands, counts)
    check_frequencies(f, system)
    coupling = s.get("coupling", "coupled")
    if coupling not in ("coupled", "independent"):
        raise ModelInputError("sweep.coupling", coupling, "must be 'coupled' or 'independent'")
    frame = s.get("frame", "stationary")
    if frame not in ("stationary", "moving"):
        raise ModelInputError("sweep.frame", frame, "must be 'stationary' (fixed vehicle, freqsolver.solve) or "
                              "'moving' (vehicle over the discrete supports, freqsolver.moving; ~100x the cost)")
    if frame == "moving":
        for c in chans:
            if c.startswith(("sleeper", "ballast")):
                raise ModelInputError("sweep.channels", c, "sleeper and ballast channels are not defined under a "
                                      "moving wheel; use frame = 'stationary' for them")
    # every sample must be a valid system (e.g. no zero stiffness): check the extremes now, not on a worker
    for row in (X.min(axis=0), X.max(axis=0)):
        _sample_system(system, names, row, _SPEED_KMH)
    if frame == "moving":  # and below the moving frame's speed limit (closed form: cheap for every sample)
        from .moving import check_moving_speed

        for row in X:
            sys_i, v = _sample_system(system, names, row, _SPEED_KMH)
            check_moving_speed(sys_i.track, v / 3.6, field="parameters.speed_kmh")
    return {"kind": "freqsolver", "system_toml": system.to_toml(), "f": [float(x) for x in f], "coupling": coupling,
            "frame": frame, "channels": list(chans), "bands": bands.tolist(),
            "nodes_per_band": [int(c) for c in counts], "speed_kmh": _SPEED_KMH}


def _sample_system(base, names, row, speed_kmh: float) -> tuple:
    """The system and the speed [km/h] of one sample: its ``speed_kmh`` column, else ``speed_kmh``."""
    sets = {k: float(x) for k, x in zip(names, row) if k != "speed_kmh"}
    v = float(row[names.index("speed_kmh")]) if "speed_kmh" in names else speed_kmh
    return (base.with_overrides(sets) if sets else base), v


def sample(problem: dict, method: str, n: int, seed: int, levels=None) -> np.ndarray:
    """Samples of a SALib problem.

    Parameters
    ----------
    problem : dict
        SALib problem (``num_vars``, ``names``, ``bounds`` on the sampling scale).
    method : {"saltelli", "lhs", "grid"}
        ``saltelli``: Sobol sequence in Saltelli's scheme, ``n (D + 2)`` rows (first-order
        and total indices); ``lhs``: ``n`` Latin-hypercube rows; ``grid``: the product of
        ``levels[j]`` evenly spaced values per parameter.
    n : int
    seed : int
    levels : list of int, optional
        Grid points per parameter (default ``n`` each).

    Returns
    -------
    ndarray, shape (n_samples, D)
    """
    if method == "saltelli":
        from SALib.sample import sobol as sobol_sample

        return np.asarray(sobol_sample.sample(problem, n, calc_second_order=False, seed=seed), float)
    if method == "lhs":
        from SALib.sample import latin

        return np.asarray(latin.sample(problem, n, seed=seed), float)
    axes = [np.linspace(lo, hi, levels[j] if levels else n) for j, (lo, hi) in enumerate(problem["bounds"])]
    return np.stack([g.ravel() for g in np.meshgrid(*axes, indexing="ij")], axis=1)


_QUADRATURE: dict = {}


def _quadrature(bands: np.ndarray, counts) -> tuple[np.ndarray, np.ndarray]:
    """:func:`~freqsolver.spectral.band_quadrature`, once per worker process and sweep (read-only arrays).

    Every chunk of a sweep has the same bands: the Gauss-Legendre nodes (an eigenvalue problem per
    band) cost ~0.7 ms per chunk otherwise.
    """
    key = (bands.tobytes(), bands.shape, tuple(int(c) for c in counts))
    if key not in _QUADRATURE:
        f, W = band_quadrature(bands, counts)
        f.flags.writeable = W.flags.writeable = False
        if len(_QUADRATURE) > 16:
            _QUADRATURE.clear()
        _QUADRATURE[key] = (f, W)
    return _QUADRATURE[key]


def evaluate_chunk(model: dict, names: tuple, X: np.ndarray) -> np.ndarray:
    """Evaluate a chunk of samples (one Dask task).

    Parameters
    ----------
    model : dict
        From :class:`Sweep`.
    names : tuple of str
        Parameter keys, one per column of ``X``.
    X : ndarray, shape (n, D)

    Returns
    -------
    ndarray, shape (n, n_channels, n_bands)
        RMS per band [channel unit] (Ishigami: the function value, one channel and band).
    """
    X = np.asarray(X, float)
    if model["kind"] == "ishigami":
        idx = [names.index(k) for k in ("x1", "x2", "x3")]
        return ishigami(X[:, idx])[:, None, None]
    from .allocator import tune_allocator
    from .solver import TrackCache, solve

    tune_allocator()  # a worker process is not a CLI: tune it as the CLIs do (idempotent)
    base = System.from_toml(model["system_toml"], source="sweep")
    f = np.asarray(model["f"])
    bands = np.asarray(model["bands"])
    f_nodes, W = _quadrature(bands, model["nodes_per_band"])  # W: (n_bands, nf) [Hz]
    if not np.array_equal(f_nodes, f):
        raise ValueError("sweep model: the frequencies are not the bands' quadrature nodes")
    cache = TrackCache()
    out = np.zeros((X.shape[0], len(model["channels"]), bands.shape[0]))
    for i, row in enumerate(X):
        system, v = _sample_system(base, names, row, model["speed_kmh"])
        # compiled chain: a sweep's hundreds of solves per worker repay loading numba (freqsolver.solver._compiled)
        res = solve(system, speed_kmh=v, f=f, coupling=model["coupling"], track_cache=cache,
                    frame=model.get("frame", "stationary"), engine="compiled")
        # moving frame: the time-averaged random part; the deterministic sleeper-passing lines are not in the RMS
        psd = np.stack([res.psd(c) for c in model["channels"]])  # (n_channels, nf)
        out[i] = np.sqrt(psd @ W.T)  # Gauss-Legendre per band
    return out


def _chunk_key(model: dict, names: tuple, X: np.ndarray) -> str:
    h = hashlib.sha256(json.dumps({"model": model, "names": list(names), "version": __version__}, sort_keys=True).encode())
    h.update(np.ascontiguousarray(X, dtype="<f8").tobytes())
    return "sweep-" + h.hexdigest()[:24]


def sobol_indices(problem: dict, Y: np.ndarray, *, bootstrap: int = 200, confidence: float = 0.95,
                  seed: int = 1) -> dict:
    """First-order and total Sobol indices with bootstrap intervals (SALib), per output column.

    Parameters
    ----------
    problem : dict
        The SALib problem the Saltelli samples were drawn from.
    Y : ndarray, shape (n_samples, n_out)
        Outputs in the sample order.
    bootstrap : int
        Bootstrap resamples.
    confidence : float
        Interval level.
    seed : int

    Returns
    -------
    dict
        ``S1``, ``S1_conf``, ``ST``, ``ST_conf``: arrays of shape (n_out, D); ``conf`` is the
        half-width of SALib's bootstrap interval at ``confidence``.
    """
    from SALib.analyze import sobol

    D = problem["num_vars"]
    out = {k: np.full((Y.shape[1], D), np.nan) for k in ("S1", "S1_conf", "ST", "ST_conf")}
    for j in range(Y.shape[1]):
        y = Y[:, j]
        if not np.all(np.isfinite(y)) or np.ptp(y) == 0:
            continue  # no variance: indices undefined
        r = sobol.analyze(problem, y, calc_second_order=False, num_resamples=bootstrap, conf_level=confidence,
                          print_to_console=False, seed=seed)
        for k in out:
            out[k][j] = r[k]
    return out


def run_sweep(sweep: Sweep, out: str | Path, *, scheduler: str | None = None, workers: int | None = None,
              resume: bool = False, progress: bool = True) -> dict:
    """Evaluate a sweep's chunks on Dask, then write the tables, arrays, indices and figure.

    Parameters
    ----------
    sweep : Sweep
    out : str or Path
        Results folder.
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a running Dask scheduler (default: a local cluster).
    workers : int, optional
        Local cluster size (default: one process per core).
    resume : bool
        Skip chunks already in ``out/chunks``.
    progress : bool

    Returns
    -------
    dict
        ``n_samples``, ``n_chunks``, ``skipped``, ``wall_s`` (evaluation on the cluster, without
        its start-up), ``solves_per_s``, ``rms``
        (n_samples, n_channels, n_bands) and, for a Saltelli sweep, ``sobol`` and ``top``
        (channel -> the three largest total indices over the whole band range).
    """
    from .tasks import check_resume, run_keyed

    out = Path(out)
    cdir = out / "chunks"
    chunks = {}
    for i0 in range(0, sweep.X.shape[0], sweep.chunk):
        Xc = sweep.X[i0:i0 + sweep.chunk]
        chunks[_chunk_key(sweep.model, sweep.names, Xc)] = (i0, Xc)
    done = {k for k in chunks if (cdir / f"{k}.npy").exists()}
    check_resume(out, done, resume, "chunks of this sweep")
    cdir.mkdir(parents=True, exist_ok=True)
    todo = {k: (sweep.model, sweep.names, Xc) for k, (i0, Xc) in chunks.items() if k not in done}

    def write(key, arr):
        buf = io.BytesIO()
        np.save(buf, np.asarray(arr, float))
        atomic_write_bytes(cdir / f"{key}.npy", buf.getvalue())

    errors, wall = run_keyed(evaluate_chunk, todo, write, label=f"sweep {sweep.name}", skipped=len(done),
                             scheduler=scheduler, workers=workers, retries=2, progress=progress)
    if errors:
        raise RuntimeError(f"{len(errors)} sweep chunks failed: " + "; ".join(f"{k}: {v}" for k, v in errors.items()))
    rms = np.concatenate([np.load(cdir / f"{k}.npy") for k in chunks])
    res = {"n_samples": int(sweep.X.shape[0]), "n_chunks": len(chunks), "skipped": len(done), "wall_s": wall,
           "solves_per_s": (sum(len(v[2]) for v in todo.values()) / wall) if todo and wall > 0 else None, "rms": rms}
    _write_outputs(sweep, out, rms, res)
    return res


def _write_outputs(sweep: Sweep, out: Path, rms: np.ndarray, res: dict) -> None:
    from .parquet import write_table

    chans = sweep.model["channels"]
    bands = np.asarray(sweep.model["bands"], float)
    ns, nc, nb = rms.shape
    cols: dict = {"sample": np.repeat(np.arange(ns), nc * nb)}
    for j, k in enumerate(sweep.names):
        cols[k] = np.repeat(sweep.X[:, j], nc * nb)
    cols["channel"] = np.tile(np.repeat(np.array(chans, dtype=object), nb), ns).tolist()
    cols["band_fc_hz"] = np.tile(bands[:, 0], ns * nc)
    cols["band_f1_hz"] = np.tile(bands[:, 1], ns * nc)
    cols["band_f2_hz"] = np.tile(bands[:, 2], ns * nc)
    cols["rms"] = rms.reshape(-1)
    units = {c: ("-" if sweep.model["kind"] == "ishigami" else channel_unit(c)) for c in chans}
    write_table(out / "samples.parquet", cols, metadata={"sweep": sweep.name, "method": sweep.method,
                                                         "units": json.dumps(units), "version": __version__})
    arrays = {"rms": rms, "X": sweep.X, "names": np.array(sweep.names), "channels": np.array(chans),
              "band_fc_hz": bands[:, 0], "dims_rms": np.array(["sample", "channel", "band"]),
              "dims_X": np.array(["sample", "parameter"])}
    summary = {"sweep": sweep.name, "source": sweep.source, "method": sweep.method, "n_samples": ns,
               "parameters": list(sweep.names), "channels": chans, "units": units, "version": __version__,
               "wall_s": res["wall_s"], "solves_per_s": res["solves_per_s"]}
    if sweep.method == "saltelli":
        si = sobol_indices(sweep.problem, rms.reshape(ns, nc * nb), bootstrap=sweep.bootstrap,
                           confidence=sweep.confidence, seed=sweep.seed)
        shaped = {k: v.reshape(nc, nb, -1) for k, v in si.items()}
        res["sobol"] = shaped
        D = len(sweep.names)
        scol: dict = {"channel": [], "band_fc_hz": [], "parameter": []}
        for k in ("S1", "S1_lo", "S1_hi", "ST", "ST_lo", "ST_hi"):
            scol[k] = []
        for c in range(nc):
            for b in range(nb):
                for j in range(D):
                    scol["channel"].append(chans[c])
                    scol["band_fc_hz"].append(float(bands[b, 0]))
                    scol["parameter"].append(sweep.names[j])
                    for k in ("S1", "ST"):
                        v, h = shaped[k][c, b, j], shaped[f"{k}_conf"][c, b, j]
                        scol[k].append(float(v))
                        scol[f"{k}_lo"].append(float(v - h))
                        scol[f"{k}_hi"].append(float(v + h))
        write_table(out / "sobol.parquet", scol, metadata={"sweep": sweep.name, "confidence": str(sweep.confidence),
                                                           "bootstrap": str(sweep.bootstrap)})
        for k, v in shaped.items():
            arrays[k] = v  # dims (channel, band, parameter)
        # the ranking over the whole band range: total index of the band-summed variance
        total = np.sqrt(np.sum(rms ** 2, axis=2)) if nb > 1 else rms[:, :, 0]
        si_all = sobol_indices(sweep.problem, total, bootstrap=sweep.bootstrap, confidence=sweep.confidence,
                               seed=sweep.seed)
        top = {}
        for c in range(nc):
            order = np.argsort(-np.nan_to_num(si_all["ST"][c], nan=-1))[:3]
            top[chans[c]] = [{"parameter": sweep.names[j], "ST": float(si_all["ST"][c, j]),
                              "ST_conf": float(si_all["ST_conf"][c, j]), "S1": float(si_all["S1"][c, j]),
                              "S1_conf": float(si_all["S1_conf"][c, j])} for j in order]
        res["top"] = top
        summary["top_factors_whole_range"] = top
        if sweep.model["kind"] != "ishigami":
            from . import plotting
            from .io import write_png

            fig = plotting.sobol_heatmap(shaped["ST"], list(sweep.names), bands[:, 0], chans,
                                         title=f"Total Sobol indices, sweep {sweep.name} ({ns} solves)")
            try:
                write_png(fig, out / "sobol.png")
            finally:
                plotting.close(fig)
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(out / "sweep.npz", buf.getvalue())
    atomic_write_text(out / "summary.json", json.dumps(summary, indent=1))
