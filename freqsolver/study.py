"""The paper's parameter studies (Xu et al. 2016, Section 4) as data and as runs.

A *study file* (default: the packaged ``data/study.toml``) holds a top-level
``baseline_speed_kmh`` and one table per study::

    [track_stiffness]
    title = "Effect of the track stiffness (Table 4)"
    figure = 8                      # the paper's figure number
    [[track_stiffness.case]]
    label = "Case 1"
    speed_kmh = 250.0               # optional; default: baseline_speed_kmh
    set = { "track.fastener.k" = 40.0e6, ... }   # optional dotted-key overrides

:func:`load_studies` validates the file and returns frozen :class:`Study` /
:class:`Case` objects; :func:`run_study` and :func:`run_all` solve them. This
module reads the study file and nothing else: no output files, no plotting.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Mapping

from .errors import ModelInputError
from .params import SCHEMA, System, check_keys, data_path, load_system, unknown_key
from .result import RandomResponse
from .solver import TrackCache, solve

__all__ = ["Study", "Case", "load_studies", "run_study", "run_all", "slugify", "STUDY_ORDER", "comfort_rows",
           "COMFORT_COLUMNS"]

#: Columns of :func:`comfort_rows`: the comfort and safety figures engineers judge a case by.
COMFORT_COLUMNS = ("sperling_wz_max", "iso2631_wk_rms_max", "nmv_z_max", "dq_q_rms_max", "dq_q_max_expected")

#: The studies of the paper in the order of its figures 5-9.
STUDY_ORDER = ("speed", "suspension_stiffness", "suspension_damping", "track_stiffness", "track_damping")

_TOP_KEYS = {"baseline_speed_kmh"}
_STUDY_KEYS = {"title", "figure", "case"}
_CASE_KEYS = {"label", "speed_kmh", "set"}


@dataclass(frozen=True)
class Case:
    """One case of a study.

    Attributes
    ----------
    label : str
        Legend label, e.g. ``"Case 3"`` or ``"200 km/h"``.
    speed_kmh : float
        Vehicle speed [km/h]; the file's ``baseline_speed_kmh`` when the case
        does not set one.
    overrides : Mapping[str, float]
        Read-only dotted-key parameter overrides applied to the base system,
        e.g. ``{"track.fastener.k": 40e6}`` (SI units, see
        :data:`freqsolver.params.SCHEMA`). Empty for a speed-only case.
    """

    label: str
    speed_kmh: float
    overrides: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}), hash=False)

    @property
    def slug(self) -> str:
        """File-name form of the label, e.g. ``"case-3"``, ``"200-km-h"``."""
        return slugify(self.label)


@dataclass(frozen=True)
class Study:
    """A parameter study: a title, the paper's figure number and its cases.

    Attributes
    ----------
    name : str
        Table name in the study file, e.g. ``"track_damping"``.
    title : str
        Human-readable title.
    figure : int
        The paper's figure number (5..9 for the packaged studies).
    cases : tuple of Case
        In file order (the order of the paper's legend).
    baseline_speed_kmh : float
        The file's ``baseline_speed_kmh`` [km/h]: the speed of cases that set
        none, and of the baseline run (the paper's Fig. 4).
    """

    name: str
    title: str
    figure: int
    cases: tuple[Case, ...]
    baseline_speed_kmh: float = 250.0


def slugify(label: str) -> str:
    """Lower-case file-name slug of a label: runs of other characters become ``-``.

    Parameters
    ----------
    label : str
        A case label, e.g. ``"Case 1"``.

    Examples
    --------
    >>> slugify("Case 1"), slugify("100 km/h")
    ('case-1', '100-km-h')
    """
    return re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-")


def _unknown(where: str, raw: dict, allowed) -> None:
    """:func:`freqsolver.params.check_keys` with the study file's dotted path (``<where>.<key>``)."""
    check_keys(f"{where}." if where else "", raw, allowed)


def _speed(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
        raise ModelInputError(where, value, "must be a finite number > 0 (km/h)")
    return float(value)


def _case(where: str, raw: Any, baseline_speed: float) -> Case:
    if not isinstance(raw, dict):
        raise ModelInputError(where, raw, "must be a table ([[<study>.case]])")
    _unknown(where, raw, _CASE_KEYS)
    label = raw.get("label")
    if not isinstance(label, str) or not slugify(label):
        raise ModelInputError(f"{where}.label", label, "required: a non-empty string with letters or digits")
    speed = _speed(f"{where}.speed_kmh", raw["speed_kmh"]) if "speed_kmh" in raw else baseline_speed
    sets = raw.get("set", {})
    if not isinstance(sets, dict):
        raise ModelInputError(f"{where}.set", sets, "must be an inline table of dotted keys")
    overrides: dict[str, Any] = {}
    for key, value in sets.items():
        # Quoted dotted keys arrive flat; unquoted ones (a.b.c = 1) arrive nested. Accept only flat.
        if key not in SCHEMA:
            raise unknown_key(f"{where}.set.{key}", value, key, SCHEMA, "parameter",
                              hint='write dotted keys quoted: "track.fastener.k" = 4e7')
        overrides[key] = value
    return Case(label=label, speed_kmh=speed, overrides=MappingProxyType(overrides))


def load_studies(path: str | Path | None = None) -> dict[str, Study]:
    """Read and validate a study file.

    Parameters
    ----------
    path : str or Path, optional
        Study TOML file. Default: the packaged ``data/study.toml``.

    Returns
    -------
    dict of str to Study
        In file order (for the packaged file: :data:`STUDY_ORDER`).

    Raises
    ------
    ModelInputError
        Unreadable file, unknown keys (the message names the dotted key),
        study names other than letters, digits, ``_`` and ``-``, missing labels, bad speeds, unknown override keys, or two cases of a
        study whose labels give the same file name.
    """
    p = data_path("study.toml") if path is None else Path(path)
    try:
        with open(p, "rb") as fh:
            raw = tomllib.load(fh)
    except FileNotFoundError:
        raise ModelInputError("--study-file", str(p), "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelInputError("--study-file", str(p), f"not valid TOML ({exc})") from None
    except OSError as exc:
        raise ModelInputError("--study-file", str(p), f"cannot be read ({exc})") from None

    scalars = {k: v for k, v in raw.items() if not isinstance(v, dict)}
    _unknown("", scalars, _TOP_KEYS)
    if "baseline_speed_kmh" not in raw:
        raise ModelInputError("baseline_speed_kmh", None, "required: the speed [km/h] of cases that set none")
    base_speed = _speed("baseline_speed_kmh", raw["baseline_speed_kmh"])

    studies: dict[str, Study] = {}
    for name, table in raw.items():
        if name in scalars:
            continue
        if not re.fullmatch(r"[A-Za-z0-9_-]+", name):  # the name becomes a folder and a file name
            raise ModelInputError(name, None, "study names may use only letters, digits, '_' and '-'")
        _unknown(name, table, _STUDY_KEYS)
        title = table.get("title", name)
        if not isinstance(title, str):
            raise ModelInputError(f"{name}.title", title, "must be a string")
        fig = table.get("figure")
        if isinstance(fig, bool) or not isinstance(fig, int) or fig < 1:
            raise ModelInputError(f"{name}.figure", fig, "required: the paper's figure number, a whole number >= 1")
        cases_raw = table.get("case")
        if not isinstance(cases_raw, list) or not cases_raw:
            raise ModelInputError(f"{name}.case", cases_raw, "required: one or more [[<study>.case]] tables")
        cases = tuple(_case(f"{name}.case[{i}]", c, base_speed) for i, c in enumerate(cases_raw))
        slugs = [c.slug for c in cases]
        dup = next((s for s in slugs if slugs.count(s) > 1), None)
        if dup is not None:
            raise ModelInputError(f"{name}.case.label", dup, "two cases have labels giving the same file name")
        studies[name] = Study(name=name, title=title, figure=fig, cases=cases, baseline_speed_kmh=base_speed)
    if not studies:
        raise ModelInputError("--study-file", str(p), "contains no study tables")
    return studies


def run_study(study: Study, system: System, f=None, coupling: str = "coupled",
              track_cache: TrackCache | None = None, frame: str = "stationary") -> list[tuple[Case, RandomResponse]]:
    """Solve every case of a study.

    Parameters
    ----------
    study : Study
    system : System
        Base system; each case's overrides are applied on top of it.
    f : array_like, shape (nf,), optional
        Frequencies [Hz]; default :func:`freqsolver.solver.default_frequencies`.
    coupling : {"coupled", "independent"}
        Passed to :func:`freqsolver.solve`.
    track_cache : TrackCache, optional
        Shared track responses: cases that change only the speed or the
        vehicle reuse the track solve (default: a new cache for this study).
    frame : {"stationary", "moving"}
        Passed to :func:`freqsolver.solve`: the paper's stationary vehicle or the
        moving vehicle (:mod:`freqsolver.moving`).

    Returns
    -------
    list of (Case, RandomResponse)
        In case order.

    Raises
    ------
    ModelInputError
        If a case's overrides or speed, or the grid, are invalid for this system.
    """
    cache = TrackCache() if track_cache is None else track_cache
    out = []
    for case in study.cases:
        sys_c = system.with_overrides(case.overrides) if case.overrides else system
        kw = {"frame": frame} if frame != "stationary" else {}
        out.append((case, solve(sys_c, speed_kmh=case.speed_kmh, f=f, coupling=coupling, track_cache=cache, **kw)))
    return out


def run_all(system: System | None = None, f=None, coupling: str = "coupled",
            studies: Mapping[str, Study] | None = None,
            frame: str = "stationary") -> dict[str, list[tuple[Case, RandomResponse]]]:
    """Solve every study.

    Parameters
    ----------
    system : System, optional
        Base system; default the packaged baseline.
    f : array_like, shape (nf,), optional
        Frequencies [Hz]; default 2000 log-spaced over 0.2-100 Hz.
    coupling : {"coupled", "independent"}
    studies : mapping of str to Study, optional
        Default: :func:`load_studies` of the packaged file.
    frame : {"stationary", "moving"}
        See :func:`run_study`.

    Returns
    -------
    dict of str to list of (Case, RandomResponse)
        Keyed by study name, in study order.
    """
    system = load_system() if system is None else system
    studies = load_studies() if studies is None else studies
    cache = TrackCache()  # the baseline track recurs in the speed and suspension studies
    return {name: run_study(st, system, f=f, coupling=coupling, track_cache=cache, frame=frame)
            for name, st in studies.items()}


def comfort_rows(runs: Mapping[str, list[tuple[Case, RandomResponse]]], duration_s: float = 300.0) -> list[dict]:
    """Comfort and safety figures per case (:func:`freqsolver.comfort.comfort`), worst over the
    car-body floor points (over each bogie and mid-car) and over the wheels.

    Parameters
    ----------
    runs : mapping of str to list of (Case, RandomResponse)
        As returned by :func:`run_all`.
    duration_s : float
        Run length [s] for the expected largest values.

    Returns
    -------
    list of dict
        ``study``, ``case``, ``speed_kmh`` and the :data:`COMFORT_COLUMNS` (dimensionless, except
        ``iso2631_wk_rms_max`` in m/s^2), in study and case order.
    """
    out = []
    for name, pairs in runs.items():
        for case, res in pairs:
            c = res.comfort(duration_s=duration_s)
            worst = lambda q: max(r["value"] for r in c.rows if r["quantity"] == q)  # noqa: E731
            row = {"study": name, "case": case.label, "speed_kmh": case.speed_kmh}
            row.update({col: worst(col.removesuffix("_max")) for col in COMFORT_COLUMNS})
            out.append(row)
    return out
