"""The ``freqsolver`` command line and its CSV output (run in-process unless stated)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import numpy as np
import pytest

from freqsolver import load_system, solve
from freqsolver.channels import ALL_CHANNELS, psd_unit
from freqsolver.cli import main
from freqsolver.errors import ModelInputError
from freqsolver.io import atomic_write_bytes, read_csv, write_csv
from freqsolver.solver import default_frequencies

# %.17g round-trips a double exactly; 1e-12 only allows for a platform whose
# printf rounds differently in the last digit.
CSV_RTOL = 1e-12
SMALL_N = ["--n", "120"]  # a coarse grid where the grid does not matter
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _comment_toml(comments: list[str]) -> dict:
    """The resolved-parameter TOML block of a CSV header, parsed."""
    start = comments.index("parameters (resolved system, TOML):") + 1
    return tomllib.loads("\n".join(comments[start:]))


@pytest.fixture(scope="module")
def default_run(tmp_path_factory):
    """``freqsolver psd --out psd.csv`` with every default (250 km/h, 2000 points)."""
    out = tmp_path_factory.mktemp("psd") / "psd.csv"
    assert main(["psd", "--out", str(out)]) == 0
    return out


def test_csv_round_trip_equals_solve(default_run, baseline):
    cols, data, comments = read_csv(default_run)
    assert cols == ["f_hz", *ALL_CHANNELS]
    assert data.shape == (2000, 1 + len(ALL_CHANNELS))
    ref = solve(baseline, speed_kmh=250.0)
    np.testing.assert_array_equal(data[:, 0], default_frequencies())
    for j, name in enumerate(ALL_CHANNELS, start=1):
        np.testing.assert_allclose(data[:, j], ref.psd(name), rtol=CSV_RTOL, atol=0, err_msg=name)


def test_csv_header_states_units_speed_and_parameters(default_run, baseline):
    _, _, comments = read_csv(default_run)
    text = "\n".join(comments)
    assert "freqsolver 0.1.0" in comments[0]
    assert "250.0 km/h" in text and "69.44444444444444 m/s" in text
    assert "coupling = coupled" in text
    assert "  f_hz [Hz]" in comments
    for name in ("carbody.bounce.acc", "carbody.pitch.acc", "contact1.force", "rail1.disp"):
        assert f"  {name} [{psd_unit(name)}]" in comments
    assert "  contact1.force [N^2/Hz]" in comments
    assert "  carbody.pitch.acc [(rad/s^2)^2/Hz]" in comments
    # the parameter block is TOML that reloads to the very same system
    tree = _comment_toml(comments)
    assert tree["track"]["fastener"]["k"] == 6.5e7
    assert "k = 65000000.0  # [N/m]" in comments
    path = default_run.parent / "reloaded.toml"
    path.write_text("\n".join(comments[comments.index("parameters (resolved system, TOML):") + 1:]))
    reloaded = load_system(path)
    for part in ("vehicle", "track", "contact", "irregularity", "layout"):
        assert getattr(reloaded, part) == getattr(baseline, part), part


def test_summary_on_stdout(tmp_path, capsys, baseline):
    assert main(["psd", *SMALL_N, "--speed-kmh", "200", "--out", str(tmp_path / "a.csv")]) == 0
    out = capsys.readouterr().out
    ref = solve(baseline, speed_kmh=200.0, f=default_frequencies(n=120))
    line = next(ln for ln in out.splitlines() if ln.strip().startswith("contact1.force"))
    assert float(line.split()[1]) == pytest.approx(ref.rms("contact1.force"), rel=1e-3)
    assert line.split()[2] == "N"
    assert "200 km/h" in out


def test_set_override_changes_result_and_matches_load_system(tmp_path, baseline):
    out = tmp_path / "stiff.csv"
    args = ["psd", *SMALL_N, "--set", "track.fastener.k=1.2e8", "--channels", "contact1.force,rail1.acc",
            "--out", str(out)]
    assert main(args) == 0
    cols, data, comments = read_csv(out)
    assert cols == ["f_hz", "contact1.force", "rail1.acc"]
    f = default_frequencies(n=120)
    stiff = solve(load_system(overrides={"track.fastener.k": 1.2e8}), speed_kmh=250.0, f=f)
    base = solve(baseline, speed_kmh=250.0, f=f)
    np.testing.assert_allclose(data[:, 1], stiff.psd("contact1.force"), rtol=CSV_RTOL, atol=0)
    np.testing.assert_allclose(data[:, 2], stiff.psd("rail1.acc"), rtol=CSV_RTOL, atol=0)
    # and the override reached the solver: a stiffer pad raises the wheel-rail force
    # (measured on this grid: variance x1.094, PSD changed by up to x3 near the P2 resonance)
    assert stiff.variance("contact1.force") > 1.05 * base.variance("contact1.force")
    assert np.max(np.abs(data[:, 1] / base.psd("contact1.force") - 1)) > 0.3
    assert _comment_toml(comments)["track"]["fastener"]["k"] == 1.2e8


def test_repeated_set_and_independent_coupling(tmp_path):
    out = tmp_path / "b.csv"
    assert main(["psd", *SMALL_N, "--set", "vehicle.primary.c=8e4", "--set", "track.ballast.c=9e4",
                 "--coupling", "independent", "--channels", "bogie1.bounce.acc", "--out", str(out)]) == 0
    _, data, comments = read_csv(out)
    sys_ = load_system(overrides={"vehicle.primary.c": 8e4, "track.ballast.c": 9e4})
    ref = solve(sys_, speed_kmh=250.0, f=default_frequencies(n=120), coupling="independent")
    np.testing.assert_allclose(data[:, 1], ref.psd("bogie1.bounce.acc"), rtol=CSV_RTOL, atol=0)
    assert "coupling = independent" in comments


def test_set_irregularity_file_is_relative_to_cwd(tmp_path, monkeypatch):
    from freqsolver.spectra import german_low

    W = np.geomspace(0.01, 20.0, 400)  # [rad/m], covers 2 pi f / v for 0.2-100 Hz at 250 km/h
    rows = "\n".join(f"{w:.17g},{s:.17g}" for w, s in zip(W, german_low()(W)))
    (tmp_path / "spec.csv").write_text("Omega_rad_per_m,S_m2_per_rad_per_m\n" + rows + "\n")
    monkeypatch.chdir(tmp_path)
    assert main(["psd", *SMALL_N, "--set", "irregularity.kind=table", "--set", "irregularity.file=spec.csv",
                 "--channels", "contact1.force", "--out", "t.csv"]) == 0
    _, data, comments = read_csv(tmp_path / "t.csv")
    sys_ = load_system(overrides={"irregularity.kind": "table", "irregularity.file": str(tmp_path / "spec.csv")})
    ref = solve(sys_, speed_kmh=250.0, f=default_frequencies(n=120))
    np.testing.assert_allclose(data[:, 1], ref.psd("contact1.force"), rtol=CSV_RTOL, atol=0)
    assert _comment_toml(comments)["irregularity"]["file"] == str(tmp_path / "spec.csv")


def test_plot_option_writes_png(tmp_path):
    png = tmp_path / "sub" / "fig.png"
    assert main(["psd", *SMALL_N, "--out", str(tmp_path / "a.csv"), "--plot", str(png)]) == 0
    data = png.read_bytes()
    assert data.startswith(PNG_SIGNATURE) and len(data) > 20_000


@pytest.mark.parametrize("args, field", [
    (["--set", "track.fastener.kk=1"], "track.fastener.kk"),          # unknown key
    (["--set", "track.fastener.k=-1e6"], "track.fastener.k"),         # non-positive stiffness
    (["--set", "track.fastener.k=0"], "track.fastener.k"),
    (["--set", "track.fastener.k=stiff"], "track.fastener.k"),        # non-numeric
    (["--set", "track.fastener.k"], "--set"),                         # no '='
    (["--set", "=1e8"], "--set"),
    (["--speed-kmh", "0"], "--speed-kmh"),                            # refused when parsed (freqsolver.cliopts)
    (["--speed-kmh", "-100"], "--speed-kmh"),
    (["--fmin", "10", "--fmax", "10"], "fmax"),                       # fmin >= fmax
    (["--fmin", "0"], "fmin"),
    (["--fmax", "5000"], "fmax"),                                     # above 0.95 x pinned-pinned
    (["--n", "1"], "n"),
    (["--coupling", "bogus"], "--coupling"),                          # argparse's own check
    (["--system", "/nonexistent/system.toml"], "--system"),           # missing file
    (["--channels", "carbody.roll.acc"], "channel"),
    (["--speed-kmh", "fast"], "--speed-kmh"),                         # argparse type check
])
def test_bad_input_exits_2_with_message(tmp_path, capsys, args, field):
    out = tmp_path / "never.csv"
    assert main(["psd", *args, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "error" in err and field in err, err
    assert "Traceback" not in err
    assert not out.exists()


def test_error_messages_say_what_is_allowed(tmp_path, capsys):
    assert main(["psd", "--fmax", "5000", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("freqsolver: error: fmax = 5000.0: must be <= 1370.0 Hz")
    assert main(["psd", "--set", "track.fastener.k=-1", "--out", str(tmp_path / "x.csv")]) == 2
    assert capsys.readouterr().err.strip() == "freqsolver: error: track.fastener.k = -1.0: must be > 0 (N/m)"


def test_missing_required_out_and_command(capsys):
    assert main(["psd"]) == 2
    assert "--out" in capsys.readouterr().err
    assert main([]) == 2


@pytest.mark.parametrize("argv", [["--help"], ["psd", "--help"], ["study", "--help"], ["channels", "--help"]])
def test_help_exits_0(argv, capsys):
    assert main(argv) == 0
    assert "usage: freqsolver" in capsys.readouterr().out


def test_help_text_explains_units_and_gives_examples(capsys):
    main(["psd", "--help"])
    text = " ".join(capsys.readouterr().out.split())  # argparse wraps at the terminal's width
    for s in ("[km/h]", "one-sided", "(m/s^2)^2/Hz", "N^2/Hz", "default: 250 km/h", "default 2000",
              "example", "--set", "track.fastener.k=1.2e8"):
        assert s in text, s


def test_channels_command_lists_vocabulary(capsys):
    assert main(["channels"]) == 0
    lines = capsys.readouterr().out.splitlines()[1:]
    assert len(lines) == len(ALL_CHANNELS) == 86  # 82 + contact1..4.compression
    assert lines[2].split() == ["carbody.bounce.acc", "m/s^2", "(m/s^2)^2/Hz"]
    assert lines[-1].split() == ["contact4.compression", "m", "m^2/Hz"]  # the compressions come last


# ---- io helpers ----------------------------------------------------------------


def test_atomic_write_failure_keeps_old_file_and_no_temp(tmp_path, monkeypatch):
    target = tmp_path / "a.csv"
    target.write_text("old")

    def broken_replace(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk full"):
        atomic_write_bytes(target, b"new")
    assert target.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]


def test_atomic_write_respects_umask(tmp_path):
    old = os.umask(0o022)
    try:
        atomic_write_bytes(tmp_path / "m.bin", b"x")
    finally:
        os.umask(old)
    assert (tmp_path / "m.bin").stat().st_mode & 0o777 == 0o644


def test_write_csv_rejects_unknown_channel_before_writing(tmp_path, baseline):
    res = solve(baseline, speed_kmh=250.0, f=default_frequencies(n=10))
    with pytest.raises(ModelInputError, match="nope.acc"):
        write_csv(res, tmp_path / "x.csv", ["contact1.force", "nope.acc"])
    assert list(tmp_path.iterdir()) == []


def test_write_permission_error_exits_1(tmp_path, capsys):
    if os.geteuid() == 0:
        pytest.skip("root ignores directory permissions")
    d = tmp_path / "ro"
    d.mkdir()
    d.chmod(0o500)
    try:
        assert main(["psd", *SMALL_N, "--out", str(d / "a.csv")]) == 1
    finally:
        d.chmod(0o700)
    assert "cannot write" in capsys.readouterr().err


# ---- as a program ----------------------------------------------------------------


def _run(cmd, tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run(cmd, capture_output=True, text=True, cwd=tmp_path, env=env, timeout=120)


def test_python_dash_m(tmp_path):
    p = _run([sys.executable, "-m", "freqsolver", "psd", *SMALL_N, "--channels", "contact1.force",
              "--out", "m.csv"], tmp_path)
    assert p.returncode == 0, p.stderr
    cols, data, _ = read_csv(tmp_path / "m.csv")
    assert cols == ["f_hz", "contact1.force"] and data.shape == (120, 2)
    p = _run([sys.executable, "-m", "freqsolver", "psd", "--speed-kmh", "-1", "--out", "m2.csv"], tmp_path)
    assert p.returncode == 2
    assert p.stderr.splitlines()[-1] == ("freqsolver psd: error: argument --speed-kmh: -1 is not allowed: "
                                         "a finite speed > 0 [km/h], e.g. 250") and "Traceback" not in p.stderr


def test_installed_console_script(tmp_path):
    exe = shutil.which("freqsolver", path=str(Path(sys.executable).parent)) or shutil.which("freqsolver")
    if exe is None:
        pytest.skip("freqsolver console script not installed")
    p = _run([exe, "psd", "--n", "20", "--out", "c.csv"], tmp_path)
    assert p.returncode == 0, p.stderr
    assert "RMS over 0.2-100 Hz" in p.stdout
    p = _run([exe, "psd", "--set", "nosuch.key=1", "--out", "c.csv"], tmp_path)
    assert p.returncode == 2 and "nosuch.key" in p.stderr and "Traceback" not in p.stderr


def test_psd_frame_moving_writes_the_moving_solution_and_its_lines(tmp_path, capsys, baseline):
    """``--frame moving`` writes exactly ``solve(..., frame="moving")``: the 58 channels' PSDs and,
    beside them, the sleeper-passing lines (100 km/h: f_s = 46.3 Hz inside the grid)."""
    out = tmp_path / "m.csv"
    assert main(["psd", "--frame", "moving", "--speed-kmh", "100", *SMALL_N, "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert "moving frame" in text and "m.lines.csv" in text
    ref = solve(baseline, speed_kmh=100, f=default_frequencies(n=120), frame="moving")
    columns, data, comments = read_csv(out)
    assert columns[1:] == list(ref.channels) and len(columns) == 63  # f + 62 moving channels
    assert "frame = moving" in "\n".join(comments)
    for j, name in enumerate(ref.channels, start=1):
        np.testing.assert_allclose(data[:, j], ref.psd(name), rtol=CSV_RTOL, err_msg=name)
    rows = [r for r in (tmp_path / "m.lines.csv").read_text().splitlines() if not r.startswith("#")]
    cols = rows[0].split(",")
    lines = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
    f_l, A = ref.lines("contact1.force")
    np.testing.assert_allclose(lines[:, cols.index("f_hz")], f_l, rtol=CSV_RTOL)
    np.testing.assert_allclose(lines[:, cols.index("contact1.force")], np.abs(A), rtol=CSV_RTOL)
    np.testing.assert_allclose(lines[:, cols.index("contact1.force.phase_deg")], np.degrees(np.angle(A)), rtol=1e-9)
    assert f_l[0] == pytest.approx(100 / 3.6 / baseline.track.l, rel=1e-12)


def test_psd_frame_moving_rejects_a_channel_the_frame_lacks(tmp_path, capsys):
    out = tmp_path / "m.csv"
    assert main(["psd", "--frame", "moving", *SMALL_N, "--channels", "sleeper1.acc", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "sleeper1.acc" in err and "Traceback" not in err and not out.exists()


def test_study_frame_moving_solves_every_case_in_the_moving_frame(tmp_path, capsys, baseline):
    study = tmp_path / "s.toml"
    study.write_text('baseline_speed_kmh = 250.0\n[speed]\ntitle = "speed"\nfigure = 5\n'
                     '[[speed.case]]\nlabel = "100 km/h"\nspeed_kmh = 100.0\n'
                     '[[speed.case]]\nlabel = "300 km/h"\nspeed_kmh = 300.0\n')
    out = tmp_path / "st"
    assert main(["study", "--frame", "moving", "--study-file", str(study), *SMALL_N, "--out", str(out)]) == 0
    assert "moving frame" in capsys.readouterr().out
    columns, data, comments = read_csv(out / "speed" / "300-km-h.csv")
    ref = solve(baseline, speed_kmh=300, f=default_frequencies(n=120), frame="moving")
    assert "frame = moving" in "\n".join(comments) and len(columns) == 63
    np.testing.assert_allclose(data[:, columns.index("contact4.force")], ref.psd("contact4.force"), rtol=CSV_RTOL)


# ---- --contact / --closure ------------------------------------------------------------


def _contact_of(comments):
    import json

    line = next(c for c in comments if c.startswith("contact = "))
    return json.loads(line[len("contact = "):])


@pytest.mark.parametrize("closure", ["force", "compression"])
def test_psd_contact_equivalent_records_k_eq_of_solve(tmp_path, capsys, baseline, closure):
    out = tmp_path / "e.csv"
    assert main(["psd", *SMALL_N, "--contact", "equivalent", "--closure", closure, "--channels", "contact1.force",
                 "--out", str(out)]) == 0
    ref = solve(baseline, speed_kmh=250.0, f=default_frequencies(n=120), contact="equivalent", closure=closure)
    _, data, comments = read_csv(out)
    got = _contact_of(comments)
    # JSON writes repr(float): the stiffnesses read back bit for bit
    assert got["law"] == "equivalent" and got["closure"] == closure
    assert got["k"] == list(ref.contact.k) and got["k_ratio"] == ref.contact.k_ratio.tolist()
    assert got["kh"] == baseline.kh and got["iterations"] == ref.contact.iterations >= 1
    np.testing.assert_allclose(data[:, 1], ref.psd("contact1.force"), rtol=CSV_RTOL, atol=0)
    assert f"{closure} closure" in capsys.readouterr().out
    # the extra line keeps the parameter block reloadable
    assert _comment_toml(comments)["track"]["fastener"]["k"] == 6.5e7


def test_psd_contact_defaults_to_linear(tmp_path):
    out = tmp_path / "l.csv"
    assert main(["psd", *SMALL_N, "--channels", "contact1.force", "--out", str(out)]) == 0
    got = _contact_of(read_csv(out)[2])
    assert got["law"] == "linear" and got["closure"] is None and got["k_ratio"] == [1.0] * 4


def test_psd_contact_refused_where_the_closure_fails(tmp_path, capsys, baseline):
    # A_v x 300: the compression closure's mean compression turns negative (docs/contact.md section 4)
    out = tmp_path / "never.csv"
    A = baseline.irregularity.A_v * 300
    assert main(["psd", *SMALL_N, "--contact", "equivalent", "--closure", "compression",
                 "--set", f"irregularity.A_v={A!r}", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("freqsolver: error: contact = 'equivalent'") and "--contact" in err
    assert "Traceback" not in err and not out.exists()
    assert main(["psd", "--contact", "hertz", "--out", str(out)]) == 2
    assert "--contact" in capsys.readouterr().err
    assert main(["psd", "--closure", "mean", "--out", str(out)]) == 2
    assert "--closure" in capsys.readouterr().err


def test_comfort_json_and_csv_carry_the_contact(tmp_path, baseline):
    import json

    ref = solve(baseline, speed_kmh=250.0, f=default_frequencies(n=120), contact="equivalent")
    assert main(["comfort", *SMALL_N, "--contact", "equivalent", "--out", str(tmp_path / "c.json")]) == 0
    d = json.loads((tmp_path / "c.json").read_text())
    assert d["contact"]["k"] == list(ref.contact.k) and d["contact"]["closure"] == "force"
    assert main(["comfort", *SMALL_N, "--contact", "equivalent", "--out", str(tmp_path / "c.csv")]) == 0
    line = next(ln for ln in (tmp_path / "c.csv").read_text().splitlines() if ln.startswith("# contact: "))
    assert json.loads(line[len("# contact: "):])["k_ratio"] == ref.contact.k_ratio.tolist()
    # the figures are those of the equivalent response
    row = next(ln for ln in (tmp_path / "c.csv").read_text().splitlines() if ln.startswith("safety,force_rms,wheel1"))
    assert float(row.split(",")[3]) == pytest.approx(ref.rms("contact1.force"), rel=1e-12)


def test_study_contact_equivalent(tmp_path, baseline):
    study = tmp_path / "s.toml"
    study.write_text('baseline_speed_kmh = 250.0\n[speed]\ntitle = "speed"\nfigure = 5\n'
                     '[[speed.case]]\nlabel = "300 km/h"\nspeed_kmh = 300.0\n')
    out = tmp_path / "st"
    assert main(["study", "--contact", "equivalent", "--study-file", str(study), *SMALL_N, "--out", str(out)]) == 0
    _, data, comments = read_csv(out / "speed" / "300-km-h.csv")
    ref = solve(baseline, speed_kmh=300, f=default_frequencies(n=120), contact="equivalent")
    assert _contact_of(comments)["k"] == list(ref.contact.k)
