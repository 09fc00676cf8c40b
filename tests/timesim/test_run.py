"""End to end: `timesim run` in both modes writes complete, reproducible, recoverable logs."""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from freqsolver import load_system
from freqsolver.channels import ALL_CHANNELS
from timesim.cli import main
from timesim.mcaplog import read_log, recover
from timesim.model import FIXED_CHANNELS
from timesim.moving import MOVING_CHANNELS
from timesim.run import RunConfig, run

SHORT = dict(duration=0.5, ramp=0.2, settle=0.3, preview_decimation=20)


@pytest.fixture(scope="module")
def fixed_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("run") / "fixed.mcap"
    summary = run(load_system(), RunConfig(mode="fixed", seed=4, **SHORT), out, progress=False)
    return summary, read_log(out)


def test_fixed_log_is_complete(fixed_log):
    summary, log = fixed_log
    assert not log.partial and summary.path.exists()
    assert set(log.channels) == set(FIXED_CHANNELS) == set(ALL_CHANNELS)
    fs = 2000.0
    for name in ("contact1.force", "carbody.bounce.acc", "ballast4.disp", "irregularity3.acc"):
        sig = log.signal(name)
        assert sig.values.size == int(round(0.5 * fs)) == summary.samples
        assert sig.dt_ns == 500_000
        assert sig.t0_ns == 500_000_000  # ramp + settle = 0.5 s are not logged
        assert np.all(np.isfinite(sig.values)) and np.std(sig.values) > 0
    md = log.metadata
    assert md["mode"] == "fixed" and md["seed"] == "4" and md["synthesis"] == "random_phase"
    assert float(md["speed_kmh"]) == pytest.approx(250.0)
    tree = tomllib.loads(md["system_toml"])
    assert tree["track"]["fastener"]["k"] == 6.5e7
    for key in ("version_exudyn", "version_numpy", "version_mcap", "wall_start", "dt_s", "fs_hz", "logged_from_s"):
        assert key in md
    assert log.end["status"] == "complete"


def test_elements_per_bay_one_value_from_the_system(fixed_log, tmp_path):
    """Issue 18: the twin's rail takes its elements per bay from the run's system, so a log's system TOML
    and its ``elements_per_bay`` are one value: the default ``ne = 2`` overrides the baseline's
    ``track.fe_elements_per_bay = 4`` for the run and the log's TOML says 2; ``ne=None`` runs the system's
    own 4; a bad ``ne`` is refused naming the field."""
    from freqsolver.errors import ModelInputError
    from timesim.run import identity_metadata, run_system

    _, log = fixed_log
    md = log.metadata
    system = load_system()
    assert system.track.fe_elements == 4
    assert int(md["elements_per_bay"]) == tomllib.loads(md["system_toml"])["track"]["fe_elements_per_bay"] == 2
    assert tomllib.loads(identity_metadata(system, RunConfig())["system_toml"])["track"]["fe_elements_per_bay"] == 2
    cfg4 = RunConfig(mode="fixed", seed=4, ne=None, **SHORT)
    assert run_system(system, cfg4) is system
    assert run_system(system, RunConfig(ne=4)) is system
    run(system, cfg4, tmp_path / "ne4.mcap", progress=False)
    md4 = read_log(tmp_path / "ne4.mcap").metadata
    assert int(md4["elements_per_bay"]) == tomllib.loads(md4["system_toml"])["track"]["fe_elements_per_bay"] == 4
    assert int(md4["n_dof"]) > int(md["n_dof"])  # twice the rail elements: more coordinates
    for bad in (0, 1.5, "2"):
        with pytest.raises(ModelInputError, match="ne"):
            RunConfig(ne=bad).validate()


def test_same_seed_same_data_other_seed_other_data(tmp_path, fixed_log):
    _, log = fixed_log
    again = tmp_path / "again.mcap"
    run(load_system(), RunConfig(mode="fixed", seed=4, **SHORT), again, progress=False)
    log2 = read_log(again)
    for name in FIXED_CHANNELS:
        assert np.array_equal(log.signal(name).values, log2.signal(name).values), name
    other = tmp_path / "other.mcap"
    run(load_system(), RunConfig(mode="fixed", seed=5, **SHORT), other, progress=False)
    assert not np.array_equal(log.signal("irregularity1.disp").values, read_log(other).signal("irregularity1.disp").values)


def test_irregularity_channels_are_the_delayed_input(fixed_log):
    """Wheel j sees wheel 1's profile x_j / v later (here x_2 / v = 0.036 s = 72 samples)."""
    _, log = fixed_log
    r1 = log.signal("irregularity1.disp").values
    r2 = log.signal("irregularity2.disp").values
    lag = 2.5 / (250 / 3.6) * 2000.0  # 72.0 samples
    n = int(round(lag))
    assert abs(lag - n) < 1e-9
    np.testing.assert_allclose(r2[n:], r1[:-n], rtol=0, atol=1e-12 * np.abs(r1).max())


def test_moving_run_logs_its_channels(tmp_path):
    out = tmp_path / "moving.mcap"
    run(load_system(), RunConfig(mode="moving", seed=4, duration=0.25, ramp=0.1, settle=0.15), out, progress=False)
    log = read_log(out)
    assert set(log.channels) == set(MOVING_CHANNELS)
    assert not any(c.startswith(("sleeper", "ballast")) for c in log.channels)
    sig = log.signal("contact1.force")
    assert sig.values.size == 500 and sig.t0_ns == 250_000_000
    assert 1e2 < np.std(sig.values) < 1e5  # dynamic wheel-rail force, N


def test_a_killed_run_leaves_a_recoverable_part_file(tmp_path, monkeypatch):
    import timesim.model as model

    orig = model.FixedModel.outputs
    calls = {"n": 0}

    def dying(self, *a):
        calls["n"] += 1
        if calls["n"] > 2:
            raise KeyboardInterrupt  # the user pressed Ctrl-C after two blocks
        return orig(self, *a)

    monkeypatch.setattr(model.FixedModel, "outputs", dying)
    out = tmp_path / "killed.mcap"
    with pytest.raises(KeyboardInterrupt):
        run(load_system(), RunConfig(mode="fixed", seed=4, duration=2.0, ramp=0.1, settle=0.1, block=500), out,
            progress=False)
    part = tmp_path / "killed.mcap.part"
    assert part.exists() and not out.exists()
    partial = read_log(part)
    assert partial.partial
    rep = recover(part, out)
    log = read_log(out)
    assert log.end["status"] == "recovered"
    # two complete blocks of 500 logged samples each were written before the interruption
    assert log.signal("contact2.force").values.size == 1000
    assert rep.samples["contact2.force"] == 1000


def test_rerun_accepts_the_log(fixed_log):
    rerun = shutil.which("rerun") or (shutil.which("rerun", path=str(__import__("pathlib").Path(sys.executable).parent)))
    if rerun is None:
        pytest.skip("rerun CLI not installed")
    summary, _ = fixed_log
    for sub in ("info", "check"):
        res = subprocess.run([rerun, "mcap", sub, str(summary.path)], capture_output=True, text=True, timeout=120)
        assert res.returncode == 0, res.stderr[-2000:]


@pytest.mark.parametrize("argv,fragment", [
    (["run", "--speed-kmh", "0", "--out", "x.mcap"], "--speed-kmh"),
    (["run", "--fs", "3000", "--out", "x.mcap"], "fs"),
    (["run", "--dt", "3e-4", "--out", "x.mcap"], "dt"),
    (["run", "--duration", "-1", "--out", "x.mcap"], "duration"),
    (["run", "--set", "track.ballast.k=-5", "--out", "x.mcap"], "track.ballast.k"),
    (["run", "--fmax", "800", "--out", "x.mcap"], "fs"),
    (["recover", "does-not-exist.part"], "does-not-exist"),
    # beyond 0.6 of the baseline's critical speed (2745 km/h): exudyn.SolverError before the limit existed
    (["run", "--mode", "moving", "--speed-kmh", "5000", "--duration", "1", "--out", "x.mcap"], "critical speed 2745 km/h"),
])
def test_cli_bad_input_exit_2(tmp_path, monkeypatch, capsys, argv, fragment):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err
    assert not (tmp_path / "x.mcap").exists()


def test_cli_run_and_info(tmp_path, capsys):
    out = tmp_path / "cli.mcap"
    assert main(["run", "--duration", "0.2", "--ramp", "0.1", "--settle", "0.1", "--seed", "9", "--no-progress",
                 "--out", str(out)]) == 0
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "contact1.force" in text and "complete" in text
    assert main(["--help"]) == 0


def test_exudyn_module_choice_is_named_and_checked(tmp_path):
    """TIMESIM_EXUDYN_MODULE: the default loads exudynCPPfast where the CPU has AVX2 and says so in
    version_exudyn (its logs differ from the regular module's by round-off), without Exudyn's import notice
    on stdout; 'regular' loads the regular module; anything else is refused with exit 2, naming the variable."""
    import os

    code = "from timesim.exudyn_model import exudyn_version; print(exudyn_version())"
    env = dict(os.environ)
    env.pop("TIMESIM_EXUDYN_MODULE", None)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, check=True).stdout
    avx2 = "avx2" in open("/proc/cpuinfo").read().split() if sys.platform.startswith("linux") else False
    assert out.splitlines() == [out.strip()]  # one line: the notice was swallowed
    assert out.strip().endswith("(exudynCPPfast)") == avx2
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**env, "TIMESIM_EXUDYN_MODULE": "regular"}).stdout
    assert "(" not in out and out.strip()
    p = subprocess.run([sys.executable, "-m", "timesim.cli", "run", "--duration", "0.1", "--out", str(tmp_path / "x.mcap")],
                       capture_output=True, text=True, env={**env, "TIMESIM_EXUDYN_MODULE": "turbo"})
    assert p.returncode == 2 and "TIMESIM_EXUDYN_MODULE" in p.stderr and "turbo" in p.stderr
    assert "Traceback" not in p.stderr
