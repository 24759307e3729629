"""Running a batch on a Dask cluster: the scheduler's address checked and its identity asked within a timeout (one
line when it is not one), photos submitted in a bounded window."""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence

from engine.errors import MienError, reason
from engine.workflows.batch import BatchSettings, Job, JobResult, process

#: Seconds a scheduler has to accept a connection and answer Mien's first question.
SCHEDULER_TIMEOUT = 10.0
#: The address schemes of Dask's comms that reach another process (``inproc://`` is inside one process).
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss")


def connect_dask(address: str, timeout: float | None = None):
    """A ``distributed.Client`` of the Dask scheduler at ``address``, or one line saying why there is none: the
    address is malformed or of a kind Mien cannot use, nothing listens there, or what listens does not answer
    as a Dask scheduler within ``timeout`` (an open port that never answers held a batch for good).

    Parameters
    ----------
    address : str
        ``tcp://HOST:PORT`` (or ``tls://``, ``ws://``, ``wss://``; a bare ``HOST:PORT`` is tcp).
    timeout : float, optional
        Seconds for the connection and the first answer; None: ``SCHEDULER_TIMEOUT``.

    Returns
    -------
    distributed.Client
        Connected; the caller closes it.

    Raises
    ------
    MienError
        Dask not installed, a bad address, nothing listening, no answer in time, or not a Dask scheduler.
    """
    try:
        from dask.distributed import Client
    except ImportError:
        raise MienError("--scheduler needs Dask: pip install 'mien[dask]'") from None
    timeout = SCHEDULER_TIMEOUT if timeout is None else timeout
    address = _check_reachable(str(address), timeout)
    _ask_identity(address, timeout)
    try:
        return Client(address, timeout=timeout)
    except Exception as exc:  # noqa: BLE001 — whatever Dask raises, the batch ends in one line
        raise MienError(f"cannot connect to the Dask scheduler at {address}: {reason(exc)}") from None


def _ask_identity(address: str, timeout: float) -> None:
    """Ask the scheduler who it is, giving up after ``timeout`` seconds (Dask's own handshake waits for ever)."""
    import asyncio

    from distributed.core import rpc
    from distributed.security import Security

    async def ask():  # with the TLS settings of Dask's configuration, as the Client will use
        r = rpc(address, timeout=timeout, connection_args=Security().get_connection_args("client"))
        try:
            return await asyncio.wait_for(r.identity(), timeout)
        finally:
            await r.close_rpc()

    try:
        answer = asyncio.run(ask())
    except (TimeoutError, asyncio.TimeoutError):
        raise MienError(f"the Dask scheduler at {address} accepted the connection but did not answer within "
                        f"{timeout:g} s (is it a Dask scheduler?)") from None
    except Exception as exc:  # noqa: BLE001 — a garbage reply can raise anything, even MemoryError
        raise MienError(f"{address} did not answer as a Dask scheduler ({reason(exc)})") from None
    if not isinstance(answer, dict) or answer.get("type") != "Scheduler":
        raise MienError(f"{address} answered, but not as a Dask scheduler")


def run_dask(jobs: Sequence[Job], settings: BatchSettings, scheduler, on_result: Callable[[JobResult], None] | None = None,
             *, window: int = 2000) -> list[JobResult]:
    """Process ``jobs`` on a Dask cluster (``scheduler``: an address ``tcp://HOST:PORT`` or a ``Client``).

    At most ``window`` photos are in flight at once, so a batch of 10⁶ photos never floods the scheduler. The
    workers need Mien installed and the photos and the output folder at the same paths (a shared file system).

    Parameters
    ----------
    jobs : sequence of Job
        The photos to do.
    settings : BatchSettings
        What to render (sent to the workers).
    scheduler : str or distributed.Client
        ``tcp://HOST:PORT`` (connected by :func:`connect_dask`, closed at the end) or a client.
    on_result : callable or None
        Called with each result as it arrives.
    window : int, default 2000
        Photos in flight at most.

    Returns
    -------
    list of JobResult
        One per job.

    Raises
    ------
    MienError
        As :func:`connect_dask`.
    """
    from dask.distributed import as_completed

    own = isinstance(scheduler, str)
    client = connect_dask(scheduler) if own else scheduler
    results: list[JobResult] = []
    try:
        it = iter(jobs)
        pending = as_completed()
        for job in _take(it, window):
            pending.add(client.submit(process, job, settings, pure=False))
        for fut in pending:
            results.append(fut.result())
            fut.release()
            if on_result:
                on_result(results[-1])
            nxt = next(it, None)
            if nxt is not None:
                pending.add(client.submit(process, nxt, settings, pure=False))
    finally:
        if own:
            client.close()
    return results


def _check_reachable(address: str, timeout: float = 5.0) -> str:
    """``address`` with its scheme (a bare ``HOST:PORT`` is tcp), after failing at once, in one line, when it is
    not ``SCHEME://HOST:PORT`` of a scheme in ``SCHEDULER_SCHEMES`` or nothing listens there (Dask itself would
    retry for its whole connect timeout, and raises a ValueError for a scheme it does not know)."""
    import socket
    from urllib.parse import urlsplit

    address = address if "://" in address else f"tcp://{address}"
    parts = urlsplit(address)
    expected = "expected tcp://HOST:PORT (or " + ", ".join(f"{s}://" for s in SCHEDULER_SCHEMES[1:]) + ")"
    if parts.scheme == "inproc":
        raise MienError(f"--scheduler {address!r}: an inproc:// scheduler lives inside one process; {expected}")
    if parts.scheme not in SCHEDULER_SCHEMES:
        raise MienError(f"--scheduler {address!r}: unknown address scheme {parts.scheme!r}; {expected}")
    try:
        host, port = parts.hostname, parts.port
    except ValueError:
        host, port = None, None
    if not host or not port or parts.path.strip("/"):
        raise MienError(f"--scheduler {address!r}: {expected}")
    try:
        socket.create_connection((host, port), timeout=timeout).close()
    except (OSError, UnicodeError) as exc:
        raise MienError(f"cannot reach the Dask scheduler at {address}: {getattr(exc, 'strerror', None) or exc}") \
            from None
    return address


def _take(it: Iterator, n: int) -> list:
    out = []
    for item in it:
        out.append(item)
        if len(out) >= n:
            break
    return out
