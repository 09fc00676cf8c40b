"""The ``railvib-signals/1`` MCAP log: write, read and recover sampled signals.

The only module that imports ``mcap``. The format (``docs/mcap-format.md``):
one topic ``signals/<channel>`` per channel of :mod:`freqsolver.channels`,
holding blocks of consecutive samples as protobuf ``railvib.SignalBlock``
messages (:mod:`timesim.signalblock`, schema embedded), ``log_time = t0_ns``;
a ``run`` metadata record before the first message and ``run_end`` after the
last; optional JSON ``preview/<group>`` topics for Foxglove's Plot panel
(:mod:`timesim.preview`). Times are integer ns of simulated time, exact:
sample k of a block is at ``t0_ns + k * dt_ns``. The writer writes
``<path>.part`` and renames it only on :meth:`SignalLogWriter.close`;
:func:`read_log` reads complete and partial files; :func:`recover` rebuilds an
indexed file from the complete chunks of a killed run's ``.part``.

>>> with SignalLogWriter("run.mcap", ["carbody.bounce.acc"], {"mode": "fixed"}) as w:  # doctest: +SKIP
...     w.write_blocks(0, 500_000, {"carbody.bounce.acc": acc_block})
>>> log = read_log("run.mcap")  # doctest: +SKIP
>>> log.signal("carbody.bounce.acc").values  # doctest: +SKIP
"""

from __future__ import annotations

import mmap
import operator
import errno
import os
import struct
import tempfile
import zlib
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from types import MappingProxyType
from typing import Callable, Iterator, Mapping, Sequence

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, DataEnd, Footer, Message, Metadata, Schema, Statistics
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType, Writer

from freqsolver import channels as vocab
from freqsolver.errors import suggest
from freqsolver.io import part_path, user_file_mode

from .preview import PreviewEncoder
from .signalblock import SCHEMA_NAME, decode_block, encode_block, signal_block_class, signal_block_schema
from .signals import Signal, SignalLog, seconds_to_ns

__all__ = [
    "FORMAT", "SCHEMA_NAME", "SIGNAL_PREFIX", "PREVIEW_PREFIX", "RUN_RECORD", "END_RECORD",
    "DEFAULT_CHUNK_SIZE", "LogFormatError", "SignalLogWriter", "Signal", "SignalLog",
    "RecoveryReport", "read_log", "recover", "seconds_to_ns", "signal_block_class",
    "signal_block_schema", "encode_block",
]

FORMAT = "railvib-signals/1"
"""Value of the ``format`` key of the ``run`` record; readers reject other major versions."""
SIGNAL_PREFIX = "signals/"
"""Topic prefix of the signal channels: ``signals/<channel>``."""
PREVIEW_PREFIX = "preview/"
"""Topic prefix of the JSON preview topics: ``preview/<group>``."""
RUN_RECORD = "run"
"""Name of the metadata record written before the first message."""
END_RECORD = "run_end"
"""Name of the metadata record written after the last message."""
DEFAULT_CHUNK_SIZE = 256 * 1024
"""Uncompressed chunk size [bytes]. At 30 channels x 2 kHz x 8 B = 480 kB/s a
chunk holds ~0.55 s of signal, which is what a killed run loses at most."""

_COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
_RESERVED_END = {"status", "wall_end", "format"}
_MAX_NS = 2**63 - 1
_LIBRARY = f"railvib timesim.mcaplog ({FORMAT}); {LIBRARY_IDENTIFIER}"


class LogFormatError(ValueError):
    """A file is not a valid ``railvib-signals/1`` log, or is corrupted.

    The message names the file. The underlying ``mcap``/protobuf exception, if
    any, is chained as ``__cause__``.
    """


# --------------------------------------------------------------------------- writer


def _check_channel(name: object) -> str:
    if not isinstance(name, str):
        raise ValueError(f"channel name must be a str, got {name!r}")
    if name in vocab.ALL_CHANNELS:
        return name
    try:
        base, quantity = vocab.parse(name)
    except ValueError:
        raise ValueError(f"unknown channel {name!r}: not in the railvib channel vocabulary (freqsolver.channels."
                         f"ALL_CHANNELS, e.g. 'carbody.bounce.acc', 'contact1.force', 'rail2.disp')") from None
    raise ValueError(f"channel {name!r} is not in canonical form: write {base + '.' + quantity!r}")


def _check_str_mapping(what: str, mapping: Mapping[str, str] | None) -> dict[str, str]:
    if mapping is None:
        return {}
    out = {}
    for k, v in mapping.items():
        if not isinstance(k, str) or not k:
            raise ValueError(f"{what}: keys must be non-empty str, got {k!r}")
        if not isinstance(v, str):
            raise ValueError(f"{what}[{k!r}] = {v!r}: MCAP metadata values must be str "
                             f"(format numbers yourself, e.g. repr(x))")
        out[k] = v
    return out


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="microseconds")


class _RawSink:
    """Unbuffered file sink: every write the MCAP writer makes reaches the OS at once,
    so a killed process loses only the chunk still being assembled in memory."""

    def __init__(self, f):
        self._f = f

    def write(self, data) -> int:
        view = memoryview(data)
        while view.nbytes:
            view = view[self._f.write(view):]
        return len(data)

    def tell(self) -> int:
        return self._f.tell()

    def flush(self) -> None:
        pass


@dataclass
class _ChanState:
    name: str
    id: int
    dt_ns: int = 0
    next_t0: int | None = None
    samples: int = 0
    blocks: int = 0


class SignalLogWriter:
    """Stream signal blocks into a ``railvib-signals/1`` MCAP file, atomically.

    The file is written as ``<path>.part`` (created exclusively: an existing
    ``.part`` from an earlier, killed run is never overwritten) and renamed to
    ``path`` by :meth:`close`. Memory stays flat in the run duration: each block
    goes into the current chunk, and a chunk is compressed and written as soon as
    it exceeds ``chunk_size`` bytes.

    Use it as a context manager, or call :meth:`close` (success) or
    :meth:`abort` (failure) yourself in ``try``/``finally``. When the ``with``
    block raises, :meth:`abort` runs: the data written so far are flushed as a
    complete chunk into the ``.part`` file, which stays (readable with
    :func:`read_log`, ``partial=True``, and repairable with :func:`recover`);
    ``path`` is not created.

    Parameters
    ----------
    path : str or os.PathLike
        Final file name (conventionally ``*.mcap``). Replaced if it exists.
    channels : sequence of str
        Channel names in canonical form (``freqsolver.channels.ALL_CHANNELS``),
        unique; one topic ``signals/<channel>`` each, in this order.
    metadata : mapping of str to str
        Contents of the ``run`` record (written before the first message). The
        writer adds ``format = "railvib-signals/1"`` and, if absent,
        ``wall_start`` (UTC ISO 8601). Values must be ``str``.
    chunk_size : int, optional
        Uncompressed chunk size [bytes] (default :data:`DEFAULT_CHUNK_SIZE`):
        a killed run loses at most one chunk.
    compression : {"zstd", "lz4", "none"}, optional
        Chunk compression (default ``"zstd"``).
    preview_decimation : int, optional
        If given (>= 1), also write the JSON preview topics ``preview/<group>``:
        one message per ``preview_decimation`` samples holding the mean of those
        samples of every channel of the group. Default: no preview.

    Raises
    ------
    ValueError
        For a channel outside the vocabulary, a duplicate channel, non-str
        metadata, a bad option.
    FileExistsError
        If ``<path>.part`` exists.
    """

    def __init__(self, path, channels: Sequence[str], metadata: Mapping[str, str], *,
                 chunk_size: int = DEFAULT_CHUNK_SIZE, compression: str = "zstd",
                 preview_decimation: int | None = None):
        names = [_check_channel(c) for c in channels]
        dup = [c for c, k in Counter(names).items() if k > 1]
        if dup:
            raise ValueError(f"duplicate channels: {dup}")
        if not names:
            raise ValueError("channels: need at least one channel")
        run = _check_str_mapping("metadata", metadata)
        if "format" in run and run["format"] != FORMAT:
            raise ValueError(f"metadata['format'] is reserved (the writer sets {FORMAT!r}), got {run['format']!r}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression = {compression!r}: use one of {sorted(_COMPRESSION)}")
        chunk_size = operator.index(chunk_size)
        if chunk_size < 1:
            raise ValueError(f"chunk_size = {chunk_size}: need >= 1 byte")
        if preview_decimation is not None:
            preview_decimation = operator.index(preview_decimation)
            if preview_decimation < 1:
                raise ValueError(f"preview_decimation = {preview_decimation}: need >= 1 (or None: no preview)")
        run = {**run, "format": FORMAT}
        run.setdefault("wall_start", _now())

        self._path = Path(path)
        self._part = part_path(self._path)
        self._closed = False
        self._finished = False
        try:
            self._file = open(self._part, "xb", buffering=0)
        except FileExistsError:
            raise FileExistsError(f"{self._part} exists: a partial log of an earlier run; rebuild it with "
                                  f"recover() / `timesim recover`, or delete it") from None
        try:
            self._writer = _mcap_writer(self._file, chunk_size, _COMPRESSION[compression])
            self._add_message = _message_adder(self._writer)  # the preview's many small messages
            self._writer.add_metadata(RUN_RECORD, run)
            schema_id = self._writer.register_schema(SCHEMA_NAME, SchemaEncoding.Protobuf, signal_block_schema())
            self._chans: dict[str, _ChanState] = {}
            for name in names:
                _, quantity = vocab.parse(name)
                meta = {"channel": name, "unit": vocab.unit(name), "quantity": quantity,
                        "group": vocab.group(name)}
                cid = self._writer.register_channel(SIGNAL_PREFIX + name, MessageEncoding.Protobuf,
                                                    schema_id, meta)
                self._chans[name] = _ChanState(name, cid)
            self._preview = None if preview_decimation is None else PreviewEncoder(names, preview_decimation)
            self._preview_ids: dict[str, int] = {}
            for g, members in (self._preview.groups.items() if self._preview else ()):
                sid = self._writer.register_schema(f"railvib.Preview.{g}", SchemaEncoding.JSONSchema,
                                                   self._preview.schema(g))
                meta = {"group": g, "decimation": str(preview_decimation), "method": "mean",
                        "channels": ",".join(members), "purpose": "plotting preview, not for analysis"}
                self._preview_ids[g] = self._writer.register_channel(PREVIEW_PREFIX + g, MessageEncoding.JSON,
                                                                     sid, meta)
        except BaseException:
            self._file.close()
            self._part.unlink(missing_ok=True)
            raise

    # -- properties
    @property
    def path(self) -> Path:
        """Final file name (exists only after a successful :meth:`close`)."""
        return self._path

    @property
    def part_path(self) -> Path:
        """The ``<path>.part`` file being written."""
        return self._part

    @property
    def channels(self) -> tuple[str, ...]:
        """The declared channels, in topic order."""
        return tuple(self._chans)

    @property
    def closed(self) -> bool:
        """True after :meth:`close` or :meth:`abort`."""
        return self._closed

    def samples_written(self, channel: str) -> int:
        """Number of samples written so far to a channel.

        Parameters
        ----------
        channel : str
            A declared channel.

        Returns
        -------
        int
            Sample count.
        """
        return self._chan(channel).samples

    # -- writing
    def _chan(self, channel: str) -> _ChanState:
        try:
            return self._chans[channel]
        except KeyError:
            _check_channel(channel)
            raise ValueError(f"channel {channel!r} was not declared when the writer was created "
                             f"(declared: {', '.join(self._chans)})") from None

    def _check_time(self, st: _ChanState, t0_ns, dt_ns, n: int) -> tuple[int, int]:
        t0_ns, dt_ns = operator.index(t0_ns), operator.index(dt_ns)  # ints only: never int(t*1e9)
        if dt_ns <= 0:
            raise ValueError(f"{st.name}: dt_ns = {dt_ns}: the sample period must be > 0 ns")
        if t0_ns < 0:
            raise ValueError(f"{st.name}: t0_ns = {t0_ns}: MCAP log times are unsigned, need t0_ns >= 0")
        if t0_ns + n * dt_ns > _MAX_NS:
            raise ValueError(f"{st.name}: block end {t0_ns + n * dt_ns} ns exceeds int64")
        if st.next_t0 is not None:
            if dt_ns != st.dt_ns:
                raise ValueError(f"{st.name}: dt_ns = {dt_ns} differs from this channel's sample period "
                                 f"{st.dt_ns} ns (one period per channel)")
            if t0_ns != st.next_t0:
                k = (t0_ns - st.next_t0) / dt_ns
                kind = ("non-monotonic/overlapping" if t0_ns < st.next_t0 else "gap")
                raise ValueError(f"{st.name}: block time t0_ns = {t0_ns} is {kind}: the next block must start "
                                 f"at {st.next_t0} ns (previous block end), {k:+g} samples off; "
                                 f"blocks of a channel must be contiguous and in time order")
        return t0_ns, dt_ns

    def _emit(self, st: _ChanState, t0_ns: int, dt_ns: int, v: np.ndarray) -> None:
        self._writer.add_message(st.id, log_time=t0_ns, data=encode_block(t0_ns, dt_ns, v),
                                 publish_time=t0_ns, sequence=st.blocks & 0xFFFF_FFFF)
        if st.next_t0 is None:
            st.dt_ns = dt_ns
        st.next_t0 = t0_ns + v.size * dt_ns
        st.samples += v.size
        st.blocks += 1

    def write_block(self, channel: str, t0_ns: int, dt_ns: int, values) -> None:
        """Append one block of consecutive samples to one channel.

        Parameters
        ----------
        channel : str
            A declared channel.
        t0_ns : int
            Simulated time of ``values[0]`` [ns], >= 0. Must equal the end of the
            channel's previous block (``t0 + n*dt`` of that block): blocks are
            contiguous and in time order. Integers only (use :func:`seconds_to_ns`
            or ``k * dt_ns``, never ``int(t * 1e9)``).
        dt_ns : int
            Sample period [ns], > 0, the same for every block of the channel.
        values : array_like, shape (n,)
            Samples in the channel's SI unit; converted to float64. An empty block
            writes nothing.

        Raises
        ------
        ValueError
            Unknown/undeclared channel, non-contiguous or non-monotonic time, a
            changed period, a negative time, non-1-D values. Nothing is written then.
        TypeError
            If ``t0_ns`` or ``dt_ns`` is not an integer.
        """
        self.write_blocks(t0_ns, dt_ns, {channel: values})

    def write_blocks(self, t0_ns: int, dt_ns: int, blocks: Mapping[str, object]) -> None:
        """Append one block to each of several channels sharing a time base (the common case).

        All blocks are checked before any is written, so a rejected call writes
        nothing.

        Parameters
        ----------
        t0_ns : int
            Simulated time of the first sample of every block [ns] (see :meth:`write_block`).
        dt_ns : int
            Sample period [ns], > 0.
        blocks : mapping of str to array_like, each shape (n,)
            Channel -> samples; all blocks have the same length n.

        Raises
        ------
        ValueError
            As :meth:`write_block`, or for blocks of different lengths.
        TypeError
            If ``t0_ns`` or ``dt_ns`` is not an integer.
        """
        if self._closed:
            raise RuntimeError(f"{self._part}: the writer is closed")
        items = []
        n = None
        for name, values in blocks.items():
            st = self._chan(name)
            v = np.asarray(values, dtype=np.float64)
            if v.ndim != 1:
                raise ValueError(f"{name}: values must be 1-D, got shape {v.shape}")
            if n is None:
                n = v.size
            elif v.size != n:
                raise ValueError(f"write_blocks: blocks of different lengths ({n} and {v.size} for {name}); "
                                 f"use write_block per channel")
            t0, dt = self._check_time(st, t0_ns, dt_ns, v.size)
            items.append((st, v))
        if not items or n == 0:
            return
        for st, v in items:
            self._emit(st, t0, dt, v)
        if self._preview is not None:  # in chunks of its own: read_log skips them (60 s log 0.67 -> 0.39 s CPU)
            self._writer.flush()  # ends the chunk in progress
            add, ids = self._add_message, self._preview_ids
            for g, t, data in self._preview.messages(t0, dt, {st.name: v for st, v in items}):
                add(ids[g], t, data, t)
            self._writer.flush()

    # -- ending
    def close(self, extra_end_metadata: Mapping[str, str] | None = None) -> Path:
        """Finish the file and rename ``<path>.part`` to ``path``.

        Writes the chunk in progress, then the ``run_end`` record (``status =
        "complete"``, ``wall_end``, ``samples.<channel>`` for every channel, plus
        ``extra_end_metadata``), the summary section with the indexes and the
        footer; fsyncs, closes and ``os.replace``-s the file to ``path``. Calling
        it again returns ``path``.

        Parameters
        ----------
        extra_end_metadata : mapping of str to str, optional
            More ``run_end`` entries (e.g. wall-clock statistics). May not
            override ``status``, ``wall_end``, ``format`` or ``samples.*``.

        Returns
        -------
        pathlib.Path
            The final file name.
        """
        if self._closed:
            if self._finished:
                return self._path
            raise RuntimeError(f"{self._part}: the writer was aborted; the final file was not created")
        extra = _check_str_mapping("extra_end_metadata", extra_end_metadata)
        bad = [k for k in extra if k in _RESERVED_END or k.startswith("samples.")]
        if bad:
            raise ValueError(f"extra_end_metadata: reserved keys {bad}")
        end = {"status": "complete", "wall_end": _now(), "format": FORMAT,
               **{f"samples.{n}": str(st.samples) for n, st in self._chans.items()}, **extra}
        try:
            _finish(self._writer, self._file, end)
        except BaseException:
            self._closed = True
            self._file.close()
            raise
        self._closed = True
        self._file.close()
        os.replace(self._part, self._path)
        self._finished = True
        _fsync_dir(self._path.parent)
        return self._path

    def abort(self) -> Path:
        """Stop writing and keep the partial ``.part`` file; ``path`` is not created.

        The chunk in progress is written out first, so every block passed to
        the writer is in a complete chunk; no ``run_end`` record and no footer
        are written. Does nothing if already closed.

        Returns
        -------
        pathlib.Path
            The ``.part`` file (input for :func:`recover`).
        """
        if not self._closed:
            self._closed = True
            try:
                self._writer.flush()
            finally:
                self._file.close()
        return self._part

    def __enter__(self) -> "SignalLogWriter":
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        (self.close if exc_type is None else self.abort)()
        return False


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, record length, channel id, sequence, log time, publish time


def _message_adder(w: Writer) -> Callable:
    """``add(channel_id, log_time, data, publish_time, sequence=0)``: what ``w.add_message`` does, for chunked
    writing, in one struct pack per message instead of a ``Message`` record and six ``write`` calls.

    The same statistics, chunk message indices and record bytes as mcap's own ``Writer.add_message``
    (``tests/timesim/test_mcaplog.py`` compares the two files byte for byte): the Foxglove preview writes
    ~1000 small messages per simulated second, and mcap's per-message cost was ~12 % of a fixed run
    (``benchmarks/PROFILE_twin.md``). It reads the writer's private state, so an mcap whose ``Writer``
    lacks it (another release) gets ``w.add_message`` itself.
    """
    try:
        st = w._Writer__statistics
        cb = w._Writer__chunk_builder
        size = w._Writer__chunk_size
        finalize = w._Writer__finalize_chunk
        rw, counts = cb.record_writer, st.channel_message_counts
        rw.write, rw.count, cb.message_indices, cb.num_messages  # noqa: B018 - the attributes this uses
    except AttributeError:
        return w.add_message
    from mcap.records import MessageIndex

    pack = _MESSAGE_HEAD.pack

    def add(channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0) -> None:
        if st.message_count == 0:
            st.message_start_time = log_time
        else:
            st.message_start_time = min(log_time, st.message_start_time)
        st.message_end_time = max(log_time, st.message_end_time)
        counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0:
            cb.message_start_time = log_time
        else:
            cb.message_start_time = min(cb.message_start_time, log_time)
        cb.message_end_time = max(cb.message_end_time, log_time)
        mi = cb.message_indices.get(channel_id)
        if not mi:
            mi = cb.message_indices[channel_id] = MessageIndex(channel_id=channel_id, records=[])
        rw = cb.record_writer
        mi.records.append((log_time, rw.count))
        cb.num_messages += 1
        rw.write(pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time) + data)
        if rw.count > size:
            finalize()

    return add


def _mcap_writer(f, chunk_size: int, compression: CompressionType) -> Writer:
    """mcap's Writer, started, on an unbuffered file, with chunk and data-section CRCs."""
    w = Writer(_RawSink(f), chunk_size=chunk_size, compression=compression, enable_data_crcs=True)
    w.start(profile="", library=_LIBRARY)
    return w


def _finish(w: Writer, f, end: Mapping[str, str]) -> None:
    """Close the open chunk (so ``run_end`` follows every message), write ``run_end``,
    the summary and the footer, and fsync."""
    w.flush()
    w.add_metadata(END_RECORD, dict(end))
    w.finish()
    os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    """Make a rename in ``path`` durable (best effort: not every file system allows it)."""
    try:
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
    except OSError:
        pass


# --------------------------------------------------------------------------- scanning (mcap's readers)
# Complete files go through their index (mcap's SeekingReader), .part/truncated files and
# recovery through mcap's StreamReader. Hand-written is only what neither does: telling "cut
# by the end of the file" (keep what came before) from "corrupted" (raise), naming the byte,
# and on the indexed path the data-section and summary CRCs (SeekingReader checks chunk CRCs
# only, by design; run/run_end lie outside every chunk: only the data-section CRC covers them).


_MAGIC = b"\x89MCAP0\r\n"
_FOOTER = 9 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
_DATA_END_HEAD = struct.pack("<BQ", Opcode.DATA_END, 4)  # a DataEnd record with its 4-byte CRC only


@dataclass
class _Scan:
    """What a pass over a file found. ``select(channel, schema) -> bool`` decides whether a
    channel's messages are yielded (the linear pass counts them either way)."""

    path: Path
    select: Callable[[Channel, Schema | None], bool] = lambda ch, schema: True
    footer: bool = False
    statistics: Statistics | None = None
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    selected: dict[int, bool] = field(default_factory=dict)
    metadata: list[Metadata] = field(default_factory=list)
    message_counts: Counter = field(default_factory=Counter)
    chunks: int = 0
    stopped: str = ""  # why the scan ended before the footer ("" if it reached it)

    def note(self, rec) -> Iterator[object]:
        """Register a record; yield it if the consumer needs it (new schemas, channels,
        metadata, selected messages)."""
        if isinstance(rec, Message):
            if rec.channel_id not in self.channels:
                raise LogFormatError(f"{self.path}: message at log time {rec.log_time} on unknown channel "
                                     f"{rec.channel_id}")
            self.message_counts[rec.channel_id] += 1
            yield from (rec,) if self.selected[rec.channel_id] else ()
        elif isinstance(rec, (Schema, Channel)):
            known = self.schemas if isinstance(rec, Schema) else self.channels
            if known.get(rec.id, rec) != rec:
                raise LogFormatError(f"{self.path}: two different {type(rec).__name__.lower()} records "
                                     f"with id {rec.id}")
            if rec.id not in known:
                if isinstance(rec, Channel):
                    if rec.schema_id and rec.schema_id not in self.schemas:
                        raise LogFormatError(f"{self.path}: channel {rec.topic!r} refers to unknown schema "
                                             f"{rec.schema_id}")
                    self.selected[rec.id] = bool(self.select(rec, self.schemas.get(rec.schema_id)))
                known[rec.id] = rec
                yield rec
        elif isinstance(rec, Metadata):
            self.metadata.append(rec)
            yield rec


def _fault(exc: BaseException) -> str:
    return "CRC mismatch" if isinstance(exc, CRCValidationError) else f"undecodable: {exc!r}"


def _check_magic(f, path: Path) -> None:
    if (magic := os.pread(f.fileno(), 8, 0)) != _MAGIC:
        raise LogFormatError(f"{path}: not an MCAP file (bad magic {magic!r})")
    f.seek(0)  # where the readers start


def _cut_at(f, start: int, size: int, in_data: bool, footer: bool) -> str:
    """Why a linear read failed at the record starting at byte ``start``, if the end of
    the file cut it (else "": a complete record that does not decode is corruption)."""
    if footer:
        return "truncated: the closing magic after the footer is missing"
    if start == size:
        return f"the file ends at byte {size} without its footer" + (
            " (writer killed or aborted)" if in_data else "; all data are intact")
    head = os.pread(f.fileno(), 9, start)
    if len(head) < 9:
        return f"truncated: the record header at byte {start} is cut by the end of the file ({size} bytes)"
    op, length = struct.unpack("<BQ", head)
    if start + 9 + length <= size:
        return ""
    name = Opcode(op).name if op in Opcode._value2member_map_ else f"opcode {op:#04x}"
    return (f"truncated: the record at byte {start} ({name}, {length} bytes) runs past the end of the file "
            f"({size} bytes)" + ("; the data before it are intact" if in_data
                                 else "; it is in the summary: all data are intact"))


def _linear(f, scan: _Scan, validate_crcs: bool, stop_on_bad_chunk: bool) -> Iterator[object]:
    """Linear pass with mcap's StreamReader: yield Schema, Channel, Metadata and selected
    Message records in file order; needs neither summary nor footer.

    A chunk's records are yielded only after the whole chunk decoded and its CRC
    matched, so a consumer never sees half a chunk. A record cut by the end of the
    file ends the pass (``scan.stopped`` says where); a complete record that does not
    decode, a chunk CRC or the data-section CRC that mismatches raises
    :class:`LogFormatError` (a bad chunk ends the pass instead if ``stop_on_bad_chunk``).
    """
    size = os.fstat(f.fileno()).st_size
    _check_magic(f, scan.path)
    records = StreamReader(f, emit_chunks=True, validate_crcs=validate_crcs).records
    start, in_data = 8, True
    while True:
        try:
            rec = next(records)
        except StopIteration:
            return
        except CRCValidationError as exc:  # DataEnd's: chunks are broken up (and checked) below
            raise LogFormatError(f"{scan.path}: data section CRC mismatch (stored {exc.expected:#010x}, computed "
                                 f"{exc.actual:#010x}): the file is corrupted") from exc
        except Exception as exc:  # noqa: BLE001 - classified: cut by the end of the file, or corrupted
            scan.stopped = _cut_at(f, start, size, in_data, scan.footer)
            if scan.stopped:
                scan.footer = False
                return
            raise LogFormatError(f"{scan.path}: undecodable record at byte {start}: {exc!r}") from exc
        if isinstance(rec, Chunk):
            try:
                inner = breakup_chunk(rec, validate_crc=validate_crcs)
            except Exception as exc:  # noqa: BLE001 - any failure to decode a complete chunk = corruption
                if stop_on_bad_chunk:
                    scan.stopped = f"the chunk at byte {start} is corrupted ({_fault(exc)}); the scan stopped there"
                    return
                raise LogFormatError(f"{scan.path}: the chunk at byte {start} is corrupted ({_fault(exc)})") from exc
            scan.chunks += 1
            for r in inner:
                yield from scan.note(r)
        elif isinstance(rec, DataEnd):
            in_data = False
        elif isinstance(rec, Footer):
            scan.footer = True
        elif isinstance(rec, Statistics):
            scan.statistics = rec
        else:
            yield from scan.note(rec)  # index and other records are dropped there
        start = f.tell()


def _indexed(f, scan: _Scan, validate_crcs: bool) -> Iterator[Message] | None:
    """Selected messages through the file's index (mcap's SeekingReader), or None if
    the file has no usable summary (then read it with :func:`_linear`)."""
    _check_magic(f, scan.path)
    size = os.fstat(f.fileno()).st_size
    reader = make_reader(f, validate_crcs=validate_crcs)
    try:
        summary = reader.get_summary()
        f.seek(size - _FOOTER - 8)
        footer = next(StreamReader(f, skip_magic=True).records)
        de = os.pread(f.fileno(), 13, footer.summary_start - 13)  # DataEnd: opcode, length 4, its CRC
    except Exception:  # noqa: BLE001 - no footer or summary: the linear pass handles (and names) it
        return None
    if not (summary and summary.statistics and summary.chunk_indexes and de[:9] == _DATA_END_HEAD):
        return None

    def check_crc(what: str, stored: int, a: int, b: int) -> None:
        if validate_crcs and stored:
            with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm, memoryview(mm) as view:
                crc = zlib.crc32(view[a:b])  # ~0.1 s for 80 MB, no copy
            if crc != stored:
                raise LogFormatError(f"{scan.path}: {what} CRC mismatch (stored {stored:#010x}, computed "
                                     f"{crc:#010x}): the file is corrupted")

    check_crc("summary", footer.summary_crc, footer.summary_start, size - 8 - 4)  # before trusting its offsets
    for rec in (*summary.schemas.values(), *summary.channels.values()):
        list(scan.note(rec))  # register and check them
    scan.metadata = list(reader.iter_metadata())
    scan.footer, scan.statistics, scan.chunks = True, summary.statistics, len(summary.chunk_indexes)
    topics = [ch.topic for cid, ch in scan.channels.items() if scan.selected[cid]]

    def messages() -> Iterator[Message]:
        try:
            for _, _, msg in reader.iter_messages(topics=topics, log_time_order=False):
                scan.message_counts[msg.channel_id] += 1
                yield msg
        except Exception as exc:  # noqa: BLE001 - find and name the chunk that failed
            for ci in summary.chunk_indexes:
                try:
                    f.seek(ci.chunk_start_offset + 9)
                    breakup_chunk(Chunk.read(ReadDataStream(f)), validate_crc=validate_crcs)
                except Exception as bad:  # noqa: BLE001
                    raise LogFormatError(f"{scan.path}: the chunk at byte {ci.chunk_start_offset} is corrupted "
                                         f"({_fault(bad)})") from exc
            raise LogFormatError(f"{scan.path}: unreadable through its index: {exc!r}") from exc
        # after the chunks, so a bad chunk is named as such; this covers the metadata records
        check_crc("data section", struct.unpack("<I", de[9:])[0], 0, footer.summary_start - 13)

    return messages()


def _run_records(scan: _Scan, required: bool = True) -> tuple[dict[str, str], dict[str, str] | None]:
    runs = [m for m in scan.metadata if m.name == RUN_RECORD]
    ends = [m for m in scan.metadata if m.name == END_RECORD]
    if not runs and not required:  # another program's log (read_log(require_run=False)): no run facts
        return {}, (dict(ends[-1].metadata) if ends else None)
    if not runs:
        raise LogFormatError(f"{scan.path}: no {RUN_RECORD!r} metadata record: not a {FORMAT} log "
                             f"(or the run was killed before it started writing)")
    run = dict(runs[0].metadata)
    fmt = run.get("format", "")
    if (fmt or required) and fmt != FORMAT and not fmt.startswith(FORMAT + "."):  # minor revisions of 1 are readable
        raise LogFormatError(f"{scan.path}: format {fmt!r} is not {FORMAT!r}")
    return run, (dict(ends[-1].metadata) if ends else None)


def _is_signal_channel(path: Path, ch: Channel, schema: Schema | None) -> bool:
    """True for a ``signals/*`` topic; LogFormatError if such a topic is not protobuf SignalBlock."""
    if not ch.topic.startswith(SIGNAL_PREFIX):
        return False
    if (schema is None or schema.name != SCHEMA_NAME or schema.encoding != SchemaEncoding.Protobuf
            or ch.message_encoding != MessageEncoding.Protobuf):
        raise LogFormatError(f"{path}: topic {ch.topic!r} is not protobuf {SCHEMA_NAME}")
    return True


# --------------------------------------------------------------------------- reading


def _join_blocks(path: Path, name: str, blocks: list[tuple[int, int, np.ndarray]]) -> tuple[int, int, np.ndarray]:
    if not blocks:
        return 0, 0, np.empty(0)
    blocks.sort(key=lambda b: b[0])  # stable: file order for equal t0
    t0, dt = blocks[0][0], blocks[0][1]
    expected = t0
    for b_t0, b_dt, v in blocks:
        if b_dt != dt:
            raise LogFormatError(f"{path}: {name}: sample period changes from {dt} to {b_dt} ns "
                                 f"at t0 = {b_t0} ns")
        if b_t0 != expected:
            kind = "gap" if b_t0 > expected else "overlap"
            raise LogFormatError(f"{path}: {name}: {kind} of {abs(b_t0 - expected)} ns "
                                 f"({abs(b_t0 - expected) / dt:g} samples) before the block at t0 = {b_t0} ns "
                                 f"(expected {expected} ns): blocks are not contiguous")
        expected = b_t0 + v.size * dt
    values = np.concatenate([b[2] for b in blocks])
    return t0, dt, values


def read_log(path, channels: Sequence[str] | None = None, validate_crcs: bool = True, *,
             require_run: bool = True) -> SignalLog:
    """Read a ``railvib-signals/1`` MCAP log (complete, partial or truncated).

    A complete file is read through its index (``mcap``'s seeking reader), a
    file without a usable footer and summary (a killed run's ``.part``, a
    truncated file) in one linear pass (``mcap``'s stream reader) that ends at
    the first record cut by the end of the file: the complete chunks before it
    are returned with ``partial=True``. Every chunk read, the data section and
    (indexed) the summary are CRC-checked, the message counts checked against
    the Statistics record, the sample counts against ``run_end``.

    Parameters
    ----------
    path : str or os.PathLike
        The ``.mcap`` (or ``.mcap.part``) file.
    channels : sequence of str, optional
        Channels to return (default: every ``signals/*`` topic). Through the
        index only the chunks holding them are read.
    validate_crcs : bool, optional
        Check the CRC-32s (default True, ~10 % of the read time). Never switch it
        off for analysis: without it a flipped bit comes back as silently wrong
        data. It exists to salvage what is left of a file known to be corrupted.
    require_run : bool, optional
        True (default): the file must hold a ``run`` record with the format
        version. False: also read a file written by another program that
        follows the signal-topic rules of ``docs/mcap-format.md`` but has no
        ``run`` record (or one without ``format``); its metadata are then
        empty (or that record). See :mod:`timesim.importer`.

    Returns
    -------
    SignalLog
        Metadata and signals.

    Raises
    ------
    LogFormatError
        The file is not a ``railvib-signals/1`` MCAP file, a CRC does not match,
        a complete record cannot be decoded, or a channel's blocks are not
        contiguous (gap, overlap or a changed period).
    ValueError
        A requested channel is not in the file.
    """
    path = Path(path)
    want = None if channels is None else set(channels)

    def select(ch: Channel, schema: Schema | None) -> bool:
        return (_is_signal_channel(path, ch, schema)
                and (want is None or ch.topic[len(SIGNAL_PREFIX):] in want))

    scan = _Scan(path, select=select)
    blocks: dict[int, list[tuple[int, int, np.ndarray]]] = {}
    with open(path, "rb") as f:
        records = _indexed(f, scan, validate_crcs)
        if records is None:
            records = (r for r in _linear(f, scan, validate_crcs, stop_on_bad_chunk=False) if isinstance(r, Message))
        for rec in records:
            try:
                block = decode_block(rec.data)
            except ValueError as exc:
                raise LogFormatError(f"{path}: {scan.channels[rec.channel_id].topic}: undecodable block at "
                                     f"log time {rec.log_time} ns") from exc
            if block[0] != rec.log_time:
                raise LogFormatError(f"{path}: {scan.channels[rec.channel_id].topic}: block t0_ns = "
                                     f"{block[0]} != message log_time {rec.log_time}")
            blocks.setdefault(rec.channel_id, []).append(block)
    run, end = _run_records(scan, require_run)

    sig_chans = {cid: ch for cid, ch in scan.channels.items()
                 if _is_signal_channel(path, ch, scan.schemas.get(ch.schema_id))}
    names = {ch.topic[len(SIGNAL_PREFIX):]: cid for cid, ch in sig_chans.items()}
    if want is not None:
        missing = [c for c in channels if c not in names]
        if missing:
            raise ValueError(f"{path}: channels {missing} not in the file{suggest(missing[0], names)} "
                             f"(has: {', '.join(names)})")
        order = [c for c in names if c in want]
    else:
        order = list(names)

    partial = not scan.footer or end is None or end.get("status") != "complete"
    reason = ""
    if partial:
        reason = (scan.stopped or ("no footer" if not scan.footer else "")
                  or ("no run_end record" if end is None else f"run_end status = {end.get('status')!r}"))
    if scan.footer and not scan.stopped and scan.statistics is not None:
        stat = scan.statistics.channel_message_counts
        for cid in (c for c, sel in scan.selected.items() if sel):
            if stat.get(cid, 0) != scan.message_counts[cid]:
                raise LogFormatError(f"{path}: {scan.channels[cid].topic}: {scan.message_counts[cid]} messages "
                                     f"read, the statistics record says {stat.get(cid, 0)}")

    signals = {}
    units = {}
    for name in order:
        cid = names[name]
        meta = sig_chans[cid].metadata
        t0, dt, values = _join_blocks(path, name, blocks.get(cid, []))
        values.flags.writeable = False
        if end is not None and f"samples.{name}" in end and int(end[f"samples.{name}"]) != values.size:
            # run_end is written after the last message, so its counts hold whenever it is present
            raise LogFormatError(f"{path}: {name}: {values.size} samples read, run_end says "
                                 f"{end[f'samples.{name}']}")
        units[name] = meta.get("unit", "")
        signals[name] = Signal(name, t0, dt, values, units[name], meta.get("quantity", ""))
    return SignalLog(path=path, metadata=MappingProxyType(run),
                     end=None if end is None else MappingProxyType(end), partial=partial, reason=reason,
                     channels=tuple(order), units=MappingProxyType(units), signals=MappingProxyType(signals))


# --------------------------------------------------------------------------- recovery


@dataclass(frozen=True)
class RecoveryReport:
    """What :func:`recover` salvaged.

    Attributes
    ----------
    source : pathlib.Path
        The damaged input file.
    path : pathlib.Path
        The rebuilt, indexed file.
    messages : mapping of str to int
        Topic -> messages recovered (signal blocks and preview samples).
    samples : mapping of str to int
        Channel -> samples recovered.
    end_ns : mapping of str to int
        Channel -> time just after its last recovered sample [ns].
    chunks : int
        Complete chunks recovered.
    stopped : str
        Why the scan ended ("" if the input reached its footer).
    """

    source: Path
    path: Path
    messages: Mapping[str, int]
    samples: Mapping[str, int]
    end_ns: Mapping[str, int]
    chunks: int
    stopped: str

    @property
    def last_time_ns(self) -> int:
        """Time up to which every channel is complete [ns]: min of :attr:`end_ns` (0 if none)."""
        return min(self.end_ns.values(), default=0)


def recover(part_path, out_path=None) -> RecoveryReport:
    """Rebuild a valid, indexed log from the complete chunks of a partial or truncated file.

    A linear scan with ``mcap``'s stream reader (the input needs neither footer
    nor index; no ``mcap`` reader recovers a cut file by itself) copies the
    ``run`` record (and any other metadata except ``run_end``), the schemas,
    the channels and every message of every complete chunk whose CRC matches,
    in file order, into a new file with a full summary section, and adds a
    ``run_end`` record with ``status = "recovered"``, ``wall_recovered``,
    ``recovered_from``, ``stopped`` and ``samples.<channel>`` (plus
    ``original_status`` if the input had a ``run_end``). The scan stops at the
    first record cut by the end of the file or the first corrupted chunk, so the
    recovered signals are always a contiguous prefix. The output is written to
    a temporary file and renamed into place; the input is left untouched.

    Parameters
    ----------
    part_path : str or os.PathLike
        The damaged file, e.g. ``RUN.mcap.part``.
    out_path : str or os.PathLike, optional
        Output file. Default: ``part_path`` without ``.part``, or
        ``<stem>.recovered.mcap`` if the input does not end in ``.part``.

    Returns
    -------
    RecoveryReport
        Per-topic message counts, per-channel sample counts and end times.

    Raises
    ------
    LogFormatError
        If the input is not an MCAP file or holds no ``run`` record.
    ValueError
        If ``out_path`` is the input file.
    """
    src = Path(part_path)
    out = Path(out_path) if out_path is not None else (
        src.with_name(src.name[:-5]) if src.name.endswith(".part") else src.with_name(src.stem + ".recovered.mcap"))
    if out.resolve() == src.resolve():
        raise ValueError(f"recover: the output {out} is the input file")
    scan = _Scan(src)
    if out.is_dir():
        raise IsADirectoryError(errno.EISDIR, "is a folder; the recovered log file goes here", str(out))
    fd, tmp_name = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".tmp")
    os.fchmod(fd, user_file_mode())  # mkstemp makes 0600; the log is the user's like any other output
    tmp = Path(tmp_name)
    try:
        with open(fd, "wb", buffering=0) as fo, open(src, "rb") as f:
            w = _mcap_writer(fo, DEFAULT_CHUNK_SIZE, CompressionType.ZSTD)
            schema_ids: dict[int, int] = {}
            chan_ids: dict[int, int] = {}
            messages: Counter = Counter()
            samples: dict[str, int] = {}
            end_ns: dict[str, int] = {}
            original_end = None
            for rec in _linear(f, scan, validate_crcs=True, stop_on_bad_chunk=True):
                if isinstance(rec, Metadata):
                    if rec.name == END_RECORD:
                        original_end = dict(rec.metadata)
                    else:
                        w.add_metadata(rec.name, dict(rec.metadata))
                elif isinstance(rec, Schema):
                    schema_ids[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                elif isinstance(rec, Channel):
                    chan_ids[rec.id] = w.register_channel(rec.topic, rec.message_encoding,
                                                          schema_ids.get(rec.schema_id, 0), dict(rec.metadata))
                    if _is_signal_channel(src, rec, scan.schemas.get(rec.schema_id)):
                        samples[rec.topic[len(SIGNAL_PREFIX):]] = 0
                elif isinstance(rec, Message):
                    ch = scan.channels[rec.channel_id]
                    w.add_message(chan_ids[rec.channel_id], log_time=rec.log_time, data=rec.data,
                                  publish_time=rec.publish_time, sequence=rec.sequence)
                    messages[ch.topic] += 1
                    name = ch.topic[len(SIGNAL_PREFIX):]
                    if name in samples:
                        t0, dt, v = decode_block(rec.data)
                        samples[name] += v.size
                        end_ns[name] = t0 + v.size * dt
            _run_records(scan)  # raises if there is no run record
            if not any(samples.values()):
                raise LogFormatError(f"{src}: nothing could be recovered: no complete chunk holds a signal sample "
                                     f"({scan.chunks} complete chunks; {scan.stopped or 'end of file'}); the run "
                                     f"was cut before its first chunk was written")
            end = {"status": "recovered", "wall_recovered": _now(), "format": FORMAT,
                   "recovered_from": src.name, "stopped": scan.stopped or "complete input",
                   **({"original_status": original_end.get("status", "")} if original_end else {}),
                   **{f"samples.{n}": str(k) for n, k in samples.items()}}
            _finish(w, fo, end)
        os.replace(tmp, out)
        _fsync_dir(out.parent)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return RecoveryReport(source=src, path=out, messages=MappingProxyType(dict(messages)),
                          samples=MappingProxyType(samples), end_ns=MappingProxyType(end_ns),
                          chunks=scan.chunks, stopped=scan.stopped)
