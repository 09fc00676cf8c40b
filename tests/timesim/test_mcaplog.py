"""The ``railvib-signals/1`` MCAP log (timesim.mcaplog): round trip, atomicity, recovery, CRCs.

Oracles independent of our reader are used where they exist: the plain
``mcap`` reader with the generic ``mcap_protobuf`` decoder (schema embedded in
the file), protobuf's own serializer, the chunk index of the intact file for
"which chunks lie wholly before a cut", and ``rerun mcap info/check``.
"""

from __future__ import annotations

import json
import shutil
import sys
import subprocess
import tracemalloc
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Chunk, Message, Metadata
from mcap.stream_reader import CRCValidationError, StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory

from timesim.mcaplog import (
    END_RECORD, FORMAT, RUN_RECORD, SCHEMA_NAME, LogFormatError, SignalLogWriter, encode_block,
    read_log, recover, seconds_to_ns, signal_block_class, signal_block_schema,
)

CH = ("carbody.bounce.acc", "carbody.pitch.acc", "contact1.force", "rail1.disp", "wheelset2.bounce.vel")
DT = 500_000  # 2 kHz
RUN_META = {"mode": "fixed", "speed_kmh": "250", "seed": "1", "system_toml": "[vehicle]\nshare = 0.5\n"}


def _bits(a) -> np.ndarray:
    return np.asarray(a, dtype=np.float64).view(np.uint64)


def _data(n_blocks: int, block: int, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    return {c: rng.standard_normal(n_blocks * block) * 10.0 ** i for i, c in enumerate(CH)}


def _write(path: Path, data: dict[str, np.ndarray], block: int, **kw) -> Path:
    n = len(next(iter(data.values())))
    with SignalLogWriter(path, list(data), RUN_META, **kw) as w:
        for k in range(n // block):
            w.write_blocks(k * block * DT, DT, {c: v[k * block:(k + 1) * block] for c, v in data.items()})
    return path


def _generic_messages(path: Path):
    """(topic, log_time, publish_time, raw bytes, decoded) for every message, via the plain mcap reader."""
    factory = DecoderFactory()
    out = []
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f, validate_crcs=True).iter_messages(log_time_order=False):
            decoded = (json.loads(message.data) if channel.message_encoding == "json"
                       else factory.decoder_for(channel.message_encoding, schema)(message.data))
            out.append((channel.topic, message.log_time, message.publish_time, message.data, decoded))
    return out


def _messages_in_chunks_before(path: Path, cut: int) -> Counter:
    """Signal messages per topic in the chunks that lie wholly before byte ``cut`` (intact file's index)."""
    counts: Counter = Counter()
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
        for ci in summary.chunk_indexes:
            if ci.chunk_start_offset + ci.chunk_length <= cut:
                f.seek(ci.chunk_start_offset + 9)
                for rec in breakup_chunk(Chunk.read(ReadDataStream(f)), validate_crc=True):
                    if isinstance(rec, Message):
                        topic = summary.channels[rec.channel_id].topic
                        if topic.startswith("signals/"):
                            counts[topic] += 1
    return counts


# --------------------------------------------------------------------------- round trip


def test_round_trip_bit_exact_with_exact_integer_times(tmp_path):
    special = np.array([1e-300, -0.0, 0.0, 5e-324, -1.7976931348623157e308, 1e300, np.inf, -np.inf, np.nan, 1 / 3])
    bits = _bits(special).copy()
    bits[-2] = 0x7FF8_0000_0001_2345  # a NaN with a payload must survive too
    special = bits.view(np.float64)
    dt = 333_333  # 1/3 ms rounded: not a divisor of 1e9
    t0 = 10**12 + 7  # 1000 s + 7 ns
    sizes = [1, 7, len(special), 1000, 3, 250]
    rng = np.random.default_rng(3)
    blocks = [special if n == len(special) else rng.standard_normal(n) * 1e-6 for n in sizes]
    path = tmp_path / "rt.mcap"
    with SignalLogWriter(path, ["contact2.force", "bogie1.pitch.vel"], RUN_META, chunk_size=4096) as w:
        t = t0
        for b in blocks:
            w.write_block("contact2.force", t, dt, b)
            w.write_block("bogie1.pitch.vel", t, dt, -b)
            t += b.size * dt
        assert w.samples_written("contact2.force") == sum(sizes)
    assert path.exists() and not w.part_path.exists()

    log = read_log(path)
    assert not log.partial and log.reason == ""
    assert log.channels == ("contact2.force", "bogie1.pitch.vel")
    s = log.signal("contact2.force")
    expected = np.concatenate(blocks)
    assert np.array_equal(_bits(s.values), _bits(expected))
    assert np.array_equal(_bits(log.signal("bogie1.pitch.vel").values), _bits(-expected))
    assert (s.t0_ns, s.dt_ns, len(s)) == (t0, dt, sum(sizes))
    k = np.arange(sum(sizes))
    assert np.array_equal(s.time_ns(), t0 + k * dt)  # exact: integer arithmetic
    assert int(s.time_ns()[-1]) == t0 + (sum(sizes) - 1) * dt
    assert s.end_ns == t0 + sum(sizes) * dt
    assert np.array_equal(log.time("contact2.force"), (t0 + k * dt) / 1e9)
    assert s.fs_hz == 1e9 / 333_333
    assert not s.values.flags.writeable
    # metadata: the caller's run record plus the format, and the end record
    assert {k: log.metadata[k] for k in RUN_META} == RUN_META
    assert log.metadata["format"] == FORMAT and "wall_start" in log.metadata
    assert log.end["status"] == "complete" and "wall_end" in log.end
    assert log.end["samples.contact2.force"] == str(sum(sizes))
    assert dict(log.units) == {"contact2.force": "N", "bogie1.pitch.vel": "rad/s"}
    assert (s.unit, s.quantity) == ("N", "force")
    # channel metadata as any MCAP reader sees it
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    meta = {c.topic: c.metadata for c in summary.channels.values()}
    assert meta["signals/bogie1.pitch.vel"] == {"channel": "bogie1.pitch.vel", "unit": "rad/s",
                                                "quantity": "vel", "group": "bogie1"}
    assert meta["signals/contact2.force"]["quantity"] == "force"
    # channel subset
    sub = read_log(path, channels=["bogie1.pitch.vel"])
    assert sub.channels == ("bogie1.pitch.vel",)
    with pytest.raises(ValueError, match="rail1.disp"):
        read_log(path, channels=["rail1.disp"])


def test_schema_is_embedded_and_generic_decoder_reads_the_blocks(tmp_path):
    data = _data(6, 100)
    path = _write(tmp_path / "g.mcap", data, 100, preview_decimation=10)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    schemas = {c.topic: summary.schemas[c.schema_id] for c in summary.channels.values()}
    s = schemas["signals/contact1.force"]
    assert (s.name, s.encoding) == (SCHEMA_NAME, "protobuf")
    assert s.data == signal_block_schema()
    values: dict[str, list] = {}
    for topic, log_time, publish_time, _, decoded in _generic_messages(path):
        if topic.startswith("signals/"):
            assert type(decoded).DESCRIPTOR.full_name == SCHEMA_NAME
            assert type(decoded) is not signal_block_class()  # built from the embedded schema
            assert log_time == publish_time == decoded.t0_ns and decoded.dt_ns == DT
            values.setdefault(topic[len("signals/"):], []).append((decoded.t0_ns, list(decoded.values)))
    for c, v in data.items():
        t0s = [t for t, _ in values[c]]
        assert t0s == [k * 100 * DT for k in range(6)]
        assert np.array_equal(np.concatenate([x for _, x in values[c]]), v)


@pytest.mark.parametrize("t0, dt, values", [
    (0, 1, []), (0, 500_000, [1.0, -0.0]), (2**62 + 1, 333_333, [1e-300, 3.5]), (123, 0, [7.0] * 300),
])
def test_encode_block_is_byte_identical_to_protobuf(t0, dt, values):
    cls = signal_block_class()
    ref = cls(t0_ns=t0, dt_ns=dt, values=values).SerializeToString()
    assert encode_block(t0, dt, np.array(values, dtype=float)) == ref


def test_seconds_to_ns_is_exact_where_int_truncates():
    assert int(0.0157 * 1e9) == 15_699_999  # the trap
    assert seconds_to_ns(0.0157) == 15_700_000
    assert int(1291 * 1e-4 * 1e9) == 129_099_999  # and t = k * dt in float seconds
    assert seconds_to_ns(0.0003) == 300_000
    assert seconds_to_ns(2e-4) == 200_000
    assert seconds_to_ns(1 / 3000) == 333_333
    assert seconds_to_ns(60.0) == 60 * 10**9


def test_preview_topics_are_json_window_means_for_foxglove(tmp_path):
    rng = np.random.default_rng(1)
    n, block, dec = 70, 7, 4  # windows straddle block boundaries
    data = {"carbody.bounce.acc": rng.standard_normal(n), "carbody.pitch.acc": rng.standard_normal(n),
            "contact1.force": rng.standard_normal(n)}
    data["contact1.force"][9] = np.nan  # a non-finite sample becomes null, never invalid JSON
    path = _write(tmp_path / "p.mcap", data, block, preview_decimation=dec)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    chans = {c.topic: c for c in summary.channels.values()}
    assert {t for t in chans if t.startswith("preview/")} == {"preview/carbody", "preview/contact"}
    pc = chans["preview/carbody"]
    assert pc.message_encoding == "json" and summary.schemas[pc.schema_id].encoding == "jsonschema"
    assert pc.metadata["decimation"] == "4" and pc.metadata["method"] == "mean"
    schema = json.loads(summary.schemas[pc.schema_id].data)
    assert set(schema["properties"]) == {"t", "carbody"}
    msgs = [(t, d) for topic, t, _, _, d in _generic_messages(path) if topic == "preview/carbody"]
    m = n // dec
    assert len(msgs) == m
    centre = np.arange(m) * dec * DT + ((dec - 1) * DT) // 2
    assert [t for t, _ in msgs] == centre.tolist()
    assert [d["t"] for _, d in msgs] == (centre / 1e9).tolist()
    means = data["carbody.bounce.acc"][:m * dec].reshape(m, dec).mean(axis=1)
    assert np.allclose([d["carbody"]["bounce"]["acc"] for _, d in msgs], means, rtol=1e-15, atol=0)
    contact = [json.loads(raw) for topic, _, _, raw, _ in _generic_messages(path) if topic == "preview/contact"]
    assert contact[2]["contact1"]["force"] is None  # window 8..11 holds the NaN
    assert all(c["contact1"]["force"] is not None for i, c in enumerate(contact) if i != 2)


def test_run_record_precedes_first_message_and_run_end_follows_last(tmp_path):
    path = _write(tmp_path / "o.mcap", _data(20, 100), 100, chunk_size=4096)
    order = []
    with open(path, "rb") as f:
        for rec in StreamReader(f, emit_chunks=True).records:
            if isinstance(rec, Metadata):
                order.append(rec.name)
            elif isinstance(rec, (Chunk, Message)):
                order.append("data")
    assert order[0] == RUN_RECORD and order[-1] == END_RECORD
    assert order.count("data") > 5 and order.count(RUN_RECORD) == order.count(END_RECORD) == 1


# --------------------------------------------------------------------------- atomicity, recovery


def test_exception_in_with_leaves_only_a_recoverable_part_file(tmp_path):
    path = tmp_path / "run.mcap"
    data = _data(40, 50)
    with pytest.raises(RuntimeError, match="solver blew up"):
        with SignalLogWriter(path, CH, RUN_META, chunk_size=2048, preview_decimation=5) as w:
            for k in range(40):
                w.write_blocks(k * 50 * DT, DT, {c: v[k * 50:(k + 1) * 50] for c, v in data.items()})
            w.write_block("rail1.disp", 2000 * DT, DT, [42.0])  # a tiny block: still in the open chunk
            raise RuntimeError("solver blew up")
    assert not path.exists()
    part = w.part_path
    assert part.exists() and part.name == "run.mcap.part"
    log = read_log(part)  # footer-less: linear scan
    assert log.partial and log.end is None and "footer" in log.reason
    data["rail1.disp"] = np.r_[data["rail1.disp"], 42.0]
    for c, v in data.items():  # abort() wrote the open chunk, so nothing was lost
        assert np.array_equal(log.signal(c).values, v)
    with open(part, "rb") as f:  # the plain mcap reader cannot (no footer): a misleading length error
        with pytest.raises(McapError, match="exceeds limit"):
            list(make_reader(f).iter_messages())

    report = recover(part)
    assert report.path == path and path.exists() and part.exists()
    assert report.samples == {c: 2001 if c == "rail1.disp" else 2000 for c in CH}
    assert report.messages[f"signals/{CH[0]}"] == 40 and report.messages["preview/carbody"] == 400
    assert report.last_time_ns == 2000 * DT and report.end_ns["rail1.disp"] == 2001 * DT and report.chunks > 10
    rec = read_log(path)
    assert rec.partial and rec.end["status"] == "recovered" and rec.end["samples.rail1.disp"] == "2001"
    assert {k: rec.metadata[k] for k in RUN_META} == RUN_META
    for c, v in data.items():
        assert np.array_equal(rec.signal(c).values, v)
    with open(path, "rb") as f:  # the rebuilt file is indexed
        summary = make_reader(f, validate_crcs=True).get_summary()
    assert summary is not None and len(summary.chunk_indexes) > 0 and summary.statistics.message_count > 0


def test_killed_writer_loses_at_most_the_chunk_in_memory(tmp_path):
    path = tmp_path / "k.mcap"
    block, chunk = 100, 8192
    data = _data(60, block)
    w = SignalLogWriter(path, CH, RUN_META, chunk_size=chunk)
    snapshot = tmp_path / "killed.mcap.part"
    for k in range(60):
        w.write_blocks(k * block * DT, DT, {c: v[k * block:(k + 1) * block] for c, v in data.items()})
        if k == 44:  # what a SIGKILL would leave on disk now: the bytes written so far
            shutil.copyfile(w.part_path, snapshot)
    w.abort()
    report = recover(snapshot)
    # one write_blocks call is ~5 x 850 B; the chunk in memory holds <= chunk_size + one message
    lost_calls_max = -(-(chunk + 900) // (len(CH) * 800)) + 1
    for c, v in data.items():
        n = report.samples[c]
        assert (45 - lost_calls_max) * block <= n <= 45 * block
        assert np.array_equal(read_log(report.path).signal(c).values, v[:n])


@pytest.fixture(scope="module")
def intact(tmp_path_factory):
    """A complete file with many small chunks, and its data."""
    data = _data(60, 50, seed=7)
    path = _write(tmp_path_factory.mktemp("intact") / "intact.mcap", data, 50, chunk_size=3000,
                  preview_decimation=10)
    return path, data


@pytest.mark.parametrize("where", ["50%", "90%", "footer removed", "last byte removed", "intact"])
def test_truncated_file_recovers_every_complete_chunk(intact, tmp_path, where):
    src, data = intact
    raw = src.read_bytes()
    cut = {"50%": len(raw) // 2, "90%": len(raw) * 9 // 10, "footer removed": len(raw) - 8 - 29,
           "last byte removed": len(raw) - 1, "intact": len(raw)}[where]
    bad = tmp_path / "t.mcap.part"
    bad.write_bytes(raw[:cut])
    expected = _messages_in_chunks_before(src, cut)
    in_data = where in ("50%", "90%")
    assert (sum(expected.values()) < 60 * len(CH)) == in_data  # a cut in the data loses chunks

    report = recover(bad, tmp_path / "fixed.mcap")
    for c, v in data.items():
        topic = f"signals/{c}"
        assert report.messages.get(topic, 0) >= expected[topic]
        assert report.samples[c] == 50 * report.messages.get(topic, 0)
    fixed = read_log(report.path)
    direct = read_log(bad)  # reading the damaged file itself gives the same prefix
    assert direct.partial == (where != "intact") and fixed.partial
    for c, v in data.items():
        n = report.samples[c]
        assert np.array_equal(fixed.signal(c).values, v[:n])
        assert np.array_equal(direct.signal(c).values, v[:n])
    if in_data:
        assert "truncated" in report.stopped and "truncated" in direct.reason
        assert fixed.end["stopped"] == report.stopped
    else:  # the cut is after the data section: nothing is lost
        assert all(report.samples[c] == 3000 for c in CH)
        assert (report.stopped == "") == (where == "intact")


def test_recover_needs_an_mcap_with_a_run_record(tmp_path):
    junk = tmp_path / "junk.mcap.part"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(LogFormatError, match="junk.mcap.part.*not an MCAP"):
        recover(junk)
    assert not (tmp_path / "junk.mcap").exists()
    assert [p.name for p in tmp_path.iterdir()] == ["junk.mcap.part"]  # no temp file left
    with pytest.raises(ValueError, match="is the input"):
        recover(junk, junk)


# --------------------------------------------------------------------------- CRCs


def _flip_value_bit(path: Path, value: float) -> None:
    raw = bytearray(path.read_bytes())
    needle = np.float64(value).tobytes()
    at = raw.find(needle)
    assert at > 0 and raw.find(needle, at + 1) == -1
    raw[at] ^= 0x01  # lowest mantissa bit: still a perfectly plausible number
    path.write_bytes(bytes(raw))


def test_crc_catches_a_flipped_bit_that_would_otherwise_pass_silently(tmp_path):
    data = _data(20, 100)
    data["rail1.disp"][1234] = 1234.5678
    path = _write(tmp_path / "c.mcap", data, 100, compression="none", chunk_size=4096)
    _flip_value_bit(path, 1234.5678)
    with pytest.raises(LogFormatError, match=r"c\.mcap.*CRC mismatch"):
        read_log(path)
    # Without validation the corruption comes back as data: one sample off by one ulp.
    log = read_log(path, validate_crcs=False)
    got = log.signal("rail1.disp").values
    assert np.flatnonzero(got != data["rail1.disp"]).tolist() == [1234]
    assert abs(got[1234] - 1234.5678) == np.spacing(1234.5678)
    # recover keeps the chunks before the corrupted one and stops there
    report = recover(path, tmp_path / "c_fixed.mcap")
    assert "corrupted" in report.stopped and "CRC" in report.stopped
    assert 0 < report.samples["rail1.disp"] <= 1234
    n = report.samples["rail1.disp"]
    assert np.array_equal(read_log(report.path).signal("rail1.disp").values, data["rail1.disp"][:n])


def test_crcs_outside_the_chunks_are_checked_on_the_indexed_path(tmp_path):
    """mcap's SeekingReader validates chunk CRCs only; the run record lies outside every chunk
    (only the data-section CRC covers it) and the summary carries the index read_log trusts."""
    path = _write(tmp_path / "s.mcap", _data(10, 100), 100, compression="none")
    raw = path.read_bytes()
    run_at = raw.find(b"share = 0.5")
    unit_at = raw.rfind(b"rad/s")  # the last copy: the Channel record in the summary section
    assert 0 < run_at < _footer_summary_start(raw) < unit_at
    for where, at, match in (("run", run_at + 8, "data section CRC mismatch"),
                             ("summary", unit_at, "summary CRC mismatch")):
        bad = tmp_path / f"{where}.mcap"
        corrupt = bytearray(raw)
        corrupt[at] ^= 0x01  # "0.5" -> "1.5", "rad/s" -> "sad/s": still plausible text
        bad.write_bytes(bytes(corrupt))
        with pytest.raises(LogFormatError, match=rf"{where}\.mcap: {match}"):
            read_log(bad)
    # the corrupted run record is read silently without validation: the CRC is what catches it
    assert read_log(tmp_path / "run.mcap", validate_crcs=False).metadata["system_toml"].endswith("share = 1.5\n")
    with open(tmp_path / "run.mcap", "rb") as f:  # mcap's linear reader agrees (it checks the data section)
        with pytest.raises(CRCValidationError):
            list(StreamReader(f, validate_crcs=True).records)


def _footer_summary_start(raw: bytes) -> int:
    return int.from_bytes(raw[-8 - 20:-8 - 12], "little")  # Footer: summary_start, summary_offset_start, crc


def test_corrupted_zstd_chunk_raises_log_format_error(tmp_path):
    path = _write(tmp_path / "z.mcap", _data(20, 100), 100, chunk_size=4096)
    with open(path, "rb") as f:
        ci = make_reader(f).get_summary().chunk_indexes[3]
    raw = bytearray(path.read_bytes())
    raw[ci.chunk_start_offset + ci.chunk_length // 2] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(LogFormatError, match=r"z\.mcap.*chunk at byte \d+ is corrupted"):
        read_log(path)


# --------------------------------------------------------------------------- third-party tools


_RERUN = Path(sys.executable).parent / "rerun"  # the venv's, also when its bin is not on PATH


@pytest.mark.skipif(not (_RERUN.exists() or shutil.which("rerun")), reason="no rerun CLI")
@pytest.mark.parametrize("sub", ["info", "check"])
def test_rerun_mcap_cli_accepts_written_and_recovered_files(tmp_path, sub):
    exe = str(_RERUN) if _RERUN.exists() else shutil.which("rerun")
    path = _write(tmp_path / "r.mcap", _data(10, 100), 100, preview_decimation=10)
    out = subprocess.run([exe, "mcap", sub, str(path)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "signals/contact1.force" in out.stdout and "preview/carbody" in out.stdout
    part = tmp_path / "r2.mcap.part"
    part.write_bytes(path.read_bytes()[: path.stat().st_size * 2 // 3])
    fixed = recover(part).path
    out = subprocess.run([exe, "mcap", sub, str(fixed)], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr


# --------------------------------------------------------------------------- input checks


def test_channel_names_outside_the_vocabulary_are_rejected(tmp_path):
    path = tmp_path / "n.mcap"
    with pytest.raises(ValueError, match="unknown channel 'carbody.bonce.acc'"):
        SignalLogWriter(path, ["carbody.bonce.acc"], {})
    with pytest.raises(ValueError, match="canonical form: write 'carbody.bounce.disp'"):
        SignalLogWriter(path, ["carbody.bounce"], {})
    with pytest.raises(ValueError, match="duplicate"):
        SignalLogWriter(path, ["rail1.acc", "rail1.acc"], {})
    assert list(tmp_path.iterdir()) == []  # nothing created on a rejected constructor
    with SignalLogWriter(path, ["rail1.acc"], {}) as w:
        with pytest.raises(ValueError, match="'rail2.acc' was not declared"):
            w.write_block("rail2.acc", 0, DT, [1.0])
        with pytest.raises(ValueError, match="unknown channel 'rail9.acc'"):
            w.write_block("rail9.acc", 0, DT, [1.0])


def test_non_contiguous_or_non_monotonic_block_times_are_rejected(tmp_path):
    path = tmp_path / "m.mcap"
    with SignalLogWriter(path, ["rail1.acc", "rail2.acc"], {}) as w:
        w.write_blocks(0, DT, {"rail1.acc": np.zeros(10), "rail2.acc": np.zeros(10)})
        with pytest.raises(ValueError, match=r"rail1.acc: block time t0_ns = 2500000 is non-monotonic.*"
                                             r"must start at 5000000 ns"):
            w.write_block("rail1.acc", 5 * DT, DT, np.ones(10))
        with pytest.raises(ValueError, match="t0_ns = 6000000 is gap"):
            w.write_block("rail1.acc", 12 * DT, DT, np.ones(10))
        with pytest.raises(ValueError, match="differs from this channel's sample period"):
            w.write_block("rail1.acc", 10 * DT, DT // 2, np.ones(10))
        with pytest.raises(TypeError):
            w.write_block("rail1.acc", 10 * DT * 1e-9, DT, np.ones(10))  # float seconds, not ns
        with pytest.raises(ValueError, match="need t0_ns >= 0"):
            w.write_block("rail1.acc", -DT, DT, [0.0])
        with pytest.raises(ValueError, match="different lengths"):
            w.write_blocks(10 * DT, DT, {"rail1.acc": np.ones(10), "rail2.acc": np.ones(9)})
        w.write_block("rail1.acc", 10 * DT, DT, np.ones(10))  # rail1 now ends at 20 dt, rail2 at 10 dt
        with pytest.raises(ValueError, match="rail2.acc: block time t0_ns = 10000000 is gap"):
            w.write_blocks(20 * DT, DT, {"rail1.acc": np.full(10, 9.0), "rail2.acc": np.full(10, 9.0)})
        w.write_block("rail2.acc", 10 * DT, DT, np.ones(10))  # rail1's 9.0 block above was not written
        w.write_blocks(20 * DT, DT, {"rail1.acc": np.full(10, 2.0), "rail2.acc": np.full(10, 2.0)})
    log = read_log(path)  # only the accepted blocks, contiguous
    assert np.array_equal(log.signal("rail1.acc").values, np.r_[np.zeros(10), np.ones(10), np.full(10, 2.0)])
    assert np.array_equal(log.signal("rail2.acc").values, np.r_[np.zeros(10), np.ones(10), np.full(10, 2.0)])


def test_metadata_must_be_str_and_reserved_keys_are_protected(tmp_path):
    with pytest.raises(ValueError, match=r"metadata\['seed'\] = 1: MCAP metadata values must be str"):
        SignalLogWriter(tmp_path / "a.mcap", ["rail1.acc"], {"seed": 1})
    with pytest.raises(ValueError, match="reserved"):
        SignalLogWriter(tmp_path / "a.mcap", ["rail1.acc"], {"format": "other/2"})
    w = SignalLogWriter(tmp_path / "a.mcap", ["rail1.acc"], {"wall_start": "then"})
    w.write_block("rail1.acc", 0, DT, [1.0, 2.0])
    with pytest.raises(ValueError, match="reserved"):
        w.close({"status": "fine"})
    w.close({"wall_seconds": "0.5"})
    log = read_log(tmp_path / "a.mcap")
    assert log.metadata["wall_start"] == "then" and log.end["wall_seconds"] == "0.5"
    assert w.close() == tmp_path / "a.mcap"  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        w.write_block("rail1.acc", 2 * DT, DT, [3.0])


def test_existing_part_file_is_never_overwritten(tmp_path):
    path = tmp_path / "x.mcap"
    (tmp_path / "x.mcap.part").write_bytes(b"data of a killed run")
    with pytest.raises(FileExistsError, match="recover"):
        SignalLogWriter(path, ["rail1.acc"], {})
    assert (tmp_path / "x.mcap.part").read_bytes() == b"data of a killed run"


def test_reader_rejects_gaps_foreign_files_and_other_formats(tmp_path):
    def handmade(name, blocks, fmt=FORMAT, with_run=True):
        p = tmp_path / name
        with open(p, "wb") as f:
            w = Writer(f)
            w.start()
            if with_run:
                w.add_metadata(RUN_RECORD, {"format": fmt})
            sid = w.register_schema(SCHEMA_NAME, "protobuf", signal_block_schema())
            cid = w.register_channel("signals/rail1.acc", "protobuf", sid, {"unit": "m/s^2"})
            for t0, v in blocks:
                w.add_message(cid, log_time=t0, data=encode_block(t0, DT, np.array(v)), publish_time=t0)
            w.finish()
        return p

    with pytest.raises(LogFormatError, match=r"gap\.mcap: rail1\.acc: gap of 500000 ns \(1 samples\)"):
        read_log(handmade("gap.mcap", [(0, [1.0, 2.0]), (3 * DT, [3.0])]))
    with pytest.raises(LogFormatError, match="overlap"):
        read_log(handmade("ovl.mcap", [(0, [1.0, 2.0]), (DT, [3.0])]))
    ok = read_log(handmade("ok.mcap", [(2 * DT, [3.0]), (0, [1.0, 2.0])]))  # blocks ordered by t0
    assert ok.signal("rail1.acc").values.tolist() == [1.0, 2.0, 3.0] and ok.partial  # no run_end
    with pytest.raises(LogFormatError, match="no 'run' metadata record"):
        read_log(handmade("norun.mcap", [(0, [1.0])], with_run=False))
    with pytest.raises(LogFormatError, match="format 'railvib-signals/2'"):
        read_log(handmade("v2.mcap", [(0, [1.0])], fmt="railvib-signals/2"))
    (tmp_path / "text.mcap").write_text("hello")
    with pytest.raises(LogFormatError, match="not an MCAP file"):
        read_log(tmp_path / "text.mcap")


# --------------------------------------------------------------------------- determinism, memory


def test_same_inputs_give_identical_signal_data(tmp_path):
    data = _data(12, 100, seed=5)
    a = _write(tmp_path / "a.mcap", data, 100, preview_decimation=8)
    b = _write(tmp_path / "b.mcap", data, 100, preview_decimation=8)
    assert a.read_bytes() != b.read_bytes()  # wall times differ...
    strip = lambda m: [(t, lt, pt, raw) for t, lt, pt, raw, _ in m]
    assert strip(_generic_messages(a)) == strip(_generic_messages(b))  # ...every message does not
    la, lb = read_log(a), read_log(b)
    for c in CH:
        assert np.array_equal(_bits(la.signal(c).values), _bits(lb.signal(c).values))
    wall = {"wall_start", "wall_end"}
    assert {k: v for k, v in la.metadata.items() if k not in wall} == {k: v for k, v in lb.metadata.items() if k not in wall}


def test_writer_memory_does_not_grow_with_duration(tmp_path):
    block = np.random.default_rng(0).standard_normal(1000)

    def peak(n_blocks: int, name: str) -> int:
        tracemalloc.start()
        with SignalLogWriter(tmp_path / name, CH, {}, chunk_size=64 * 1024) as w:
            for k in range(n_blocks):
                w.write_blocks(k * 1000 * DT, DT, {c: block for c in CH})
        _, top = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        return top

    short, long = peak(50, "short.mcap"), peak(400, "long.mcap")  # 8x the data (2 MB vs 16 MB)
    assert long < 1.5 * short + 200_000, (short, long)


def test_signal_and_preview_messages_lie_in_separate_chunks(tmp_path):
    """With a preview, no chunk mixes signal blocks and preview messages, so a reader of the
    signals skips the preview chunks through the index; the data read back are unchanged."""
    from mcap.reader import make_reader

    data = _data(12, 500)
    path = _write(tmp_path / "p.mcap", data, 500, preview_decimation=10)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    sig = {cid for cid, ch in summary.channels.items() if ch.topic.startswith("signals/")}
    kinds = [(bool(set(ci.message_index_offsets) & sig), bool(set(ci.message_index_offsets) - sig))
             for ci in summary.chunk_indexes]
    assert (True, False) in kinds and (False, True) in kinds  # both kinds of chunk exist
    assert (True, True) not in kinds, "a chunk holds signal and preview messages"
    log = read_log(path)
    for c, v in data.items():
        assert np.array_equal(log.signals[c].values, v)


@pytest.mark.parametrize("chunk_size", [1 << 20, 300])
def test_fast_message_adder_writes_the_bytes_of_mcaps_add_message(chunk_size):
    """The preview's message adder (issue 19) writes the same file as mcap's ``Writer.add_message``, byte for
    byte: statistics, chunk message indices and records, also when a chunk fills in the middle of a batch
    (300 B chunks: a chunk every few messages); messages on several channels, out of time order."""
    import io

    from timesim.mcaplog import _mcap_writer, _message_adder

    rng = np.random.default_rng(19)
    msgs = [(int(c), int(t), rng.bytes(int(n)), int(s)) for c, t, n, s in
            zip(rng.integers(0, 3, 200), rng.integers(0, 10**12, 200), rng.integers(0, 120, 200),
                rng.integers(0, 2**32, 200))]
    files = []
    for fast in (False, True):
        f = io.BytesIO()
        w = _mcap_writer(f, chunk_size, CompressionType.NONE)
        sid = w.register_schema("s", "jsonschema", b"{}")
        ids = [w.register_channel(f"c{i}", "json", sid) for i in range(3)]
        add = _message_adder(w) if fast else w.add_message
        assert (add == w.add_message) is not fast  # mcap 1.x's Writer: the fast path is taken
        for c, t, data, s in msgs:
            add(ids[c], t, data, t + 1, s)
        w.flush()
        for c, t, data, s in msgs[:5]:  # and after a flush, into a new chunk
            add(ids[c], t, data, t, s)
        w.finish()
        files.append(f.getvalue())
    assert files[0] == files[1]
    assert len(files[0]) > 200 * 22
