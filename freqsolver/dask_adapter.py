"""The Dask distributed adapter: the only module that imports ``dask``/``distributed``.

Campaigns (``verify campaign``) and sweeps (``freqsolver sweep``) run their tasks on
Dask: a :class:`distributed.LocalCluster` of process workers (one thread each: Exudyn and
numpy hold the GIL in places) by default, or any running cluster given by its scheduler
address (``dask scheduler`` + ``dask worker``, dask-jobqueue, Kubernetes). Scheduling,
retries of tasks that raise (``retries=``), re-running tasks lost with a killed worker
and poison-task detection (``distributed.scheduler.allowed-failures``) are Dask's; this
module only opens the client, submits content-addressed tasks under their own keys and
reports them as they finish, with a progress bar.

Who may run code on the cluster: a Dask worker runs whatever a client connected to its
scheduler submits, and Dask's ``tcp://`` protocol neither authenticates nor encrypts. The
local cluster therefore binds every port to 127.0.0.1; a ``tls://`` scheduler is reached
with the certificates of Dask's own configuration (:class:`distributed.security.Security`:
``distributed.comm.tls.ca-file``, ``.client.cert``, ``.client.key``), and a ``tcp://``
address on another host is logged as a warning (:func:`check_scheduler`).
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import logging
import os
import time
import warnings
from typing import Callable, Iterator, Mapping

from .errors import ModelInputError
from .progress import ProgressLine

__all__ = ["open_client", "run_tasks", "TaskProgress", "n_workers", "check_scheduler", "is_loopback",
           "TLS_CLIENT_KEYS", "CONNECT_TIMEOUT_S"]

#: How long a client waits for a scheduler given by address [s].
CONNECT_TIMEOUT_S = 10.0

#: Dask configuration keys a ``tls://`` client reads (through ``Security()``), with their
#: environment variables; ``key`` may be left out when the key is appended to the cert file.
TLS_CLIENT_KEYS = {
    "distributed.comm.tls.ca-file": "DASK_DISTRIBUTED__COMM__TLS__CA_FILE",
    "distributed.comm.tls.client.cert": "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT",
    "distributed.comm.tls.client.key": "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY",
}

# Not warnings.warn: that prints the source line too. With no logging configured (the
# command-line tools), Python's last-resort handler prints the bare message: one line on stderr.
_log = logging.getLogger(__name__)


def is_loopback(host: str) -> bool:
    """Whether a host name or IP address is this machine's loopback interface.

    Parameters
    ----------
    host : str
        ``localhost``, an IPv4/IPv6 address (brackets allowed) or a host name.

    Returns
    -------
    bool
        True for ``localhost``, 127.0.0.0/8 and ::1 (also IPv4-mapped). Other names are not
        resolved (no DNS traffic, and a name may resolve differently elsewhere): False.
    """
    host = host.strip().strip("[]").rstrip(".").lower()
    if host == "localhost" or host.endswith(".localhost"):
        return True
    try:
        ip = ipaddress.ip_address(host.split("%")[0])  # drop an IPv6 zone index
    except ValueError:
        return False
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_loopback


def _scheduler_address(scheduler: str) -> str:
    """The address in ``scheduler``: itself, or the ``address`` of a scheduler JSON file."""
    if not scheduler.endswith(".json"):
        return scheduler
    if not os.path.isfile(scheduler):
        raise ModelInputError("--scheduler", scheduler, "scheduler file not found")
    try:
        with open(scheduler, encoding="utf-8") as fh:
            address = json.load(fh)["address"]
        if not isinstance(address, str):
            raise TypeError(address)
    except (OSError, ValueError, KeyError, TypeError):
        raise ModelInputError("--scheduler", scheduler, "not a Dask scheduler file (`dask scheduler "
                              "--scheduler-file`: JSON with an \"address\")") from None
    return address


def _tls_config_missing() -> str:
    allowed = ", ".join(f"{k} ({v})" for k, v in TLS_CLIENT_KEYS.items())
    return ("a tls:// scheduler needs the client's certificates in Dask's configuration: set " + allowed
            + " with dask.config.set, those environment variables or a YAML file in ~/.config/dask/ "
            "(see docs/campaign.md, Security)")


def _check_tls_config(scheduler: str) -> None:
    """Raise :class:`ModelInputError` unless Dask's configuration holds usable client certificates."""
    import dask
    from distributed.security import Security

    if dask.config.get("distributed.client.security-loader", None):
        return  # the site's own loader supplies the Security object (Dask calls it)
    try:
        sec = Security()  # reads distributed.comm.tls.* from dask.config, like Client(address) does
    except (ValueError, TypeError) as exc:  # e.g. an unsupported distributed.comm.tls.min-version
        raise ModelInputError("--scheduler", scheduler, f"Dask's TLS configuration is invalid: {exc}") from None
    missing = [k for k, v in (("distributed.comm.tls.ca-file", sec.tls_ca_file),
                              ("distributed.comm.tls.client.cert", sec.tls_client_cert)) if not v]
    if missing:
        raise ModelInputError("--scheduler", scheduler, f"{', '.join(missing)} not set; " + _tls_config_missing())
    try:
        sec.get_connection_args("client")  # loads CA, cert and key now: a bad file is bad input, not "no answer"
    except (OSError, ValueError) as exc:  # ssl.SSLError is an OSError
        raise ModelInputError("--scheduler", scheduler, f"the TLS files of Dask's configuration (ca-file "
                              f"{sec.tls_ca_file!r}, client.cert {sec.tls_client_cert!r}, client.key "
                              f"{sec.tls_client_key!r}) cannot be used: {exc}") from None


def check_scheduler(scheduler: str, *, warn: bool = True) -> str | None:
    """Check a ``--scheduler`` before connecting; return (and log) the security warning, if any.

    Parameters
    ----------
    scheduler : str
        ``tls://HOST:PORT``, ``tcp://HOST:PORT`` or a scheduler JSON file holding one of them.
    warn : bool
        Log the warning (False: only check, e.g. before a command makes its output folder;
        :func:`open_client` checks again and warns).

    Returns
    -------
    str or None
        The warning logged (one line, logger ``freqsolver.dask_adapter``) for an
        unauthenticated protocol (``tcp://``) on a host other than loopback; None otherwise.
        Nothing is sent over the network.

    Raises
    ------
    ModelInputError
        For an address that is not ``tcp://``/``tls://`` HOST:PORT, an unreadable scheduler
        file, or a ``tls://`` address without usable certificates in Dask's configuration.
    """
    from distributed.comm.addressing import parse_address, parse_host_port

    address = _scheduler_address(scheduler)
    shown = scheduler if address == scheduler else f"{scheduler} ({address})"
    scheme, loc = parse_address(address)
    if "://" not in address or scheme not in ("tcp", "tls", "inproc", "ucx"):
        raise ModelInputError("--scheduler", shown, "must be tls://HOST:PORT or tcp://HOST:PORT (or a scheduler "
                              "JSON file)")
    if scheme == "inproc":
        return None  # same process: no network
    try:
        host, _ = parse_host_port(loc)
    except ValueError as exc:
        raise ModelInputError("--scheduler", shown, f"must be {scheme}://HOST:PORT ({exc})") from None
    if scheme == "tls":
        _check_tls_config(shown)
        return None
    if is_loopback(host):
        return None
    msg = (f"warning: --scheduler {shown}: Dask's {scheme}:// protocol is unauthenticated and unencrypted: "
           f"whoever can reach {host} on that port can run code on the workers; use tls:// (docs/campaign.md, "
           "Security)")
    if warn:
        _log.warning(msg)
    return msg


def _ignore_sigint_plugin():
    """A worker plugin for the local cluster: its worker processes ignore SIGINT (set up again on a restarted one).

    A Ctrl-C goes to the terminal's whole process group. This process answers it (the command stops with one
    line and closes the cluster, :mod:`freqsolver.interrupt`); a worker that took it too printed asyncio's
    ``KeyboardInterrupt`` traceback, 66 lines per worker (seen with ``freqsolver sweep`` and ``verify
    campaign``). SIGTERM stays as it is: the nannies stop their workers with it. (A class made here, not at
    module level: ``distributed`` is imported only when a cluster is used; cloudpickle ships it by value.)
    """
    from distributed.diagnostics.plugin import WorkerPlugin

    class IgnoreSigint(WorkerPlugin):
        def setup(self, worker) -> None:
            import signal
            import threading

            if threading.current_thread() is threading.main_thread():  # signal handlers: the main thread only
                signal.signal(signal.SIGINT, signal.SIG_IGN)

    return IgnoreSigint()


@contextlib.contextmanager
def open_client(scheduler: str | None = None, workers: int | None = None, *, timeout_s: float | None = None) -> Iterator:
    """A connected :class:`distributed.Client` (closed, with its local cluster, on exit).

    Parameters
    ----------
    scheduler : str, optional
        ``tls://HOST:PORT`` or ``tcp://HOST:PORT`` of a running scheduler, or a scheduler
        JSON file (``dask scheduler --scheduler-file``). None: start a local cluster, every
        port on 127.0.0.1. Checked by :func:`check_scheduler` before connecting: ``tls://``
        takes its certificates from Dask's configuration (:data:`TLS_CLIENT_KEYS`), and
        ``tcp://`` on a host other than loopback logs a warning.
    workers : int, optional
        Local cluster size (default: one process per core); not with ``scheduler``.
    timeout_s : float, optional
        How long to wait for the scheduler [s]; default :data:`CONNECT_TIMEOUT_S`.

    Raises
    ------
    ModelInputError
        For both options, a bad worker count, a bad address, a ``tls://`` address without
        certificates in Dask's configuration, or a scheduler that does not answer (or refuses
        the client's certificate).
    """
    from distributed import Client, LocalCluster

    if scheduler is not None and workers is not None:
        raise ModelInputError("--workers", workers, "give either --scheduler or --workers, not both")
    if workers is not None and (isinstance(workers, bool) or not isinstance(workers, int) or workers < 1):
        raise ModelInputError("--workers", workers, "must be a whole number >= 1")
    if scheduler is None:
        n = workers or (os.cpu_count() or 1)
        with warnings.catch_warnings():
            # the scheduler's small HTTP server (health routes; no dashboard) moves off a busy port 8787
            warnings.filterwarnings("ignore", message="Port .* is already in use")
            # host: scheduler, workers, nannies and the HTTP server on loopback only (tcp:// has no
            # authentication); Dask's default, stated so that a change of default cannot widen it
            cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None,
                                   host="127.0.0.1",
                                   silence_logs=40)  # logging.ERROR: no worker chatter on the console
        client = Client(cluster)
        try:
            client.register_plugin(_ignore_sigint_plugin(), name="railvib-ignore-sigint")
            yield client
        finally:
            client.close()
            cluster.close()
        return
    timeout_s = CONNECT_TIMEOUT_S if timeout_s is None else timeout_s
    check_scheduler(scheduler)
    kw = {"scheduler_file": scheduler} if scheduler.endswith(".json") else {"address": scheduler}
    tls = _scheduler_address(scheduler).startswith("tls://")
    try:
        # no security= : Client(address) builds Security() from Dask's configuration itself
        # (or calls distributed.client.security-loader), as check_scheduler assumed
        client = Client(timeout=f"{timeout_s}s", **kw)
    except (OSError, TimeoutError) as exc:
        why = ("; a tls:// scheduler also refuses a client whose certificate its CA did not sign" if tls else "")
        raise ModelInputError("--scheduler", scheduler,
                              f"no Dask scheduler answered within {timeout_s:g} s ({type(exc).__name__}){why}; start "
                              "one with `dask scheduler` or leave --scheduler out for a local cluster") from None
    try:
        yield client
    finally:
        client.close()


def n_workers(client) -> int:
    """Number of worker threads the client's cluster has now.

    Parameters
    ----------
    client : distributed.Client
    """
    return int(sum(client.nthreads().values()))


class TaskProgress(ProgressLine):
    """A one-line campaign progress bar on stderr: done / running / failed, rate and ETA.

    Parameters
    ----------
    total : int
        Tasks to run in this session.
    label : str
    skipped : int
        Tasks already finished (``--resume``), shown but not timed.
    enabled : bool
    stream : file, optional
        Default ``sys.stderr``.
    """

    def __init__(self, total: int, label: str, skipped: int = 0, enabled: bool = True, stream=None):
        super().__init__(label, enabled, stream)
        self.total, self.skipped = total, skipped
        self.done = self.failed = self.running = 0

    def _status(self, wall: float) -> tuple[float, str]:
        finished = self.done + self.failed
        frac = finished / self.total if self.total else 1.0
        eta = f"{wall / finished * (self.total - finished):5.0f} s" if finished else "   -- s"
        extra = f" (+{self.skipped} resumed)" if self.skipped else ""
        return frac, (f"{finished}/{self.total}{extra}  done {self.done}  running {self.running}  "
                      f"failed {self.failed}  {wall:5.0f} s  ETA {eta} ")


def run_tasks(client, fn: Callable, tasks: Mapping[str, tuple], on_result: Callable, *, retries: int = 2,
              progress: TaskProgress | None = None) -> dict:
    """Submit ``fn(*args)`` for every task under its own key; report each as it finishes.

    Parameters
    ----------
    client : distributed.Client
    fn : callable
        Importable on the workers (a module-level function).
    tasks : mapping of str to tuple
        Task key (a content hash: a resubmission after a client restart is the same
        task) -> positional arguments (small: text and numbers, not arrays).
    on_result : callable
        ``on_result(key, result)`` on the client, once per finished task, in the
        order they finish (write the result there: a killed client keeps what it wrote).
    retries : int
        Dask retries of a task that raises; a task that kills its worker is re-run by
        the scheduler (up to ``distributed.scheduler.allowed-failures`` times).
    progress : TaskProgress, optional

    Returns
    -------
    dict
        Key -> error text for the tasks that failed after their retries.
    """
    from distributed import as_completed

    keys = list(tasks)
    futures = [client.submit(fn, *tasks[k], key=k, retries=retries, pure=False) for k in keys]
    errors: dict = {}
    ac = as_completed(futures)
    pending = set(keys)
    while not ac.is_empty():
        batch = ac.next_batch(block=False)
        if not batch:
            if progress is not None:
                try:
                    # processing() also lists tasks queued on a worker: cap at the threads
                    busy = {k for ks in client.processing().values() for k in ks}
                    progress.running = min(len(busy & pending), n_workers(client))
                except Exception:  # noqa: BLE001 - the bar is informative only
                    pass
                progress.redraw()
            time.sleep(0.25)
            continue
        for fut in batch:
            pending.discard(fut.key)
            if fut.status == "finished":
                on_result(fut.key, fut.result())
                if progress is not None:
                    progress.done += 1
            else:
                exc = fut.exception()
                errors[fut.key] = f"{type(exc).__name__}: {exc}"
                if progress is not None:
                    progress.failed += 1
            fut.release()
        if progress is not None:
            progress.running = min(progress.running, len(pending))
            progress.redraw()
    if progress is not None:
        progress.running = 0
        progress.finish()
    return errors
