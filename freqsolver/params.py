"""System parameters: TOML loading, includes, dotted overrides, validation.

A *system file* is a TOML document with the tables ``vehicle``, ``track``,
``contact``, ``irregularity`` and ``layout``. Any table may say
``include = "file.toml"`` (or ``"file.toml#table"``) to read its content from
another file, looked up next to the system file first and then among the
packaged data files; keys written beside ``include`` override the included
ones. The resolved tree is validated against :data:`SCHEMA` (every key, its
unit and its allowed range) and turned into frozen dataclasses.

All values are SI. Vehicle values are the paper's whole-car values (Table 1);
:attr:`VehicleParams.share` says which fraction of the car the one modelled
rail carries, and :mod:`freqsolver.vehicle` applies it.
"""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

from .errors import ModelInputError, suggest

__all__ = [
    "SCHEMA",
    "read_spec_file",
    "check_keys",
    "unknown_key",
    "VehicleParams",
    "RailParams",
    "SupportParams",
    "TrackParams",
    "ContactParams",
    "IrregularityParams",
    "LayoutParams",
    "System",
    "load_system",
    "system_from_tree",
    "data_path",
    "dumps_toml",
]

# ---------------------------------------------------------------------------
# Schema: dotted key -> (kind, unit, rule). Rules: "pos" (> 0), "nonneg" (>= 0),
# "frac" (0 < x <= 1), "int>=1", or a tuple of allowed strings. Keys marked
# optional may be absent.
_POS, _NONNEG, _FRAC = "pos", "nonneg", "frac"

SCHEMA: dict[str, tuple[str, str, Any]] = {
    "vehicle.share": ("float", "-", _FRAC),
    "vehicle.carbody.mass": ("float", "kg", _POS),
    "vehicle.carbody.pitch_inertia": ("float", "kg m^2", _POS),
    "vehicle.bogie.mass": ("float", "kg", _POS),
    "vehicle.bogie.pitch_inertia": ("float", "kg m^2", _POS),
    "vehicle.wheelset.mass": ("float", "kg", _POS),
    "vehicle.wheelset.radius": ("float", "m", _POS),
    "vehicle.primary.k": ("float", "N/m", _POS),
    "vehicle.primary.c": ("float", "N s/m", _NONNEG),
    "vehicle.secondary.k": ("float", "N/m", _POS),
    "vehicle.secondary.c": ("float", "N s/m", _NONNEG),
    "vehicle.geometry.lc": ("float", "m", _POS),
    "vehicle.geometry.lt": ("float", "m", _POS),
    "track.sleeper_spacing": ("float", "m", _POS),
    "track.rail_model": ("str", "-", ("exact", "fe", "timoshenko")),
    "track.fe_elements_per_bay": ("int", "-", "int>=1"),
    "track.rail.E": ("float", "Pa", _POS),
    "track.rail.I": ("float", "m^4", _POS),
    "track.rail.m": ("float", "kg/m", _POS),
    "track.rail.G": ("float", "Pa", _POS),  # optional: Timoshenko rail only
    "track.rail.rho": ("float", "kg/m^3", _POS),  # optional: Timoshenko rail only
    "track.rail.shear_coefficient": ("float", "-", _FRAC),  # optional: Timoshenko rail only
    "track.fastener.k": ("float", "N/m", _POS),
    "track.fastener.c": ("float", "N s/m", _NONNEG),
    "track.sleeper.m": ("float", "kg", _POS),
    "track.ballast.k": ("float", "N/m", _POS),
    "track.ballast.c": ("float", "N s/m", _NONNEG),
    "track.ballast.m": ("float", "kg", _POS),
    "track.subgrade.k": ("float", "N/m", _POS),
    "track.subgrade.c": ("float", "N s/m", _NONNEG),
    "contact.G": ("float", "m/N^(2/3)", _POS),
    "contact.g": ("float", "m/s^2", _POS),
    "contact.kh": ("float", "N/m", _POS),  # optional: overrides the Hertz formula
    "irregularity.kind": ("str", "-", ("german", "table")),
    "irregularity.A_v": ("float", "m rad", _POS),
    "irregularity.Omega_c": ("float", "rad/m", _POS),
    "irregularity.Omega_r": ("float", "rad/m", _POS),
    "irregularity.file": ("str", "-", None),
    "layout.wheel1_offset": ("float", "m", _NONNEG),
}
_TIMOSHENKO_KEYS = {"track.rail.G", "track.rail.rho", "track.rail.shear_coefficient"}
# the Timoshenko constants may be absent from files written before them; rail_model = "timoshenko" needs them
_OPTIONAL = {"contact.kh"} | _TIMOSHENKO_KEYS
_BY_KIND = {
    "german": {"irregularity.A_v", "irregularity.Omega_c", "irregularity.Omega_r"},
    "table": {"irregularity.file"},
}
_IRR_KEYS = {k for ks in _BY_KIND.values() for k in ks}


def data_path(name: str = "") -> Path:
    """Path of a packaged data file (the project's ``data/`` folder).

    Parameters
    ----------
    name : str
        File name inside the data folder; empty for the folder itself.
    """
    try:
        base = Path(str(resources.files("freqsolver.data")))
    except ModuleNotFoundError:
        # imported from a source checkout (not installed): data/ is beside the package
        base = Path(__file__).resolve().parent.parent / "data"
    return base / name if name else base


def read_spec_file(path: str | Path, folder: str, field_name: str, what: str) -> tuple[Path, dict]:
    """Read a campaign/sweep-style TOML file; a bare name not found is looked up in ``data/<folder>/``.

    Parameters
    ----------
    path : str or Path
    folder : str
        Packaged data sub-folder, e.g. ``"sweeps"``.
    field_name : str
        Field named in the error (e.g. ``"SWEEP"``).
    what : str
        Kind of file for the message (``"cannot read the <what> file"``).

    Returns
    -------
    path : Path
        The file read.
    tree : dict

    Raises
    ------
    ModelInputError
        Unreadable file or invalid TOML.
    """
    p = Path(path)
    if not p.exists() and not p.is_absolute() and (data_path(folder) / p.name).exists():
        p = data_path(folder) / p.name
    try:
        return p, tomllib.loads(p.read_text())
    except OSError as exc:
        raise ModelInputError(field_name, str(path), f"cannot read the {what} file ({exc.strerror or exc})") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ModelInputError(field_name, str(path), f"not valid TOML ({exc})") from None


def unknown_key(field: str, value: Any, key: str, allowed, what: str = "key", hint: str = "") -> ModelInputError:
    """The one error for a key that is not allowed: ``unknown <what>; did you mean ...?; allowed: ...``.

    Parameters
    ----------
    field : str
        The field named in the message (e.g. the dotted path ``"sweep.n_sample"``).
    value : object
        The value given with the key.
    key : str
        The key as written, matched against ``allowed`` for the did-you-mean.
    allowed : iterable of str
        The keys allowed there.
    what : str
        ``"key"`` (of a file's table) or ``"parameter"`` (of the system, :data:`SCHEMA`).
    hint : str
        Appended in parentheses, e.g. how to write the key.

    Returns
    -------
    ModelInputError
        To raise.
    """
    allowed = sorted(allowed)
    return ModelInputError(field, value, f"unknown {what}{suggest(key, allowed)}{f' ({hint})' if hint else ''}; "
                           f"allowed: {', '.join(allowed)}")


def check_keys(where: str, raw: Mapping, allowed, *, what: str = "key") -> None:
    """Raise :func:`unknown_key` for the first key of ``raw`` not in ``allowed`` (field ``<where><key>``).

    Parameters
    ----------
    where : str
        Prefix of the field, e.g. ``"sweep."``.
    raw : mapping
    allowed : set of str
    what : str
        As :func:`unknown_key`.
    """
    for k in raw:
        if k not in allowed:
            raise unknown_key(f"{where}{k}", raw[k], k, allowed, what)


# ---------------------------------------------------------------------------
# Frozen parameter dataclasses (SI units; the unit of each field is in SCHEMA).


@dataclass(frozen=True)
class VehicleParams:
    """Whole-car vehicle parameters (paper Table 1) and the modelled share.

    Attributes
    ----------
    mc : float
        Car body mass [kg].
    jc : float
        Car body pitch inertia [kg m^2].
    mt : float
        Mass of one bogie [kg].
    jt : float
        Pitch inertia of one bogie [kg m^2].
    mw : float
        Mass of one wheelset [kg].
    k1 : float
        Primary suspension stiffness per wheelset [N/m].
    c1 : float
        Primary suspension damping per wheelset [N s/m].
    k2 : float
        Secondary suspension stiffness per bogie [N/m].
    c2 : float
        Secondary suspension damping per bogie [N s/m].
    lc : float
        Distance between the bogie pivots [m].
    lt : float
        Bogie wheelbase [m], < ``lc``.
    radius : float
        Wheel radius [m].
    share : float
        Fraction of the car carried by the modelled rail, 0 < share <= 1 [-].
    """

    mc: float
    jc: float
    mt: float
    jt: float
    mw: float
    k1: float
    c1: float
    k2: float
    c2: float
    lc: float
    lt: float
    radius: float
    share: float

    @property
    def wheel_x(self) -> tuple[float, float, float, float]:
        """Distance of wheel j behind wheel 1 [m]: (0, lt, lc, lc + lt)."""
        return (0.0, self.lt, self.lc, self.lc + self.lt)


@dataclass(frozen=True)
class RailParams:
    """The rail: Euler-Bernoulli constants, and the Timoshenko ones when given.

    Attributes
    ----------
    E : float
        Young's modulus [Pa].
    I : float
        Second moment of area [m^4].
    m : float
        Mass per length [kg/m].
    G : float or None
        Shear modulus [Pa] (Timoshenko rail).
    rho : float or None
        Density [kg/m^3] (Timoshenko rail: area ``A = m / rho``, rotary inertia ``rho I``).
    kappa : float or None
        Shear coefficient [-] (``track.rail.shear_coefficient``), 0 < kappa <= 1.
    """

    E: float
    I: float
    m: float
    G: float | None = None
    rho: float | None = None
    kappa: float | None = None

    @property
    def EI(self) -> float:
        """Bending stiffness [N m^2]."""
        return self.E * self.I

    @property
    def kGA(self) -> float:
        """Shear stiffness ``kappa G A`` [N], ``A = m / rho`` (Timoshenko constants required)."""
        return self.kappa * self.G * self.m / self.rho

    @property
    def rhoI(self) -> float:
        """Rotary inertia per length ``rho I`` [kg m] (Timoshenko constants required)."""
        return self.rho * self.I


@dataclass(frozen=True)
class SupportParams:
    """Per-rail-seat support chain rail -> pad -> sleeper -> ballast -> subgrade -> ground.

    Attributes
    ----------
    kp : float
        Fastener (pad) stiffness [N/m].
    cp : float
        Fastener damping [N s/m].
    ms : float
        Sleeper mass per rail seat [kg].
    ks : float
        Ballast stiffness [N/m].
    cs : float
        Ballast damping [N s/m].
    mb : float
        Ballast mass [kg].
    kb : float
        Subgrade stiffness [N/m].
    cb : float
        Subgrade damping [N s/m].
    """

    kp: float
    cp: float
    ms: float
    ks: float
    cs: float
    mb: float
    kb: float
    cb: float

    @property
    def static_stiffness(self) -> float:
        """Series stiffness of the three springs [N/m]."""
        return 1.0 / (1.0 / self.kp + 1.0 / self.ks + 1.0 / self.kb)


@dataclass(frozen=True)
class TrackParams:
    """Periodic track: rail, support, sleeper spacing and rail model.

    Attributes
    ----------
    rail : RailParams
    support : SupportParams
        The support at every sleeper.
    l : float
        Sleeper spacing [m].
    rail_model : {"exact", "fe", "timoshenko"}
        Rail span model of the frequency solver: exact Euler-Bernoulli span,
        Hermite beam elements, or the exact Timoshenko span (the time-domain
        twin then uses Timoshenko elements).
    fe_elements : int
        Hermite elements per bay (``track.fe_elements_per_bay``), >= 1; used
        by ``rail_model = "fe"`` and by the time-domain model.
    """

    rail: RailParams
    support: SupportParams
    l: float
    rail_model: str = "exact"
    fe_elements: int = 4


@dataclass(frozen=True)
class ContactParams:
    """Hertz wheel-rail contact.

    Attributes
    ----------
    G : float
        Hertz contact constant [m/N^(2/3)].
    g : float
        Gravitational acceleration [m/s^2].
    kh : float or None
        Fixed linearised contact stiffness [N/m]; None: computed from ``G``
        and the static wheel load (:attr:`System.kh`).
    """

    G: float
    g: float
    kh: float | None = None


@dataclass(frozen=True)
class IrregularityParams:
    """Irregularity spectrum definition.

    Attributes
    ----------
    kind : {"german", "table"}
        German closed-form spectrum or a tabulated CSV spectrum.
    A_v : float or None
        Roughness constant [m rad] (``"german"`` only).
    Omega_c, Omega_r : float or None
        Cut-off spatial angular frequencies [rad/m] (``"german"`` only).
    file : str or None
        Resolved absolute path of the CSV table (``"table"`` only; format
        as :meth:`~freqsolver.spectra.TabulatedSpectrum.from_csv`).
    """

    kind: str
    A_v: float | None = None
    Omega_c: float | None = None
    Omega_r: float | None = None
    file: str | None = None


@dataclass(frozen=True)
class LayoutParams:
    """Where the vehicle stands on the track.

    Attributes
    ----------
    wheel1_offset : float
        Position of wheel 1 past the sleeper behind it [m],
        0 <= offset < sleeper spacing.
    """

    wheel1_offset: float


@dataclass(frozen=True)
class System:
    """A complete, validated vehicle-track system.

    Attributes
    ----------
    vehicle, track, contact, irregularity, layout
        The parameter groups.
    tree : dict
        The resolved parameter tree (after includes and overrides), for
        provenance: :meth:`to_toml` writes it back.
    source : str
        Where the system came from (file path or ``"<baseline>"``).
    """

    vehicle: VehicleParams
    track: TrackParams
    contact: ContactParams
    irregularity: IrregularityParams
    layout: LayoutParams
    tree: dict = field(repr=False, compare=False, hash=False)
    source: str = "<tree>"

    def get(self, key: str) -> Any:
        """Value of a dotted key in the resolved tree.

        Parameters
        ----------
        key : str
            Dotted key, e.g. ``"track.fastener.k"``; a table's key returns
            that table as a dict.

        Returns
        -------
        object
            The value, in the unit given by :data:`SCHEMA`.

        Raises
        ------
        ModelInputError
            For a key not in the tree.
        """
        node: Any = self.tree
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ModelInputError(key, None, "no such parameter; known keys: " + ", ".join(sorted(SCHEMA)))
            node = node[part]
        return node

    def wheel_positions(self):
        """Track positions [m] of wheels 1..4 (sleeper 0 at x = 0, wheel 1 at ``layout.wheel1_offset``).

        Returns
        -------
        ndarray, shape (4,)
            ``wheel1_offset - x_j``: the trailing wheels stand at lower x [m].
        """
        import numpy as np

        return self.layout.wheel1_offset - np.asarray(self.vehicle.wheel_x)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "System":
        """A new system with dotted-key overrides applied and re-validated.

        Parameters
        ----------
        overrides : mapping of str to value
            Dotted keys of :data:`SCHEMA` (SI values), e.g.
            ``{"track.fastener.k": 1.2e8}``; strings are converted to the
            key's type. A relative ``irregularity.file`` is looked up among
            the packaged data files.

        Returns
        -------
        System

        Raises
        ------
        ModelInputError
            Unknown keys or invalid values.
        """
        tree = _copy_tree(self.tree)
        _apply_overrides(tree, overrides)
        return system_from_tree(tree, source=self.source, base_dir=None)

    def to_toml(self) -> str:
        """The resolved parameter tree as TOML text (units in comments); :meth:`from_toml` reads it back."""
        return dumps_toml(self.tree, units=True)

    @classmethod
    def from_toml(cls, text: str, source: str = "<toml>", *, field: str = "system_toml") -> "System":
        """The system of a TOML text that :meth:`to_toml` wrote (e.g. a log's ``system_toml``): its inverse.

        The text stands alone (includes resolved, an ``irregularity.file`` absolute), so nothing is
        looked up beside it; ``System.from_toml(s.to_toml(), s.source) == s``.

        Parameters
        ----------
        text : str
            The TOML text.
        source : str
            Provenance label of the result (:attr:`source`), e.g. ``"run.mcap (metadata)"``.
        field : str
            Field named in the error when the text is no TOML.

        Returns
        -------
        System

        Raises
        ------
        ModelInputError
            The text is not TOML (field ``field``), or its tree does not validate (the dotted key).
        """
        try:
            if not isinstance(text, str):
                raise TypeError(f"{type(text).__name__}, not TOML text")
            tree = tomllib.loads(text)
        except (tomllib.TOMLDecodeError, TypeError) as exc:
            raise ModelInputError(field, f"{source}: {exc}", "a system as TOML text, as System.to_toml writes it") \
                from None
        return system_from_tree(tree, source=source)

    @property
    def static_wheel_load(self) -> float:
        """Static wheel load P0 [N] on the modelled rail: share * g * (Mc/4 + Mt/2 + Mw)."""
        v = self.vehicle
        return v.share * self.contact.g * (v.mc / 4.0 + v.mt / 2.0 + v.mw)

    @property
    def kh(self) -> float:
        """Linearised Hertz stiffness [N/m]: 3 P0^(1/3) / (2 G) unless set explicitly."""
        if self.contact.kh is not None:
            return self.contact.kh
        return 3.0 * self.static_wheel_load ** (1.0 / 3.0) / (2.0 * self.contact.G)


# ---------------------------------------------------------------------------
# Loading


def load_system(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None) -> System:
    """Load and validate a system file.

    Parameters
    ----------
    path : str or Path, optional
        System TOML file. Default: the packaged baseline (``data/baseline.toml``).
    overrides : mapping of str to value, optional
        Dotted-key overrides applied after includes, e.g.
        ``{"track.fastener.k": 1.2e8}``. Keys must exist in :data:`SCHEMA`.

    Returns
    -------
    System

    Raises
    ------
    ModelInputError
        Unknown or missing keys, values out of range, unreadable files.
    """
    if path is None:
        p = data_path("baseline.toml")
        source = "<baseline>"
    else:
        p = Path(path)
        source = str(p)
    tree = _read_toml(p, field_name="--system")
    tree = _resolve_includes(tree, p.parent, "")
    if overrides:
        _apply_overrides(tree, overrides)
    return system_from_tree(tree, source=source, base_dir=p.parent)


def _read_toml(p: Path, field_name: str) -> dict:
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ModelInputError(field_name, str(p), "file not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ModelInputError(field_name, str(p), f"not valid TOML ({exc})") from None
    except OSError as exc:
        raise ModelInputError(field_name, str(p), f"cannot be read ({exc})") from None


def _find_file(name: str, base_dir: Path | None) -> Path:
    cand = Path(name)
    if cand.is_absolute():
        return cand
    if base_dir is not None and (base_dir / cand).exists():
        return base_dir / cand
    return data_path(name)


def _resolve_includes(node: dict, base_dir: Path | None, prefix: str) -> dict:
    out: dict = {}
    if "include" in node:
        spec = node["include"]
        where = (prefix + ".include").lstrip(".")
        if not isinstance(spec, str):
            raise ModelInputError(where, spec, "must be a file name, optionally with '#table'")
        fname, _, table = spec.partition("#")
        fpath = _find_file(fname, base_dir)
        inc = _read_toml(fpath, where)
        if table:
            if table not in inc or not isinstance(inc[table], dict):
                raise ModelInputError(where, spec, f"table '{table}' not found in {fpath}; tables: {sorted(inc)}")
            inc = inc[table]
        out.update(_resolve_includes(inc, fpath.parent, prefix))
    for key, val in node.items():
        if key == "include":
            continue
        if isinstance(val, dict):
            base = out.get(key) if isinstance(out.get(key), dict) else {}
            merged = copy.deepcopy(base)
            merged.update(_resolve_includes(val, base_dir, f"{prefix}.{key}"))
            out[key] = merged
        else:
            out[key] = val
    return out


def _coerce_value(key: str, value: Any) -> Any:
    """Convert a CLI string (``--set k=v``) to the schema's type."""
    kind = SCHEMA[key][0]
    if not isinstance(value, str) or kind == "str":
        return value
    try:
        return int(value) if kind == "int" else float(value)
    except ValueError:
        raise ModelInputError(key, value, f"must be a number ({SCHEMA[key][1]})") from None


def _apply_overrides(tree: dict, overrides: Mapping[str, Any]) -> None:
    for key, value in overrides.items():
        if key not in SCHEMA:
            raise unknown_key(key, value, key, SCHEMA, "parameter")
        value = _coerce_value(key, value)
        parts = key.split(".")
        node = tree
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ModelInputError(key, value, "parent key is not a table")
        if parts[0] == "irregularity" and parts[-1] == "kind" and node.get("kind") != value:
            for k in list(node):  # a new kind drops the old kind's parameters
                if f"irregularity.{k}" in _IRR_KEYS:
                    del node[k]
        node[parts[-1]] = value


def _copy_tree(node: Any) -> Any:
    """A copy of a parameter tree: its tables and lists new, its leaves (numbers, strings) shared.

    What ``copy.deepcopy`` gives for such a tree, ~10x faster: a sweep sample's
    ``with_overrides`` spent 0.6 ms of its ~3 ms in deepcopy (bench_sweep, 500 f).
    """
    if isinstance(node, dict):
        return {k: _copy_tree(v) for k, v in node.items()}
    if isinstance(node, list):
        return [_copy_tree(v) for v in node]
    if node is None or isinstance(node, (str, int, float, bool)):
        return node
    return copy.deepcopy(node)


def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, val in tree.items():
        name = f"{prefix}{key}"
        if isinstance(val, dict) and f"{name}" not in SCHEMA:
            flat.update(_flatten(val, name + "."))
        else:
            flat[name] = val
    return flat


def _check(key: str, value: Any) -> Any:
    kind, unit, rule = SCHEMA[key]
    if kind == "str":
        if not isinstance(value, str):
            raise ModelInputError(key, value, "must be a string")
        if isinstance(rule, tuple) and value not in rule:
            raise ModelInputError(key, value, "must be one of " + ", ".join(repr(r) for r in rule))
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ModelInputError(key, value, f"must be a number in {unit}")
    if kind == "int":
        if int(value) != value or value < 1:
            raise ModelInputError(key, value, "must be a whole number >= 1")
        return int(value)
    x = float(value)
    if not math.isfinite(x):
        raise ModelInputError(key, value, f"must be a finite number in {unit}")
    if rule == _POS and not x > 0:
        raise ModelInputError(key, value, f"must be > 0 ({unit})")
    if rule == _NONNEG and not x >= 0:
        raise ModelInputError(key, value, f"must be >= 0 ({unit})")
    if rule == _FRAC and not (0 < x <= 1):
        raise ModelInputError(key, value, "must be in (0, 1]")
    return x


def system_from_tree(tree: Mapping[str, Any], source: str = "<tree>", base_dir: Path | None = None) -> System:
    """Validate a resolved parameter tree and build a :class:`System`.

    Parameters
    ----------
    tree : mapping
        Nested tables as in a system file, includes already resolved.
    source : str
        Provenance label stored in the result.
    base_dir : Path, optional
        Folder against which a relative ``irregularity.file`` is resolved.

    Raises
    ------
    ModelInputError
        For unknown keys, missing keys and out-of-range values.
    """
    tree = _copy_tree(dict(tree))
    flat = _flatten(tree)
    check_keys("", flat, SCHEMA, what="parameter")
    kind = flat.get("irregularity.kind", "german")
    if "irregularity.kind" in flat:
        _check("irregularity.kind", kind)
    required = {k for k in SCHEMA if k not in _OPTIONAL and k not in _IRR_KEYS and k != "irregularity.kind"}
    required |= _BY_KIND.get(kind, set())
    for key in sorted(required):
        if key not in flat:
            raise ModelInputError(key, None, f"missing; a value in {SCHEMA[key][1]} is required")
    for key in flat:
        if key in _IRR_KEYS and key not in _BY_KIND[kind]:
            raise ModelInputError(key, flat[key], f"not used by irregularity.kind = {kind!r}; remove it")
    v = {k: _check(k, val) for k, val in flat.items()}

    vehicle = VehicleParams(
        mc=v["vehicle.carbody.mass"], jc=v["vehicle.carbody.pitch_inertia"],
        mt=v["vehicle.bogie.mass"], jt=v["vehicle.bogie.pitch_inertia"],
        mw=v["vehicle.wheelset.mass"], k1=v["vehicle.primary.k"], c1=v["vehicle.primary.c"],
        k2=v["vehicle.secondary.k"], c2=v["vehicle.secondary.c"],
        lc=v["vehicle.geometry.lc"], lt=v["vehicle.geometry.lt"],
        radius=v["vehicle.wheelset.radius"], share=v["vehicle.share"],
    )
    if vehicle.lt >= vehicle.lc:
        raise ModelInputError("vehicle.geometry.lt", vehicle.lt, f"must be < vehicle.geometry.lc = {vehicle.lc} m (bogies may not overlap)")
    if v["track.rail_model"] == "timoshenko":
        for key in sorted(_TIMOSHENKO_KEYS):
            if key not in v:
                raise ModelInputError(key, None, f"missing; track.rail_model = 'timoshenko' needs it (in {SCHEMA[key][1]})")
    rail = RailParams(E=v["track.rail.E"], I=v["track.rail.I"], m=v["track.rail.m"], G=v.get("track.rail.G"),
                      rho=v.get("track.rail.rho"), kappa=v.get("track.rail.shear_coefficient"))
    support = SupportParams(
        kp=v["track.fastener.k"], cp=v["track.fastener.c"], ms=v["track.sleeper.m"],
        ks=v["track.ballast.k"], cs=v["track.ballast.c"], mb=v["track.ballast.m"],
        kb=v["track.subgrade.k"], cb=v["track.subgrade.c"],
    )
    track = TrackParams(rail=rail, support=support, l=v["track.sleeper_spacing"],
                        rail_model=v["track.rail_model"], fe_elements=v["track.fe_elements_per_bay"])
    contact = ContactParams(G=v["contact.G"], g=v["contact.g"], kh=v.get("contact.kh"))
    if kind == "table":
        fpath = _find_file(v["irregularity.file"], base_dir)
        if not fpath.exists():
            raise ModelInputError("irregularity.file", v["irregularity.file"], "file not found")
        irr = IrregularityParams(kind="table", file=str(fpath))
        tree["irregularity"]["file"] = str(fpath)  # absolute, so the tree stands alone
    else:
        irr = IrregularityParams(kind="german", A_v=v["irregularity.A_v"],
                                 Omega_c=v["irregularity.Omega_c"], Omega_r=v["irregularity.Omega_r"])
    layout = LayoutParams(wheel1_offset=v["layout.wheel1_offset"])
    if not layout.wheel1_offset < track.l:
        raise ModelInputError("layout.wheel1_offset", layout.wheel1_offset,
                              f"must be in [0, track.sleeper_spacing = {track.l}) m")
    return System(vehicle=vehicle, track=track, contact=contact, irregularity=irr,
                  layout=layout, tree=tree, source=source)


# ---------------------------------------------------------------------------
# A small TOML writer for the resolved tree (numbers, strings, booleans, tables).


def _fmt(val: Any) -> str:
    if isinstance(val, bool):
        return "true" if val else "false"
    if isinstance(val, int):
        return str(val)
    if isinstance(val, float):
        return repr(val) if math.isfinite(val) else ("nan" if math.isnan(val) else ("inf" if val > 0 else "-inf"))
    if isinstance(val, str):
        return '"' + val.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(val, (list, tuple)):
        return "[" + ", ".join(_fmt(x) for x in val) + "]"
    raise TypeError(f"cannot write {type(val).__name__} to TOML")


def dumps_toml(tree: Mapping[str, Any], units: bool = False) -> str:
    """Serialise a nested mapping to TOML text.

    Parameters
    ----------
    tree : mapping
        Nested tables of scalars, strings and lists.
    units : bool
        Append ``# [unit]`` comments for keys known to :data:`SCHEMA`.
    """
    lines: list[str] = []

    def emit(node: Mapping[str, Any], path: list[str]) -> None:
        scalars = [(k, v) for k, v in node.items() if not isinstance(v, dict)]
        tables = [(k, v) for k, v in node.items() if isinstance(v, dict)]
        if path and scalars:
            lines.append(f"[{'.'.join(path)}]")
        for k, v in scalars:
            line = f"{k} = {_fmt(v)}"
            key = ".".join(path + [k])
            if units and key in SCHEMA:
                line += f"  # [{SCHEMA[key][1]}]"
            lines.append(line)
        if path and scalars:
            lines.append("")
        for k, v in tables:
            emit(v, path + [k])

    emit(tree, [])
    return "\n".join(lines).rstrip() + "\n"


def replace_params(obj, **changes):
    """``dataclasses.replace`` re-exported for frozen parameter objects.

    Parameters
    ----------
    obj : dataclass instance
        E.g. a :class:`SupportParams`.
    **changes
        New field values (SI). Not validated against :data:`SCHEMA`.

    Returns
    -------
    same type as ``obj``
        A copy with the changed fields.
    """
    return replace(obj, **changes)
