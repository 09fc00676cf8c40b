"""freqsolver.tasks: the keyed-task driver of the sweep and the campaign (resume check, client, run)."""

from __future__ import annotations

import contextlib
import math

import pytest

from freqsolver import tasks
from freqsolver.errors import ModelInputError


def test_check_resume_refuses_finished_work_unless_resuming(tmp_path):
    tasks.check_resume(tmp_path, set(), False, "chunks of this sweep")  # nothing finished: fine
    tasks.check_resume(tmp_path, {"a", "b"}, True, "chunks of this sweep")  # resuming: fine
    with pytest.raises(ModelInputError) as exc:
        tasks.check_resume(tmp_path, {"a", "b"}, False, "chunks of this sweep")
    assert exc.value.field == "--out" and str(exc.value) == (
        f"--out = {str(tmp_path)!r}: already holds 2 chunks of this sweep; pass --resume to continue it, "
        "or choose another folder")


def test_nothing_to_do_starts_no_cluster(monkeypatch):
    import freqsolver.dask_adapter as da

    monkeypatch.setattr(da, "open_client", lambda *a, **k: pytest.fail("a cluster was started for no work"))
    assert tasks.run_keyed(math.pow, {}, lambda k, r: None, label="x") == ({}, 0.0)


def test_every_result_is_written_under_its_key_and_failures_are_named(monkeypatch):
    from distributed import Client

    import freqsolver.dask_adapter as da

    seen = {}

    @contextlib.contextmanager
    def threaded(scheduler=None, workers=None):  # an in-process client: no worker processes to start
        seen["args"] = (scheduler, workers)
        with Client(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=None) as c:
            yield c

    monkeypatch.setattr(da, "open_client", threaded)
    got = {}
    todo = {"pow-2-10": (2.0, 10.0), "pow-3-4": (3.0, 4.0), "pow-bad": ("x", 1.0)}
    errors, wall = tasks.run_keyed(math.pow, todo, got.__setitem__, label="test", workers=1, retries=0,
                                   progress=False)
    assert got == {"pow-2-10": 1024.0, "pow-3-4": 81.0}  # 2^10 and 3^4, exactly
    assert list(errors) == ["pow-bad"] and "must be real number" in errors["pow-bad"]
    assert wall > 0 and seen["args"] == (None, 1)
