"""The driver of keyed Dask work, shared by ``freqsolver sweep`` and ``verify campaign``.

Both expand their input into content-addressed tasks (key -> arguments), find the keys whose result
is on disk already, refuse to mix with them unless resuming (:func:`check_resume`), and run the rest
on a Dask client, writing each result as it arrives (:func:`run_keyed`). What a task computes, where
its result goes and what is built from the results afterwards stays with each driver.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable, Mapping

from .errors import ModelInputError

__all__ = ["check_resume", "run_keyed"]


def check_resume(out: str | Path, done, resume: bool, what: str) -> None:
    """Refuse a results folder that holds finished work of this run, unless resuming.

    Parameters
    ----------
    out : str or Path
        The results folder (``--out``).
    done : collection of str
        Keys of this run whose results are in ``out`` already.
    resume : bool
        ``--resume``: finished keys are skipped.
    what : str
        What the keys are, for the message, e.g. ``"chunks of this sweep"``.

    Raises
    ------
    ModelInputError
        ``done`` is not empty and ``resume`` is False (exit 2: nothing is overwritten by accident).
    """
    if done and not resume:
        raise ModelInputError("--out", str(out), f"already holds {len(done)} {what}; pass --resume to continue it, "
                              "or choose another folder")


def run_keyed(fn: Callable, todo: Mapping[str, tuple], write: Callable, *, label: str, skipped: int = 0,
              scheduler: str | None = None, workers: int | None = None, retries: int = 2,
              progress: bool = True) -> tuple[dict, float]:
    """Run ``fn(*todo[key])`` for every key on Dask, handing each result to ``write(key, result)``.

    Nothing is started when ``todo`` is empty.

    Parameters
    ----------
    fn : callable
        The task (picklable: it runs in the workers).
    todo : mapping of str to tuple
        Key -> positional arguments of ``fn``.
    write : callable
        ``write(key, result)``, called in this process as each result arrives (e.g. an atomic write).
    label : str
        Title of the progress bar, e.g. ``"sweep smoke"``.
    skipped : int
        Keys finished before (shown in the progress bar).
    scheduler, workers
        As :func:`freqsolver.dask_adapter.open_client` (``--scheduler``, ``--workers``).
    retries : int
        Retries of a failed task.
    progress : bool
        Progress bar on stderr.

    Returns
    -------
    errors : dict of str to str
        Key -> message of the tasks that failed after their retries.
    wall_s : float
        Seconds from the client's start to the last result (without starting the cluster) [s]; 0 if nothing ran.
    """
    if not todo:
        return {}, 0.0
    from .dask_adapter import TaskProgress, open_client, run_tasks

    with open_client(scheduler, workers) as client:
        t0 = time.perf_counter()  # the throughput leaves out starting the cluster
        bar = TaskProgress(len(todo), label, skipped=skipped, enabled=progress)
        errors = run_tasks(client, fn, todo, write, retries=retries, progress=bar)
        return errors, time.perf_counter() - t0
