"""The results contract: ``summary.json`` (format ``railvib-verify/1``) as typed, immutable records.

One writer (:meth:`Summary.to_dict`, :func:`write_summary`, atomic) and one reader
(:meth:`Summary.from_dict`, :func:`read_summary`) for what ``verify run``, ``verify compare`` and
``verify paper`` write (:mod:`verify.pipeline`). The reader takes every summary those commands write
today: fixed-only, moving-only and both; ``--contact hertz``; the bands-only mode results of
``verify power``; ``verify paper``'s summary without modes; and older summaries without the sections
added later (``audit``, ``lines``, ``comfort_safety``, ``contact``, ``stationary_error``).

A key absent from a file is :data:`ABSENT` in the record and stays absent when written again (a key
present with ``null`` stays ``null``): ``Summary.from_dict(d).to_dict() == d``, keys in the same order,
so a summary read and written again is byte-identical. Keys this version does not know are kept in
each record's ``extra`` and written after the known ones.

Sections owned by other modules stay JSON objects here, described by their own modules:
``moving_vs_fixed`` (:func:`verify.shared_input.moving_vs_fixed`), ``comfort_safety``
(:func:`verify.indices.compare_indices`), ``contact`` (:func:`verify.contact.contact_summary`),
``audit`` (:meth:`freqsolver.audit.Audit.to_dict`, with the twin's rows), ``paper``
(:func:`verify.paper.write_paper`), ``stationary_error`` (:func:`verify.moving_frame.stationary_error`)
and each channel's fitted sleeper-passing ``lines`` (:mod:`verify.moving_frame`).

The JSON Schema (draft 2020-12) is generated from these records and their docstrings by
:func:`json_schema`; ``docs/summary.schema.json`` is its output
(``python -m verify.summary > docs/summary.schema.json``; a test fails when the two drift).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import re
import sys
import types
import typing
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["FORMAT", "ABSENT", "SummaryError", "BandResult", "ChannelResult", "TransferResult", "WelchInfo",
           "LinesSummary", "ModeResult", "Exit", "Summary", "read_summary", "write_summary", "json_schema"]

FORMAT = "railvib-verify/1"


class _Absent:
    """The type of :data:`ABSENT`: a key the file does not have (``None`` is JSON ``null``)."""

    _it = None

    def __new__(cls):
        if cls._it is None:
            cls._it = super().__new__(cls)
        return cls._it

    def __repr__(self) -> str:
        return "ABSENT"

    def __bool__(self) -> bool:
        return False

    def __reduce__(self):
        return (_Absent, ())


ABSENT = _Absent()
"""A key absent from the summary (written as no key at all)."""


class SummaryError(ValueError):
    """A summary that is not ``railvib-verify/1``: names the key path, the value and what is allowed."""

    def __init__(self, where: str, value, allowed: str):
        self.where, self.value, self.allowed = where, value, allowed
        if value is ABSENT:
            super().__init__(f"{where}: missing; expected {allowed}")
        else:
            shown = repr(value)
            shown = shown if len(shown) <= 80 else shown[:77] + "..."
            super().__init__(f"{where}: {shown} is not allowed; expected {allowed}")


# --------------------------------------------------------------------------- the records
# Field order is the key order of the file. Fields defaulting to ABSENT are optional keys; ``extra``
# (unknown keys, kept for a lossless round trip) is not a key itself.

def _extra():
    return field(default_factory=dict, repr=False, compare=True)


class _Record:
    """What every record does: its JSON object and back."""

    def to_dict(self) -> dict:
        """The record as its JSON object (absent keys left out, the file's key order, ``extra`` last).

        Returns
        -------
        dict
        """
        return _to_json(self)

    @classmethod
    def from_dict(cls, d, where: str = ""):
        """The record from its JSON object.

        Parameters
        ----------
        d : dict
            As from ``json.load``.
        where : str
            Key path named in errors (default: the record's name).

        Raises
        ------
        SummaryError
            When a required key is missing or a record is not a JSON object.
        """
        return _from_json(cls, d, where or cls.__name__)


@dataclass(frozen=True, kw_only=True)
class BandResult(_Record):
    """One third-octave band of a channel's verdict (:class:`verify.compare.BandComparison`).

    Attributes
    ----------
    fc : float
        Nominal centre frequency [Hz].
    f1 : float
        Nominal lower band edge [Hz].
    f2 : float
        Nominal upper band edge [Hz].
    ratio : float
        Estimated over analytic band power [-].
    ci_lo : float
        Lower end of the interval of the true-to-analytic power ratio at the mode's confidence [-].
    ci_hi : float
        Upper end of that interval [-] (``Infinity`` when unbounded).
    passed : bool
        The interval contains 1.
    """

    fc: float
    f1: float
    f2: float
    ratio: float
    ci_lo: float
    ci_hi: float
    passed: bool
    extra: dict = _extra()


@dataclass(frozen=True, kw_only=True)
class ChannelResult(_Record):
    """One logged channel's verdict.

    Attributes
    ----------
    pass_rate : float
        Fraction of the channel's bands that pass [-].
    n_bands : int
        Bands compared.
    n_failed : int
        Bands whose interval misses 1.
    allowed_failures : int
        Failed bands the verdict allows (:func:`verify.verdict.allowed_failures`).
    rms_est : float
        RMS of the estimate over the compared range [channel unit].
    rms_ana : float
        RMS of the analytic PSD over the compared range [channel unit].
    rms_ratio : float
        ``rms_est / rms_ana`` [-].
    rms_ratio_ci : tuple of float
        Interval of the true-to-analytic RMS ratio, ``[lo, hi]`` [-].
    lsd_db : float
        Log-spectral distance over the range's bins [dB] (``NaN`` when no bin is positive in both).
    passed : bool
        ``n_failed <= allowed_failures``.
    lines : list of object
        Fitted sleeper-passing lines of a moving log, one object per line (:mod:`verify.moving_frame`);
        empty for a fixed log.
    bands : list of BandResult
        Per-band results, lowest band first.
    """

    pass_rate: float
    n_bands: int
    n_failed: int
    allowed_failures: int
    rms_est: float
    rms_ana: float
    rms_ratio: float
    rms_ratio_ci: tuple[float, float]
    lsd_db: float
    passed: bool
    lines: list[dict] = ABSENT
    bands: tuple[BandResult, ...]
    extra: dict = _extra()


@dataclass(frozen=True, kw_only=True)
class TransferResult(_Record):
    """One channel's transfer function from the logged input against the analytic one
    (:func:`verify.pipeline.transfer_check`).

    Attributes
    ----------
    median_abs_ratio : float
        Median over the coherent bins of ``|H_est / H_ana|`` [-].
    p95_abs_dev : float
        95th percentile of ``| |H_est / H_ana| - 1 |`` [-].
    p95_phase_rad : float
        95th percentile of ``|arg(H_est / H_ana)|`` [rad].
    n_bins : int
        Bins with coherence above the threshold.
    """

    median_abs_ratio: float
    p95_abs_dev: float
    p95_phase_rad: float
    n_bins: int
    extra: dict = _extra()


@dataclass(frozen=True, kw_only=True)
class WelchInfo(_Record):
    """The Welch settings of a mode's estimates (:class:`verify.welch.WelchSettings`).

    Attributes
    ----------
    window : str
        Window name.
    nperseg : int
        Segment length [samples].
    noverlap : int
        Overlap [samples].
    detrend : str or bool
        Per-segment detrending (``false``: none).
    discard_s : float
        Start-up discarded before the estimate [s].
    dof : float
        Equivalent degrees of freedom of one bin [-].
    n_segments : int
        Segments averaged.
    """

    window: str
    nperseg: int
    noverlap: int
    detrend: str | bool
    discard_s: float
    dof: float
    n_segments: int
    extra: dict = _extra()


@dataclass(frozen=True, kw_only=True)
class LinesSummary(_Record):
    """The sleeper-passing lines of a moving log (reported, not part of the band verdict).

    Attributes
    ----------
    f_hz : list of float
        Frequencies of the fitted and removed lines [Hz].
    treatment : str
        What was done with them.
    n_checked : int
        Fitted line amplitudes judged, over all channels.
    n_passed : int
        Of those, inside their intervals.
    """

    f_hz: list[float]
    treatment: str
    n_checked: int
    n_passed: int
    extra: dict = _extra()


@dataclass(frozen=True, kw_only=True)
class ModeResult(_Record):
    """One mode's (``fixed`` or ``moving``) results. ``verify power``'s bands-only comparison
    (``compare_logs(extras=False)``) has only the required keys and ``analytic``.

    Attributes
    ----------
    mcap : str
        File name of the mode's MCAP log in the results folder.
    partial : bool
        The log was recovered from an interrupted run.
    fs_hz : float
        Log rate [Hz].
    duration_s : float
        Logged duration [s].
    welch : WelchInfo
        Welch settings of the estimates.
    confidence : float
        Per-band confidence of the intervals [-].
    bands : str
        Band family (``third_octave``).
    f_range_hz : tuple of float
        Compared range ``[f_lo, f_hi]`` [Hz].
    method : str
        Synthesis method of the log (``random_phase`` or ``gaussian``).
    channel_false_alarm : float
        False-alarm probability per channel the verdict rule is set for [-].
    passed : bool
        Every channel passed.
    channels : dict of str to ChannelResult
        Per-channel verdicts, in the log's channel order.
    transfer : dict of str to TransferResult
        Transfer-function check per channel (empty without a logged input).
    analytic : str
        The analytic reference (stationary ``freqsolver.solve`` or the moving frame).
    lines : LinesSummary or None
        Sleeper-passing lines of a moving log (``null`` for a fixed one).
    comfort_safety : object or None
        Comfort and running-safety figures (:func:`verify.indices.compare_indices`), ``null`` without
        the channels they need.
    contact : object or None
        Contact-law summary of a log with contact forces (:func:`verify.contact.contact_summary`).
    simulated_s : float
        Simulated time of the run [s] (absent for a reused log).
    wall_s : float
        Wall-clock time of the run [s].
    seconds_per_simulated_second : float
        ``wall_s / simulated_s`` [-].
    reused : bool
        The log was reused from the results folder (``--resume``).
    stationary_error : object
        The stationary assumption's error against speed (:func:`verify.moving_frame.stationary_error`),
        moving mode only.
    """

    mcap: str = ABSENT
    partial: bool = ABSENT
    fs_hz: float = ABSENT
    duration_s: float
    welch: WelchInfo = ABSENT
    confidence: float
    bands: str = ABSENT
    f_range_hz: tuple[float, float]
    method: str
    channel_false_alarm: float
    passed: bool
    channels: dict[str, ChannelResult]
    transfer: dict[str, TransferResult] = ABSENT
    analytic: str = ABSENT
    lines: LinesSummary | None = ABSENT
    comfort_safety: dict | None = ABSENT
    contact: dict | None = ABSENT
    simulated_s: float = ABSENT
    wall_s: float = ABSENT
    seconds_per_simulated_second: float = ABSENT
    reused: bool = ABSENT
    stationary_error: dict = ABSENT
    extra: dict = _extra()



@dataclass(frozen=True, kw_only=True)
class Exit(_Record):
    """The verdicts that set ``verify run``'s exit code.

    Attributes
    ----------
    fixed_passed : bool
        ``fixed`` mode passed (true when not run).
    moving_passed : bool
        ``moving`` mode passed (true when not run; absent in ``verify paper``'s summary).
    """

    fixed_passed: bool
    moving_passed: bool = ABSENT
    extra: dict = _extra()


@dataclass(frozen=True, kw_only=True)
class Summary(_Record):
    """A results folder's ``summary.json``.

    Attributes
    ----------
    format : str
        ``railvib-verify/1``.
    created : str
        Creation time, ISO 8601 UTC to the second (absent in ``verify paper``'s summary).
    versions : dict of str to str
        Versions of railvib, numpy, scipy, Python and Exudyn.
    system_toml : str
        The system, as TOML (:meth:`freqsolver.params.System.to_toml`).
    speed_kmh : float
        Vehicle speed [km/h].
    seed : int or str or None
        Irregularity seed (``verify compare`` copies the log's metadata text, e.g. ``"3"``; None when unknown).
    synthesis : str or None
        Synthesis method of the logs.
    timings_s : dict of str to float
        Wall-clock time per stage [s].
    modes : dict of str to ModeResult
        Per-mode results, in the order run.
    moving_vs_fixed : object
        Moving against fixed per channel (:func:`verify.shared_input.moving_vs_fixed`); empty unless
        both modes ran.
    paper : object or None
        ``verify paper``'s results (:func:`verify.paper.write_paper`).
    exit : Exit
        The verdicts of the exit code.
    audit : object
        What each idealisation costs (:meth:`freqsolver.audit.Audit.to_dict`, with the run's ``twin``
        rows), or ``{"skipped": reason}``.
    """

    format: str
    created: str = ABSENT
    versions: dict[str, str]
    system_toml: str
    speed_kmh: float
    seed: int | str | None
    synthesis: str | None
    timings_s: dict[str, float]
    modes: dict[str, ModeResult]
    moving_vs_fixed: dict
    paper: dict | None
    exit: Exit
    audit: dict = ABSENT
    extra: dict = _extra()


    @classmethod
    def from_dict(cls, d, where: str = "summary") -> Summary:
        """Read a parsed ``summary.json``.

        Parameters
        ----------
        d : dict
            As from ``json.load``.
        where : str
            Key path named in errors.

        Returns
        -------
        Summary

        Raises
        ------
        SummaryError
            When ``format`` is not ``railvib-verify/1`` or a required key is missing or not an object
            where one is needed (the message names the key path).
        """
        if not isinstance(d, dict):
            raise SummaryError(where, type(d).__name__, "a JSON object")
        if d.get("format") != FORMAT:
            raise SummaryError(f"{where}.format", d.get("format"), repr(FORMAT))
        return _from_json(cls, d, where)


@functools.cache
def _required(cls) -> tuple:
    """The keys a record must have: its fields without a default."""
    return tuple(f.name for f in _fields(cls) if f.default is dataclasses.MISSING and f.default_factory
                 is dataclasses.MISSING)


@functools.cache
def _fields(cls) -> tuple:
    return tuple(f for f in dataclasses.fields(cls) if f.name != "extra")


@functools.cache
def _hints(cls) -> dict:
    return typing.get_type_hints(cls, globalns=vars(sys.modules[__name__]))


# --------------------------------------------------------------------------- writing and reading

def _is_record(v) -> bool:
    return dataclasses.is_dataclass(v) and not isinstance(v, type)


def _to_json(v):
    """Records as JSON objects; containers of records mapped; tuples as lists. Plain JSON values (the
    sections other modules own) are passed on as they are, not copied."""
    if _is_record(v):
        out = {f.name: _to_json(getattr(v, f.name)) for f in _fields(type(v)) if getattr(v, f.name) is not ABSENT}
        out.update(v.extra)
        return out
    if isinstance(v, dict) and any(_is_record(x) for x in v.values()):
        return {k: _to_json(x) for k, x in v.items()}
    if isinstance(v, tuple) or (isinstance(v, list) and any(_is_record(x) for x in v)):
        return [_to_json(x) for x in v]
    return v


_JSON_NAME = {float: "number", int: "integer", bool: "boolean", str: "string", type(None): "null", dict: "object",
              list: "array"}


def _is(v, tp) -> bool:
    """Whether the parsed JSON value ``v`` has the plain type ``tp`` (a bool is no number; an integer is one)."""
    if tp is float:
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if tp is int:
        return isinstance(v, int) and not isinstance(v, bool)
    return isinstance(v, tp)


def _from_json(tp, v, where: str):
    """``v`` read as type ``tp`` (a record, a typed container, or plain JSON kept as it is); a value of
    the wrong JSON type raises :class:`SummaryError` naming its key path."""
    origin = typing.get_origin(tp)
    if tp in _JSON_NAME:
        if not _is(v, tp):
            raise SummaryError(where, v, f"a JSON {_JSON_NAME[tp]}")
        return v
    if origin in (typing.Union, types.UnionType):
        args = typing.get_args(tp)
        if v is None and type(None) in args:
            return None
        rec = [a for a in args if dataclasses.is_dataclass(a)]
        if rec and isinstance(v, dict):
            return _from_json(rec[0], v, where)
        if not any(a in _JSON_NAME and _is(v, a) for a in args):
            raise SummaryError(where, v, " or ".join(f"a JSON {_JSON_NAME.get(a, 'object')}" for a in args))
        return v
    if dataclasses.is_dataclass(tp):
        if not isinstance(v, dict):
            raise SummaryError(where, v, f"a JSON object ({tp.__name__})")
        missing = [k for k in _required(tp) if k not in v]
        if missing:
            raise SummaryError(f"{where}.{missing[0]}", ABSENT, f"a required key of {tp.__name__}")
        hints = _hints(tp)
        names = hints.keys() - {"extra"}
        kw = {k: _from_json(hints[k], x, f"{where}.{k}") for k, x in v.items() if k in names}
        return tp(**kw, extra={k: x for k, x in v.items() if k not in names})
    args = typing.get_args(tp)
    if origin is dict:
        if not isinstance(v, dict):
            raise SummaryError(where, v, "a JSON object")
        if dataclasses.is_dataclass(args[1]):
            return {k: _from_json(args[1], x, f"{where}.{k}") for k, x in v.items()}
        for k, x in v.items():
            _from_json(args[1], x, f"{where}.{k}")
        return v
    if origin in (list, tuple):
        if not isinstance(v, list):
            raise SummaryError(where, v, "a JSON array")
        item = (lambda i: args[0]) if origin is list or args[-1] is Ellipsis else (lambda i: args[i])
        if origin is tuple and args[-1] is not Ellipsis and len(v) != len(args):
            raise SummaryError(where, v, f"a JSON array of {len(args)} items")
        got = [_from_json(item(i), x, f"{where}[{i}]") for i, x in enumerate(v)]
        return tuple(got) if origin is tuple else v
    return v


def read_summary(path: str | Path) -> Summary:
    """Read ``summary.json`` (or the results folder holding it).

    Parameters
    ----------
    path : str or Path
        The file, or its folder.

    Returns
    -------
    Summary

    Raises
    ------
    FileNotFoundError
        When there is no such file.
    SummaryError
        When it is not JSON or not a ``railvib-verify/1`` summary (the message names the file and the key).
    """
    p = Path(path)
    if p.is_dir():
        p = p / "summary.json"
    try:
        d = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise SummaryError(str(p), f"line {exc.lineno} column {exc.colno}", "a JSON document") from None
    try:
        return Summary.from_dict(d)
    except SummaryError as exc:
        raise SummaryError(f"{p}: {exc.where}", exc.value, exc.allowed) from None


def write_summary(path: str | Path, summary: Summary | dict) -> None:
    """Write ``summary.json`` atomically, byte for byte as ``verify run`` always has (``indent=1``,
    ``NaN``/``Infinity`` for non-finite numbers).

    Parameters
    ----------
    path : str or Path
        The file.
    summary : Summary or dict
        The summary (a dict is written as it is).
    """
    from freqsolver.io import atomic_write_bytes

    d = summary.to_dict() if isinstance(summary, Summary) else summary
    atomic_write_bytes(Path(path), json.dumps(d, indent=1, allow_nan=True).encode())


# --------------------------------------------------------------------------- the JSON Schema

def _attribute_docs(cls) -> dict:
    """Attribute -> description, from the numpydoc ``Attributes`` section of the record's docstring."""
    doc = cls.__doc__ or ""
    m = re.search(r"Attributes\n\s*-+\n(.*)", doc, re.S)
    out: dict = {}
    if not m:
        return out
    name = None
    for line in m.group(1).splitlines():
        head = re.match(r"    (\w+) : ", line)
        if head:
            name = head.group(1)
            out[name] = []
        elif name and line.strip():
            out[name].append(line.strip())
    return {k: " ".join(v) for k, v in out.items()}


_PLAIN = {float: {"type": "number"}, int: {"type": "integer"}, bool: {"type": "boolean"}, str: {"type": "string"},
          type(None): {"type": "null"}, dict: {"type": "object"}, list: {"type": "array"}}


def _type_schema(tp) -> dict:
    if tp in _PLAIN:
        return dict(_PLAIN[tp])
    if dataclasses.is_dataclass(tp):
        return {"$ref": f"#/$defs/{tp.__name__}"}
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        subs = [_type_schema(a) for a in args]
        if all(set(s) == {"type"} for s in subs):
            return {"type": [s["type"] for s in subs]}
        return {"anyOf": subs}
    if origin is dict:
        return {"type": "object", "additionalProperties": _type_schema(args[1])}
    if origin is list:
        return {"type": "array", "items": _type_schema(args[0])}
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _type_schema(args[0])}
        return {"type": "array", "prefixItems": [_type_schema(a) for a in args], "minItems": len(args),
                "maxItems": len(args)}
    raise TypeError(f"no JSON Schema for {tp!r}")


def _record_schema(cls) -> dict:
    hints, docs = _hints(cls), _attribute_docs(cls)
    props = {}
    for f in _fields(cls):
        s = _type_schema(hints[f.name])
        if f.name in docs:
            s = {"description": docs[f.name], **s}
        props[f.name] = s
    summary_line = (cls.__doc__ or "").strip().split("\n\n")[0]
    return {"type": "object", "description": " ".join(summary_line.split()), "properties": props,
            "required": list(_required(cls)), "additionalProperties": False}


RECORDS = (Summary, Exit, ModeResult, WelchInfo, ChannelResult, BandResult, TransferResult, LinesSummary)


def json_schema() -> dict:
    """The JSON Schema (draft 2020-12) of ``summary.json``, from the records and their docstrings.

    Every record is a ``$defs`` entry (``#/$defs/ChannelResult`` ...) with ``additionalProperties``
    false; the root is :class:`Summary`, with ``format`` fixed to ``railvib-verify/1``.

    Returns
    -------
    dict
    """
    root = _record_schema(Summary)
    root["properties"]["format"] = {**root["properties"]["format"], "const": FORMAT}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": f"summary.json ({FORMAT})", **root,
            "$defs": {c.__name__: _record_schema(c) for c in RECORDS if c is not Summary}}


def schema_text() -> str:
    """:func:`json_schema` as the text of ``docs/summary.schema.json``."""
    return json.dumps(json_schema(), indent=1) + "\n"


if __name__ == "__main__":  # python -m verify.summary > docs/summary.schema.json
    sys.stdout.write(schema_text())
