"""``freqsolver sweep``: sampling, chunked evaluation on Dask, Sobol indices, outputs, bad input."""

from __future__ import annotations

import numpy as np
import pytest

from freqsolver import cli, load_system, solve
from freqsolver.parquet import read_table
from freqsolver.spectral import band_quadrature
from freqsolver.sweep import ISHIGAMI_INDICES, evaluate_chunk, load_sweep, run_sweep, third_octave


def _write(path, body):
    path.write_text(body)
    return path


SMALL = """
[sweep]
name = "small"
method = "saltelli"
n = 8
chunk = 10
channels = ["contact1.force", "carbody.bounce.acc"]
band_range_hz = [1.0, 80.0]
frequencies = { fmin = 0.5, fmax = 100.0, n = 200 }
bootstrap = 20
[parameters."vehicle.primary.c"]
range = [20.0e3, 120.0e3]
[parameters."vehicle.secondary.k"]
range = [0.1e6, 1.2e6]
dist = "log_uniform"
[parameters.speed_kmh]
range = [100.0, 300.0]
"""


@pytest.fixture(scope="module")
def local2():
    """A LocalCluster of 2 process workers shared by the tests of this file (its scheduler address)."""
    import warnings

    from distributed import LocalCluster

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message="Port .* is already in use")  # the health server moves port
        c = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None)
    with c:
        yield c.scheduler_address


def test_ishigami_indices_within_bootstrap_intervals(tmp_path, local2):
    """The closed-form Ishigami indices (a = 7, b = 0.1) lie inside SALib's bootstrap intervals,
    computed through the sweep's own sampling, chunking, Dask and analysis path."""
    f = _write(tmp_path / "ishigami.toml", """
[sweep]
model = "ishigami"
method = "saltelli"
n = 2048
chunk = 4096
bootstrap = 300
confidence = 0.99
[parameters.x1]
range = [-3.141592653589793, 3.141592653589793]
[parameters.x2]
range = [-3.141592653589793, 3.141592653589793]
[parameters.x3]
range = [-3.141592653589793, 3.141592653589793]
""")
    sw = load_sweep(f)
    assert sw.X.shape == (2048 * 5, 3)  # Saltelli without second order: N (D + 2)
    res = run_sweep(sw, tmp_path / "out", scheduler=local2, progress=False)
    si = res["sobol"]
    for k in ("S1", "ST"):
        est, half = si[k][0, 0], si[f"{k}_conf"][0, 0]
        exact = np.array(ISHIGAMI_INDICES[k])
        assert np.all(np.abs(est - exact) <= half), (k, est, half, exact)
        assert np.all(half < 0.1)  # the intervals are informative at N = 2048
    t = read_table(tmp_path / "out" / "sobol.parquet")
    assert len(t["parameter"]) == 3 and np.all(t["ST_lo"] <= t["ST_hi"])


def test_sweep_independent_of_workers_bit_for_bit_and_resume(tmp_path, local2):
    sw = load_sweep(_write(tmp_path / "small.toml", SMALL))
    assert sw.X.shape == (8 * 5, 3)
    r1 = run_sweep(sw, tmp_path / "w1", workers=1, progress=False)
    r2 = run_sweep(sw, tmp_path / "w2", scheduler=local2, progress=False)
    assert r1["n_chunks"] == 4
    np.testing.assert_array_equal(r1["rms"], r2["rms"])
    # and equal to the chunks evaluated here, without Dask
    here = np.concatenate([evaluate_chunk(sw.model, sw.names, sw.X[i:i + 10]) for i in range(0, 40, 10)])
    np.testing.assert_array_equal(here, r1["rms"])

    # resume: drop one chunk; only that one is recomputed, the others are not rewritten
    chunks = sorted((tmp_path / "w2" / "chunks").glob("*.npy"))
    stamp = {c.name: c.stat().st_mtime_ns for c in chunks[1:]}
    chunks[0].unlink()
    with pytest.raises(Exception, match="--resume"):
        run_sweep(sw, tmp_path / "w2", workers=1, progress=False)
    r3 = run_sweep(sw, tmp_path / "w2", scheduler=local2, resume=True, progress=False)
    assert r3["skipped"] == 3
    for name, t in stamp.items():
        assert (tmp_path / "w2" / "chunks" / name).stat().st_mtime_ns == t
    np.testing.assert_array_equal(r3["rms"], r1["rms"])


def test_band_rms_is_the_solver_and_bands_are_iec(tmp_path, local2):
    """Each row is the solver's RMS over its band, integrated on the band's Gauss-Legendre nodes:
    sample 0 equals a direct solve at the sweep's frequencies to round-off, and the band variances
    add up to the variance over the span of the bands (adjacent bands share edges) of a dense
    trapezoidal integral (4000 log-spaced points: within 1e-3)."""
    from verify.bands import third_octave_bands  # an independent implementation (tests may import verify)

    ref = third_octave_bands(1.0, 80.0, rule="centres")
    ours = third_octave(1.0, 80.0)
    np.testing.assert_allclose(ours, [[b.fc, b.f1, b.f2] for b in ref], rtol=1e-12)

    sw = load_sweep(_write(tmp_path / "small.toml", SMALL))
    assert len(sw.model["f"]) == 200 and sum(sw.model["nodes_per_band"]) == 200
    f, W = band_quadrature(ours, sw.model["nodes_per_band"])
    np.testing.assert_array_equal(f, sw.model["f"])
    rms = evaluate_chunk(sw.model, sw.names, sw.X[:2])
    x = sw.X[0]
    sys_ = load_system().with_overrides({"vehicle.primary.c": x[0], "vehicle.secondary.k": x[1]})
    res = solve(sys_, speed_kmh=x[2], f=f)
    # the sweep solves with the compiled chain (engine="compiled"), bit for bit
    fast = solve(sys_, speed_kmh=x[2], f=f, engine="compiled")
    assert np.array_equal(rms[0], np.sqrt(np.stack([fast.psd(c) for c in sw.model["channels"]]) @ W.T))
    dense = solve(sys_, speed_kmh=x[2], f=np.geomspace(0.5, 100.0, 4000))
    for c, name in enumerate(sw.model["channels"]):
        np.testing.assert_allclose(rms[0, c], np.sqrt(W @ res.psd(name)), rtol=1e-12)
        total = dense.variance(name, band=(ours[0, 1], ours[-1, 2]))
        np.testing.assert_allclose(np.sum(rms[0, c] ** 2), total, rtol=1e-3)
    # the table carries every sample's parameter values under their keys
    r = run_sweep(sw, tmp_path / "o", scheduler=local2, progress=False)
    t = read_table(tmp_path / "o" / "samples.parquet")
    assert len(t["rms"]) == 40 * 2 * ours.shape[0]
    m = (t["sample"] == 7) & (t["channel"] == "carbody.bounce.acc")
    assert np.all(t["vehicle.secondary.k"][m] == sw.X[7, 1])
    np.testing.assert_array_equal(t["rms"][m], r["rms"][7, 1])
    assert (tmp_path / "o" / "sobol.png").stat().st_size > 10_000


def test_moving_frame_sweep_is_the_moving_solver(tmp_path):
    """``frame = "moving"``: each row is the moving-frame solver's time-averaged RMS over the band
    (the random part; the deterministic sleeper-passing lines are not in it), to round-off."""
    body = SMALL.replace('method = "saltelli"', 'method = "lhs"\nframe = "moving"').replace("n = 8", "n = 2")
    body = body.replace("n = 200 }", "n = 120 }")
    sw = load_sweep(_write(tmp_path / "moving.toml", body))
    rms = evaluate_chunk(sw.model, sw.names, sw.X[:1])
    x = sw.X[0]
    sys_ = load_system().with_overrides({"vehicle.primary.c": x[0], "vehicle.secondary.k": x[1]})
    bands = np.asarray(sw.model["bands"])
    f, W = band_quadrature(bands, sw.model["nodes_per_band"])
    res = solve(sys_, speed_kmh=x[2], f=f, frame="moving")
    stat = solve(sys_, speed_kmh=x[2], f=f)
    for c, name in enumerate(sw.model["channels"]):
        np.testing.assert_allclose(rms[0, c], np.sqrt(W @ res.psd(name)), rtol=1e-12)
    # and it is not the stationary answer: the wheel-rail force departs at the high bands (sleeper passing)
    b = bands.shape[0] - 1
    assert abs(rms[0, 0, b] / np.sqrt(W[b] @ stat.psd("contact1.force")) - 1) > 1e-3


def test_grid_and_lhs_designs(tmp_path):
    g = load_sweep(_write(tmp_path / "g.toml", SMALL.replace('method = "saltelli"', 'method = "grid"')
                          .replace("n = 8", "n = 3")))
    assert g.X.shape == (27, 3)
    assert np.allclose(np.unique(g.X[:, 2]), [100.0, 200.0, 300.0])
    assert np.allclose(np.unique(g.X[:, 1]), [0.1e6, np.sqrt(0.1e6 * 1.2e6), 1.2e6])  # log-uniform: geometric grid
    h = load_sweep(_write(tmp_path / "h.toml", SMALL.replace('method = "saltelli"', 'method = "lhs"')
                          .replace("n = 8", "n = 10")))
    # Latin hypercube: each of the 10 equal-probability strata of every parameter holds one sample
    strata = np.floor((h.X[:, 2] - 100.0) / 20.0).astype(int)
    assert sorted(strata) == list(range(10))


@pytest.mark.parametrize("edit, field", [
    (('[parameters.speed_kmh]', '[parameters."track.fastener.q"]'), "parameters.track.fastener.q"),
    (("range = [100.0, 300.0]", "range = [300.0, 300.0]"), "parameters.speed_kmh.range"),
    (('"carbody.bounce.acc"]', '"carbody.wobble.acc"]'), "sweep.channels"),
    (("bootstrap = 20", "bootstrap = 20\nbogus = 1"), "sweep.bogus"),
    (("n = 8", "n = 6"), "sweep.n"),
    (("n = 200 }", "n = 79 }"), "sweep.frequencies.n"),  # < 4 quadrature nodes per band for the 20 bands
    (("bootstrap = 20", 'bootstrap = 20\nframe = "sideways"'), "sweep.frame"),
    (('channels = ["contact1.force",', 'frame = "moving"\nchannels = ["sleeper1.disp",'), "sweep.channels"),
    (('range = [20.0e3, 120.0e3]', 'range = [20.0e3, 120.0e3]\ndist = "cauchy"'), "parameters.vehicle.primary.c.dist"),
])
def test_bad_sweep_files_exit_2_naming_the_field(tmp_path, capsys, edit, field):
    f = _write(tmp_path / "bad.toml", SMALL.replace(*edit))
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err


def test_unreadable_file_and_unreachable_scheduler(tmp_path, capsys, monkeypatch):
    from freqsolver import dask_adapter

    assert cli.main(["sweep", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "SWEEP" in err and "nope.toml" in err and "Traceback" not in err
    monkeypatch.setattr(dask_adapter, "CONNECT_TIMEOUT_S", 1.0)
    f = _write(tmp_path / "ok.toml", SMALL)
    assert cli.main(["sweep", str(f), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler" in err and "Traceback" not in err


def test_a_ctrl_c_to_the_whole_group_gives_one_line_and_resume_completes(tmp_path):
    """A terminal's Ctrl-C reaches the whole process group, the local cluster's worker processes too: the
    command answers with exit 130 and its one line, and no worker prints a traceback (they ignore SIGINT:
    freqsolver.dask_adapter._ignore_sigint_plugin; before, each printed asyncio's 66-line KeyboardInterrupt
    traceback); ``--resume`` as the line says then completes."""
    import os
    import signal
    import subprocess
    import sys
    import time

    body = SMALL.replace("n = 8\nchunk = 10", "n = 64\nchunk = 4")  # 320 samples in 80 chunks: still running
    toml = _write(tmp_path / "long.toml", body)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "freqsolver", "sweep", str(toml), "--out", str(out), "--workers", "2", "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)
    t0 = time.monotonic()
    while not any((out / "chunks").glob("*.npy")) and p.poll() is None and time.monotonic() - t0 < 120:
        time.sleep(0.05)
    assert p.poll() is None, "the sweep ended before the first chunk could be interrupted"
    os.killpg(p.pid, signal.SIGINT)  # what the terminal sends on Ctrl-C
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    lines = err.strip().splitlines()
    assert "Traceback" not in err and len(lines) == 1 and "interrupted (SIGINT)" in lines[0], err
    assert "--resume" in lines[0]
    r = subprocess.run(cmd + ["--resume"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert (out / "summary.json").exists() and len(list((out / "chunks").glob("*.npy"))) == 80
