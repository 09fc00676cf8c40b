"""summary.json's typed model (verify/summary.py) and its JSON Schema (docs/summary.schema.json).

Real outputs, not hand-made ones: a 2 s fixed-only ``verify run`` (simulate, compare, finish: the
writer's own summary.json) and one task of a small campaign (its per-task result shares the channel,
Welch, transfer and lines records). Both must validate against the shipped schema, read back into the
records and be written again byte for byte. Broken copies of the real summary must fail, each with a
message that names the field.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import typing
from pathlib import Path

import jsonschema
import pytest

from verify import summary as sm

SCHEMA_FILE = Path(__file__).resolve().parents[2] / "docs" / "summary.schema.json"
CHANNELS = '["contact1.force", "carbody.bounce.acc", "bogie1.bounce.acc", "wheelset1.bounce.acc", "rail1.acc"]'


def _schema() -> dict:
    return json.loads(SCHEMA_FILE.read_text())


def _errors(d, ref: str | None = None) -> list[str]:
    """Schema violations of ``d`` (against ``#/$defs/<ref>`` when given), each as ``key/path: message``."""
    schema = _schema()
    if ref is not None:
        schema = {"$schema": schema["$schema"], "$defs": schema["$defs"], "$ref": f"#/$defs/{ref}"}
    v = jsonschema.Draft202012Validator(schema)
    return ["/".join(str(p) for p in e.absolute_path) + ": " + e.message for e in v.iter_errors(d)]


def _dumps(d) -> str:
    return json.dumps(d, indent=1, allow_nan=True)  # as pipeline.write_outputs has always written


# --------------------------------------------------------------------------- the schema against the records

def test_schema_file_is_generated_from_the_records():
    assert SCHEMA_FILE.read_text() == sm.schema_text(), \
        "docs/summary.schema.json drifted from verify/summary.py: python -m verify.summary > docs/summary.schema.json"
    jsonschema.Draft202012Validator.check_schema(_schema())


@pytest.mark.parametrize("cls", sm.RECORDS, ids=lambda c: c.__name__)
def test_every_field_is_in_the_schema_and_back(cls):
    """Field names, required keys and the documented description of each: records and file agree."""
    schema = _schema()
    node = schema if cls is sm.Summary else schema["$defs"][cls.__name__]
    fields = [f.name for f in dataclasses.fields(cls) if f.name != "extra"]
    assert list(node["properties"]) == fields  # the file's key order too
    required = [f.name for f in dataclasses.fields(cls) if f.name != "extra"
                and f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING]
    assert node["required"] == required and node["additionalProperties"] is False
    assert all(node["properties"][n].get("description") for n in fields), "every field documented in the docstring"
    hints = typing.get_type_hints(cls)
    assert set(hints) - {"extra"} == set(fields)


# --------------------------------------------------------------------------- a real fixed-only run

@pytest.fixture(scope="module")
def fixed_run(tmp_path_factory):
    """``verify run --mode fixed`` for 2 s from 4 Hz, without the recording (the cheapest complete
    summary.json): simulate_and_compare then finish, as run_verification does."""
    from freqsolver import load_system
    from verify.pipeline import VerifyConfig, finish, simulate_and_compare

    out = tmp_path_factory.mktemp("fixed")
    system = load_system()
    cfg = VerifyConfig(modes=("fixed",), durations={"fixed": 2.0}, seed=4, f_range=(4.0, 80.0), rrd=False,
                       progress=False)
    cmp, runs, logs, timings = simulate_and_compare(system, cfg, out)
    returned = finish(out, system, cfg.speed, cfg.seed, cfg.method, cmp, runs, rrd=False, timings=timings, logs=logs)
    return out, returned


def test_real_summary_validates_and_reads_back_byte_for_byte(fixed_run):
    out, returned = fixed_run
    text = (out / "summary.json").read_text()
    d = json.loads(text)
    assert _errors(d) == []
    s = sm.read_summary(out)
    assert s.format == sm.FORMAT and list(s.modes) == ["fixed"] and s.exit.moving_passed is True
    fx = s.modes["fixed"]
    assert isinstance(fx, sm.ModeResult) and isinstance(fx.welch, sm.WelchInfo)
    assert fx.lines is None and fx.stationary_error is sm.ABSENT  # a fixed log: no sleeper-passing lines
    ch = fx.channels["contact1.force"]
    assert isinstance(ch, sm.ChannelResult) and isinstance(ch.bands[0], sm.BandResult)
    # the record's verdict is the rule's: passed <=> n_failed <= allowed_failures, n_failed counts the bands
    for c in fx.channels.values():
        assert c.n_failed == sum(not b.passed for b in c.bands) and c.passed == (c.n_failed <= c.allowed_failures)
    assert fx.passed == all(c.passed for c in fx.channels.values()) == s.exit.fixed_passed
    assert s.to_dict() == returned  # what finish returned is what it wrote
    assert _dumps(s.to_dict()) == text  # one writer: read and written again, byte for byte
    sm.write_summary(out / "again.json", s)
    assert (out / "again.json").read_text() == text


def test_older_and_partial_summaries_read_and_validate(fixed_run):
    """Summaries written before ``audit``, ``lines``, ``comfort_safety``, ``contact`` existed, and
    ``verify paper``'s (no modes, no ``created``, no ``moving_passed``) read back unchanged."""
    out, _ = fixed_run
    d = json.loads((out / "summary.json").read_text())
    old = copy.deepcopy(d)
    old.pop("audit")
    m = old["modes"]["fixed"]
    for k in ("lines", "comfort_safety", "contact", "transfer", "analytic"):
        m.pop(k, None)
    for c in m["channels"].values():
        c.pop("lines")
    paper = {"format": sm.FORMAT, "versions": d["versions"], "system_toml": d["system_toml"], "speed_kmh": 250.0,
             "seed": None, "synthesis": None, "timings_s": {}, "modes": {}, "moving_vs_fixed": {},
             "paper": {"claims": []}, "exit": {"fixed_passed": True}}
    for variant in (old, paper):
        assert _errors(variant) == []
        s = sm.Summary.from_dict(variant)
        assert _dumps(s.to_dict()) == _dumps(variant)
    assert sm.Summary.from_dict(paper).exit.moving_passed is sm.ABSENT
    # a key this version does not know is kept, after the known ones (but the schema flags it)
    newer = {**d, "future_section": {"x": 1}}
    assert list(sm.Summary.from_dict(newer).to_dict())[-1] == "future_section"
    assert _errors(newer) and "future_section" in _errors(newer)[0]


@pytest.mark.parametrize("path,value,field", [
    (("modes", "fixed", "channels", "contact1.force", "n_failed"), "3", "n_failed"),  # wrong type
    (("modes", "fixed", "passed"), None, "passed"),  # missing required key (None: delete it)
    (("modes", "fixed", "f_range_hz"), [4.0], "f_range_hz"),  # a range of one number
    (("exit",), None, "exit"),
    (("format",), "railvib-verify/2", "format"),
])
def test_a_broken_summary_fails_naming_the_field(fixed_run, path, value, field):
    out, _ = fixed_run
    d = json.loads((out / "summary.json").read_text())
    node = d
    for k in path[:-1]:
        node = node[k]
    if value is None:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    errs = _errors(d)
    assert errs and any(field in e for e in errs), errs
    (out / "broken").mkdir(exist_ok=True)
    (out / "broken" / "summary.json").write_text(_dumps(d))
    with pytest.raises(sm.SummaryError) as exc:
        sm.read_summary(out / "broken")
    msg = str(exc.value)
    assert str(out / "broken" / "summary.json") in msg and ".".join(path) in msg, msg


def test_not_json_names_the_file(tmp_path):
    (tmp_path / "summary.json").write_text("{")
    with pytest.raises(sm.SummaryError, match="summary.json"):
        sm.read_summary(tmp_path)


# --------------------------------------------------------------------------- a small campaign's task

def test_campaign_task_sections_validate(tmp_path, run_task_once):
    """A campaign task (2 s, fixed, the baseline) keeps the mode's channel, Welch, transfer and lines
    sections; they validate against the schema's records once the campaign's own band powers
    (``power_est``, ``power_stationary``: verify.campaign._with_band_powers) are set aside, and read
    into the records with those powers kept in each band's ``extra``."""
    from verify.campaign import load_campaign

    p = tmp_path / "one.toml"
    p.write_text(f"""
[campaign]
name = "one"
channels = {CHANNELS}
f_range_hz = [4.0, 80.0]
[systems]
baseline = true
[run]
speeds_kmh = [250.0]
modes = ["fixed"]
seeds = [1]
duration_s = 2.0
""")
    (spec,) = load_campaign(p).tasks.values()
    r = run_task_once(spec)  # the same task as test_campaign's baseline task: computed once per session
    assert set(r["channels"]) == set(json.loads(CHANNELS))
    for name, ch in r["channels"].items():
        plain = {**ch, "bands": [{k: v for k, v in b.items() if k not in ("power_est", "power_stationary")}
                                 for b in ch["bands"]]}
        assert _errors(plain, "ChannelResult") == [], name
        rec = sm.ChannelResult.from_dict(ch)
        assert set(rec.bands[0].extra) == {"power_est", "power_stationary"} and rec.to_dict() == ch
    assert _errors(r["welch"], "WelchInfo") == []
    assert sm.WelchInfo.from_dict(r["welch"]).n_segments == r["welch"]["n_segments"] >= 8
    for name, t in r["transfer"].items():
        assert _errors(t, "TransferResult") == [], name
    assert r["lines"] is None  # a fixed task: no sleeper-passing lines
