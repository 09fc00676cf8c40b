"""Shared fixtures. Named tolerances live in tests/tolerances.py."""

from __future__ import annotations

import pytest

from freqsolver import load_system


@pytest.fixture(scope="session")
def baseline():
    """The packaged baseline system."""
    return load_system()


@pytest.fixture(scope="session")
def run_task_once():
    """``verify.campaign.run_task(spec, None, False)`` memoised on the task's content key for the session.

    A task's result is a deterministic function of its key (only ``timings`` are wall clock), so the tests
    that each need the same small campaign task (the baseline's fixed 2 s task of tests/verify/test_campaign.py
    and test_summary.py) share one computation; every call returns its own deep copy.
    """
    import copy

    from verify.campaign import run_task, task_key

    done: dict = {}

    def run(spec: dict) -> dict:
        key = task_key(spec)
        if key not in done:
            done[key] = run_task(spec, None, False)
        return copy.deepcopy(done[key])

    return run
