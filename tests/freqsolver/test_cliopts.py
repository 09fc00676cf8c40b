"""The options the three command lines share (freqsolver.cliopts): one type, one message each."""

from __future__ import annotations

import pytest

from freqsolver.cli import main as freqsolver_main
from timesim.cli import main as timesim_main
from verify.cli import main as verify_main

# every subcommand that takes --speed-kmh, with just enough arguments to get to parsing it
SPEED_COMMANDS = [
    (freqsolver_main, "freqsolver", ["psd", "--out", "never.csv"]),
    (freqsolver_main, "freqsolver", ["comfort"]),
    (timesim_main, "timesim", ["run", "--out", "never.mcap"]),
    (timesim_main, "timesim", ["import", "never.csv", "--out", "never.mcap"]),
    (verify_main, "verify", ["run", "--out", "never"]),
    (verify_main, "verify", ["compare", "never.mcap"]),
    (verify_main, "verify", ["audit", "--out", "never"]),
]
SYSTEM_COMMANDS = SPEED_COMMANDS + [
    (freqsolver_main, "freqsolver", ["study", "--out", "never"]),
    (freqsolver_main, "freqsolver", ["audit", "--out", "never"]),
    (verify_main, "verify", ["power", "--out", "never"]),
]


def _last_line(err: str) -> str:
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("bad", ["0", "-100", "nan", "inf", "fast"])
def test_bad_speed_exits_2_with_the_same_message_in_every_cli(tmp_path, monkeypatch, capsys, bad):
    monkeypatch.chdir(tmp_path)
    shown = repr(bad) if bad == "fast" else bad  # a word that is no number is quoted
    for main, prog, argv in SPEED_COMMANDS:
        assert main([*argv, f"--speed-kmh={bad}"]) == 2
        err = capsys.readouterr().err
        assert _last_line(err) == (f"{prog} {argv[0]}: error: argument --speed-kmh: {shown} is not allowed: "
                                   "a finite speed > 0 [km/h], e.g. 250"), err
        assert "Traceback" not in err
    assert list(tmp_path.iterdir()) == []  # refused before anything was made


def test_missing_system_file_same_message_in_every_cli(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    for main, prog, argv in SYSTEM_COMMANDS:
        assert main([*argv, "--system", "nowhere.toml"]) == 2
        assert _last_line(capsys.readouterr().err) == (
            f"{prog} {argv[0]}: error: argument --system: nowhere.toml: no such file (a system TOML file is expected)")
    (tmp_path / "folder.toml").mkdir()
    for main, prog, argv in SYSTEM_COMMANDS[:3]:
        assert main([*argv, "--system", "folder.toml"]) == 2
        assert _last_line(capsys.readouterr().err).endswith(
            "error: argument --system: folder.toml: is a folder; a system TOML file is expected")


@pytest.mark.parametrize("main, prog, argv", [(freqsolver_main, "freqsolver", ["sweep", "smoke.toml", "--out", "x"]),
                                              (verify_main, "verify", ["campaign", "smoke.toml", "--out", "x"])])
def test_bad_workers_same_message(tmp_path, monkeypatch, capsys, main, prog, argv):
    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--workers", "0"]) == 2
    assert _last_line(capsys.readouterr().err) == (f"{prog} {argv[0]}: error: argument --workers: 0 is not allowed: "
                                                   "a whole number >= 1")


def test_system_and_set_reach_the_solver(tmp_path, monkeypatch):
    """--system PATH and --set land in the same System in every CLI: the parsed namespace's loader."""
    import argparse

    from freqsolver.cliopts import add_speed_option, add_system_options, system_from_args
    from freqsolver.params import load_system

    f = tmp_path / "s.toml"
    f.write_text(load_system().to_toml())
    p = argparse.ArgumentParser()
    add_system_options(p)
    add_speed_option(p)
    args = p.parse_args(["--system", str(f), "--set", "track.fastener.k=1.2e8"])
    s = system_from_args(args)
    assert s.track.support.kp == 1.2e8 and s.source == str(f) and args.speed_kmh == 250.0
    assert p.parse_args(["--speed-kmh", "300"]).speed_kmh == 300.0
