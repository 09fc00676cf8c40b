"""The recording written by a forked worker (``verify.overlap``) equals the one written in-process.

The forked path runs in a fresh interpreter (a subprocess), as in the command-line
tools: this test process has imported rerun already (``test_rerunlog``), and
:func:`verify.overlap.can_fork` refuses to fork a process that has. Both
recordings are read back with ``rerun.chunk.RrdReader`` and compared entity by
entity, component by component: the same bits, since both come from the same
:class:`~verify.rerunlog.RecordingWriter` on the same log.
"""

from __future__ import annotations

import multiprocessing
import os
import subprocess
import sys
import textwrap
import threading

import numpy as np
import pytest

from freqsolver import load_system
from timesim.mcaplog import read_log
from timesim.run import RunConfig, run
from verify import overlap
from verify.overlap import RecordingJob, can_fork

from .test_rerunlog import PNG_A, PNG_B, Readback

CAN_FORK_HERE = (sys.platform.startswith("linux") and "fork" in multiprocessing.get_all_start_methods()
                 and len(os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else range(os.cpu_count() or 1)) >= 2)
needs_fork = pytest.mark.skipif(not CAN_FORK_HERE, reason="not Linux, or a single CPU: the recording is "
                                                          "always written in-process here")
IMAGES = {"fixed/contact1.force": PNG_A, "fixed/carbody.bounce.acc": PNG_B}
TEXTS = {"summary": "# Summary\n\nall bands pass"}


@pytest.fixture(scope="module")
def log_path(tmp_path_factory):
    path = tmp_path_factory.mktemp("overlap") / "fixed.mcap"
    run(load_system(), RunConfig(mode="fixed", seed=4, duration=0.5, ramp=0.1, settle=0.2), path, progress=False)
    return path


def _in_fresh_process(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def both(log_path):
    """(background .rrd, in-process .rrd), both written in one fresh process from one log in memory."""
    d = log_path.parent
    proc = _in_fresh_process(f"""
        import sys
        from timesim.mcaplog import read_log
        from verify.overlap import RecordingJob, can_fork
        assert can_fork(), "a fresh process with fork and two CPUs must be able to fork"
        log = read_log({str(log_path)!r})
        images, texts = {IMAGES!r}, {TEXTS!r}
        with RecordingJob(log, {str(d / 'bg.rrd')!r}) as job:
            assert job.background
            job.close(psd_images=images, texts=texts)
        assert "rerun" not in sys.modules, "the worker imports rerun, not this process"
        assert job.worker_s > 0
        with RecordingJob(log, {str(d / 'fg.rrd')!r}, background=False) as job:
            job.close(psd_images=images, texts=texts)
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return Readback(d / "bg.rrd"), Readback(d / "fg.rrd")


def _columns(tables: dict) -> dict:
    # the recording's start time is rerun's wall clock at the stream's creation
    return {e: {k: v.to_pylist() for k, v in comps.items() if k != "RecordingInfo:start_time"}
            for e, comps in tables.items()}


@needs_fork
def test_forked_worker_writes_the_same_recording(both, log_path):
    bg, fg = both
    assert bg.entities == fg.entities
    assert _columns(bg.static) == _columns(fg.static)  # images, notes, names, units, colours, the scene's statics
    assert set(bg.temporal) == set(fg.temporal)
    for entity in fg.temporal:
        names = set().union(*(rb.schema.names for rb in fg.temporal[entity])) - {"rerun.controls.RowId"}
        for name in sorted(names):
            if name in ("time",):
                assert np.array_equal(bg.times(entity), fg.times(entity)), entity
                continue
            a, b = bg.component(entity, name), fg.component(entity, name)
            assert a.dtype == b.dtype and np.array_equal(a, b), (entity, name)
    # every signal is there, bit for bit (the in-process writer's own round trip is test_rerunlog's)
    log = read_log(log_path)
    names = bg.static["/full_rate/force"]["SeriesLines:names"].to_pylist()[0]
    vals = bg.component("/full_rate/force", "Scalars:scalars", width=len(names))
    assert np.array_equal(vals[:, names.index("contact1.force")], log.signal("contact1.force").values)
    assert sorted(bg.view_classes()) == sorted(fg.view_classes()) and len(bg.blueprints) == 1


@needs_fork
def test_an_error_in_the_worker_reaches_the_caller_and_leaves_no_file(log_path):
    out = log_path.parent / "bad.rrd"
    proc = _in_fresh_process(f"""
        from timesim.mcaplog import read_log
        from verify.overlap import RecordingJob
        log = read_log({str(log_path)!r})
        try:
            with RecordingJob(log, {str(out)!r}) as job:
                assert job.background
                job.close(psd_images={{"x": b"not an image"}})
        except ValueError as e:
            print("ValueError:", e)
        with RecordingJob(log, {str(out)!r}) as job:  # left without close: the partial file goes
            pass
        with RecordingJob({str(log_path.parent / 'missing.mcap')!r}, {str(out)!r}) as job:
            try:
                job.close()
            except FileNotFoundError as e:
                print("FileNotFoundError")
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "ValueError: psd_images['x'] is not a PNG (or JPEG) image" in proc.stdout
    assert "FileNotFoundError" in proc.stdout
    assert not out.exists() and not out.with_name(out.name + ".part").exists()


@needs_fork
def test_a_killed_worker_is_an_error_not_a_hang(log_path):
    out = log_path.parent / "killed.rrd"
    proc = _in_fresh_process(f"""
        import multiprocessing, os, signal
        from concurrent.futures.process import BrokenProcessPool
        from timesim.mcaplog import read_log
        from verify.overlap import RecordingJob
        log = read_log({str(log_path)!r})
        try:
            with RecordingJob(log, {str(out)!r}) as job:
                (worker,) = multiprocessing.active_children()
                os.kill(worker.pid, signal.SIGKILL)
                job.close()
        except BrokenProcessPool:
            print("BrokenProcessPool")
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "BrokenProcessPool" in proc.stdout
    assert not out.exists() and not out.with_name(out.name + ".part").exists()


@needs_fork
def test_a_ctrl_c_to_the_whole_group_leaves_the_worker_to_the_parent(log_path):
    """A terminal's Ctrl-C reaches the worker too: it ignores it (no traceback of its own on stderr), and the
    parent's interruption aborts it through the pool: no recording, no partial file."""
    out = log_path.parent / "interrupted.rrd"
    proc = _in_fresh_process(f"""
        import multiprocessing, os, signal, time
        from freqsolver.interrupt import Interrupted, handle_signals
        from timesim.mcaplog import read_log
        from verify.overlap import RecordingJob
        log = read_log({str(log_path)!r})
        try:
            with handle_signals(), RecordingJob(log, {str(out)!r}) as job:
                job._started.result()
                (worker,) = multiprocessing.active_children()
                os.kill(worker.pid, signal.SIGINT)  # what the group's Ctrl-C sends the worker
                time.sleep(0.5)
                assert worker.is_alive()
                os.kill(os.getpid(), signal.SIGINT)  # and the parent
                time.sleep(5)
        except Interrupted:
            print("Interrupted")
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "Interrupted" in proc.stdout and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    assert not out.exists() and not out.with_name(out.name + ".part").exists()


@needs_fork
def test_verify_compare_writes_its_recording_from_the_worker(tmp_path_factory):
    """The command as users run it: a fresh process, so the worker is used; the recording holds the report's images."""
    import json

    d = tmp_path_factory.mktemp("cli")
    run(load_system(), RunConfig(mode="fixed", seed=4, duration=3.0, ramp=0.2, settle=0.3), d / "fixed.mcap",
        progress=False)
    out = d / "out"
    proc = subprocess.run([sys.executable, "-c", "import sys; from verify.cli import main; sys.exit(main())",
                           "compare", str(d / "fixed.mcap"), "--fmin", "8", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    # exit 1 is the verdict: a 3 s record is too short for the car body's displacement bands (window leakage)
    assert proc.returncode in (0, 1) and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    timings = json.loads((out / "summary.json").read_text())["timings_s"]
    assert timings["rrd_background"] > 0 and timings["rrd"] >= 0
    rb = Readback(out / "recording.rrd")
    psd = sorted(e for e in rb.static if e.startswith("/psd/"))
    assert "/psd/fixed/contact1.force" in psd and len(psd) >= 5  # the report's figure channels
    assert "fixed mode: " in rb.static["/notes/summary"]["TextDocument:text"].to_pylist()[0][0]
    names = rb.static["/full_rate/force"]["SeriesLines:names"].to_pylist()[0]
    vals = rb.component("/full_rate/force", "Scalars:scalars", width=len(names))
    assert np.array_equal(vals[:, names.index("contact4.force")], read_log(d / "fixed.mcap").signal("contact4.force").values)


def test_in_process_path_leaves_no_partial_file_either(log_path, tmp_path):
    out = tmp_path / "r.rrd"
    with pytest.raises(ValueError, match="reserved"):
        with RecordingJob(read_log(log_path), out, background=False) as job:
            job.close(texts={"recording": "x"})
    assert not out.exists() and not out.with_name(out.name + ".part").exists()


def test_no_fork_beside_other_threads_or_after_rerun():
    # a fresh process: this one has rerun imported (test_rerunlog) and may hold other tests' threads
    proc = _in_fresh_process("""
        import sys, threading
        from verify.overlap import RecordingJob, can_fork
        print("fresh", can_fork())
        stop = threading.Event()
        t = threading.Thread(target=stop.wait)
        t.start()
        print("thread", can_fork(), RecordingJob("x.mcap", "x.rrd").background)
        stop.set()
        t.join()
        print("joined", can_fork())
        import rerun
        print("rerun", can_fork())
    """)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert proc.stdout.split() == ["fresh", str(CAN_FORK_HERE), "thread", "False", "False", "joined",
                                   str(CAN_FORK_HERE), "rerun", "False"]
    assert not can_fork() and RecordingJob("x.mcap", "x.rrd").background is False  # here: rerun is imported
    assert overlap._writer is None  # nothing of a worker in this process
