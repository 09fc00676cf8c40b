"""The Rerun recording written on the second core while this process draws the report.

Why a second process: in the cold post-processing of a 60 s, 2 kHz, all-channel
log (``benchmarks/bench_verify.py --quick``, 2 cores, load 0.9) the recording
stage took 1.41 s, of which 1.2 s was importing ``rerun`` (0.47 s), its
blueprint (0.27 s) and pandas (0.45 s, which pyarrow imports at its first
array) -- Python-level work that holds the GIL, so a thread would not overlap
it with the report (1.27 s, matplotlib). One forked worker imports all that and
writes every signal and the 3D scene while the report is drawn; the report's
PSD images, the notes and the blueprint are added at the end
(:class:`verify.rerunlog.RecordingWriter` is the recording in these two
halves). This is one stage overlapped with another inside one call, not a
scale-out: campaigns and sweeps scale out with Dask.

The worker is forked (:mod:`concurrent.futures` with the ``fork`` start
method), so it inherits the log already in memory: a
:class:`~timesim.mcaplog.SignalLog` is not picklable and reading it again
would cost the worker 0.45 s. Where forking is not safe or not possible
(not Linux, one CPU, or other Python threads in this process,
e.g. inside a Dask worker; or rerun already imported) :class:`RecordingJob` writes the whole recording
in this process at :meth:`RecordingJob.close`, with the same content.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Mapping

from freqsolver.io import part_path

__all__ = ["RecordingJob", "can_fork"]

_writer = None  # the worker's RecordingWriter, made by _start in the forked child
_args = None  # (log, path, kwargs), set by _init in the forked child


def can_fork() -> bool:
    """True when a forked worker can run beside this process.

    Needs Linux with the ``fork`` start method, at least two CPUs available to this
    process, no other Python thread (forking a threaded process can copy a
    lock another thread holds; native BLAS threads are fork-safe) and rerun
    not imported yet: then its native threads cannot be running, and the
    import, which is what the worker saves, is still to be paid.
    """
    # Linux only: macOS offers fork but its system libraries (Accelerate, which numpy may use) are not fork-safe
    if (not sys.platform.startswith("linux") or "fork" not in multiprocessing.get_all_start_methods()
            or "rerun" in sys.modules):
        return False
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return cpus >= 2 and threading.active_count() == 1


def _init(args) -> None:
    global _args
    _args = args
    # the parent owns an interruption (a terminal's Ctrl-C reaches the whole group): it asks this worker to
    # abort and shuts the pool down; the inherited handler raised here too and printed the worker's traceback
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _start() -> float:
    """Import rerun and write the log's data (the first half); returns the seconds it took."""
    global _writer
    t = time.perf_counter()
    from .rerunlog import RecordingWriter

    log, path, kwargs = _args
    _writer = RecordingWriter(log, path, **kwargs)
    return time.perf_counter() - t


def _close(psd_images: dict, texts: dict, active_tab) -> float:
    t = time.perf_counter()
    _writer.close(psd_images=psd_images, texts=texts, active_tab=active_tab)
    return time.perf_counter() - t


def _abort() -> None:
    if _writer is not None:
        _writer.abort()


class RecordingJob:
    """A recording of one log: its data written in a forked worker, closed on request.

    Use as a context manager: enter before the work to overlap (the worker
    starts, imports rerun and writes every signal and the 3D scene), call
    :meth:`close` with the PSD images once they are drawn. Leaving the block
    without :meth:`close` (e.g. on an error) deletes the partial file.

    Parameters
    ----------
    source : timesim.mcaplog.SignalLog or str or os.PathLike
        The log, or its MCAP file.
    path : str or os.PathLike
        The ``.rrd`` file to write.
    background : bool, optional
        Use the forked worker; default :func:`can_fork`.
    **kwargs
        Passed to :class:`verify.rerunlog.RecordingWriter` (``exaggeration``, ...).

    Attributes
    ----------
    background : bool
        Whether the worker is used.
    worker_s : float
        Seconds the worker spent (imports + both halves), after :meth:`close`; 0 in this process.
    """

    def __init__(self, source, path: str | os.PathLike, *, background: bool | None = None, **kwargs):
        self._args = (source, str(path), kwargs)
        self.path = Path(path)
        self.background = can_fork() if background is None else bool(background)
        self._pool = None
        self._started = None
        self._closed = False
        self.worker_s = 0.0

    def __enter__(self) -> "RecordingJob":
        if self.background:
            self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("fork"),
                                             initializer=_init, initargs=(self._args,))
            self._started = self._pool.submit(_start)  # forks now; the initializer's arguments are inherited
        return self

    def __exit__(self, *exc) -> None:
        if self._pool is not None:
            try:
                if not self._closed:  # the worker deletes its partial file (unless it died)
                    with contextlib.suppress(BrokenProcessPool):
                        self._pool.submit(_abort).exception()
            finally:
                self._pool.shutdown(wait=True, cancel_futures=True)
                self._pool = None
        if not self._closed:
            part_path(self.path).unlink(missing_ok=True)

    def close(self, *, psd_images: Mapping[str, bytes] | None = None, texts: Mapping[str, str] | None = None,
              active_tab: str | None = None) -> Path:
        """Finish the recording (arguments as for :func:`verify.rerunlog.write_recording`).

        Returns
        -------
        pathlib.Path
            ``path``.

        Raises
        ------
        Whatever :class:`~verify.rerunlog.RecordingWriter` raises, also from the worker;
        :class:`concurrent.futures.process.BrokenProcessPool` when the worker died.
        """
        images, notes = dict(psd_images or {}), dict(texts or {})
        if self._pool is None:
            from .rerunlog import write_recording

            source, path, kwargs = self._args
            write_recording(source, path, psd_images=images, texts=notes, active_tab=active_tab, **kwargs)
        else:
            started = self._started.result()
            self.worker_s = started + self._pool.submit(_close, images, notes, active_tab).result()
        self._closed = True
        return self.path
