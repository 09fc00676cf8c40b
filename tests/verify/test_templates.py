"""The HTML pages from their Jinja2 templates (verify/templates): one self-contained file each, autoescaped,
found where an installed wheel puts them; the number formats the tables rely on."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tomllib
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

from tests.verify.test_campaign import _page_summary
from tests.verify.test_report import make_results
from verify import campaign, report
from verify import templates as tpl

ROOT = Path(__file__).resolve().parents[2]


class _Refs(HTMLParser):
    """Every URL-bearing attribute of a page, every tag name, and the text of its <style> elements."""

    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.refs: list[tuple[str, str, str]] = []
        self.tags: list[str] = []
        self.style = ""
        self._in_style = False

    def handle_starttag(self, tag, attrs):
        self.tags.append(tag)
        self._in_style = tag == "style"
        for k, v in attrs:
            if k in ("src", "href", "srcset", "poster", "data", "action", "formaction", "xlink:href"):
                self.refs.append((tag, k, v or ""))

    def handle_endtag(self, tag):
        self._in_style = False

    def handle_data(self, data):
        if self._in_style:
            self.style += data


def _assert_self_contained(text: str) -> _Refs:
    p = _Refs()
    p.feed(text)
    assert p.refs, "the page has no links or images at all: the check would be empty"
    for tag, attr, url in p.refs:
        assert url.startswith("data:") if attr == "src" else url.startswith("#"), (tag, attr, url[:80])
    assert "link" not in p.tags and "script" not in p.tags and "iframe" not in p.tags
    assert "url(" not in p.style and "@import" not in p.style and len(p.style) > 1000  # the stylesheet is inline
    return p


@pytest.fixture(scope="module")
def small_report(tmp_path_factory):
    from freqsolver import load_system, solve

    d = tmp_path_factory.mktemp("tmpl")
    system = load_system()
    res = solve(system, speed_kmh=250.0, f=1.05 ** np.arange(91))  # 1 ... 84 Hz, a coarse grid: fast
    summary = make_results(d, system, res, ["carbody.bounce.acc", "contact1.force"], seed=5)
    # a hostile channel name in the tables only (no spectra: it gets no figure) and in the header's date
    bad = "rail9.<script>alert(1)</script>"
    summary["modes"]["fixed"]["channels"][bad] = dict(summary["modes"]["fixed"]["channels"]["contact1.force"])
    summary["created"] = "<b>today</b>"
    (d / "summary.json").write_text(json.dumps(summary))
    return d, report.render_report(d, channels=["carbody.bounce.acc", "contact1.force"])


def test_report_is_one_self_contained_file(small_report):
    d, rep = small_report
    text = rep.path.read_text(encoding="utf-8")
    p = _assert_self_contained(text)
    imgs = [u for t, a, u in p.refs if t == "img"]
    # two channels x two modes of PSD figures, two band-ratio figures, the moving-vs-fixed figure and the
    # paper figure that exists (the other one listed is missing)
    assert len(imgs) == 2 * 2 + 2 + 1 + 1 and all(u.startswith("data:image/png;base64,") for u in imgs)
    # the images the report hands on to the recording are the ones in the page
    assert set(rep.psd_images) == {f"{m}/{c}" for m in ("fixed", "moving") for c in ("carbody.bounce.acc",
                                                                                  "contact1.force")}
    assert tpl.data_uri(rep.psd_images["fixed/contact1.force"]) in imgs
    # every in-page anchor points at an element of the page
    ids = set()
    class Ids(HTMLParser):
        def handle_starttag(self, tag, attrs):
            ids.update(v for k, v in attrs if k == "id")

    Ids().feed(text)
    missing = {u for t, a, u in p.refs if a == "href" and u[1:] not in ids}
    assert not missing, missing


def test_report_escapes_what_it_prints(small_report):
    _, rep = small_report
    text = rep.path.read_text(encoding="utf-8")
    assert "<script>" not in text and "<b>today</b>" not in text
    assert "rail9.&lt;script&gt;alert(1)&lt;/script&gt;" in text and "&lt;b&gt;today&lt;/b&gt;" in text
    # in an attribute too (the table row's data-channel), quoted
    assert 'data-channel="rail9.&lt;script&gt;alert(1)&lt;/script&gt;"' in text


def test_campaign_page_is_self_contained_and_escaped():
    s = _page_summary(description='not a validation <script>alert("x")</script>',
                      console={"<img src=x onerror=alert(1)>": 2})
    text = campaign._html(s, "")
    _assert_self_contained(text)
    assert "<script>" not in text and "<img src=x" not in text
    assert "not a validation &lt;script&gt;alert(&#34;x&#34;)&lt;/script&gt;" in text
    assert "&lt;img src=x onerror=alert(1)&gt;" in text


def test_interval_digits_show_that_a_bound_is_not_one():
    # a failed band, interval [0.63, 0.9996]: at two decimals its upper bound read "1.00" (issue 18, item 7)
    assert tpl.interval_digits(0.63, 0.9996) == 4 and tpl.interval_digits(0.63, 0.97) == 2
    assert tpl.interval_digits(1.0, 1.2) == 2  # a bound that is 1 may print as 1.00
    assert tpl.interval_digits(1.000_000_01, 2.0) == 6  # at most six decimals
    macros = tpl.environment().get_template("macros.html").module
    assert str(macros.ratio_ci(0.79, 0.63, 0.9996)) == "0.79 [0.6300, 0.9996]"
    assert str(macros.ratio_ci(1.01, 0.97, 1.051, 3)) == "1.010 [0.970, 1.051]"
    # the number formats: significant figures, a dash for a missing value, no "-0.00 dB"
    assert (tpl.fmt_g(0.000123), tpl.fmt_g(123456.0), tpl.fmt_g(None), tpl.fmt_g(12.34, 2)) == (
        "1.23e-04", "1.23e+05", "—", "12")
    assert tpl.fmt_db(-0.004) == "-4.0e-03 dB" and tpl.fmt_db(1.234) == "+1.23 dB"
    assert tpl.fmt_prop(1e-4) == "0.01%" and tpl.fmt_prop(0.995) == "99.50%"
    assert tpl.fmt_seed_ci([float("nan"), 1.0]) == "needs ≥ 2 seeds"


def _installed_layout(dest: Path) -> None:
    """The files a wheel built from pyproject.toml holds, laid out as it installs them: each declared
    package's modules plus its declared package data (setuptools' rules: ``package-dir`` maps a package to
    its folder, ``package-data`` globs inside it)."""
    st = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["setuptools"]
    for pkg in st["packages"]:
        src = ROOT / st.get("package-dir", {}).get(pkg, pkg.replace(".", "/"))
        dst = dest / pkg.replace(".", "/")
        dst.mkdir(parents=True, exist_ok=True)
        for pattern in ["*.py", *st.get("package-data", {}).get(pkg, [])]:
            for f in src.glob(pattern):
                shutil.copy2(f, dst / f.name)


def test_templates_found_in_an_installed_layout(tmp_path):
    _installed_layout(tmp_path / "site")
    assert sorted(p.name for p in (tmp_path / "site" / "verify" / "templates").iterdir()) == sorted(
        p.name for p in (ROOT / "verify" / "templates").iterdir() if p.suffix in (".py", ".html", ".css"))
    import jinja2
    import numpy

    deps = {str(Path(m.__file__).parents[1]) for m in (jinja2, numpy)}
    # -S: no site-packages .pth files, so the editable install of this worktree is not on the path
    code = ("import sys, json; sys.path[:0] = json.loads(sys.argv[1])\n"
            "import verify.templates as t, verify.campaign as c\n"
            "assert t.__file__.startswith(sys.argv[2]), t.__file__\n"
            "print(t.environment().loader.get_source(t.environment(), 'base.html')[1])\n"
            "print('<strong>Every task passed</strong>' in c._html(json.loads(sys.argv[3]), ''))\n")
    out = subprocess.run([sys.executable, "-S", "-c", code, json.dumps([str(tmp_path / "site"), *sorted(deps)]),
                          str(tmp_path / "site"), json.dumps(_page_summary())],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr[-2000:]
    where, found = out.stdout.split()
    assert where == str(tmp_path / "site" / "verify" / "templates" / "base.html") and found == "True"


def test_validity_map_section_from_its_template():
    """The contact models' validity map (verify.validity) renders through validity.html inside campaign.html:
    per speed one table with a row per level, each fraction as its own percentage and colour class (the
    map's thresholds: >= 99.9 % ok, < 50 % bad), and the first-failure list."""
    from verify import validity

    def row(v, a, seed, passed):
        r = {k: None for k in validity.ROW_KEYS}
        r.update(case="b", speed_kmh=v, seed=seed, scale=a, dq_q_rms=0.1 * a, k_ratio=0.98, equivalent_differs=0.0,
                 separation_measured=1e-4 * a, largest_ratio_to_linear=1.5, n_separations=2)
        for k in ("linear_spectra", "equivalent_spectra", "separation_linear_ok", "separation_equivalent_ok",
                  "figures_linear_ok", "figures_equivalent_ok", *validity.SPECTRA_GROUPS):
            r[k] = passed
        return r

    # at x4 one seed of two fails everything: 50 % "mixed"; at x16 both fail: 0 % "bad"
    rows = [row(v, a, s, not (a == 16 or (a == 4 and s == 2))) for v in (100.0, 250.0) for a in (1.0, 4.0, 16.0)
            for s in (1, 2)]
    vmap = validity.validity_map(rows)
    ctx = validity.validity_context(vmap)
    assert [sp["v"] for sp in ctx["speeds"]] == ["100", "250"]
    assert [r["level"] for r in ctx["speeds"][0]["rows"]] == ["x1", "x4", "x16"]
    assert {c for c in ctx["speeds"][0]["rows"][0]["cells"]} == {("ok", "100%")}
    assert ("mixed", "50%") in ctx["speeds"][0]["rows"][1]["cells"]
    assert ("bad", "0%") in ctx["speeds"][0]["rows"][2]["cells"]
    page = validity.validity_html(vmap)
    p = _Refs()
    p.feed(page)
    assert p.tags.count("table") == 2 and p.tags.count("tr") == 2 * (1 + 3)
    # the first level at which a prediction holds in fewer than half the seeds: x16 (x4 holds in exactly half)
    assert "100 km/h x16 (dQ/Q RMS 1.60); 250 km/h x16 (dQ/Q RMS 1.60)" in page and "x4 (" not in page
    assert validity.validity_context({"cells": {}, "speeds": [], "scales": []}) is None
