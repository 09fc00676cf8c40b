"""``verify campaign`` on a real Dask engine: a LocalCluster, a scheduler and workers started as
subprocesses on 127.0.0.1, a worker killed mid-campaign, a client killed and resumed, bad input.

Tasks are tiny (2 s records, 5 channels summarised) and few (2 on the LocalCluster and on the
scheduler, 3 for the resume) so the file stays within ~60 s on 2 cores; the statistics of the verdicts
are the business of the packaged campaigns, not of these tests. The baseline's fixed task computed in
this process is shared (tests/conftest.py ``run_task_once``) by the bit-for-bit test, the moving-frame
test and tests/verify/test_summary.py.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from freqsolver.parquet import read_table
from verify import cli
from verify.campaign import load_campaign, run_campaign, run_task

BIN = Path(sys.executable).parent
CHANNELS = '["contact1.force", "carbody.bounce.acc", "bogie1.bounce.acc", "wheelset1.bounce.acc", "rail1.acc"]'


def _campaign(path: Path, seeds, cases='["track_stiffness/Case 1"]', extra: str = "", modes='["fixed"]') -> Path:
    path.write_text(f"""
[campaign]
name = "{path.stem}"
channels = {CHANNELS}
f_range_hz = [4.0, 80.0]
{extra}
[systems]
baseline = true
cases = {cases}
[run]
speeds_kmh = [250.0]
modes = {modes}
seeds = {seeds}
duration_s = 2.0
""")
    return path


def _stable(result: dict) -> str:
    """A task result without its wall-clock timings (the only part allowed to differ between runs)."""
    r = dict(result)
    r.pop("timings")
    r.pop("log")  # the kept log's name, or None where no log was kept
    return json.dumps(r, sort_keys=True)


def _results(out: Path) -> dict:
    return {f.stem: json.loads(f.read_text()) for f in sorted((out / "tasks").glob("*.json"))}


@pytest.fixture(scope="module")
def four(tmp_path_factory):
    """The 2-task campaign (baseline and one study case, seed 1) run on a LocalCluster of 2 workers
    (the name is from when it had 2 seeds: 4 tasks)."""
    d = tmp_path_factory.mktemp("camp4")
    camp = load_campaign(_campaign(d / "four.toml", "[1]", extra="keep_logs = true"))
    res = run_campaign(camp, d / "out", workers=2, progress=False)
    return camp, d / "out", res


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """`dask scheduler` and two `dask worker` processes on 127.0.0.1, stopped in the finalizer."""
    from distributed import Client

    d = tmp_path_factory.mktemp("cluster")
    sfile = d / "scheduler.json"
    common = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL, "start_new_session": True}
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sfile)], **common)]
    try:
        for _ in range(300):
            if sfile.exists() and sfile.stat().st_size > 0:
                break
            time.sleep(0.1)
        for i in range(2):
            procs.append(subprocess.Popen([str(BIN / "dask"), "worker", "--scheduler-file", str(sfile), "--nworkers", "1",
                                           "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard",
                                           "--name", f"w{i}"], **common))
        address = json.loads(sfile.read_text())["address"]
        with Client(address, timeout="30s") as c:
            c.wait_for_workers(2, timeout=60)
        yield address
    finally:
        for p in reversed(procs):  # each in its own session: the nanny and its worker go together
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        for p in procs:
            try:
                p.wait(timeout=15)
            except subprocess.TimeoutExpired:
                os.killpg(p.pid, signal.SIGKILL)
                p.wait()


def test_local_cluster_campaign_complete_and_tidy(four):
    camp, out, res = four
    assert res["n_tasks"] == 2 and res["finished"] == 2 and not res["errors"]
    results = _results(out)
    assert set(results) == set(camp.tasks)
    t = read_table(out / "campaign.parquet")
    # one row per (task, channel, band): the bands each task compared, for its 5 channels
    n_rows = sum(len(c["bands"]) for r in results.values() for c in r["channels"].values())
    assert len(t["task"]) == n_rows
    assert set(t["task"]) == set(camp.tasks)
    assert set(t["channel"]) == set(json.loads(CHANNELS))
    html = (out / "campaign.html").read_text()
    assert "false-alarm rate" in html and "pass rate" in html
    # keep_logs: every task's MCAP log, named by its key, read back with the task's run facts
    from timesim.mcaplog import read_log

    for k, r in results.items():
        assert r["log"] == f"{k}-fixed.mcap"
        log = read_log(out / "logs" / r["log"])
        assert int(log.metadata["seed"]) == r["config"]["seed"] and not log.partial


def test_task_equals_in_process_run_bit_for_bit(four, run_task_once):
    """A task computed by a Dask worker equals the same task computed here (one worker, no Dask): the
    baseline's, which test_moving_task_judged_in_its_own_frame computes here too (shared)."""
    camp, out, _ = four
    results = _results(out)
    (key,) = [k for k, spec in camp.tasks.items() if spec["case"] == "baseline"]
    here = run_task_once(camp.tasks[key])
    assert _stable(here) == _stable(results[key])


def test_scheduler_subprocess_with_a_worker_killed(four, cluster, tmp_path):
    """The same campaign submitted with --scheduler to a separate cluster, one worker SIGKILLed
    while it runs a task: it completes, every task exactly once, results equal bit for bit to
    the LocalCluster's."""
    from distributed import Client

    camp, out4, _ = four
    out = tmp_path / "via-scheduler"
    proc = subprocess.Popen([str(BIN / "verify"), "campaign", str(_campaign(tmp_path / "four.toml", "[1]")),
                             "--out", str(out), "--scheduler", cluster, "--no-progress"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    killed = None
    with Client(cluster, timeout="30s") as c:
        deadline = time.time() + 60
        while time.time() < deadline and killed is None and proc.poll() is None:
            busy = {w: ks for w, ks in c.processing().items() if ks}
            if busy:
                w = next(iter(busy))
                pid = c.run(os.getpid, workers=[w])[w]
                os.kill(pid, signal.SIGKILL)  # the nanny restarts it; the scheduler re-runs its task
                killed = (w, busy[w])
            time.sleep(0.1)
        stdout, stderr = proc.communicate(timeout=180)
        c.wait_for_workers(2, timeout=60)  # the nanny's restart, for the test that follows
    assert killed is not None, "no task was ever seen running"
    assert proc.returncode == 0, stderr
    a, b = _results(out4), _results(out)
    assert set(a) == set(b) == set(camp.tasks)  # each task once: one file per content key
    for k in a:
        assert _stable(a[k]) == _stable(b[k])
    t = read_table(out / "campaign.parquet")
    rows_per_task = {k: int(np.sum(t["task"] == k)) for k in camp.tasks}
    assert rows_per_task == {k: sum(len(ch["bands"]) for ch in r["channels"].values()) for k, r in b.items()}


def test_client_killed_then_resume_skips_finished(cluster, tmp_path):
    cfile = _campaign(tmp_path / "resume.toml", "{ start = 21, count = 3 }", cases="[]")
    out = tmp_path / "resume"
    proc = subprocess.Popen([str(BIN / "verify"), "campaign", str(cfile), "--out", str(out), "--scheduler", cluster,
                             "--no-progress"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 120
    while time.time() < deadline and not list((out / "tasks").glob("*.json")):
        time.sleep(0.05)  # glob of a missing folder is empty
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    before = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in (out / "tasks").glob("*.json")}
    camp = load_campaign(cfile)
    assert 1 <= len(before) < len(camp.tasks), "the client was not killed mid-campaign"
    with pytest.raises(Exception, match="--resume"):
        run_campaign(camp, out, scheduler=cluster, progress=False)
    res = run_campaign(camp, out, scheduler=cluster, resume=True, progress=False)
    assert res["skipped"] == len(before) and res["ran"] == len(camp.tasks) - len(before)
    after = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in (out / "tasks").glob("*.json")}
    assert set(after) == {f"{k}.json" for k in camp.tasks}
    for name, v in before.items():
        assert after[name] == v  # not recomputed, not rewritten


@pytest.mark.parametrize("body, field", [
    ('[run]\nspeeds_kmh = [250.0]\nfactor = 3\n', "run.factor"),
    ('[run]\nseeds = []\n', "run.seeds"),
    ('[run]\nspeeds_kmh = []\n', "run.speeds_kmh"),
    ('[campaign]\nchannels = ["contact9.force"]\n', "campaign.channels"),
    ('[systems]\ncases = ["track_stiffness/Case 9"]\n', "systems.cases"),
    ('[run]\nmodes = ["sideways"]\n', "run.modes"),
    ('[[systems.custom]]\nname = "x"\nset = { "track.fastener.q" = 1.0 }\n', "track.fastener.q"),
    ('[run]\nduration_s = { fixed = -1.0 }\n', "run.duration_s.fixed"),
])
def test_bad_campaign_files_exit_2_naming_the_field(tmp_path, capsys, body, field):
    f = tmp_path / "bad.toml"
    f.write_text(body)
    assert cli.main(["campaign", str(f), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert field in err and "Traceback" not in err


def test_unreadable_file_and_unreachable_scheduler_exit_2(tmp_path, capsys, monkeypatch):
    from freqsolver import dask_adapter

    monkeypatch.setattr(dask_adapter, "CONNECT_TIMEOUT_S", 1.0)  # the answer is the same after 10 s
    assert cli.main(["campaign", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "o")]) == 2
    err = capsys.readouterr().err
    assert "CAMPAIGN" in err and "missing.toml" in err and "Traceback" not in err
    f = _campaign(tmp_path / "ok.toml", "[1]")
    # port 9 (discard) on 127.0.0.1: nothing listens there
    assert cli.main(["campaign", str(f), "--out", str(tmp_path / "o"), "--scheduler", "tcp://127.0.0.1:9",
                     "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--scheduler" in err and "Traceback" not in err


def test_binomial_interval_closed_forms():
    """Clopper-Pearson at the ends has closed forms: k = 0 -> [0, 1 - (a/2)^(1/n)], k = n -> [(a/2)^(1/n), 1]."""
    from verify.campaign import binomial_ci

    lo, hi = binomial_ci(0, 200, 0.95)
    assert lo == 0.0 and hi == pytest.approx(1 - 0.025 ** (1 / 200), rel=1e-9)
    lo, hi = binomial_ci(50, 50, 0.95)
    assert lo == pytest.approx(0.025 ** (1 / 50), rel=1e-9) and hi == 1.0


def _fake(mode, seed, bands, passed=True, ch="contact1.force"):
    return {"case": "baseline", "aliases": [], "spectrum": "system", "passed": passed,
            "config": {"mode": mode, "speed_kmh": 200.0, "seed": seed, "method": "random_phase", "confidence": 0.99},
            "channel_false_alarm": 1e-4, "channels": {ch: {"passed": passed, "bands": bands}}}


def test_departures_and_calibration_from_task_summaries():
    """Departure = band powers of the paired logs (measured) and of the two analytic spectra
    (predicted), not the ratio of the two verdicts' ratios (each is relative to its own frame)."""
    from verify.campaign import calibration, departures

    def band(fc, pe, ps, pm=None, ok=True):
        b = {"fc": fc, "f1": fc / 1.12, "f2": fc * 1.12, "ratio": 1.0, "ci_lo": 0.5, "ci_hi": 2.0, "passed": ok,
             "power_est": pe, "power_stationary": ps}
        return b if pm is None else {**b, "power_moving": pm}

    res = [_fake("fixed", 1, [band(10.0, 1.0, 1.0), band(50.0, 2.0, 2.0)]),
           _fake("moving", 1, [band(10.0, 1.1, 1.0, 1.05), band(50.0, 8.0, 2.0, 4.0)]),
           _fake("fixed", 2, [band(10.0, 1.0, 1.0), band(50.0, 1.0, 2.0, ok=False)], passed=False),
           _fake("moving", 2, [band(10.0, 1.0, 1.0, 1.05), band(50.0, 2.0, 2.0, 4.0)])]
    d = departures(res)
    # seed 1: max(|10 lg 1.1|, |10 lg 4|) = 6.02 dB; seed 2: 10 lg 2 = 3.01 dB; mean 4.52 dB
    assert d["measured"]["contact1.force"][200.0] == pytest.approx((10 * np.log10(4) + 10 * np.log10(2)) / 2)
    assert d["predicted"]["contact1.force"][200.0] == pytest.approx(10 * np.log10(2))
    assert d["at_hz"]["contact1.force"][200.0] == 50.0
    cf = calibration(res, mode="fixed")
    assert (cf["task"]["k"], cf["task"]["n"], cf["coverage"]["all"]["k"], cf["coverage"]["all"]["n"]) == (1, 2, 3, 4)
    assert cf["n_samples"] == 2  # the interval over seeds pools each seed's tasks
    cm = calibration(res, mode="moving")
    assert (cm["task"]["k"], cm["task"]["n"], cm["coverage"]["all"]["k"]) == (0, 2, 4)


def test_moving_task_judged_in_its_own_frame(tmp_path, run_task_once):
    """A moving task carries the moving-frame verdict; its band powers reproduce each verdict's
    ratio (measured over the analytic of its own frame) to the difference of the two analytic
    grids' integration (< 3 %), and the aggregate shows the moving calibration and the departure."""
    from verify.campaign import aggregate

    camp = load_campaign(_campaign(tmp_path / "mv.toml", "[1]", cases="[]", modes='["fixed", "moving"]'))
    assert len(camp.tasks) == 2
    (tmp_path / "o" / "tasks").mkdir(parents=True)
    for k, spec in camp.tasks.items():
        r = run_task_once(spec)  # the fixed one is also the LocalCluster campaign's baseline task
        mode = r["config"]["mode"]
        assert r["analytic"].startswith("moving frame" if mode == "moving" else "stationary")
        for c in r["channels"].values():
            for b in c["bands"]:
                ana = b["power_moving"] if mode == "moving" else b["power_stationary"]
                assert b["power_est"] / ana == pytest.approx(b["ratio"], rel=0.03)
        (tmp_path / "o" / "tasks" / f"{k}.json").write_text(json.dumps(r))
    agg = aggregate(tmp_path / "o", camp)
    assert agg["finished"] == 2 and set(agg["pass_rate"]) == {"fixed", "moving"}
    assert set(agg["departures"]["measured"]) == set(json.loads(CHANNELS))
    html = (tmp_path / "o" / "campaign.html").read_text()
    assert "moving-mode verdict" in html and "measured / predicted" in html


def test_task_key_is_the_content(tmp_path):
    """Same system, run and channels -> same key in any file; another channel list -> another key
    (the stored summary holds only its channels, so --resume must not reuse it)."""
    a = load_campaign(_campaign(tmp_path / "a.toml", "[1]", cases="[]"))
    b = load_campaign(_campaign(tmp_path / "b.toml", "[1]", cases="[]", extra="retries = 5"))
    cf = _campaign(tmp_path / "c.toml", "[1]", cases="[]")
    cf.write_text(cf.read_text().replace('"rail1.acc"]', '"rail2.acc"]'))
    c = load_campaign(cf)
    assert set(a.tasks) == set(b.tasks) and len(a.tasks) == 1
    assert set(a.tasks).isdisjoint(c.tasks)


def test_failing_task_keeps_its_log_passing_one_does_not(tmp_path, monkeypatch):
    """keep_logs = false: a passing task leaves no log behind; a failing one keeps its MCAP log under its key,
    complete and readable. The failure is forced cheaply: the second run replays the first (its log and its
    comparison) with every channel's verdict turned to failed, so one 2 s twin run serves both."""
    import copy

    import verify.pipeline as pipeline
    from timesim.mcaplog import read_log

    real, memo = pipeline.simulate_and_compare, {}

    def replay(system, vc, tmp):
        mode = vc.modes[0]
        if not memo:  # the real run; keep what a second run would have written
            cmp, runs, logs, timings = real(system, vc, tmp)
            memo.update(cmp=copy.deepcopy(cmp), runs=runs, timings=timings,
                        mcap=(Path(tmp) / f"{mode}.mcap").read_bytes())
            return cmp, runs, logs, timings
        (Path(tmp) / f"{mode}.mcap").write_bytes(memo["mcap"])
        cmp = copy.deepcopy(memo["cmp"])
        for c in cmp["modes"][mode]["channels"].values():
            c["passed"] = False
        return cmp, memo["runs"], None, dict(memo["timings"])

    monkeypatch.setattr(pipeline, "simulate_and_compare", replay)
    camp = load_campaign(_campaign(tmp_path / "kl.toml", "[1]", cases="[]"))
    assert not camp.keep_logs
    (key, spec), = camp.tasks.items()
    logs = tmp_path / "logs"
    ok = run_task(spec, str(logs), False)
    assert ok["passed"] and ok["log"] is None and not (logs.exists() and any(logs.iterdir()))
    bad = run_task(spec, str(logs), False)
    assert not bad["passed"] and bad["log"] == f"{key}-fixed.mcap"
    assert sorted(p.name for p in logs.iterdir()) == [bad["log"]]  # no .part left over
    log = read_log(logs / bad["log"])
    assert not log.partial and int(log.metadata["seed"]) == spec["config"]["seed"]
    assert bytes((logs / bad["log"]).read_bytes()) == memo["mcap"]  # the task's own log, not another


def _page_summary(**kw) -> dict:
    """The least campaign summary that campaign.html renders (what ``aggregate`` writes, no tasks' detail)."""
    rate = {"k": 4, "n": 4, "rate": 1.0, "ci": [0.3976, 1.0]}
    s = {"campaign": "smoke", "source": "smoke.toml", "version": "0.1.0", "description": "", "n_tasks": 4,
         "finished": 4, "pass_rate": {"mode": {"fixed": rate}, "case": {"baseline (fixed)": rate},
                                      "speed_kmh": {"250 (fixed)": rate}},
         "task_wall_s": {"median": 11.6, "total": 46.4}}
    return s | kw


def test_campaign_page_opens_with_its_verdict_and_its_own_description():
    from verify.campaign import _html, load_campaign

    desc = load_campaign("smoke.toml").description
    ok = _html(_page_summary(description=desc))
    assert "<strong>Every task passed</strong> — fixed: 4 of 4 tasks pass." in ok
    # the campaign's own warning, in a banner right under the verdict
    assert ok.index('id="verdict"') < ok.index('id="about"') < ok.index('id="run"')
    assert "not a validation" in desc and desc in ok
    bad = _html(_page_summary(n_tasks=5, pass_rate={"mode": {"fixed": {"k": 3, "n": 4, "rate": 0.75, "ci": [0.19, 0.99]}},
                                                    "case": {}, "speed_kmh": {}}))
    assert "1 of 4 finished tasks failed; 1 of 5 tasks did not finish" in bad and "false alarm" in bad
    assert "1 OF 4 FINISHED TASKS FAILED, 1 UNFINISHED" in bad  # the header says it too
