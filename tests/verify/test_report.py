"""verify.report and verify.plots: the self-contained HTML report from a saved results folder.

The results folder is synthetic but laid out exactly as the pipeline writes
it (``summary.json`` format ``railvib-verify/1`` + ``spectra.npz``): the
analytic PSDs are the real baseline freqsolver spectra at 250 km/h; the
"Welch estimates" are those spectra times chi-square scatter with the
matching per-bin interval; the band verdicts are made up, with one failing
band (fixed mode, ``contact1.force``, 50 Hz) that fails its channel and so
the fixed-mode validation.

The browser test renders the report in Debian's headless Chromium and is
skipped when ``/usr/bin/chromium`` is absent.
"""

from __future__ import annotations

import base64
import io
import json
import os
import re
import shutil
import struct
import subprocess
import tempfile
import time
import zlib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from freqsolver import channels as vocab
from freqsolver import load_system, solve
from verify import report as rep
from verify.bands import nominal_frequency

CHROMIUM = "/usr/bin/chromium"
FAIL_CHANNEL, FAIL_FC = "contact1.force", 50.1
SPEED_KMH = 250.0
FC = [float(f"{10 ** (k / 10):.3g}") for k in range(20)]  # 1/3-octave centres 1 ... 79.4 Hz
PNG_SIG = b"\x89PNG\r\n\x1a\n"


# --------------------------------------------------------------------------- synthetic results folder

@pytest.fixture(scope="module")
def analytic():
    """The baseline's analytic PSDs at 250 km/h for every channel (0.28 s)."""
    system = load_system()
    return system, solve(system, speed_kmh=SPEED_KMH)


def _bands(rng, *, fail_at=None, shift_db=0.0):
    out = []
    for fc in FC:
        ratio = float(np.exp(rng.normal(0, 0.04))) * 10 ** (shift_db / 10 if 30 <= fc <= 65 else 0)
        lo, hi = ratio * 0.82, ratio * 1.22
        if fail_at is not None and abs(fc - fail_at) < 1:
            ratio, lo, hi = 1.62, 1.31, 2.02
        out.append({"fc": fc, "f1": fc / 2 ** (1 / 6), "f2": fc * 2 ** (1 / 6), "ratio": ratio,
                    "ci_lo": lo, "ci_hi": hi, "passed": bool(lo <= 1.0 <= hi)})
    return out


def make_results(path: Path, system, res, channels, *, modes=("fixed", "moving"), fail=True, paper=True,
                 seed=0) -> dict:
    """Write summary.json + spectra.npz (+ one paper figure) in the pipeline's layout; return the summary."""
    rng = np.random.default_rng(seed)
    path.mkdir(parents=True, exist_ok=True)
    fs, nperseg, dof, conf = 2000.0, 4096, 115.2, 0.99
    fw = np.arange(nperseg // 2 + 1) * fs / nperseg  # the whole one-sided Welch grid, 0 ... fs/2
    lo_q, hi_q = stats.chi2.ppf([(1 - conf) / 2, (1 + conf) / 2], dof)
    spectra = {"analytic_f": res.f}
    mode_out = {}
    for m in modes:
        chans = {}
        for ch in channels:
            ana = res.psd(ch)
            spectra[f"analytic/{ch}"] = ana
            drift = 1.0 if m == "fixed" else 1 + 0.4 * np.exp(-((fw - 48) / 8) ** 2) * (vocab.group(ch) in (
                "contact", "rail", "sleeper", "ballast"))
            psd = np.interp(fw, res.f, ana) * drift * rng.chisquare(dof, fw.size) / dof
            spectra[f"{m}/{ch}/f"] = fw
            spectra[f"{m}/{ch}/psd"] = psd
            spectra[f"{m}/{ch}/ci_lo"] = psd * dof / hi_q
            spectra[f"{m}/{ch}/ci_hi"] = psd * dof / lo_q
            track = vocab.group(ch) in ("contact", "rail", "sleeper", "ballast")
            bands = _bands(rng, fail_at=FAIL_FC if (fail and m == "fixed" and ch == FAIL_CHANNEL) else None,
                           shift_db=(2.5 if (m == "moving" and track) else 0.0))
            npass = sum(b["passed"] for b in bands)
            rms_ana = float(np.sqrt(np.trapezoid(ana, res.f)))
            ratio = float(np.exp(rng.normal(0, 0.01)))
            chans[ch] = {"pass_rate": npass / len(bands), "n_bands": len(bands), "n_failed": len(bands) - npass,
                         "allowed_failures": 0, "rms_est": rms_ana * ratio,
                         "rms_ana": rms_ana, "rms_ratio": ratio, "rms_ratio_ci": [ratio * 0.96, ratio * 1.04],
                         "lsd_db": float(abs(rng.normal(0.4, 0.1))), "passed": npass == len(bands), "bands": bands}
        mode_out[m] = {
            "mcap": f"{m}.mcap", "partial": False, "duration_s": 60.0, "fs_hz": fs, "simulated_s": 63.0,
            "wall_s": 21.0 if m == "fixed" else 24.0, "seconds_per_simulated_second": 0.33,
            "welch": {"window": "hann", "nperseg": nperseg, "noverlap": nperseg // 2, "detrend": False,
                      "discard_s": 0.0, "dof": dof, "n_segments": 57},
            "confidence": conf, "bands": "third_octave", "f_range_hz": [1.0, 80.0], "method": "random_phase",
            "channel_false_alarm": 1e-4, "passed": all(c["passed"] for c in chans.values()), "channels": chans}
    mvf = {}
    if "fixed" in modes and "moving" in modes:
        for ch in channels:
            bands, worst = [], (0.0, None)
            for bf, bm in zip(mode_out["fixed"]["channels"][ch]["bands"], mode_out["moving"]["channels"][ch]["bands"]):
                r = bm["ratio"] / bf["ratio"]
                lo, hi = r / 1.3, r * 1.3
                bands.append({"fc": bf["fc"], "ratio_moving_over_fixed": r, "ci_lo": lo, "ci_hi": hi,
                              "significant": not (lo <= 1 <= hi)})
                if abs(10 * np.log10(r)) > abs(worst[0]):
                    worst = (10 * np.log10(r), bf["fc"])
            sig = [b for b in bands if b["significant"]]
            statement = (f"moving departs from fixed by {worst[0]:+.1f} dB at {worst[1]:g} Hz; "
                         f"{len(sig)} of {len(bands)} bands differ significantly" if sig
                         else "no band differs significantly between moving and fixed")
            mvf[ch] = {"bands": bands, "max_departure_db": worst[0], "at_hz": worst[1], "statement": statement}
    summary = {
        "format": "railvib-verify/1", "created": "2026-12-13T08:00:00+00:00",
        "versions": {"railvib": "0.1.0", "numpy": np.__version__, "exudyn": "1.13.6"},
        "system_toml": system.to_toml(), "speed_kmh": SPEED_KMH, "seed": 1, "synthesis": "random_phase",
        "timings_s": {"freqsolver": 0.28, "timesim_fixed": 21.0, "timesim_moving": 24.0, "read": 0.4,
                      "welch": 0.6, "compare": 0.2},
        "modes": mode_out, "moving_vs_fixed": mvf, "paper": None,
        "exit": {"fixed_passed": bool(mode_out.get("fixed", {}).get("passed", True))},
    }
    if paper:
        from verify import plots
        fig, ax = plots.new_figure()
        ax.plot([1, 2, 3], [1, 4, 9])
        (path / "paper").mkdir(exist_ok=True)
        (path / "paper" / "fig4_baseline.png").write_bytes(plots.figure_png(fig))
        summary["paper"] = {
            "claims": [
                {"id": "speed-rms", "claim": "Car-body acceleration grows with speed.",
                 "metric": "RMS ratio 300/200 km/h", "value": "1.42", "holds": True},
                {"id": "damping-force", "claim": "More fastener damping lowers the 50-80 Hz force.",
                 "metric": "band RMS change", "value": "+3.1 %", "holds": False},
            ],
            "figures": ["paper/fig4_baseline.png", "paper/fig5_missing.png"]}
    (path / "summary.json").write_text(json.dumps(summary, indent=1))
    np.savez_compressed(path / "spectra.npz", **spectra)  # as the pipeline writes it
    return summary


@pytest.fixture(scope="module")
def full_results(tmp_path_factory, analytic):
    """All 82 channels, both modes, one failing band, paper claims; report built once (timed)."""
    system, res = analytic
    d = tmp_path_factory.mktemp("results_full")
    summary = make_results(d, system, res, vocab.ALL_CHANNELS)
    t = time.perf_counter()
    path = rep.build_report(d)
    elapsed = time.perf_counter() - t
    return d, summary, path, elapsed


class _Doc(HTMLParser):
    """Collects tags, attributes and text of a page."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict]] = []
        self.rows: list[dict] = []
        self._row = None
        self.text: list[str] = []
        self.stack: list[str] = []

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append((tag, a))
        if tag not in ("img", "meta", "br", "hr", "input", "link"):
            self.stack.append(tag)
        if tag == "tr" and "data-channel" in a:
            self._row = {"attrs": a, "text": ""}
            self.rows.append(self._row)

    def handle_endtag(self, tag):
        if tag in self.stack:
            while self.stack and self.stack.pop() != tag:
                pass
        if tag == "tr":
            self._row = None

    def handle_data(self, data):
        self.text.append(data)
        if self._row is not None:
            self._row["text"] += data


def _parse(path: Path) -> _Doc:
    doc = _Doc()
    doc.feed(path.read_text(encoding="utf-8"))
    doc.close()
    assert not doc.stack or doc.stack == [], f"unclosed elements: {doc.stack}"
    return doc


def _png_size(data: bytes) -> tuple[int, int]:
    assert data[:8] == PNG_SIG, "not a PNG signature"
    length, kind = struct.unpack(">I4s", data[8:16])
    assert kind == b"IHDR" and length == 13
    w, h = struct.unpack(">II", data[16:24])
    crc = struct.unpack(">I", data[29:33])[0]
    assert zlib.crc32(data[12:29]) & 0xFFFFFFFF == crc, "IHDR CRC mismatch"
    return w, h


def _decode_png(data: bytes) -> np.ndarray:
    from PIL import Image
    with Image.open(io.BytesIO(data)) as im:
        im.load()
        return np.asarray(im.convert("RGB"))


# --------------------------------------------------------------------------- the HTML

def test_report_lists_every_channel_per_mode(full_results):
    d, summary, path, _ = full_results
    assert path == d / "report.html" and path.is_file()
    doc = _parse(path)
    for mode, ms in summary["modes"].items():
        rows = {r["attrs"]["data-channel"] for r in doc.rows if r["attrs"].get("data-mode") == mode}
        assert rows == set(ms["channels"]), f"{mode}: table rows differ from the summary's channels"
    # every row shows its numbers: pass rate, bands passed and the RMS ratio
    row = next(r for r in doc.rows if r["attrs"].get("data-mode") == "fixed"
               and r["attrs"]["data-channel"] == "carbody.bounce.acc")
    c = summary["modes"]["fixed"]["channels"]["carbody.bounce.acc"]
    assert f"{c['rms_ratio']:.3f}" in row["text"] and "20/20" in row["text"] and "100 %" in row["text"]


def test_failing_band_and_channel_are_marked(full_results):
    d, summary, path, _ = full_results
    doc = _parse(path)
    fixed_rows = {r["attrs"]["data-channel"]: r for r in doc.rows if r["attrs"].get("data-mode") == "fixed"}
    bad = fixed_rows[FAIL_CHANNEL]
    assert "fail" in bad["attrs"]["class"].split() and bad["attrs"]["data-passed"] == "false"
    assert "FAIL" in bad["text"] and f"{FAIL_FC:g} Hz" in bad["text"] and "1.62" in bad["text"]
    for ch, r in fixed_rows.items():
        want = summary["modes"]["fixed"]["channels"][ch]["passed"]
        assert (r["attrs"]["data-passed"] == "true") == want, ch
    # the fixed-mode failure is shown first and prominently, naming the channel
    html_text = path.read_text(encoding="utf-8")
    banner = re.search(r'<div class="banner fail" id="fixed-verdict">(.*?)</div>', html_text, re.S)
    assert banner and "FIXED-MODE VALIDATION FAILED" in banner.group(1) and FAIL_CHANNEL in banner.group(1)
    assert html_text.index("FIXED-MODE VALIDATION FAILED") < html_text.index('id="verdicts"')


def test_images_are_embedded_pngs(full_results):
    d, summary, path, _ = full_results
    doc = _parse(path)
    imgs = [a for t, a in doc.tags if t == "img"]
    n_key = len(rep.figure_channels(summary))
    assert n_key == len(rep.KEY_CHANNELS)  # the failing channel (contact1.force) is a key channel
    # one PSD per mode and one band-ratio figure per figure channel, the moving-vs-fixed figure, one paper figure
    assert len(imgs) == 2 * n_key + n_key + 1 + 1
    for a in imgs:
        m = re.fullmatch(r"data:image/png;base64,([A-Za-z0-9+/=]+)", a["src"])
        assert m, a["src"][:60]
        png = base64.b64decode(m.group(1), validate=True)
        w, h = _png_size(png)
        assert 300 <= w <= 2000 and 150 <= h <= 1500, (w, h)
        px = _decode_png(png)
        assert px.shape[:2] == (h, w) and px.std() > 10, "blank image"
        assert a.get("alt")


def test_no_external_references(full_results):
    _, _, path, _ = full_results
    doc = _parse(path)
    text = path.read_text(encoding="utf-8")
    for tag, a in doc.tags:
        assert tag not in ("script", "link", "iframe", "object", "embed"), tag
        for attr in ("src", "href", "srcset", "data", "action", "poster"):
            v = a.get(attr)
            if v is None:
                continue
            assert v.startswith(("data:", "#")), f"<{tag} {attr}={v[:60]}>"
    style = "".join(re.findall(r"<style>(.*?)</style>", text, re.S))
    assert "url(" not in style and "@import" not in style
    assert not re.search(r"https?://", text)


def test_metadata_timings_and_parameters(full_results):
    d, summary, path, _ = full_results
    text = path.read_text(encoding="utf-8")
    doc = _parse(path)
    details = re.search(r"<details><summary>System parameters.*?<pre>(.*?)</pre></details>", text, re.S)
    assert details and "[vehicle.geometry]" in details.group(1) and "lc = 17.5" in details.group(1)
    plain = "".join(doc.text)
    for s in ("250 km/h", "seed", "random_phase", "exudyn", "1.13.6", "hann, 4096, 2048 samples", "57, 115.2",
              "wall s per simulated s", "frequency solve", "Welch PSDs", "2000 Hz", "99.0 %"):
        assert s in plain, s
    # the time/frequency wall-time ratio: 21.0 s / 0.28 s = 75x for the fixed mode
    assert "75×" in plain and "85.7×" in plain
    assert "none, 0 s" in plain and "False" not in plain  # scipy's detrend=False, said in words
    # a missing value is a bare dash (a foreign log has no simulated time: it read "— s")
    from verify.templates import fmt_qty

    assert fmt_qty(None, "s") == "—" and fmt_qty(63.0, "s") == "63 s" and fmt_qty(2000.0, "Hz", 4) == "2000 Hz"


def test_moving_vs_fixed_in_numbers(full_results):
    _, summary, path, _ = full_results
    doc = _parse(path)
    plain = "".join(doc.text)
    mvf = summary["moving_vs_fixed"]
    sig = [c for c, v in mvf.items() if any(b["significant"] for b in v["bands"])]
    assert sig, "fixture must have significant moving/fixed differences"
    for ch in sig[:5]:
        assert mvf[ch]["statement"] in plain
    rows = {r["attrs"]["data-channel"]: r["text"] for r in doc.rows if "data-mode" not in r["attrs"]}
    assert set(rows) == set(mvf)
    ch = sig[0]
    assert f"{mvf[ch]['max_departure_db']:+.2f}" in rows[ch]


def test_paper_claims_and_figures(full_results):
    d, summary, path, _ = full_results
    text = path.read_text(encoding="utf-8")
    for c in summary["paper"]["claims"]:
        row = re.search(rf'<tr class="(\w+)" data-claim="{c["id"]}">(.*?)</tr>', text, re.S)
        assert row and c["claim"] in row.group(2) and c["value"] in row.group(2)
        assert row.group(1) == ("pass" if c["holds"] else "fail")
        assert ("does not hold" in row.group(2)) == (not c["holds"])
    assert "paper/fig4_baseline.png</figcaption>" in text
    assert "not found in the results folder: paper/fig5_missing.png" in text


def test_build_is_atomic_and_repeatable(full_results):
    d, _, path, _ = full_results
    before = path.read_text(encoding="utf-8")
    assert rep.build_report(d) == path
    assert not [p.name for p in d.iterdir() if p.name.endswith(".part")]
    after = path.read_text(encoding="utf-8")
    strip = lambda s: re.sub(r"\d+\.\d+ s\b", "", s)  # noqa: E731 - only the build times differ
    assert strip(after) == strip(before)


def test_psd_images_key_channels(full_results, monkeypatch):
    d, summary, _, _ = full_results
    report = rep.render_report(d)  # the figures it drew come back with it: nothing to draw again for the recording

    def no_drawing(*a, **k):
        raise AssertionError("the hand-over drew again")

    monkeypatch.setattr(rep, "_render_psds", no_drawing)
    imgs = dict(report.psd_images)
    monkeypatch.undo()
    want = {f"{m}/{c}" for m in ("fixed", "moving") for c in rep.KEY_CHANNELS}
    assert set(imgs) == want
    for name, png in imgs.items():
        w, h = _png_size(png)
        assert w >= 400 and h >= 200, name
    # the report embeds exactly these images, and psd_images draws the same bytes afresh
    text = report.path.read_text(encoding="utf-8")
    assert base64.b64encode(imgs["fixed/carbody.bounce.acc"]).decode() in text
    assert rep.psd_images(d, ["carbody.bounce.acc"])["fixed/carbody.bounce.acc"] == imgs["fixed/carbody.bounce.acc"]
    # explicit channels, drawn fresh
    two = rep.psd_images(d, ["rail2.acc", "carbody.bounce.disp"])
    assert set(two) == {f"{m}/{c}" for m in ("fixed", "moving") for c in ("rail2.acc", "carbody.bounce.disp")}


def test_small_passing_folder(tmp_path, analytic):
    system, res = analytic
    chans = ["carbody.bounce.acc", "bogie2.pitch.acc", "contact3.force"]
    summary = make_results(tmp_path, system, res, chans, modes=("fixed",), fail=False, paper=False, seed=3)
    assert summary["modes"]["fixed"]["passed"]
    path = rep.build_report(tmp_path)
    text = path.read_text(encoding="utf-8")
    doc = _parse(path)
    assert 'class="banner pass"' in text and "FAILED" not in text
    assert 'id="paper"' not in text and 'id="moving-vs-fixed"' not in text
    assert {r["attrs"]["data-channel"] for r in doc.rows} == set(chans)
    # few channels: every one gets its PSD figure and band-ratio figure
    assert sum(t == "img" for t, _ in doc.tags) == 2 * len(chans)
    for ch in chans:
        assert f'id="ch-{ch.replace(".", "-")}"' in text


def test_partial_log_and_extra_failed_channel(tmp_path, analytic):
    system, res = analytic
    chans = list(rep.KEY_CHANNELS) + ["rail3.acc", "bogie2.bounce.acc", "carbody.bounce.disp", "ballast4.vel"]
    summary = make_results(tmp_path, system, res, chans, fail=False, paper=False, seed=5)
    bad = summary["modes"]["fixed"]["channels"]["rail3.acc"]
    bad["bands"][15].update(ratio=0.55, ci_lo=0.45, ci_hi=0.68, passed=False)
    bad["passed"] = False
    summary["modes"]["fixed"]["passed"] = False
    summary["exit"]["fixed_passed"] = False
    summary["modes"]["moving"]["partial"] = True
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    # more than 12 channels: the key channels plus the failed one get figures, the others only table rows
    assert rep.figure_channels(summary) == sorted(list(rep.KEY_CHANNELS) + ["rail3.acc"],
                                                  key=vocab.ALL_CHANNELS.index)
    text = rep.build_report(tmp_path).read_text(encoding="utf-8")
    assert 'id="ch-rail3-acc"' in text and 'id="ch-bogie2-bounce-acc"' not in text
    assert re.search(r'<div class="banner fail" id="fixed-verdict">.*rail3\.acc', text)
    assert re.search(r'<div class="banner warn"><strong>Partial log</strong> — the moving-mode MCAP', text)
    assert "(partial, recovered)" in text


def test_moving_mode_judged_against_the_moving_frame(tmp_path, analytic):
    """A moving log judged against the moving frame: its own banner (pass and fail, linked to the failing
    row) and, per figure, the moving-frame and the stationary spectra beside the Welch estimate."""
    from verify import plots

    system, res = analytic
    chans = ["carbody.bounce.acc", "contact1.force", "rail1.acc"]
    summary = make_results(tmp_path, system, res, chans, modes=("moving",), fail=False, paper=False, seed=7)
    mv = summary["modes"]["moving"]
    mv["analytic"] = "moving frame (freqsolver.moving)"
    for c in mv["channels"].values():  # judged against the moving frame, the made-up bands pass
        for b in c["bands"]:
            b.update(ratio=1.0, ci_lo=0.8, ci_hi=1.25, passed=True)
        c["passed"] = True
    mv["passed"] = True
    summary["exit"] = {"fixed_passed": True, "moving_passed": True}
    with np.load(tmp_path / "spectra.npz") as d:
        spectra = {k: d[k] for k in d.files}
    for ch in chans:
        spectra[f"analytic_moving/{ch}"] = spectra[f"analytic/{ch}"] * 0.5  # any curve distinct from stationary
    np.savez_compressed(tmp_path / "spectra.npz", **spectra)
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    text = rep.build_report(tmp_path).read_text(encoding="utf-8")
    assert re.search(r'<div class="banner pass" id="moving-verdict"><strong>Moving-mode validation passed', text)
    assert "informational" not in text

    bad = mv["channels"]["rail1.acc"]
    bad["bands"][12].update(ratio=0.5, ci_lo=0.4, ci_hi=0.62, passed=False)
    bad["passed"] = mv["passed"] = summary["exit"]["moving_passed"] = False
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    text = rep.build_report(tmp_path).read_text(encoding="utf-8")
    assert re.search(r'id="moving-verdict"><strong>MOVING-MODE VALIDATION FAILED</strong> — 1 channel '
                     r'outside the moving-frame interval: <a href="#row-moving-ch-rail1-acc">rail1\.acc', text)

    f = np.linspace(0.5, 100, 200)
    psd = np.interp(f, res.f, res.psd("rail1.acc"))
    fig, ax = plots.new_figure()
    plots.psd_comparison(res.f, res.psd("rail1.acc"), f, psd, psd / 1.3, psd * 1.3, channel="rail1.acc",
                         mode="moving", ax=ax, f_range=(1, 80), confidence=0.99, psd_moving=0.5 * res.psd("rail1.acc"))
    labels = [ln.get_label() for ln in ax.lines]
    assert labels == ["Welch estimate (timesim)", "stationary (paper's method)", "moving frame (freqsolver.moving)"]
    np.testing.assert_array_equal(ax.lines[2].get_ydata(), 0.5 * ax.lines[1].get_ydata())
    key = " ".join(t.get_text() for t in ax.texts)
    assert "moving frame" in key and "stationary" in key


def test_header_verdict_agrees_with_the_banners(tmp_path, analytic):
    """The header counts only judged modes: a summary from before the moving-frame solver (its moving mode
    compared with the stationary spectra, no ``analytic`` key) has an informational moving banner, so its
    failing moving channels do not make the header say "MOVING ... FAILED"; once the moving mode is judged
    against the moving frame, they do."""
    from verify.summary import Summary

    system, res = analytic
    chans = ["carbody.bounce.acc", FAIL_CHANNEL]  # contact1.force: a track channel, +2.5 dB in moving mode
    summary = make_results(tmp_path, system, res, chans, fail=True, paper=False, seed=11)
    # the fixture's made-up moving bands miss 1 (ratio x1.78, interval x[0.82, 1.22]): moving mode "failed"
    assert not summary["modes"]["moving"]["passed"] and not summary["modes"]["fixed"]["passed"]
    text = rep.build_report(tmp_path).read_text(encoding="utf-8")
    header = re.search(r"<header>.*?</header>", text, re.S).group(0)
    assert "FIXED MODE FAILED" in header and "MOVING" not in header
    assert re.search(r'<div class="banner info">Moving mode: \d+ of 2 channels inside the intervals \(informational', text)
    # the moving table agrees too: no mode verdict (n/a), and a note that says it is informational
    assert re.search(r'<h3 id="verdicts-moving">moving mode <span class="badge na">n/a</span>', text)
    assert re.search(r'<h3 id="verdicts-fixed">fixed mode <span class="badge fail">FAIL</span>', text)
    assert "did not gate the exit code" in text and "It gates the exit code" not in text

    def state(**changes):
        d = json.loads(json.dumps(summary))
        for k, v in changes.items():
            mode, key = k.split("__")
            d["modes"][mode][key] = v
        return rep._state(Summary.from_dict(d))

    assert state(fixed__passed=True) == "fixed mode passed"
    assert state() == "FIXED MODE FAILED"
    assert state(moving__analytic="moving frame (freqsolver.moving)") == "FIXED AND MOVING MODES FAILED"
    assert state(fixed__passed=True, moving__analytic="moving frame (freqsolver.moving)") == "MOVING MODE FAILED"
    only = json.loads(json.dumps(summary))
    del only["modes"]["fixed"]
    assert rep._state(Summary.from_dict(only)) == "moving mode informational"


def test_missing_or_foreign_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="summary.json"):
        rep.build_report(tmp_path)
    (tmp_path / "summary.json").write_text(json.dumps({"format": "something-else/2"}))
    with pytest.raises(ValueError, match="railvib-verify/1"):
        rep.build_report(tmp_path)


def test_valley_frequencies():
    v = SPEED_KMH / 3.6
    bounce = rep.valley_frequencies("carbody.bounce.acc", SPEED_KMH, 17.5, 2.5, f_max=80)
    (label, f), = bounce.items()
    assert "lc" in label and np.allclose(f[:3], [v / 35, 3 * v / 35, 5 * v / 35]) and max(f) <= 80
    pitch = next(iter(rep.valley_frequencies("carbody.pitch.disp", SPEED_KMH, 17.5, 2.5).values()))
    assert np.allclose(pitch[:2], [v / 17.5, 2 * v / 17.5])
    bogie = next(iter(rep.valley_frequencies("bogie2.bounce.acc", SPEED_KMH, 17.5, 2.5, f_max=80).values()))
    assert np.allclose(bogie, [v / 5, 3 * v / 5, 5 * v / 5])
    bpitch = next(iter(rep.valley_frequencies("bogie1.pitch.acc", SPEED_KMH, 17.5, 2.5, f_max=80).values()))
    assert np.allclose(bpitch, [v / 2.5, 2 * v / 2.5])
    for ch in ("contact1.force", "rail1.acc", "wheelset1.bounce.acc"):
        assert rep.valley_frequencies(ch, SPEED_KMH, 17.5, 2.5) is None
    assert rep.valley_frequencies("carbody.bounce.acc", SPEED_KMH, None, None) is None


def test_plots_axes_and_markers(analytic):
    from verify import plots
    _, res = analytic
    f = np.linspace(0.5, 100, 200)
    for ch, scales in (("carbody.bounce.acc", ("log", "log")), ("contact1.force", ("linear", "log")),
                       ("rail1.acc", ("linear", "log"))):
        psd = np.interp(f, res.f, res.psd(ch))
        fig, ax = plots.new_figure()
        plots.psd_comparison(res.f, res.psd(ch), f, psd, psd / 1.3, psd * 1.3, channel=ch, mode="fixed",
                             valleys={"v": [2.0, 6.0, 500.0]}, ax=ax, f_range=(1, 80), confidence=0.99)
        assert (ax.get_xscale(), ax.get_yscale()) == scales
        assert vocab.psd_unit(ch).split("^")[0].lstrip("(") in ax.get_ylabel()
        assert ax.get_xlim() == (1.0, 80.0)
        segs = [c for c in ax.collections if c.get_label() == "v"][0].get_segments()
        assert len(segs) == 2  # the valley at 500 Hz is outside the range
        key = " ".join(t.get_text() for t in ax.texts)  # the legend is drawn as coloured key texts
        assert "analytic" in key and "99 % interval" in key and "valleys" in key
        assert plots.figure_png(fig)[:8] == PNG_SIG
    bands = _bands(np.random.default_rng(0), fail_at=FAIL_FC)
    fig, ax = plots.new_figure()
    plots.band_ratio_plot(bands, channel=FAIL_CHANNEL, mode="fixed", ax=ax)
    assert ax.get_xscale() == "log"
    texts = [t.get_text() for t in ax.texts]
    # the failed band named by its nominal third-octave label, without the unit the axis states
    assert any("failed band" in t for t in texts) and f"{nominal_frequency(FAIL_FC):g}" in texts
    assert not any(t.endswith(" Hz") and t[0].isdigit() for t in texts)
    two = [dict(b, passed=False, ratio=4.0, ci_hi=3.0) if abs(b["fc"] - FAIL_FC) < 12 else b for b in bands]
    _fig2, ax2 = plots.new_figure()
    plots.band_ratio_plot(two, channel=FAIL_CHANNEL, mode="fixed", ax=ax2)
    notes = sorted((a.xy[0], a.xyann[1]) for a in ax2.texts if hasattr(a, "xyann"))
    assert len(notes) >= 2 and all(n1[1] != n0[1] for n0, n1 in zip(notes, notes[1:]))  # neighbours staggered
    red = [ln for ln in ax.lines if ln.get_label() == "fixed: FAILED (1 outside interval)"]
    assert len(red) == 1 and np.allclose(red[0].get_xdata() / 0.985, [FAIL_FC])
    lo, hi = ax.get_ylim()
    assert lo <= 0.5 and hi >= 2.02
    assert plots.unit_text("(m/s^2)^2/Hz") == "(m/s²)²/Hz"
    plots.figure_png(fig)


# --------------------------------------------------------------------------- a real browser

def _chromium(args, user_dir, timeout=60):
    cmd = [CHROMIUM, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--hide-scrollbars", "--force-device-scale-factor=1", f"--user-data-dir={user_dir}", *args]
    return subprocess.run(cmd, capture_output=True, timeout=timeout, text=True, stdin=subprocess.DEVNULL)


_PROBE = """<script>
window.addEventListener('load', function () {
  var out = [];
  document.querySelectorAll('img').forEach(function (im) {
    var r = im.getBoundingClientRect();
    out.push([im.complete ? 1 : 0, im.naturalWidth, im.naturalHeight,
              Math.round(r.left), Math.round(r.top + window.scrollY), Math.round(r.width), Math.round(r.height)]);
  });
  var pre = document.createElement('pre'); pre.id = 'img-probe'; pre.textContent = JSON.stringify(out);
  document.body.appendChild(pre);
});
</script>"""


@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason="Debian chromium not installed (/usr/bin/chromium)")
def test_renders_in_headless_chromium(full_results, tmp_path):
    from PIL import Image
    d, summary, path, _ = full_results
    # the report itself has no script; a copy with a probe appended reports what the browser loaded
    probe = tmp_path / "probe.html"
    probe.write_text(path.read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"), encoding="utf-8")
    size = "--window-size=1280,4000"
    with tempfile.TemporaryDirectory() as ud1, tempfile.TemporaryDirectory() as ud2:
        shot = tmp_path / "shot.png"
        r = _chromium([size, f"--screenshot={shot}", path.as_uri()], ud1)
        assert shot.is_file() and shot.stat().st_size > 10_000, r.stderr[-2000:]
        r2 = _chromium([size, "--virtual-time-budget=5000", "--dump-dom", probe.as_uri()], ud2)
    with Image.open(shot) as im:
        px = np.asarray(im.convert("RGB")).astype(float)
    assert px.shape[:2] == (4000, 1280)
    assert px.std() > 20, "blank screenshot"
    m = re.search(r'<pre id="img-probe">(.*?)</pre>', r2.stdout, re.S)
    assert m, r2.stderr[-2000:]
    probes = json.loads(m.group(1).replace("&quot;", '"'))
    n_img = sum(t == "img" for t, _ in _parse(path).tags)
    assert len(probes) == n_img
    for complete, nw, nh, x, y, w, h in probes:
        assert complete and nw >= 300 and nh >= 150, "an image did not load"
        assert w > 200 and h > 100, "an image is laid out collapsed"
    # the first figure on the page is where the browser says, and it is not empty
    first = min(probes, key=lambda p: (p[4], p[3]))
    _, _, _, x, y, w, h = first
    if y + h <= px.shape[0]:
        region = px[y:y + h, x:x + w]
        assert region.std() > 15, "the first figure region is empty"
        dark = (region.mean(axis=2) < 100).mean()
        assert 0.005 < dark < 0.5, f"first figure region: dark fraction {dark:.3f}"
    # the fixed-mode failure banner is red and near the top of the page
    top = px[:400]
    reddish = ((top[..., 0] > 150) & (top[..., 1] < 120) & (top[..., 2] < 120)).mean()
    assert reddish > 0.002, "no red failure marking in the first screen"
    keep = os.environ.get("RAILVIB_KEEP_SCREENSHOT")
    if keep:
        shutil.copy(shot, keep)
